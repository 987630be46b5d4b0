"""Structured hexahedral gmsh mesh of the RC wall, and its dolfinx mesh with rebar edges.

Why a block partition rather than boolean fragments: the bars (every 0.15 m, 0.03 m from
the faces) must be mesh edges for *any* element size, and the mesh must be hexahedral. The
wall is therefore cut by the planes of :func:`~qfwall.fem.meshes.wall_geometry.wall_layout`
(region faces, bar axes, bar ends, points) into axis-aligned blocks, built directly as
conforming built-in-kernel (``gmsh.model.geo``) entities sharing their points, curves and
faces (what ``occ.fragment`` of the three volumes and the bar lines would give, without the
cost of ~3000 boolean operands). Every block is transfinite and recombined: the result is a
conforming hexahedral mesh in which every bar is a chain of mesh edges (physical curves) and
every named point a mesh vertex (physical point). Each plane interval gets
``ceil(length / size)`` elements, ``size = h`` inside the web's extent along that
axis and ``beam_size`` outside it (beams only); being a tensor product, the beams keep the
web's spacing where they face the web.

Physical groups (names as in gmsh): volumes ``web``, ``top_beam``, ``bottom_beam``;
surfaces ``clamped`` (bottom face of the bottom beam), ``loading_left`` / ``loading_right``
(end faces x = -/+ L_top/2 of the top beam), ``top`` (top face of the top beam),
``web_front`` / ``web_back`` (z = +/- t/2), ``web_left`` / ``web_right`` (web end faces);
curves: one per bar family (``vertical_bars``, ``horizontal_bars``, optionally
``anchor_bars``, ``beam_long_bars``, ``stirrups``); points ``p8``, ``p9``, ``p10``,
``anchors``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import dolfinx
import numpy as np
from mpi4py import MPI

from qfwall.cases.config import CaseError, Key, positive
from qfwall.fem.mesh import MeshData, from_gmsh_model
from qfwall.fem.meshes.edges import edge_tags, gmsh_curve_groups, owned_edges
from qfwall.fem.meshes.wall_geometry import (
    REGION_TAGS,
    WallLayout,
    interval_divisions,
    load_geometry,
    wall_layout,
)

SURFACE_TAGS = {"clamped": 11, "loading_left": 12, "loading_right": 13, "top": 14,
                "web_front": 15, "web_back": 16, "web_left": 17, "web_right": 18}
BAR_TAGS = {"vertical_bars": 21, "horizontal_bars": 22, "anchor_bars": 23,
            "beam_long_bars": 24, "stirrups": 25}
POINT_TAGS = {"p8": 31, "p9": 32, "p10": 33, "anchors": 34}

MESH_SCHEMA = {
    "geometry": Key("", "geometry TOML file (dimensions, bars, anchors; see "
                    "demos/wall/geometry.toml); relative to the case file's folder; '' = the "
                    "built-in defaults (the values of demos/wall/geometry.toml)", str),
    "size": Key(0.10, "element size h (m) of the web (0.10 default; 0.05, 0.03 finer)", float,
                check=positive),
    "beam_size": Key(0.20, "element size (m) of the beams where they extend beyond the web "
                     "(never finer than size)", float, check=positive),
    "write": Key("", "also write the gmsh mesh to this .msh file (v4.1); '' = no file", str),
}


def _lin(shape: tuple[int, int, int], i: np.ndarray) -> np.ndarray:
    """Linear index (C order) of grid indices ``i`` (..., 3)."""
    return (i[..., 0] * shape[1] + i[..., 1]) * shape[2] + i[..., 2]


def _plane_index(planes: np.ndarray, v: float, what: str) -> int:
    k = int(np.argmin(np.abs(planes - v)))
    if abs(planes[k] - v) > 1e-9:
        raise CaseError(f"{what}: coordinate {v} is not on a mesh plane")  # layout bug
    return k


def occupancy(layout: WallLayout) -> np.ndarray:
    """Region tag (0 = empty) of every block between consecutive planes, shape (nx, ny, nz)."""
    mids = [0.5 * (p[1:] + p[:-1]) for p in layout.planes]
    X = np.stack(np.meshgrid(*mids, indexing="ij"), axis=-1)
    occ = np.zeros(X.shape[:3], dtype=np.int32)
    for name, (lo, hi) in layout.regions.items():
        inside = np.all((X > lo) & (X < hi), axis=-1)
        if (occ[inside] != 0).any():
            raise CaseError(f"geometry: region {name!r} overlaps another region")
        occ[inside] = REGION_TAGS[name]
    return occ


def build_gmsh_model(layout: WallLayout, h: float, h_beam: float) -> dict:
    """Create, in the current gmsh model, the blocks, transfinite hexahedral mesh and
    physical groups of the wall; returns counts (blocks, nodes, hexahedra, line elements
    per bar family). Call on one rank, after ``gmsh.initialize()``."""
    import gmsh

    geo = gmsh.model.geo
    P = layout.planes
    N = interval_divisions(layout, h, h_beam)
    occ = occupancy(layout)
    gshape = tuple(len(p) for p in P)  # grid points
    E = np.eye(3, dtype=np.int64)
    boxes = np.argwhere(occ > 0)

    # faces (normal a at grid point g): the 6 faces of each occupied block
    face_set = {}
    for a in range(3):
        g = np.concatenate([boxes, boxes + E[a]])
        for key in np.unique(_lin(gshape, g)):
            face_set[3 * int(key) + a] = None
    faces = np.array(sorted(face_set), dtype=np.int64)
    f_axis = faces % 3
    f_g = np.stack(np.unravel_index(faces // 3, gshape), axis=-1)

    # curves (axis b at grid point g) and points used by faces
    curves: dict[int, tuple[int, int]] = {}
    loops = []
    for a, g in zip(f_axis, f_g, strict=True):
        b, c = [x for x in range(3) if x != a]
        sides = [(g, b, 1), (g + E[b], c, 1), (g + E[c], b, -1), (g, c, -1)]
        loop = []
        for start, axis, sign in sides:
            tag = 3 * int(_lin(gshape, start)) + axis + 1
            curves[tag] = (int(_lin(gshape, start)), int(_lin(gshape, start + E[axis])))
            loop.append(sign * tag)
        loops.append(loop)
    point_ids = sorted({p for pair in curves.values() for p in pair})
    for pid in point_ids:
        i = np.unravel_index(pid, gshape)
        geo.addPoint(P[0][i[0]], P[1][i[1]], P[2][i[2]], 0.0, pid + 1)
    for tag, (p0, p1) in curves.items():
        geo.addLine(p0 + 1, p1 + 1, tag)
    for tag in curves:
        g = np.unravel_index((tag - 1) // 3, gshape)
        axis = (tag - 1) % 3
        geo.mesh.setTransfiniteCurve(tag, int(N[axis][g[axis]]) + 1)
    for face, loop in zip(faces, loops, strict=True):
        tag = int(face) + 1
        geo.addPlaneSurface([geo.addCurveLoop(loop)], tag)
        geo.mesh.setTransfiniteSurface(tag)
        geo.mesh.setRecombine(2, tag)
    vol_tags = {name: [] for name in REGION_TAGS}
    names = {v: k for k, v in REGION_TAGS.items()}
    for box in boxes:
        shell = [3 * int(_lin(gshape, box + s * E[a])) + a + 1 for a in range(3) for s in (0, 1)]
        tag = int(_lin(tuple(n - 1 for n in gshape), box)) + 1
        geo.addVolume([geo.addSurfaceLoop(shell)], tag)
        geo.mesh.setTransfiniteVolume(tag)
        vol_tags[names[int(occ[tuple(box)])]].append(tag)
    geo.synchronize()

    for name, tags in vol_tags.items():
        gmsh.model.addPhysicalGroup(3, tags, REGION_TAGS[name], name)
    for name, tags in _boundary_faces(layout, occ, faces, f_axis, f_g).items():
        gmsh.model.addPhysicalGroup(2, tags, SURFACE_TAGS[name], name)
    for name, tags in _bar_curves(layout, curves, gshape).items():
        gmsh.model.addPhysicalGroup(1, tags, BAR_TAGS[name], name)
    for name, pts in layout.points.items():
        tags = []
        for p in pts:
            i = [_plane_index(P[a], p[a], f"point {name}") for a in range(3)]
            pid = int(_lin(gshape, np.array(i)))
            if pid not in set(point_ids):
                raise CaseError(f"geometry: point {name} {p.tolist()} is not on the concrete")
            tags.append(pid + 1)
        gmsh.model.addPhysicalGroup(0, tags, POINT_TAGS[name], name)

    gmsh.model.mesh.generate(3)
    types, _, _ = gmsh.model.mesh.getElements(3)
    if list(types) != [5]:
        raise RuntimeError(f"wall mesh: expected only hexahedra (gmsh type 5), got {types}")
    nodes = gmsh.model.mesh.getNodes()[0]
    stats = {"blocks": int(boxes.shape[0]), "nodes": int(nodes.size),
             "hexahedra": int(gmsh.model.mesh.getElements(3)[1][0].size)}
    return stats


def _boundary_faces(layout: WallLayout, occ: np.ndarray, faces, f_axis, f_g) -> dict:
    """Physical surfaces: boundary faces classified by the region on their inner side."""
    web, top, bot = REGION_TAGS["web"], REGION_TAGS["top_beam"], REGION_TAGS["bottom_beam"]
    out = {name: [] for name in SURFACE_TAGS}
    for face, a, g in zip(faces, f_axis, f_g, strict=True):
        r_lo = _occ_at(occ, g - np.eye(3, dtype=int)[a])
        r_hi = _occ_at(occ, g)
        if (r_lo > 0) == (r_hi > 0):
            continue  # interior face
        tag = int(face) + 1
        if a == 1 and r_hi == bot and g[1] == 0:
            out["clamped"].append(tag)
        elif a == 1 and r_lo == top:
            out["top"].append(tag)
        elif a == 0 and r_hi == top:
            out["loading_left"].append(tag)
        elif a == 0 and r_lo == top:
            out["loading_right"].append(tag)
        elif a == 0 and r_hi == web:
            out["web_left"].append(tag)
        elif a == 0 and r_lo == web:
            out["web_right"].append(tag)
        elif a == 2 and r_lo == web:
            out["web_front"].append(tag)
        elif a == 2 and r_hi == web:
            out["web_back"].append(tag)
    return {k: v for k, v in out.items() if v}


def _occ_at(occ: np.ndarray, box: np.ndarray) -> int:
    """Region of block ``box`` (0 outside the grid)."""
    if all(0 <= box[x] < occ.shape[x] for x in range(3)):
        return int(occ[tuple(box)])
    return 0


def _bar_curves(layout: WallLayout, curves: dict, gshape: tuple) -> dict[str, list[int]]:
    """Gmsh curves along every bar of every family (a curve in at most one family)."""
    P = layout.planes
    owner: dict[int, str] = {}
    out = {}
    for name, bs in layout.bars.items():
        tags = []
        for seg in bs.segments:
            d = np.abs(seg[1] - seg[0]) > 1e-12
            if d.sum() != 1:
                raise CaseError(f"geometry: bar of {name} {seg.tolist()} is not axis-aligned")
            a = int(np.flatnonzero(d)[0])
            i0 = [_plane_index(P[x], seg[0][x], f"bar of {name}") for x in range(3)]
            i1 = _plane_index(P[a], seg[1][a], f"bar of {name}")
            lo, hi = sorted((i0[a], i1))
            for k in range(lo, hi):
                g = np.array(i0)
                g[a] = k
                tag = 3 * int(_lin(gshape, g)) + a + 1
                if tag not in curves:
                    raise CaseError(f"geometry: bar of {name} {seg.tolist()} leaves the concrete")
                if tag in owner:
                    raise CaseError(f"geometry: bars of {name} and {owner[tag]} overlap "
                                    f"along {seg.tolist()}")
                owner[tag] = name
                tags.append(tag)
        out[name] = tags
    return out


@dataclass
class WallMeshData(MeshData):
    """:class:`MeshData` plus rebar edge tags, bar diameters and named points."""

    edge_tags: dolfinx.mesh.MeshTags | None = None
    bars: dict[str, int] = field(default_factory=dict)  # family -> edge tag
    bar_diameters: dict[str, float] = field(default_factory=dict)
    points: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (k, 3) coordinates
    layout: WallLayout | None = None
    stats: dict = field(default_factory=dict)

    def bar_edges(self, family: str) -> np.ndarray:
        """Local edges (owned and ghost) of a bar family."""
        if family not in self.bars:
            raise CaseError(f"bar family {family!r} is not in the mesh; valid families: "
                            f"{', '.join(sorted(self.bars))}")
        return self.edge_tags.find(self.bars[family])

    def point_vertices(self, name: str, owned_only: bool = False) -> np.ndarray:
        """Local vertex index of each point of ``name`` (``-1`` where not on this rank)."""
        if name not in self.points:
            raise CaseError(f"point {name!r} is not defined; valid points: "
                            f"{', '.join(sorted(self.points))}")
        return find_vertices(self.mesh, self.points[name], owned_only)


def find_vertices(msh: dolfinx.mesh.Mesh, X: np.ndarray, owned_only: bool = False,
                  tol: float = 1e-8) -> np.ndarray:
    """Local vertex at each point of ``X`` (k, 3), ``-1`` if absent (or not owned)."""
    top = msh.topology
    top.create_connectivity(0, top.dim)
    nv = top.index_map(0).size_local + (0 if owned_only else top.index_map(0).num_ghosts)
    verts = np.arange(nv, dtype=np.int32)
    xv = msh.geometry.x[dolfinx.mesh.entities_to_geometry(msh, 0, verts).ravel()]
    out = np.full(len(X), -1, dtype=np.int32)
    for k, p in enumerate(np.asarray(X, dtype=float)):
        d = np.linalg.norm(xv - p, axis=1)
        j = int(np.argmin(d)) if d.size else -1
        if j >= 0 and d[j] < tol:
            out[k] = j
    return out


def load_gmsh_wall(comm: MPI.Comm, layout: WallLayout | None, rank: int = 0) -> WallMeshData:
    """The current gmsh model (on ``rank``) as a :class:`WallMeshData` (collective)."""
    import gmsh

    md = from_gmsh_model(comm, 3, rank)
    edges, values, names = gmsh_curve_groups(comm.rank == rank)
    names = comm.bcast(names, root=rank)
    points = {}
    if comm.rank == rank:
        for dim, tag in gmsh.model.getPhysicalGroups(0):
            tags, x = gmsh.model.mesh.getNodesForPhysicalGroup(dim, tag)
            points[gmsh.model.getPhysicalName(dim, tag)] = np.asarray(x).reshape(-1, 3)
    points = comm.bcast(points, root=rank)
    et = edge_tags(md.mesh, edges, values)
    diam = {k: v.diameter for k, v in layout.bars.items()} if layout else {}
    return WallMeshData(md.mesh, md.cell_tags, md.facet_tags, md.regions, md.boundaries,
                        edge_tags=et, bars=names, bar_diameters=diam, points=points,
                        layout=layout)


def make_wall_mesh(layout: WallLayout, h: float, h_beam: float, comm: MPI.Comm,
                   write: str | Path = "", rank: int = 0) -> WallMeshData:
    """Generate the gmsh model on ``rank``, optionally write it (.msh v4.1), and distribute
    the dolfinx mesh (collective). ``stats`` holds sizes and times."""
    import gmsh

    stats = {}
    if comm.rank == rank:
        if not gmsh.isInitialized():
            gmsh.initialize()
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("wall")
        t0 = time.perf_counter()
        stats = build_gmsh_model(layout, h, h_beam)
        stats["t_gmsh"] = time.perf_counter() - t0
        if write:
            gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
            gmsh.write(str(write))
    stats = comm.bcast(stats, root=rank)
    try:
        t0 = time.perf_counter()
        md = load_gmsh_wall(comm, layout, rank)
        stats["t_dolfinx"] = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
    finally:
        if comm.rank == rank:
            gmsh.model.remove()
    md.stats = stats | mesh_counts(md, comm)
    return md


def mesh_counts(md: WallMeshData, comm: MPI.Comm) -> dict:
    """Global numbers of cells, vertices and rebar edges per family."""
    top = md.mesh.topology
    out = {"cells": top.index_map(top.dim).size_global,
           "vertices": top.index_map(0).size_global}
    for name in md.bars:
        n = owned_edges(md.mesh, md.bar_edges(name)).size
        out[f"edges_{name}"] = comm.allreduce(n, op=MPI.SUM)
    return out


def read_wall_msh(path: str | Path, comm: MPI.Comm, layout: WallLayout | None = None,
                  rank: int = 0) -> WallMeshData:
    """A wall ``.msh`` file (written by :func:`make_wall_mesh`) with its edge tags."""
    import gmsh

    ok = comm.bcast(Path(path).is_file() if comm.rank == rank else None, root=rank)
    if not ok:
        raise CaseError(f"mesh file {str(path)!r} not found")
    if comm.rank == rank:
        if not gmsh.isInitialized():
            gmsh.initialize()
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
    try:
        md = load_gmsh_wall(comm, layout, rank)
    finally:
        if comm.rank == rank:
            gmsh.model.remove()
    md.stats = mesh_counts(md, comm)
    return md


def build_wall(cfg: dict, comm: MPI.Comm) -> WallMeshData:
    """Builder of ``[mesh] kind = "wall"`` (``cfg`` resolved with :data:`MESH_SCHEMA`;
    ``cfg["geometry"]`` already resolved to a path the ranks can read)."""
    g = load_geometry(cfg["geometry"])
    layout = wall_layout(g)
    return make_wall_mesh(layout, cfg["size"], cfg["beam_size"], comm, cfg["write"])
