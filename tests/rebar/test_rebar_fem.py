"""Rebar through the fem Newton (``[rebar]`` case section), on 1 and 2 ranks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import fem_checks
import numpy as np
import pytest

from qfwall.cases.config import CaseError

CHECKS = Path(__file__).with_name("fem_checks.py")


@pytest.mark.parametrize("name", sorted(fem_checks.CHECKS))
def test_fem_serial(name):
    fem_checks.CHECKS[name]()


@pytest.mark.mpi
def test_fem_two_ranks():
    r = subprocess.run(["mpirun", "-n", "2", sys.executable, str(CHECKS)],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    for name in fem_checks.CHECKS:
        assert f"{name}: ok" in r.stdout


def test_outputs_and_checkpoint(tmp_path):
    """ParaView output of N / eps_p on the rebar submesh; checkpoint-restore round trip."""
    from qfwall.cases.run import run_case

    F = 620e6 * fem_checks.A
    case = fem_checks.box_case("timoshenko", [F, 0.0, 0.0], [0.0, 1.0], 0.5)
    case["output"].update(fields=True, checkpoint_every=1)
    drv = run_case(case, tmp_path / "out")
    cp = drv.couplings[0]
    N = cp.output_fields()["N"].x.array
    assert abs(N.max() / F - 1) < 1e-8 and abs(N.min() / F - 1) < 1e-8
    assert (cp.output_fields()["eps_p"].x.array > 0).all()
    files = sorted(p.name for p in (tmp_path / "out").rglob("*.xdmf"))
    assert files, "no XDMF written"
    data = cp.checkpoint()
    for bars in cp.bars:
        bars.p[...] = 0.0
    cp.restore(data)
    assert np.array_equal(cp.bars[0].p, data["0_p"])
    with pytest.raises(ValueError, match="shape"):
        cp.restore({k: v[:1] for k, v in data.items()})


def test_case_errors():
    base = fem_checks.box_case("timoshenko", [1.0, 0.0, 0.0], [0.0, 1.0], 1.0)
    from qfwall.cases.run import run_case

    bad = {**base, "rebar": {**base["rebar"], "families": {"bar": {
        **base["rebar"]["families"]["bar"], "diameter": 0.0}}}}
    with pytest.raises(CaseError, match="diameter"):
        run_case(bad, None)
    bad = {**base, "rebar": {**base["rebar"], "families": {"bar": {
        **base["rebar"]["families"]["bar"], "segments": [[0, 0, 0, 1, 0]]}}}}
    with pytest.raises(CaseError, match="segment"):
        run_case(bad, None)
    bad = {**base, "rebar": {**base["rebar"], "families": {"bar": {
        **base["rebar"]["families"]["bar"], "steel": "S500"}}}}
    with pytest.raises(CaseError, match="S500"):
        run_case(bad, None)
    with pytest.raises(CaseError, match="element"):
        fem_checks.resolve_case({"mesh": {"kind": "box", "length": [1, 1, 1]},
                                 "rebar": {"element": "beam"}})


@pytest.mark.parametrize("element", ["truss", "timoshenko"])
def test_secant_newton_keeps_the_elastic_steel_matrix(element):
    """System -> coupling plumbing of ``rebar.secant_steel``: with the concrete's secant Newton
    matrix a yielding bar is assembled with E (initial stiffness: a linear fixed point, here at
    the rate 1 - (k_c + Et A/L) / (k_c + E A/L) ~ 0.5 with the concrete as stiff as the bar),
    with ``tangent`` with Et (Newton on the steel: a few iterations), with ``secant`` with the
    incremental secant of the step: Et once the bar yields from the start of the step (as
    Newton), between Et and E in the step where it starts to yield. The equilibria are the
    same (the residual does not depend on the matrix)."""
    from qfwall.cases.run import run_case

    Ec = fem_checks.ST.E * fem_checks.A / 0.04  # k_c = E_c A_c / L = E A / L (A_c = 0.04 m^2)
    F = 2 * 620e6 * fem_checks.A  # the bar carries about half: well past fy
    runs = {}
    for steel in ("elastic", "tangent", "secant"):
        case = fem_checks.box_case(element, [F, 0.0, 0.0], [0.0, 1.0, 2.0], 0.25)
        case["materials"]["soft"]["E"] = Ec
        case["solver"].update(tangent="secant", secant_max_iterations=400)
        case["rebar"]["secant_steel"] = steel
        drv = run_case(case, None)
        assert drv.rows[-1]["load_factor"] == pytest.approx(2.0) and drv.cuts_total == 0
        assert drv.rows[4]["w_steel_dissipation"] > 0  # the bar yields from step 4 on
        runs[steel] = drv.rows
    el, tg, sc = runs["elastic"], runs["tangent"], runs["secant"]
    for row in (el[-1], sc[-1]):
        assert row["u_tip_x"] == pytest.approx(tg[-1]["u_tip_x"], rel=1e-7)
    its = {k: [r["newton_iterations"] for r in rows[6:]] for k, rows in runs.items()}
    assert min(its["elastic"]) > 50 and max(its["tangent"]) <= 3  # steps 6-8: yielding on
    assert its["secant"] == its["tangent"]


def test_bar_elements_in_canonical_order_and_restore_checks_it():
    """Every bar element runs from its lexicographically smaller end (x, then y, then z) to
    the larger one, whatever the mesh's vertex numbering: the fibre state (per Gauss point
    along a -> b, per fibre of the a -> b frame) then means the same on every partition. A
    checkpoint without the orientation keys (older runs) or with an element reversed is
    refused instead of restored into mirrored fibres."""
    from qfwall.cases.run import run_case
    from qfwall.rebar.embed import canonical_order

    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 2.0, 0.0], [1.0, 2.0, -1.0]])
    verts = np.array([[1, 0], [1, 2], [3, 2], [2, 3]])
    v, un = canonical_order(verts, verts, x)
    assert np.array_equal(v, [[0, 1], [1, 2], [3, 2], [3, 2]]) and np.array_equal(un, v)

    case = fem_checks.box_case("timoshenko", [620e6 * fem_checks.A, 0.0, 0.0], [0.0, 1.0], 0.5)
    cp = run_case(case, None).couplings[0]
    for bars in cp.bars:
        d = bars.X[:, 1] - bars.X[:, 0]
        first = np.argmax(d != 0.0, axis=1)
        assert (d[np.arange(bars.n), first] > 0.0).all()
    data = cp.checkpoint()
    cp.restore(data)  # round trip
    with pytest.raises(ValueError, match="orientation"):
        cp.restore({k: v for k, v in data.items() if not k.endswith("_key_a")})
    rev = dict(data)
    rev["0_key_a"] = data["0_key_a"].copy()
    rev["0_key_a"][0] += 1
    with pytest.raises(ValueError, match="reversed"):
        cp.restore(rev)
    with pytest.raises(ValueError, match="committed fibre strains"):
        cp.restore({k: v for k, v in data.items() if not k.endswith("_eps")})


def test_secant_steel_retry_uses_its_matrix_only_after_a_failed_attempt():
    """``rebar.secant_steel_retry``: the driver flags the attempts of a load step that follow
    a failed one (``Coupling.retry``), cleared at the commit. With ``secant`` first and
    ``elastic`` on retries, the step whose first attempt is forced to fail is redone (half
    the increment) with the elastic steel matrix, slow as the elastic run, and the next step
    is back to the secant one (Newton-like once the bar yields); the equilibria are those of
    a run without the retry matrix."""
    from qfwall.cases.run import build_driver

    F = 2 * 620e6 * fem_checks.A
    rows, flags = {}, {}
    for retry in ("", "elastic"):
        case = fem_checks.box_case("truss", [F, 0.0, 0.0], [0.0, 1.0, 2.0], 0.25)
        case["materials"]["soft"]["E"] = fem_checks.ST.E * fem_checks.A / 0.04
        case["solver"].update(tangent="secant", secant_max_iterations=400)
        case["rebar"].update(secant_steel="secant", secant_steel_retry=retry)
        d = build_driver(case, None)
        failed, seen = [False], []

        def hook(it, d=d, failed=failed, seen=seen):
            seen.append((len(d.rows), d.couplings[0].retry))
            if len(d.rows) == 7 and it == 1 and not failed[0]:
                failed[0] = True
                return True
            return False

        d.newton.fail_hook = hook
        d.run()
        rows[retry], flags[retry] = d.rows, seen
        assert d.cuts_total == 1 and d.rows[-1]["load_factor"] == pytest.approx(2.0)
    for seen in flags.values():
        assert {r for n, r in seen if n != 7} == {False}  # cleared by every commit
        assert [r for n, r in seen if n == 7][-1] is True  # the redo of step 7
    its = {k: [r["newton_iterations"] for r in v] for k, v in rows.items()}
    assert its["elastic"][7] > 50 and its[""][7] <= 3
    assert its["elastic"][8:] == its[""][8:] and max(its[""][8:]) <= 3
    assert rows["elastic"][-1]["u_tip_x"] == pytest.approx(rows[""][-1]["u_tip_x"], rel=1e-7)
    with pytest.raises(CaseError, match="secant_steel_retry"):
        fem_checks.resolve_case({**case, "rebar": {**case["rebar"],
                                                   "secant_steel_retry": "initial"}})
