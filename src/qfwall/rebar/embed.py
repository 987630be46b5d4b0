"""Rebars embedded along mesh edges with perfect bond: the :class:`RebarCoupling`.

Implements :class:`qfwall.fem.coupling.Coupling`. The bars are edges of the concrete mesh
(a meshtag of dimension 1, one or more tag values per :class:`BarFamily`):

- translations of a bar node ARE the concrete displacement dofs at the edge's vertex
  (perfect bond, thesis ch. 5 §3.2 "L'interface entre l'acier et le béton est considérée
  parfaite"); the displacement space must be P1 (one node per vertex);
- rotations are one extra unknown field, a P1 vector field on the 1D submesh of all rebar
  edges (``dolfinx.mesh.create_submesh(msh, 1, edges)``), only when a family is a beam;
- rotations of submesh vertices touched by no beam element (truss-only nodes) are fixed by
  Dirichlet conditions (:meth:`RebarCoupling.bcs`);
- torsion is anchored: at a vertex where all incident beam elements are parallel (an end
  or an interior node of a straight bar, found over all ranks), the twist ``theta . t`` is
  held by a rotational spring ``k = sum over incident elements of G J / L``. A straight
  bar's twist is uncoupled from its axial, bending and shear response (small strains), so
  this only removes the twist mode of a bar that nothing else restrains; at a vertex where
  bars of different directions meet, the twist of one is the bending rotation of the other
  and nothing is added.

Each element is evaluated on the rank that owns its parent edge. Contributions enter the
Newton's matrix through ``A.setValuesLocalRCV`` (local indices of the :class:`BlockLayout`,
ADD_VALUES) and its residual through global indices (``BlockLayout.lgmap``); sign
convention of :mod:`qfwall.fem.coupling` (internal force added to ``b``, tangent to ``A``).
The u-theta blocks are outside the continuum's sparsity pattern: at its first assembly into
a matrix the coupling re-preallocates it in place to the union pattern
(:func:`qfwall.rebar.sparsity.extend_pattern`, values kept), instead of PETSc's per-row
mallocs under ``MAT_NEW_NONZERO_ALLOCATION_ERR`` false (46 s -> ~1 s for the wall).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import dolfinx
import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from qfwall.fem.coupling import BlockLayout, Coupling, nearest_node
from qfwall.fem.output import coordinate_keys, key_map

from .element import OUT_EPS_MAX, OUT_EPS_P, OUT_N
from .family import BarElements, BarFamily
from .sparsity import extend_pattern

#: committed per-element arrays of a BarElements that a checkpoint holds
STATE = ("eps", "eps_p", "p", "out")


def vertex_to_node(V: dolfinx.fem.FunctionSpace) -> np.ndarray:
    """Node (block dof) of each local vertex of a P1 space (-1 for vertices without one)."""
    msh = V.mesh
    tdim = msh.topology.dim
    msh.topology.create_connectivity(tdim, 0)
    c2v = msh.topology.connectivity(tdim, 0)
    nv = msh.topology.index_map(0).size_local + msh.topology.index_map(0).num_ghosts
    dofs = V.dofmap.list
    ncell = dofs.shape[0]
    nvc = c2v.offsets[1] - c2v.offsets[0]
    out = np.full(nv, -1, dtype=np.int32)
    out[c2v.array[: ncell * nvc].reshape(ncell, nvc)] = dofs[:, :nvc]
    return out


def canonical_order(verts: np.ndarray, un: np.ndarray,
                    xdof: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edges ``verts`` (n, 2) and their u nodes ``un`` with node ``a`` first in the
    lexicographic order of the coordinates (x, then y, then z): the same on every partition.
    dolfinx orders an edge's vertices by the rank's vertex numbering, which changes with the
    partition (and from run to run under MPI: the owners of shared vertices are not fixed);
    the fibre state is stored along a -> b, so a restart on another partition restored it
    reversed (Gauss points swapped, fibres mirrored: h = 0.10 m wall, 2 ranks, session 18)."""
    d = xdof[un[:, 1]] - xdof[un[:, 0]]
    first = np.argmax(d != 0.0, axis=1)  # first coordinate in which a and b differ
    flip = d[np.arange(d.shape[0]), first] < 0.0
    return np.where(flip[:, None], verts[:, ::-1], verts), np.where(flip[:, None], un[:, ::-1], un)


class RebarCoupling(Coupling):
    """Bar families embedded along edges of ``msh`` (see module docstring).

    ``families``: ``[(BarFamily, edges), ...]`` with ``edges`` local edge indices of ``msh``
    (owned and ghost; at least the owned rebar edges of every rank). See :meth:`from_tags`.
    """

    def __init__(self, msh: dolfinx.mesh.Mesh,
                 families: Sequence[tuple[BarFamily, np.ndarray]], name: str = "rebar"):
        if not families:
            raise ValueError("rebar: no bar family given")
        self.name = name
        self.msh = msh
        self.comm = msh.comm
        msh.topology.create_entities(1)
        msh.topology.create_connectivity(1, 0)
        self.n_owned_edges = msh.topology.index_map(1).size_local
        self.families: list[BarFamily] = []
        self._edges: list[np.ndarray] = []  # owned parent edges per family
        self._fixed_points: list[np.ndarray] = []
        all_edges = []
        for fam, edges in families:
            e = np.unique(np.asarray(edges, dtype=np.int32))
            n_glob = self.comm.allreduce(int(np.sum(e < self.n_owned_edges)), op=MPI.SUM)
            if n_glob == 0:
                raise ValueError(f"rebar family {fam.name!r}: no mesh edge selected")
            self.families.append(fam)
            self._edges.append(e[e < self.n_owned_edges])
            all_edges.append(e)
        self.has_rotations = any(f.has_rotations for f in self.families)
        edges = np.unique(np.concatenate(all_edges)).astype(np.int32)
        self.submesh, self.entity_map, self.vertex_map, _ = dolfinx.mesh.create_submesh(
            msh, 1, edges)
        tdim_s = self.submesh.topology.dim
        self.submesh.topology.create_connectivity(tdim_s, 0)
        self._sub_cell = np.full(msh.topology.index_map(1).size_local
                                 + msh.topology.index_map(1).num_ghosts, -1, dtype=np.int32)
        self._sub_cell[self.entity_map] = np.arange(self.entity_map.size, dtype=np.int32)
        self.bars: list[BarElements] = []
        self.W: dolfinx.fem.FunctionSpace | None = None
        self._index_cache: tuple | None = None
        #: re-preallocate the Newton matrix at the first assembly (sparsity.extend_pattern)
        self.extend_pattern = True
        #: steel matrix when the concrete uses the secant matrix (``tangent`` is set by the
        #: system before each assembly): "elastic" (initial stiffness: a yielding bar across
        #: an open crack keeps E, no near-mechanism), "secant" (incremental secant from the
        #: committed state) or "tangent" (elastoplastic)
        self.secant_steel = "elastic"
        #: ... in an attempt that follows a failed one of the same step (``Coupling.retry``);
        #: "" = secant_steel throughout
        self.secant_steel_retry = ""
        self._patterned = None
        self._anchor = (np.zeros(0, np.int32), np.zeros((0, 3)), np.zeros(0))
        self._w_anchor = self._w_anchor_t = 0.0  # elastic energy of the twist anchors (J)
        Q = dolfinx.fem.functionspace(self.submesh, ("DG", 0))
        self._out = {k: dolfinx.fem.Function(Q, name=f"{name}_{k}")
                     for k in ("N", "eps_p", "eps_max")}

    @classmethod
    def from_tags(cls, msh: dolfinx.mesh.Mesh, edge_tags: dolfinx.mesh.MeshTags,
                  families: Sequence[tuple[BarFamily, Sequence[int]]],
                  name: str = "rebar") -> RebarCoupling:
        """Families given by tag values of edge meshtags (dimension 1)."""
        if edge_tags.dim != 1:
            raise ValueError(f"rebar edge_tags: dimension {edge_tags.dim}, expected 1 (edges)")
        out = []
        for fam, tags in families:
            tags = [int(t) for t in np.atleast_1d(tags)]
            e = np.concatenate([edge_tags.find(t) for t in tags]).astype(np.int32)
            if msh.comm.allreduce(e.size, op=MPI.SUM) == 0:
                raise ValueError(f"rebar family {fam.name!r}: edge tags {tags} select no edge "
                                 f"(tag values present: {sorted(set(edge_tags.values))})")
            out.append((fam, e))
        return cls(msh, out, name)

    def fix_rotation_at(self, point: np.ndarray) -> None:
        """Fix the three rotations of the bar node at ``point`` (e.g. a clamped end)."""
        self._fixed_points.append(np.asarray(point, dtype=float))

    # --- Coupling protocol ---------------------------------------------------------------
    def spaces(self, V: dolfinx.fem.FunctionSpace) -> list[dolfinx.fem.FunctionSpace]:
        if V.mesh is not self.msh:
            raise ValueError("rebar: the displacement space is not on the mesh of the edge tags")
        degree = V.ufl_element().degree
        if degree != 1 or V.dofmap.index_map_bs != 3:
            raise ValueError(f"rebar: displacement space of degree {degree} and block size "
                             f"{V.dofmap.index_map_bs}; perfect bond at vertices needs P1 3D")
        self.V = V
        v2n = vertex_to_node(V)
        c2v = self.msh.topology.connectivity(1, 0)
        xdof = V.tabulate_dof_coordinates()
        if self.has_rotations:
            self.W = dolfinx.fem.functionspace(self.submesh, ("Lagrange", 1, (3,)))
            w2n = vertex_to_node(self.W)
            sub_v2p = self.vertex_map
            p2sub = np.full(v2n.size, -1, dtype=np.int32)
            p2sub[sub_v2p] = np.arange(sub_v2p.size, dtype=np.int32)
        self._unodes, self._rnodes = [], []
        for fam, e in zip(self.families, self._edges, strict=True):
            verts = c2v.array.reshape(-1, 2)[e]  # (n, 2) parent vertices a, b
            un = v2n[verts]
            if (un < 0).any():
                raise ValueError(f"rebar family {fam.name!r}: edge vertex without a u node")
            verts, un = canonical_order(verts, un, xdof)
            self.bars.append(BarElements(fam, xdof[un]))
            self._unodes.append(un)
            self._rnodes.append(w2n[p2sub[verts]] if fam.has_rotations else None)
        if self.has_rotations:
            self._setup_anchors()
        return [self.W] if self.has_rotations else []

    def bcs(self, spaces: list[dolfinx.fem.FunctionSpace]) -> list[dolfinx.fem.DirichletBC]:
        """Rotations fixed at submesh vertices touched by no beam element (truss nodes) and
        at the points of :meth:`fix_rotation_at`."""
        if not self.has_rotations:  # trusses only: no rotations (fixed_rotations moot)
            return []
        W = spaces[0]
        nodes = [np.flatnonzero(self._beam_count == 0)]
        for p in self._fixed_points:
            node, dist = nearest_node(W, p)
            if dist > 1e-8 * max(1.0, float(np.abs(p).max())):
                raise ValueError(f"rebar.fixed_rotations: point {p.tolist()} is {dist:.3g} m "
                                 "from the nearest bar node")
            if node >= 0:
                nodes.append(np.array([node]))
        nodes = np.unique(np.concatenate(nodes)).astype(np.int32)
        return [dolfinx.fem.dirichletbc(np.zeros(3, dtype=PETSc.ScalarType), nodes, W)]

    def assemble(self, fields: list[dolfinx.fem.Function], layout: BlockLayout,
                 A: PETSc.Mat | None, b: PETSc.Vec | None) -> None:
        u = fields[0].x.array
        th = fields[1].x.array if self.has_rotations else None
        rows = self._matrix_rows(layout)
        if A is not None and self.has_rotations and self.extend_pattern \
                and self._patterned != A.handle:
            # u-theta entries are outside the forms' pattern: add them once (sparsity.py)
            extend_pattern(A, self.matrix_blocks(layout))
            self._patterned = A.handle
        for k, bars in enumerate(self.bars):
            if bars.n == 0:
                continue
            q = self._gather(k, u, th)
            secant = getattr(self, "tangent", "") == "secant"
            F, K = bars.evaluate(q, want_K=A is not None, steel_K=self._steel_K(secant))
            r = rows[k]
            if A is not None:
                A.setValuesLocalRCV(r, r, K.astype(PETSc.ScalarType),
                                    addv=PETSc.InsertMode.ADD_VALUES)
            if b is not None:
                g = layout.lgmap.apply(r.ravel()).astype(PETSc.IntType)
                b.setValues(g, F.ravel().astype(PETSc.ScalarType),
                            addv=PETSc.InsertMode.ADD_VALUES)
        nodes, t, kt = self._anchor
        if self.has_rotations and nodes.size:
            kth = layout.bs(self.field_indices[1])
            idx = kth * nodes[:, None] + np.arange(3, dtype=np.int32)  # (n, 3)
            r = layout.local_index(self.field_indices[1], idx.ravel()).reshape(-1, 3)
            tw = np.einsum("ij,ij->i", th[idx], t)
            self._w_anchor_t = 0.5 * float(np.sum(kt * tw * tw))
            if A is not None:
                K = kt[:, None, None] * t[:, :, None] * t[:, None, :]
                A.setValuesLocalRCV(r, r, K, addv=PETSc.InsertMode.ADD_VALUES)
            if b is not None:
                g = layout.lgmap.apply(r.ravel()).astype(PETSc.IntType)
                b.setValues(g, ((kt * tw)[:, None] * t).ravel(),
                            addv=PETSc.InsertMode.ADD_VALUES)

    def matrix_blocks(self, layout: BlockLayout) -> list[np.ndarray]:
        """Dense element blocks (matrix local indices, (n, ndofs) per family and the twist
        anchors (n, 3)) for :func:`qfwall.rebar.sparsity.preallocate_with`."""
        out = list(self._matrix_rows(layout))
        nodes = self._anchor[0]
        if self.has_rotations and nodes.size:
            idx = 3 * nodes[:, None] + np.arange(3, dtype=np.int32)
            out.append(layout.local_index(self.field_indices[1], idx.ravel()).reshape(-1, 3))
        return out

    def _steel_K(self, secant: bool) -> str:
        """Fibre modulus of the steel matrix (``BarElements.evaluate``): the elastoplastic
        tangent with the consistent concrete matrix; with the secant one ``secant_steel``,
        or ``secant_steel_retry`` once an attempt of the step has failed."""
        if not secant:
            return "tangent"
        return self.secant_steel_retry if self.retry and self.secant_steel_retry \
            else self.secant_steel

    def commit(self) -> None:
        for bars in self.bars:
            bars.commit()
        self._w_anchor = self._w_anchor_t
        self._update_outputs()

    def revert(self) -> None:
        for bars in self.bars:
            bars.revert()
        self._w_anchor_t = self._w_anchor

    def energies(self) -> dict[str, float]:
        """Committed steel energies (J, summed over ranks): elastic (fibres, shear, torsion
        and the twist anchors' springs), plastic work and its split into dissipation
        ``fy p`` and stored hardening ``H p^2/2`` (steel.py)."""
        keys = ("steel_elastic", "steel_dissipation", "steel_hardening", "steel_plastic_work")
        tot = np.zeros(len(keys))
        tot[0] = self._w_anchor
        for bars in self.bars:
            en = bars.energies()
            tot += [en[k] for k in keys]
        vals = self.comm.allreduce(tot, op=MPI.SUM)
        return {f"w_{k}": float(v) for k, v in zip(keys, vals, strict=True)}

    def output_fields(self) -> dict[str, dolfinx.fem.Function]:
        """DG0 on the rebar submesh: axial force N (N), mean axial plastic strain, largest
        |fibre strain| (compare with eps_u); committed values."""
        return dict(self._out)

    def checkpoint(self) -> dict[str, np.ndarray]:
        data = {}
        for k, bars in enumerate(self.bars):
            for attr in STATE:
                data[f"{k}_{attr}"] = getattr(bars, attr)
        data["w_anchor"] = np.array([self._w_anchor])
        for k, bars in enumerate(self.bars):  # partition-independent keys of the elements
            data[f"{k}_key"] = coordinate_keys(bars.X.mean(axis=1))
            data[f"{k}_key_a"] = coordinate_keys(bars.X[:, 0])  # orientation (node a)
        return {key: v.copy() for key, v in data.items()}

    def _check_orientation(self, k: int, saved_a: np.ndarray | None) -> None:
        """The saved elements' node ``a`` must be this run's: the fibre state is stored per
        Gauss point along a -> b and per fibre of the section in the a -> b frame."""
        if saved_a is None:
            raise ValueError("restart: rebar checkpoint without the elements' orientation "
                             "(written before session 18, when a bar element's node order "
                             "followed the partition's vertex numbering and a restart on "
                             "another partition mixed up the fibre states): run again from "
                             "the start")
        bad = np.flatnonzero((saved_a != coordinate_keys(self.bars[k].X[:, 0])).any(axis=1))
        if bad.size:
            raise ValueError(f"restart: {bad.size} element(s) of bar family {k} are reversed "
                             "against the checkpoint")

    def restore_from_ranks(self, data: list[Mapping[str, np.ndarray]]) -> None:
        """Restore from the checkpoints of all ranks of another partition: each element by
        the key of its midpoint; the twist anchors' energy (a per-rank share of a sum over
        ranks) all on rank 0."""
        mine = {}
        for k, bars in enumerate(self.bars):
            if any(f"{k}_key" not in d for d in data):
                raise ValueError("restart: rebar checkpoint without element keys (before "
                                 "session 10); restart on the same ranks")
            idx = key_map(np.concatenate([d[f"{k}_key"] for d in data]),
                          coordinate_keys(bars.X.mean(axis=1)), f"elements of bar family {k}")
            for attr in STATE:
                if all(f"{k}_{attr}" in d for d in data):
                    mine[f"{k}_{attr}"] = np.concatenate([d[f"{k}_{attr}"] for d in data])[idx]
            if all(f"{k}_key_a" in d for d in data):
                mine[f"{k}_key_a"] = np.concatenate([d[f"{k}_key_a"] for d in data])[idx]
        total = sum(float(np.asarray(d["w_anchor"])[0]) for d in data)
        mine["w_anchor"] = np.array([total if self.comm.rank == 0 else 0.0])
        self.restore(mine)  # this rank's checkpoint as if it had written it

    def restore(self, data: Mapping[str, np.ndarray]) -> None:
        for k, bars in enumerate(self.bars):
            if f"{k}_eps" not in data:
                raise ValueError("restart: rebar checkpoint without the committed fibre "
                                 "strains (written before session 20, for the secant steel "
                                 "matrix): run again from the start")
            for attr in STATE:
                v = np.asarray(data[f"{k}_{attr}"])
                if v.shape != getattr(bars, attr).shape:
                    raise ValueError(f"rebar restore: {k}_{attr} has shape {v.shape}, expected "
                                     f"{getattr(bars, attr).shape} (same mesh and ranks)")
        for k, bars in enumerate(self.bars):
            self._check_orientation(k, data.get(f"{k}_key_a"))
            for attr in STATE:
                getattr(bars, attr)[...] = np.asarray(data[f"{k}_{attr}"])
            bars.revert()
        self._w_anchor = self._w_anchor_t = float(np.asarray(data["w_anchor"])[0])
        self._update_outputs()

    # --- helpers -------------------------------------------------------------------------
    def _gather(self, k: int, u: np.ndarray, th: np.ndarray | None) -> np.ndarray:
        un = self._unodes[k]
        c = np.arange(3)
        qu = u[(3 * un[:, :, None] + c).reshape(-1, 6)]
        if self._rnodes[k] is None:
            return qu
        rn = self._rnodes[k]
        return np.hstack([qu, th[(3 * rn[:, :, None] + c).reshape(-1, 6)]])

    def _matrix_rows(self, layout: BlockLayout) -> list[np.ndarray]:
        """Matrix local indices (n, ndofs) of each family's element dofs (cached)."""
        if self._index_cache is not None and self._index_cache[0] is layout:
            return self._index_cache[1]
        rows = []
        c = np.arange(3, dtype=np.int32)
        ku = self.field_indices[0]
        for k in range(len(self.bars)):
            ru = layout.local_index(ku, (3 * self._unodes[k][:, :, None] + c).ravel())
            r = ru.reshape(-1, 6)
            if self._rnodes[k] is not None:
                kr = self.field_indices[1]
                rr = layout.local_index(kr, (3 * self._rnodes[k][:, :, None] + c).ravel())
                r = np.hstack([r, rr.reshape(-1, 6)])
            rows.append(np.ascontiguousarray(r, dtype=PETSc.IntType))
        self._index_cache = (layout, rows)
        return rows

    def _setup_anchors(self) -> None:
        """Per rotation node, over all ranks: number of incident beam elements, sum of
        ``t t^T`` and of ``G J / L``; anchor the twist of nodes whose elements are parallel."""
        imap = self.W.dofmap.index_map
        acc = dolfinx.la.vector(imap, 11)
        a = acc.array.reshape(-1, 11)
        for bars, rn in zip(self.bars, self._rnodes, strict=True):
            if rn is None or bars.n == 0:
                continue
            d = bars.X[:, 1] - bars.X[:, 0]
            t = d / bars.L[:, None]
            tt = (t[:, :, None] * t[:, None, :]).reshape(-1, 9)
            for end in (0, 1):
                np.add.at(a[:, 0], rn[:, end], 1.0)
                np.add.at(a[:, 1:10], rn[:, end], tt)
                np.add.at(a[:, 10], rn[:, end], bars.GJ / bars.L)
        acc.scatter_reverse(dolfinx.la.InsertMode.add)
        acc.scatter_forward()
        a = acc.array.reshape(-1, 11)
        self._beam_count = a[:, 0].copy()
        n_owned = imap.size_local
        own = np.flatnonzero(a[:n_owned, 0] > 0)
        T = a[own, 1:10].reshape(-1, 3, 3) / a[own, 0][:, None, None]
        lam, vec = np.linalg.eigh(T)
        straight = lam[:, 2] > 1.0 - 1e-10  # all incident elements parallel
        self._anchor = (own[straight].astype(np.int32), vec[straight, :, 2].copy(),
                        a[own[straight], 10].copy())

    def _update_outputs(self) -> None:
        """Write the committed N, eps_p, eps_max of owned elements to the DG0 functions."""
        Q = self._out["N"].function_space
        for f in self._out.values():
            f.x.array[:] = 0.0
        for bars, e in zip(self.bars, self._edges, strict=True):
            cells = self._sub_cell[e]
            dofs = Q.dofmap.list[cells, 0]
            np.add.at(self._out["N"].x.array, dofs, bars.out[:, OUT_N])
            self._out["eps_p"].x.array[dofs] = bars.out[:, OUT_EPS_P]
            self._out["eps_max"].x.array[dofs] = bars.out[:, OUT_EPS_MAX]
        for f in self._out.values():
            f.x.scatter_forward()
