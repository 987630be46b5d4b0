"""Rebar element throughput: element evaluations (force + tangent) per second.

    docker/run python3 benchmarks/rebar.py [--n 20000] [--repeat 5]

1. The Numba element routines alone (``BarElements.evaluate``), per element type, in the
   plastic regime (every fibre yielding: the return map's costly branch), default section
   (4 x 12 fibres, 2 Gauss points for beams).
2. The embedded coupling's ``assemble`` (gather dofs, evaluate, ``setValuesLocalRCV`` into a
   block matrix and ``setValues`` into the vector) for bars along the edges of a hex box,
   per Newton iteration, and its share spent in the element routine.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from qfwall.rebar.family import BarElements, BarFamily


def bench_elements(n: int, repeat: int) -> None:
    rng = np.random.default_rng(0)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    xa = rng.uniform(size=(n, 3))
    X = np.stack([xa, xa + 0.1 * axis], axis=1)
    for element in ("timoshenko", "euler_bernoulli", "truss"):
        fam = BarFamily("b", 0.012, element=element)
        bars = BarElements(fam, X)
        q = 1e-5 * rng.normal(size=(n, fam.ndofs))
        q[:, 3:6] += 0.01 * 0.1 * axis  # 1 % axial stretch: all fibres plastic
        bars.evaluate(q)  # compile / load cache
        for want_K in (True, False):
            t = []
            for _ in range(repeat):
                t0 = time.perf_counter()
                bars.evaluate(q, want_K=want_K)
                t.append(time.perf_counter() - t0)
            best = min(t)
            nfib = bars.sec.A.size * bars.ngp
            plastic = bool((bars.p_t > 0).all())
            print(f"{element:16s} {'F+K' if want_K else 'F  '}: {n / best:12.4g} elements/s "
                  f"({best / n * 1e6:.3f} us/element, {nfib} fibre points, "
                  f"{bars.p.size / best:.3g} fibre updates/s; plastic: {plastic})")


def bench_assemble(nx: int, repeat: int) -> None:
    import dolfinx

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "rebar"))
    from blocksolve import BlockProblem

    from qfwall.rebar.embed import RebarCoupling

    comm = MPI.COMM_WORLD
    msh = dolfinx.mesh.create_box(comm, [[0, 0, 0], [nx * 0.1, 1.0, 0.2]], [nx, 10, 2],
                                  dolfinx.mesh.CellType.hexahedron)
    msh.topology.create_entities(1)
    grid = dolfinx.mesh.locate_entities(msh, 1, lambda x: np.isclose(x[2], 0.1))  # bar grid
    V = dolfinx.fem.functionspace(msh, ("Lagrange", 1, (3,)))
    first = {}
    for mode in ("PETSc mallocs", "extend_pattern (default)", "preallocate_with"):
        cp = RebarCoupling(msh, [(BarFamily("grid", 0.012), grid)])
        cp.extend_pattern = mode.startswith("extend")
        pb = BlockProblem(V, cp, E_c=1e9, preallocate=mode == "preallocate_with")
        t1 = time.perf_counter()
        pb.jacobian()
        first[mode] = comm.allreduce(time.perf_counter() - t1, op=MPI.MAX)
    n = comm.allreduce(sum(b.n for b in cp.bars), op=MPI.SUM)
    rng = np.random.default_rng(1)
    for f in pb.fields:
        f.x.array[:] = 1e-4 * rng.normal(size=f.x.array.size)
    tj, tr, tk = [], [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        pb.A.zeroEntries()
        cp.assemble(pb.fields, pb.layout, pb.A, None)
        pb.A.assemble()
        tj.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        with pb.b.localForm() as bl:
            bl.set(0.0)
        cp.assemble(pb.fields, pb.layout, None, pb.b)
        pb.b.assemble()
        tr.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for k, bars in enumerate(cp.bars):
            bars.evaluate(cp._gather(k, pb.fields[0].x.array, pb.fields[1].x.array))
        tk.append(time.perf_counter() - t0)
    tj, tr, tk = (comm.allreduce(min(t), op=MPI.MAX) for t in (tj, tr, tk))
    if comm.rank == 0:
        ndofs = sum(S.dofmap.index_map.size_global * 3 for S in pb.spaces)
        for mode, tj1 in first.items():
            print(f"first Jacobian ({ndofs} dofs, hex concrete + beams), {mode}: {tj1:.3f} s")
        print(f"embedded grid, {n} beam elements on {comm.size} rank(s): matrix assembly "
              f"{tj * 1e3:.2f} ms ({n / tj:.4g} elements/s), residual {tr * 1e3:.2f} ms "
              f"({n / tr:.4g} elements/s); element routine alone {tk * 1e3:.2f} ms")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="elements (routine benchmark)")
    ap.add_argument("--nx", type=int, default=42, help="cells along x of the embedded grid")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    if MPI.COMM_WORLD.rank == 0:
        bench_elements(a.n, a.repeat)
    bench_assemble(a.nx, a.repeat)
