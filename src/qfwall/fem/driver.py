"""Load stepping: piecewise-linear histories, adaptive increments, step cutting, outputs.

The controlled quantity ``c`` (the load factor ``lambda`` in load control, a monitored
displacement in indirect control) follows the vertices of ``loading.history`` (monotonic
``[0, 1]``, cyclic ``[0, 1, 0, 2, 0, 3]``, alternated ``[0, 1, -1, 2, -2]``). Step 0 solves
``lambda = 0`` (prestress and fixed loads, held afterwards). Each step advances ``c`` by the
current increment without crossing a vertex. A converged step is committed (state, couplings,
fields), written (``curves.csv`` row, fields, checkpoint every N steps) and the increment
grows by ``grow`` when Newton took at most ``fast_iterations``; a failed step is reverted to
the committed state and retried with half the increment (logged), at most ``max_cuts`` times
in a row and never below ``min_increment``. A converged step whose largest damage increment
exceeds ``max_damage_increment`` is treated as failed too: near a peak a large step can
converge to a spurious equilibrium (several crack bands) that small steps never reach.

Load-level targets (``control = "indirect"``, ``targets = "load"``) and ``load_first``:
the bookkeeping of each segment is in :mod:`qfwall.fem.load_targets`.

``monitor = "arc_length"``: the monitor-controlled attempts advance the projection of the
displacements on the last committed increment (:mod:`qfwall.fem.arc_length`), re-based at
every commit like the dissipation path below.

``monitor = "dissipation"`` (with load-level targets): the monitor-controlled attempts
advance the energy released instead of a displacement (:mod:`qfwall.fem.energy_control`,
increments in J), re-based at every commit, restart and step back; each such attempt starts
from the secant extrapolation of the last two committed states (the constraint is singular
at the committed state itself), so the first one after step 0 (or after a restart from a
checkpoint without the state before) has none.

``max_step_backs = N``: when a step fails even with the smallest increment, the driver may go
back to the state before the last committed step (kept in memory: fields, material and
rebar states, stepping bookkeeping) and redo that step with a quarter of its increment, at
most N times per run: a step accepted within the (loose) tolerance can be an equilibrium
from which no continuation converges. The abandoned step's row is removed from
``curves.csv`` (step numbers skip it); its fields stay in the ParaView file.
``step_back_depth = K`` keeps the states before the last K committed steps. A step back
goes back L of them: L = 1, or one more than the last step back's L when the run failed
again before it had committed L + 1 steps since (it never got past the step that failed),
at most the K kept. Where a single step back is redone onto the same dead end over and over
(its redo increment a quarter each time, down to 1e-24 m: wall, secant steel, session 21),
the deeper ones redo a longer stretch of the path with smaller steps. A step back whose redo
increment would fall below ``min_increment`` goes one step deeper instead, and the run
fails when there is none left.

``predictor = "secant"``: a step's Newton iteration starts from the secant extrapolation of
the last two committed states, ``u_n + beta (u_n - u_{n-1})`` with ``beta`` the ratio of the
new to the last increment of the controlled quantity (the load factor under load control, the
monitor under indirect control, where the starting load factor is extrapolated alike), instead
of ``u_n``; not across a segment's vertex, and only for ``0 < beta <= predictor_max``. Only the
iteration's start changes: the step is still integrated from the committed state.
"""

from __future__ import annotations

import copy
import json
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from qfwall.cases.output import CurveWriter, RunLog, truncate_curves
from qfwall.fem.arc_length import ArcLengthPath
from qfwall.fem.energy_control import DissipationPath
from qfwall.fem.load_targets import LoadTargets
from qfwall.fem.newton import Control, Newton
from qfwall.fem.output import FieldWriter, load_checkpoint, save_checkpoint
from qfwall.fem.problem import Problem

PHASES = ("strain", "kernel", "assembly", "solve")
#: a file of this name in the output folder stops the run cleanly before the next step
STOP_FILE = "STOP"


class RunFailed(RuntimeError):
    """A step could not be solved even with the smallest increment."""


class Driver(LoadTargets):
    def __init__(self, problem: Problem, newton: Newton, loading: dict, output: dict,
                 out: Path | None, log: RunLog | None = None):
        self.p = problem
        self.newton = newton
        self.lc = loading
        self.oc = output
        self.out = out
        self.comm = problem.mesh.comm
        self.log = log or RunLog(None, self.comm.rank)
        self.couplings = problem.system.couplings
        self._failed_in_step = False  # an attempt of the current step failed (Coupling.retry)
        self.history = np.asarray(loading["history"], dtype=float)
        if self.history.size < 2:
            raise ValueError(f"loading.history = {loading['history']!r}: give >= 2 vertices")
        self.control: Control | None = None
        #: loading.monitor = "dissipation" / "arc_length": the path parameter (re-based at
        #: commits, restarts and step-backs)
        self.path: DissipationPath | ArcLengthPath | None = None
        if loading["control"] == "indirect":
            name = loading["monitor"]
            paths = {DissipationPath.name: DissipationPath, ArcLengthPath.name: ArcLengthPath}
            if name in paths and name not in problem.monitors:
                self.path = paths[name](problem.system)
                self.control = self.path.control
            elif name not in problem.monitors or problem.monitors[name].kind == "reaction":
                raise ValueError(f"loading.monitor = {name!r}: indirect control needs a point or "
                                 f"relative monitor, 'dissipation' (the energy path "
                                 f"parameter) or 'arc_length'; defined: "
                                 f"{', '.join(problem.monitors)}")
            else:
                m = problem.monitors[name]
                self.control = Control(m.rows, m.weights, 0.0)
        self.load_targets = self.control is not None and loading.get("targets") == "load"
        #: (step, lambda, monitor) of every limit point passed with load-level targets
        self.limit_points: list[tuple[int, float, float]] = []
        self.s = 1.0  # sign of d(monitor)/d(lambda) on loading branches (load-level targets)
        self.rows: list[dict] = []
        self.cuts_total = 0
        #: every Newton attempt (all go through :meth:`_step`): [attempts, iterations] in
        #: all and of those Newton did not converge (logged at the end of the run)
        self.attempts = {"all": [0, 0], "failed": [0, 0]}
        if loading.get("predictor", "none") not in ("none", "secant"):
            raise ValueError(f"loading.predictor = {loading['predictor']!r}: valid are none, "
                             "secant")
        #: the committed state before the last one, for the predictor: (fields, lambda,
        #: control value, segment) or None
        self._prev: tuple | None = None
        #: (lambda, control value) of the committed state
        self._now: tuple[float, float] = (0.0, 0.0)
        self.predicted = 0  # attempts started from an extrapolated state
        #: the states before the last committed steps, oldest first (loading.max_step_backs,
        #: at most loading.step_back_depth of them)
        self._backs: list[dict] = []
        self._back_level = 0   # L of the last step back (0: none yet)
        self._since_back = 0   # steps committed since the last step back
        self.step_backs = 0
        #: output.residuals: residuals.jsonl (rank 0), one line per Newton attempt
        self._res_file = None
        self._step_no = 0
        if output.get("residuals") and out is not None and self.comm.rank == 0:
            self._res_file = open(Path(out) / "residuals.jsonl", "a")  # noqa: SIM115

    # --- helpers ------------------------------------------------------------------------
    def _checkpoint(self, path: Path, meta: dict, sg: dict | None) -> None:
        """The committed state, the stepping bookkeeping ``meta``, the segment's (``sg_*``,
        NaN = None) and the state before (``prev*``: the paths' direction, the predictor)."""
        meta = {**meta, "s": self.s}
        if sg is not None:
            meta.update({f"sg_{k}": np.nan if v is None else float(v) for k, v in sg.items()})
        pf = None
        if self._prev is not None:
            pf = self._prev[0]
            meta.update(prev_lam=self._prev[1], prev_c=self._prev[2], prev_seg=self._prev[3])
        save_checkpoint(path, self.p, self.couplings, meta, pf)

    def _stop_requested(self) -> bool:
        """A file ``STOP`` in the output folder ends the run before the next step, with the
        ParaView and curve files closed (an interrupt under ``mpirun`` leaves the HDF5 file
        unreadable); rank 0 looks and removes it, every rank gets its answer."""
        if self.out is None:
            return False
        found = False
        if self.comm.rank == 0:
            f = Path(self.out) / STOP_FILE
            found = f.exists()
            if found:
                f.unlink()
        return bool(self.comm.bcast(found, root=0))

    def _control_value(self, lam: float) -> float:
        """The controlled quantity at the current fields: the monitor, or the path
        parameter (the dissipation path's depends on the load factor too)."""
        return self.control.value(self.comm, self.newton._u_sys(), lam)

    def _rebase(self, lam: float, cval: float) -> None:
        """Committed state changed (commit, restart, step back): the path's next step
        starts there (its direction from the state before, ``self._prev``)."""
        if self.path is not None:
            prev = None if self._prev is None else self.p.system.owned(self._prev[0])
            self.path.rebase(self.newton._u_sys(), lam, cval, prev)

    def _u(self) -> np.ndarray:
        return self.p.u.x.array

    def _snapshot(self) -> list[np.ndarray]:
        return [f.x.array.copy() for f in self.p.system.fields]

    def _restore(self, snap: list[np.ndarray]) -> None:
        for f, a in zip(self.p.system.fields, snap, strict=True):
            f.x.array[:] = a

    def _step(self, lam: float, control: Control | None, seg: int | None = None):
        """``newton.step`` from the committed state, or from its secant extrapolation
        (``loading.predictor``); the fields must hold the committed state."""
        prev = self._prev
        # the dissipation path always starts from the extrapolation: at the committed state
        # its constraint is singular (secant unloading: d tau = 0 for every increment), so
        # the first iteration needs a state that is loading; beta capped, not skipped
        on_path = control is not None and isinstance(self.path, DissipationPath)
        if prev is not None and (self.lc.get("predictor", "none") == "secant" or on_path) \
                and (seg is None or prev[3] == seg):
            lam_n, c_n = self._now
            fields_p, lam_p, c_p, _ = prev
            if control is None:
                num, den = lam - lam_n, lam_n - lam_p
            else:
                num, den = control.target - c_n, c_n - c_p
            beta = num / den if den != 0.0 else 0.0
            if on_path:
                beta = min(beta, self.lc.get("predictor_max", 2.0))
            if 0.0 < beta <= self.lc.get("predictor_max", 2.0):
                for f, a_p in zip(self.p.system.fields, fields_p, strict=True):
                    x = f.x.array
                    x += beta * (x - a_p)
                if control is not None:
                    lam = lam_n + beta * (lam_n - lam_p)
                self.predicted += 1
        for c in self.couplings:
            c.retry = self._failed_in_step
        res = self.newton.step(lam, control)
        self._failed_in_step = self._failed_in_step or not res.converged
        if res.converged and res.floor:
            self.log(f"step {self._step_no}: {res.reason}")
        for key in ("all",) if res.converged else ("all", "failed"):
            self.attempts[key][0] += 1
            self.attempts[key][1] += res.iterations
        if self._res_file is not None:
            self._res_file.write(json.dumps({
                "step": self._step_no, "control": "load" if control is None else "monitor",
                "target": lam if control is None else control.target,
                "newton_converged": res.converged, "reason": res.reason, "lam": res.lam,
                "secant_from": self.newton.switched_at, "residuals": res.residuals,
                "carried": self.newton.carried_residuals}) + "\n")
            self._res_file.flush()
        return res

    def _timers(self) -> dict[str, float]:
        t = dict(self.p.state.timers)
        t.update(self.p.system.timers)
        return t

    def columns(self) -> list[str]:
        cols = ["step", "load_factor", "control", "reaction", "newton_iterations", "cuts",
                "w_ext_total", "w_D_total", "w_mu_total"]
        cols += list(self.p.monitors)
        for c in self.couplings:
            cols += list(c.energies())
        return cols

    def _row(self, step: int, lam: float, ctrl: float, its: int, cuts: int) -> dict:
        R = self.newton.last_residual
        row = {"step": step, "load_factor": lam, "control": ctrl,
               "reaction": self.p.reaction.value(self.comm, R), "newton_iterations": its,
               "cuts": cuts}
        row.update(self.p.state.energies())
        for name, m in self.p.monitors.items():
            row[name] = m.value(self.comm, R if m.kind == "reaction" else self._u())
        for c in self.couplings:
            row.update(c.energies())
        return row

    # --- main loop ------------------------------------------------------------------------
    def run(self, restart: bool = False) -> list[dict]:
        lc, oc, p = self.lc, self.oc, self.p
        out = self.out
        rank = self.comm.rank
        ckpt = out / f"checkpoint_r{rank}.npz" if out is not None else None
        step, seg, lam, cval = 0, 0, 0.0, float(self.history[0])
        inc = lc["increment"]
        peak, past_peak = 0.0, False
        append = False
        if restart:
            meta = load_checkpoint(ckpt, p, self.couplings)
            prev_fields = meta.pop("prev_fields", None)
            step, seg, lam, cval = int(meta["step"]), int(meta["seg"]), meta["lam"], meta["c"]
            inc, peak, past_peak = meta["inc"], meta["peak"], bool(meta["past_peak"])
            self.s = meta.get("s", 1.0)
            self.log(f"restart from checkpoint at step {step} (load factor {lam:.6g})")
            if prev_fields is not None and "prev_lam" in meta:
                self._prev = (prev_fields, meta["prev_lam"], meta["prev_c"],
                              int(meta["prev_seg"]))
            self._now = (lam, cval)
            self._rebase(lam, cval)
            append = True
            if rank == 0:
                truncate_curves(out / "curves.csv", step)
        curves = CurveWriter(out / "curves.csv", self.columns(), rank, append=append) \
            if out is not None else None
        writer = None
        if out is not None and oc["fields"]:
            name = "fields.xdmf" if not restart else f"fields_from_step{step}.xdmf"
            writer = FieldWriter(out / name, p, self.couplings)
        t_prev = self._timers()
        t_run = time.perf_counter()

        def emit(row: dict) -> None:
            self.rows.append(row)
            if curves is not None:
                curves.write(row)
            nonlocal t_prev
            t = self._timers()
            dt = " ".join(f"{k} {t[k] - t_prev[k]:.3f}" for k in PHASES)
            t_prev = t
            self.log(f"step {row['step']:4d} lambda {row['load_factor']: .5e} control "
                     f"{row['control']: .5e} reaction {row['reaction']: .5e} newton "
                     f"{row['newton_iterations']:2d} cuts {row['cuts']} w_D {row['w_D_total']:.4e}"
                     f" | s: {dt}")
            if writer is not None and (row["step"] % oc["every"] == 0):
                writer.write(float(row["step"]))

        def checkpoint() -> None:  # the committed state and the loop's bookkeeping
            self._checkpoint(ckpt, {"step": step, "seg": seg, "lam": lam, "c": cval,
                                    "inc": inc, "peak": peak, "past_peak": past_peak}, sg)

        try:
            if not restart:
                res = self._step(0.0, None)  # (no predictor: nothing committed)
                if not res.converged:
                    raise RunFailed(f"initial (prestress) step failed: {res.reason}")
                self._commit()
                cval = float(self.history[0]) if self.control is None else \
                    (0.0 if self.path is not None else self._control_value(res.lam))
                self._rebase(res.lam, cval)
                emit(self._row(0, res.lam, cval, res.iterations, 0))
            nseg = self.history.size - 1
            sg = self._segment(lam, seg) if self.load_targets else None
            if restart and sg is not None:
                for key, v in meta.items():  # the segment's bookkeeping as checkpointed
                    if key.startswith("sg_"):
                        k = key[3:]
                        sg[k] = None if np.isnan(v) else (  # (NaN = None)
                            bool(v) if isinstance(sg.get(k), bool) else
                            int(v) if k in ("seg", "ext_step", "load_paused_to") else v)
            while seg < nseg:
                if lc["max_steps"] and step >= lc["max_steps"]:
                    self.log(f"stop: loading.max_steps = {lc['max_steps']} reached")
                    break
                if self._stop_requested():
                    saved = ckpt is not None and oc["checkpoint_every"] > 0
                    if saved:  # (always: the file on disk need not be this state's, e.g.
                        checkpoint()  # step 0, or a step number reused after a step-back)
                    self.log(f"stop: {out / STOP_FILE} found (removed): the run ends at the "
                             f"committed step {step}, files closed"
                             + (", checkpoint of this step written (--restart continues)"
                                if saved else ""))
                    break
                end = float(self.history[seg + 1])
                direction = np.sign(end - (lam if self.load_targets else cval))
                if direction == 0:
                    seg += 1
                    continue
                if self.load_targets and sg["seg"] != seg:
                    sg = self._segment(lam, seg)
                cuts = 0
                self._step_no = step + 1  # (residuals.jsonl)
                snap = self._snapshot()
                before = None if not lc.get("max_step_backs", 0) else {
                    "step": step, "seg": seg, "lam": lam, "cval": cval, "inc": inc,
                    "peak": peak, "past_peak": past_peak, "s": self.s,
                    "sg": copy.deepcopy(sg), "prev": self._prev, "now": self._now,
                    "nrows": len(self.rows)}
                stepped_back = False
                while True:
                    if self.load_targets:
                        res, target, last, inc = self._load_target_attempt(
                            sg, lam, cval, end, direction, inc, snap)
                    else:
                        target = cval + direction * inc
                        last = (target - end) * direction >= -1e-12 * max(abs(end), inc)
                        if last:
                            target = end
                        if self.control is None:
                            res = self._step(target, None, seg)
                        else:
                            self.control.target = target
                            res = self._step(lam, self.control, seg)
                    if res.converged:
                        dD = self._damage_increment()
                        if dD <= lc["max_damage_increment"] or not lc["max_damage_increment"] \
                                or inc / 2.0 < lc["min_increment"]:
                            break
                        res.converged = False
                        res.reason = (f"damage increment {dD:.3f} > loading.max_damage_increment "
                                      f"{lc['max_damage_increment']}")
                    self._revert(snap)
                    cuts += 1
                    self.cuts_total += 1
                    self.log(f"step {step + 1}: not converged ({res.reason}, {res.iterations} "
                             f"iterations, residuals {[f'{r:.2e}' for r in res.residuals[-3:]]}); "
                             f"cut {cuts}: increment {inc:.4g} -> {inc / 2:.4g}")
                    inc /= 2.0
                    if cuts > lc["max_cuts"] or inc < lc["min_increment"]:
                        if self._backs and self.step_backs < lc.get("max_step_backs", 0):
                            stepped_back = True
                            break
                        raise RunFailed(f"step {step + 1} failed after {cuts} cuts "
                                        f"(increment {inc:.3g} < min {lc['min_increment']:.3g} "
                                        f"or cuts > {lc['max_cuts']})")
                if stepped_back:
                    b = self._step_back(step + 1, curves)
                    if b is None:
                        raise RunFailed(f"step {step + 1} failed after {cuts} cuts and no step "
                                        "back is left whose redo increment is at least "
                                        f"loading.min_increment {lc['min_increment']:.3g} "
                                        f"(loading.step_back_depth "
                                        f"{lc.get('step_back_depth', 1)})")
                    step, seg, lam, cval, inc, peak, past_peak, sg = (
                        b["step"], b["seg"], b["lam"], b["cval"], b["inc"], b["peak"],
                        b["past_peak"], b["sg"])
                    self._rebase(lam, cval)
                    continue
                if before is not None:
                    before["fields"] = snap
                    before["state"] = self.p.state.state.copy()
                    before["couplings"] = [c.checkpoint() for c in self.couplings]
                    self._backs = [*self._backs, before][-lc.get("step_back_depth", 1):]
                self._since_back += 1
                self._commit()
                step += 1
                self._prev = (snap, lam, cval, seg)
                lam_prev, c_prev = lam, cval
                lam, cval = res.lam, target
                self._now = (lam, cval)
                self._rebase(lam, cval)
                if last:
                    seg += 1
                row = self._row(step, lam, cval, res.iterations, cuts)
                emit(row)
                if res.iterations <= lc["fast_iterations"] and cuts == 0:
                    inc = min(inc * lc["grow"], lc["max_increment"] or np.inf)
                if self.load_targets and not last:
                    action = self._track_limit(sg, step, lam_prev, c_prev, lam, cval, direction)
                    if action == "stop":
                        break
                    if action == "next":
                        seg += 1
                r = abs(row["reaction"])
                if r > peak:
                    peak = r
                elif r < 0.99 * peak:
                    past_peak = True
                every = oc["checkpoint_every"]
                if ckpt is not None and every and step % every == 0:
                    checkpoint()
                if lc["stop_fraction"] > 0 and past_peak and r < lc["stop_fraction"] * peak:
                    self.log(f"stop: |reaction| {r:.4g} < {lc['stop_fraction']} x peak {peak:.4g}")
                    break
        finally:
            if curves is not None:
                curves.close()
            if writer is not None:
                writer.close()
            if self._res_file is not None:
                self._res_file.close()
            # also when the run fails: the time per phase of what was done
            t = self._timers()
            total = time.perf_counter() - t_run
            self.log("timers (s, this rank): " + " ".join(f"{k} {t[k]:.3f}" for k in PHASES)
                     + f" total {total:.3f}; steps {step}, cuts {self.cuts_total}"
                     + (f", limit points {len(self.limit_points)}" if self.load_targets else "")
                     + "; Newton attempts {} ({} iterations), not converged {} ({} iterations)"
                     .format(*self.attempts["all"], *self.attempts["failed"]))
            ls = self.newton.solver
            self.log(f"linear solver (this rank): {ls.counts['setups']} factorisations "
                     f"({ls.times['setup']:.3f} s), {ls.counts['backsolves']} back-substitutions "
                     f"({ls.times['backsolve']:.3f} s)")
            if ls.secant_factor == "cholmod":
                self.log(f"CHOLMOD factorisations (solver.secant_factor): {ls.counts['cholmod']}"
                         f", of which {ls.counts['cholmod_fallbacks']} failed (not positive "
                         "definite) and were redone by MUMPS LDL^T")
            if self.newton.opt.floor_factor:
                self.log(f"attempts accepted at the residual floor: {self.newton.floor_accepts}")
            if self.newton.opt.carry_iterations:
                cr = self.newton.carried
                self.log(f"attempts on carried factors (solver.carry_iterations): "
                         f"{cr['tries']}, converged {cr['converged']}, iterations of the "
                         f"others {cr['wasted_iterations']}")
            if self.newton.opt.secant_memory:
                self.log(f"attempts started with the secant matrix (solver.secant_memory): "
                         f"{self.newton.secant_first}")
            self.timers = {**t, "total": total}
        return self.rows

    def _step_back(self, failed: int, curves: CurveWriter | None) -> dict | None:
        """Go back L committed steps (``loading.max_step_backs``, ``step_back_depth``: module
        docstring); the bookkeeping to resume with, the step number set past the failed one,
        or None when no kept state gives a redo increment >= ``min_increment``."""
        level = self._back_level + 1 if self._since_back <= self._back_level else 1
        level = min(level, len(self._backs))
        while level <= len(self._backs) and \
                self._backs[-level]["inc"] / 4.0 < self.lc["min_increment"]:
            level += 1
        if level > len(self._backs):
            return None
        b = self._backs[-level]
        del self._backs[-level:]
        self._back_level, self._since_back = level, 0
        self.step_backs += 1
        q = self.p.state
        q.state[:] = b["state"]
        q.trial[:] = b["state"]
        for c, data in zip(self.couplings, b["couplings"], strict=True):
            c.restore(data)
        self._restore(b["fields"])
        self.s, self._prev, self._now = b["s"], b["prev"], b["now"]
        abandoned = failed - 1
        del self.rows[b["nrows"]:]
        if curves is not None:
            curves.keep_steps(b["step"])
        sg = b["sg"]
        if sg is not None and sg.get("dlam_load") is not None:
            sg["dlam_load"] /= 4.0
        gone = (f"step {abandoned} abandoned (its row" if level == 1 else
                f"the {level} steps after it abandoned (their rows")
        self.log(f"step {failed} failed with the smallest increment: back {level} step"
                 f"{'s' if level > 1 else ''} to the state of step {b['step']} (lambda "
                 f"{b['lam']:.6g}); {gone} removed from curves.csv, fields stay in the ParaView "
                 f"file), redone with increment {b['inc']:.4g} -> {b['inc'] / 4:.4g} (step back "
                 f"{self.step_backs} of {self.lc['max_step_backs']})")
        return {**b, "step": abandoned, "inc": b["inc"] / 4.0, "sg": sg}

    def _damage_increment(self) -> float:
        """Largest damage increment of the trial state over all points and ranks."""
        q = self.p.state
        local = float(np.max(q.trial[:, 0] - q.state[:, 0])) if q.n else 0.0
        return self.comm.allreduce(local, op=MPI.MAX)

    def _commit(self) -> None:
        self._failed_in_step = False
        self.p.state.commit()
        for c in self.couplings:
            c.commit()

    def _revert(self, snap) -> None:
        self.p.state.revert()
        for c in self.couplings:
            c.revert()
        self._restore(snap)
