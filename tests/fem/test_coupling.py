"""The coupling protocol: point springs (no extra field) and a block system with an extra field."""

from __future__ import annotations

import dolfinx
import numpy as np
import pytest
from mpi4py import MPI
from one_hex_case import A_BAR, L_BAR, E, F, one_hex_case

from qfwall.cases.run import build_driver
from qfwall.fem.coupling import Coupling, PointSprings

K = 5e8  # N/m per spring


def _case(extra: dict | None = None) -> dict:
    """One hexahedron, rollers on xmin/ymin/zmin, a traction F/A on xmax (force control)."""
    return one_hex_case([{"boundary": "xmax", "traction": [F / A_BAR, 0.0, 0.0]}], [0.0, 1.0],
                        extra=extra)


CORNERS = [[L_BAR, y, z] for y in (0.0, 0.04) for z in (0.0, 0.04)]


def _exact_u_end(n_springs: int) -> float:
    """Bar EA/L in parallel with the springs (homogeneous uniaxial stress: exact in 1 cell)."""
    return F / (E * A_BAR / L_BAR + n_springs * K)


def test_force_control_elastic_bar():
    d = build_driver(_case(), None)
    d.run()
    assert d.rows[-1]["u_end"] == pytest.approx(F * L_BAR / (E * A_BAR), rel=1e-10)
    assert d.rows[-1]["reaction"] == pytest.approx(-F, rel=1e-10)  # support holds the load
    # external work = stored elastic energy = 1/2 F u
    assert d.rows[-1]["w_ext_total"] == pytest.approx(0.5 * F * d.rows[-1]["u_end"], rel=1e-9)


def test_point_springs_from_case_section():
    items = [{"point": p, "stiffness": [K, 0.0, 0.0]} for p in CORNERS]
    d = build_driver(_case({"springs": {"items": items}}), None)
    d.run()
    u = d.rows[-1]["u_end"]
    assert u == pytest.approx(_exact_u_end(4), rel=1e-10)
    energy = sum(v for k, v in d.rows[-1].items() if k.endswith("_elastic"))
    assert energy == pytest.approx(4 * 0.5 * K * u**2, rel=1e-10)


class TieToField(Coupling):
    """Springs between u and an extra vector field w on the xmax facets (w = 0 by a bc).

    Exercises the block system: the u-w coupling entries lie outside the preallocated
    pattern, w has its own Dirichlet condition, and fields[1] must come back as zero.
    """

    name = "tie"

    def __init__(self, problem, k: float):
        self.k = k
        md = problem.mesh_data
        msh = md.mesh
        fdim = msh.topology.dim - 1
        self.sub = dolfinx.mesh.create_submesh(msh, fdim, md.boundary_facets("xmax"))[0]
        self.V = problem.V

    def spaces(self, V):
        self.W = dolfinx.fem.functionspace(self.sub, ("Lagrange", 1, (3,)))
        xw = self.W.tabulate_dof_coordinates()
        xu = V.tabulate_dof_coordinates()
        self.pairs = np.array([(int(np.argmin(np.sum((xu - p) ** 2, axis=1))), i)
                               for i, p in enumerate(xw)])
        return [self.W]

    def bcs(self, spaces):
        W = spaces[0]
        dofs = np.arange(W.dofmap.index_map.size_local + W.dofmap.index_map.num_ghosts)
        zero = dolfinx.fem.Function(W)
        return [dolfinx.fem.dirichletbc(zero, dofs.astype(np.int32))]

    def assemble(self, fields, layout, A, b):
        u, w = fields
        ku, kw = self.field_indices
        n_owned_u = layout.num_owned(ku) // 3
        for nu, nw in self.pairs:
            if nu >= n_owned_u:  # each tie once, by the owner of the u node
                continue
            ru, rw = np.array([3 * nu]), np.array([3 * nw])
            gap = u.x.array[ru] - w.x.array[rw]
            if b is not None:
                layout.add_vector(b, ku, ru, self.k * gap)
                layout.add_vector(b, kw, rw, -self.k * gap)
            if A is not None:
                for (ka, ra), (kb, rb), s in (((ku, ru), (ku, ru), 1), ((ku, ru), (kw, rw), -1),
                                              ((kw, rw), (ku, ru), -1), ((kw, rw), (kw, rw), 1)):
                    layout.add_matrix(A, ka, ra, kb, rb, np.array([[s * self.k]]))


def test_block_system_with_extra_field(monkeypatch):
    from qfwall.fem import coupling as cp

    monkeypatch.setitem(cp.COUPLINGS, "tie",
                        (_tie_schema(), lambda cfg, pb: [TieToField(pb, cfg["k"])]))
    d = build_driver(_case({"tie": {"k": K}}), None)
    assert d.p.system.block and len(d.p.system.fields) == 2
    d.run()
    assert d.rows[-1]["u_end"] == pytest.approx(_exact_u_end(4), rel=1e-10)
    assert np.abs(d.p.system.fields[1].x.array).max() == 0.0


def _tie_schema():
    from qfwall.cases.config import Key

    return {"k": Key(K, "spring constant (N/m)", float)}


def test_springs_validate_input():
    with pytest.raises(ValueError, match="stiffness"):
        PointSprings(points=[[0, 0, 0]], stiffness=[[-1.0, 0, 0]])
    assert MPI.COMM_WORLD.size >= 1


def test_prestress_applied_first_and_held():
    """A held (loaded = false) traction acts from step 0; the loaded one scales with lambda."""
    case = _case()
    case["tractions"].append({"boundary": "xmax", "traction": [-3 * F / A_BAR, 0.0, 0.0],
                              "pressure": 0.0, "loaded": False})
    d = build_driver(case, None)
    d.run()
    k = E * A_BAR / L_BAR
    for r in d.rows:
        assert r["u_end"] == pytest.approx((r["load_factor"] * F - 3 * F) / k, rel=1e-10)
    assert d.rows[0]["load_factor"] == 0.0 and d.rows[0]["u_end"] < 0
