"""Material state at quadrature points: strain interpolation, kernel calls, commit/revert.

Points are ordered cell by cell over all local cells (owned then ghost, the mesh' local
cell order): point ``p = c * nq + q``. Ghost cells are evaluated too (their displacement is
up to date after a scatter) so the quadrature functions used in the forms need no scatter;
their integration weights are 0, so integrals over points count every cell once.

Stress ``sig`` (6 Mandel components) and tangent ``C`` (36 components, row-major
``C[6*i+j] = dsig_i/deps_j``) live in ``basix.ufl.quadrature_element`` functions read by the
residual and Jacobian forms (:mod:`qfwall.fem.forms`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import basix.ufl
import dolfinx
import numba
import numpy as np
import ufl
from mpi4py import MPI

from qfwall.fem.jit import jit_options
from qfwall.material import layout as L

SQRT2 = np.sqrt(2.0)


def mandel_strain(u) -> ufl.core.expr.Expr:
    """Small strain of ``u`` as a Mandel 6-vector (plane strain: zz, yz, xz = 0)."""
    e = ufl.sym(ufl.grad(u))
    s = SQRT2
    if e.ufl_shape[0] == 2:
        return ufl.as_vector([e[0, 0], e[1, 1], 0.0, 0.0, 0.0, s * e[0, 1]])
    return ufl.as_vector([e[0, 0], e[1, 1], e[2, 2], s * e[1, 2], s * e[0, 2], s * e[0, 1]])


@numba.njit(cache=True)
def _elastic_point(p, eps, state_n, props, sig, state_new, status):  # pragma: no cover
    """Point ``p``: stress and trial state of :func:`elastic_update`, not the tangent;
    returns the Lame coefficients ``(lambda, 2G)``."""
    E = props[p, L.P_E]
    nu = props[p, L.P_NU]
    lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    two_g = E / (1.0 + nu)
    tr = eps[p, 0] + eps[p, 1] + eps[p, 2]
    for j in range(L.NSTATE):
        state_new[p, j] = state_n[p, j]
    for i in range(6):
        sig[p, i] = two_g * eps[p, i] + (lam * tr if i < 3 else 0.0)
    dw = 0.0
    for i in range(6):
        dw += 0.5 * (state_n[p, 20 + i] + sig[p, i]) * (eps[p, i] - state_n[p, 26 + i])
        state_new[p, 20 + i] = sig[p, i]
        state_new[p, 26 + i] = eps[p, i]
    state_new[p, L.W_EXT] = state_n[p, L.W_EXT] + dw
    status[p] = 0
    return lam, two_g


@numba.njit(cache=True)
def elastic_update(eps, state_n, props, sig, tangent, state_new, status):  # pragma: no cover
    """Linear elasticity with the kernel's signature (elastic regions: no damage state).

    ``sig = C eps`` with ``C = 2G I + lambda m m^T`` in Mandel form; updates ``sig``, ``eps``
    and ``w_ext`` (trapezoid) in ``state_new``; ``D`` stays 0. Returns the failed count.
    """
    for p in range(eps.shape[0]):
        lam, two_g = _elastic_point(p, eps, state_n, props, sig, state_new, status)
        for i in range(6):
            for j in range(6):
                tangent[p, i, j] = (two_g if i == j else 0.0) + (lam if (i < 3 and j < 3) else 0.0)
    return 0


@numba.njit(cache=True)
def elastic_update_at(idx, eps, state_n, props, sig, state_new, status):  # pragma: no cover
    """:func:`elastic_update` of the points ``idx`` of full-size arrays, in place (no
    gathered copies; the constant tangent is not written: see ``QuadratureState``)."""
    for p in idx:
        _elastic_point(p, eps, state_n, props, sig, state_new, status)
    return 0


@numba.njit(cache=True)
def gather_rows(src, idx, out):  # pragma: no cover
    """``out[k] = src[idx[k]]`` (2D), without the temporaries of NumPy's fancy indexing."""
    for k in range(idx.size):
        for j in range(src.shape[1]):
            out[k, j] = src[idx[k], j]


@numba.njit(cache=True)
def scatter_rows(src, idx, out):  # pragma: no cover
    """``out[idx[k]] = src[k]`` (2D)."""
    for k in range(idx.size):
        for j in range(src.shape[1]):
            out[idx[k], j] = src[k, j]


def damage_kernel() -> Callable:
    """The law's kernel ``qfwall.material.kernel.update`` (imported when first needed)."""
    from qfwall.material.kernel import update

    return update


def quadrature_degree(cell: dolfinx.mesh.CellType, degree: int) -> int:
    """Default rule: exact for the P-``degree`` stiffness of affine cells.

    Simplices: ``2 (p - 1)`` (>= 1; one point for P1 tetrahedra); quadrilaterals and
    hexahedra: ``2 p`` (2x2x2 for P1 hexahedra, full integration, no hourglass modes).
    """
    if cell in (dolfinx.mesh.CellType.quadrilateral, dolfinx.mesh.CellType.hexahedron):
        return 2 * degree
    return max(1, 2 * (degree - 1))


class QuadratureState:
    """State of the law at all quadrature points of the local cells, with commit/revert.

    ``props`` (points, NPROPS) and ``elastic`` (points,) bool come from the problem setup;
    ``kernel`` is the damage kernel (default: the law). ``state`` is committed,
    ``trial`` the state of the current iterate.
    """

    def __init__(self, u: dolfinx.fem.Function, qdeg: int, props: np.ndarray,
                 elastic: np.ndarray, kernel: Callable | None = None):
        msh = u.function_space.mesh
        self.mesh = msh
        tdim = msh.topology.dim
        self.num_cells = (msh.topology.index_map(tdim).size_local
                          + msh.topology.index_map(tdim).num_ghosts)
        self.num_owned_cells = msh.topology.index_map(tdim).size_local
        cell = msh.basix_cell()
        self.qdeg = qdeg
        Qe6 = basix.ufl.quadrature_element(cell, value_shape=(6,), degree=qdeg)
        Qe36 = basix.ufl.quadrature_element(cell, value_shape=(36,), degree=qdeg)
        Qe1 = basix.ufl.quadrature_element(cell, value_shape=(), degree=qdeg)
        self.Q6 = dolfinx.fem.functionspace(msh, Qe6)
        self.Q36 = dolfinx.fem.functionspace(msh, Qe36)
        self.Q1 = dolfinx.fem.functionspace(msh, Qe1)
        ipts = self.Q6.element.interpolation_points()
        self.nq = ipts.shape[0]
        self.n = self.num_cells * self.nq
        self.sig = dolfinx.fem.Function(self.Q6, name="sig_q")
        self.C = dolfinx.fem.Function(self.Q36, name="C_q")
        self.dx = ufl.Measure("dx", domain=msh,
                              metadata={"quadrature_degree": qdeg, "quadrature_scheme": "default"})
        self.cells = np.arange(self.num_cells, dtype=np.int32)
        self.strain_expr = dolfinx.fem.Expression(mandel_strain(u), ipts,
                                                  jit_options=jit_options())
        self._eps_cells = np.zeros((self.num_cells, self.nq * 6))  # its output buffer
        self.u = u
        # point p -> dof of the scalar quadrature space (vector spaces use bs 6 / 36)
        self.qdofs = self.Q1.dofmap.list[: self.num_cells].reshape(-1).astype(np.int64)
        if props.shape != (self.n, L.NPROPS):
            raise ValueError(f"props shape {props.shape}, expected {(self.n, L.NPROPS)}")
        self.props = np.ascontiguousarray(props)
        self.elastic = np.asarray(elastic, dtype=bool)
        self.idx_el = np.flatnonzero(self.elastic)
        self.idx_dm = np.flatnonzero(~self.elastic)
        self._kernel = kernel
        self.state = np.zeros((self.n, L.NSTATE))
        self.trial = self.state.copy()
        self.eps = self._eps_cells.reshape(self.n, 6)  # a view: the strain lands in place
        self.sig_pts = np.zeros((self.n, 6))
        self.tan_pts = np.zeros((self.n, 6, 6))
        self.status = np.zeros(self.n, dtype=np.int32)
        self._tangent_synced = False
        # the damage points' buffers (gathered when the elastic points are not empty), the
        # elastic points' constant tangent, in tan_pts and C once
        dm, el = self.idx_dm, self.idx_el
        self._dm = {"eps": np.zeros((dm.size, 6)), "state": np.zeros((dm.size, L.NSTATE)),
                    "props": np.ascontiguousarray(self.props[dm]),
                    "sig": np.zeros((dm.size, 6)), "tan": np.zeros((dm.size, 6, 6)),
                    "trial": np.zeros((dm.size, L.NSTATE)),
                    "status": np.zeros(dm.size, dtype=np.int32)}
        self._qdofs_dm = self.qdofs[dm]
        if el.size:
            tan_el = np.zeros((el.size, 6, 6))
            elastic_update(np.zeros((el.size, 6)), np.zeros((el.size, L.NSTATE)),
                           self.props[el], np.zeros((el.size, 6)), tan_el,
                           np.zeros((el.size, L.NSTATE)), np.zeros(el.size, dtype=np.int32))
            self.tan_pts[el] = tan_el
            self.C.x.array.reshape(-1, 36)[self.qdofs[el]] = tan_el.reshape(el.size, 36)
        # integration weight (quadrature weight x |det J|) of each point; 0 on ghost cells
        v = ufl.TestFunction(self.Q1)
        wq = dolfinx.fem.assemble_vector(dolfinx.fem.form(v * self.dx))
        self.weights = wq.array[self.qdofs].copy()
        self.weights[self.num_owned_cells * self.nq:] = 0.0
        self.timers = {"strain": 0.0, "kernel": 0.0}
        #: "consistent" (the kernel's tangent) or "secant" (:mod:`qfwall.fem.secant`) on
        #: the damage points; set by the Newton before each :meth:`update`
        self.tangent = "consistent"
        #: secant bulk factor, :data:`qfwall.fem.secant.SECANT_BULK` (set by the Newton)
        self.secant_bulk = "closure"
        # IMPL-EX (tangent "implex", qfwall.material.implex): Lame coefficients of the
        # extrapolated stress per point, the extrapolated variables of the step, and what
        # the extrapolation needs from the last commits: D before the last committed step,
        # the return factors of its implicit update, the load factors of the last two
        # commits and of the step being solved
        self.lame_pts = np.zeros((self.n, 2))
        self._ex: np.ndarray | None = None
        self._D_prev = np.zeros(self.n)
        self._c_prev = np.ones(self.n)
        self._c_trial = np.ones(self.n)
        # (None: not known, e.g. after a restart: no extrapolation until two commits)
        self._lam_hist: list[float | None] = [None, None]
        self._lam_trial: float | None = None
        el = self.props[self.idx_el]
        if el.size:
            E, nu = el[:, L.P_E], el[:, L.P_NU]
            self.lame_pts[self.idx_el, 0] = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
            self.lame_pts[self.idx_el, 1] = E / (2.0 * (1.0 + nu))

    @property
    def kernel(self) -> Callable:
        if self._kernel is None:
            self._kernel = damage_kernel()
        return self._kernel

    def cell_of_point(self) -> np.ndarray:
        return np.repeat(np.arange(self.num_cells), self.nq)

    def implex_begin(self, lam: float, rho_max: float = 1e300) -> None:
        """Extrapolated variables of an IMPL-EX step to the load factor ``lam`` (from the
        committed state, :func:`qfwall.material.implex.extrapolate`), the increment ratio
        capped at ``rho_max`` (0: the variables of the last commit, lagged)."""
        from qfwall.material import implex

        rho = min(implex.step_ratio(self._lam_hist[0], self._lam_hist[1], lam), rho_max)
        dm = self.idx_dm
        self._ex = implex.extrapolate(self.state[dm], self._D_prev[dm], self._c_prev[dm],
                                      self.props[dm], rho)
        self._lam_trial = lam

    def _implex_kernel(self, eps, state_n, props, sig, tangent, trial, status) -> int:
        """The damage points' kernel with tangent "implex" (the law's signature): the IMPL-EX
        update with the step's extrapolated variables; keeps the Lame coefficients of its
        tangent (the Newton matrix, System.jacobian) and the return factors (commit)."""
        from qfwall.material import implex

        if self._ex is None:
            raise RuntimeError("IMPL-EX update before implex_begin (tangent 'implex')")
        dm = self.idx_dm
        lame, c = np.empty((dm.size, 2)), np.empty(dm.size)
        nfail = implex.update(eps, state_n, props, self._ex, sig, tangent, lame, trial, c,
                              status)
        self.lame_pts[dm], self._c_trial[dm] = lame, c
        return nfail

    def update(self) -> int:
        """Trial state from the current ``u``: strain, kernel, stress/tangent functions.

        The elastic points are updated in place; the damage points (when not all of them)
        through gathered buffers (the kernel's arrays must be contiguous). The tangent
        function ``C`` is filled for the consistent (and IMPL-EX) Newton matrix only: with
        ``tangent = "secant"`` the matrix is the secant form (two Lame coefficients,
        :meth:`System.jacobian`), and :meth:`sync_tangent` fills ``C`` from the kernel's
        tangent of this update when it is needed after all. The elastic points' rows of
        ``C`` are constant and set once. Returns the number of points whose kernel status
        is not OK on this rank.
        """
        t0 = time.perf_counter()
        self.strain_expr.eval(self.mesh, self.cells, self._eps_cells)  # into self.eps
        t1 = time.perf_counter()
        kernel = self._implex_kernel if self.tangent == "implex" else self.kernel
        dm, el = self.idx_dm, self.idx_el
        if dm.size == self.n:
            kernel(self.eps, self.state, self.props, self.sig_pts, self.tan_pts, self.trial,
                   self.status)
        else:
            if dm.size:
                b = self._dm
                gather_rows(self.eps, dm, b["eps"])
                gather_rows(self.state, dm, b["state"])
                b["status"][:] = 0
                kernel(b["eps"], b["state"], b["props"], b["sig"], b["tan"], b["trial"],
                       b["status"])
                scatter_rows(b["sig"], dm, self.sig_pts)
                scatter_rows(b["trial"], dm, self.trial)
                self.status[dm] = b["status"]
            if el.size:
                elastic_update_at(el, self.eps, self.state, self.props, self.sig_pts,
                                  self.trial, self.status)
        self._tangent_synced = False
        failed = int(np.count_nonzero(self.status != L.OK))
        if failed == 0 and not np.isfinite(self.sig_pts).all():
            failed = max(1, int(np.count_nonzero(~np.isfinite(self.sig_pts).all(axis=1))))
        self.sig.x.array.reshape(-1, 6)[self.qdofs] = self.sig_pts
        if self.tangent != "secant":
            failed = max(failed, self.sync_tangent())
        t2 = time.perf_counter()
        self.timers["strain"] += t1 - t0
        self.timers["kernel"] += t2 - t1
        return failed

    def sync_tangent(self) -> int:
        """Fill the tangent function ``C`` (and ``tan_pts``) with the kernel's tangent of the
        last :meth:`update` (once per update); returns the number of its damage points
        with a non-finite tangent whose status was OK (0 if already done)."""
        if self._tangent_synced:
            return 0
        self._tangent_synced = True
        dm = self.idx_dm
        C36 = self.C.x.array.reshape(-1, 36)
        if dm.size == self.n:
            tan = self.tan_pts.reshape(self.n, 36)
            C36[self.qdofs] = tan
        elif dm.size:
            tan = self._dm["tan"].reshape(dm.size, 36)
            scatter_rows(tan, dm, self.tan_pts.reshape(self.n, 36))
            scatter_rows(tan, self._qdofs_dm, C36)
        else:
            return 0
        if np.isfinite(tan).all():
            return 0
        bad = ~np.isfinite(tan).all(axis=1)
        st = self.status if dm.size == self.n else self._dm["status"]
        return int(np.count_nonzero(bad & (st == L.OK)))

    def commit(self) -> None:
        if self._lam_trial is not None:  # an IMPL-EX step: keep what extrapolates the next
            self._D_prev[:] = self.state[:, L.D]
            self._c_prev[:] = self._c_trial
            self._lam_hist = [self._lam_hist[1], self._lam_trial]
            self._lam_trial = None
        self.state[:] = self.trial

    def revert(self) -> None:
        self.trial[:] = self.state

    def integral(self, values: np.ndarray, comm: MPI.Comm | None = None) -> float:
        """Integral over the domain of a per-point quantity (summed over ranks)."""
        local = float(np.dot(self.weights, values))
        return (comm or self.mesh.comm).allreduce(local, op=MPI.SUM)

    def energies(self) -> dict[str, float]:
        """Committed energies integrated over the domain (J), one per mechanism."""
        s = self.state
        return {"w_ext_total": self.integral(s[:, L.W_EXT]),
                "w_D_total": self.integral(s[:, L.W_D]),
                "w_mu_total": self.integral(s[:, L.W_MU])}

    def cell_average(self, values: np.ndarray) -> np.ndarray:
        """Volume average over each local cell of per-point values (points, ...) -> (cells, ...)."""
        w = self.weights.reshape(self.num_cells, self.nq)
        v = values.reshape(self.num_cells, self.nq, -1)
        vol = w.sum(axis=1)
        vol[vol == 0.0] = 1.0
        return np.einsum("cq,cqk->ck", w, v) / vol[:, None]
