"""bar_tension demo: Newton rates, energy objectivity, step cutting, restart, ParaView files."""

from __future__ import annotations

import csv
import subprocess
import sys

import h5py
import numpy as np
import pytest
from conftest import DEMO, ROOT, bar_case

from qfwall.cases.run import build_driver
from qfwall.material import layout as L

FAST = ["output.png=false"]


def _curves(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def test_quadratic_newton_rates_in_softening(run):
    case = bar_case(FAST + ["solver.rtol=1e-13", "solver.atol=1e-11", "output.fields=false",
                            "loading.max_steps=24", "loading.increment=0.005",
                            "loading.max_increment=0.005", "loading.grow=1.0"])
    d = run(case)
    R = np.array([r["reaction"] for r in d.rows])
    wD = np.array([r["w_D_total"] for r in d.rows])
    soft = [k for k in range(2, len(d.rows)) if R[k] < R[k - 1] and wD[k] > wD[k - 1]]
    assert len(soft) >= 3, "the run must reach the softening branch"
    checked = 0
    for k in soft:
        res = np.array(d.newton.history[k][1:])  # iteration 0 is the previous equilibrium
        res = res[res > 1e3 * case["solver"]["atol"]]
        if res.size < 3:
            continue
        rates = np.log(res[2:] / res[1:-1]) / np.log(res[1:-1] / res[:-2])
        assert rates[-1] > 1.8, (k, res, rates)
        checked += 1
    assert checked >= 3


def test_energy_objectivity(run):
    """Damage energy at h and h/2 within 10 % (and close to G_F x cross-section)."""
    wd = []
    for size in (0.02, 0.01):
        d = run(bar_case(FAST + [f"mesh.size={size}", "output.fields=false"]))
        wd.append(d.rows[-1]["w_D_total"])
        assert abs(d.rows[-1]["reaction"]) < 0.01 * max(abs(r["reaction"]) for r in d.rows)
    G_F, area = 100.0, 0.04 * 0.04
    assert abs(wd[0] - wd[1]) / wd[1] < 0.10, wd
    assert 0.9 * G_F * area < wd[1] < 1.25 * G_F * area, wd


def test_failed_step_is_cut_and_state_unchanged(run, tmp_path):
    """A forced failure in step 5: state reverted to the committed one, step cut, same curve."""
    ref = run(bar_case(FAST + ["output.fields=false", "loading.max_steps=12"]))
    d = build_driver(bar_case(FAST + ["output.fields=false", "loading.max_steps=12"]), tmp_path)
    before = []

    def hook(it):
        if it == 0:  # start of an attempt: the committed state the attempt starts from
            before.append(d.p.state.state.copy())
        elif it == 2 and len(before) == 6:  # 6th attempt = step 5 (step 0 is the prestress)
            before.append(d.p.state.trial.copy())  # the trial state had moved on
            return True
        return False

    d.newton.fail_hook = hook
    d.run()
    d.log.close()
    failed_trial = before.pop(6)
    # attempt 7 (the retry of step 5) starts from exactly the state attempt 6 started from
    np.testing.assert_array_equal(before[5], before[6])
    assert np.abs(failed_trial - before[5]).max() > 0
    log = (tmp_path / "log.txt").read_text()
    assert "step 5: not converged (forced failure" in log and "cut 1" in log
    assert d.rows[5]["cuts"] >= 1
    c_ref = {round(r["load_factor"], 12): r["reaction"] for r in ref.rows}
    c_cut = {round(r["load_factor"], 12): r["reaction"] for r in d.rows}
    common = sorted(set(c_ref) & set(c_cut))
    assert len(common) >= 5
    peak = max(abs(v) for v in c_ref.values())
    for lam in common:
        assert c_cut[lam] == pytest.approx(c_ref[lam], abs=1e-6 * peak)


def test_restart_reproduces_curve(run, tmp_path):
    full = run(bar_case(FAST + ["output.fields=false"]), tmp_path / "full")
    part = bar_case(FAST + ["output.fields=false", "output.checkpoint_every=5",
                            "loading.max_steps=12"])
    run(part, tmp_path / "cut")
    assert len(_curves(tmp_path / "cut" / "curves.csv")["step"]) == 13
    rest = bar_case(FAST + ["output.fields=false", "output.checkpoint_every=5"])
    run(rest, tmp_path / "cut", restart=True)
    a = _curves(tmp_path / "full" / "curves.csv")
    b = _curves(tmp_path / "cut" / "curves.csv")
    assert len(a["step"]) == len(b["step"]) == len(full.rows)
    for k in ("load_factor", "reaction", "w_D_total", "u_end"):
        np.testing.assert_allclose(b[k], a[k], rtol=1e-9, atol=1e-12 * np.abs(a[k]).max())


def test_paraview_files_hold_fields(run, tmp_path):
    d = run(bar_case(["output.png=true"]), tmp_path)
    assert (tmp_path / "curve.png").stat().st_size > 1000
    xdmf = (tmp_path / "fields.xdmf").read_text()
    for name in ("u", "D", "theta", "eps_f", "eps_f_max", "eps", "sig", "crack_opening", "h",
                 "eps0", "B0"):
        assert f'Name="{name}"' in xdmf
    q = d.p.state
    with h5py.File(tmp_path / "fields.h5", "r") as f:
        times = sorted(f["Function/D"].keys(), key=float)
        assert len(times) == len(d.rows)
        last = times[-1]
        D = f[f"Function/D/{last}"][:].ravel()
        h = f[f"Function/h/{last}"][:].ravel()
        eps0 = f[f"Function/eps0/{last}"][:].ravel()
        u = f[f"Function/u/{last}"][:]
        geo = f["Mesh/mesh/geometry"][:]
        sig = f[f"Function/sig/{last}"][:]
    np.testing.assert_allclose(h, 0.02, rtol=1e-12)
    assert set(np.round(eps0 / 1e-4, 12)) == {1.0, 0.95}
    # the crack band: the weak layer is (nearly) fully damaged, the rest undamaged
    weak = eps0 < 0.99e-4
    assert D[weak].min() > 0.9 and D[~weak].max() < 1e-6
    np.testing.assert_allclose(D.mean(), q.cell_average(q.state[:, L.D]).mean(), rtol=1e-12)
    # displacement: the loaded end moved by value x load factor
    end = np.isclose(geo[:, 0], 0.2)
    lam = d.rows[-1]["load_factor"]
    np.testing.assert_allclose(u[end, 0], 2.5e-4 * lam, rtol=1e-10)
    # uniaxial stress resultant: sig_xx x area = reaction (cells of one cross-section)
    assert sig.shape[1] == 9
    assert np.mean(sig[:, 0]) * 0.04 * 0.04 == pytest.approx(d.rows[-1]["reaction"], rel=1e-6)


def test_cli_runs_demo_and_rejects_unknown_keys(tmp_path):
    cmd = [sys.executable, "-m", "qfwall", "run", str(DEMO), "--out", str(tmp_path / "o"),
           "--set", "mesh.size=0.04", "--set", "output.fields=false"]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "timers (s, this rank): strain" in r.stdout
    assert (tmp_path / "o" / "case.toml").is_file()
    bad = subprocess.run(cmd[:-2] + ["--set", "solver.tolerance=1"], cwd=ROOT,
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "solver.tolerance" in bad.stderr and "rtol" in bad.stderr
    keys = subprocess.run([sys.executable, "-m", "qfwall", "run", "--keys"], cwd=ROOT,
                          capture_output=True, text=True)
    assert "`loading.history`" in keys.stdout and "[mesh] kind = 'box'" in keys.stdout


def test_energy_balance(run):
    """Work of the reaction (trapezoid) = internal work w_ext_total; the damage energy (a
    trapezoid rule on 1/2 eps:C:eps dD at points, spec §3) stays below it up to the rule's
    step-size error (small steps here)."""
    d = run(bar_case(FAST + ["output.fields=false", "loading.max_increment=0.004"]))
    lam = np.array([r["load_factor"] for r in d.rows])
    R = np.array([r["reaction"] for r in d.rows])
    u = 2.5e-4 * lam
    work = np.concatenate([[0.0], np.cumsum(0.5 * (R[1:] + R[:-1]) * np.diff(u))])
    w_ext = np.array([r["w_ext_total"] for r in d.rows])
    w_D = np.array([r["w_D_total"] for r in d.rows])
    np.testing.assert_allclose(w_ext, work, rtol=1e-6, atol=1e-9 * work.max())
    assert np.all(w_D <= w_ext * 1.002 + 1e-12), np.max(w_D / np.maximum(w_ext, 1e-30))
    # at the end the work is dissipated or stored: the stored (damaged-elastic) energy is
    # 1/2 R u (secant unloading to the origin; 1 % of the peak force remains)
    stored = 0.5 * R[-1] * u[-1]
    assert abs(w_D[-1] + stored - w_ext[-1]) <= 0.01 * w_ext[-1], (w_D[-1], stored, w_ext[-1])


def test_step_back_after_a_dead_end(run, tmp_path):
    """loading.max_step_backs: step 7 fails with every increment (forced), so the driver goes
    back to the state of step 5 exactly, abandons step 6 (its row leaves curves.csv) and
    redoes it with a quarter of its increment; the run goes on along the same curve."""
    sets = FAST + ["output.fields=false", "loading.max_steps=14"]
    ref = run(bar_case(sets))
    d = build_driver(bar_case(sets + ["loading.max_step_backs=1"]), tmp_path)
    starts = []

    def hook(it):
        if it == 0:
            starts.append((len(d.rows), d.step_backs, d.p.state.state.copy()))
        return len(d.rows) == 7 and d.step_backs == 0  # every attempt of step 7

    d.newton.fail_hook = hook
    d.run()
    d.log.close()
    assert d.step_backs == 1
    steps = [r["step"] for r in d.rows]
    assert 6 not in steps and steps[:6] == list(range(6)) and steps[6] == 7
    assert np.all(np.diff(steps) > 0)
    assert list(_curves(tmp_path / "curves.csv")["step"]) == steps
    first6 = next(s for n, b, s in starts if n == 6 and b == 0)
    redo = next(s for n, b, s in starts if n == 6 and b == 1)
    np.testing.assert_array_equal(first6, redo)
    assert "back 1 step to the state of step 5" in (tmp_path / "log.txt").read_text()
    lam0 = np.array([r["load_factor"] for r in ref.rows])
    R0 = np.array([r["reaction"] for r in ref.rows])
    k = int(np.argmax(np.abs(R0)))
    lam = np.array([r["load_factor"] for r in d.rows])
    R = np.array([r["reaction"] for r in d.rows])
    pre = lam <= lam0[k]
    np.testing.assert_allclose(R[pre], np.interp(lam[pre], lam0[: k + 1], R0[: k + 1]),
                               rtol=0, atol=2e-3 * abs(R0[k]))


def test_deeper_step_back_when_the_redo_fails_again(run, tmp_path):
    """loading.step_back_depth: step 7 fails (forced) until two step backs are spent. The
    first goes back one step (to step 5); its redo commits and the next step fails again
    before the run got past the failure, so the second goes back two steps (to step 4),
    starts from that state exactly, and the run goes on along the same curve."""
    sets = FAST + ["output.fields=false", "loading.max_steps=14"]
    ref = run(bar_case(sets))
    d = build_driver(bar_case(sets + ["loading.max_step_backs=4",
                                      "loading.step_back_depth=3"]), tmp_path)
    starts = []

    def hook(it):
        if it == 0:
            starts.append((len(d.rows), d.step_backs, d.p.state.state.copy()))
        return len(d.rows) == 7 and d.step_backs < 2

    d.newton.fail_hook = hook
    d.run()
    d.log.close()
    assert d.step_backs == 2
    log = (tmp_path / "log.txt").read_text()
    assert "back 1 step to the state of step 5" in log
    assert "back 2 steps to the state of step 4" in log
    steps = [r["step"] for r in d.rows]
    assert steps[:5] == list(range(5)) and np.all(np.diff(steps) > 0)
    assert list(_curves(tmp_path / "curves.csv")["step"]) == steps
    first5 = next(s for n, b, s in starts if n == 5 and b == 0)
    redo5 = next(s for n, b, s in starts if n == 5 and b == 2)
    np.testing.assert_array_equal(first5, redo5)
    lam0 = np.array([r["load_factor"] for r in ref.rows])
    R0 = np.array([r["reaction"] for r in ref.rows])
    k = int(np.argmax(np.abs(R0)))
    lam = np.array([r["load_factor"] for r in d.rows])
    R = np.array([r["reaction"] for r in d.rows])
    pre = lam <= lam0[k]
    np.testing.assert_allclose(R[pre], np.interp(lam[pre], lam0[: k + 1], R0[: k + 1]),
                               rtol=0, atol=2e-3 * abs(R0[k]))


def test_step_backs_stop_at_the_smallest_increment(tmp_path):
    """A dead end that no step back passes (step 7 fails whatever the state): each redo
    quarters the increment, and the run fails with a message once the next one would be
    below loading.min_increment, not after max_step_backs redos of ever smaller steps."""
    from qfwall.fem.driver import RunFailed

    d = build_driver(bar_case(FAST + ["output.fields=false", "loading.max_steps=14",
                                      "loading.max_step_backs=40",
                                      "loading.min_increment=1e-4"]), tmp_path)
    d.newton.fail_hook = lambda it: len(d.rows) == 7
    with pytest.raises(RunFailed, match="no step back is left.*min_increment"):
        d.run()
    d.log.close()
    # increments from 0.01 grown to <= 0.03: quartered, at most 5 redos stay above 1e-4
    assert 1 <= d.step_backs <= 5
