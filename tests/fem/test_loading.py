"""Loading: indirect control through a snap-back, cyclic histories, iterative linear solvers."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import bar_case

FAST = ["output.png=false", "output.fields=false"]


def test_indirect_control_passes_snap_back(run):
    """A 2 m bar stores more elastic energy than the crack band can dissipate
    (L ft^2 / 2E = 300 J/m^2 > G_F = 100 J/m^2): the end displacement must decrease after the
    peak (snap-back). Controlling the band opening traces it."""
    case = bar_case(FAST + [
        "mesh.length=[2.0, 0.04, 0.04]", "mesh.regions.weak.box=[1.003, 0, 0, 1.003, 0.04, 0.04]",
        "loading.control=indirect", "loading.monitor=opening",
        "loading.history=[0.0, 1.2e-4]", "loading.increment=5e-7", "loading.max_increment=4e-6",
        "loading.stop_fraction=0.02", "loading.min_increment=1e-10",
    ], extra={"monitors": [{"name": "u_end", "kind": "point", "point": [2.0, 0.02, 0.02]},
                           {"name": "opening", "kind": "relative", "point": [1.02, 0.0, 0.0],
                            "point2": [1.0, 0.0, 0.0]}]},
        edit=lambda data: data["dirichlet"][3].update(value=1e-3))
    d = run(case)
    u = np.array([r["u_end"] for r in d.rows])
    R = np.array([r["reaction"] for r in d.rows])
    w = np.array([r["opening"] for r in d.rows])
    k = int(np.argmax(R))
    assert np.all(np.diff(w) > 0)  # the controlled quantity increases monotonically
    assert u[k + 1:].min() < 0.8 * u[k]  # snap-back: the end comes back after the peak
    assert R[-1] < 0.05 * R[k]  # and the softening is traced to the end
    np.testing.assert_allclose([r["control"] for r in d.rows], w, rtol=1e-9, atol=1e-15)
    assert d.rows[-1]["w_D_total"] == pytest.approx(100.0 * 0.04**2, rel=0.25)


def test_cyclic_history_unloads_elastically(run):
    """History [0, 0.15, 0, 0.3, 0, -0.05]: without closure the unloading is secant (back to
    zero force at zero displacement) and dissipates no damage energy."""
    d = run(bar_case(FAST + ["loading.history=[0.0, 0.15, 0.0, 0.3, 0.0, -0.05]",
                             "loading.stop_fraction=0.0"]))
    lam = np.array([r["load_factor"] for r in d.rows])
    R = np.array([r["reaction"] for r in d.rows])
    wD = np.array([r["w_D_total"] for r in d.rows])
    peak = R.max()
    at_zero = np.flatnonzero(np.isclose(lam, 0.0))[1:]
    assert at_zero.size == 2
    assert np.abs(R[at_zero]).max() < 1e-6 * peak
    unloading = np.flatnonzero(np.diff(lam) < 0)
    assert np.all(np.diff(wD) >= -1e-15)
    np.testing.assert_allclose(wD[unloading + 1], wD[unloading], rtol=1e-12, atol=1e-14)
    assert R[-1] < 0  # compression at the end of the alternated part
    for p in np.flatnonzero(np.diff(np.sign(np.diff(lam))) != 0) + 1:  # every vertex is hit
        assert lam[p] in (0.15, 0.0, 0.3)


@pytest.mark.parametrize("linear", ["gmres-gamg", "hypre"])
def test_iterative_solvers_match_mumps(run, linear):
    opts = FAST + ["loading.max_steps=8", "solver.krylov_rtol=1e-12"]
    ref = run(bar_case(opts))
    it = run(bar_case(opts + [f"solver.linear={linear}"]))
    peak = max(r["reaction"] for r in ref.rows)
    assert [r["load_factor"] for r in it.rows] == [r["load_factor"] for r in ref.rows]
    for a, b in zip(ref.rows, it.rows, strict=True):
        assert b["reaction"] == pytest.approx(a["reaction"], abs=1e-6 * peak)


def test_line_search_reaches_the_same_equilibria(run):
    opts = FAST + ["loading.max_steps=14", "solver.rtol=1e-10"]
    ref = run(bar_case(opts))
    ls = run(bar_case(opts + ["solver.line_search=true"]))
    peak = max(r["reaction"] for r in ref.rows)
    a = {round(r["load_factor"], 12): r["reaction"] for r in ref.rows}
    b = {round(r["load_factor"], 12): r["reaction"] for r in ls.rows}
    common = sorted(set(a) & set(b))
    assert len(common) >= 8 and max(common) > 0.1  # beyond the peak (lambda ~ 0.076)
    for lam in common:
        assert b[lam] == pytest.approx(a[lam], abs=1e-6 * peak)
