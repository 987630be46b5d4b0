"""One realization of a virtual test: :func:`run_test` -> :class:`Result`."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from qfwall.lattice.mesh import Lattice, generate
from qfwall.lattice.solver import Solver
from qfwall.lattice.spec import TestSpec, from_dict
from qfwall.lattice.virtual import build


@dataclass
class Result:
    """Curves (per-step arrays) and scalars of one realization.

    ``curves`` holds ``strain``/``stress`` (or the test's x/y, see ``info``), ``E_tot``,
    ``E_F``, ``E_mu``, ``E_E``, ``n_broken``, ``n_contacts``, ``closed_ratio``, ... ;
    ``scalars`` holds ``E``, ``nu``, ``E_nominal``, ``E_E0``, ``E_F0``, ``peak``,
    ``x_at_peak`` and counters. ``broken`` are beam indices in breaking order; ``lattice``,
    ``u`` and ``active`` describe the final state (for the crack-pattern picture).
    """

    seed: int
    curves: dict
    scalars: dict
    info: dict
    broken: np.ndarray
    u: np.ndarray
    active: np.ndarray
    contact_pairs: np.ndarray
    timers: dict = field(default_factory=dict)
    lattice: Lattice | None = None


def realization_seeds(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent streams for the mesh and the thresholds of realization ``seed``."""
    ss = np.random.SeedSequence(int(seed))
    a, b = ss.spawn(2)
    return np.random.default_rng(a), np.random.default_rng(b)


def make_lattice(spec: TestSpec, seed: int) -> Lattice:
    s = spec.specimen
    mesh_rng, _ = realization_seeds(seed)
    return generate(s.width, s.height, s.l_p, mesh_rng, s.randomness, s.notches)


def elastic_energy_peak(y: np.ndarray, E_E: np.ndarray) -> float:
    """E_E0: the largest elastic energy before the response first falls below half its
    peak after the peak (the pre-propagation maximum of fig. 5.1, not the late regain)."""
    if len(y) < 2:
        return float(E_E.max()) if len(E_E) else np.nan
    k = int(np.argmax(y))
    after = np.flatnonzero(y[k:] < 0.5 * y[k])
    end = k + int(after[0]) if len(after) else len(y) - 1
    return float(np.max(E_E[: end + 1]))


def run_test(spec: TestSpec | dict, seed: int, keep_lattice: bool = True, callback=None) -> Result:
    """Run one realization of ``spec`` (a :class:`TestSpec` or its nested-dict form).

    The mesh and the Weibull thresholds are drawn from independent streams of ``seed``.
    """
    if not isinstance(spec, TestSpec):
        spec = from_dict(spec)
    t0, c0 = time.perf_counter(), time.process_time()
    lattice = make_lattice(spec, seed)
    t_mesh = time.perf_counter() - t0
    problem = build(lattice, spec)
    _, thr_rng = realization_seeds(seed)
    solver = Solver(lattice, spec.material, problem, thr_rng, spec.solver)
    curves = solver.run(callback)
    info = dict(problem.info)
    x, y = curves[info["x"]], curves[info["y"]]
    sc = {
        "n_particles": lattice.n, "n_beams": lattice.nb, "n_broken": len(solver.broken),
        "not_converged": solver.not_converged,
        "E_F0": float(curves["E_F"][-1]),
        "E_E0": elastic_energy_peak(y, curves["E_E"]),
        "peak": float(np.max(y)) if np.max(y) > 0 else float(np.min(y)),
        "x_at_peak": float(x[np.argmax(y)] if np.max(y) > 0 else x[np.argmin(y)]),
        "E_mu_end": float(curves["E_mu"][-1]),
        # solver work: event-driven removals, increments solved with contacts, iterations
        "n_events": solver.n_events, "n_nonlinear_steps": solver.n_nonlinear,
        "backtracks": solver.n_backtracks,
        "iterations": int(np.sum(curves["iterations"])),
        "gmres_iterations": solver.cls.n_iter,
        "factorizations": solver.ls.n_factor + solver.cls.base.n_factor,
        "lu_solves": solver.ls.n_lu_solve + solver.cls.base.n_lu_solve,
        "anti_cycling_tangents": solver.n_flips,
    }
    sc.update(_elastic(solver.elastic, info, spec))
    timers = dict(solver.timers, mesh=t_mesh, total=time.perf_counter() - t0)
    # parts of "solve": SuperLU factorizations and triangular solves
    timers["lu_factor"] = solver.ls.t_factor + solver.cls.base.t_factor
    timers["lu_solve"] = solver.ls.t_lu_solve + solver.cls.base.t_lu_solve
    sc["elapsed"] = timers["total"]
    sc["cpu"] = time.process_time() - c0
    pairs = np.column_stack((solver.contacts.ci, solver.contacts.cj))
    return Result(
        seed=int(seed), curves=curves, scalars=sc, info=info,
        broken=np.array(solver.broken, np.int64), u=solver.u.reshape(-1, 3),
        active=solver.active.copy(), contact_pairs=pairs, timers=timers,
        lattice=lattice if keep_lattice else None,
    )


def _elastic(first: dict | None, info: dict, spec: TestSpec) -> dict:
    """E and ν from the first equilibrium of the intact lattice (before any beam breaks):
    central-zone strains (``E``, ``nu``) and the nominal strain (``E_nominal``)."""
    nan = float("nan")
    out = {"E": nan, "nu": nan, "E_nominal": nan}
    if first is None or "eps_yy_c" not in first:
        return out
    if spec.test.kind == "shear":
        out["G"] = float(first["stress"] / first["gamma_c"])
        return out
    ax, la = info["axis"], info["lateral"]
    if ax not in ("x", "y") or not la:
        return out
    e_ax, e_la, s = first[f"eps_{ax}{ax}_c"], first[f"eps_{la}{la}_c"], first["stress"]
    if e_ax != 0:
        out["E"] = float(s / e_ax)
        out["nu"] = float(-e_la / e_ax)
        out["E_nominal"] = float(s / first["strain"])
    return out


def elastic_properties(spec: TestSpec | dict, seed: int) -> dict:
    """E, ν (central zone) and E_nominal of the intact lattice: one linear step of the
    test with no beam allowed to break (``solver.max_removals = 0``)."""
    spec = spec if isinstance(spec, TestSpec) else from_dict(spec)
    spec.loading.path = [0.0, 1e-6]
    spec.loading.increment = 1e-6
    spec.solver.max_removals = 0
    lattice = make_lattice(spec, seed)
    problem = build(lattice, spec)
    solver = Solver(lattice, spec.material, problem, realization_seeds(seed)[1], spec.solver)
    solver.run()
    return _elastic(solver.elastic, problem.info, spec)
