"""One element under homogeneous strain reproduces the point driver (all formulations)."""

from __future__ import annotations

import numpy as np
import pytest
from mpi4py import MPI

from qfwall.cases.run import resolve_case
from qfwall.fem.linsolve import LinearSolver
from qfwall.fem.mesh import MESH_BUILDERS
from qfwall.fem.newton import Newton, NewtonOptions
from qfwall.fem.problem import build_problem
from qfwall.material import MaterialParams, segments, strain_history
from qfwall.material import layout as L
from qfwall.material.tensors import to_mandel

LAW = dict(E=30e9, nu=0.2, eps0=1e-4, B0=4e-3, k0=4.5, alpha0=6.5, mu0=0.3, closure=True,
           friction=True)


def _cyclic_path() -> np.ndarray:
    """Tension / compression cycles with shear (multiaxial, so friction can slide)."""
    base = np.array([[1.0, 0.3, 0.0], [0.3, -0.2, 0.1], [0.0, 0.1, -0.2]])
    amp = np.array([0.0, 1.5e-4, -2e-4, 2e-4, -2e-4, 2.5e-4])
    return segments(amp[:, None, None] * base, 6)


def one_element(cell: str, formulation: str, degree: int = 1):
    case = resolve_case({
        "mesh": {"kind": "box", "length": [1.0, 1.0, 1.0], "size": 1.0, "cell": cell},
        "fe": {"degree": degree},
        "materials": {"m": {**LAW, "formulation": formulation}},
        "loading": {"reaction_boundary": "xmax"},
    })
    md = MESH_BUILDERS["box"][1](case["mesh"], MPI.COMM_WORLD)
    problem = build_problem(case, md)
    s = problem.system
    x = problem.V.tabulate_dof_coordinates()
    dofs = np.arange(x.shape[0] * 3, dtype=np.int32)
    s.add_dirichlet(0, dofs, np.zeros(dofs.size), np.zeros(dofs.size))
    newton = Newton(s, LinearSolver(MPI.COMM_WORLD), NewtonOptions())
    return problem, s, x, newton


@pytest.mark.parametrize("formulation", ["mazars", "dissipation", "consolidation"])
@pytest.mark.parametrize("cell,degree", [("hexahedron", 1), ("tetrahedron", 2)])
def test_one_element_matches_strain_history(formulation, cell, degree):
    path = _cyclic_path()
    ref = strain_history(MaterialParams.from_mapping({**LAW, "formulation": formulation}), path)
    problem, s, x, newton = one_element(cell, formulation, degree)
    q = problem.state
    smax = np.abs(ref["stress"]).max()
    for k, eps in enumerate(path):
        s.dirichlet[0].fixed[:] = (x @ eps.T).ravel()
        res = newton.step(0.0)
        assert res.converged, res.reason
        q.commit()
        sig = q.state[:, L.SIG]
        np.testing.assert_allclose(sig, np.tile(to_mandel(ref["stress"][k]), (q.n, 1)),
                                   rtol=0, atol=1e-10 * smax)
        np.testing.assert_allclose(q.state[:, L.D], ref["D"][k], rtol=0, atol=1e-12)
        np.testing.assert_allclose(q.state[:, L.W_MU], ref["w_mu"][k], rtol=1e-9, atol=1e-12)
        # the residual on the face x = 1 sums to the resultant sig . n of that face (area 1)
        R = newton.last_residual
        face = np.flatnonzero(np.isclose(x[:, 0], 1.0))
        for c in range(3):
            assert R[3 * face + c].sum() == pytest.approx(ref["stress"][k][c, 0], abs=1e-9 * smax)
    assert ref["w_mu"][-1] > 0 and ref["D"][-1] > 0.5  # the path exercises damage and friction
