"""The assembled nonlinear system ``R(u, extra; lambda) = f_int - f_ext`` and its tangent.

Unknowns ``[u, *extra]`` (extra fields from couplings, see :mod:`qfwall.fem.coupling`).
The continuum part is ``f_int = int sig(eps(u)) : eps(v) dx`` with ``sig`` and the tangent
from the quadrature state (:mod:`qfwall.fem.state`); the external force is
``f_ext = lambda f_ref + max(lambda, 0) f_pos + min(lambda, 0) f_neg + f_fixed``
(tractions and point forces scaled by the load factor, one-sided loads such as a jack that
only pushes, plus prestress held constant). Dirichlet conditions
``u_D = lambda g_ref + g_fixed`` are imposed on the Newton increment by row/column
elimination after all contributions (``MatZeroRowsColumns`` with a manual lifting
``b -= A x_D``), so couplings may add on constrained dofs freely.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import dolfinx
import dolfinx.fem.petsc as fpetsc
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from qfwall.fem.coupling import BlockLayout, Coupling
from qfwall.fem.jit import jit_options
from qfwall.fem.state import QuadratureState, mandel_strain


def weighted_sum(comm, rows: np.ndarray, weights: np.ndarray, arr: np.ndarray) -> float:
    """``weights . arr[rows]`` summed over ranks (``rows``: this rank's owned rows): the one
    reduction behind the monitors of ``curves.csv`` and the indirect-control constraint."""
    return comm.allreduce(float(np.dot(weights, arr[rows])), op=MPI.SUM)


@dataclass
class Dirichlet:
    """Prescribed values on local unrolled dofs of field ``field``: ``lambda*ref + fixed``."""

    field: int
    dofs: np.ndarray  # local unrolled dofs (owned and ghost)
    ref: np.ndarray  # value per dof multiplied by the load factor
    fixed: np.ndarray  # value per dof held constant


#: cell tags of the matrix forms' measure (System._matrix_measures)
DAMAGE_CELLS, ELASTIC_CELLS = 1, 2


class System:
    """Forms, matrix, vectors and the dof bookkeeping of the coupled problem."""

    def __init__(self, u: dolfinx.fem.Function, qstate: QuadratureState,
                 couplings: list[Coupling] | None = None):
        self.u = u
        self.V = u.function_space
        self.q = qstate
        self.comm = self.V.mesh.comm
        self.couplings = list(couplings or [])
        v = ufl.TestFunction(self.V)
        du = ufl.TrialFunction(self.V)
        Cm = ufl.as_matrix([[qstate.C[6 * i + j] for j in range(6)] for i in range(6)])
        F = ufl.inner(qstate.sig, mandel_strain(v)) * qstate.dx
        # The elastic regions' (e.g. the wall's beams) part of the Newton matrix is constant:
        # the matrix forms cover the damage cells only, and the elastic cells' matrix is
        # assembled once (the first jacobian) and added (MatAXPY, same pattern). Why by hand:
        # dolfinx re-runs every cell's kernel at each assembly.
        dx_m, dx_el = self._matrix_measures(qstate)
        J = ufl.inner(ufl.dot(Cm, mandel_strain(du)), mandel_strain(v)) * dx_m
        # secant matrix (1 - D + theta D) C: isotropic, two scalar quadrature coefficients
        # instead of the 36 of C (the generated kernel is ~10x cheaper; same matrix)
        self._lam_q = dolfinx.fem.Function(qstate.Q1, name="lam_secant_q")
        self._mu_q = dolfinx.fem.Function(qstate.Q1, name="mu_secant_q")
        e_du, e_v = mandel_strain(du), mandel_strain(v)
        tr_du, tr_v = e_du[0] + e_du[1] + e_du[2], e_v[0] + e_v[1] + e_v[2]
        sec_integrand = self._lam_q * tr_du * tr_v + 2.0 * self._mu_q * ufl.inner(e_du, e_v)
        J_sec = sec_integrand * dx_m
        jo = jit_options()  # the hot forms: -O3 and vectorised sums (qfwall.fem.jit)
        J_el = None if dx_el is None else dolfinx.fem.form(
            ufl.inner(ufl.dot(Cm, mandel_strain(du)), mandel_strain(v)) * dx_el, jit_options=jo)
        # split: the secant form on all cells gives the matrix its sparsity pattern
        J_all = None if dx_el is None else dolfinx.fem.form(sec_integrand * qstate.dx,
                                                             jit_options=jo)
        self.fields: list[dolfinx.fem.Function] = [u]
        self.coupling_fields: list[list[int]] = []
        for c in self.couplings:
            idx = [0]
            for W in c.spaces(self.V):
                idx.append(len(self.fields))
                self.fields.append(dolfinx.fem.Function(W, name=f"{c.name}_{len(idx) - 1}"))
            c.field_indices = idx
            self.coupling_fields.append(idx)
        self.spaces = [f.function_space for f in self.fields]
        self.block = len(self.fields) > 1
        self.a_secant = None
        if self.block:
            Ls = [dolfinx.fem.form(F, jit_options=jo)]
            diag = [dolfinx.fem.form(J, jit_options=jo)]
            diag_sec = [dolfinx.fem.form(J_sec, jit_options=jo)]
            for W in self.spaces[1:]:
                s, t = ufl.TestFunction(W), ufl.TrialFunction(W)
                dxw = ufl.Measure("dx", domain=W.mesh)
                zero = dolfinx.fem.Constant(W.mesh, 0.0)
                Ls.append(dolfinx.fem.form(zero * _sum(s) * dxw))
                diag.append(dolfinx.fem.form(zero * ufl.inner(t, s) * dxw))
                diag_sec.append(diag[-1])
            n = len(self.fields)
            self.a = [[diag[i] if i == j else None for j in range(n)] for i in range(n)]
            self.a_secant = [[diag_sec[i] if i == j else None for j in range(n)]
                             for i in range(n)]
            self.L = Ls
            self._no_consts = [[np.zeros(0, PETSc.ScalarType) for _ in row] for row in self.a]
            self._no_coeffs = [[{} for _ in row] for row in self.a]
            self.b = fpetsc.create_vector_block(self.L)
        else:
            self.a = dolfinx.fem.form(J, jit_options=jo)
            self.a_secant = dolfinx.fem.form(J_sec, jit_options=jo)
            self.L = dolfinx.fem.form(F, jit_options=jo)
            self.b = fpetsc.create_vector(self.L)
        # split: the pattern of all cells (the matrix forms cover the damage cells only), the
        # elastic cells' forms; A_el is assembled at the first jacobian
        self._a_all = None if J_all is None else self._with_u_block(J_all)
        self._a_el = None if J_el is None else self._with_u_block(J_el)
        pattern = self.a if self._a_all is None else self._a_all
        self.A = (fpetsc.create_matrix_block if self.block else fpetsc.create_matrix)(pattern)
        self.A_el: PETSc.Mat | None = None
        self.A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
        self.layout = BlockLayout(self.spaces, self.A)
        self.n_owned = [self.layout.num_owned(k) for k in range(len(self.fields))]
        self.own_off = np.concatenate([[0], np.cumsum(self.n_owned)]).astype(int)
        self.f_ref = self.b.duplicate()
        self.f_fixed = self.b.duplicate()
        # one-sided loads: applied x max(lambda, 0) (f_pos) or x min(lambda, 0) (f_neg)
        self.f_pos = self.b.duplicate()
        self.f_neg = self.b.duplicate()
        self._f_dir = self.b.duplicate()
        for vec in (self.f_ref, self.f_fixed, self.f_pos, self.f_neg):
            vec.zeroEntries()
        self.x_D = self.A.createVecRight()
        self.du = [self.A.createVecRight() for _ in range(2)]
        self.dirichlet: list[Dirichlet] = []
        for c in self.couplings:
            extra = [self.spaces[k] for k in c.field_indices[1:]]
            for bc in c.bcs(extra):
                k = next(k for k in c.field_indices[1:]
                         if bc.function_space.contains(self.spaces[k]._cpp_object)
                         or self.spaces[k]._cpp_object.contains(bc.function_space))
                dofs = bc.dof_indices()[0]
                self.add_dirichlet(k, dofs, np.zeros(dofs.size), np.zeros(dofs.size))
        self.timers = {"assembly": 0.0, "solve": 0.0}

    # --- loads and constraints --------------------------------------------------------
    def add_dirichlet(self, field: int, dofs: np.ndarray, ref: np.ndarray,
                      fixed: np.ndarray) -> None:
        self.dirichlet.append(Dirichlet(field, np.asarray(dofs, np.int32), np.asarray(ref, float),
                                        np.asarray(fixed, float)))
        self._rows = None

    def add_force(self, owned_values: np.ndarray, loaded: bool, sign: str = "both") -> None:
        """Add a field-0 force vector (owned unrolled dofs of u) to ``f_ref`` or ``f_fixed``.

        ``sign`` (loaded forces): ``both`` (x lambda), ``positive`` (x max(lambda, 0)) or
        ``negative`` (x min(lambda, 0)): a load that only pushes, e.g. one jack per end."""
        if sign not in ("both", "positive", "negative"):
            raise ValueError(f"sign = {sign!r}: valid are both, positive, negative")
        if not loaded:
            vec = self.f_fixed
        else:
            vec = {"both": self.f_ref, "positive": self.f_pos, "negative": self.f_neg}[sign]
        vec.array[: self.n_owned[0]] += owned_values

    def load_direction(self, lam: float) -> PETSc.Vec:
        """``d f_ext / d lambda`` at ``lam``: ``f_ref`` plus the one-sided part active at
        ``lam`` (``f_pos`` for ``lam >= 0``, else ``f_neg``)."""
        d = self._f_dir
        self.f_ref.copy(d)
        d.axpy(1.0, self.f_pos if lam >= 0.0 else self.f_neg)
        return d

    def _bc_rows(self) -> tuple[np.ndarray, list]:
        """Owned global rows of all Dirichlet dofs, and (system-local owned index, bc, mask)."""
        if getattr(self, "_rows", None) is None:
            rows, parts = [], []
            for bc in self.dirichlet:
                own = bc.dofs < self.n_owned[bc.field]
                rows.append(self.layout.global_index(bc.field, bc.dofs[own]))
                parts.append((self.own_off[bc.field] + bc.dofs[own], bc, own))
            self._rows = (np.concatenate(rows).astype(PETSc.IntType) if rows
                          else np.zeros(0, PETSc.IntType), parts)
        return self._rows

    def free_mask(self) -> np.ndarray:
        """Owned system rows that are not constrained (bool)."""
        mask = np.ones(self.own_off[-1], dtype=bool)
        for idx, _, _ in self._bc_rows()[1]:
            mask[idx] = False
        return mask

    # --- assembly ------------------------------------------------------------------------
    def residual(self, lam: float) -> PETSc.Vec:
        """``R = f_int - lambda f_ref - f_fixed`` at the current trial state (owned rows)."""
        t0 = time.perf_counter()
        b = self.b
        with b.localForm() as bl:
            bl.set(0.0)
        if self.block:
            # no lifting (bcs=[]): empty coefficients and constants for the bilinear forms,
            # which dolfinx would otherwise pack (the 36 tangent components of every point)
            fpetsc.assemble_vector_block(b, self.L, self.a, bcs=[], constants_a=self._no_consts,
                                         coeffs_a=self._no_coeffs)
        else:
            fpetsc.assemble_vector(b, self.L)
            b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        for c in self.couplings:
            c.assemble([self.fields[k] for k in c.field_indices], self.layout, None, b)
        b.assemble()
        b.axpy(-lam, self.f_ref)
        b.axpy(-lam, self.f_pos if lam >= 0.0 else self.f_neg)
        b.axpy(-1.0, self.f_fixed)
        self.timers["assembly"] += time.perf_counter() - t0
        return b

    def jacobian(self) -> PETSc.Mat:
        """The Newton matrix of the trial state: the secant form when ``q.tangent`` is
        "secant" (same matrix as the 36-component form with the secant ``C``) or "implex"
        (the same scalar form with the IMPL-EX Lame coefficients), else the
        consistent one; couplings add their blocks. Assembled into the same matrix (same
        nonzero pattern: the factorisation's symbolic phase is reused)."""
        t0 = time.perf_counter()
        A = self.A
        if self._a_el is not None and self.A_el is None:
            self._assemble_elastic(A)
        A.zeroEntries()
        a = self.a
        if self.q.tangent == "secant":
            self._fill_secant()
            a = self.a_secant
        elif self.q.tangent == "consistent":
            self.q.sync_tangent()  # C of the trial state (an update with secant skips it)
        elif self.q.tangent == "implex":  # isotropic too: the Lame coefficients of sig~
            q = self.q
            self._lam_q.x.array[q.qdofs] = q.lame_pts[:, 0]
            self._mu_q.x.array[q.qdofs] = q.lame_pts[:, 1]
            a = self.a_secant
        self._assemble_matrix(A, a)
        # couplings may use a secant matrix of their own; with IMPL-EX too: the concrete
        # part is exact and constant within the step, the steel's initial stiffness
        # (rebar.secant_steel) keeps the matrix constant as well, a robust fixed point
        # where a yielding bar crosses a crack (its elastoplastic tangent flip-flopped:
        # h = 0.10 m wall at 2.0 MN, 25 iterations without convergence)
        self._assemble_couplings(A, "secant" if self.q.tangent == "implex" else self.q.tangent)
        A.assemble()
        if self.A_el is not None:
            if A.getInfo()["nz_used"] != self._nz_all:
                raise RuntimeError("the Newton matrix' pattern changed after the elastic "
                                   "cells' matrix was assembled")
            A.axpy(1.0, self.A_el, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
        self.timers["assembly"] += time.perf_counter() - t0
        return A

    def _matrix_measures(self, q: QuadratureState) -> tuple:
        """``(dx of the matrix forms, dx of the elastic cells or None)``: the damage and
        elastic cells apart when both exist on some rank (a cell's points share their
        material), else the whole domain and None."""
        el_cell = q.elastic.reshape(q.num_cells, q.nq).any(axis=1)
        if (el_cell != q.elastic.reshape(q.num_cells, q.nq).all(axis=1)).any():
            raise ValueError("a cell with elastic and damage quadrature points")
        n_el = self.comm.allreduce(int(el_cell.sum()), op=MPI.SUM)
        n_all = self.comm.allreduce(int(el_cell.size), op=MPI.SUM)
        if n_el in (0, n_all):
            return q.dx, None
        msh = self.V.mesh
        cells = np.arange(q.num_cells, dtype=np.int32)  # owned and ghost: dolfinx keeps
        values = np.where(el_cell, ELASTIC_CELLS, DAMAGE_CELLS).astype(np.int32)  # the owned
        tags = dolfinx.mesh.meshtags(msh, msh.topology.dim, cells, values)
        dxt = ufl.Measure("dx", domain=msh, subdomain_data=tags, metadata=q.dx.metadata())
        return dxt(DAMAGE_CELLS), dxt(ELASTIC_CELLS)

    def _assemble_elastic(self, A: PETSc.Mat) -> None:
        """First jacobian of a split system: ``A``'s pattern from all cells (a PETSc matrix
        keeps the entries once inserted) and the couplings (they extend it at their first
        assembly), then the elastic cells' matrix ``A_el`` in a copy of that pattern."""
        A.zeroEntries()
        self._assemble_matrix(A, self._a_all)
        self._assemble_couplings(A, "secant")
        A.assemble()
        self._nz_all = A.getInfo()["nz_used"]
        A_el = A.duplicate(copy=False)
        A_el.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        A_el.zeroEntries()
        self._assemble_matrix(A_el, self._a_el)
        A_el.assemble()
        self.A_el = A_el

    def _with_u_block(self, form):
        """``self.a`` with its displacement block replaced by ``form`` (plain: ``form``)."""
        if not self.block:
            return form
        n = len(self.fields)
        return [[form if i == j == 0 else self.a[i][j] for j in range(n)] for i in range(n)]

    def _assemble_matrix(self, A: PETSc.Mat, a) -> None:
        """Add the forms ``a`` (block list or one form) into ``A`` (not finalised)."""
        if self.block:
            fpetsc.assemble_matrix_block(A, a, bcs=[])
        else:
            fpetsc.assemble_matrix(A, a)

    def _assemble_couplings(self, A: PETSc.Mat, tangent: str) -> None:
        """Add every coupling's matrix blocks with ``tangent`` into ``A``."""
        for c in self.couplings:
            c.tangent = tangent
            c.assemble([self.fields[k] for k in c.field_indices], self.layout, A, None)

    def _fill_secant(self) -> None:
        """Secant Lame coefficients of the trial state into the secant form's functions."""
        from qfwall.fem.secant import secant_lame_of_trial

        q = self.q
        lam, mu = np.empty(q.n), np.empty(q.n)
        secant_lame_of_trial(q.trial, q.props, q.elastic, lam, mu,
                             q.state if q.secant_bulk == "closure" else None)
        self._lam_q.x.array[q.qdofs] = lam
        self._mu_q.x.array[q.qdofs] = mu

    # --- Dirichlet elimination -------------------------------------------------------------
    def bc_increment(self, lam: float, dlam_ref: bool = False) -> PETSc.Vec:
        """``x_D``: target minus current value on constrained rows (or ``ref`` if dlam_ref)."""
        x = self.x_D
        x.zeroEntries()
        arr = x.array
        for idx, bc, own in self._bc_rows()[1]:
            if dlam_ref:
                arr[idx] = bc.ref[own]
            else:
                cur = self.fields[bc.field].x.array[bc.dofs[own]]
                arr[idx] = lam * bc.ref[own] + bc.fixed[own] - cur
        return x

    def eliminate(self, A: PETSc.Mat, rhs: list[tuple[PETSc.Vec, PETSc.Vec]]) -> list[PETSc.Vec]:
        """For each ``(b, x_D)``: ``b -= A x_D`` on free rows, ``b = x_D`` on constrained rows;
        then zero the constrained rows/columns of ``A`` with 1 on the diagonal."""
        rows, parts = self._bc_rows()
        out = []
        for b, xD in rhs:
            r = A.createVecLeft()
            r.array[:] = b.array_r[: self.own_off[-1]]
            tmp = A.createVecLeft()
            A.mult(xD, tmp)
            r.axpy(-1.0, tmp)
            for idx, _, _ in parts:
                r.array[idx] = xD.array_r[idx]
            out.append(r)
        A.zeroRowsColumns(rows, 1.0)
        return out

    def constrained_rhs(self, rhs: list[tuple[PETSc.Vec, PETSc.Vec]]) -> list[PETSc.Vec]:
        """Right-hand sides for a matrix already eliminated by :meth:`eliminate`, when every
        ``x_D`` is zero (no lifting): ``b`` on free rows, 0 on constrained rows."""
        out = []
        for b, _ in rhs:
            r = self.A.createVecLeft()
            r.array[:] = b.array_r[: self.own_off[-1]]
            for idx, _, _ in self._bc_rows()[1]:
                r.array[idx] = 0.0
            out.append(r)
        return out

    # --- unknowns --------------------------------------------------------------------------
    def add_increment(self, du: PETSc.Vec, scale: float = 1.0) -> None:
        arr = du.array_r
        for k, f in enumerate(self.fields):
            f.x.array[: self.n_owned[k]] += scale * arr[self.own_off[k]: self.own_off[k + 1]]
            f.x.scatter_forward()

    def owned(self, arrays: list[np.ndarray]) -> np.ndarray:
        """Owned values of per-field local arrays (``f.x.array`` layout, e.g. a snapshot of
        the fields) in system (owned) order."""
        return np.concatenate([a[: self.n_owned[k]] for k, a in enumerate(arrays)])

    def owned_sum(self, vec_array: np.ndarray, rows: np.ndarray) -> float:
        return self.comm.allreduce(float(np.sum(vec_array[rows])), op=MPI.SUM)

    def norm(self, arr: np.ndarray) -> float:
        return float(np.sqrt(self.comm.allreduce(float(np.dot(arr, arr)), op=MPI.SUM)))


def _sum(s):
    """Sum of the components of a test function (scalar or vector), for zero forms."""
    return s if s.ufl_shape == () else sum(s[i] for i in range(s.ufl_shape[0]))
