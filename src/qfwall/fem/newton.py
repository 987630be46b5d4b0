"""Newton-Raphson with the consistent (non-symmetric) tangent, load or indirect control.

One load step (:func:`newton_step`) from the committed state:

- load control: the load factor ``lambda`` is given; ``A du = -R`` with the Dirichlet rows
  of ``du`` set to (target - current);
- indirect displacement control (arc-length type, e.g. de Borst 1987): ``lambda`` is an
  unknown and the constraint ``c . u = tau`` (``c`` a linear combination of dofs, e.g. the
  relative displacement of two points) closes the system. Per iteration two solves with one
  factorisation: ``A du_I = -R`` and ``A du_II = f_ref`` (Dirichlet rows ``g_ref``), then
  ``d lambda = (tau - c.(u + du_I)) / c.du_II`` and ``du = du_I + d lambda du_II``; a
  constraint with a load-factor term, ``c . u + a lambda + b = tau`` (the dissipation path
  parameter, :mod:`qfwall.fem.energy_control`), gives
  ``d lambda = (tau - c.(u + du_I) - a lambda - b) / (c.du_II + a)``.

Convergence: ``||R_free|| <= max(rtol * scale, atol)`` where ``scale`` is the largest of the
reaction norm (residual on constrained rows) and the external force norm; iterations are
capped. Tangent (``NewtonOptions.tangent``): ``consistent`` (quadratic near the solution,
but under force control its indefinite softening branch makes points flip between loading
and unloading), ``secant`` (the damaged-elastic matrix of :mod:`qfwall.fem.secant`: a
fixed point, linear but robust), or ``auto`` (consistent first; secant from the iteration
after ``auto_switch`` successive residuals that did not decrease, for the rest of the step,
with the cap raised to ``secant_max_iterations``). An optional backtracking line search
(load control) halves the step while the
residual norm grows. The committed state is never touched here (the driver commits).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from qfwall.fem.linsolve import LinearSolver
from qfwall.fem.secant import SECANT_BULK, Anderson
from qfwall.fem.system import System, weighted_sum

ACCELERATIONS = ("none", "anderson")


@dataclass
class NewtonOptions:
    rtol: float = 1e-8
    atol: float = 1e-9
    max_iterations: int = 25
    line_search: bool = False
    line_search_steps: int = 5
    #: "consistent", "secant", "auto" (consistent, then secant within the step after
    #: ``auto_switch`` successive non-decreasing residuals) or "implex" (the IMPL-EX stress
    #: of :mod:`qfwall.material.implex`: a linear problem per step, load control only)
    tangent: str = "consistent"
    auto_switch: int = 2
    #: iteration cap once the secant matrix is used (linear convergence)
    secant_max_iterations: int = 80
    #: with the secant matrix, assemble and factorise it only every this many iterations
    #: (1 = every iteration; in between only back-substitutions with the last factors)
    secant_refactor: int = 1
    #: ... and also as soon as an iteration with the old factors reduced the residual by
    #: less than this factor (``r_k > rate r_{k-1}``; 0 = off)
    secant_refactor_rate: float = 0.0
    #: ... and also after an iteration that did not lower the residual (false: keep the
    #: factors for all ``secant_refactor`` iterations; Anderson never refactors on a stall)
    secant_refactor_on_stall: bool = True
    #: acceleration of the secant fixed point: "none" or "anderson" (:class:`Anderson`)
    acceleration: str = "none"
    #: Anderson: number of previous iterates combined
    anderson_depth: int = 5
    #: Anderson: forget the history when the matrix is re-factorised (secant_refactor > 1)
    anderson_reset_on_refactor: bool = True
    #: Anderson: restart from the plain increment when the residual did not decrease
    anderson_restart: bool = True
    #: Anderson: give it up for the rest of the step (plain secant iterations) after this
    #: many iterations without a new lowest residual (0 = never)
    anderson_patience: int = 10
    #: factorise the (symmetric) secant matrix as LDL^T (MUMPS Cholesky) instead of LU
    secant_cholesky: bool = True
    #: bulk factor of the secant matrix: "closure" (closing-crack slope) or "theta"
    #: (:mod:`qfwall.fem.secant`)
    secant_bulk: str = "closure"
    #: secant: give the step up early (cut) when the residual's mean rate over the last this
    #: many iterations predicts that the tolerance is not reached within the cap (0 = off)
    stall_window: int = 0
    #: give the step up when the residual exceeds this many times its first values
    divergence: float = 1e8
    #: backtracking: when an increment made the residual grow more than this factor, halve
    #: it (up to ``backtrack_steps`` times) until it does not (0 = off)
    backtrack: float = 0.0
    backtrack_steps: int = 4
    #: auto: at the switch to the secant matrix, go back to the consistent phase's iterate
    #: with the lowest residual (the step's start included) when the current one is worse
    auto_from_best: bool = False
    #: give the attempt up (cut) after this many iterations without a new lowest residual
    #: (0 = off); with auto_from_best the count restarts at the switch
    patience: int = 0
    #: floor acceptance (0 = off; else > 1): an attempt that stagnates (``floor_window``
    #: iterations without a new lowest ``||R|| / tol``), reaches the cap, runs out of
    #: patience or diverges is accepted at its iterate of lowest ``||R|| / tol`` (after a
    #: solve) when that ratio is at most this factor
    floor_factor: float = 0.0
    floor_window: int = 10
    #: auto: after an attempt whose consistent phase was wasted (its best iterate was the
    #: step's start, or it ran away), start up to this many following attempts with the
    #: secant matrix directly (0 = off); an attempt that uses auto again re-arms it
    secant_memory: int = 0
    #: IMPL-EX: largest ratio of the step's to the last step's load increment used in the
    #: extrapolation ``D~ = D_n + rho (D_n - D_{n-1})`` (0: the last committed values)
    implex_rho_max: float = 0.0
    #: carried factors (0 = off): each step first tries up to this many iterations with
    #: back-substitutions on the factors of the previous step's last Newton matrix (modified
    #: Newton, no assembly of a matrix); as soon as an iteration lowers the residual by less
    #: than ``carry_rate`` it is given up and the step goes on as usual, under load control
    #: from the last iterate that passed, under indirect control from the step's start
    #: (:meth:`Newton._carried`)
    carry_iterations: int = 0
    carry_rate: float = 0.5


@dataclass
class Control:
    """Indirect control: ``sum(weights * u[rows]) + lam_weight * lambda + offset = target``
    (system-local owned rows; ``lam_weight`` and ``offset`` are 0 for a displacement
    monitor, not for the dissipation path parameter of :mod:`qfwall.fem.energy_control`)."""

    rows: np.ndarray
    weights: np.ndarray
    target: float = 0.0
    lam_weight: float = 0.0
    offset: float = 0.0

    def dot(self, comm, arr: np.ndarray) -> float:
        """``weights . arr[rows]`` summed over ranks (``arr``: owned values, system order)."""
        return weighted_sum(comm, self.rows, self.weights, arr)

    def value(self, comm, u: np.ndarray, lam: float) -> float:
        """The constrained quantity at the owned unknowns ``u`` (system order) and ``lam``."""
        return self.dot(comm, u) + self.lam_weight * lam + self.offset

    def anchor(self, comm, u: np.ndarray, lam: float, value: float) -> None:
        """Set ``offset`` so that the constrained quantity is ``value`` at ``(u, lam)`` (a
        path parameter re-based at a committed state)."""
        self.offset = value - (self.dot(comm, u) + self.lam_weight * lam)


@dataclass
class StepResult:
    converged: bool
    iterations: int
    lam: float
    residuals: list[float] = field(default_factory=list)
    reason: str = ""
    #: converged by floor acceptance: the accepted ``||R|| / tol`` (0: the tolerance held),
    #: the iteration of that iterate and its residual norm evaluated again
    floor: float = 0.0
    floor_at: int = -1
    floor_residual: float = 0.0


class Newton:
    """The Newton solver of a :class:`System` (owns the linear solver and the timers)."""

    def __init__(self, system: System, solver: LinearSolver, options: NewtonOptions):
        self.sys = system
        self.solver = solver
        self.opt = options
        #: test hook: ``fail_hook(iteration) -> bool`` forces a failure when it returns True
        self.fail_hook: Callable[[int], bool] | None = None
        self.comm = system.comm
        #: residual norms of every converged step (diagnostics, rate tests)
        self.history: list[list[float]] = []
        #: auto switches that went back to the consistent phase's best iterate
        self.from_best = 0
        #: steps in which Anderson acceleration was given up (``anderson_patience``)
        self.accel_dropped = 0
        #: halvings of an increment by ``backtrack`` (all steps)
        self.backtracks = 0
        #: attempts accepted at the residual floor (``floor_factor``)
        self.floor_accepts = 0
        #: secant_memory: attempts still to start with the secant matrix, and how many did
        self._memory = 0
        self.secant_first = 0
        self._wasted = False
        #: carry_iterations: attempts tried on the carried factors, those that converged,
        #: and the iterations of those that did not (not counted in any StepResult)
        self.carried = {"tries": 0, "converged": 0, "wasted_iterations": 0}
        #: residual norms of the last step's carried attempt ([] when none was tried)
        self.carried_residuals: list[float] = []

    def _update_state(self) -> int:
        failed = self.sys.q.update()
        return self.comm.allreduce(failed, op=MPI.SUM)

    def step(self, lam: float, control: Control | None = None) -> StepResult:
        """Solve one step: load factor ``lam`` (load control) or the control target
        (``control``; ``lam`` is then the starting load factor).

        ``secant_memory = N`` (tangent auto): the consistent phase costs an LU factorisation
        per iteration, and on the wall it comes in runs of attempts where it only made the
        iterate worse (auto_from_best then restarts the secant iteration from the step's
        start, exactly what a secant-only attempt does). After such an attempt the next
        ones, at most N, skip it; the attempt after them tries auto again."""
        opt = self.opt
        self.carried_residuals = []
        if opt.carry_iterations and opt.tangent != "implex" and self.solver.factored:
            res, lam = self._carried(lam, control)
            if res is not None:
                return res
        first = opt.tangent == "auto" and opt.secant_memory > 0 and self._memory > 0
        self._wasted = False
        res = self._step(lam, control, first)
        if first:
            self._memory -= 1
            self.secant_first += 1
        elif opt.secant_memory:
            self._memory = opt.secant_memory if self._wasted else 0
        return res

    def _step(self, lam: float, control: Control | None, secant_first: bool) -> StepResult:
        s, opt = self.sys, self.opt
        free = s.free_mask()
        res: list[float] = []
        f_norm_fixed = s.norm(s.f_fixed.array_r)
        if opt.tangent not in ("consistent", "secant", "auto", "implex"):
            raise ValueError(f"solver.tangent = {opt.tangent!r}: valid are consistent, secant, "
                             "auto, implex")
        implex = opt.tangent == "implex"
        if implex:
            if control is not None:
                raise ValueError("solver.tangent = 'implex' needs load control (loading.control"
                                 " = 'load'): it extrapolates from the load factor's increments")
            s.q.implex_begin(lam, opt.implex_rho_max)
        if opt.secant_bulk not in SECANT_BULK:
            raise ValueError(f"solver.secant_bulk = {opt.secant_bulk!r}: valid are "
                             f"{', '.join(SECANT_BULK)}")
        if opt.acceleration not in ACCELERATIONS:
            raise ValueError(f"solver.acceleration = {opt.acceleration!r}: valid are "
                             f"{', '.join(ACCELERATIONS)}")
        accel = None
        if opt.acceleration == "anderson":
            accel = Anderson(opt.anderson_depth, self.comm, np.append(free, False))
        best = (np.inf, 0)  # lowest residual norm of the step and its iteration
        secant = opt.tangent == "secant" or secant_first
        max_it = opt.secant_max_iterations if secant else opt.max_iterations
        stalls = 0
        self.switched = False
        #: iteration of the switch to the secant matrix in the last step (None: no switch;
        #: 0: secant from the start, secant_memory)
        self.switched_at: int | None = 0 if secant_first else None
        # the step's start, for a runaway consistent phase (auto only: no copy otherwise)
        start = [f.x.array.copy() for f in s.fields] \
            if opt.tangent == "auto" and not secant_first else None
        lam_start = lam
        factored_at = None  # iteration of the last secant factorisation still usable
        solves = 0  # linear solves since the step's start or the auto restart
        last_inc = None  # (increment, d lambda) of the last iteration, for backtracking
        # floor acceptance: (||R|| / tol, iteration, fields, lambda) of the best iterate
        floor = (np.inf, 0, None, lam)
        it = -1

        def floor_end(result: StepResult) -> StepResult:
            """``result`` (a failure), or the accepted floor iterate when good enough."""
            if not (opt.floor_factor and floor[0] <= opt.floor_factor):
                return result
            return self._accept_floor(floor, res, result)

        while it < max_it:
            it += 1
            s.q.tangent = "implex" if implex else ("secant" if secant else "consistent")
            s.q.secant_bulk = opt.secant_bulk
            if self.fail_hook is not None and self.fail_hook(it):
                return StepResult(False, it, lam, res, "forced failure (test hook)")
            if self._update_state():
                return StepResult(False, it, lam, res, "material kernel failed at some points")
            R = s.residual(lam)
            r = R.array_r
            rnorm = s.norm(r[free])
            if opt.backtrack and last_inc is not None and rnorm > opt.backtrack * res[-1]:
                R, lam, rnorm = self._backtrack(last_inc, lam, res[-1], free)
                if R is None:
                    return StepResult(False, it, lam, res, "material kernel failed at some points")
                r = R.array_r
                if accel is not None:
                    accel.reset()
            last_inc = None
            if res and rnorm >= res[-1]:
                stalls += 1
            else:
                stalls = 0
            res.append(rnorm)
            if accel is not None and stalls and opt.anderson_restart:
                accel.reset()  # safeguard: the combination did not lower the residual
            if rnorm < best[0]:
                best = (rnorm, it)
                if opt.auto_from_best and opt.tangent == "auto" and not secant:
                    best_x = ([f.x.array.copy() for f in s.fields], lam, solves)
            elif accel is not None and (secant or implex) and opt.anderson_patience \
                    and it - best[1] >= opt.anderson_patience:
                accel = None  # no new lowest residual for a while: plain secant from here
                self.accel_dropped += 1
            # (reference: the larger of the first two residuals; under displacement control
            # the first one is taken before the boundary increment is applied)
            bad = not np.isfinite(rnorm) or (
                it > 1 and rnorm > opt.divergence * max(res[0], res[1], opt.atol))
            if bad and opt.tangent == "auto" and not secant:
                # the consistent phase ran away: back to the step's start, secant from there
                for f, a in zip(s.fields, start, strict=True):
                    f.x.array[:] = a
                lam = lam_start
                solves = 0  # the start is the last equilibrium: not a solution of this step
                self._wasted = True
                secant, self.switched = True, True
                self.switched_at = it
                max_it = max(max_it, it + opt.secant_max_iterations)
                stalls, best = 0, (np.inf, it)
                continue
            if not np.isfinite(rnorm):
                return StepResult(False, it, lam, res, "non-finite residual")
            if bad:
                return floor_end(StepResult(False, it, lam, res,
                                            f"diverged (residual {rnorm:.3g} > "
                                            f"{opt.divergence:g} x the first ones)"))
            # at least one solve per step (and since an auto restart): a load increment
            # below the tolerance is still applied (no drift of lambda away from the
            # reaction over many small steps), and under indirect control the constraint
            # holds only after a solve (the restart's iterate is the previous equilibrium)
            tol = self._tolerance(r, free, lam, f_norm_fixed)
            if solves > 0 and rnorm <= tol:
                self.last_residual = r.copy()
                self.history.append(res)
                return StepResult(True, it, lam, res)
            if opt.floor_factor and solves > 0 and rnorm / tol < floor[0]:
                floor = (rnorm / tol, it, [f.x.array.copy() for f in s.fields], lam)
            if opt.floor_factor and floor[0] <= opt.floor_factor \
                    and it - floor[1] >= opt.floor_window:
                return self._accept_floor(floor, res, None)
            if it == max_it:
                break
            if opt.patience and it - best[1] >= opt.patience:
                return floor_end(StepResult(False, it, lam, res,
                                            f"no new lowest residual in {opt.patience} "
                                            f"iterations (lowest {best[0]:.3g} at iteration "
                                            f"{best[1]})"))
            w = opt.stall_window
            if secant and w and it >= 2 * w:
                rate = (rnorm / res[-1 - w]) ** (1.0 / w)
                if rate >= 1.0 or it + np.log(tol / rnorm) / np.log(rate) > max_it:
                    return StepResult(False, it, lam, res,
                                      f"stagnation (rate {rate:.3f} over {w} iterations)")
            if opt.tangent == "auto" and not secant and stalls >= opt.auto_switch:
                secant, self.switched = True, True
                self.switched_at = it
                max_it = max(max_it, it + opt.secant_max_iterations)
                self._wasted = best[1] == 0
                if opt.auto_from_best and best[1] != it:
                    # the consistent iterates made it worse: secant from the best of them
                    # (the next pass evaluates the state and residual there)
                    for f, a in zip(s.fields, best_x[0], strict=True):
                        f.x.array[:] = a
                    lam, solves = best_x[1], best_x[2]
                    self.from_best += 1
                    stalls, best = 0, (np.inf, it)
                    continue
                s.q.tangent = "secant"
                if self._update_state():  # same iterate, secant matrix
                    return StepResult(False, it, lam, res, "material kernel failed at some points")
                if accel is not None:
                    accel.reset()
            rhs = self._rhs(R, lam, control)
            # reuse the secant factors: only when no constrained value moves (no lifting)
            # (IMPL-EX: the matrix is the same throughout the step, System.jacobian)
            reuse = (factored_at is not None
                     and (implex or (secant and it - factored_at < opt.secant_refactor
                                     and (stalls == 0 or accel is not None
                                          or not opt.secant_refactor_on_stall)
                                     and (opt.secant_refactor_rate == 0.0
                                          or res[-1] <= opt.secant_refactor_rate * res[-2])))
                     and all(s.norm(x.array_r) == 0.0 for _, x in rhs))
            if reuse:
                t0 = time.perf_counter()
                bs = s.constrained_rhs(rhs)
                ok = self.solver.resolve(bs, s.du[: len(bs)])
            else:
                A = s.jacobian()
                t0 = time.perf_counter()
                bs = s.eliminate(A, rhs)
                ok = self.solver.solve(A, bs, s.du[: len(bs)],
                                       symmetric=(secant or implex) and opt.secant_cholesky)
                factored_at = it if (secant or implex) else None
                if accel is not None and opt.anderson_reset_on_refactor \
                        and opt.secant_refactor > 1:  # (with 1 it would never act)
                    accel.reset()
            s.timers["solve"] += time.perf_counter() - t0
            if not ok:
                return StepResult(False, it, lam, res, "linear solver failed")
            solves += 1
            du = s.du[0]
            dlam = 0.0 if control is None else self._control_dlam(lam, control)
            if dlam is None:
                return StepResult(False, it, lam, res, "control quantity insensitive to load")
            if accel is not None and (secant or implex) and not opt.line_search:
                t0 = time.perf_counter()
                step = accel(np.append(self._u_sys(), lam), np.append(du.array_r, dlam))
                du.array[:] = step[:-1]
                dlam = float(step[-1])
                s.timers["solve"] += time.perf_counter() - t0
            lam += dlam
            if opt.line_search and control is None and it > 0:
                self._line_search(du, lam, rnorm, free)
            else:
                s.add_increment(du)
                if opt.backtrack:
                    last_inc = (du.copy(), dlam)
        s.q.tangent = "consistent"
        return floor_end(StepResult(False, it, lam, res, "maximum Newton iterations"))

    def _carried(self, lam: float,
                 control: Control | None) -> tuple[StepResult | None, float]:
        """A step on the factors of the last Newton matrix, kept from the previous step
        (``carry_iterations``): ``x_{k+1} = x_k - A_old^-1 R(x_k)`` (modified Newton; the
        solver's last operator and factors, with the Dirichlet rows already eliminated).

        Unloading and reloading steps of the wall's cycles converge in 1-3 iterations, each
        of which otherwise assembles and factorises a matrix (0.3 s of a 0.4-s iteration at
        h = 0.10 m on 2 ranks); a back-substitution costs 1/15 of that. The converged result
        is an equilibrium to the same tolerance. ``(result, lam)``; result None when an
        iteration lowers the residual by less than ``carry_rate`` (or the kernel fails, or a
        Dirichlet value moves, which would need a lifting): under load control the fields
        are then at the attempt's last iterate that passed the rate test (each lower than the
        one before), at load factor ``lam``, from which the step goes on as usual (at its
        start when none did); under indirect control back at the step's start. (There the
        rate is measured from the first solve's iterate, whose residual the old factors can
        make far larger than a fresh solve would: h = 0.03 m alternated, session 26, 1.7e4
        N at the start, 1e5-6e5 N after the first back-substitution, and every attempt
        from there diverged.)"""
        s, opt = self.sys, self.opt
        free = s.free_mask()
        f_norm_fixed = s.norm(s.f_fixed.array_r)
        best = ([f.x.array.copy() for f in s.fields], lam)  # the iterate to go on from
        self.carried["tries"] += 1
        res: list[float] = []
        self.carried_residuals = res  # (diagnostics: output.residuals)
        s.q.tangent = "secant"  # no consistent tangent at the points: no matrix is assembled
        for it in range(opt.carry_iterations + 1):
            if self._update_state():
                break
            R = s.residual(lam)
            r = R.array_r
            rnorm = s.norm(r[free])
            # (under indirect control the step starts at the last equilibrium, R ~ 0: the
            # rate is measured from the first solve's iterate on)
            slow = len(res) >= (1 if control is None else 2) \
                and rnorm > opt.carry_rate * res[-1]
            if not np.isfinite(rnorm) or slow:
                res.append(rnorm)
                break
            res.append(rnorm)
            if it > 0 and control is None:  # (the step's start is already in best)
                best = ([f.x.array.copy() for f in s.fields], lam)
            if it > 0 and rnorm <= self._tolerance(r, free, lam, f_norm_fixed):
                self.carried["converged"] += 1
                self.last_residual = r.copy()
                self.history.append(res)
                self.switched_at = None
                return StepResult(True, it, lam, res), lam
            if it == opt.carry_iterations:
                break
            rhs = self._rhs(R, lam, control)
            if any(s.norm(x.array_r) != 0.0 for _, x in rhs):
                break
            t0 = time.perf_counter()
            ok = self.solver.resolve(s.constrained_rhs(rhs), s.du[: len(rhs)])
            s.timers["solve"] += time.perf_counter() - t0
            dlam = 0.0 if control is None or not ok else self._control_dlam(lam, control)
            if not ok or dlam is None:
                break
            s.add_increment(s.du[0])
            lam += dlam
        self.carried["wasted_iterations"] += len(res) - 1
        for f, a in zip(s.fields, best[0], strict=True):
            f.x.array[:] = a
        return None, best[1]

    def _tolerance(self, r: np.ndarray, free: np.ndarray, lam: float,
                   f_norm_fixed: float) -> float:
        """Convergence tolerance of the residual ``r``: ``rtol`` x the larger of the reaction
        norm and ``|lambda| |f_ref| + |f_fixed|``, at least ``atol``."""
        s = self.sys
        scale = max(s.norm(r[~free]),
                    abs(lam) * s.norm(s.load_direction(lam).array_r) + f_norm_fixed)
        return max(self.opt.rtol * scale, self.opt.atol)

    def _rhs(self, R: PETSc.Vec, lam: float, control: Control | None) -> list[tuple]:
        """Right-hand sides ``(b, x_D)`` of a Newton solve: ``-R`` with the Dirichlet
        increment; under indirect control also the load direction with the reference
        Dirichlet values (``du_II``)."""
        s = self.sys
        minus_r = R.copy()
        minus_r.scale(-1.0)
        rhs = [(minus_r, s.bc_increment(lam).copy())]
        if control is not None:
            rhs.append((s.load_direction(lam).copy(),
                        s.bc_increment(0.0, dlam_ref=True).copy()))
        return rhs

    def _control_dlam(self, lam: float, control: Control) -> float | None:
        """Indirect control: the load factor's increment that makes the constraint hold for
        ``du = du_I + dlam du_II`` (``s.du[0]``, ``s.du[1]``), added to ``s.du[0]``; None
        when the constrained quantity does not depend on the load."""
        s = self.sys
        c_u = control.value(self.comm, self._u_sys(), lam)
        c1 = control.dot(self.comm, s.du[0].array_r)
        c2 = control.dot(self.comm, s.du[1].array_r) + control.lam_weight
        if c2 == 0.0:
            return None
        dlam = (control.target - c_u - c1) / c2
        s.du[0].axpy(dlam, s.du[1])
        return dlam

    def _accept_floor(self, floor: tuple, res: list[float],
                      failure: StepResult | None) -> StepResult:
        """Go back to the attempt's iterate of lowest ``||R|| / tol`` and accept it
        (``NewtonOptions.floor_factor``). Its state and residual are evaluated again (the
        driver commits the kernel's trial state);
        ``failure`` is what the attempt would otherwise have returned (None: it
        stagnated)."""
        s = self.sys
        ratio, k, fields, lam = floor
        for f, a in zip(s.fields, fields, strict=True):
            f.x.array[:] = a
        s.q.tangent = "consistent"
        if self._update_state():
            return failure or StepResult(False, len(res) - 1, lam, res,
                                         "material kernel failed at some points")
        R = s.residual(lam)
        rnorm = s.norm(R.array_r[s.free_mask()])
        self.last_residual = R.array_r.copy()
        self.history.append(res)
        self.floor_accepts += 1
        why = f"stagnated for {self.opt.floor_window} iterations" if failure is None \
            else failure.reason
        return StepResult(True, len(res) - 1, lam, res,
                          f"accepted at the floor: ||R|| = {ratio:.3g} x tol at iteration {k} "
                          f"({why})", floor=ratio, floor_at=k, floor_residual=rnorm)

    def _u_sys(self) -> np.ndarray:
        """Owned values of all unknowns in system (owned) order."""
        return self.sys.owned([f.x.array for f in self.sys.fields])

    def _backtrack(self, last_inc: tuple, lam: float, r_prev: float, free: np.ndarray):
        """Halve the last increment (displacements and load factor together, so the
        indirect-control constraint stays linear in it) while the residual exceeds
        ``backtrack`` x the previous one; ``(R, lam, ||R_free||)`` at the point kept, R = None
        if the kernel failed. Constrained rows keep their full increment (the step's
        prescribed values; a residual on the free rows only would accept them unmet)."""
        s, opt = self.sys, self.opt
        du, dlam = last_inc
        du.array[~free] = 0.0
        alpha = 1.0
        R, rnorm = None, np.inf
        for _ in range(opt.backtrack_steps):
            s.add_increment(du, -alpha / 2.0)
            lam -= dlam * alpha / 2.0
            alpha /= 2.0
            self.backtracks += 1
            if self._update_state():
                return None, lam, rnorm
            R = s.residual(lam)
            rnorm = s.norm(R.array_r[free])
            if rnorm <= opt.backtrack * r_prev:
                break
        return R, lam, rnorm

    def _line_search(self, du, lam: float, r0: float, free: np.ndarray) -> float:
        """Backtracking on ``||R_free||``: halve ``alpha`` on the free rows while the residual
        does not decrease (constrained rows always take the full increment)."""
        s = self.sys
        d_bc = du.copy()
        d_bc.array[free] = 0.0
        d_free = du.copy()
        d_free.array[~free] = 0.0
        s.add_increment(d_bc)
        alpha, applied = 1.0, 0.0
        for _ in range(self.opt.line_search_steps):
            s.add_increment(d_free, alpha - applied)
            applied = alpha
            if self._update_state() == 0:
                r = s.residual(lam).array_r
                if s.norm(r[free]) < r0:
                    break
            alpha *= 0.5
        # leave the fields at u + d_bc + applied * d_free, tell the caller nothing is left
        du.zeroEntries()
        return 0.0
