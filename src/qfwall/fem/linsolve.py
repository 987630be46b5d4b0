"""Linear solvers for the (non-symmetric) Newton tangent: MUMPS LU, GMRES+GAMG, hypre.

MUMPS with ``reuse_maxit > 0`` (factor reuse): a new matrix is first solved by GMRES
preconditioned with the factors of an earlier one (``PCSetReusePreconditioner``; right
preconditioning, so the tolerance is on the true residual); only when GMRES does not reach
``reuse_rtol`` within ``reuse_maxit`` iterations is the matrix factorised. On the wall a
factorisation costs 20-25 back-substitutions (h = 0.10 m: 0.77 s vs 0.035 s) while the Newton
matrix changes little from one iteration to the next. PETSc's KSP does the Krylov part; the
policy (try, then factorise) is what PETSc has no option for.

The symmetric (secant) matrices are factorised in a KSP of their own (MUMPS LDL^T), so that
the symbolic analyses of both factorisations are kept across the switches between the
consistent LU and the secant. ``secant_factor = "cholmod"`` (serial) factorises them by
CHOLMOD's supernodal Cholesky instead: on the wall's matrices
(h = 0.10 m, 32 k unknowns) its numeric factorisation takes 0.26-0.33 s against 0.59 s for
MUMPS LDL^T (``benchmarks/direct_solvers.py``). A matrix CHOLMOD cannot factorise (not
positive definite) falls back to MUMPS LDL^T, counted in ``counts["cholmod_fallbacks"]``."""

from __future__ import annotations

import time

import dolfinx
import numpy as np
from petsc4py import PETSc

SOLVERS = ("mumps", "gmres-gamg", "hypre")
#: packages for the symmetric (secant) matrices with solver.linear = "mumps"
SECANT_FACTORS = ("mumps", "cholmod")
#: MUMPS fill-reducing orderings (ICNTL(7)); "auto" lets MUMPS choose (METIS when built in)
MUMPS_ORDERINGS = {"amd": 0, "amf": 2, "scotch": 3, "pord": 4, "metis": 5, "qamd": 6,
                   "auto": 7}


def rigid_body_modes(V: dolfinx.fem.FunctionSpace) -> PETSc.NullSpace:
    """Rigid-body near-nullspace of a vector displacement space (GAMG aggregation)."""
    gdim = V.mesh.geometry.dim
    bs = V.dofmap.index_map_bs
    n = V.dofmap.index_map.size_local
    x = V.tabulate_dof_coordinates()[:n]
    modes = []
    nmodes = 3 if gdim == 2 else 6
    for k in range(nmodes):
        a = np.zeros((n, bs))
        if k < gdim:
            a[:, k] = 1.0
        elif gdim == 2:
            a[:, 0], a[:, 1] = -x[:, 1], x[:, 0]
        else:
            i, j = [(0, 1), (1, 2), (2, 0)][k - 3]
            a[:, i], a[:, j] = -x[:, j], x[:, i]
        modes.append(a.ravel())
    vecs = []
    for m in modes:
        v = PETSc.Vec().createMPI((n * bs, PETSc.DECIDE), bsize=bs, comm=V.mesh.comm)
        v.array[:] = m
        vecs.append(v)
    # orthonormalise (GAMG wants linearly independent, well scaled vectors)
    for i, v in enumerate(vecs):
        for w in vecs[:i]:
            v.axpy(-v.dot(w), w)
        v.normalize()
    return PETSc.NullSpace().create(vectors=vecs, comm=V.mesh.comm)


class LinearSolver:
    """A KSP configured by name; :meth:`solve` returns False on failure (no exception).

    MUMPS: ``-mat_mumps_icntl_14`` (workspace increase, %) defaults to 200 because damaged
    states need it; after a failed factorisation the KSP is reset (else the next solve
    aborts with INFOG(1) = -3).
    """

    def __init__(self, comm, kind: str = "mumps", rtol: float = 1e-10, mumps_icntl_14: int = 200,
                 near_nullspace: PETSc.NullSpace | None = None, prefix: str = "qfwall_",
                 mumps_ordering: str = "auto", mumps_blr: float = 0.0,
                 reuse_maxit: int = 0, reuse_rtol: float = 1e-6,
                 secant_factor: str = "mumps"):
        if kind not in SOLVERS:
            raise ValueError(f"solver.linear = {kind!r}: valid solvers are {', '.join(SOLVERS)}")
        if mumps_ordering not in MUMPS_ORDERINGS:
            raise ValueError(f"solver.mumps_ordering = {mumps_ordering!r}: valid are "
                             f"{', '.join(MUMPS_ORDERINGS)}")
        if not 0.0 <= mumps_blr < 1.0:
            raise ValueError(f"solver.mumps_blr = {mumps_blr!r}: give 0 (off) or a dropping "
                             "tolerance in (0, 1), e.g. 1e-8")
        if reuse_maxit < 0:
            raise ValueError(f"solver.reuse_maxit = {reuse_maxit!r}: give 0 (off) or a positive "
                             "number of GMRES iterations")
        if reuse_maxit and (kind != "mumps" or mumps_blr > 0.0):
            raise ValueError(f"solver.reuse_maxit = {reuse_maxit}: factor reuse needs "
                             "solver.linear = 'mumps' with solver.mumps_blr = 0")
        if not 0.0 < reuse_rtol < 1.0:
            raise ValueError(f"solver.reuse_rtol = {reuse_rtol!r}: valid is 0 < rtol < 1")
        if secant_factor not in SECANT_FACTORS:
            raise ValueError(f"solver.secant_factor = {secant_factor!r}: valid are "
                             f"{', '.join(SECANT_FACTORS)}")
        if secant_factor == "cholmod":
            why = ("needs solver.linear = 'mumps'" if kind != "mumps" else
                   "is serial in PETSc: run on 1 rank or use 'mumps'" if comm.size > 1 else
                   "cannot be combined with solver.reuse_maxit > 0" if reuse_maxit else
                   "cannot be combined with solver.mumps_blr > 0" if mumps_blr else
                   "is not in this PETSc build" if not PETSc.Sys.hasExternalPackage("cholmod")
                   else "")
            if why:
                raise ValueError(f"solver.secant_factor = 'cholmod' {why} (this run: "
                                 f"{comm.size} rank(s), solver.linear = {kind!r}, "
                                 f"solver.reuse_maxit = {reuse_maxit}, "
                                 f"solver.mumps_blr = {mumps_blr})")
        self.kind = kind
        self.secant_factor = secant_factor
        self.reuse_maxit, self.reuse_rtol = reuse_maxit, reuse_rtol
        self.factored = False  # factors of an earlier matrix exist (factor reuse)
        self._A, self._symmetric = None, False  # operator and factor kind of the last solve
        self.ksp = PETSc.KSP().create(comm)
        self.ksp.setOptionsPrefix(prefix)
        self.near_nullspace = near_nullspace
        opts = PETSc.Options()
        if kind == "mumps":
            opts[f"{prefix}ksp_type"] = "preonly"
            opts[f"{prefix}pc_type"] = "lu"
            opts[f"{prefix}pc_factor_mat_solver_type"] = "mumps"
            opts[f"{prefix}mat_mumps_icntl_14"] = mumps_icntl_14
            opts[f"{prefix}mat_mumps_icntl_7"] = MUMPS_ORDERINGS[mumps_ordering]
            if mumps_blr > 0.0:
                # block low-rank factors (ICNTL(35) = 2, dropping CNTL(7)): approximate, so
                # they precondition GMRES, which makes the solution exact to ``rtol``
                opts[f"{prefix}mat_mumps_icntl_35"] = 2
                opts[f"{prefix}mat_mumps_cntl_7"] = mumps_blr
                opts[f"{prefix}ksp_type"] = "gmres"
                opts[f"{prefix}ksp_rtol"] = rtol
                opts[f"{prefix}ksp_max_it"] = 200
            if reuse_maxit:
                opts[f"{prefix}ksp_type"] = "gmres"
                opts[f"{prefix}ksp_pc_side"] = "right"
                opts[f"{prefix}ksp_norm_type"] = "unpreconditioned"
                opts[f"{prefix}ksp_gmres_restart"] = reuse_maxit
                opts[f"{prefix}ksp_max_it"] = reuse_maxit
                opts[f"{prefix}ksp_rtol"] = reuse_rtol
                opts[f"{prefix}ksp_atol"] = 0.0
        else:
            opts[f"{prefix}ksp_type"] = "gmres"
            opts[f"{prefix}ksp_gmres_restart"] = 200
            opts[f"{prefix}ksp_rtol"] = rtol
            opts[f"{prefix}ksp_max_it"] = 2000
            if kind == "gmres-gamg":
                opts[f"{prefix}pc_type"] = "gamg"
            else:
                opts[f"{prefix}pc_type"] = "hypre"
                opts[f"{prefix}pc_hypre_type"] = "boomeramg"
        self.ksp.setFromOptions()
        self._ksp_lu = self.ksp  # the MUMPS (or Krylov) KSP; self.ksp is the active one
        #: the symmetric (secant) matrices in a KSP of their own (MUMPS LDL^T or CHOLMOD), so
        #: that neither factorisation redoes its symbolic analysis at every switch between
        #: the consistent and the secant matrix (MUMPS, wall h = 0.10 m: 0.07 s of 0.66 for
        #: LDL^T, 0.15 s of 0.63 for LU). The same factors, two kept in memory at a time.
        #: Not with factor reuse or block low-rank factors (one KSP, switched, as before).
        self._ksp_sym = None
        if kind == "mumps" and not reuse_maxit and not mumps_blr:
            sym = f"{prefix}sym_"
            self._ksp_sym = PETSc.KSP().create(comm)
            self._ksp_sym.setOptionsPrefix(sym)
            opts[f"{sym}ksp_type"] = "preonly"
            opts[f"{sym}pc_type"] = "cholesky"
            opts[f"{sym}pc_factor_mat_solver_type"] = secant_factor
            if secant_factor == "mumps":
                opts[f"{sym}mat_mumps_icntl_14"] = mumps_icntl_14
                opts[f"{sym}mat_mumps_icntl_7"] = MUMPS_ORDERINGS[mumps_ordering]
            self._ksp_sym.setFromOptions()
        self.iterations = 0
        #: factorisations (``solve``: operator set up) and solves with existing factors
        #: (every right-hand side, including those of ``solve``), with their times (s)
        self.counts = {"setups": 0, "backsolves": 0, "reuses": 0, "reuse_failures": 0,
                       "reuse_iterations": 0, "cholmod": 0, "cholmod_fallbacks": 0}
        self.times = {"setup": 0.0, "backsolve": 0.0, "reuse": 0.0}

    def resolve(self, rhs: list[PETSc.Vec], out: list[PETSc.Vec]) -> bool:
        """Solve with the operator and factors of the last :meth:`solve` (the matrix must
        not have changed since). With factor reuse: GMRES on that operator, which is
        factorised after all if GMRES does not converge."""
        if self.reuse_maxit:
            return self._reuse(self._A, rhs, out) or self._factorise(self._A, rhs, out,
                                                                     self._symmetric)
        return self._backsolve(rhs, out)

    def _backsolve(self, rhs: list[PETSc.Vec], out: list[PETSc.Vec]) -> bool:
        t0 = time.perf_counter()
        try:
            for b, x in zip(rhs, out, strict=True):
                self.ksp.solve(b, x)
                self.counts["backsolves"] += 1
                self.iterations = self.ksp.getIterationNumber()
                if self.ksp.getConvergedReason() < 0 or not np.isfinite(x.norm()):
                    raise PETSc.Error(self.ksp.getConvergedReason())
        except PETSc.Error:
            self._reset()
            return False
        finally:
            self.times["backsolve"] += time.perf_counter() - t0
        return True

    def _reset(self) -> None:
        self.ksp.reset()
        self.ksp.setFromOptions()
        self.factored = False
        self.ksp = self._ksp_lu

    def _reuse(self, A: PETSc.Mat, rhs: list[PETSc.Vec], out: list[PETSc.Vec]) -> bool:
        """GMRES on ``A`` preconditioned by the existing factors (the PC's reuse flag is on
        outside :meth:`_factorise`); False, factors kept, when a right-hand side does not
        converge within ``reuse_maxit`` iterations."""
        self.ksp.setOperators(A)
        t0 = time.perf_counter()
        ok = True
        for b, x in zip(rhs, out, strict=True):
            self.ksp.solve(b, x)
            self.counts["reuse_iterations"] += self.ksp.getIterationNumber()
            if self.ksp.getConvergedReason() <= 0 or not np.isfinite(x.norm()):
                ok = False
                break
        self.times["reuse"] += time.perf_counter() - t0
        self.counts["reuses" if ok else "reuse_failures"] += 1
        return ok

    def solve(self, A: PETSc.Mat, rhs: list[PETSc.Vec], out: list[PETSc.Vec],
              symmetric: bool = False) -> bool:
        """Solve ``A x_i = b_i`` for every right-hand side (one factorisation).

        ``symmetric`` (MUMPS): ``A`` is symmetric (the secant matrix after symmetric
        Dirichlet elimination): LDL^T (``pc_type cholesky``, MUMPS SYM = 2, pivoting)
        instead of LU, ~1.7x faster (wall, h = 0.10), in a KSP of its own (CHOLMOD with
        ``secant_factor = "cholmod"``), so that neither factorisation redoes its symbolic
        analysis at a switch (with factor reuse or block low-rank factors one KSP is
        switched, and the switch redoes it). With factor reuse (``reuse_maxit > 0``) the factors of
        an earlier matrix, LU or LDL^T, are first tried as GMRES preconditioner."""
        self._A, self._symmetric = A, symmetric  # for resolve()
        if self.reuse_maxit and self.factored and self._reuse(A, rhs, out):
            return True
        return self._factorise(A, rhs, out, symmetric)

    def _factorise(self, A: PETSc.Mat, rhs: list[PETSc.Vec], out: list[PETSc.Vec],
                   symmetric: bool = False) -> bool:
        if self.near_nullspace is not None:
            A.setNearNullSpace(self.near_nullspace)
        if symmetric and self._ksp_sym is not None:
            # the symmetric KSP (MUMPS LDL^T or CHOLMOD) keeps its own factors and analysis
            A.setOption(PETSc.Mat.Option.SYMMETRIC, True)
            self.ksp = self._ksp_sym
            if self.secant_factor == "cholmod":
                self.counts["cholmod"] += 1
            if self._set_up_and_solve(A, rhs, out):
                return True
            if self.secant_factor != "cholmod":
                return False
            self.counts["cholmod_fallbacks"] += 1  # MUMPS LDL^T by the switched KSP below
        self.ksp = self._ksp_lu
        pc = self.ksp.getPC()
        if self.kind == "mumps":
            A.setOption(PETSc.Mat.Option.SYMMETRIC, symmetric)
            kind = "cholesky" if symmetric else "lu"
            if pc.getType() != kind:
                pc.setType(kind)
                pc.setFactorSolverType("mumps")
        return self._set_up_and_solve(A, rhs, out)

    def _set_up_and_solve(self, A: PETSc.Mat, rhs: list[PETSc.Vec],
                          out: list[PETSc.Vec]) -> bool:
        """Factorise ``A`` (or set up the preconditioner) in the active KSP, timed apart,
        then solve; False, the KSP reset, when the set-up failed."""
        pc = self.ksp.getPC()
        pc.setReusePreconditioner(False)
        self.ksp.setOperators(A)
        t0 = time.perf_counter()
        try:
            self.ksp.setUp()
            failed = pc.getFailedReason() != 0
        except PETSc.Error:
            failed = True
        finally:
            self.counts["setups"] += 1
            self.times["setup"] += time.perf_counter() - t0
            # from now on a changed matrix keeps these factors (GMRES preconditioner) until
            # the next explicit factorisation
            pc.setReusePreconditioner(bool(self.reuse_maxit))
        if failed:
            self._reset()
            return False
        self.factored = True
        return self._backsolve(rhs, out)
