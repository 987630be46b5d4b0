"""Loading: indirect control through a snap-back, cyclic histories, iterative linear solvers."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from conftest import bar_case

from qfwall.cases.run import run_case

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


# --- indirect control with load-level targets -----------------------------------------------
def _force_bar(sets: list[str], length: float = 0.2, monitor: str = "u_end") -> dict:
    """The bar pulled by a traction of 1 MPa per unit load factor on xmax (instead of the
    prescribed end displacement), indirect control on ``monitor``."""
    weak = 0.5 * length + 0.003

    def edit(data):
        data["dirichlet"].pop(3)
        data["tractions"] = [{"boundary": "xmax", "traction": [1e6, 0.0, 0.0]}]
        data["monitors"] = [{"name": "u_end", "kind": "point",
                             "point": [length, 0.02, 0.02]},
                            {"name": "opening", "kind": "relative",
                             "point": [weak + 0.017, 0.0, 0.0], "point2": [weak - 0.003, 0, 0]}]

    return bar_case(FAST + [f"mesh.length=[{length}, 0.04, 0.04]",
                            f"mesh.regions.weak.box=[{weak}, 0, 0, {weak}, 0.04, 0.04]",
                            "loading.control=indirect", f"loading.monitor={monitor}",
                            "loading.reaction_boundary=xmin", "loading.min_increment=1e-12",
                            *sets], edit=edit)


def _curve(d, x: str = "control") -> tuple[np.ndarray, np.ndarray]:
    return (np.array([r[x] for r in d.rows]), np.array([r["load_factor"] for r in d.rows]))


@pytest.fixture(scope="module")
def plain_indirect():
    """The force-loaded softening bar under plain indirect control of u_end to 2e-4 m."""
    return run_case(_force_bar(["loading.history=[0.0, 2e-4]", "loading.increment=1e-6",
                                "loading.max_increment=4e-6", "loading.stop_fraction=0.05"]),
                    None)


def test_load_targets_beyond_the_peak_equal_plain_indirect(plain_indirect):
    """A level above the peak is never reached: with the same monitor increments every row
    equals plain indirect control (the monitor only advances), and the limit point is
    reported at the peak."""
    d = run_case(_force_bar(["loading.targets=load", "loading.history=[0.0, 10.0]",
                             "loading.increment=1e-6", "loading.max_increment=4e-6",
                             "loading.stop_fraction=0.05"]), None)
    (c0, l0), (c1, l1) = _curve(plain_indirect), _curve(d)
    assert l1.max() < 10.0 and c1.size == c0.size
    np.testing.assert_allclose(c1, c0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(l1, l0, rtol=1e-9, atol=1e-9 * l0.max())
    k = int(np.argmax(l1))
    assert [s for s, _, _ in d.limit_points] == [int(d.rows[k]["step"])]
    # the traction is applied: global equilibrium (reaction on xmin = -lambda x 1 MPa x A)
    R = np.array([r["reaction"] for r in d.rows])
    np.testing.assert_allclose(R, -1e6 * 0.04**2 * l1, rtol=1e-6, atol=1e-3)


@pytest.mark.parametrize("tangent", ["consistent", "secant", "auto"])
def test_load_targets_land_exactly_on_the_levels(plain_indirect, tangent):
    """Cycles to 50 % and 90 % of the peak: every vertex is hit exactly (landing step under
    load control), the loading branches lie on the plain indirect curve, and without closure
    the unloading is secant (u_end back to 0 at lambda = 0, no damage dissipated); with the
    consistent, secant and auto Newton matrices."""
    c0, l0 = _curve(plain_indirect)
    k = int(np.argmax(l0))
    peak = l0[k]
    lv = [round(0.5 * peak, 6), round(0.9 * peak, 6)]
    d = run_case(_force_bar(["loading.targets=load", f"loading.history=[0.0, {lv[0]}, 0.0, "
                             f"{lv[1]}, 0.0]", "loading.increment=2e-6",
                             "loading.max_increment=8e-6", "loading.stop_fraction=0.0",
                             f"solver.tangent={tangent}"]), None)
    c, lam = _curve(d)
    wD = np.array([r["w_D_total"] for r in d.rows])
    turns = [i for i in range(1, lam.size - 1)
             if (lam[i] - lam[i - 1]) * (lam[i + 1] - lam[i]) < 0]
    assert [lam[i] for i in turns] == [lv[0], 0.0, lv[1]]  # exactly the levels
    assert lam[-1] == 0.0 and d.limit_points == []
    assert np.abs(c[[turns[1], -1]]).max() < 1e-6 * c.max()  # secant unloading to the origin
    unload = np.flatnonzero(np.diff(lam) < 0)
    np.testing.assert_allclose(wD[unload + 1], wD[unload], rtol=1e-10, atol=1e-14)
    # loading branches up to the first level: on the plain indirect curve
    first = slice(0, turns[0] + 1)
    ref = np.interp(c[first], c0[: k + 1], l0[: k + 1])
    np.testing.assert_allclose(lam[first], ref, rtol=0, atol=2e-3 * peak)


@pytest.mark.parametrize("at_limit", ["next", "stop"])
def test_load_targets_unreachable_level(plain_indirect, at_limit):
    """A level above the peak: the segment (next) or the run (stop) ends once lambda has
    dropped by limit_drop x the range; `next` then unloads to 0 exactly."""
    c0, l0 = _curve(plain_indirect)
    d = run_case(_force_bar(["loading.targets=load", "loading.history=[0.0, 10.0, 0.0]",
                             "loading.increment=1e-6", "loading.max_increment=4e-6",
                             f"loading.at_limit={at_limit}", "loading.limit_drop=0.2",
                             "loading.stop_fraction=0.0"]), None)
    c, lam = _curve(d)
    k = int(np.argmax(lam))
    assert lam[k] == pytest.approx(l0.max(), rel=1e-9) and len(d.limit_points) == 1
    i_end = k + int(np.argmax(np.diff(c[k:]) < 0)) if at_limit == "next" else lam.size - 1
    # ended at the first row 20 % below the peak
    assert lam[i_end] < 0.8 * lam[k] <= lam[k:i_end].min()
    if at_limit == "next":
        assert lam[-1] == 0.0 and np.all(np.diff(c[i_end:]) < 0)
    else:
        assert i_end == lam.size - 1


def test_load_targets_through_a_snap_back():
    """A 1 m force-loaded bar snaps back (L ft^2 / 2E = 135 J/m^2 > G_F, see the test above):
    controlling the crack opening with a force level above the peak traces the descending
    branch while u_end decreases; every row equals plain indirect control."""
    sets = ["loading.increment=5e-7", "loading.max_increment=4e-6",
            "loading.stop_fraction=0.05"]
    ref = run_case(_force_bar(sets + ["loading.history=[0.0, 1.2e-4]"], 1.0, "opening"), None)
    d = run_case(_force_bar(sets + ["loading.targets=load", "loading.history=[0.0, 10.0]"],
                            1.0, "opening"), None)
    (c0, l0), (c1, l1) = _curve(ref), _curve(d)
    np.testing.assert_allclose(c1, c0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(l1, l0, rtol=1e-9, atol=1e-9 * l0.max())
    u = np.array([r["u_end"] for r in d.rows])
    k = int(np.argmax(l1))
    assert u[k + 1:].min() < 0.8 * u[k] and np.all(np.diff(c1) > 0)


def test_load_first_follows_the_same_curve_through_the_peak(plain_indirect):
    """loading.load_first: steps under load control until that fails near the peak, then the
    monitor takes over past the limit point: every converged state lies on the plain
    indirect curve (same equilibria, other parametrisation), the peak is passed and most
    pre-peak steps are load-controlled (the monitor is only a result there)."""
    c0, l0 = _curve(plain_indirect)
    k = int(np.argmax(l0))
    peak = l0[k]
    d = run_case(_force_bar(["loading.targets=load", "loading.history=[0.0, 10.0]",
                             "loading.load_first=true", "loading.load_increment=0.05",
                             "loading.increment=1e-6", "loading.max_increment=4e-6",
                             "loading.stop_fraction=0.05", "solver.tangent=auto"]), None)
    c, lam = _curve(d)
    assert lam.max() == pytest.approx(peak, rel=2e-2)
    assert d.limit_points and lam[-1] < 0.5 * peak  # past the peak, down the softening branch
    pre = c <= c0[k]
    ref = np.interp(c[pre], c0[: k + 1], l0[: k + 1])
    # (1 % of the peak: linear interpolation of the reference across its curved top)
    np.testing.assert_allclose(lam[pre], ref, rtol=0, atol=1e-2 * peak)
    post = ~pre & (c <= c0[-1])
    ref = np.interp(c[post], c0[k:], l0[k:])
    np.testing.assert_allclose(lam[post], ref, rtol=0, atol=1e-2 * peak)
    # load-controlled first steps: lambda exactly 0.05, then + 1.5 x 0.05 (grow after fast steps)
    assert lam[1] == 0.05 and lam[2] == pytest.approx(0.125, rel=1e-12)


def test_load_retries_halve_under_load_control(plain_indirect, tmp_path):
    """loading.load_retries = 3: after a failed load-controlled attempt the step is tried
    again under load control with half the load increment (at most 3 times) before the monitor
    takes over; a step that needed a retry does not grow the increment; the converged states
    still lie on the plain indirect curve. (solver.max_iterations = 4 makes the large load
    steps fail.)"""
    d = run_case(_force_bar(["loading.targets=load", "loading.history=[0.0, 10.0]",
                             "loading.load_first=true", "loading.load_increment=0.2",
                             "loading.increment=1e-6", "loading.max_increment=4e-6",
                             "loading.stop_fraction=0.05", "solver.max_iterations=4",
                             "loading.load_retries=3", "output.residuals=true"] + FAST),
                 tmp_path / "run")
    attempts = [json.loads(line) for line in open(tmp_path / "run" / "residuals.jsonl")]
    lam_of = {r["step"]: r["load_factor"] for r in d.rows}
    retried = 0
    for step in sorted({a["step"] for a in attempts} - {0}):
        mine = [a for a in attempts if a["step"] == step]
        lead = []
        for a in mine:
            if a["control"] != "load":
                break
            lead.append(a)
        if not lead:
            continue
        assert len(lead) <= 4  # the first try and at most three retries
        start = lam_of[step - 1]
        dls = [a["lam"] - start for a in lead]
        np.testing.assert_allclose(dls[1:], np.array(dls[:-1]) / 2.0, rtol=1e-9)
        if len(lead) > 1 and lead[-1]["newton_converged"]:
            retried += 1
            nxt = [a for a in attempts if a["step"] == step + 1]
            if nxt and nxt[0]["control"] == "load" and step + 1 in lam_of:
                # no growth after a retry: the next step tries the same increment
                assert nxt[0]["lam"] - lam_of[step] == pytest.approx(dls[-1], rel=1e-9)
        if len(lead) < 4 and not lead[-1]["newton_converged"]:
            # the monitor before the 3 retries only when the halved increment falls below
            # 1e-3 x the segment's range (load control keeps failing there)
            assert dls[-1] / 2.0 < 1e-3 * 10.0
    assert retried >= 1
    c0, l0 = _curve(plain_indirect)
    k = int(np.argmax(l0))
    c, lam = _curve(d)
    pre = c <= c0[k]
    ref = np.interp(c[pre], c0[: k + 1], l0[: k + 1])
    np.testing.assert_allclose(lam[pre], ref, rtol=0, atol=1e-2 * l0[k])
    assert d.limit_points and lam.max() == pytest.approx(l0[k], rel=2e-2)


def test_load_control_first_again_above_the_limit_point():
    """Past a limit point the monitor alone controls; once lambda rises above the limit point
    again (a structure that hardens again: the h = 0.03 m wall after 1.87 MN) load control
    comes first again, from load_increment afresh, not from what the halvings near the limit
    point left (the driver's bookkeeping, on a stand-in for the solver)."""
    from types import SimpleNamespace

    from qfwall.fem.driver import Driver

    lc = {"at_limit": "follow", "limit_drop": 0.2, "load_first": True, "load_increment": 0.2,
          "max_load_increment": None, "load_retries": 0, "max_damage_increment": 0.0,
          "fast_iterations": 15, "grow": 1.5}
    targets: list[float] = []

    def step(target, ctrl, seg):
        targets.append(target)
        return SimpleNamespace(converged=True, iterations=2, lam=target, reason="")

    me = SimpleNamespace(lc=lc, log=lambda msg: None, limit_points=[], _step=step,
                         history=np.array([0.0, 10.0]), _step_no=1)
    sg = Driver._segment(me, 0.0, 0)
    assert Driver._load_first(me, sg, 0.0, 10.0, 1.0, None)[0].lam == 0.2
    Driver._track_limit(me, sg, 1, 0.0, 0.0, 3.0, 1e-5, 1.0)  # up to 3.0
    sg["dlam_load"] = 1e-3  # what failures at the limit point leave (< 1e-3 x the range)
    Driver._track_limit(me, sg, 2, 3.0, 1e-5, 2.9, 2e-5, 1.0)  # down: a limit point
    assert sg["in_limit"] and me.limit_points == [(1, 3.0, 1e-5)]
    assert Driver._load_first(me, sg, 2.9, 10.0, 1.0, None) is None  # the monitor alone
    Driver._track_limit(me, sg, 3, 2.9, 2e-5, 2.95, 3e-5, 1.0)  # up, still below 3.0
    assert sg["in_limit"] and Driver._load_first(me, sg, 2.95, 10.0, 1.0, None) is None
    Driver._track_limit(me, sg, 4, 2.95, 3e-5, 3.05, 4e-5, 1.0)  # above the limit point
    assert not sg["in_limit"]
    n = len(targets)
    res, last = Driver._load_first(me, sg, 3.05, 10.0, 1.0, None)
    assert targets[n:] == [pytest.approx(3.25, rel=1e-12)] and not last  # 3.05 + 0.2
    assert sg["dlam_load"] == pytest.approx(0.3)  # and grows after a fast step as before

#: the bar's weak layer with a random eps0: its four cells crack one after the other before
#: the peak, so a path parameter has something to follow there
RANDOM_WEAK = ["materials.weak.eps0_law=normal", "materials.weak.eps0_cv=0.15"]


@pytest.fixture(scope="module")
def random_ref():
    """The random-layer bar under plain indirect control of u_end (its opening curve is the
    reference of the path parameters)."""
    return run_case(_force_bar(RANDOM_WEAK + ["loading.stop_fraction=0.05",
                                              "loading.increment=5e-7",
                                              "loading.max_increment=4e-6",
                                              "loading.history=[0.0, 2e-4]"]), None)


def test_dissipation_path_through_the_peak(random_ref):
    """loading.monitor = "dissipation" (energy path parameter, Verhoosel et al. 2009): on a
    force-loaded bar whose weak layer has a random eps0 (cracking before the peak), load
    control up to where it fails, then the released energy tau advances by the increment:
    every state lies on the curve traced by controlling the crack opening, the peak is
    passed, and without closure or friction (a secant law) tau is the damage dissipation,
    ending at G_F x the section."""
    rnd = RANDOM_WEAK + ["loading.stop_fraction=0.05"]
    d = run_case(_force_bar(rnd + ["loading.targets=load", "loading.history=[0.0, 10.0]",
                                   "loading.load_first=true", "loading.load_increment=0.05",
                                   "loading.increment=2e-4", "loading.max_increment=2e-3"],
                            monitor="dissipation"), None)
    w0, l0 = _curve(random_ref, "opening")
    w, lam = _curve(d, "opening")
    tau = np.array([r["control"] for r in d.rows])
    wD = np.array([r["w_D_total"] for r in d.rows])
    peak = l0.max()
    assert np.all(np.diff(w0) > 0)
    inside = (w >= w0[0]) & (w <= w0[-1])
    np.testing.assert_allclose(lam[inside], np.interp(w[inside], w0, l0), rtol=0,
                               atol=1e-2 * peak)
    assert lam.max() == pytest.approx(peak, rel=1e-2)
    assert d.limit_points and lam[-1] < 0.1 * peak
    assert np.all(np.diff(tau) > -1e-12 * tau[-1])
    np.testing.assert_allclose(tau, wD, rtol=0, atol=0.02 * wD[-1])
    assert tau[-1] == pytest.approx(100.0 * 0.04**2, rel=0.03)  # G_F x A


def test_arc_length_path_through_the_peak(random_ref):
    """loading.monitor = "arc_length" (updated normal plane, Riks/Ramm): the same random bar
    as above, load control until it fails, then the projection of the displacements on the
    last increment advances: the states lie on the opening-controlled curve, the peak is
    passed and the crack band softens to the end (damage energy G_F x the section)."""
    rnd = RANDOM_WEAK + ["loading.stop_fraction=0.05"]
    d = run_case(_force_bar(rnd + ["loading.targets=load", "loading.history=[0.0, 10.0]",
                                   "loading.load_first=true", "loading.load_increment=0.2",
                                   "loading.increment=1e-7", "loading.max_increment=1e-6"],
                            monitor="arc_length"), None)
    w0, l0 = _curve(random_ref, "opening")
    w, lam = _curve(d, "opening")
    s = np.array([r["control"] for r in d.rows])
    peak = l0.max()
    inside = (w >= w0[0]) & (w <= w0[-1])
    # (2 %: near the peak the four cells of the weak layer soften one after the other, and
    # the large arc-length steps cross those turns by a slightly other sequence)
    np.testing.assert_allclose(lam[inside], np.interp(w[inside], w0, l0), rtol=0,
                               atol=2e-2 * peak)
    assert lam.max() == pytest.approx(peak, rel=1e-2)
    assert d.limit_points and lam[-1] < 0.1 * peak
    assert np.all(np.diff(s[1:]) > 0)  # the path parameter only advances
    assert d.rows[-1]["w_D_total"] == pytest.approx(100.0 * 0.04**2, rel=0.05)


def test_arc_length_restart_reproduces_the_run(tmp_path):
    """The checkpoint holds the state before the last one too (the arc length's direction,
    the secant predictor's base): a run stopped at step 12 (past the peak, under arc-length
    control) and restarted gives the uninterrupted run's curve."""
    sets = RANDOM_WEAK + [
        "loading.stop_fraction=0.3", "loading.targets=load", "loading.history=[0.0, 10.0]",
        "loading.load_first=true", "loading.load_increment=0.2", "loading.increment=1e-7",
        "loading.max_increment=1e-6", "output.checkpoint_every=4"]
    run_case(_force_bar(sets, monitor="arc_length"), tmp_path / "full")
    run_case(_force_bar(sets + ["loading.max_steps=12"], monitor="arc_length"), tmp_path / "cut")
    run_case(_force_bar(sets, monitor="arc_length"), tmp_path / "cut", restart=True)

    def rows(d):
        with open(d / "curves.csv") as f:
            return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]

    a, b = rows(tmp_path / "full"), rows(tmp_path / "cut")
    assert len(a) == len(b) > 16
    assert min(r["load_factor"] for r in a[12:]) < 0.9 * max(r["load_factor"] for r in a)
    for k in ("load_factor", "control", "w_D_total", "u_end"):
        x, y = np.array([r[k] for r in a]), np.array([r[k] for r in b])
        np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-12 * np.abs(x).max())


def test_dissipation_path_refuses_prescribed_displacements():
    """The path parameter counts the work of forces only: a case loaded by a prescribed
    displacement gets an error naming the key."""
    case = bar_case(FAST + ["loading.control=indirect", "loading.monitor=dissipation"])
    with pytest.raises(ValueError, match="loading.monitor = 'dissipation'"):
        run_case(case, None)


def test_load_first_increments_are_capped():
    """loading.max_load_increment bounds the grown load increments; the level is hit exactly."""
    d = run_case(_force_bar(["loading.targets=load", "loading.history=[0.0, 1.0]",
                             "loading.load_first=true", "loading.load_increment=0.05",
                             "loading.max_load_increment=0.08", "loading.increment=1e-6"]),
                 None)
    lam = np.array([r["load_factor"] for r in d.rows])
    steps = np.diff(lam)
    assert lam[-1] == 1.0 and steps[0] == pytest.approx(0.05)
    assert steps.max() <= 0.08 + 1e-12 and steps[:-1].max() == pytest.approx(0.08)


def test_secant_predictor_same_curve_fewer_iterations(plain_indirect):
    """loading.predictor = secant starts each step from the extrapolation of the last two
    committed states: the converged states lie on the plain indirect curve through the peak
    and down the softening branch (only the iteration's start changed), with fewer Newton
    iterations; in the elastic part the extrapolation is exact, one iteration per step."""
    sets = ["loading.history=[0.0, 2e-4]", "loading.increment=1e-6",
            "loading.max_increment=4e-6", "loading.stop_fraction=0.05"]
    d = run_case(_force_bar(sets + ["loading.predictor=secant"]), None)
    c0, l0 = _curve(plain_indirect)
    c, lam = _curve(d)
    k = int(np.argmax(l0))
    assert d.predicted > 0.8 * len(d.rows)
    assert lam.max() == pytest.approx(l0[k], rel=2e-3)
    inside = c <= c0[-1]
    ref = np.interp(c[inside], c0, l0)
    np.testing.assert_allclose(lam[inside], ref, rtol=0, atol=5e-3 * l0[k])
    its = [r["newton_iterations"] for r in d.rows]
    its0 = [r["newton_iterations"] for r in plain_indirect.rows]
    assert sum(its) < 0.8 * sum(its0)
    elastic = [r["newton_iterations"] for r in d.rows[2:] if r["w_D_total"] == 0.0]
    assert elastic and max(elastic) == 1



def test_load_pause_gives_the_monitor_the_next_steps():
    """loading.load_pause = 2: after the load-controlled attempt of step 5 fails, that step's
    cut attempts and steps 6 and 7 skip load control (the monitor alone), step 8 tries it again
    with the halved increment (the driver's bookkeeping, on a stand-in for the solver)."""
    from types import SimpleNamespace

    from qfwall.fem.driver import Driver

    lc = {"load_first": True, "load_increment": 0.2, "max_load_increment": None,
          "load_retries": 0, "max_damage_increment": 0.0, "fast_iterations": 15, "grow": 1.0,
          "load_pause": 2}
    targets: list[float] = []
    fail = {"on": True}

    def step(target, ctrl, seg):
        targets.append(target)
        return SimpleNamespace(converged=not fail["on"], iterations=2, lam=target,
                               reason="maximum Newton iterations")

    logs: list[str] = []
    me = SimpleNamespace(lc=lc, log=logs.append, _step=step, _revert=lambda snap: None,
                         _step_no=5)
    sg = Driver._segment(me, 0.0, 0)
    assert Driver._load_first(me, sg, 0.0, 10.0, 1.0, None) is None  # failed: the monitor
    assert targets == [0.2] and "load_pause" in logs[-1]
    fail["on"] = False
    assert Driver._load_first(me, sg, 0.0, 10.0, 1.0, None) is None  # step 5's cut attempt
    for me._step_no in (6, 7):
        assert Driver._load_first(me, sg, 0.0, 10.0, 1.0, None) is None
    assert targets == [0.2]  # no load-controlled attempt in the pause
    me._step_no = 8
    res, last = Driver._load_first(me, sg, 1.0, 10.0, 1.0, None)
    assert targets == [0.2, pytest.approx(1.1)] and res.converged and not last
    lc["load_pause"] = 0  # off: every step tries load control
    fail["on"], me._step_no = True, 9
    assert Driver._load_first(me, sg, 1.1, 10.0, 1.0, None) is None
    fail["on"] = False
    assert Driver._load_first(me, sg, 1.1, 10.0, 1.0, None)[0].converged
    assert targets[-2:] == [pytest.approx(1.2), pytest.approx(1.15)]


def test_load_fast_iterations_grows_the_load_increment_alone():
    """loading.load_fast_iterations = 30: a load-controlled step of 20 Newton iterations grows
    the load increment (x grow) although it is not fast by fast_iterations = 15; 0 (the
    default) falls back to fast_iterations, so the same step leaves it unchanged (the driver's
    bookkeeping, on a stand-in for the solver)."""
    from types import SimpleNamespace

    from qfwall.fem.driver import Driver

    lc = {"load_first": True, "load_increment": 0.1, "max_load_increment": None,
          "load_retries": 0, "max_damage_increment": 0.0, "fast_iterations": 15, "grow": 2.0,
          "load_pause": 0, "load_fast_iterations": 30}
    targets: list[float] = []

    def step(target, ctrl, seg):
        targets.append(target)
        return SimpleNamespace(converged=True, iterations=20, lam=target, reason="")

    me = SimpleNamespace(lc=lc, log=lambda msg: None, _step=step, _revert=lambda snap: None,
                         _step_no=1)
    sg = Driver._segment(me, 0.0, 0)
    Driver._load_first(me, sg, 0.0, 10.0, 1.0, None)
    Driver._load_first(me, sg, 0.1, 10.0, 1.0, None)
    Driver._load_first(me, sg, 0.3, 10.0, 1.0, None)
    assert targets == pytest.approx([0.1, 0.3, 0.7])  # 0.1, 0.2, 0.4: grown after each step
    lc["load_fast_iterations"] = 0  # as fast_iterations: 20 > 15, no growth
    sg = Driver._segment(me, 0.0, 0)
    targets.clear()
    Driver._load_first(me, sg, 0.0, 10.0, 1.0, None)
    Driver._load_first(me, sg, 0.1, 10.0, 1.0, None)
    assert targets == pytest.approx([0.1, 0.2])


def test_arc_length_reverses_at_a_load_reversal():
    """loading.monitor = "arc_length" with a load-level history that reverses on both sides
    of zero (0 -> 2.8 -> 0.5 -> -1.5 -> -0.5; elastic: the peak is at 2.85): with every step
    after the first segment
    monitor-controlled (load control refused there), the arc length always advances, against
    the last increment at a reversal, so the load factor moves toward each level from the
    first step of its segment on and lands on it, without a limit point (the old rule,
    the monitor's direction from the sign of the level's side, loaded on after the reversal
    at -1.5: h = 0.03 m alternated wall, session 25)."""
    from qfwall.cases.run import build_driver

    levels = [0.0, 2.8, 0.5, -1.5, -0.5]
    d = build_driver(_force_bar(["loading.targets=load", f"loading.history={levels}",
                                 "loading.load_first=true", "loading.load_increment=0.5",
                                 "loading.increment=5e-7", "loading.max_increment=5e-7",
                                 "loading.max_steps=80"],
                                monitor="arc_length"), None)
    load_first = d._load_first
    d._load_first = lambda sg, *a, **k: None if sg["seg"] >= 1 else load_first(sg, *a, **k)
    d.run()
    lam = np.array([r["load_factor"] for r in d.rows])
    s = np.array([r["control"] for r in d.rows])
    assert not d.limit_points
    ends = [int(np.flatnonzero(np.isclose(lam, v, rtol=0, atol=1e-12))[-1]) for v in levels[1:]]
    assert ends == sorted(ends) and ends[-1] == lam.size - 1
    for k in range(len(ends) - 1):
        a, b, v0, v1 = ends[k], ends[k + 1], levels[k + 1], levels[k + 2]
        assert b - a >= 3  # monitor-controlled steps
        assert np.all(np.sign(np.diff(lam[a:b + 1])) == np.sign(v1 - v0))
    assert np.all(np.diff(s[ends[0]:]) > 0)  # the path parameter only advances
