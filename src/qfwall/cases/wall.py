"""RC-wall glue for ``qfwall run``: the ``wall`` mesh kind and the ``[wall]`` observer.

Importing this module registers

- ``[mesh] kind = "wall"`` (:func:`qfwall.fem.meshes.wall.build_wall`, keys
  :data:`qfwall.fem.meshes.wall.MESH_SCHEMA`): the structured hexahedral CEOS.fr wall with
  rebar edge tags (``md.edge_tags``, ``md.bars``, ``md.bar_diameters``) that ``[rebar]``
  uses when it lists no families;
- ``[wall]``: a :class:`~qfwall.fem.coupling.Coupling` that adds nothing to the system and
  writes, after every converged step, the ``curves.csv`` columns the energy bookkeeping needs
  (:class:`WallObserver`): the mean displacement of every loading surface along the force
  (``u_<boundary>``, area weighted = weighted by the nodal forces of a uniform traction, so
  ``F * u_<boundary>`` is the work of the load) and the mean vertical displacement of the
  anchor points (``u_anchors_y``; prestress work ``= n P (-delta u_anchors_y)``).
"""

from __future__ import annotations

from typing import Any

import dolfinx
import numpy as np
import ufl
from mpi4py import MPI

from qfwall.cases.config import CaseError, Key
from qfwall.fem.coupling import Coupling, nearest_node, register_coupling
from qfwall.fem.mesh import register_mesh_builder
from qfwall.fem.meshes.wall import MESH_SCHEMA, build_wall

register_mesh_builder("wall", MESH_SCHEMA, build_wall)

OBSERVER_SCHEMA = {
    "loading_boundaries": Key(["loading_left", "loading_right"], "boundaries whose mean "
                              "displacement along `component` is written as u_<name>", list),
    "component": Key(0, "displacement component of the loading surfaces (0 = x)", int,
                     choices=(0, 1, 2)),
    "anchors": Key("anchors", "named mesh point set whose mean u_y is written as "
                   "u_anchors_y; '' = none", str),
}


class WallObserver(Coupling):
    """No contribution to the system; committed mean displacements as output columns."""

    name = "wall"

    def __init__(self, problem: Any, cfg: dict):
        V, md = problem.V, problem.mesh_data
        self.u = problem.u
        self.comm = V.mesh.comm
        n_owned = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
        ds = ufl.Measure("ds", domain=V.mesh, subdomain_data=md.facet_tags)
        e = np.zeros(V.mesh.geometry.dim)
        e[cfg["component"]] = 1.0
        v = ufl.TestFunction(V)
        self.weights: dict[str, np.ndarray] = {}
        for name in cfg["loading_boundaries"]:
            tag = md.boundaries.get(name)
            if tag is None:
                raise CaseError(f"wall.loading_boundaries: {name!r} is not a mesh boundary; "
                                f"valid: {', '.join(sorted(md.boundaries))}")
            ec = dolfinx.fem.Constant(V.mesh, e)
            w = dolfinx.fem.assemble_vector(dolfinx.fem.form(ufl.inner(ec, v) * ds(tag)))
            w.scatter_reverse(dolfinx.la.InsertMode.add)
            area = self.comm.allreduce(float(w.array[:n_owned].sum()), op=MPI.SUM)
            self.weights[f"u_{name}"] = w.array[:n_owned] / area
        self.anchor_rows = np.zeros(0, dtype=np.int64)
        self.n_anchors = 0
        if cfg["anchors"]:
            pts = getattr(md, "points", {}).get(cfg["anchors"])
            if pts is None:
                raise CaseError(f"wall.anchors = {cfg['anchors']!r}: the mesh has no such "
                                "point set")
            bs = V.dofmap.index_map_bs
            rows = [bs * n + 1 for n in (nearest_node(V, p)[0] for p in pts) if n >= 0]
            self.anchor_rows = np.asarray(rows, dtype=np.int64)
            self.n_anchors = len(pts)
        self._values = self._evaluate()

    def _evaluate(self) -> dict[str, float]:
        u = self.u.x.array
        out = {k: float(w @ u[: w.size]) for k, w in self.weights.items()}
        if self.n_anchors:
            out["u_anchors_y"] = float(u[self.anchor_rows].sum())
        keys = sorted(out)
        vals = self.comm.allreduce(np.array([out[k] for k in keys]), op=MPI.SUM)
        out = dict(zip(keys, vals.tolist(), strict=True))
        if self.n_anchors:
            out["u_anchors_y"] /= self.n_anchors
        return out

    def assemble(self, fields, layout, A, b) -> None:
        return None

    def commit(self) -> None:
        self._values = self._evaluate()

    def energies(self) -> dict[str, float]:
        """(Displacement columns, m: see the module docstring.)"""
        return dict(self._values)


def _build_observer(cfg: dict, problem: Any) -> list[Coupling]:
    return [WallObserver(problem, cfg)]


register_coupling("wall", OBSERVER_SCHEMA, _build_observer)
