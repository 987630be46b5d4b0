"""A small Newton on the block system [u, theta] for the rebar tests (not the fem Newton).

Same protocol as qfwall.fem.coupling: residual R = f_int - f_ext in ``b``, Jacobian in
``A`` (MAT_NEW_NONZERO_ALLOCATION_ERR false, so the coupling's u-theta blocks allocate at
the first assembly), Dirichlet rows/columns replaced after every contribution, MUMPS LU.
"""

from __future__ import annotations

import dolfinx
import dolfinx.fem.petsc
import numpy as np
import ufl
from mpi4py import MPI
from petsc4py import PETSc

from qfwall.fem.coupling import BlockLayout, nearest_node


def line_mesh(comm: MPI.Comm, x0, x1, n: int) -> dolfinx.mesh.Mesh:
    """``n`` interval cells from ``x0`` to ``x1`` in 3D (gdim 3), distributed over ranks."""
    if comm.rank == 0:
        s = np.linspace(0.0, 1.0, n + 1)[:, None]
        x = np.asarray(x0, float) + s * (np.asarray(x1, float) - np.asarray(x0, float))
        cells = np.stack([np.arange(n), np.arange(1, n + 1)], axis=1).astype(np.int64)
    else:
        x, cells = np.zeros((0, 3)), np.zeros((0, 2), dtype=np.int64)
    import basix.ufl
    domain = ufl.Mesh(basix.ufl.element("Lagrange", "interval", 1, shape=(3,)))
    return dolfinx.mesh.create_mesh(comm, cells, x, domain)


class BlockProblem:
    """Concrete (optional linear-elastic, isotropic E_c, nu_c) + one coupling."""

    def __init__(self, V: dolfinx.fem.FunctionSpace, coupling, E_c: float = 0.0,
                 nu_c: float = 0.2, preallocate: bool = False):
        self.V = V
        self.coupling = coupling
        self.spaces = [V, *coupling.spaces(V)]
        coupling.field_indices = list(range(len(self.spaces)))
        self.fields = [dolfinx.fem.Function(S) for S in self.spaces]
        msh = V.mesh
        u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
        lam = E_c * nu_c / ((1 + nu_c) * (1 - 2 * nu_c))
        mu = E_c / (2 * (1 + nu_c))

        def sig(w):
            e = ufl.sym(ufl.grad(w))
            return 2 * mu * e + lam * ufl.tr(e) * ufl.Identity(len(w))

        zero = dolfinx.fem.Constant(msh, 0.0)
        if msh.topology.dim == 3 and E_c > 0:
            a00 = ufl.inner(sig(u), ufl.sym(ufl.grad(v))) * ufl.dx
            L0 = ufl.inner(sig(self.fields[0]), ufl.sym(ufl.grad(v))) * ufl.dx
        else:
            a00 = zero * ufl.inner(u, v) * ufl.dx
            L0 = zero * ufl.inner(self.fields[0], v) * ufl.dx
        a = [[a00]]
        L = [L0]
        for S in self.spaces[1:]:
            t, s = ufl.TrialFunction(S), ufl.TestFunction(S)
            zs = dolfinx.fem.Constant(S.mesh, PETSc.ScalarType(0.0))
            for row in a:
                row.append(None)
            a.append([None] * (len(a[0]) - 1) + [zs * ufl.inner(t, s) * ufl.dx])
            z3 = dolfinx.fem.Constant(S.mesh, np.zeros(S.value_shape))
            L.append(ufl.inner(z3, s) * ufl.dx)
        self.a = dolfinx.fem.form(a)
        self.L = dolfinx.fem.form(L)
        self.A = dolfinx.fem.petsc.create_matrix_block(self.a)
        self.A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
        self.b = dolfinx.fem.petsc.create_vector_block(self.L)
        self.x = self.b.duplicate()
        self.layout = BlockLayout(self.spaces, self.A)
        if preallocate:  # new matrix with the union pattern (else: the coupling extends it)
            from qfwall.rebar.sparsity import preallocate_with

            dolfinx.fem.petsc.assemble_matrix_block(self.A, self.a, bcs=[])
            self.A.assemble()
            self.A = preallocate_with(self.A, coupling.matrix_blocks(self.layout))
            self.layout = BlockLayout(self.spaces, self.A)
        self.bc_dofs: list[tuple[int, np.ndarray]] = []  # (field, unrolled local dofs)
        for bc in coupling.bcs(self.spaces[1:]):
            W = getattr(bc.function_space, "_cpp_object", bc.function_space)
            k = 1 + [S._cpp_object for S in self.spaces[1:]].index(W)
            self.bc_dofs.append((k, bc.dof_indices()[0]))
        self.loads: list[tuple[int, np.ndarray, np.ndarray]] = []
        ksp = PETSc.KSP().create(msh.comm)
        ksp.setType("preonly")
        ksp.getPC().setType("lu")
        ksp.getPC().setFactorSolverType("mumps")
        self.ksp = ksp

    def clamp(self, k: int, point, comps=(0, 1, 2)) -> None:
        node, dist = nearest_node(self.spaces[k], point)
        assert dist < 1e-12, f"no node at {point}"
        if node >= 0:
            self.bc_dofs.append((k, 3 * node + np.asarray(comps, dtype=np.int32)))

    def clamp_dofs(self, k: int, dofs: np.ndarray) -> None:
        self.bc_dofs.append((k, np.asarray(dofs, dtype=np.int32)))

    def point_load(self, k: int, point, value) -> None:
        """External force (k = 0) or moment (k = 1) at the node at ``point``."""
        node, dist = nearest_node(self.spaces[k], point)
        assert dist < 1e-12, f"no node at {point}"
        if node >= 0:
            self.loads.append((k, 3 * node + np.arange(3, dtype=np.int32),
                               np.asarray(value, float)))

    def value(self, k: int, point) -> np.ndarray:
        """Nodal value of field ``k`` at ``point`` (collective)."""
        node, _ = nearest_node(self.spaces[k], point)
        v = self.fields[k].x.array[3 * node:3 * node + 3] if node >= 0 else np.zeros(3)
        return self.V.mesh.comm.allreduce(v, op=MPI.SUM)

    def _bc_local(self):
        rows = [self.layout.local_index(k, d[d < self.layout.num_owned(k)])
                for k, d in self.bc_dofs]
        return np.concatenate(rows).astype(PETSc.IntType) if rows else np.zeros(0, PETSc.IntType)

    def residual(self, scale: float = 1.0) -> PETSc.Vec:
        b = self.b
        with b.localForm() as bl:
            bl.set(0.0)
        dolfinx.fem.petsc.assemble_vector_block(b, self.L, self.a, bcs=[])
        self.coupling.assemble(self.fields, self.layout, None, b)
        for k, dofs, val in self.loads:
            self.layout.add_vector(b, k, dofs, -scale * val)
        b.assemble()
        rows = self._bc_local()
        g = self.layout.lgmap.apply(rows).astype(PETSc.IntType)
        b.setValues(g, np.zeros(g.size), addv=PETSc.InsertMode.INSERT_VALUES)
        b.assemble()
        return b

    def jacobian(self) -> PETSc.Mat:
        A = self.A
        A.zeroEntries()
        dolfinx.fem.petsc.assemble_matrix_block(A, self.a, bcs=[])
        self.coupling.assemble(self.fields, self.layout, A, None)
        A.assemble()
        A.zeroRowsColumnsLocal(self._bc_local(), 1.0)
        return A

    def newton(self, scale: float = 1.0, rtol: float = 1e-10, max_it: int = 25) -> int:
        """Solve R = 0 at load factor ``scale``; returns iterations (raises if no
        convergence). The coupling's trial state is committed by the caller."""
        r0 = None
        for it in range(max_it):
            b = self.residual(scale)
            r = b.norm()
            r0 = r if r0 is None else r0
            if it > 0 and r <= rtol * max(r0, 1e-300):
                return it
            A = self.jacobian()
            self.ksp.setOperators(A)
            b.scale(-1.0)
            self.ksp.solve(b, self.x)
            for k, f in enumerate(self.fields):
                n = self.layout.num_owned(k)
                g = self.layout.global_index(k, np.arange(n, dtype=np.int32))
                f.x.array[:n] += self.x.getValues(g)
                f.x.scatter_forward()
            if r == 0.0:
                self.residual(scale)
                return it + 1
        raise RuntimeError(f"block Newton: no convergence in {max_it} iterations (|R| = {r})")
