"""Anderson-accelerated secant with stale LDL^T factors, and steps tried on the previous
step's factors (``solver.carry_iterations``): the same curve on 1 and 2 ranks.

Also a script: ``[mpirun -n N] python3 tests/fem/test_newton_mpi.py {anderson|carry}
OUT.json`` runs the case below and writes the rows (rank 0)."""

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


def _script(mode: str, out: Path) -> None:
    from conftest import bar_case
    from mpi4py import MPI
    from test_newton_accel import CYCLIC, _force_bar

    from qfwall.cases.run import build_driver

    if mode == "anderson":
        d = build_driver(bar_case(SETS), None)
        d.newton.opt.acceleration = "anderson"
    else:
        d = build_driver(_force_bar(CYCLIC + ["solver.carry_iterations=4"]), None)
    d.run()
    if MPI.COMM_WORLD.rank == 0:
        out.write_text(json.dumps({"rows": d.rows, "carried": d.newton.carried,
                                   "setups": d.newton.solver.counts["setups"]}))


def _run(tmp_path: Path, n: int, mode: str = "anderson") -> dict:
    return run_script(__file__, tmp_path / f"{mode}{n}.json", n, mode)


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


@pytest.mark.mpi
def test_carried_factors_same_curve_on_one_and_two_ranks(tmp_path):
    """solver.carry_iterations on the force-loaded bar's cycle (test_newton_accel): the same
    steps, load factors within 1e-6 of the peak, and the same attempts converged on the
    carried factors (their rate test reduces over ranks)."""
    a, b = _run(tmp_path, 1, "carry"), _run(tmp_path, 2, "carry")
    assert [r["control"] for r in a["rows"]] == [r["control"] for r in b["rows"]]
    la = [r["load_factor"] for r in a["rows"]]
    for x, y in zip(la, [r["load_factor"] for r in b["rows"]], strict=True):
        assert y == pytest.approx(x, abs=1e-6 * max(la))
    assert a["carried"] == b["carried"] and a["carried"]["converged"] > 0


if __name__ == "__main__":
    sys.path.insert(0, str(HERE))
    _script(sys.argv[1], Path(sys.argv[2]))
