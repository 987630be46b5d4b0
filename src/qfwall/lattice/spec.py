"""Inputs of a lattice virtual test: dataclasses with documented defaults (one place).

Defaults are the Grégoire et al. (2013) set of table 3.1 (with k = 1.4, spec "Reference
parameter sets"). :func:`from_dict` builds a :class:`TestSpec` from a nested dict such as a
resolved case file (sections ``material``, ``specimen``, ``test``, ``loading``, ``solver``)
and rejects unknown keys; ``qfwall.cases.lattice`` builds its TOML schema from
:data:`DOCS` and these defaults.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

from qfwall.lattice.solver import SolverOptions

#: parameter sets of tables 3.1–3.5 (E_bar in Pa)
PARAMETER_SETS = {
    "gregoire": dict(E_bar=46e9, lambda_eps=4.34e-4),
    "schlangen": dict(E_bar=42e9, lambda_eps=3.26e-4),
    "fenwick": dict(E_bar=46e9, lambda_eps=5.23e-4),
    "vonk": dict(E_bar=48e9, lambda_eps=3.57e-4),
    "nouailletas": dict(E_bar=37.5e9, lambda_eps=4.45e-4),
}

KINDS = ("tension", "compression", "shear", "biaxial", "bending", "cyclic")


@dataclass
class Material:
    E_bar: float = 46e9
    alpha: float = 0.83
    lambda_eps: float = 4.34e-4
    lambda_theta: float = 1.85e-3
    k: float = 1.4
    mu: float = 0.7
    nu_criterion: float = 0.0
    thickness: float = 1.0


@dataclass
class Specimen:
    width: float = 0.1
    height: float = 0.1
    l_p: float = 0.002
    randomness: float = 1.0
    notches: list = field(default_factory=list)


@dataclass
class Test:
    kind: str = "tension"
    axis: str = "y"
    k_p: float = 1.0
    biaxial_ratio: float = 1.0
    rotation_alpha: float = 0.0
    span: float = 0.0
    control: str = "displacement"


@dataclass
class Loading:
    path: list = field(default_factory=lambda: [0.0, 3e-3])
    increment: float = 2e-6


@dataclass
class TestSpec:
    material: Material = field(default_factory=Material)
    specimen: Specimen = field(default_factory=Specimen)
    test: Test = field(default_factory=Test)
    loading: Loading = field(default_factory=Loading)
    solver: SolverOptions = field(default_factory=SolverOptions)

    def to_dict(self) -> dict:
        return asdict(self)


DOCS = {
    "material": {
        "E_bar": "Young's modulus of the beams Ē (Pa), table 3.1",
        "alpha": "inertia factor α of the beams, I_b = α t h_b³/12",
        "lambda_eps": "Weibull scale of the extension threshold λ_ε",
        "lambda_theta": "Weibull scale of the rotation threshold λ_θ",
        "k": "Weibull shape k (same draw for ε_cr and θ_cr)",
        "mu": "Coulomb friction coefficient μ between particles",
        "nu_criterion": "factor ν of the optional '3D' term of eq. 2.26 (0 = eq. 2.24)",
        "thickness": "out-of-plane thickness t (m)",
    },
    "specimen": {
        "width": "specimen width along x (m)",
        "height": "specimen height along y (m)",
        "l_p": "grid spacing = particle size l_p (m)",
        "randomness": "randomness a of the centres in their cell, in [0, 1]",
        "notches": "rectangular notches [[x0, y0, x1, y1], ...] cut from the outline (m)",
    },
    "test": {
        "kind": "virtual test: " + ", ".join(KINDS),
        "axis": "loading axis of tension/compression: 'x' or 'y'",
        "k_p": "adhesion of the supports k_p in [0, 1] (0 = perfectly sliding)",
        "biaxial_ratio": "biaxial path: ε_x / ε_y (fig. 4.11)",
        "rotation_alpha": "cyclic test: α of eq. 3.4, Δθ = arctan(α Δu_T / l)",
        "span": "bending: distance between the supports (m); 0 = width - 4 l_p",
        "control": "'displacement' or 'force' (force: tension/compression, path in Pa)",
    },
    "loading": {
        "path": "turning points of the control variable (strain, or stress in Pa)",
        "increment": "increment of the control variable per load step",
    },
    "solver": {
        "contact": "frictional contact on (false: pure saw-tooth lattice)",
        "tol": "convergence: residual / external force norm",
        "relax_tol": "relaxation: halve h when the residual grows by more than this",
        "relax_rel": "relaxation: also halve h when the residual grows by this relative factor",
        "relax_back": "relaxation: a step multiplying the residual by more is taken back",
        "stall_iter": "stop an equilibrium (not converged) after this many iterations without a "
                      "new smallest residual",
        "frozen_status": "contact tangent with the stick/slip status of the iterate frozen "
                         "(false: central differences across the slip limit)",
        "h_min": "smallest relaxation factor h",
        "relax_recover": "h doubles again after this many successive residual decreases",
        "slip_kt": "factor on the predictor's tangential stiffness of slipping contacts",
        "max_iter": "maximum predictor–corrector iterations per equilibrium",
        "max_removals": "stop breaking beams after this many (safety)",
        "predictor": "contact stiffness in the predictor: 'consistent' (central differences of"
                     " the contact law) or 'secant' (eq. 2.16-2.18 springs)",
        "gmres_rtol": "contact solves: smallest relative tolerance of GMRES (inner solve)",
        "gmres_forcing": "contact solves: GMRES tolerance = clip(gmres_forcing tol / residual, "
                         "gmres_rtol, gmres_rtol_max) (inexact Newton; 0 = always gmres_rtol)",
        "gmres_rtol_max": "contact solves: largest relative tolerance of GMRES",
        "gmres_maxit": "contact solves: GMRES iterations before the preconditioner (a frozen "
                       "factorization) is refactorized",
        "contact_rank": "contact solves: removed-beam Woodbury columns of the preconditioner "
                        "before it is refactorized",
        "flip_average": "contacts that changed between stick and slip twice in an "
                        "equilibrium get the mean of the two tangents (anti-cycling)",
        "depth_step": "contact tangent: finite-difference step at most 1/100 of the overlap "
                      "depth S_r / L_c (false: 1e-8 l_p for every contact)",
        "extrapolation": "initial guess of an increment: polynomial through the states after"
                         " the last equal increments, of this order at most (1: the previous"
                         " increment repeated); after removals the secant",
        "event_driven": "without active contact, jump to the load where the next beam reaches"
                        " P = 1 (exact saw-tooth; false: equilibrium at every increment end)",
    },
}

_SECTIONS = {"material": Material, "specimen": Specimen, "test": Test, "loading": Loading,
             "solver": SolverOptions}


def from_dict(data: dict | None = None) -> TestSpec:
    """TestSpec from nested dicts; unknown keys raise ValueError naming them."""
    data = dict(data or {})
    unknown = sorted(set(data) - set(_SECTIONS))
    if unknown:
        raise ValueError(f"unknown section {unknown[0]!r}; valid: {', '.join(_SECTIONS)}")
    parts = {}
    for name, cls in _SECTIONS.items():
        given = dict(data.get(name, {}))
        valid = {f.name for f in fields(cls)}
        bad = sorted(set(given) - valid)
        if bad:
            raise ValueError(
                f"unknown key {name}.{bad[0]} = {given[bad[0]]!r}; "
                f"valid: {', '.join(sorted(valid))}"
            )
        parts[name] = cls(**given)
    spec = TestSpec(**parts)
    validate(spec)
    return spec


def validate(spec: TestSpec) -> None:
    """Raise ValueError naming key, value and what is valid."""
    m, s, t, ld = spec.material, spec.specimen, spec.test, spec.loading

    def need(ok, key, value, what):
        if not ok:
            raise ValueError(f"{key} = {value!r}: {what}")

    for key in ("E_bar", "alpha", "lambda_eps", "lambda_theta", "k", "thickness"):
        v = getattr(m, key)
        need(v > 0, f"material.{key}", v, "must be > 0")
    need(m.mu >= 0, "material.mu", m.mu, "must be >= 0")
    need(t.kind in KINDS, "test.kind", t.kind, f"valid values are {', '.join(KINDS)}")
    need(t.axis in ("x", "y"), "test.axis", t.axis, "valid values are 'x', 'y'")
    need(0.0 <= t.k_p <= 1.0, "test.k_p", t.k_p, "must be in [0, 1]")
    need(t.control in ("displacement", "force"), "test.control", t.control,
         "valid values are 'displacement', 'force'")
    need(t.control == "displacement" or t.kind in ("tension", "compression"), "test.control",
         t.control, f"force control is available for tension/compression, not {t.kind!r}")
    need(ld.increment > 0, "loading.increment", ld.increment, "must be > 0")
    need(len(ld.path) >= 2, "loading.path", ld.path, "needs at least two points")
    need(s.l_p > 0, "specimen.l_p", s.l_p, "must be > 0")
    need(spec.solver.tol > 0, "solver.tol", spec.solver.tol, "must be > 0")
    need(0 < spec.solver.gmres_rtol < 1, "solver.gmres_rtol", spec.solver.gmres_rtol,
         "must be in (0, 1)")
    need(spec.solver.gmres_rtol <= spec.solver.gmres_rtol_max < 1, "solver.gmres_rtol_max",
         spec.solver.gmres_rtol_max, "must be in [solver.gmres_rtol, 1)")
    need(spec.solver.gmres_forcing >= 0, "solver.gmres_forcing", spec.solver.gmres_forcing,
         "must be >= 0")
    need(spec.solver.contact_rank >= 6, "solver.contact_rank", spec.solver.contact_rank,
         "must be an integer >= 6")
    need(spec.solver.gmres_maxit >= 1, "solver.gmres_maxit", spec.solver.gmres_maxit,
         "must be >= 1")
    need(spec.solver.extrapolation >= 1, "solver.extrapolation", spec.solver.extrapolation,
         "must be an integer >= 1")
    need(spec.solver.predictor in ("consistent", "secant"), "solver.predictor",
         spec.solver.predictor, "valid values are 'consistent', 'secant'")
