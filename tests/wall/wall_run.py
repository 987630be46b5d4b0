"""Run a wall case with the wall glue imported (``qfwall run`` does it once
``qfwall.cases.wall`` is in its module list): in-process from the tests, or
``[mpirun -n 2] python3 tests/wall/wall_run.py CASE OUT [--restart] [section.key=value ...]``."""

from __future__ import annotations

import sys
from pathlib import Path

import qfwall.cases.wall  # noqa: F401  (registers [mesh] kind = "wall" and [wall])
import qfwall.rebar.case  # noqa: F401  (registers [rebar])
from qfwall.cases.config import load_case
from qfwall.cases.run import resolve_case, run_case

DEMOS = Path(__file__).resolve().parents[2] / "demos" / "wall"
GEOMETRY = DEMOS / "geometry.toml"

# the CI setting: the coarsest mesh the bar grid allows (every 0.15 m), coarse beams
# (mesh.geometry stays the case file's "geometry.toml": resolved against the case's folder)
FAST = ["mesh.size=0.15", "mesh.beam_size=0.30", "output.png=false"]


def run(case: str | Path, out: Path, sets: list[str] | None = None, drop: tuple = (),
        restart: bool = False):
    data = load_case(case, FAST + list(sets or []))
    for key in drop:
        data.pop(key, None)
    return run_case(resolve_case(data), Path(out), base_dir=Path(case).parent,
                    restart=restart)


if __name__ == "__main__":
    rest = sys.argv[3:]
    run(sys.argv[1], Path(sys.argv[2]), [a for a in rest if a != "--restart"],
        restart="--restart" in rest)
