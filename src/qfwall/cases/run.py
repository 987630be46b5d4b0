"""``qfwall run CASE.toml --out DIR [--set section.key=value ...] [--restart]``.

A generic finite-element case: a mesh (``[mesh] kind = ...``, see
:data:`qfwall.fem.mesh.MESH_BUILDERS`), materials per region, Dirichlet conditions,
tractions and point forces (loaded: x load factor; else held prestress), monitors, a
loading history, solver and output options. Sections registered by other rooms through
:func:`qfwall.fem.coupling.register_coupling` (e.g. ``[rebar]``) add couplings. Works under
``mpirun``. ``qfwall run --keys`` prints every key with its default and doc.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
from pathlib import Path

from qfwall.cases.config import (
    REQUIRED,
    CaseError,
    Key,
    ListOf,
    Table,
    add_case_arguments,
    case_from_args,
    document,
    in_range,
    non_negative,
    positive,
    resolve,
)


def _floor_factor(x: float) -> str | None:
    """solver.floor_factor: 0 (off) or a factor above 1 on the tolerance."""
    return None if x == 0.0 or x > 1.0 else "must be 0 (off) or > 1"


MATERIAL = {
    "regions": Key([], "mesh regions of this material; [] = every cell no other material "
                   "claims", list),
    "elastic": Key(False, "linear elastic region (no damage state), e.g. RC wall beams", bool),
    "E": Key(REQUIRED, "Young's modulus (Pa)", float, check=positive),
    "nu": Key(0.2, "Poisson's ratio", float, check=in_range(-1.0, 0.5, True, True)),
    "eps0": Key(1e-4, "damage threshold strain (mean if random)", float, check=positive),
    "B0": Key(0.0, "softening parameter (m^3/J); 0 = from G_F and the element size", float,
              check=non_negative),
    "G_F": Key(0.0, "fracture energy (J/m^2) for B0 = 2h/(G_F - Y0 h) per cell (eq. 4.63)",
               float, check=non_negative),
    "h": Key(0.0, "element size (m) of the regularisation; 0 = (cell volume)^(1/d)", float,
             check=non_negative),
    "k0": Key(4.5, "confinement parameter k0", float, check=non_negative),
    "formulation": Key("consolidation", "damage formulation", str,
                       choices=("mazars", "dissipation", "consolidation")),
    "alpha0": Key(6.5, "closure parameter alpha0 (eq. 4.70)", float, check=positive),
    "mu0": Key(2.89, "friction coefficient mu0 (eq. 4.75)", float, check=non_negative),
    "closure": Key(True, "progressive crack closure on", bool),
    "friction": Key(True, "crack friction on", bool),
    "D_max": Key(1.0 - 1e-6, "damage cap", float, check=in_range(0.0, 1.0, True, True)),
    "closure_floor": Key(1e-3, "floor of the closure reference r = max(I_max, closure_floor "
                         "eps0) of eq. 4.70 (1e-3 = spec; ~1 spreads theta's open/closed "
                         "transition of never-opened cracks over tr eps_f ~ eps0: continuous "
                         "at Newton scale)", float, check=positive),
    "open_crack_cap": Key(False, "friction cone also on open cracks, mirrored: q <= mu0 "
                          "|tr sig_f| (false = spec; true makes sigma(eps) continuous at "
                          "tr sig_f = 0)", bool),
    "eps0_law": Key("none", "random eps0 per cell", str, choices=("none", "normal")),
    "eps0_cv": Key(0.0, "coefficient of variation of eps0", float, check=in_range(0.0, 1.0)),
    "B0_law": Key("none", "random factor (mean 1) on B0 per cell", str,
                  choices=("none", "lognormal", "weibull")),
    "B0_cv": Key(0.0, "coefficient of variation of the B0 factor", float,
                 check=in_range(0.0, 1.0)),
}

SCHEMA = {
    "title": Key("", "free text", str),
    "fe": {
        "degree": Key(1, "Lagrange degree of the displacement (1 or 2)", int, choices=(1, 2)),
        "quadrature_degree": Key(0, "quadrature degree of the state; 0 = automatic", int,
                                 check=non_negative),
    },
    "random": {"seed": Key(0, "seed of the per-cell random fields", int, check=non_negative)},
    "materials": Table(MATERIAL, "materials by name ([materials.NAME])"),
    "dirichlet": ListOf({
        "boundary": Key(REQUIRED, "named boundary of the mesh", str),
        "components": Key([0, 1, 2], "displacement components (0=x, 1=y, 2=z)", list),
        "value": Key(0.0, "prescribed displacement (m)", float),
        "loaded": Key(False, "true: value x load factor; false: held constant", bool),
    }, "prescribed displacements ([[dirichlet]])"),
    "tractions": ListOf({
        "boundary": Key(REQUIRED, "named boundary of the mesh", str),
        "traction": Key([], "surface force vector (Pa); [] = none", list),
        "pressure": Key(0.0, "pressure p (Pa): adds the traction -p n (n outward normal)",
                        float),
        "loaded": Key(True, "true: x load factor; false: prestress applied first and held",
                      bool),
        "sign": Key("both", "loaded traction applied for: both signs of the load factor "
                    "(x lambda), positive (x max(lambda, 0)) or negative (x min(lambda, 0)); "
                    "e.g. a jack on each end that only pushes", str,
                    choices=("both", "positive", "negative")),
    }, "surface tractions ([[tractions]])"),
    "point_forces": ListOf({
        "point": Key(REQUIRED, "point (m); applied at the nearest node", list),
        "force": Key(REQUIRED, "force vector (N)", list),
        "loaded": Key(True, "true: x load factor; false: prestress applied first and held",
                      bool),
    }, "point forces ([[point_forces]])"),
    "monitors": ListOf({
        "name": Key(REQUIRED, "column name in curves.csv", str),
        "kind": Key("point", "point: u_c at the nearest node; relative: u_c(point) - "
                    "u_c(point2); reaction: sum of nodal reactions on a boundary", str,
                    choices=("point", "relative", "reaction")),
        "point": Key([0.0, 0.0, 0.0], "point (m)", list),
        "point2": Key([0.0, 0.0, 0.0], "second point (relative)", list),
        "boundary": Key("", "boundary (reaction)", str),
        "component": Key(0, "component", int, check=non_negative),
        "scale": Key(1.0, "factor on the monitored value (e.g. -1 turns the clamped face's "
                     "reaction into the applied force)", float),
    }, "monitored quantities ([[monitors]])"),
    "loading": {
        "control": Key("load", "load: the load factor follows history; indirect: the monitor "
                       "`loading.monitor` follows history and the load factor is an unknown",
                       str, choices=("load", "indirect")),
        "monitor": Key("", "controlled monitor (indirect control): the name of a point or "
                       "relative [[monitors]] entry; 'arc_length' (updated normal plane: "
                       "the RMS projection of the displacements on the last increment, m; "
                       "qfwall.fem.arc_length); or 'dissipation' for the energy path "
                       "parameter (Verhoosel et al. 2009; J; force loading; singular where "
                       "nothing dissipates: with targets = load and load_first, see "
                       "qfwall.fem.energy_control)", str),
        "targets": Key("control", "indirect control: control = the history gives monitor "
                       "values; load = the history gives load-factor levels, each step advances "
                       "the monitor in the direction that moves the load factor toward the next "
                       "level (through limit points), the last step of a segment lands on the "
                       "level under load control", str, choices=("control", "load")),
        "at_limit": Key("follow", "targets = load, once the load factor has fallen below its "
                        "extreme of the segment by limit_drop x the segment's range (the level "
                        "is beyond a limit point): follow = go on along the descending branch, "
                        "next = end the segment there, stop = end the run", str,
                        choices=("follow", "next", "stop")),
        "load_first": Key(False, "targets = load: solve each step under load control first "
                          "(load-factor increment load_increment, grown after fast steps, "
                          "halved after failures), under indirect control of the monitor only "
                          "when that fails (limit points) and past a limit point", bool),
        "load_retries": Key(0, "load_first: halvings of the load increment tried under load "
                            "control within a step before the monitor-controlled attempt (a step "
                            "that needed one does not grow the increment); 0 = straight to the "
                            "monitor", int, check=non_negative),
        "load_pause": Key(0, "load_first: after a step whose load-controlled attempt failed "
                          "(after its load_retries), its cut attempts and the next N steps "
                          "of the segment go straight to the monitor; 0 = try load control "
                          "at every step", int, check=non_negative),
        "load_increment": Key(0.0, "load_first: first load-factor increment of a segment "
                              "(0 = 2 % of the segment's range)", float, check=non_negative),
        "load_fast_iterations": Key(0, "load_first: a load-controlled step with at most "
                                    "this many Newton iterations grows the load increment "
                                    "(x grow); 0 = fast_iterations", int,
                                    check=non_negative),
        "max_load_increment": Key(0.0, "load_first: largest load-factor increment (0 = no "
                                  "limit)", float, check=non_negative),
        "limit_drop": Key(0.1, "targets = load: drop of the load factor below the segment's "
                          "extreme, as a fraction of the segment's range, that makes the level "
                          "unreachable (at_limit)", float, check=in_range(0.0, 1.0, True, False)),
        "history": Key([0.0, 1.0], "vertices of the piecewise-linear history of the controlled "
                       "quantity (e.g. [0,1,0,2] cyclic, [0,1,-1,2,-2] alternated); load-factor "
                       "levels with targets = load", list),
        "increment": Key(0.02, "initial increment of the controlled quantity (monitor units "
                         "under indirect control, also with targets = load)", float,
                         check=positive),
        "min_increment": Key(1e-6, "smallest increment before the run fails (same units as "
                             "increment)", float, check=positive),
        "max_increment": Key(0.0, "largest increment (same units as increment); 0 = no limit",
                             float, check=non_negative),
        "grow": Key(1.5, "increment factor after a fast step", float, check=positive),
        "fast_iterations": Key(4, "a step with at most this many Newton iterations is fast", int,
                               check=non_negative),
        "max_cuts": Key(8, "largest number of successive cuts (halvings) of one step", int,
                        check=non_negative),
        "max_damage_increment": Key(0.2, "cut a converged step whose largest damage increment "
                                    "at a point exceeds this; 0 = no limit", float,
                                    check=in_range(0.0, 1.0)),
        "predictor": Key("none", "start of a step's Newton iteration: none = the committed "
                         "state; secant = its extrapolation u_n + beta (u_n - u_{n-1}) from the "
                         "last two committed steps of the segment (beta = ratio of the "
                         "controlled quantity's increments)", str, choices=("none", "secant")),
        "predictor_max": Key(2.0, "predictor = secant: largest beta used (larger: no "
                             "extrapolation)", float, check=positive),
        "max_step_backs": Key(0, "when a step fails with the smallest increment, go back to "
                              "the state before the last committed step and redo it with a "
                              "quarter of its increment, at most this many times per run (0 = "
                              "off: the run fails)", int, check=non_negative),
        "step_back_depth": Key(1, "max_step_backs: the states before this many committed steps "
                               "are kept; a step back goes one step back, or one more than the "
                               "last one when the run failed again before it got past the step "
                               "that failed then, and deeper where the redo increment would be "
                               "below min_increment (no state left: the run fails)", int,
                               check=positive),
        "max_steps": Key(0, "stop after this many steps; 0 = no limit", int, check=non_negative),
        "stop_fraction": Key(0.0, "stop once past the peak when |reaction| < this x peak", float,
                             check=in_range(0.0, 1.0)),
        "reaction_boundary": Key("", "boundary of the `reaction` column; '' = the loaded "
                                 "Dirichlet conditions", str),
        "reaction_component": Key(0, "component of the reaction", int, check=non_negative),
    },
    "solver": {
        "linear": Key("mumps", "linear solver", str, choices=("mumps", "gmres-gamg", "hypre")),
        "rtol": Key(1e-8, "Newton: residual tolerance relative to reaction/external force",
                    float, check=positive),
        "atol": Key(1e-9, "Newton: absolute residual floor (N)", float, check=positive),
        "max_iterations": Key(25, "Newton iterations per step", int, check=positive),
        "line_search": Key(False, "backtracking line search (load control)", bool),
        "tangent": Key("consistent", "Newton matrix: consistent (the law's tangent, quadratic); "
                       "secant ((1 - D + theta D) C at damaged points: fixed point, linear but "
                       "robust under force control); auto (consistent, then secant within the "
                       "step after `auto_switch` non-decreasing residuals); implex (IMPL-EX, "
                       "Oliver et al. 2008: damage, closure and friction return extrapolated from "
                       "the last steps, so each step is a linear problem, then the law's implicit "
                       "update at its solution; the error is the extrapolation's: on the RC "
                       "wall far too large at affordable steps, README; needs loading.control "
                       "= 'load')", str,
                       choices=("consistent", "secant", "auto", "implex")),
        "implex_rho_max": Key(0.0, "implex: largest ratio rho of a step's to the last step's "
                              "load increment in the extrapolation D~ = D_n + rho (D_n - "
                              "D_{n-1}), also of the friction return factor (<= 4; 0 across a "
                              "reversal); 0 = the damage and closure of the last commit (lagged "
                              "by one step), no friction return in the extrapolated stress",
                              float, check=in_range(0.0, 4.0)),
        "auto_switch": Key(2, "auto: successive non-decreasing residuals before the switch",
                           int, check=positive),
        "auto_from_best": Key(False, "auto: at the switch, continue with the secant matrix from "
                              "the consistent phase's iterate of lowest residual (the step's "
                              "start included) instead of the last one, when that is worse",
                              bool),
        "secant_max_iterations": Key(80, "iteration cap with the secant matrix", int,
                                     check=positive),
        "secant_refactor": Key(1, "secant: assemble and factorise the matrix every N "
                               "iterations, back-substitutions with the last factors between "
                               "(1 = every iteration)", int, check=positive),
        "acceleration": Key("none", "secant fixed point: none or anderson (Anderson mixing of "
                            "the last anderson_depth iterates; use with secant_refactor > 1)",
                            str, choices=("none", "anderson")),
        "anderson_depth": Key(5, "Anderson: previous iterates combined", int, check=positive),
        "anderson_patience": Key(10, "Anderson: plain secant for the rest of the step after "
                                 "this many iterations without a new lowest residual; 0 = never",
                                 int, check=non_negative),
        "anderson_restart": Key(True, "Anderson: forget the history when an iteration did not "
                                "lower the residual (false: keep it, so an unstable mode of the "
                                "fixed point can be cancelled)", bool),
        "anderson_reset_on_refactor": Key(True, "Anderson: forget the history when the secant "
                                          "matrix is re-factorised", bool),
        "secant_refactor_rate": Key(0.0, "secant: also re-factorise when an iteration with old "
                                    "factors reduced the residual by less than this factor; "
                                    "0 = off", float, check=in_range(0.0, 1.0)),
        "secant_refactor_on_stall": Key(True, "secant: also re-factorise after an iteration "
                                        "that did not lower the residual (false: keep the "
                                        "factors for all secant_refactor iterations)", bool),
        "secant_cholesky": Key(True, "factorise the symmetric secant matrix as LDL^T (MUMPS) "
                               "instead of LU", bool),
        "secant_bulk": Key("closure", "bulk factor of the secant matrix: closure (the slope "
                           "3K (theta + (x - x_n) dtheta/dx) of a crack closing within the step, "
                           "never below theta) or theta (1 - D + theta D, as the shear)", str,
                           choices=("closure", "theta")),  # fem.secant.SECANT_BULK
        "stall_window": Key(0, "secant: cut the step early when the residual's mean rate over "
                            "the last N iterations predicts the tolerance is not reached within "
                            "secant_max_iterations (checked from iteration 2N; 0 = off)", int,
                            check=non_negative),
        "patience": Key(0, "give an attempt up (cut) after this many iterations without a new "
                        "lowest residual of the step (0 = off; auto_from_best: counted again "
                        "from the switch): the wall's failed attempts reach their lowest "
                        "residual early and wander for 50-80 iterations", int,
                        check=non_negative),
        "floor_factor": Key(0.0, "floor acceptance (0 = off, else > 1): an attempt that "
                            "stagnates (floor_window iterations without a new lowest "
                            "||R|| / tol), reaches its cap, runs out of patience or diverges is "
                            "accepted at its iterate of lowest ||R|| / tol when that is at most "
                            "this factor (the wall's failed attempts hover at 1-1.5 x tol for "
                            "50-80 iterations)", float, check=_floor_factor),
        "floor_window": Key(10, "floor acceptance: iterations without a new lowest ||R|| / tol "
                            "before an attempt within floor_factor x tol ends accepted", int,
                            check=positive),
        "secant_memory": Key(0, "tangent auto: after an attempt whose consistent phase was "
                             "wasted (its best iterate was the step's start, or it ran away), "
                             "start up to N following attempts with the secant matrix directly "
                             "(no LU factorisations of the consistent tangent); 0 = off", int,
                             check=non_negative),
        "carry_iterations": Key(0, "try each step first with up to N iterations on the "
                                "factors of the previous step's last Newton matrix "
                                "(back-substitutions only, modified Newton); given up as soon as "
                                "an iteration lowers the residual by less than carry_rate, the "
                                "step then going on as usual (load control: from the last "
                                "iterate that passed; indirect control: from its start); 0 = off",
                                int, check=non_negative),
        "carry_rate": Key(0.5, "carry_iterations: smallest residual reduction per iteration "
                          "(r_k <= rate r_(k-1)) for the carried factors to be kept in the "
                          "step", float, check=in_range(0.0, 1.0, lo_open=True)),
        "divergence": Key(1e8, "give a step up (cut) once the residual exceeds this many times "
                          "its first value in the step", float, check=positive),
        "backtrack": Key(0.0, "halve an increment that made the residual grow more than this "
                         "factor (displacements and load factor together; repeated up to "
                         "backtrack_steps times); 0 = off", float, check=non_negative),
        "backtrack_steps": Key(4, "backtrack: largest number of halvings per iteration", int,
                               check=positive),
        "mumps_ordering": Key("auto", "MUMPS ordering (ICNTL(7))", str,
                              choices=("auto", "metis", "pord", "scotch", "amd", "amf", "qamd")),
        "mumps_blr": Key(0.0, "MUMPS block low-rank dropping tolerance (CNTL(7), e.g. 1e-8; "
                         "0 = off); the factors then precondition GMRES (krylov_rtol)",
                         float, check=in_range(0.0, 1.0)),
        "secant_factor": Key("mumps", "package factorising the symmetric (secant) Newton "
                             "matrices with solver.linear = 'mumps': mumps (LDL^T, any number "
                             "of ranks) or cholmod (Cholesky, serial only, ~2x faster "
                             "numeric factorisation on the wall; falls back to MUMPS for a "
                             "matrix that is not positive definite)", str,
                             choices=("mumps", "cholmod")),
        "mumps_icntl_14": Key(200, "MUMPS workspace increase (%)", int, check=positive),
        "krylov_rtol": Key(1e-10, "relative tolerance of GMRES", float, check=positive),
        "reuse_maxit": Key(0, "mumps: solve a new Newton matrix first by GMRES preconditioned "
                           "with the last factors, and factorise it only when GMRES needs more "
                           "than this many iterations (0 = factorise every new matrix)", int,
                           check=non_negative),
        "reuse_rtol": Key(1e-5, "factor reuse: GMRES tolerance (true residual relative to the "
                          "right-hand side)", float,
                          check=in_range(0.0, 1.0, lo_open=True, hi_open=True)),
    },
    "output": {
        "fields": Key(True, "write fields.xdmf (ParaView)", bool),
        "every": Key(1, "write fields every N steps", int, check=positive),
        "checkpoint_every": Key(10, "checkpoint every N steps (restart); 0 = never", int,
                                check=non_negative),
        "png": Key(True, "write curve.png (load-displacement)", bool),
        "curve_x": Key("", "monitor on the x axis of curve.png; '' = control", str),
        "residuals": Key(False, "write residuals.jsonl: one line per Newton attempt (step "
                         "number, load or monitor control, target, "
                         "newton_converged or the reason, the residual norm of every "
                         "iteration, secant_from = iteration of the switch to the secant "
                         "matrix); the driver may still reject a converged attempt (e.g. "
                         "loading.max_damage_increment); the last attempt of a step is the "
                         "committed one. To tune the solver",
                         bool),
    },
}


def _coupling_sections() -> dict:
    from qfwall.fem.coupling import COUPLING_MODULES, COUPLINGS

    for mod in COUPLING_MODULES:
        if importlib.util.find_spec(mod) is not None:  # import errors propagate
            importlib.import_module(mod)
    return COUPLINGS


def resolve_case(data: dict) -> dict:
    """Validate a case (mesh section by its builder's schema, coupling sections by theirs)."""
    from qfwall.fem.mesh import MESH_BUILDERS

    couplings = _coupling_sections()  # also registers plug-in mesh kinds
    data = dict(data)
    mesh = data.pop("mesh", None)
    if not isinstance(mesh, dict):
        raise CaseError("missing [mesh] section")
    kind = mesh.get("kind", "box")
    if kind not in MESH_BUILDERS:
        raise CaseError(f"mesh.kind = {kind!r}: valid kinds are {', '.join(MESH_BUILDERS)}")
    extra = {k: data.pop(k) for k in list(data) if k in couplings}
    out = resolve(data, SCHEMA)
    out["mesh"] = resolve({**mesh, "kind": kind}, MESH_BUILDERS[kind][0], "mesh")
    for k, v in extra.items():
        out[k] = resolve(v, couplings[k][0], k)
    if out["solver"]["tangent"] == "implex" and out["loading"]["control"] != "load":
        raise CaseError(f"solver.tangent = 'implex' with loading.control = "
                        f"{out['loading']['control']!r}: IMPL-EX extrapolates from the load "
                        "factor's increments; use loading.control = 'load' (the steps never "
                        "fail to converge, so no indirect control is needed before a peak)")
    return out


def keys_doc() -> str:
    from qfwall.fem.mesh import MESH_BUILDERS

    sections = _coupling_sections()
    parts = [document(SCHEMA)]
    for kind, (schema, _) in MESH_BUILDERS.items():
        parts.append(f"\n[mesh] kind = {kind!r}:\n" + document(schema, "mesh"))
    for sec, (schema, _) in sections.items():
        parts.append(f"\n[{sec}] (coupling):\n" + document(schema, sec))
    return "\n".join(parts)


def configure(parser: argparse.ArgumentParser) -> None:
    add_case_arguments(parser)
    parser.add_argument("--restart", action="store_true",
                        help="resume from the last checkpoint in --out")


def build_driver(case: dict, out: Path | None, comm=None, restart: bool = False,
                 base_dir: Path | None = None):
    """Mesh, problem, solvers and driver of a resolved case (not run yet)."""
    from mpi4py import MPI

    from qfwall.cases.output import RunLog, prepare_out
    from qfwall.fem.coupling import COUPLINGS
    from qfwall.fem.driver import Driver
    from qfwall.fem.linsolve import LinearSolver, rigid_body_modes
    from qfwall.fem.mesh import MESH_BUILDERS
    from qfwall.fem.newton import Newton, NewtonOptions
    from qfwall.fem.problem import build_problem

    comm = comm or MPI.COMM_WORLD
    if out is not None:
        out = prepare_out(out, case, comm.rank) if not restart else Path(out)
    log = RunLog(out, comm.rank)
    mesh_cfg = dict(case["mesh"])
    from qfwall.fem.mesh import MESH_PATH_KEYS

    if base_dir is not None:
        for key in MESH_PATH_KEYS.get(mesh_cfg["kind"], ()):
            if mesh_cfg.get(key):
                mesh_cfg[key] = str((base_dir / mesh_cfg[key]).resolve())
    md = MESH_BUILDERS[mesh_cfg["kind"]][1](mesh_cfg, comm)
    tdim = md.mesh.topology.dim
    ncells = md.mesh.topology.index_map(tdim).size_global
    sections = [k for k in case if k in COUPLINGS]

    def couplings(problem):
        return [c for k in sections for c in COUPLINGS[k][1](case[k], problem)]

    problem = build_problem(case, md, couplings)
    sc = case["solver"]
    nns = rigid_body_modes(problem.V) if (sc["linear"] != "mumps" and not problem.system.block) \
        else None
    solver = LinearSolver(comm, sc["linear"], sc["krylov_rtol"], sc["mumps_icntl_14"], nns,
                          mumps_ordering=sc["mumps_ordering"], mumps_blr=sc["mumps_blr"],
                          reuse_maxit=sc["reuse_maxit"], reuse_rtol=sc["reuse_rtol"],
                          secant_factor=sc["secant_factor"])
    newton = Newton(problem.system, solver, NewtonOptions(
        sc["rtol"], sc["atol"], sc["max_iterations"], sc["line_search"],
        tangent=sc["tangent"], auto_switch=sc["auto_switch"],
        auto_from_best=sc["auto_from_best"],
        secant_max_iterations=sc["secant_max_iterations"],
        secant_refactor=sc["secant_refactor"], acceleration=sc["acceleration"],
        anderson_depth=sc["anderson_depth"], anderson_patience=sc["anderson_patience"],
        secant_refactor_rate=sc["secant_refactor_rate"],
        secant_refactor_on_stall=sc["secant_refactor_on_stall"],
        secant_cholesky=sc["secant_cholesky"], secant_bulk=sc["secant_bulk"],
        stall_window=sc["stall_window"], divergence=sc["divergence"],
        patience=sc["patience"], floor_factor=sc["floor_factor"],
        floor_window=sc["floor_window"], secant_memory=sc["secant_memory"],
        carry_iterations=sc["carry_iterations"], carry_rate=sc["carry_rate"],
        implex_rho_max=sc["implex_rho_max"], backtrack=sc["backtrack"],
        backtrack_steps=sc["backtrack_steps"],
        anderson_restart=sc["anderson_restart"],
        anderson_reset_on_refactor=sc["anderson_reset_on_refactor"]))
    log(f"qfwall run: {ncells} cells, {problem.V.dofmap.index_map.size_global * tdim} dofs, "
        f"{problem.state.nq} points/cell, {comm.size} rank(s), solver {sc['linear']}")
    return Driver(problem, newton, case["loading"], case["output"], out, log)


def run_case(case: dict, out: Path | None, comm=None, restart: bool = False,
             base_dir: Path | None = None, newton_hook=None):
    """Run a resolved case; returns the driver (rows, timers, problem).

    ``newton_hook(iteration) -> bool`` forces Newton failures (tests of step cutting)."""
    driver = build_driver(case, out, comm, restart, base_dir)
    driver.newton.fail_hook = newton_hook
    try:
        driver.run(restart=restart)
    finally:
        driver.log.close()
    if out is not None and case["output"]["png"] and driver.comm.rank == 0:
        from qfwall.fem.plots import plot_curve

        plot_curve(Path(out) / "curves.csv", Path(out) / "curve.png",
                   case["output"]["curve_x"] or "control")
    return driver


def main(args: argparse.Namespace) -> int:
    got = case_from_args(args, resolve_case, keys_doc)
    if got is None:
        return 0
    case = got[1]
    from qfwall.fem.driver import RunFailed

    try:
        run_case(case, Path(args.out), restart=args.restart, base_dir=Path(args.case).parent)
    except (CaseError, RunFailed, ValueError, FileNotFoundError) as exc:
        raise SystemExit(f"qfwall run: {exc}") from exc
    return 0
