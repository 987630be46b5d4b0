"""Generate the RC wall's structured hexahedral mesh (gmsh .msh v4.1) and print its sizes.

    docker/run python3 meshes/wall.py --size 0.10 --out wall.msh
    docker/run python3 meshes/wall.py --size 0.10 0.05 0.03          # sizes and times only
    docker/run mpirun -n 2 python3 meshes/wall.py --size 0.05         # distributed load too

The generator itself is :mod:`qfwall.fem.meshes.wall` (also the ``[mesh] kind = "wall"``
builder of ``qfwall run``); dimensions and every assumption are in
``demos/wall/geometry.toml``. Per size it prints: hexahedra, vertices, rebar edges per
family, gmsh time (geometry + meshing, rank 0) and dolfinx time (distribution + tags).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from mpi4py import MPI

from qfwall.cases.config import parse_overrides
from qfwall.fem.meshes.wall import make_wall_mesh
from qfwall.fem.meshes.wall_geometry import load_geometry, wall_layout

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--geometry", default=str(ROOT / "demos" / "wall" / "geometry.toml"))
    p.add_argument("--size", type=float, nargs="+", default=[0.10], help="web h (m)")
    p.add_argument("--beam-size", type=float, default=0.20, help="beam element size (m)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a geometry key, e.g. --set beam_bars.enabled=true")
    p.add_argument("--out", default="", help=".msh file to write (one size only)")
    a = p.parse_args(argv)
    if a.out and len(a.size) > 1:
        p.error("--out takes a single --size")
    comm = MPI.COMM_WORLD
    layout = wall_layout(load_geometry(a.geometry, parse_overrides(a.set)))
    for h in a.size:
        t0 = time.perf_counter()
        md = make_wall_mesh(layout, h, a.beam_size, comm, write=a.out)
        t = comm.allreduce(time.perf_counter() - t0, op=MPI.MAX)
        s = md.stats
        if comm.rank == 0:
            bars = ", ".join(f"{k} {s[f'edges_{k}']}" for k in md.bars)
            print(f"h = {h:.3f} m: {s['cells']} hexahedra, {s['vertices']} vertices, "
                  f"{s['blocks']} blocks; rebar edges: {bars}; gmsh {s['t_gmsh']:.2f} s, "
                  f"dolfinx {s['t_dolfinx']:.2f} s, total {t:.2f} s on {comm.size} rank(s)"
                  + (f"; wrote {a.out}" if a.out else ""), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
