"""Load-level targets of :class:`qfwall.fem.driver.Driver` (a mixin: the methods use the
driver's ``_step``, ``_revert``, ``_control_value``, ``_damage_increment``, ``log``,
``lc``, ``s``, ``control``, ``path``, ``history``, ``limit_points`` and ``_step_no``).

Load-level targets (``control = "indirect"``, ``targets = "load"``): the vertices are load
factor levels, but every step is solved under indirect control: the monitor advances by the
increment (monitor units) in the direction ``m`` that moves ``lambda`` toward the vertex
(``m = sign(vertex - lambda)`` times ``s``, ``s = +1`` when the monitor grows with the load;
the first step of a segment that moves ``lambda`` away flips ``s``). ``lambda`` may decrease
while the monitor advances (a limit point: logged); the segment ends when ``lambda`` reaches
the vertex: a step whose ``lambda`` crosses it (or whose linear prediction from the last
step's ``d lambda / d c`` does) is replaced by a load-controlled step to the vertex exactly;
if that fails, the monitor increment shrinks to land short of it by interpolation (0.9 of
the way), and load control is tried again within 2 % of the segment's range. When
``lambda`` falls below its extreme of the segment by ``limit_drop`` x the segment's range,
the vertex is taken as unreachable: ``at_limit = "stop"`` ends the run, ``"next"`` ends the
segment there (e.g. unload), ``"follow"`` goes on along the descending branch.

``load_first`` (with load-level targets): each step is first tried under load control,
``lambda + dlam`` toward the level (``dlam`` starts at ``load_increment``, grows by ``grow``
after fast steps, i.e. of at most ``load_fast_iterations`` Newton iterations, default
``fast_iterations``, halves after a failure), and only when that fails under indirect control
of the monitor as above; past a limit point of the segment the monitor alone controls,
until ``lambda`` rises above the limit point again: then load control comes first again,
``dlam`` from ``load_increment`` afresh (h = 0.03 m wall, session 12: without that reset the
halvings near the first limit point, 1.87 MN, had left ``dlam`` below 1e-3 x the range, and
every later step was monitor-controlled, down to increments of 1e-7 m at 2.64 MN, where
load steps of 0.1-0.5 MN from the same state converged in 6-16 iterations).
``load_pause = N``: after a step whose load-controlled attempt failed, its cut attempts
and the next N steps of the segment go straight to the monitor (their load-controlled
attempts would start from the halved ``dlam`` in the same region: on the alternated wall
history, session 16, 135 such failures took 10 675 iterations, 30 % of the run, where
the monitor-controlled step after each converged in 8-16).
``load_retries = N``: up to N halvings of ``dlam`` under load control within the step before
the monitor-controlled attempt, and no growth after a step that needed one (h = 0.03 m wall,
2.0 MN: a failed load step followed by a failed monitor attempt, 25-80 iterations each, where
half the load increment converged in 2-4 iterations).
Measured on the wall (h = 0.10, 1.55 MN): the monitor-controlled secant iteration stagnated
where load-controlled steps converged in 1-4 iterations (crack snaps the monitor u9 - u10
hardly sees), so the experiment's own control comes first.
"""

from __future__ import annotations

import numpy as np


class LoadTargets:
    """Segments toward load levels under indirect control, load control first, limit
    points (see the module docstring)."""

    # --- load-level targets ------------------------------------------------------------
    def _segment(self, lam: float, seg: int) -> dict:
        """Bookkeeping of one segment: start and extreme of lambda, last slope, flags."""
        return {"seg": seg, "lam0": lam, "ext": lam, "ext_step": None, "slope": None,
                "first": True, "flipped": False, "in_limit": False, "land_failed": False,
                "load_paused_to": -1}  # (loading.load_pause: last step without load control)

    def _load_target_attempt(self, sg: dict, lam: float, cval: float, end: float,
                             direction: float, inc: float, snap) -> tuple:
        """One attempt of a step toward the load level ``end``: ``(result, monitor value,
        last, increment)`` (see the module docstring)."""
        ctrl = self.control
        arc = self.path is not None and self.path.name == "arc_length"
        # (the arc length always advances: along the last increment, reversed at a reversal
        # of the history; a monitor advances in the direction that moves lambda to the level)
        mdir = 1.0 if arc else direction * self.s
        slope = sg["slope"]
        pred = lam + slope * mdir * inc if slope is not None else None
        first = self._load_first(sg, lam, end, direction, snap)
        if first is not None:
            return first[0], self._control_value(first[0].lam), first[1], inc
        if arc and sg["first"] and self._prev is not None \
                and (lam - self._prev[1]) * direction < 0:
            # a reversal: the arc length's direction (the last increment) would load on
            self.path.reverse(self.newton._u_sys(), lam, cval)
        if pred is None or (pred - end) * direction < 0:
            ctrl.target = cval + mdir * inc
            res = self._step(lam, ctrl, sg["seg"])
            if not res.converged:
                return res, ctrl.target, False, inc
            moved = (res.lam - lam) * direction
            # (not on a path: its parameter grows along the path whichever way lambda goes)
            if sg["first"] and not sg["flipped"] and moved < 0 and self.path is None:
                # the monitor decreases as lambda grows: flip s and redo the step
                self._revert(snap)
                sg["flipped"] = True
                self.s = -self.s
                self.log(f"load-level targets: lambda moved away from {end:g} with the monitor "
                         f"{'increasing' if mdir > 0 else 'decreasing'}: monitor direction "
                         "flipped")
                return self._load_target_attempt(sg, lam, cval, end, direction, inc, snap)
            if (res.lam - end) * direction < 0:
                return res, ctrl.target, False, inc
            pred = res.lam
            self._revert(snap)
        frac = (end - lam) / (pred - lam) if pred != lam else 0.5
        new_inc = inc * 0.9 * min(max(frac, 0.05), 1.0)
        # the step would reach or cross the vertex: land on it under load control (after a
        # failed landing in this segment, only once within 2 % of the segment's range)
        if not sg["land_failed"] or abs(end - lam) <= 0.02 * abs(end - sg["lam0"]):
            res = self._step(end, None, sg["seg"])
            if res.converged:
                return res, self._control_value(res.lam), True, inc
            self._revert(snap)
            sg["land_failed"] = True
            self.log(f"load-level targets: landing on {end:g} under load control failed "
                     f"({res.reason}); monitor increment {inc:.4g} -> {new_inc:.4g}")
        ctrl.target = cval + mdir * new_inc
        res = self._step(lam, ctrl, sg["seg"])
        if res.converged and (res.lam - end) * direction >= 0:  # crossed again
            res.converged, res.reason = False, "crossed the load level again"
        return res, ctrl.target, False, new_inc

    # --- load control first ---------------------------------------------------------------
    def _load_first(self, sg: dict, lam: float, end: float, direction: float,
                    snap) -> tuple | None:
        """``loading.load_first``: the step under load control, ``lambda + dlam`` toward the
        level (``dlam`` grows after fast steps, halves after a failure); ``(result, last)``
        when it converges, else ``None`` (the monitor-controlled attempt follows). Skipped
        past a limit point of the segment, where the load factor cannot grow."""
        lc = self.lc
        if not lc.get("load_first", False) or sg["in_limit"]:
            return None
        if self._step_no <= sg["load_paused_to"]:
            return None  # loading.load_pause: the monitor for a few steps after a failure
        largest = lc.get("max_load_increment") or np.inf
        if sg.get("dlam_load") is None:
            sg["dlam_load"] = min(lc.get("load_increment") or 0.02 * abs(end - sg["lam0"]),
                                  largest)
        retries = lc.get("load_retries", 0)
        for attempt in range(retries + 1):
            dl = sg["dlam_load"]
            if dl < 1e-3 * abs(end - sg["lam0"]):
                return None  # load control keeps failing here: the monitor takes over
            target = lam + direction * dl
            last = (target - end) * direction >= -1e-12 * max(abs(end), dl)
            if last:
                target = end
            res = self._step(target, None, sg["seg"])
            cap = lc["max_damage_increment"]
            if res.converged and cap and self._damage_increment() > cap:
                res.converged = False  # e.g. snapped through the peak to a broken state
                res.reason = f"damage increment > loading.max_damage_increment {cap}"
            if res.converged:
                # (with load_retries: no growth on a step that needed a retry, as a cut
                # monitor-controlled step does not grow either)
                fast = lc.get("load_fast_iterations") or lc["fast_iterations"]
                if res.iterations <= fast and attempt == 0:
                    sg["dlam_load"] = min(dl * lc["grow"], largest)
                return res, last
            self._revert(snap)
            sg["dlam_load"] = dl / 2.0
            then = "load control again" if attempt < retries else "monitor control"
            pause = lc.get("load_pause", 0)
            if attempt == retries and pause:
                # this step's cut attempts and the next ``pause`` steps (step numbers)
                sg["load_paused_to"] = self._step_no + pause
                then += f" (and for the next {pause} step(s): loading.load_pause)"
            self.log(f"load control to lambda {target:.6g} failed ({res.reason}, "
                     f"{res.iterations} iterations): {then}; load increment {dl:.4g} -> "
                     f"{dl / 2:.4g}")
        return None

    def _track_limit(self, sg: dict, step: int, lam0: float, c0: float, lam: float,
                     cval: float, direction: float) -> str:
        """Slope, extreme of lambda and limit points after a committed step; returns
        ``"stop"`` / ``"next"`` when the vertex is taken as unreachable, else ``""``."""
        lc = self.lc
        sg["first"] = False
        sg["slope"] = (lam - lam0) / (cval - c0) if cval != c0 else None
        if (lam - sg["ext"]) * direction > 0:
            if sg["in_limit"]:
                # hardening again: load control comes first again, from a fresh increment
                # (the halvings near the limit point would otherwise have left it below the
                # threshold for good: h = 0.03 m wall, monitor steps from 1.87 MN on)
                sg["dlam_load"] = None
                self.log(f"load-level targets: step {step}: lambda {lam:.6g} above the limit "
                         f"point {sg['ext']:.6g} again" + (": load control first again"
                                                           if lc.get("load_first") else ""))
            sg.update(ext=lam, ext_step=step, in_limit=False)
            return ""
        if not sg["in_limit"]:
            sg["in_limit"] = True
            self.limit_points.append((step - 1, lam0, c0))
            self.log(f"load-level targets: limit point at step {step - 1} (lambda {lam0:.6g}, "
                     f"monitor {c0:.6g}): lambda decreases while the monitor advances")
        drop = (sg["ext"] - lam) * direction
        span = abs(sg["ext"] - sg["lam0"])
        if lc["at_limit"] != "follow" and span > 0 and drop > lc["limit_drop"] * span:
            self.log(f"load-level targets: lambda {lam:.6g} is {drop:.4g} below the extreme "
                     f"{sg['ext']:.6g} of the segment (> loading.limit_drop {lc['limit_drop']} x "
                     f"{span:.4g}): vertex {self.history[sg['seg'] + 1]:g} taken as "
                     f"unreachable, at_limit = {lc['at_limit']}")
            return lc["at_limit"]
        return ""
