"""Checks of the wall mesh against the analytic geometry, run in-process (1 rank) by
test_wall_mesh.py and under ``mpirun -n 2 python3 tests/wall/wall_mesh_checks.py`` by the
mpi test (each check prints ``NAME: ok``)."""

from __future__ import annotations

import sys
from pathlib import Path

import dolfinx
import numpy as np
import ufl
from mpi4py import MPI

from qfwall.fem.meshes.edges import edge_lengths, owned_edges
from qfwall.fem.meshes.wall import WallMeshData, make_wall_mesh, read_wall_msh
from qfwall.fem.meshes.wall_geometry import WallLayout, load_geometry, wall_layout

GEOMETRY = Path(__file__).resolve().parents[2] / "demos" / "wall" / "geometry.toml"


def integrate(md: WallMeshData, integrand, measure) -> float:
    val = dolfinx.fem.assemble_scalar(dolfinx.fem.form(integrand * measure))
    return md.mesh.comm.allreduce(val, op=MPI.SUM)


def check_regions(md: WallMeshData, layout: WallLayout) -> None:
    """Volume of every cell region = volume of its box."""
    assert md.mesh.topology.cell_type == dolfinx.mesh.CellType.hexahedron
    dx = ufl.Measure("dx", md.mesh, subdomain_data=md.cell_tags)
    one = dolfinx.fem.Constant(md.mesh, 1.0)
    assert set(md.regions) == {"web", "top_beam", "bottom_beam"}
    for name, tag in md.regions.items():
        V = integrate(md, one, dx(tag))
        assert abs(V - layout.volume(name)) < 1e-10 * layout.volume(name), (name, V)
    total = sum(layout.volume(n) for n in md.regions)
    assert abs(integrate(md, one, dx) - total) < 1e-10 * total


def boundary_areas(layout: WallLayout) -> dict[str, float]:
    """Analytic areas of the named boundaries."""
    g = layout.geometry
    web, top, bot = g["web"], g["top_beam"], g["bottom_beam"]
    return {
        "clamped": bot["length"] * bot["thickness"],
        "loading_left": top["height"] * top["thickness"],
        "loading_right": top["height"] * top["thickness"],
        "top": top["length"] * top["thickness"],
        "web_front": web["length"] * web["height"],
        "web_back": web["length"] * web["height"],
        "web_left": web["height"] * web["thickness"],
        "web_right": web["height"] * web["thickness"],
    }


def check_boundaries(md: WallMeshData, layout: WallLayout) -> None:
    """Area of every named boundary; the loading faces at the top beam's ends."""
    ds = ufl.Measure("ds", md.mesh, subdomain_data=md.facet_tags)
    one = dolfinx.fem.Constant(md.mesh, 1.0)
    x = ufl.SpatialCoordinate(md.mesh)
    areas = boundary_areas(layout)
    assert set(md.boundaries) == set(areas)
    for name, A in areas.items():
        a = integrate(md, one, ds(md.boundaries[name]))
        assert abs(a - A) < 1e-10 * A, (name, a, A)
    Lt = layout.geometry["top_beam"]["length"]
    for name, x0 in (("loading_left", -Lt / 2), ("loading_right", Lt / 2)):
        xm = integrate(md, x[0], ds(md.boundaries[name])) / areas[name]
        assert abs(xm - x0) < 1e-10, (name, xm)
    yb = -layout.geometry["bottom_beam"]["height"]
    ym = integrate(md, x[1], ds(md.boundaries["clamped"])) / areas["clamped"]
    assert abs(ym - yb) < 1e-10


def _on_segments(X: np.ndarray, segments: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Whether each edge ``X`` (n, 2, 3) lies along one of the axis-aligned ``segments``."""
    p0, p1 = segments[:, 0], segments[:, 1]
    d = p1 - p0
    L = np.linalg.norm(d, axis=1)
    t = d / L[:, None]
    ok_both = np.ones((X.shape[0], segments.shape[0]), dtype=bool)
    for end in (0, 1):
        r = X[:, None, end, :] - p0[None]  # (n, s, 3)
        s = np.einsum("nsk,sk->ns", r, t)
        perp = np.linalg.norm(r - s[..., None] * t[None], axis=2)
        ok_both &= (perp < tol) & (s > -tol) & (s < L[None] + tol)
    return ok_both.any(axis=1)


def check_bar_edges(md: WallMeshData, layout: WallLayout) -> None:
    """Owned bar edges of each family sum to the analytic bar length; every tagged edge lies
    along a bar of its family and every mesh edge along a bar is tagged (all local edges)."""
    msh, comm = md.mesh, md.mesh.comm
    assert set(md.bars) == set(layout.bars)
    top = msh.topology
    n_local = top.index_map(1).size_local + top.index_map(1).num_ghosts
    all_e = np.arange(n_local, dtype=np.int32)
    top.create_connectivity(1, top.dim)
    X = msh.geometry.x[dolfinx.mesh.entities_to_geometry(msh, 1, all_e)]
    tagged = np.zeros(n_local, dtype=bool)
    for name, bs in layout.bars.items():
        e = md.bar_edges(name)
        assert not tagged[e].any(), f"{name}: edges tagged twice"
        tagged[e] = True
        L = comm.allreduce(edge_lengths(msh, owned_edges(msh, e)).sum(), op=MPI.SUM)
        assert abs(L - bs.length) < 1e-9 * bs.length, (name, L, bs.length)
        on = _on_segments(X, bs.segments)
        assert np.array_equal(np.flatnonzero(on), np.sort(e)), f"{name}: tags != geometry"
        n_owned = comm.allreduce(int(np.sum(on[: top.index_map(1).size_local])), op=MPI.SUM)
        assert n_owned == md.stats[f"edges_{name}"], (name, n_owned, md.stats)


def check_points(md: WallMeshData, layout: WallLayout) -> None:
    """Each named point is exactly one owned mesh vertex over all ranks."""
    comm = md.mesh.comm
    assert set(md.points) == set(layout.points)
    for name, X in layout.points.items():
        assert np.allclose(np.sort(md.points[name], axis=0), np.sort(X, axis=0), atol=1e-12)
        v = md.point_vertices(name, owned_only=True)
        count = comm.allreduce((v >= 0).astype(int), op=MPI.SUM)
        assert np.all(count == 1), (name, count)


CHECKS = {"regions": check_regions, "boundaries": check_boundaries,
          "bar_edges": check_bar_edges, "points": check_points}


def run_all(md: WallMeshData, layout: WallLayout, label: str) -> None:
    for name, check in CHECKS.items():
        check(md, layout)
        if md.mesh.comm.rank == 0:
            print(f"{label} {name}: ok", flush=True)


def layout_with(**overrides) -> WallLayout:
    return wall_layout(load_geometry(GEOMETRY, overrides))


def main(argv: list[str]) -> int:
    comm = MPI.COMM_WORLD
    h = float(argv[1]) if len(argv) > 1 else 0.10
    msh_path = argv[2] if len(argv) > 2 else ""
    layout = layout_with()
    md = make_wall_mesh(layout, h, 0.20, comm, write=msh_path)
    run_all(md, layout, "generated")
    if msh_path:
        run_all(read_wall_msh(msh_path, comm, layout), layout, "file")
    full = layout_with(beam_bars={"enabled": True}, anchors={"bars": True})
    run_all(make_wall_mesh(full, 0.15, 0.30, comm), full, "beam_bars")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
