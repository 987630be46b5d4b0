"""Linear solvers for the (non-symmetric) Newton tangent: MUMPS LU, GMRES+GAMG, hypre."""

from __future__ import annotations

import time

import dolfinx
import numpy as np
from petsc4py import PETSc

SOLVERS = ("mumps", "gmres-gamg", "hypre")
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
                 mumps_ordering: str = "auto", mumps_blr: float = 0.0):
        if kind not in SOLVERS:
            raise ValueError(f"solver.linear = {kind!r}: valid solvers are {', '.join(SOLVERS)}")
        if mumps_ordering not in MUMPS_ORDERINGS:
            raise ValueError(f"solver.mumps_ordering = {mumps_ordering!r}: valid are "
                             f"{', '.join(MUMPS_ORDERINGS)}")
        if not 0.0 <= mumps_blr < 1.0:
            raise ValueError(f"solver.mumps_blr = {mumps_blr!r}: give 0 (off) or a dropping "
                             "tolerance in (0, 1), e.g. 1e-8")
        self.kind = kind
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
        self.iterations = 0
        #: factorisations (``solve``: operator set up) and solves with existing factors
        #: (every right-hand side, including those of ``solve``), with their times (s)
        self.counts = {"setups": 0, "backsolves": 0}
        self.times = {"setup": 0.0, "backsolve": 0.0}

    def resolve(self, rhs: list[PETSc.Vec], out: list[PETSc.Vec]) -> bool:
        """Solve with the operator and factors of the last :meth:`solve` (the matrix must
        not have changed since: PETSc then reuses the factorisation)."""
        t0 = time.perf_counter()
        try:
            for b, x in zip(rhs, out, strict=True):
                self.ksp.solve(b, x)
                self.counts["backsolves"] += 1
                self.iterations = self.ksp.getIterationNumber()
                if self.ksp.getConvergedReason() < 0 or not np.isfinite(x.norm()):
                    raise PETSc.Error(self.ksp.getConvergedReason())
        except PETSc.Error:
            self.ksp.reset()
            self.ksp.setFromOptions()
            return False
        finally:
            self.times["backsolve"] += time.perf_counter() - t0
        return True

    def solve(self, A: PETSc.Mat, rhs: list[PETSc.Vec], out: list[PETSc.Vec],
              symmetric: bool = False) -> bool:
        """Solve ``A x_i = b_i`` for every right-hand side (one factorisation).

        ``symmetric`` (MUMPS): ``A`` is symmetric (the secant matrix after symmetric
        Dirichlet elimination): LDL^T (``pc_type cholesky``, MUMPS SYM = 2, pivoting)
        instead of LU, ~1.7x faster (wall, h = 0.10). Switching between the two redoes
        the symbolic analysis once."""
        if self.near_nullspace is not None:
            A.setNearNullSpace(self.near_nullspace)
        if self.kind == "mumps":
            A.setOption(PETSc.Mat.Option.SYMMETRIC, symmetric)
            pc = self.ksp.getPC()
            kind = "cholesky" if symmetric else "lu"
            if pc.getType() != kind:
                pc.setType(kind)
                pc.setFactorSolverType("mumps")
        self.ksp.setOperators(A)
        t0 = time.perf_counter()
        try:  # the factorisation (LU) or preconditioner set-up, timed apart
            self.ksp.setUp()
        except PETSc.Error:
            self.ksp.reset()
            self.ksp.setFromOptions()
            return False
        finally:
            self.counts["setups"] += 1
            self.times["setup"] += time.perf_counter() - t0
        return self.resolve(rhs, out)
