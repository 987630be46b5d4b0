"""The wall's gmsh mesh in dolfinx: regions, boundaries, rebar edges and points against the
analytic geometry, the .msh file, and the same on 2 ranks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from dolfinx.io import gmshio
from mpi4py import MPI

sys.path.insert(0, str(Path(__file__).parent))
import wall_mesh_checks as checks  # noqa: E402

from qfwall.cases.config import CaseError  # noqa: E402
from qfwall.fem.meshes.wall import (  # noqa: E402
    BAR_TAGS,
    MESH_SCHEMA,
    SURFACE_TAGS,
    build_wall,
    make_wall_mesh,
    read_wall_msh,
)

COMM = MPI.COMM_WORLD


@pytest.fixture(scope="module")
def wall(tmp_path_factory):
    layout = checks.layout_with()
    path = tmp_path_factory.mktemp("wall") / "wall.msh"
    md = make_wall_mesh(layout, 0.10, 0.20, COMM, write=path)
    return layout, md, path


@pytest.mark.parametrize("name", list(checks.CHECKS))
def test_generated_mesh(wall, name):
    layout, md, _ = wall
    checks.CHECKS[name](md, layout)


def test_sizes_at_h_010(wall):
    """Web cells: x and y edges 0.075 m (bars every 0.15 m, ceil(0.15/0.10) = 2 per gap),
    4 layers through the thickness (planes at the bar axes and the mid-plane)."""
    layout, md, _ = wall
    web = md.cell_tags.find(md.regions["web"])
    n_web = COMM.allreduce(int(np.sum(web < md.mesh.topology.index_map(3).size_local)))
    assert n_web == 56 * 14 * 4
    assert md.stats["hexahedra"] == md.stats["cells"]
    # each of the 56 vertical bars: 3 edges in the bottom beam, 14 in the web, 3 in the top
    assert md.stats["edges_vertical_bars"] == 56 * 20
    assert md.stats["edges_horizontal_bars"] == 14 * 54


@pytest.mark.parametrize("name", list(checks.CHECKS))
def test_msh_file_reads_back(wall, name):
    layout, _, path = wall
    checks.CHECKS[name](read_wall_msh(path, COMM, layout), layout)


def test_msh_file_loads_with_gmshio(wall):
    _, md, path = wall
    msh, ct, ft = gmshio.read_from_msh(str(path), COMM, 0, gdim=3)
    assert msh.topology.index_map(3).size_global == md.stats["cells"]
    assert set(np.unique(ct.values)) == {1, 2, 3}
    assert set(np.unique(ft.values)) == set(SURFACE_TAGS.values())
    assert "$MeshFormat\n4.1" in path.read_text()[:30]


def test_beam_bars_and_anchor_bars():
    layout = checks.layout_with(beam_bars={"enabled": True}, anchors={"bars": True})
    md = make_wall_mesh(layout, 0.15, 0.30, COMM)
    assert set(md.bars) == {"vertical_bars", "horizontal_bars", "anchor_bars",
                            "beam_long_bars", "stirrups"}
    assert {md.bars[k] for k in md.bars} == {BAR_TAGS[k] for k in md.bars}
    for check in checks.CHECKS.values():
        check(md, layout)


def test_builder_schema_and_errors(tmp_path):
    from qfwall.cases.config import resolve

    cfg = resolve({"geometry": str(checks.GEOMETRY), "size": 0.15}, MESH_SCHEMA, "mesh")
    md = build_wall(cfg, COMM)
    assert md.stats["cells"] > 0 and md.bar_diameters["vertical_bars"] == 0.012
    with pytest.raises(CaseError, match="mesh.geometry"):
        build_wall({**cfg, "geometry": str(tmp_path / "none.toml")}, COMM)
    with pytest.raises(CaseError, match="bar family 'stirrups'"):
        md.bar_edges("stirrups")
    with pytest.raises(CaseError, match="mesh.size"):
        resolve({"geometry": "g.toml", "size": 0.0}, MESH_SCHEMA, "mesh")


@pytest.mark.mpi
def test_two_ranks(tmp_path):
    """All checks on a mesh distributed over 2 ranks, generated and read from .msh."""
    script = Path(checks.__file__)
    r = subprocess.run(["mpirun", "-n", "2", sys.executable, str(script), "0.10",
                        str(tmp_path / "wall.msh")], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    for label in ("generated", "file", "beam_bars"):
        for name in checks.CHECKS:
            assert f"{label} {name}: ok" in r.stdout, r.stdout
