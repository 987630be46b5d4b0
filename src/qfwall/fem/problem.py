"""Problem setup from a resolved case: mesh, materials per region, random fields, loads.

Materials (continuum spec §1): each ``[materials.NAME]`` applies to the listed mesh regions
(``regions = []``: every cell no other material claims). ``B0`` is given, or computed per cell
from ``G_F`` and the element size ``h`` (crack band, eq. 4.63-4.64, ``h = (cell volume)^(1/d)``
unless the material sets ``h``). ``eps0`` (normal, truncated) and ``B0`` (log-normal or
Weibull factor) may be random per cell, keyed by ``(random.seed, material index, global input
cell index)`` so the fields do not depend on the number of ranks (table 5.3).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import dolfinx
import numpy as np
import ufl

from qfwall.cases.config import CaseError
from qfwall.fem import fields as rnd
from qfwall.fem.coupling import Coupling, nearest_node
from qfwall.fem.mesh import MeshData, cell_sizes
from qfwall.fem.state import QuadratureState, quadrature_degree
from qfwall.fem.system import System, weighted_sum
from qfwall.material import layout as L
from qfwall.material.params import MaterialParams
from qfwall.material.regularisation import B0_from_GF

LAW_KEYS = ("E", "nu", "eps0", "k0", "formulation", "alpha0", "mu0", "closure", "friction",
            "D_max", "closure_floor", "open_crack_cap")


@dataclass
class Monitor:
    """A quantity written to ``curves.csv`` each step: ``sum(weights * unknowns[rows])`` of
    the displacement (``kind = point | relative``) or of the residual (``kind = reaction``)."""

    name: str
    kind: str
    rows: np.ndarray  # system-local owned rows (field 0)
    weights: np.ndarray

    def value(self, comm, arr: np.ndarray) -> float:
        """The monitored quantity of ``arr`` (the displacement or the residual array)."""
        return weighted_sum(comm, self.rows, self.weights, arr)


@dataclass
class Problem:
    mesh_data: MeshData
    V: dolfinx.fem.FunctionSpace
    u: dolfinx.fem.Function
    state: QuadratureState
    system: System
    cell_fields: dict[str, np.ndarray] = field(default_factory=dict)  # per local cell
    monitors: dict[str, Monitor] = field(default_factory=dict)
    reaction: Monitor | None = None

    @property
    def mesh(self) -> dolfinx.mesh.Mesh:
        return self.mesh_data.mesh


def _material_of_cells(md: MeshData, materials: dict) -> np.ndarray:
    """Index (into ``materials``) of the material of every local cell; error if none/two."""
    tdim = md.mesh.topology.dim
    n = md.mesh.topology.index_map(tdim).size_local + md.mesh.topology.index_map(tdim).num_ghosts
    tag_of_cell = np.full(n, -1, dtype=np.int64)
    tag_of_cell[md.cell_tags.indices] = md.cell_tags.values
    mat = np.full(n, -1, dtype=np.int64)
    default = None
    for i, (name, m) in enumerate(materials.items()):
        if not m["regions"]:
            if default is not None:
                raise CaseError(f"materials.{name}.regions = []: material "
                                f"{list(materials)[default]!r} already takes the remaining cells")
            default = i
            continue
        for r in m["regions"]:
            if r not in md.regions:
                raise CaseError(f"materials.{name}.regions: region {r!r} is not in the mesh; "
                                f"valid regions: {', '.join(sorted(md.regions))}")
            sel = tag_of_cell == md.regions[r]
            taken = sel & (mat >= 0)
            if taken.any():
                other = list(materials)[int(mat[taken][0])]
                raise CaseError(f"materials.{name}.regions: region {r!r} is also claimed by "
                                f"material {other!r}")
            mat[sel] = i
    if default is not None:
        mat[mat < 0] = default
    if (mat < 0).any() and md.mesh.comm.allreduce(int((mat < 0).sum())) > 0:
        raise CaseError("some cells have no material: give one material regions = [] or list "
                        f"every region ({', '.join(sorted(md.regions))})")
    return mat


def build_materials(md: MeshData, materials: dict, seed: int, nq: int):
    """Per-point props, elastic mask, and per-cell fields ``h``, ``eps0``, ``B0``, ``material``."""
    if not materials:
        raise CaseError("no [materials.NAME] table: at least one material is required")
    msh = md.mesh
    mat = _material_of_cells(md, materials)
    ncell = mat.size
    h_auto = cell_sizes(msh)
    gidx = msh.topology.original_cell_index[:ncell].astype(np.int64)
    props = np.zeros((ncell, L.NPROPS))
    elastic = np.zeros(ncell, dtype=bool)
    h = np.zeros(ncell)
    for i, (name, m) in enumerate(materials.items()):
        sel = np.flatnonzero(mat == i)
        h_m = np.full(sel.size, m["h"]) if m["h"] > 0 else h_auto[sel]
        h[sel] = h_m
        law = {k: m[k] for k in LAW_KEYS}
        try:
            if m["B0"] > 0:
                params = MaterialParams.from_mapping({**law, "B0": m["B0"]})
            elif m["G_F"] > 0 or m["elastic"]:
                # validated with a representative size; per-cell B0 below
                h_rep = float(h_m.min()) if h_m.size else 1e-3
                gf = m["G_F"] if m["G_F"] > 0 else 1e30
                params = MaterialParams.from_mapping({**law, "G_F": gf, "h": h_rep})
            else:
                raise CaseError(f"materials.{name}: give B0 > 0 or G_F > 0")
        except ValueError as exc:
            raise CaseError(f"materials.{name}: {exc}") from exc
        eps0 = rnd.draw(m["eps0_law"], params.eps0, m["eps0_cv"], seed, 2 * i, gidx[sel])
        if m["B0"] > 0 or m["elastic"]:
            B0 = np.full(sel.size, params.B0)
        else:
            try:
                B0 = B0_from_GF(m["G_F"], h_m, params.E, eps0)
            except ValueError as exc:
                raise CaseError(f"materials.{name} (G_F = {m['G_F']}): {exc}") from exc
        if m["B0_law"] != "none":
            B0 = B0 * rnd.draw(m["B0_law"], 1.0, m["B0_cv"], seed, 2 * i + 1, gidx[sel])
        props[sel] = params.props(sel.size, eps0=eps0, B0=B0)
        elastic[sel] = m["elastic"]
    cell_fields = {"h": h, "eps0": props[:, L.P_EPS0].copy(), "B0": props[:, L.P_B0].copy(),
                   "material": mat.astype(float)}
    return np.repeat(props, nq, axis=0), np.repeat(elastic, nq), cell_fields


def _point_rows(V, point, component: int) -> tuple[np.ndarray, np.ndarray]:
    node, _ = nearest_node(V, np.asarray(point, float))
    bs = V.dofmap.index_map_bs
    if component < 0 or component >= bs:
        raise CaseError(f"component = {component}: valid components are 0..{bs - 1}")
    if node < 0:
        return np.zeros(0, np.int64), np.zeros(0)
    return np.array([bs * node + component]), np.array([1.0])


def boundary_dofs(V, md: MeshData, boundary: str, component: int) -> np.ndarray:
    """Local unrolled dofs (owned and ghost) of ``component`` on a named boundary."""
    bs = V.dofmap.index_map_bs
    if component < 0 or component >= bs:
        raise CaseError(f"boundary {boundary!r}: component {component} not in 0..{bs - 1}")
    facets = md.boundary_facets(boundary)
    fdim = md.mesh.topology.dim - 1
    return dolfinx.fem.locate_dofs_topological(V.sub(component), fdim, facets)


def make_monitor(V, md: MeshData, cfg: dict) -> Monitor:
    n_owned = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
    kind, c = cfg["kind"], cfg["component"]
    if kind == "point":
        rows, w = _point_rows(V, cfg["point"], c)
    elif kind == "relative":
        r1, w1 = _point_rows(V, cfg["point"], c)
        r2, w2 = _point_rows(V, cfg["point2"], c)
        rows, w = np.concatenate([r1, r2]), np.concatenate([w1, -w2])
    elif kind == "reaction":
        d = boundary_dofs(V, md, cfg["boundary"], c)
        rows = d[d < n_owned]
        w = np.ones(rows.size)
    else:
        raise CaseError(f"monitors.kind = {kind!r}: valid kinds are point, relative, reaction")
    return Monitor(cfg["name"], kind, rows.astype(np.int64), w * cfg.get("scale", 1.0))


def build_problem(case: dict, md: MeshData, couplings_builder=None) -> Problem:
    """Everything but the loading history: spaces, state, system, loads, monitors."""
    msh = md.mesh
    gdim = msh.geometry.dim
    deg = case["fe"]["degree"]
    V = dolfinx.fem.functionspace(msh, ("Lagrange", deg, (gdim,)))
    u = dolfinx.fem.Function(V, name="u")
    qdeg = case["fe"]["quadrature_degree"] or quadrature_degree(msh.topology.cell_type, deg)
    # number of points per cell, from a throw-away quadrature space
    import basix.ufl
    nq = dolfinx.fem.functionspace(msh, basix.ufl.quadrature_element(
        msh.basix_cell(), value_shape=(), degree=qdeg)).element.interpolation_points().shape[0]
    err = None
    try:
        props, elastic, cell_fields = build_materials(md, case["materials"],
                                                      case["random"]["seed"], nq)
    except CaseError as exc:  # e.g. one rank's element too large for G_F: fail on every rank
        err = str(exc)
    errors = [e for e in msh.comm.allgather(err) if e]
    if errors:
        raise CaseError(errors[0])
    state = QuadratureState(u, qdeg, props, elastic)
    problem_stub = Problem(md, V, u, state, None, cell_fields)  # couplings may read the mesh
    couplings: list[Coupling] = couplings_builder(problem_stub) if couplings_builder else []
    system = System(u, state, couplings)
    problem_stub.system = system
    _add_loads(problem_stub, case)
    for m in case["monitors"]:
        if m["name"] in problem_stub.monitors or m["name"] in ("reaction", "load_factor", "step"):
            raise CaseError(f"monitors.name = {m['name']!r}: duplicate or reserved name")
        problem_stub.monitors[m["name"]] = make_monitor(V, md, m)
    return problem_stub


def _add_loads(p: Problem, case: dict) -> None:
    V, md, s = p.V, p.mesh_data, p.system
    gdim = p.mesh.geometry.dim
    n_owned = V.dofmap.index_map.size_local * V.dofmap.index_map_bs
    loaded_rows, loaded_w = [], []
    for i, bc in enumerate(case["dirichlet"]):
        comps = bc["components"]
        if not comps:
            raise CaseError(f"dirichlet[{i}].components = []: list at least one component")
        for c in comps:
            dofs = boundary_dofs(V, md, bc["boundary"], c)
            val = np.full(dofs.size, bc["value"])
            zero = np.zeros(dofs.size)
            s.add_dirichlet(0, dofs, val if bc["loaded"] else zero, zero if bc["loaded"] else val)
            if bc["loaded"] and bc["value"] != 0.0:
                own = dofs[dofs < n_owned]
                loaded_rows.append(own)
                loaded_w.append(np.full(own.size, np.sign(bc["value"])))
    v = ufl.TestFunction(V)
    ds = ufl.Measure("ds", domain=p.mesh, subdomain_data=md.facet_tags)
    for i, t in enumerate(case["tractions"]):
        vec = np.asarray(t["traction"] or [0.0] * gdim, dtype=float)
        if vec.size != gdim:
            raise CaseError(f"tractions[{i}].traction = {t['traction']!r}: expected {gdim} numbers")
        md.boundary_facets(t["boundary"])  # validates the name
        tc = dolfinx.fem.Constant(p.mesh, vec)
        pc = dolfinx.fem.Constant(p.mesh, float(t["pressure"]))
        n = ufl.FacetNormal(p.mesh)
        f = dolfinx.fem.assemble_vector(dolfinx.fem.form(
            ufl.inner(tc - pc * n, v) * ds(md.boundaries[t["boundary"]])))
        f.scatter_reverse(dolfinx.la.InsertMode.add)
        s.add_force(f.array[:n_owned], t["loaded"], t.get("sign", "both"))
    for i, pf in enumerate(case["point_forces"]):
        vec = np.asarray(pf["force"], dtype=float)
        if vec.size != gdim:
            raise CaseError(f"point_forces[{i}].force = {pf['force']!r}: expected {gdim} numbers")
        node, _ = nearest_node(V, np.asarray(pf["point"], float))
        f = np.zeros(n_owned)
        if node >= 0:
            f[gdim * node: gdim * node + gdim] = vec
        s.add_force(f, pf["loaded"])
    lc = case["loading"]
    if lc["reaction_boundary"]:
        p.reaction = make_monitor(V, md, {"name": "reaction", "kind": "reaction",
                                          "boundary": lc["reaction_boundary"],
                                          "component": lc["reaction_component"]})
    elif loaded_rows:
        p.reaction = Monitor("reaction", "reaction", np.concatenate(loaded_rows),
                             np.concatenate(loaded_w))
    else:
        raise CaseError("loading.reaction_boundary = '': name the boundary whose reaction is "
                        "reported (no loaded Dirichlet condition defines it)")
