"""Meshes with named cell regions and boundaries, and the registry of mesh builders.

A builder turns the ``[mesh]`` section of a case into a :class:`MeshData`. ``kind`` selects
the builder (:data:`MESH_BUILDERS`); each builder has its own keys (schema). A later room
adds e.g. ``kind = "wall"`` with ``register_mesh_builder("wall", SCHEMA, build)`` where
``build`` makes a gmsh model and calls :func:`from_gmsh_model`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import dolfinx
import numpy as np
from mpi4py import MPI

from qfwall.cases.config import REQUIRED, CaseError, Key, Table, positive


@dataclass
class MeshData:
    """A mesh with cell regions and boundary facets, both tagged and named."""

    mesh: dolfinx.mesh.Mesh
    cell_tags: dolfinx.mesh.MeshTags
    facet_tags: dolfinx.mesh.MeshTags
    regions: dict[str, int] = field(default_factory=dict)  # region name -> cell tag
    boundaries: dict[str, int] = field(default_factory=dict)  # boundary name -> facet tag

    def boundary_facets(self, name: str) -> np.ndarray:
        if name not in self.boundaries:
            raise CaseError(f"boundary {name!r} is not defined by the mesh; "
                            f"valid boundaries: {', '.join(sorted(self.boundaries))}")
        return self.facet_tags.find(self.boundaries[name])


#: kind -> (schema of the [mesh] section for that kind, builder(cfg, comm) -> MeshData)
MESH_BUILDERS: dict[str, tuple[dict, Callable[[dict, MPI.Comm], MeshData]]] = {}
#: kind -> path keys of its [mesh] section resolved against the case file's folder
#: (non-empty values only; ``qfwall run`` passes the folder)
MESH_PATH_KEYS: dict[str, list[str]] = {"file": ["path"], "wall": ["geometry"]}


def register_mesh_builder(kind: str, schema: dict,
                          build: Callable[[dict, MPI.Comm], MeshData]) -> None:
    """Make ``[mesh] kind = KIND`` valid; ``schema`` must contain ``kind`` itself."""
    schema = {"kind": Key(kind, "mesh builder", str), **schema}
    MESH_BUILDERS[kind] = (schema, build)


_CELLS = {
    "hexahedron": dolfinx.mesh.CellType.hexahedron,
    "tetrahedron": dolfinx.mesh.CellType.tetrahedron,
    "quadrilateral": dolfinx.mesh.CellType.quadrilateral,
    "triangle": dolfinx.mesh.CellType.triangle,
}


def _cell_bboxes(msh: dolfinx.mesh.Mesh) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners of the vertex bounding box of every local cell."""
    tdim = msh.topology.dim
    n = msh.topology.index_map(tdim).size_local + msh.topology.index_map(tdim).num_ghosts
    x = msh.geometry.x[msh.geometry.dofmap[:n]]  # (cells, nodes, 3)
    return x.min(axis=1), x.max(axis=1)


def tag_regions(msh: dolfinx.mesh.Mesh, boxes: dict[str, list[float]]) -> tuple:
    """Cell tags: 1 = ``bulk``, then one tag per named box (later boxes win).

    A cell belongs to a box when their bounding boxes overlap with positive measure along
    every axis where the box has extent, and the cell straddles the box along an axis where
    the box is flat (a zero-thickness box selects the one layer of cells cut by a plane).
    """
    gdim = msh.geometry.dim
    tdim = msh.topology.dim
    lo, hi = _cell_bboxes(msh)
    values = np.ones(lo.shape[0], dtype=np.int32)
    names = {"bulk": 1}
    for k, (name, box) in enumerate(boxes.items(), start=2):
        b = np.asarray(box, dtype=float)
        if b.size != 2 * gdim:
            raise CaseError(f"mesh.regions.{name}.box = {box!r}: expected {2 * gdim} numbers "
                            "(lower corner then upper corner)")
        blo, bhi = b[:gdim], b[gdim:]
        if (bhi < blo).any():
            raise CaseError(f"mesh.regions.{name}.box = {box!r}: upper corner below lower corner")
        inside = np.ones(lo.shape[0], dtype=bool)
        for a in range(gdim):
            inside &= (lo[:, a] < bhi[a]) & (hi[:, a] > blo[a])
        values[inside] = k
        names[name] = k
    cells = np.arange(lo.shape[0], dtype=np.int32)
    return dolfinx.mesh.meshtags(msh, tdim, cells, values), names


def tag_box_faces(msh: dolfinx.mesh.Mesh, lower: np.ndarray, upper: np.ndarray) -> tuple:
    """Facet tags of the faces of an axis-aligned box: xmin=1, xmax=2, ymin=3, ..."""
    gdim = msh.geometry.dim
    fdim = msh.topology.dim - 1
    msh.topology.create_connectivity(fdim, msh.topology.dim)
    facets, values, names = [], [], {}
    tol = 1e-10 * float(np.max(upper - lower))
    for a in range(gdim):
        for side, x0 in enumerate((lower[a], upper[a])):
            name = f"{'xyz'[a]}{'max' if side else 'min'}"
            tag = 2 * a + side + 1
            f = dolfinx.mesh.locate_entities_boundary(
                msh, fdim, lambda x, a=a, x0=x0: np.abs(x[a] - x0) < tol)
            facets.append(f)
            values.append(np.full(f.size, tag, dtype=np.int32))
            names[name] = tag
    facets = np.concatenate(facets)
    values = np.concatenate(values)
    order = np.argsort(facets, kind="stable")
    facets, values = facets[order], values[order]
    # an edge facet can only lie on one face in 3D; keep the first tag for duplicates
    keep = np.concatenate([[True], facets[1:] != facets[:-1]]) if facets.size else facets
    return dolfinx.mesh.meshtags(msh, fdim, facets[keep], values[keep]), names


BOX_SCHEMA = {
    "length": Key(REQUIRED, "box size along x, y (and z) in m; 2 numbers = plane strain", list),
    "origin": Key([], "lower corner (m); default the origin", list),
    "size": Key(REQUIRED, "element size (m): cells per side = ceil(length/size)", float,
                check=positive),
    "cell": Key("hexahedron", "cell type (2D: quadrilateral or triangle)", str,
                choices=tuple(_CELLS)),
    "regions": Table({"box": Key(REQUIRED, "lower then upper corner (m) of the region", list)},
                     "named cell regions selected by boxes; the rest is region 'bulk'"),
}


def build_box(cfg: dict, comm: MPI.Comm) -> MeshData:
    """A structured box (3D) or rectangle (2D) with faces ``xmin ... zmax`` and box regions."""
    length = np.asarray(cfg["length"], dtype=float)
    gdim = length.size
    if gdim not in (2, 3) or (length <= 0).any():
        raise CaseError(f"mesh.length = {cfg['length']!r}: expected 2 or 3 positive numbers")
    origin = np.asarray(cfg["origin"] or [0.0] * gdim, dtype=float)
    if origin.size != gdim:
        raise CaseError(f"mesh.origin = {cfg['origin']!r}: expected {gdim} numbers")
    cell = _CELLS[cfg["cell"]]
    is3d = cell in (dolfinx.mesh.CellType.hexahedron, dolfinx.mesh.CellType.tetrahedron)
    if is3d != (gdim == 3):
        raise CaseError(f"mesh.cell = {cfg['cell']!r} does not match mesh.length "
                        f"{cfg['length']!r} ({gdim}D)")
    n = [max(1, int(np.ceil(L / cfg["size"] - 1e-9))) for L in length]
    pts = [origin.tolist(), (origin + length).tolist()]
    if gdim == 3:
        msh = dolfinx.mesh.create_box(comm, pts, n, cell_type=cell)
    else:
        msh = dolfinx.mesh.create_rectangle(comm, pts, n, cell_type=cell)
    ct, regions = tag_regions(msh, {k: v["box"] for k, v in cfg["regions"].items()})
    ft, bnames = tag_box_faces(msh, origin, origin + length)
    return MeshData(msh, ct, ft, regions, bnames)


def from_gmsh_model(comm: MPI.Comm, gdim: int, rank: int = 0) -> MeshData:
    """The current gmsh model (built on ``rank``) as a :class:`MeshData`.

    Cell regions are the physical groups of dimension ``tdim``, boundaries those of dimension
    ``tdim - 1``, named by their gmsh physical names (or ``"tag<N>"`` when unnamed).
    """
    import gmsh
    from dolfinx.io import gmshio

    names = None
    if comm.rank == rank:
        groups = gmsh.model.getPhysicalGroups()
        tdim = max(d for d, _ in groups) if groups else gdim
        names = {"tdim": tdim, "cells": {}, "facets": {}}
        for d, tag in groups:
            name = gmsh.model.getPhysicalName(d, tag) or f"tag{tag}"
            if d == tdim:
                names["cells"][name] = tag
            elif d == tdim - 1:
                names["facets"][name] = tag
    names = comm.bcast(names, root=rank)
    msh, ct, ft = gmshio.model_to_mesh(gmsh.model, comm, rank, gdim=gdim)
    if ft is None:
        ft = dolfinx.mesh.meshtags(msh, msh.topology.dim - 1, np.zeros(0, np.int32),
                                   np.zeros(0, np.int32))
    return MeshData(msh, ct, ft, names["cells"], names["facets"])


FILE_SCHEMA = {
    "path": Key(REQUIRED, "gmsh .msh file with physical groups (cells: regions, facets: "
                "boundaries); relative to the case file's folder", str),
    "gdim": Key(3, "geometric dimension (2 = plane strain)", int, choices=(2, 3)),
    "size": Key(0.0, "unused for files (kept so --set mesh.size works for every kind)", float),
}


def build_file(cfg: dict, comm: MPI.Comm) -> MeshData:
    import gmsh

    path = cfg["path"]
    ok = comm.bcast(__import__("os").path.isfile(path) if comm.rank == 0 else None, root=0)
    if not ok:
        raise CaseError(f"mesh.path = {path!r}: file not found")
    if not gmsh.isInitialized():
        gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    if comm.rank == 0:
        gmsh.open(path)
    try:
        return from_gmsh_model(comm, cfg["gdim"])
    finally:
        gmsh.clear()


register_mesh_builder("box", BOX_SCHEMA, build_box)
register_mesh_builder("file", FILE_SCHEMA, build_file)


def cell_sizes(msh: dolfinx.mesh.Mesh) -> np.ndarray:
    """``h = (cell volume)^(1/d)`` of every local cell (owned and ghost; continuum spec §1)."""
    import ufl

    tdim = msh.topology.dim
    V0 = dolfinx.fem.functionspace(msh, ("DG", 0))
    vol = dolfinx.fem.assemble_vector(dolfinx.fem.form(ufl.TestFunction(V0) * ufl.dx))
    vol.scatter_forward()
    n = msh.topology.index_map(tdim).size_local + msh.topology.index_map(tdim).num_ghosts
    cells = np.arange(n, dtype=np.int32)
    dofs = V0.dofmap.list[cells, 0]
    return np.abs(vol.array[dofs]) ** (1.0 / tdim)
