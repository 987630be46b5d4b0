"""Elastic patch test on distorted meshes, and convergence to the Lame solution (plane strain)."""

from __future__ import annotations

import dolfinx
import gmsh
import numpy as np
import pytest
import ufl
from mpi4py import MPI

from qfwall.cases.run import resolve_case
from qfwall.fem.linsolve import LinearSolver
from qfwall.fem.mesh import MESH_BUILDERS, from_gmsh_model
from qfwall.fem.newton import Newton, NewtonOptions
from qfwall.fem.problem import build_problem
from qfwall.material import layout as L
from qfwall.material.tensors import to_mandel

E, NU = 30e9, 0.2
ELASTIC = {"E": E, "nu": NU, "elastic": True, "B0": 1e-3}


def _distort(msh: dolfinx.mesh.Mesh, amount: float) -> None:
    """Move interior geometry nodes randomly (a real patch test, not a structured grid)."""
    x = msh.geometry.x
    gdim = msh.geometry.dim
    lo, hi = x[:, :gdim].min(axis=0), x[:, :gdim].max(axis=0)
    inner = np.all((x[:, :gdim] > lo + 1e-9) & (x[:, :gdim] < hi - 1e-9), axis=1)
    rng = np.random.default_rng(3)
    x[inner, :gdim] += amount * (rng.random((inner.sum(), gdim)) - 0.5)


@pytest.mark.parametrize("cell,degree", [("triangle", 1), ("quadrilateral", 1),
                                         ("tetrahedron", 1), ("hexahedron", 1),
                                         ("triangle", 2), ("hexahedron", 2)])
def test_patch(cell, degree):
    gdim = 2 if cell in ("triangle", "quadrilateral") else 3
    case = resolve_case({
        "mesh": {"kind": "box", "length": [1.0] * gdim, "size": 0.25, "cell": cell},
        "fe": {"degree": degree}, "materials": {"m": ELASTIC},
        "loading": {"reaction_boundary": "xmax"},
    })
    md = MESH_BUILDERS["box"][1](case["mesh"], MPI.COMM_WORLD)
    _distort(md.mesh, 0.08)
    p = build_problem(case, md)
    G = np.array([[1.0, 0.4, -0.3], [0.2, -0.5, 0.6], [0.1, 0.3, 0.8]])[:gdim, :gdim] * 1e-4
    x = p.V.tabulate_dof_coordinates()[:, :gdim]
    fdim = md.mesh.topology.dim - 1
    facets = dolfinx.mesh.exterior_facet_indices(md.mesh.topology)
    nodes = dolfinx.fem.locate_dofs_topological(p.V, fdim, facets)
    dofs = (gdim * nodes[:, None] + np.arange(gdim)).ravel().astype(np.int32)
    exact = x @ G.T
    p.system.add_dirichlet(0, dofs, np.zeros(dofs.size), exact.ravel()[dofs])
    newton = Newton(p.system, LinearSolver(MPI.COMM_WORLD), NewtonOptions(rtol=1e-12))
    res = newton.step(0.0)
    assert res.converged
    interior = np.setdiff1d(np.arange(x.shape[0]), nodes)
    assert interior.size > 0
    u = p.u.x.array.reshape(-1, gdim)
    np.testing.assert_allclose(u[interior], exact[interior], atol=1e-10 * np.abs(exact).max())
    eps = np.zeros((3, 3))
    eps[:gdim, :gdim] = 0.5 * (G + G.T)
    lam, mu = E * NU / ((1 + NU) * (1 - 2 * NU)), E / (2 * (1 + NU))
    sig = lam * np.trace(eps) * np.eye(3) + 2 * mu * eps  # plane strain: sig_zz from eps_zz = 0
    np.testing.assert_allclose(p.state.trial[:, L.SIG], np.tile(to_mandel(sig), (p.state.n, 1)),
                               atol=1e-9 * np.abs(sig).max())


def _annulus(size: float, a: float, b: float):
    """Quarter annulus a < r < b in plane strain, gmsh physical groups named."""
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("annulus")
    if MPI.COMM_WORLD.rank == 0:
        occ = gmsh.model.occ
        outer = occ.addDisk(0, 0, 0, b, b)
        inner = occ.addDisk(0, 0, 0, a, a)
        box = occ.addRectangle(0, 0, 0, b, b)
        ring, _ = occ.cut([(2, outer)], [(2, inner)])
        quarter, _ = occ.intersect(ring, [(2, box)])
        occ.synchronize()
        s = quarter[0][1]
        gmsh.model.addPhysicalGroup(2, [s], 1, "ring")
        for c in gmsh.model.getBoundary([(2, s)], oriented=False):
            xc = gmsh.model.occ.getCenterOfMass(1, c[1])
            r = np.hypot(xc[0], xc[1])
            name = ("xsym" if abs(xc[0]) < 1e-9 else "ysym" if abs(xc[1]) < 1e-9
                    else "inner" if r < 0.5 * (a + b) else "outer")
            gmsh.model.addPhysicalGroup(1, [c[1]], -1, name)
        gmsh.option.setNumber("Mesh.CharacteristicLengthMax", size)
        gmsh.model.mesh.generate(2)
    md = from_gmsh_model(MPI.COMM_WORLD, 2)
    gmsh.finalize()
    return md


def test_lame_convergence():
    """Thick cylinder under internal pressure p (plane strain): u_r = A r + B / r."""
    a, b, pr = 1.0, 2.0, 1e6
    A = pr * a**2 * (1 + NU) * (1 - 2 * NU) / (E * (b**2 - a**2))
    B = pr * a**2 * b**2 * (1 + NU) / (E * (b**2 - a**2))
    errors, sizes = [], [0.2, 0.1, 0.05]
    for h in sizes:
        md = _annulus(h, a, b)
        case = resolve_case({
            "mesh": {"kind": "box", "length": [1.0, 1.0], "size": 1.0, "cell": "triangle"},
            "materials": {"m": ELASTIC},
            "dirichlet": [{"boundary": "xsym", "components": [0]},
                          {"boundary": "ysym", "components": [1]}],
            "tractions": [{"boundary": "inner", "pressure": pr}],
            "loading": {"reaction_boundary": "xsym"},
        })
        p = build_problem(case, md)
        newton = Newton(p.system, LinearSolver(MPI.COMM_WORLD), NewtonOptions(rtol=1e-12))
        assert newton.step(1.0).converged
        x = ufl.SpatialCoordinate(md.mesh)
        r = ufl.sqrt(x[0] ** 2 + x[1] ** 2)
        u_ex = (A * r + B / r) * x / r
        err = dolfinx.fem.form(ufl.inner(p.u - u_ex, p.u - u_ex) * ufl.dx(
            metadata={"quadrature_degree": 6}))
        ref = dolfinx.fem.form(ufl.inner(u_ex, u_ex) * ufl.dx(metadata={"quadrature_degree": 6}))
        e = np.sqrt(md.mesh.comm.allreduce(dolfinx.fem.assemble_scalar(err), op=MPI.SUM))
        n = np.sqrt(md.mesh.comm.allreduce(dolfinx.fem.assemble_scalar(ref), op=MPI.SUM))
        errors.append(e / n)
    rates = np.log(np.array(errors[:-1]) / errors[1:]) / np.log(2.0)
    assert errors[-1] < 2e-3
    assert rates.min() > 1.8, (errors, rates)
