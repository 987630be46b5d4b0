"""The coupling protocol: extra unknowns and element contributions added to the FE system.

:mod:`qfwall.fem` owns the Newton loop (:mod:`qfwall.fem.newton`); other rooms (rebar beams,
springs, ties) plug into it through :class:`Coupling`. A case section (e.g. ``[rebar]``)
builds couplings through :data:`COUPLINGS` (see :func:`register_coupling`).

Unknowns and numbering
----------------------
The unknowns are ``[u, *extra]``: ``u`` the displacement (field 0, the continuum's space
``V``) followed by the extra fields of every coupling in order (``Coupling.spaces``). Without
extra fields the system is the plain matrix of ``u``; with extra fields it is a *block*
matrix made by ``dolfinx.fem.petsc.create_matrix_block``. In both cases a
:class:`BlockLayout` maps "local dof ``i`` of field ``k``" to the matrix' local index (for
``A.setValuesLocal``) and to the global index (for ``b.setValues``):

- local dof ``i`` of field ``k`` is the *unrolled* index ``bs_k * node + component`` of the
  field's dofmap on this rank (owned and ghost nodes: ``0 <= i < (size_local+num_ghosts)*bs``);
  e.g. for a P1 displacement the translation ``c`` of the node of vertex dof ``n`` is
  ``3*n + c`` (``2*n + c`` in 2D);
- its matrix local index is ``layout.offset(k) + i`` (the block matrix' local numbering puts
  the owned+ghost dofs of field 0 first, then field 1, ...);
- its global index is ``layout.global_index(k, i)`` (the matrix' local-to-global map); the
  block *vector* has a different local layout (all owned dofs first, then ghosts), so add to
  ``b`` with global indices only: :meth:`BlockLayout.add_vector` does it.

Sign convention
---------------
The Newton assembles the residual ``R(u) = f_int(u) - f_ext`` into ``b`` and its Jacobian
``dR/du`` into ``A`` (non-symmetric in general), then solves ``A du = -R``. A coupling ADDS
its internal force ``f_int^c(trial)`` (the derivative of its stored/dissipated energy with
respect to the unknowns, "force the structure exerts on the coupling") into ``b`` and its
consistent tangent ``d f_int^c / d[u, extra]`` into ``A``. External forces of a coupling (if
any) are added with a minus sign. Dirichlet conditions are applied by the Newton AFTER every
contribution (rows and columns of constrained dofs are replaced), so a coupling may add
entries on constrained dofs freely.

Sparsity
--------
The fem matrix is preallocated from the continuum forms (and, for extra fields, from a
zero-valued mass form on each extra field's own mesh, so the diagonal blocks exist). Entries
outside that pattern (typically the u-extra blocks, e.g. u-theta of a beam) are allowed:
the Newton sets ``MAT_NEW_NONZERO_ALLOCATION_ERR`` to false on its matrix, the first assembly
allocates them and PETSc keeps the pattern for all later assemblies (``zeroEntries`` keeps
it). Only the first assembly pays the mallocs.

Life cycle (per Newton iteration and per load step)
---------------------------------------------------
``assemble(fields, layout, A, b)`` evaluates the *trial* state from the current iterate
(``fields[0] = u``, then this coupling's extra fields), never the committed state; ``A`` or
``b`` may be ``None`` (residual-only or matrix-only calls; line search calls with ``A=None``).
When a step converges the Newton calls ``commit()``; when it fails (and is cut) ``revert()``.
``energies()`` returns cumulative energies in J summed over ranks (committed values; one
key per mechanism, e.g. ``"w_steel_plastic"``); they become ``curves.csv`` columns.
``output_fields()`` returns functions written to ParaView after every converged step (one XDMF
file per mesh). ``checkpoint()``/``restore()`` save and load the committed state (numpy
arrays of this rank; restart uses the same number of ranks).
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import dolfinx
import numpy as np
from mpi4py import MPI
from petsc4py import PETSc


class BlockLayout:
    """Index maps of the unknowns ``[u, *extra]`` in the (block) matrix and vector.

    Built by the Newton once the matrix exists: ``BlockLayout(spaces, A)``.
    """

    def __init__(self, spaces: list[dolfinx.fem.FunctionSpace], A: PETSc.Mat):
        self.spaces = list(spaces)
        self.lgmap = A.getLGMap()[0]
        self._bs = [V.dofmap.index_map_bs for V in self.spaces]
        self._n_local = [
            (V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts) * bs
            for V, bs in zip(self.spaces, self._bs, strict=True)
        ]
        self._n_owned = [
            V.dofmap.index_map.size_local * bs for V, bs in zip(self.spaces, self._bs, strict=True)
        ]
        self._offsets = np.concatenate([[0], np.cumsum(self._n_local)]).astype(np.int32)

    @property
    def num_fields(self) -> int:
        return len(self.spaces)

    def bs(self, k: int) -> int:
        """Block size (components per node) of field ``k``."""
        return self._bs[k]

    def offset(self, k: int) -> int:
        """Matrix local index of local dof 0 of field ``k``."""
        return int(self._offsets[k])

    def num_local(self, k: int) -> int:
        """Owned + ghost dofs (unrolled) of field ``k`` on this rank."""
        return self._n_local[k]

    def num_owned(self, k: int) -> int:
        """Owned dofs (unrolled) of field ``k`` on this rank."""
        return self._n_owned[k]

    def local_index(self, k: int, dofs: np.ndarray) -> np.ndarray:
        """Matrix local indices of the unrolled local dofs ``dofs`` of field ``k``."""
        dofs = np.asarray(dofs, dtype=np.int32)
        if dofs.size and (dofs.min() < 0 or dofs.max() >= self._n_local[k]):
            raise ValueError(f"field {k}: local dofs must be in [0, {self._n_local[k]})")
        return dofs + self._offsets[k]

    def global_index(self, k: int, dofs: np.ndarray) -> np.ndarray:
        """Global row/column indices (matrix and vector) of local dofs of field ``k``."""
        return self.lgmap.apply(self.local_index(k, dofs)).astype(PETSc.IntType)

    def add_matrix(self, A: PETSc.Mat, k: int, rows: np.ndarray, l: int, cols: np.ndarray,
                   values: np.ndarray) -> None:
        """``A[rows of field k, cols of field l] += values`` (dense block, row-major)."""
        r = self.local_index(k, rows)
        c = self.local_index(l, cols)
        A.setValuesLocal(r, c, np.ascontiguousarray(values, dtype=PETSc.ScalarType).ravel(),
                         addv=PETSc.InsertMode.ADD_VALUES)

    def add_vector(self, b: PETSc.Vec, k: int, rows: np.ndarray, values: np.ndarray) -> None:
        """``b[rows of field k] += values``; the Newton calls ``b.assemble()`` afterwards."""
        b.setValues(self.global_index(k, rows), np.asarray(values, dtype=PETSc.ScalarType),
                    addv=PETSc.InsertMode.ADD_VALUES)


class Coupling(abc.ABC):
    """Extra unknown fields and element contributions added to the FE system.

    Subclasses set ``name`` (used as a prefix of output columns) and implement the
    abstract methods; the defaults of the others describe a coupling without extra fields,
    state, outputs or energies.
    """

    name: str = "coupling"
    #: set by the driver before each Newton attempt: True when an attempt of the same load
    #: step has failed since the last commit (a coupling may then use a more robust matrix,
    #: e.g. ``rebar.secant_steel_retry``)
    retry: bool = False

    def spaces(self, V: dolfinx.fem.FunctionSpace) -> list[dolfinx.fem.FunctionSpace]:
        """Extra unknown fields (e.g. rebar rotations: a P1 vector space on the 1D submesh
        ``dolfinx.mesh.create_submesh(msh, 1, edges)``); ``[]`` if none. Called once."""
        return []

    def bcs(self, spaces: list[dolfinx.fem.FunctionSpace]) -> list[dolfinx.fem.DirichletBC]:
        """Dirichlet conditions on this coupling's extra fields (homogeneous, e.g. torsion
        anchored); ``spaces`` are the ones returned by :meth:`spaces`."""
        return []

    @abc.abstractmethod
    def assemble(self, fields: list[dolfinx.fem.Function], layout: BlockLayout,
                 A: PETSc.Mat | None, b: PETSc.Vec | None) -> None:
        """Trial state from ``fields`` (``fields[0]`` = u, then this coupling's extra fields,
        ghosts up to date); add the tangent to ``A`` and the internal force to ``b``.
        The field index of ``fields[j]`` in ``layout`` is ``self.field_indices[j]``."""

    def commit(self) -> None:
        """Load step converged: trial state becomes committed."""
        return None

    def revert(self) -> None:
        """Load step failed or cut: discard the trial state."""
        return None

    def energies(self) -> dict[str, float]:
        """Cumulative committed energies in J, summed over ranks, one key per mechanism."""
        return {}

    def output_fields(self) -> dict[str, dolfinx.fem.Function]:
        """Functions to write to ParaView after each converged step."""
        return {}

    def checkpoint(self) -> dict[str, np.ndarray]:
        """Committed state of this rank (arrays)."""
        return {}

    def restore(self, data: Mapping[str, np.ndarray]) -> None:
        """Inverse of :meth:`checkpoint` (same partition: this rank's own data)."""
        return None

    def restore_from_ranks(self, data: list[Mapping[str, np.ndarray]]) -> None:
        """Restore from the checkpoints of every rank of a run with another partition (a
        list, one dict per rank that wrote them). Couplings with a state must override it."""
        if any(len(d) for d in data):
            raise ValueError(f"restart: coupling {self.name!r} cannot be restored on another "
                             "partition than its checkpoint's; restart on the same ranks")

    # set by the Newton before the first assembly: layout index of each entry of ``fields``
    field_indices: list[int] = [0]


def nearest_node(V: dolfinx.fem.FunctionSpace, point: np.ndarray) -> tuple[int, float]:
    """The node of ``V`` nearest to ``point``, owned by one rank.

    Returns ``(local node index, distance)`` on the rank that owns it and ``(-1, distance)``
    elsewhere; ties between ranks go to the lowest rank. Collective.
    """
    comm = V.mesh.comm
    gdim = V.mesh.geometry.dim
    n_owned = V.dofmap.index_map.size_local
    x = V.tabulate_dof_coordinates()[:n_owned, :gdim]
    p = np.asarray(point, dtype=float)[:gdim]
    if n_owned:
        d2 = np.sum((x - p) ** 2, axis=1)
        i = int(np.argmin(d2))
        dist = float(np.sqrt(d2[i]))
    else:
        i, dist = -1, np.inf
    best = comm.allreduce(dist, op=MPI.MIN)
    winner = comm.allreduce(comm.rank if dist == best else comm.size, op=MPI.MIN)
    return (i if comm.rank == winner else -1), best


@dataclass
class PointSprings(Coupling):
    """Linear springs from the nodes nearest to given points to moving anchors.

    Internal force ``f = k (u(x_p) - a_p)`` and tangent ``k`` per component, stored energy
    ``sum 1/2 k (u - a)^2``. ``stiffness[p]`` is a (gdim,) vector of spring constants (N/m)
    and ``anchor(t)`` may move the anchors (``anchor`` attribute, set before a step). No
    extra fields. Used to support a structure elastically, and as the reference test of the
    protocol.
    """

    points: np.ndarray = None  # (n, gdim)
    stiffness: np.ndarray = None  # (n, gdim) N/m
    name: str = "springs"
    anchor: np.ndarray | None = None  # (n, gdim) m, default 0
    _nodes: list = field(default_factory=list, repr=False)
    _energy: float = 0.0
    _trial_energy: float = 0.0

    def __post_init__(self):
        self.points = np.atleast_2d(np.asarray(self.points, dtype=float))
        self.stiffness = np.atleast_2d(np.asarray(self.stiffness, dtype=float))
        if self.stiffness.shape != self.points.shape or (self.stiffness < 0).any():
            raise ValueError(f"springs: stiffness {self.stiffness.tolist()} must be >= 0 with "
                             f"one value per point and component (points {self.points.shape})")
        if self.anchor is None:
            self.anchor = np.zeros_like(self.points)

    def _locate(self, V: dolfinx.fem.FunctionSpace) -> None:
        self._nodes = [nearest_node(V, p)[0] for p in self.points]

    def assemble(self, fields, layout, A, b):
        u = fields[0]
        if not self._nodes:
            self._locate(u.function_space)
        bs = layout.bs(0)
        gdim = self.points.shape[1]
        energy = 0.0
        for p, node in enumerate(self._nodes):
            if node < 0:
                continue
            dofs = bs * node + np.arange(gdim, dtype=np.int32)
            k = self.stiffness[p]
            du = u.x.array[dofs] - self.anchor[p]
            energy += 0.5 * float(np.dot(k * du, du))
            if b is not None:
                layout.add_vector(b, 0, dofs, k * du)
            if A is not None:
                layout.add_matrix(A, 0, dofs, 0, dofs, np.diag(k))
        self._trial_energy = u.function_space.mesh.comm.allreduce(energy, op=MPI.SUM)

    def commit(self):
        self._energy = self._trial_energy

    def revert(self):
        self._trial_energy = self._energy

    def energies(self):
        return {f"{self.name}_elastic": self._energy}

    def checkpoint(self):
        return {"energy": np.array([self._energy])}

    def restore(self, data):
        self._energy = self._trial_energy = float(data["energy"][0])

    def restore_from_ranks(self, data):
        self.restore(data[0])  # the energy is the sum over ranks, held by every rank


# --- registry: case section -> Coupling builders ----------------------------------------

#: section name -> (schema of the section, builder(resolved section, problem) -> [Coupling])
COUPLINGS: dict[str, tuple[dict, Callable[[dict, Any], list[Coupling]]]] = {}


def register_coupling(section: str, schema: dict,
                      builder: Callable[[dict, Any], list[Coupling]]) -> None:
    """Make ``[section]`` a valid case-file section that builds couplings.

    ``schema`` is a :mod:`qfwall.cases.config` schema (validated before ``builder`` runs);
    ``builder(cfg, problem)`` gets the resolved section and the
    :class:`qfwall.fem.problem.Problem` (mesh, tags, V) and returns the couplings. The rebar
    room calls ``register_coupling("rebar", SCHEMA, build)`` at import time of the module
    named in :data:`COUPLING_MODULES`.
    """
    COUPLINGS[section] = (schema, builder)


#: modules imported by ``qfwall run`` (when they exist in the checkout) so that their
#: ``register_coupling`` / ``register_mesh_builder`` calls happen before the case is read
COUPLING_MODULES: list[str] = ["qfwall.fem.coupling", "qfwall.rebar.case", "qfwall.cases.wall"]


def _build_springs(cfg: dict, problem: Any) -> list[Coupling]:
    return [PointSprings(points=np.array(s["point"]), stiffness=np.array(s["stiffness"]),
                         name=f"springs_{i}") for i, s in enumerate(cfg["items"])]


def _springs_schema() -> dict:
    from qfwall.cases.config import Key, ListOf
    return {"items": ListOf({
        "point": Key([0.0, 0.0, 0.0], "point (m); the nearest node gets the spring", list),
        "stiffness": Key([0.0, 0.0, 0.0], "spring constant per component (N/m)", list),
    }, "linear springs to the ground at points ([[springs.items]])")}


register_coupling("springs", _springs_schema(), _build_springs)
