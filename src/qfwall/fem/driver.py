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
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from qfwall.cases.output import CurveWriter, RunLog
from qfwall.fem.newton import Control, Newton
from qfwall.fem.output import FieldWriter, load_checkpoint, save_checkpoint
from qfwall.fem.problem import Monitor, Problem

PHASES = ("strain", "kernel", "assembly", "solve")


class RunFailed(RuntimeError):
    """A step could not be solved even with the smallest increment."""


class Driver:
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
        self.history = np.asarray(loading["history"], dtype=float)
        if self.history.size < 2:
            raise ValueError(f"loading.history = {loading['history']!r}: give >= 2 vertices")
        self.control: Control | None = None
        if loading["control"] == "indirect":
            name = loading["monitor"]
            if name not in problem.monitors or problem.monitors[name].kind == "reaction":
                raise ValueError(f"loading.monitor = {name!r}: indirect control needs a point or "
                                 f"relative monitor; defined: {', '.join(problem.monitors)}")
            m = problem.monitors[name]
            self.control = Control(m.rows, m.weights, 0.0)
        self.rows: list[dict] = []
        self.cuts_total = 0

    # --- helpers ------------------------------------------------------------------------
    def _value(self, m: Monitor, arr: np.ndarray) -> float:
        return self.comm.allreduce(float(np.dot(m.weights, arr[m.rows])), op=MPI.SUM)

    def _u(self) -> np.ndarray:
        return self.p.u.x.array

    def _snapshot(self) -> list[np.ndarray]:
        return [f.x.array.copy() for f in self.p.system.fields]

    def _restore(self, snap: list[np.ndarray]) -> None:
        for f, a in zip(self.p.system.fields, snap, strict=True):
            f.x.array[:] = a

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
               "reaction": self._value(self.p.reaction, R), "newton_iterations": its,
               "cuts": cuts}
        row.update(self.p.state.energies())
        for name, m in self.p.monitors.items():
            row[name] = self._value(m, R if m.kind == "reaction" else self._u())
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
            step, seg, lam, cval = int(meta["step"]), int(meta["seg"]), meta["lam"], meta["c"]
            inc, peak, past_peak = meta["inc"], meta["peak"], bool(meta["past_peak"])
            self.log(f"restart from checkpoint at step {step} (load factor {lam:.6g})")
            append = True
            if rank == 0:
                _truncate_curves(out / "curves.csv", step)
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

        try:
            if not restart:
                res = self.newton.step(0.0, None)
                if not res.converged:
                    raise RunFailed(f"initial (prestress) step failed: {res.reason}")
                self._commit()
                cval = float(self.history[0]) if self.control is None else \
                    self._value(p.monitors[lc["monitor"]], self._u())
                emit(self._row(0, res.lam, cval, res.iterations, 0))
            nseg = self.history.size - 1
            while seg < nseg:
                if lc["max_steps"] and step >= lc["max_steps"]:
                    self.log(f"stop: loading.max_steps = {lc['max_steps']} reached")
                    break
                end = float(self.history[seg + 1])
                direction = np.sign(end - cval)
                if direction == 0:
                    seg += 1
                    continue
                cuts = 0
                snap = self._snapshot()
                while True:
                    target = cval + direction * inc
                    last = (target - end) * direction >= -1e-12 * max(abs(end), inc)
                    if last:
                        target = end
                    if self.control is None:
                        res = self.newton.step(target, None)
                    else:
                        self.control.target = target
                        res = self.newton.step(lam, self.control)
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
                        raise RunFailed(f"step {step + 1} failed after {cuts} cuts "
                                        f"(increment {inc:.3g} < min {lc['min_increment']:.3g} "
                                        f"or cuts > {lc['max_cuts']})")
                self._commit()
                step += 1
                lam, cval = res.lam, target
                if last:
                    seg += 1
                row = self._row(step, lam, cval, res.iterations, cuts)
                emit(row)
                if res.iterations <= lc["fast_iterations"] and cuts == 0:
                    inc = min(inc * lc["grow"], lc["max_increment"] or np.inf)
                r = abs(row["reaction"])
                if r > peak:
                    peak = r
                elif r < 0.99 * peak:
                    past_peak = True
                every = oc["checkpoint_every"]
                if ckpt is not None and every and step % every == 0:
                    save_checkpoint(ckpt, p, self.couplings,
                                    {"step": step, "seg": seg, "lam": lam, "c": cval, "inc": inc,
                                     "peak": peak, "past_peak": past_peak})
                if lc["stop_fraction"] > 0 and past_peak and r < lc["stop_fraction"] * peak:
                    self.log(f"stop: |reaction| {r:.4g} < {lc['stop_fraction']} x peak {peak:.4g}")
                    break
        finally:
            if curves is not None:
                curves.close()
            if writer is not None:
                writer.close()
        t = self._timers()
        total = time.perf_counter() - t_run
        self.log("timers (s, this rank): " + " ".join(f"{k} {t[k]:.3f}" for k in PHASES)
                 + f" total {total:.3f}; steps {step}, cuts {self.cuts_total}")
        self.timers = {**t, "total": total}
        return self.rows

    def _damage_increment(self) -> float:
        """Largest damage increment of the trial state over all points and ranks."""
        q = self.p.state
        local = float(np.max(q.trial[:, 0] - q.state[:, 0])) if q.n else 0.0
        return self.comm.allreduce(local, op=MPI.MAX)

    def _commit(self) -> None:
        self.p.state.commit()
        for c in self.couplings:
            c.commit()

    def _revert(self, snap) -> None:
        self.p.state.revert()
        for c in self.couplings:
            c.revert()
        self._restore(snap)


def _truncate_curves(path: Path, step: int) -> None:
    """Keep the header and the rows with ``step <= step`` (restart appends after them)."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines(keepends=True)
    keep = [lines[0]] + [ln for ln in lines[1:] if ln.strip() and int(ln.split(",")[0]) <= step]
    path.write_text("".join(keep))
