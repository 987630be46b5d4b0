"""Bar families (diameter, steel, element type) and their element sets with fibre state.

A :class:`BarElements` holds the elements of one family on one rank: node coordinates,
the committed fibre state (strain ``eps``, plastic strain ``eps_p`` and cumulative plastic
strain ``p`` per element, Gauss point and fibre) and the trial state of the last evaluation.
``evaluate`` never touches the committed state; ``commit`` / ``revert`` accept or drop
the trial state. No dolfinx here: the embedding (``embed.py``) feeds it dof vectors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .element import (
    K_ELASTIC,
    K_SECANT,
    K_TANGENT,
    N_GP_BEAM,
    N_GP_TRUSS,
    N_OUT,
    OUT_W_EL,
    beam_elements,
    truss_elements,
)
from .section import FibreSection, circular_section, shear_factor_circle, truss_section
from .steel import Steel

ELEMENTS = ("timoshenko", "euler_bernoulli", "truss")
#: fibre modulus of the element matrix (element.py): consistent Et, initial E, incremental
#: secant from the committed state
STEEL_MATRICES = {"tangent": K_TANGENT, "elastic": K_ELASTIC, "secant": K_SECANT}


@dataclass(frozen=True)
class BarFamily:
    """One family of bars: name, diameter (m), steel, element type, fibre grid."""

    name: str
    diameter: float
    steel: Steel = field(default_factory=Steel)
    element: str = "timoshenko"
    n_r: int = 4  # 4 x 12 fibres: fully plastic moment within 1.2 % (3 x 8: 2.6 %)
    n_theta: int = 12

    def __post_init__(self) -> None:
        if self.element not in ELEMENTS:
            raise ValueError(f"rebar.{self.name}.element = {self.element!r}: valid values "
                             f"are {', '.join(map(repr, ELEMENTS))}")
        if not (np.isfinite(self.diameter) and self.diameter > 0):
            raise ValueError(f"rebar.{self.name}.diameter = {self.diameter!r}: must be > 0 (m)")
        _ = self.section  # validates n_r, n_theta

    @property
    def section(self) -> FibreSection:
        if self.element == "truss":
            return truss_section(self.diameter)
        return circular_section(self.diameter, self.n_r, self.n_theta)

    @property
    def has_rotations(self) -> bool:
        return self.element != "truss"

    @property
    def ndofs(self) -> int:
        """Element dofs: 12 for beams, 6 for trusses."""
        return 12 if self.has_rotations else 6


class BarElements:
    """The elements of one family (``X`` (n, 2, 3) node coordinates) with fibre state."""

    def __init__(self, family: BarFamily, X: np.ndarray) -> None:
        self.family = family
        self.X = np.ascontiguousarray(X, dtype=np.float64).reshape(-1, 2, 3)
        n = self.X.shape[0]
        L = np.linalg.norm(self.X[:, 1] - self.X[:, 0], axis=1)
        if n and not np.all(L > 0):
            bad = np.flatnonzero(L <= 0)
            raise ValueError(f"rebar.{family.name}: zero-length element(s) {bad}")
        self.L = L
        sec = family.section
        self.sec = sec
        self.ngp = N_GP_TRUSS if family.element == "truss" else N_GP_BEAM
        shape = (n, self.ngp, sec.A.size)
        self.eps = np.zeros(shape)  # committed
        self.eps_p = np.zeros(shape)
        self.p = np.zeros(shape)
        self.eps_t = np.zeros(shape)  # trial
        self.eps_p_t = np.zeros(shape)
        self.p_t = np.zeros(shape)
        self.out = np.zeros((n, N_OUT))  # committed outputs
        self.out_t = np.zeros((n, N_OUT))
        st = family.steel
        self.kGA = shear_factor_circle(st.nu) * st.G * sec.area
        self.GJ = st.G * sec.J
        self.EI = st.E * float(sec.A @ sec.y**2)

    @property
    def n(self) -> int:
        return self.X.shape[0]

    def evaluate(self, q: np.ndarray, want_K: bool = True,
                 steel_K: str = "tangent") -> tuple[np.ndarray, np.ndarray]:
        """Trial internal forces (n, ndofs) and matrices (n, ndofs, ndofs) from dofs ``q``;
        ``steel_K`` the fibre modulus in the matrix: ``tangent`` (consistent, elastoplastic),
        ``elastic`` (initial stiffness E) or ``secant`` (incremental secant from the
        committed state), the last two for the secant Newton matrix."""
        if steel_K not in STEEL_MATRICES:
            raise ValueError(f"steel_K = {steel_K!r}: valid values are "
                             f"{', '.join(map(repr, STEEL_MATRICES))}")
        k_mode = STEEL_MATRICES[steel_K]
        fam, st, sec = self.family, self.family.steel, self.sec
        nd = fam.ndofs
        q = np.ascontiguousarray(q, dtype=np.float64).reshape(self.n, nd)
        F = np.zeros((self.n, nd))
        K = np.zeros((self.n, nd, nd) if want_K else (0, nd, nd))
        if fam.element == "truss":
            truss_elements(self.X, q, self.eps, self.eps_p, self.p, sec.area, st.E, st.fy,
                           st.H, want_K, k_mode, F, K, self.eps_t, self.eps_p_t, self.p_t,
                           self.out_t)
        else:
            beam_elements(self.X, q, self.eps, self.eps_p, self.p, sec.y, sec.z, sec.A, st.E,
                          st.fy, st.H, self.kGA, self.GJ, self.EI,
                          fam.element == "timoshenko", want_K, k_mode, F, K, self.eps_t,
                          self.eps_p_t, self.p_t, self.out_t)
        return F, K

    def commit(self) -> None:
        self.eps[...] = self.eps_t
        self.eps_p[...] = self.eps_p_t
        self.p[...] = self.p_t
        self.out[...] = self.out_t

    def revert(self) -> None:
        self.eps_t[...] = self.eps
        self.eps_p_t[...] = self.eps_p
        self.p_t[...] = self.p
        self.out_t[...] = self.out

    def volumes(self) -> np.ndarray:
        """Steel volume per (element, Gauss point, fibre), m^3 (sums to A L per element)."""
        w = self.L[:, None, None] / self.ngp * self.sec.A[None, None, :]
        return np.broadcast_to(w, self.p.shape)

    def energies(self) -> dict[str, float]:
        """Committed energies of these elements (J, this rank only; see steel.py)."""
        st = self.family.steel
        vol = self.volumes()
        p = self.p
        dis = float(np.sum(vol * st.fy * p))
        hard = float(np.sum(vol * 0.5 * st.H * p * p))
        return {"steel_elastic": float(self.out[:, OUT_W_EL].sum()),
                "steel_dissipation": dis, "steel_hardening": hard,
                "steel_plastic_work": dis + hard}
