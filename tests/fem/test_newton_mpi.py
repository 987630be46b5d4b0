"""Anderson-accelerated secant with stale LDL^T factors: the same curve on 1 and 2 ranks.

Also a script: ``[mpirun -n N] python3 tests/fem/test_newton_mpi.py OUT.json`` runs the
case below and writes the rows (rank 0)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from conftest import run_script

HERE = Path(__file__).resolve().parent

SETS = ["output.png=false", "output.fields=false", "loading.history=[0.0, 0.1]",
        "loading.increment=0.01", "loading.max_increment=0.01", "solver.rtol=1e-9",
        "loading.grow=1.0", "loading.max_damage_increment=0.0", "solver.tangent=secant",
        "solver.secant_max_iterations=200", "solver.secant_refactor=8"]


def _script(out: Path) -> None:
    from conftest import bar_case
    from mpi4py import MPI

    from qfwall.cases.run import build_driver

    d = build_driver(bar_case(SETS), None)
    d.newton.opt.acceleration = "anderson"
    d.run()
    if MPI.COMM_WORLD.rank == 0:
        out.write_text(json.dumps({"rows": d.rows,
                                   "setups": d.newton.solver.counts["setups"]}))


def _run(tmp_path: Path, n: int) -> dict:
    return run_script(__file__, tmp_path / f"np{n}.json", n)


@pytest.mark.mpi
def test_anderson_same_curve_on_one_and_two_ranks(tmp_path):
    """The least squares of Anderson reduce over ranks: same load factors, reactions within
    1e-6 of the peak, through the peak into softening."""
    a, b = _run(tmp_path, 1), _run(tmp_path, 2)
    la = [r["load_factor"] for r in a["rows"]]
    assert la == [r["load_factor"] for r in b["rows"]]
    Ra = [r["reaction"] for r in a["rows"]]
    peak = max(Ra)
    assert Ra[-1] < 0.9 * peak and a["rows"][-1]["w_D_total"] > 0.0
    for x, y in zip(Ra, [r["reaction"] for r in b["rows"]], strict=True):
        assert y == pytest.approx(x, abs=1e-6 * peak)
    its = sum(r["newton_iterations"] for r in a["rows"])
    assert a["setups"] < 0.5 * its


if __name__ == "__main__":
    sys.path.insert(0, str(HERE))
    _script(Path(sys.argv[1]))
