"""Benchmark of the JIT compiler flags of the hot forms (issue 6, :mod:`qfwall.fem.jit`).

    docker/run python3 benchmarks/fem_jit.py [--n 19] [--repeat 15]
        [--flags "-O2 -g0" "-O3 -ffast-math -fno-finite-math-only -g0" ...]

On a box of ``n^3`` P1 hexahedra with 2x2x2 quadrature-function coefficients (the wall's
forms: the secant matrix with two Lame coefficients, the consistent one with 36 tangent
components, the residual with the 6 stress components, the strain interpolation), prints
per flag set the mean time (ms) of one assembly of each into dolfinx's own CSR matrix /
vector (no PETSc insertion), the minimum of three rounds of ``--repeat`` calls. The first
flag set is dolfinx's default; the second is qfwall's (``qfwall.fem.jit.DEFAULT_CFLAGS``).
"""

from __future__ import annotations

import argparse
import time

import basix.ufl
import dolfinx
import numpy as np
import ufl
from mpi4py import MPI

from qfwall.fem.jit import DEFAULT_CFLAGS
from qfwall.fem.state import mandel_strain


def timed(f, repeat: int) -> float:
    """Least mean time (ms) of ``repeat`` calls over three rounds, after one warm-up."""
    f()
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(repeat):
            f()
        best = min(best, (time.perf_counter() - t0) / repeat * 1e3)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=19, help="hexahedra per box edge")
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--flags", nargs="*",
                    default=["-O2 -g0", " ".join(DEFAULT_CFLAGS), "-O3 -g0"],
                    help="flag sets to compare (each one string)")
    args = ap.parse_args()
    msh = dolfinx.mesh.create_box(MPI.COMM_WORLD, [[0, 0, 0], [1, 1, 1]], [args.n] * 3,
                                  dolfinx.mesh.CellType.hexahedron)
    cell = msh.basix_cell()
    V = dolfinx.fem.functionspace(msh, ("Lagrange", 1, (3,)))
    Q = {k: dolfinx.fem.functionspace(msh, basix.ufl.quadrature_element(
        cell, value_shape=shape, degree=2)) for k, shape in ((1, ()), (6, (6,)), (36, (36,)))}
    rng = np.random.default_rng(0)
    lam, mu = dolfinx.fem.Function(Q[1]), dolfinx.fem.Function(Q[1])
    sig, C = dolfinx.fem.Function(Q[6]), dolfinx.fem.Function(Q[36])
    u = dolfinx.fem.Function(V)
    for f in (lam, mu, sig, C, u):
        f.x.array[:] = rng.random(f.x.array.size)
    du, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    dx = ufl.Measure("dx", domain=msh, metadata={"quadrature_degree": 2})
    e_du, e_v = mandel_strain(du), mandel_strain(v)
    tr_du, tr_v = e_du[0] + e_du[1] + e_du[2], e_v[0] + e_v[1] + e_v[2]
    Cm = ufl.as_matrix([[C[6 * i + j] for j in range(6)] for i in range(6)])
    forms = {"secant matrix": (lam * tr_du * tr_v + 2.0 * mu * ufl.inner(e_du, e_v)) * dx,
             "consistent matrix": ufl.inner(ufl.dot(Cm, e_du), e_v) * dx,
             "residual": ufl.inner(sig, e_v) * dx}
    ipts = Q[6].element.interpolation_points()
    cells = np.arange(msh.topology.index_map(3).size_local, dtype=np.int32)
    print(f"box of {cells.size} hexahedra, {V.dofmap.index_map.size_global * 3} dofs, "
          f"8 points per cell; ms per assembly (least of 3 x {args.repeat})")
    for flags in args.flags:
        jo = {"cffi_extra_compile_args": flags.split()}
        row = []
        for name, a in forms.items():
            f = dolfinx.fem.form(a, jit_options=jo)
            asm = dolfinx.fem.assemble_matrix if f.rank == 2 else dolfinx.fem.assemble_vector
            row.append(f"{name} {timed(lambda f=f, asm=asm: asm(f), args.repeat):7.1f}")
        expr = dolfinx.fem.Expression(mandel_strain(u), ipts, jit_options=jo)
        row.append(f"strain {timed(lambda e=expr: e.eval(msh, cells), args.repeat):6.1f}")
        print(f"  {flags:45s} " + " | ".join(row))


if __name__ == "__main__":
    main()
