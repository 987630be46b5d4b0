"""IMPL-EX steps (solver.tangent = "implex") on the bar through its peak: each step is a
linear problem (one solve), the stress work equals the work of the prescribed end
displacement, the curve converges to the implicit Newton one as the step shrinks, the
same curve on 1 and 2 ranks, and indirect control is refused with a message.

Also a script: ``[mpirun -n N] python3 tests/fem/test_implex_bar.py OUT.json``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import bar_case, run_script  # at import: the tests' conftest modules share one name

from qfwall.cases.config import CaseError
from qfwall.cases.run import build_driver

U_END = 2.5e-4  # m at load factor 1 (demos/bar_tension.toml)


def _sets(inc: float, tangent: str) -> list[str]:
    return ["output.png=false", "output.fields=false", f"loading.increment={inc}",
            f"loading.max_increment={inc}", "loading.stop_fraction=0",
            "loading.max_damage_increment=0", "solver.rtol=1e-9", f"solver.tangent={tangent}"]


def _run(inc: float, tangent: str, more: list[str] | None = None):
    d = build_driver(bar_case(_sets(inc, tangent) + (more or [])), None)
    d.run()
    return d


def _at(d, levels) -> np.ndarray:
    by = {round(r["load_factor"], 9): r["reaction"] for r in d.rows}
    return np.array([by[round(x, 9)] for x in levels])


@pytest.fixture(scope="module")
def newton_ref():
    return _run(0.0025, "consistent")


def test_implex_steps_are_linear_and_balance_the_work(newton_ref):
    d = _run(0.01, "implex")
    rows = d.rows
    assert len(rows) == 101  # no cut: a linear problem per step
    # one solve per step (reported iterations = solves; rtol 1e-9 met after it)
    assert all(r["newton_iterations"] == 1 for r in rows[1:])
    R = np.array([r["reaction"] for r in rows])
    lam = np.array([r["load_factor"] for r in rows])
    assert R.max() > 10 * R[-1] > 0.0  # through the peak, far into the softening
    work = np.concatenate([[0.0], np.cumsum(0.5 * (R[1:] + R[:-1]) * np.diff(lam) * U_END)])
    w_ext = np.array([r["w_ext_total"] for r in rows])
    np.testing.assert_allclose(w_ext, work, rtol=1e-6, atol=1e-9 * work[-1])
    # dissipated + stored: damage dissipation below the work, and most of it at the end
    assert 0.5 * work[-1] < rows[-1]["w_D_total"] < work[-1]


@pytest.mark.parametrize("rho_max,bound", [(0.0, 0.05), (1.0, 2e-3)])
def test_implex_curve_converges_to_the_newton_curve(newton_ref, rho_max, bound):
    """Before the peak (elastic) the curves coincide; on the softening branch the distance
    to the implicit curve shrinks with the step, with lagged (rho_max = 0) and linearly
    extrapolated (rho_max = 1) damage."""
    ref_peak = max(r["reaction"] for r in newton_ref.rows)
    soft = np.arange(0.2, 1.0001, 0.1)
    errs, peaks = [], []
    for inc in (0.01, 0.005, 0.0025):
        d = _run(inc, "implex", [f"solver.implex_rho_max={rho_max}"])
        np.testing.assert_allclose(_at(d, [0.01, 0.02]), _at(newton_ref, [0.01, 0.02]),
                                   rtol=1e-8)
        errs.append(np.abs(_at(d, soft) - _at(newton_ref, soft)).max() / ref_peak)
        peaks.append(max(r["reaction"] for r in d.rows))
    errs = np.array(errs)
    assert errs[-1] < bound, errs
    assert np.all(errs[:-1] / errs[1:] > 1.6), errs
    # measured (0.01 / 0.005 / 0.0025): rho_max 0: 0.68 / 0.14 / 0.037; rho_max 1: 0.037 /
    # 0.0035 / 0.0005. The peak overshoots the implicit one (the damage lags or is
    # extrapolated from the elastic side) and comes closer with every halving
    gaps = np.array(peaks) - ref_peak
    assert np.all(gaps > 0.0) and np.all(np.diff(gaps) < 0.0), (peaks, ref_peak)


def test_implex_needs_load_control():
    with pytest.raises(CaseError, match="loading.control"):
        bar_case(_sets(0.01, "implex") + ["loading.control=indirect", "loading.monitor=u_end"])


def _script(out: Path) -> None:
    from mpi4py import MPI

    d = _run(0.01, "implex", ["loading.history=[0.0, 0.4]", "solver.reuse_maxit=20"])
    if MPI.COMM_WORLD.rank == 0:
        out.write_text(json.dumps({"rows": d.rows}))


def _run_ranks(tmp_path: Path, n: int) -> dict:
    return run_script(__file__, tmp_path / f"np{n}.json", n)


@pytest.mark.mpi
def test_implex_same_curve_on_one_and_two_ranks(tmp_path):
    """Extrapolation is per point and the increment ratio global: same steps, reactions and
    damage energy on 1 and 2 ranks (factor reuse by GMRES included)."""
    a, b = _run_ranks(tmp_path, 1), _run_ranks(tmp_path, 2)
    assert [r["load_factor"] for r in a["rows"]] == [r["load_factor"] for r in b["rows"]]
    peak = max(r["reaction"] for r in a["rows"])
    assert a["rows"][-1]["reaction"] < 0.5 * peak
    for x, y in zip(a["rows"], b["rows"], strict=True):
        assert y["reaction"] == pytest.approx(x["reaction"], abs=1e-7 * peak)
        assert y["w_D_total"] == pytest.approx(x["w_D_total"], rel=1e-7, abs=1e-12)


if __name__ == "__main__":
    _script(Path(sys.argv[1]))
