"""Cheaper secant iterations: Anderson acceleration, stale factors, LDL^T, the scalar secant
form, MUMPS options. Every variant must reach the equilibria of the plain secant (or
consistent) Newton: the residual is the same, only the iteration differs."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import bar_case
from mpi4py import MPI

from qfwall.cases.run import build_driver
from qfwall.fem.secant import Anderson

FAST = ["output.png=false", "output.fields=false"]


def _force_bar(sets: list[str]) -> dict:
    """bar_tension pulled by a traction of 1 MPa per unit load factor on xmax (no prescribed
    end displacement), indirect control of the end displacement ``u_end`` by default."""

    def edit(data):
        data["dirichlet"].pop(3)
        data["tractions"] = [{"boundary": "xmax", "traction": [1e6, 0.0, 0.0]}]

    return bar_case(FAST + ["loading.reaction_boundary=xmin", "loading.min_increment=1e-12",
                            "solver.tangent=secant", "solver.secant_max_iterations=400",
                            "solver.rtol=1e-9", "loading.grow=1.0", *sets], edit=edit)


def _run(case: dict, **newton):
    """Run a case with NewtonOptions fields set directly (keys the case schema may lack)."""
    d = build_driver(case, None)
    for k, v in newton.items():
        assert hasattr(d.newton.opt, k), k
        setattr(d.newton.opt, k, v)
    d.run()
    return d


def _iterations(d) -> int:
    return sum(r["newton_iterations"] for r in d.rows)


def _curve(d, key: str = "load_factor") -> dict:
    """Reaction of every committed step by its (rounded) ``key``: curves compared at the
    levels they have in common."""
    return {round(r[key], 12): r["reaction"] for r in d.rows}


def _assert_same_equilibria(ref: dict, other: dict, common) -> None:
    """``other`` has ``ref``'s reactions at the levels ``common``, within 1e-6 of the peak."""
    peak = max(abs(v) for v in ref.values())
    for x in common:
        assert other[x] == pytest.approx(ref[x], abs=1e-6 * peak)


def _record_attempts(d) -> list:
    """Wrap ``d.newton.step``: every attempt's StepResult, with ``switched`` (auto) attached."""
    from qfwall.fem.newton import Newton

    attempts = []
    step0 = Newton.step

    def step(self, *a, **k):
        res = step0(self, *a, **k)
        res.switched = self.switched
        control = a[1] if len(a) > 1 else k.get("control")
        res.target = control.target if control is not None else None
        attempts.append(res)
        return res

    d.newton.step = step.__get__(d.newton)
    return attempts


INDIRECT = ["loading.control=indirect", "loading.monitor=u_end", "loading.history=[0.0, 2.4e-5]",
            "loading.increment=4e-6", "loading.max_increment=4e-6"]


@pytest.fixture(scope="module")
def plain_indirect():
    """Plain secant fixed point (factorised every iteration) through the peak, indirect."""
    return _run(_force_bar(INDIRECT))


@pytest.mark.parametrize("refactor", [1, 6])
def test_anderson_indirect_same_equilibria_fewer_iterations(plain_indirect, refactor):
    """Force-loaded bar under indirect control of u_end through the peak into softening:
    Anderson(5) (and Anderson with factors kept for 6 iterations) visits the same control
    values and reaches the same load factors to the tolerance, in fewer iterations and
    (refactor = 6) far fewer factorisations."""
    d = _run(_force_bar(INDIRECT + [f"solver.secant_refactor={refactor}"]),
             acceleration="anderson")
    ref = plain_indirect
    c0 = np.array([r["control"] for r in ref.rows])
    c1 = np.array([r["control"] for r in d.rows])
    l0 = np.array([r["load_factor"] for r in ref.rows])
    l1 = np.array([r["load_factor"] for r in d.rows])
    assert c1.size == c0.size and d.cuts_total == ref.cuts_total
    np.testing.assert_allclose(c1, c0, rtol=0, atol=1e-15)
    k = int(np.argmax(l0))
    assert 0 < k < l0.size - 3  # through the peak
    np.testing.assert_allclose(l1, l0, rtol=0, atol=1e-6 * l0.max())
    assert ref.rows[-1]["w_D_total"] > 0.0
    assert _iterations(d) < 0.7 * _iterations(ref)
    if refactor > 1:
        assert d.newton.solver.counts["setups"] < 0.35 * ref.newton.solver.counts["setups"]


def test_anderson_displacement_control_through_the_peak():
    """Displacement-controlled bar through the peak into softening, where the plain secant
    fixed point is slowest (rate 1 - K_t/K_s -> 1 at the peak): the accelerated secant with
    stale LDL^T factors reaches the same equilibria as the consistent Newton and the plain
    secant (common load levels, within 1e-6 of the peak) in less than half the
    iterations of the plain secant (0.75 with the default fall-back to plain iterations
    after ``anderson_patience`` iterations without progress), and factorises the matrix
    at less than half of the iterations."""
    sets = FAST + ["loading.history=[0.0, 0.12]", "loading.increment=0.01",
                   "loading.max_increment=0.01", "solver.rtol=1e-9", "loading.grow=1.0",
                   "loading.max_damage_increment=0.0"]
    secant = ["solver.tangent=secant", "solver.secant_max_iterations=200"]
    ref = _run(bar_case(sets))
    plain = _run(bar_case(sets + secant))
    acc = _run(bar_case(sets + secant + ["solver.secant_refactor=8"]), acceleration="anderson")
    # never falling back to the plain secant within a step (anderson_patience = 0)
    eager = _run(bar_case(sets + secant + ["solver.secant_refactor=8"]),
                 acceleration="anderson", anderson_patience=0)
    curve = [_curve(d) for d in (ref, plain, acc, eager)]
    peak = max(curve[0].values())
    common = sorted(set.intersection(*(set(c) for c in curve)))
    assert len(common) >= 10 and curve[0][common[-1]] < 0.75 * peak  # well past the peak
    for c in curve[1:]:
        _assert_same_equilibria(curve[0], c, common)
    assert _iterations(eager) < 0.5 * _iterations(plain)
    assert _iterations(acc) < 0.75 * _iterations(plain)
    for d in (acc, eager):
        assert d.newton.solver.counts["setups"] < 0.5 * _iterations(d)


def _capped_bar_run():
    """bar_tension with an elastic cap region, damaged (auto tangent) to 0.1: a system with
    both damage and elastic cells."""
    case = bar_case(FAST + ["loading.history=[0.0, 0.1]", "solver.tangent=auto"],
                    extra={"mesh": {"regions": {"cap": {"box": [0.0, 0.0, 0.0, 0.02, 0.04,
                                                                0.04]}}},
                           "materials": {"cap": {"regions": ["cap"], "elastic": True,
                                                 "E": 40e9, "nu": 0.25}}})
    d = build_driver(case, None)
    d.run()
    return d


def _feed_secant_C(q) -> None:
    """The secant C of the trial state into the damage points' rows of the tangent function
    (the elastic rows keep their constant elastic tangent)."""
    from qfwall.fem.secant import secant_of_trial

    dm = q.idx_dm
    C_sec = secant_of_trial(q.trial[dm], q.props[dm], q.state[dm])
    q.C.x.array.reshape(-1, 36)[q.qdofs[dm]] = C_sec.reshape(dm.size, 36)


def test_secant_form_equals_the_36_component_form():
    """The scalar-coefficient secant form (two Lame fields) assembles the same matrix as the
    general form with the secant C of every point (damaged state, elastic region too)."""
    d = _capped_bar_run()
    s = d.p.system
    assert s.q.state[:, 0].max() > 0.5 and s.q.idx_el.size > 0
    q = s.q
    q.tangent = "secant"
    q.update()
    A1 = s.jacobian().copy()
    _feed_secant_C(q)  # the general form, fed with the secant C
    a_sec, s.a_secant = s.a_secant, s.a
    A2 = s.jacobian().copy()
    s.a_secant = a_sec
    s.q.tangent = "consistent"
    A1.axpy(-1.0, A2)
    assert A1.norm() <= 1e-13 * A2.norm()


def test_update_with_elastic_points_equals_the_kernels_on_gathered_points():
    """QuadratureState.update (damage points through gathered buffers, elastic points in
    place, C filled lazily) gives the stress, trial state, status and tangent function of
    the two kernels called on copies of each group's points; with the secant matrix the
    tangent function is filled only when asked (sync_tangent), with the same values."""
    from qfwall.fem.state import elastic_update
    from qfwall.material import layout as L

    d = _capped_bar_run()
    q = d.p.system.q
    u = d.p.system.fields[0]
    u.x.array[:] *= 1.05  # a trial state beyond the last commit: damage grows
    ref = {}
    for tangent in ("consistent", "secant"):
        q.tangent = tangent
        assert q.update() == 0
        sig, tan = np.zeros((q.n, 6)), np.zeros((q.n, 6, 6))
        trial, st = np.zeros((q.n, L.NSTATE)), np.ones(q.n, np.int32)
        for idx, kern in ((q.idx_dm, q.kernel), (q.idx_el, elastic_update)):
            a, b = np.zeros((idx.size, 6)), np.zeros((idx.size, 6, 6))
            c, e = np.zeros((idx.size, L.NSTATE)), np.zeros(idx.size, np.int32)
            kern(q.eps[idx].copy(), q.state[idx].copy(), q.props[idx].copy(), a, b, c, e)
            sig[idx], tan[idx], trial[idx], st[idx] = a, b, c, e
        assert q.idx_dm.size and q.idx_el.size
        assert (trial[q.idx_dm, L.D] > q.state[q.idx_dm, L.D]).any()
        np.testing.assert_array_equal(q.sig_pts, sig)
        np.testing.assert_array_equal(q.trial, trial)
        np.testing.assert_array_equal(q.status, st)
        np.testing.assert_array_equal(q.sig.x.array.reshape(-1, 6)[q.qdofs], sig)
        q.sync_tangent()
        np.testing.assert_array_equal(q.C.x.array.reshape(-1, 36)[q.qdofs],
                                      tan.reshape(q.n, 36))
        ref[tangent] = sig
    np.testing.assert_array_equal(ref["consistent"], ref["secant"])
    q.tangent = "consistent"


def test_split_matrix_equals_the_one_of_all_cells():
    """The Newton matrix of a system with elastic cells (their constant part assembled once
    and added) equals the one-form assembly over all cells, consistent and secant, and
    again after later steps (the elastic part is not added twice)."""
    import dolfinx
    import dolfinx.fem.petsc as fpetsc
    import ufl
    from petsc4py import PETSc

    from qfwall.fem.state import mandel_strain

    d = _capped_bar_run()
    s = d.p.system
    q = s.q
    assert s.A_el is not None and q.state[:, 0].max() > 0.5
    du, v = ufl.TrialFunction(s.V), ufl.TestFunction(s.V)
    Cm = ufl.as_matrix([[q.C[6 * i + j] for j in range(6)] for i in range(6)])
    a_all = dolfinx.fem.form(ufl.inner(ufl.dot(Cm, mandel_strain(du)), mandel_strain(v)) * q.dx)
    for tangent in ("consistent", "secant", "consistent"):
        q.tangent = tangent
        q.update()
        A1 = s.jacobian().copy()
        if tangent == "secant":
            _feed_secant_C(q)
        A2 = fpetsc.assemble_matrix(a_all)
        A2.assemble()
        A1.axpy(-1.0, A2, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
        assert A1.norm() <= 1e-13 * A2.norm(), tangent
    q.tangent = "consistent"


def test_cholesky_and_blr_give_the_same_solve():
    """LDL^T of the secant matrix and block low-rank LU inside GMRES reach the same
    equilibria as the plain LU (exact solves to roundoff / the Krylov tolerance)."""
    from qfwall.fem.linsolve import LinearSolver

    sets = FAST + ["loading.history=[0.0, 0.06]", "loading.increment=0.01",
                   "loading.max_increment=0.01", "solver.rtol=1e-9", "loading.grow=1.0",
                   "solver.tangent=secant", "solver.secant_max_iterations=400"]
    lu = _run(bar_case(sets), secant_cholesky=False)
    chol = _run(bar_case(sets), secant_cholesky=True)
    d = build_driver(bar_case(sets), None)
    d.newton.solver = LinearSolver(MPI.COMM_WORLD, "mumps", 1e-12, prefix="blr_",
                                   mumps_ordering="metis", mumps_blr=1e-6)
    d.run()
    R0 = np.array([r["reaction"] for r in lu.rows])
    for other in (chol, d):
        np.testing.assert_allclose([r["reaction"] for r in other.rows], R0, rtol=0,
                                   atol=1e-7 * np.abs(R0).max())
    assert d.newton.solver.ksp.getType() == "gmres" and d.newton.solver.iterations >= 1
    assert chol.newton.solver.ksp.getPC().getType() == "cholesky"


def test_anderson_on_a_linear_fixed_point_is_gmres():
    """x = M x + b with a fixed contraction M (n = 6): Anderson with depth >= n reaches the
    fixed point in at most n + 1 steps (exact arithmetic: Krylov space of dimension n), the
    plain iteration is still far away."""
    rng = np.random.default_rng(3)
    n = 6
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    M = Q @ np.diag(np.linspace(0.5, 0.95, n)) @ Q.T
    b = rng.normal(size=n)
    x_star = np.linalg.solve(np.eye(n) - M, b)
    aa = Anderson(n, MPI.COMM_SELF, np.ones(n + 1, dtype=bool))
    x, y = np.zeros(n + 1), np.zeros(n + 1)
    for _ in range(n + 2):
        f = np.append(M @ x[:n] + b - x[:n], 0.0)
        x = x + aa(x, f)
        y[:n] = M @ y[:n] + b
    assert np.linalg.norm(x[:n] - x_star) < 1e-8 * np.linalg.norm(x_star)
    assert np.linalg.norm(y[:n] - x_star) > 0.1 * np.linalg.norm(x_star)


def test_bad_options_name_the_key():
    from qfwall.fem.linsolve import LinearSolver

    with pytest.raises(ValueError, match="solver.acceleration = 'broyden'"):
        _run(bar_case(FAST + ["loading.max_steps=1"]), acceleration="broyden")
    with pytest.raises(ValueError, match="solver.mumps_ordering = 'nested'"):
        LinearSolver(MPI.COMM_WORLD, mumps_ordering="nested")
    with pytest.raises(ValueError, match="solver.mumps_blr = 2.0"):
        LinearSolver(MPI.COMM_WORLD, mumps_blr=2.0)
    with pytest.raises(ValueError, match="solver.anderson_depth = 0"):
        Anderson(0, MPI.COMM_WORLD, np.ones(3, dtype=bool))


def _secant_past_the_peak(option: str) -> list:
    """Every Newton attempt of the plain secant iteration driven past the peak of the bar
    under displacement control (it diverges there: rate 1 - K_t/K_s > 1, test_tangent),
    with one extra solver option; the run ends cut (RunFailed)."""
    from qfwall.fem.driver import RunFailed

    case = bar_case(FAST + ["solver.tangent=secant", "solver.secant_max_iterations=400",
                            "solver.rtol=1e-9", "loading.max_steps=12", "loading.max_cuts=1",
                            "loading.max_damage_increment=0.0", option])
    d = build_driver(case, None)
    attempts = _record_attempts(d)
    with pytest.raises(RunFailed):
        d.run()
    assert d.timers["total"] > 0  # the time per phase is kept (and logged) for a failed run
    return attempts


def test_stall_window_gives_up_a_diverging_step_early():
    """solver.stall_window: with a window of 5 the diverging attempts past the peak are
    abandoned within 40 iterations instead of the 400-iteration cap, and the steps before
    the peak still converge."""
    attempts = _secant_past_the_peak("solver.stall_window=5")
    failed = [r for r in attempts if not r.converged]
    assert failed and all("stagnation" in r.reason for r in failed)
    assert all(r.iterations <= 40 for r in failed)
    assert sum(r.converged for r in attempts) >= 3


def test_divergence_guard_names_the_reason():
    """solver.divergence: an attempt whose residual exceeds this multiple of its first one is
    given up at once (here 1.0: the first growth of the diverging secant past the peak,
    measured from the larger of the first two residuals)."""
    attempts = _secant_past_the_peak("solver.divergence=1.0")
    failed = [r for r in attempts if not r.converged]
    assert failed and all(r.reason.startswith("diverged") for r in failed)
    assert all(r.residuals[-1] > max(r.residuals[:2]) for r in failed)


def test_auto_restarts_a_runaway_consistent_phase_with_the_secant():
    """tangent = auto with solver.divergence under indirect control of the bar's end (through
    its peak): when the consistent iterations run away (divergence = 1.0 makes any growth
    count), the step restarts from its initial iterate with the secant matrix instead of
    failing. A step converges only after a solve from the restart, so every committed step
    has the monitor on its target and the monitor advances step by step (the restart's
    iterate, the previous equilibrium, was once accepted as converged: the monitor then
    stood still while the target advanced). Before the first restart the curve is the
    consistent one; the whole history converges (the restarted secant attempts may be cut:
    with divergence = 1.0 a mere bump of the residual counts, and the fast-math change of
    session 6 made 3 of them so)."""
    sets = INDIRECT + ["loading.history=[0.0, 4e-5]", "loading.max_damage_increment=0.0"]
    ref = build_driver(_force_bar(sets + ["solver.tangent=consistent"]), None)
    ref.run()
    d = build_driver(_force_bar(sets + ["solver.tangent=auto", "solver.divergence=1.0"]), None)
    attempts = _record_attempts(d)
    d.run()
    restarts = [r.switched and any(np.diff(r.residuals[:3]) > 0) for r in attempts]
    assert any(restarts)
    u = np.array([r["u_end"] for r in d.rows])
    target = np.array([r["control"] for r in d.rows])
    np.testing.assert_allclose(u, target, rtol=0, atol=1e-9 * np.abs(u).max())
    assert np.all(np.diff(u) > 0) and u[-1] == pytest.approx(4e-5)
    u_restart = attempts[restarts.index(True)].target  # the first restarted attempt's target
    a, b = _curve(ref, "control"), _curve(d, "control")
    common = [x for x in set(a) & set(b) if x < u_restart]
    assert len(common) >= 3
    _assert_same_equilibria(a, b, common)


def test_backtracking_keeps_the_equilibria_and_the_prescribed_displacement():
    """solver.backtrack: halving increments that made the residual grow (consistent Newton
    through the bar's peak, displacement control) changes neither the equilibria nor the
    prescribed end displacement (the constrained rows keep their full increment: a residual
    on the free rows alone would accept them unmet)."""
    sets = FAST + ["loading.history=[0.0, 0.16]", "loading.increment=0.02",
                   "loading.max_increment=0.02", "loading.grow=1.0", "solver.rtol=1e-8",
                   "solver.tangent=consistent", "loading.max_damage_increment=0.0",
                   "loading.stop_fraction=0.0"]
    plain = build_driver(bar_case(sets), None)
    plain.run()
    bt = build_driver(bar_case(sets + ["solver.backtrack=1.0"]), None)
    bt.run()
    assert bt.newton.backtracks > 0 and plain.newton.backtracks == 0
    u = np.array([r["u_end"] for r in bt.rows])
    lam = np.array([r["load_factor"] for r in bt.rows])
    np.testing.assert_allclose(u, 2.5e-4 * lam, rtol=0, atol=1e-12)  # demo: 2.5e-4 m x lambda
    a, b = _curve(plain), _curve(bt)
    common = sorted(set(a) & set(b))
    assert len(common) >= 8 and max(common) > 0.1  # past the peak (~0.08)
    _assert_same_equilibria(a, b, common)


def test_auto_from_best_continues_from_the_best_consistent_iterate():
    """solver.auto_from_best: at the switch to the secant matrix the iteration goes back to
    the consistent phase's iterate of lowest residual - its residual is evaluated again,
    identical - and the equilibria stay those of the consistent Newton."""
    sets = INDIRECT + ["loading.history=[0.0, 4e-5]", "loading.max_damage_increment=0.0",
                       "output.residuals=false"]
    ref = build_driver(_force_bar(sets + ["solver.tangent=consistent"]), None)
    ref.run()
    d = build_driver(_force_bar(sets + ["solver.tangent=auto", "solver.auto_switch=1",
                                        "solver.auto_from_best=true"]), None)
    switched = []
    step0 = d.newton.step

    def step(*a, **k):
        res = step0(*a, **k)
        switched.append((d.newton.switched_at, res))
        return res

    d.newton.step = step
    d.run()
    assert d.newton.from_best > 0
    n = 0
    for at, res in switched:
        r = res.residuals
        if at is not None and r[at] > min(r[:at]):  # went back: iteration at + 1 re-evaluates
            assert r[at + 1] == pytest.approx(min(r[:at]), rel=1e-12)
            n += 1
    assert n == d.newton.from_best
    a, b = _curve(ref, "control"), _curve(d, "control")
    common = set(a) & set(b)
    assert len(common) >= 5
    _assert_same_equilibria(a, b, common)


def _max_gap(residuals: list[float]) -> int:
    """Longest run of iterations without a new lowest residual."""
    best, at, gap = np.inf, 0, 0
    for i, r in enumerate(residuals):
        if r < best:
            best, at = r, i
        gap = max(gap, i - at)
    return gap


def _slow_secant_steps(options: list[str]) -> tuple[list, object]:
    """Every Newton attempt (and the driver) of the bar's first 12 steps with the plain
    secant iteration to rtol 1e-9 (slow, with plateaus, past the peak) and ``options``; a
    run that ends cut (RunFailed) is kept as far as it went."""
    from qfwall.fem.driver import RunFailed

    d = build_driver(bar_case(FAST + ["solver.tangent=secant", "solver.secant_max_iterations=400",
                                      "solver.rtol=1e-9", "loading.max_steps=12",
                                      "loading.max_damage_increment=0.0", *options]), None)
    attempts = _record_attempts(d)
    try:
        d.run()
    except RunFailed:
        pass
    return attempts, d


def test_patience_cuts_an_attempt_after_its_lowest_residual():
    """solver.patience = P: an attempt is given up P iterations after its lowest residual;
    the run is the plain run up to the first attempt that went P iterations without a new
    lowest residual (here the slow secant steps past the bar's peak), residual for residual."""
    plain, cut = (_slow_secant_steps([f"solver.patience={p}"])[0] for p in (0, 6))
    failed = [r for r in cut if not r.converged]
    assert failed and all(r.reason.startswith("no new lowest residual in 6") for r in failed)
    for r in failed:
        assert len(r.residuals) - 1 - int(np.argmin(r.residuals)) == 6
    first = next(i for i, r in enumerate(cut) if not r.converged)
    assert first >= 3
    for a, b in zip(plain[:first], cut[:first], strict=True):
        assert a.converged and a.residuals == b.residuals and _max_gap(a.residuals) < 6
    assert _max_gap(plain[first].residuals) >= 6
    assert cut[first].residuals == plain[first].residuals[:len(cut[first].residuals)]


def test_floor_acceptance_ends_an_attempt_at_its_best_iterate():
    """solver.floor_factor / floor_window: an attempt that goes W iterations without a new
    lowest ||R|| / tol (or fails otherwise) within F x tol ends converged at that iterate:
    its state and residual are evaluated again and equal the recorded ones, the accepted
    ratio is at most F, and the run equals the plain one up to the first such attempt."""
    plain, _ = _slow_secant_steps(["solver.floor_factor=0"])
    floor, d = _slow_secant_steps(["solver.floor_factor=1e9", "solver.floor_window=6"])
    assert d.newton.floor_accepts == sum(r.floor > 0 for r in floor)
    accepted = [r for r in floor if r.floor > 0]
    assert accepted and all(r.converged and r.reason.startswith("accepted at the floor")
                            for r in accepted)
    for r in accepted:
        assert r.floor <= 1e9 and r.iterations == len(r.residuals) - 1
        assert r.floor_residual == pytest.approx(r.residuals[r.floor_at], rel=1e-10)
        assert r.floor_at >= 1  # an iterate after a solve, not the step's start
        if "stagnated" in r.reason:
            assert r.iterations - r.floor_at == 6
    first = next(i for i, r in enumerate(floor) if r.floor > 0)
    assert first >= 3
    for a, b in zip(plain[:first], floor[:first], strict=True):
        assert a.residuals == b.residuals
    assert floor[first].residuals == plain[first].residuals[:len(floor[first].residuals)]


def test_floor_factor_must_exceed_one():
    with pytest.raises(ValueError, match="floor_factor.*0.5.*> 1"):
        build_driver(bar_case(FAST + ["solver.floor_factor=0.5"]), None)


def test_secant_memory_skips_only_a_wasted_consistent_phase():
    """solver.secant_memory: after an attempt whose consistent phase only made the iterate
    worse (auto_from_best went back to the step's start), the next attempt starts with the
    secant matrix. Where the plain auto run wasted its consistent phase too, that attempt
    is the plain one without it, residual for residual (the re-evaluated start and the
    secant iterates); the run is the plain one up to the first skip, and the equilibria are
    those of the consistent Newton."""
    sets = INDIRECT + ["loading.history=[0.0, 4e-5]", "loading.max_damage_increment=0.0"]
    ref = build_driver(_force_bar(sets + ["solver.tangent=consistent"]), None)
    ref.run()
    runs, drivers = {}, {}
    for n in (0, 1000):
        d = build_driver(_force_bar(sets + ["solver.tangent=auto", "solver.auto_switch=1",
                                            "solver.auto_from_best=true",
                                            f"solver.secant_memory={n}"]), None)
        runs[n] = _record_attempts(d)
        d.run()
        drivers[n] = d
    plain, mem = runs[0], runs[1000]
    wasted = [r.switched and int(np.argmin(r.residuals[:3])) == 0 for r in plain]
    first = wasted.index(True) + 1  # the first attempt that may skip
    assert drivers[1000].newton.secant_first > 0 and drivers[0].newton.secant_first == 0
    for a, b in zip(plain[:first], mem[:first], strict=True):
        assert a.residuals == b.residuals
    a, b = plain[first], mem[first]
    assert not b.switched  # secant from its start
    assert wasted[first]  # (this bar: a run of wasted consistent phases)
    k = a.residuals.index(a.residuals[0], 1)  # the start, evaluated again at the switch
    assert b.residuals[0] == a.residuals[0]
    np.testing.assert_allclose(b.residuals[1:], a.residuals[k + 1:], rtol=1e-12)
    common = set(_curve(ref, "control")) & set(_curve(drivers[1000], "control"))
    assert len(common) >= 5
    _assert_same_equilibria(_curve(ref, "control"), _curve(drivers[1000], "control"), common)


def test_secant_factors_kept_through_a_stall():
    """``solver.secant_refactor_on_stall = false``: after an iteration that did not lower the
    residual the secant factors are kept (up to ``secant_refactor`` iterations) instead of
    re-factorised. Displacement-controlled bar through the peak, auto tangent: the same
    equilibria (within 1e-6 of the peak), fewer factorisations, and the stale factors cost
    at most 5 % more iterations."""
    sets = FAST + ["loading.history=[0.0, 0.12]", "loading.increment=0.01",
                   "loading.max_increment=0.01", "solver.rtol=1e-9", "loading.grow=1.0",
                   "loading.max_damage_increment=0.0", "solver.tangent=auto",
                   "solver.secant_max_iterations=200", "solver.secant_refactor=8"]
    eager = _run(bar_case(sets))
    kept = _run(bar_case(sets + ["solver.secant_refactor_on_stall=false"]))
    stalls = sum(sum(b >= a for a, b in zip(h[1:-1], h[2:], strict=True))
                 for h in eager.newton.history)
    assert stalls > 0  # the case exercises the option
    c0, c1 = _curve(eager, "control"), _curve(kept, "control")
    assert c0.keys() == c1.keys() and len(c0) > 10
    _assert_same_equilibria(c0, c1, c0)
    assert kept.newton.solver.counts["setups"] < eager.newton.solver.counts["setups"]
    assert _iterations(kept) <= 1.05 * _iterations(eager)


CYCLIC = INDIRECT + ["loading.history=[0.0, 2.8e-5, 1.2e-5, 3.6e-5]", "solver.tangent=auto",
                     "solver.secant_refactor=8", "loading.max_damage_increment=0.0"]


def _record_factorisations(d) -> list:
    """Wrap ``d.newton.step``: per attempt (converged, carried attempt converged,
    factorisations during the attempt)."""
    from qfwall.fem.newton import Newton

    log = []
    step0 = Newton.step

    def step(self, *a, **k):
        n0, c0 = self.solver.counts["setups"], self.carried["converged"]
        res = step0(self, *a, **k)
        log.append((res.converged, self.carried["converged"] > c0,
                    self.solver.counts["setups"] - n0))
        return res

    d.newton.step = step.__get__(d.newton)
    return log


def test_carried_factors_same_equilibria_fewer_factorisations():
    """solver.carry_iterations: every step first tries back-substitutions on the factors of
    the previous step's last matrix. Force-loaded bar under indirect control, loaded through
    the peak, unloaded, reloaded past it: steps converge on the carried factors without a
    factorisation, others give them up (the softening ones: the rate test) and go on as
    usual; the equilibria are those of the run without it (within 1e-6 of the peak), in
    fewer factorisations."""
    plain = _run(_force_bar(CYCLIC))
    d = build_driver(_force_bar(CYCLIC + ["solver.carry_iterations=4"]), None)
    log = _record_factorisations(d)
    d.run()
    cr = d.newton.carried
    assert cr["tries"] == len(log) - 1  # every attempt but the first (no factors yet)
    assert 0 < cr["converged"] < cr["tries"]
    assert all(n == 0 for ok, carried, n in log if carried)
    assert all(ok for ok, _, _ in log) and d.cuts_total == plain.cuts_total == 0
    l0 = np.array([r["load_factor"] for r in plain.rows])
    c0 = np.array([r["control"] for r in plain.rows])
    k = int(np.argmax(l0))
    assert c0[k] < 2.8e-5 and l0[-1] < 0.9 * l0[k]  # through the peak before the unloading
    c1 = np.array([r["control"] for r in d.rows])
    l1 = np.array([r["load_factor"] for r in d.rows])
    np.testing.assert_allclose(c1, c0, rtol=0, atol=1e-15)  # the same steps, in turn
    np.testing.assert_allclose(l1, l0, rtol=0, atol=1e-6 * l0.max())
    assert d.newton.solver.counts["setups"] < 0.9 * plain.newton.solver.counts["setups"]


def test_carried_attempt_given_up_restarts_from_the_step_start_under_indirect_control():
    """Under indirect control a carried attempt measures its rate from the first solve's
    iterate on, and the old factors can put that iterate far from the solution (h = 0.03 m
    wall, session 26: 1.7e4 N at the start, 1e5-6e5 N after it, and every attempt from there
    diverged). Given up, the step goes on from its start: its first residual is the
    carried attempt's first one (the start's), not that of one of its iterates."""
    from qfwall.fem.newton import Newton

    d = build_driver(_force_bar(CYCLIC + ["solver.carry_iterations=4"]), None)
    pairs = []
    step0 = Newton.step

    def step(self, *a, **k):
        n0 = self.carried["converged"]
        res = step0(self, *a, **k)
        if self.carried_residuals and self.carried["converged"] == n0:
            pairs.append((list(self.carried_residuals), res.residuals))
        return res

    d.newton.step = step.__get__(d.newton)
    d.run()
    given_up = [(c, r) for c, r in pairs if len(c) > 1]  # after a back-substitution at least
    assert given_up
    for carried, res in given_up:
        assert res[0] == carried[0]
        assert res[0] != carried[1]


@pytest.mark.parametrize("key, value, valid", [("carry_iterations", -1, ">= 0"),
                                               ("carry_rate", 0.0, r"\(0\.0, 1\.0\]")])
def test_carry_options_name_the_key(key, value, valid):
    with pytest.raises(ValueError, match=f"solver.{key}.*{valid}"):
        build_driver(bar_case(FAST + [f"solver.{key}={value}"]), None)
