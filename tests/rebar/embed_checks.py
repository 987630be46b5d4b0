"""Embedded-rebar checks, run in-process (1 rank) by test_embed.py and under
``mpirun -n 2 python3 tests/rebar/embed_checks.py NAME`` by the mpi tests."""

from __future__ import annotations

import sys
from pathlib import Path

import dolfinx
import numpy as np
from mpi4py import MPI

sys.path.insert(0, str(Path(__file__).parent))
from blocksolve import BlockProblem, line_mesh  # noqa: E402

from qfwall.rebar.embed import RebarCoupling  # noqa: E402
from qfwall.rebar.family import BarFamily  # noqa: E402
from qfwall.rebar.section import shear_factor_circle  # noqa: E402
from qfwall.rebar.steel import Steel  # noqa: E402

COMM = MPI.COMM_WORLD
D = 0.012
ST = Steel()
EI = ST.E * np.pi * D**4 / 64
EA = ST.E * np.pi * D**2 / 4
KGA = shear_factor_circle(ST.nu) * ST.G * np.pi * D**2 / 4


def _all_cells_tags(msh):
    n = msh.topology.index_map(1).size_local + msh.topology.index_map(1).num_ghosts
    return dolfinx.mesh.meshtags(msh, 1, np.arange(n, dtype=np.int32),
                                 np.full(n, 7, dtype=np.int32))


def _line_problem(element: str, axis, L: float, n: int) -> tuple[BlockProblem, np.ndarray]:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    x0 = np.array([0.2, -0.3, 0.1])
    msh = line_mesh(COMM, x0, x0 + L * axis, n)
    V = dolfinx.fem.functionspace(msh, ("Lagrange", 1, (3,)))
    cp = RebarCoupling.from_tags(msh, _all_cells_tags(msh),
                                 [(BarFamily("bar", D, ST, element), [7])])
    pb = BlockProblem(V, cp)
    pb.clamp(0, x0)
    if cp.has_rotations:
        pb.clamp(1, x0)
    return pb, x0


def check_line_cantilever() -> None:
    """Tip force on a line mesh of beams: deflection P L^3/3EI + P L/kGA (Timoshenko),
    P L^3/3EI (Euler-Bernoulli), axial P L/EA; rel. 1e-6 (1 and 2 ranks)."""
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    t = np.cross(axis, [0.0, 0.0, 1.0])
    t /= np.linalg.norm(t)
    L, P = 0.05, 300.0  # stocky: shear ~4 % of the deflection
    for element, shear in (("timoshenko", True), ("euler_bernoulli", False)):
        pb, x0 = _line_problem(element, axis, L, 6)
        pb.point_load(0, x0 + L * axis, P * t + 10 * P * axis)
        pb.newton()
        pb.coupling.commit()
        u = pb.value(0, x0 + L * axis)
        w = P * L**3 / (3 * EI) + (P * L / KGA if shear else 0.0)
        assert abs(u @ t / w - 1) < 1e-6, (element, u @ t, w)
        assert abs(u @ axis / (10 * P * L / EA) - 1) < 1e-6, (element, u @ axis)
        th = pb.value(1, x0 + L * axis)
        assert abs(th @ np.cross(axis, t) / (P * L**2 / (2 * EI)) - 1) < 1e-6
        # linear elastic: external work = stored elastic energy of the steel
        W = 0.5 * (P * t + 10 * P * axis) @ u
        assert abs(pb.coupling.energies()["w_steel_elastic"] / W - 1) < 1e-8
        N = pb.coupling.output_fields()["N"]
        n_own = N.function_space.dofmap.index_map.size_local
        total = COMM.allreduce(float(N.x.array[:n_own].sum()), op=MPI.SUM)
        assert abs(total / (6 * 10 * P) - 1) < 1e-9, total


def analytic_strain(sig_path: np.ndarray) -> np.ndarray:
    """Strain under a stress path (stress control), linear isotropic hardening."""
    out, eps_p, p = [], 0.0, 0.0
    for s in sig_path:
        sy = ST.fy + ST.H * p
        if abs(s) > sy:
            dp = (abs(s) - sy) / ST.H
            p += dp
            eps_p += np.sign(s) * dp
        out.append(s / ST.E + eps_p)
    return np.array(out)


def check_line_cyclic_plastic() -> None:
    """Bar (truss, Timoshenko) on a line, tip force cycled beyond yield: tip strain vs the
    hardening law; external work = elastic + plastic work; plastic strain output."""
    A = np.pi * D**2 / 4
    # branches split at the yield points (555, -600, 610 MPa for this path), so that
    # N(u) is linear within every step and the trapezoidal external work is exact
    knots = [0.0, 555e6, 600e6, -600e6, -610e6, 610e6, 630e6]
    sig = np.concatenate([[0.0]] + [np.linspace(a, b, 4)[1:] for a, b in
                                     zip(knots[:-1], knots[1:], strict=True)])
    eps_ref = analytic_strain(sig)
    L = 0.4
    for element in ("truss", "timoshenko"):
        pb, x0 = _line_problem(element, [1.0, 0.0, 0.0], L, 4)
        if element == "truss":  # transverse mechanism of a truss line: fix y, z
            n = pb.V.dofmap.index_map.size_local + pb.V.dofmap.index_map.num_ghosts
            pb.clamp_dofs(0, (3 * np.arange(n)[:, None] + np.array([1, 2])).ravel())
        pb.point_load(0, x0 + [L, 0, 0], [A, 0.0, 0.0])
        work, u_prev, s_prev = 0.0, 0.0, 0.0
        for s, e_ref in zip(sig[1:], eps_ref[1:], strict=True):
            pb.newton(scale=s)
            pb.coupling.commit()
            u = pb.value(0, x0 + [L, 0, 0])[0]
            assert abs(u / L - e_ref) < 1e-9 * max(abs(e_ref), 1e-3), (element, s, u / L, e_ref)
            work += 0.5 * (s + s_prev) * A * (u - u_prev)
            u_prev, s_prev = u, s
        en = pb.coupling.energies()
        stored = en["w_steel_elastic"] + en["w_steel_plastic_work"]
        assert abs(work / stored - 1) < 1e-9, (work, stored)
        eps_p = pb.coupling.output_fields()["eps_p"]
        n_own = eps_p.function_space.dofmap.index_map.size_local
        vals = eps_p.x.array[:n_own]
        assert np.allclose(vals, eps_ref[-1] - sig[-1] / ST.E, rtol=1e-9), vals


def _box_problem(E_c: float, families, preallocate: bool = True
                 ) -> tuple[BlockProblem, RebarCoupling]:
    msh = dolfinx.mesh.create_box(COMM, [[0.0, -0.1, -0.1], [1.0, 0.1, 0.1]], [10, 2, 2],
                                  dolfinx.mesh.CellType.hexahedron)
    msh.topology.create_entities(1)
    on_x = dolfinx.mesh.locate_entities(
        msh, 1, lambda x: np.isclose(x[1], 0.0) & np.isclose(x[2], 0.0))
    on_z = dolfinx.mesh.locate_entities(
        msh, 1, lambda x: np.isclose(x[0], 0.5) & np.isclose(x[1], 0.0))
    ent = np.concatenate([on_x, on_z])
    val = np.concatenate([np.full(on_x.size, 1), np.full(on_z.size, 2)]).astype(np.int32)
    order = np.argsort(ent)
    tags = dolfinx.mesh.meshtags(msh, 1, ent[order].astype(np.int32), val[order])
    V = dolfinx.fem.functionspace(msh, ("Lagrange", 1, (3,)))
    cp = RebarCoupling.from_tags(msh, tags, families)
    pb = BlockProblem(V, cp, E_c=E_c, preallocate=preallocate)
    fdofs = dolfinx.fem.locate_dofs_geometrical(V, lambda x: np.isclose(x[0], 0.0))
    pb.clamp_dofs(0, (3 * fdofs[:, None] + np.arange(3)).ravel())
    if cp.has_rotations:
        pb.clamp(1, [0.0, 0.0, 0.0])
    return pb, cp


def check_box_embedded_cantilever() -> None:
    """Bar along mesh edges of a very soft hex block (E_c = 1e-3 Pa): tip deflection vs
    Timoshenko theory; a transverse truss family through it (truss-only rotation nodes
    fixed); energy balance 1/2 f.u = steel + concrete elastic energy."""
    fam = [(BarFamily("x", D, ST, "timoshenko"), [1]), (BarFamily("z", D, ST, "truss"), [2])]
    pb, cp = _box_problem(1e-3, fam)
    P = 20.0
    tip = [1.0, 0.0, 0.0]
    pb.point_load(0, tip, [0.0, P, 0.0])
    pb.newton()
    cp.commit()
    u = pb.value(0, tip)
    w = P / (3 * EI) + P / KGA
    assert abs(u[1] / w - 1) < 1e-6, (u[1], w)
    assert abs(cp.energies()["w_steel_elastic"] / (0.5 * P * u[1]) - 1) < 1e-5


def check_box_anchor_rotations() -> None:
    """Torsion anchor: a tip torque on the straight embedded bar is carried by the anchor
    springs only (no force on the concrete), nothing is singular, and the rotation field
    has no twist where no torque acts."""
    fam = [(BarFamily("x", D, ST, "timoshenko"), [1])]
    pb, cp = _box_problem(1e-3, fam)
    pb.point_load(1, [1.0, 0.0, 0.0], [0.5, 0.0, 0.0])
    pb.newton()
    th = pb.value(1, [1.0, 0.0, 0.0])
    assert th[0] > 0 and abs(th[1]) < 1e-12 * th[0] and abs(th[2]) < 1e-12 * th[0]
    umax = COMM.allreduce(float(np.abs(pb.fields[0].x.array).max(initial=0)), op=MPI.MAX)
    assert umax < 1e-12 * th[0]


def check_preallocation_complete() -> None:
    """The coupling's pattern extension (in place, first assembly) and preallocate_with (a
    new matrix) hold every coupling entry (a strict matrix accepts later assemblies) and
    give the same Jacobian as PETSc's mallocs."""
    from petsc4py import PETSc

    fam = [(BarFamily("x", D, ST, "timoshenko"), [1]), (BarFamily("z", D, ST, "truss"), [2])]
    rng = np.random.default_rng(COMM.rank)
    ref = None
    mats = []
    for mode in ("mallocs", "extend", "preallocate_with"):
        pb, cp = _box_problem(1e9, fam, preallocate=mode == "preallocate_with")
        cp.extend_pattern = mode == "extend"
        if ref is None:
            ref = [1e-4 * rng.normal(size=f.x.array.size) for f in pb.fields]
        for f, r in zip(pb.fields, ref, strict=True):
            f.x.array[:] = r
            f.x.scatter_forward()
        if mode != "mallocs":
            pb.A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        pb.jacobian()
        pb.A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        mats.append(pb.jacobian().copy())  # strict: the pattern must be complete
    for M in mats[1:]:
        assert M.getInfo()["nz_used"] == mats[0].getInfo()["nz_used"]
        M.axpy(-1.0, mats[0], structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
        assert M.norm() <= 1e-12 * mats[0].norm(), M.norm()


def check_box_crossing_beams() -> None:
    """Two beam families crossing at a shared vertex (as the web grids): the crossing node
    is not torsion-anchored (its twist is the other bar's bending), all other nodes are;
    the system is regular and 1/2 f.u equals the stored steel energy."""
    fam = [(BarFamily("x", D, ST, "timoshenko"), [1]),
           (BarFamily("z", 0.008, ST, "euler_bernoulli"), [2])]
    pb, cp = _box_problem(1e-3, fam)
    n_anchor = COMM.allreduce(cp._anchor[0].size, op=MPI.SUM)
    n_nodes = cp.W.dofmap.index_map.size_global
    assert n_nodes == 11 + 3 - 1 and n_anchor == n_nodes - 1, (n_nodes, n_anchor)
    f = np.array([0.0, 15.0, 4.0])
    pb.point_load(0, [1.0, 0.0, 0.0], f)
    pb.point_load(0, [0.5, 0.0, 0.1], [0.0, 3.0, 0.0])
    pb.newton()
    cp.commit()
    work = 0.5 * (f @ pb.value(0, [1.0, 0.0, 0.0]) + 3.0 * pb.value(0, [0.5, 0.0, 0.1])[1])
    assert abs(cp.energies()["w_steel_elastic"] / work - 1) < 1e-6


CHECKS = {f.__name__: f for f in (check_line_cantilever, check_line_cyclic_plastic,
                                  check_box_embedded_cantilever, check_box_anchor_rotations,
                                  check_box_crossing_beams, check_preallocation_complete)}

if __name__ == "__main__":
    names = sys.argv[1:] or list(CHECKS)
    for name in names:
        CHECKS[name]()
        if COMM.rank == 0:
            print(f"{name}: ok", flush=True)
