"""Edge tags of gmsh physical curves on a dolfinx mesh (dolfinx 0.9's gmshio has none).

``gmshio.model_to_mesh`` returns cell and facet tags only. The rebar needs the mesh edges
that lie along the bars, so the 2-node line elements of the physical curves are turned
into dolfinx edge tags the same way gmshio turns facet elements into facet tags: by the
gmsh node numbers (``tag - 1``, the *input* vertex numbering of ``create_mesh``), sent to
the ranks holding those vertices by ``dolfinx.io.utils.distribute_entity_data``, then
matched to local edges by ``meshtags_from_entities``. No coordinate matching or tolerance:
it is exact and works on any number of ranks. An edge is tagged on every rank that holds
it (owned or ghost); count an edge once with ``edge < topology.index_map(1).size_local``.
"""

from __future__ import annotations

import dolfinx
import numpy as np
from dolfinx.io.utils import distribute_entity_data
from mpi4py import MPI


def gmsh_curve_groups(rank_has_model: bool) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """Line elements (node indices ``tag - 1``, shape (n, 2)), their physical tag and the
    ``name -> tag`` map of every physical curve group of the current gmsh model.

    Empty arrays on ranks without the model. A line element in two groups is an error
    (a mesh edge carries one tag).
    """
    edges = np.zeros((0, 2), dtype=np.int64)
    values = np.zeros(0, dtype=np.int32)
    names: dict[str, int] = {}
    if not rank_has_model:
        return edges, values, names
    import gmsh

    e_all, v_all = [], []
    for dim, tag in gmsh.model.getPhysicalGroups(1):
        names[gmsh.model.getPhysicalName(dim, tag) or f"tag{tag}"] = tag
        for entity in gmsh.model.getEntitiesForPhysicalGroup(dim, tag):
            types, _, nodes = gmsh.model.mesh.getElements(1, entity)
            for etype, enodes in zip(types, nodes, strict=True):
                if etype != 1:
                    raise ValueError(f"physical curve {tag}: element type {etype} is not a "
                                     "2-node line (only first-order meshes are supported)")
                e_all.append(np.asarray(enodes, dtype=np.int64).reshape(-1, 2) - 1)
                v_all.append(np.full(e_all[-1].shape[0], tag, dtype=np.int32))
    if e_all:
        edges, values = np.concatenate(e_all), np.concatenate(v_all)
        key = np.sort(edges, axis=1)
        _, first, count = np.unique(key, axis=0, return_index=True, return_counts=True)
        if (count > 1).any():
            bad = edges[first[count > 1][0]] + 1
            raise ValueError(f"gmsh line element with nodes {bad.tolist()} belongs to more than "
                             "one physical curve")
    return edges, values, names


def edge_tags(msh: dolfinx.mesh.Mesh, edges: np.ndarray,
              values: np.ndarray) -> dolfinx.mesh.MeshTags:
    """Tags of the mesh edges given by input vertex numbers ``edges`` (collective).

    ``edges`` are in the numbering of the node array passed to ``create_mesh`` (for gmshio:
    gmsh node tag - 1); pass them on one rank and empty arrays elsewhere.
    """
    top = msh.topology
    top.create_entities(1)
    top.create_connectivity(1, 0)
    local, vals = distribute_entity_data(msh, 1, np.asarray(edges, dtype=np.int64),
                                         np.asarray(values, dtype=np.int32))
    adj = dolfinx.cpp.graph.AdjacencyList_int32(np.asarray(local, dtype=np.int32))
    tags = dolfinx.mesh.meshtags_from_entities(msh, 1, adj, np.asarray(vals, dtype=np.int32))
    tags.name = "Edge tags"
    return tags


def owned_edges(msh: dolfinx.mesh.Mesh, edges: np.ndarray) -> np.ndarray:
    """The edges of ``edges`` (local indices) owned by this rank."""
    return edges[edges < msh.topology.index_map(1).size_local]


def edge_lengths(msh: dolfinx.mesh.Mesh, edges: np.ndarray) -> np.ndarray:
    """Lengths of local edges (straight, first-order geometry)."""
    if edges.size == 0:
        return np.zeros(0)
    msh.topology.create_connectivity(1, msh.topology.dim)
    nodes = dolfinx.mesh.entities_to_geometry(msh, 1, np.asarray(edges, dtype=np.int32))
    x = msh.geometry.x[nodes]
    return np.linalg.norm(x[:, 1] - x[:, 0], axis=1)


def global_sum(comm: MPI.Comm, value: float) -> float:
    return comm.allreduce(float(value), op=MPI.SUM)
