"""Preallocate the Newton matrix for the couplings' element blocks (u-theta of the beams).

The u-theta entries of embedded beams are outside the continuum's sparsity pattern. Letting
PETSc allocate them at the first assembly (``MAT_NEW_NONZERO_ALLOCATION_ERR`` false) costs
one reallocation of the whole matrix per row that overflows: 46 s for the h = 0.10 m wall
(27k dofs, 1.7k bar elements). Both functions build the union pattern once with PETSc's
``MATPREALLOCATOR``: :func:`extend_pattern` re-preallocates a matrix in place, keeping its
values (what :class:`~qfwall.rebar.embed.RebarCoupling` does at its first matrix assembly,
so the fem Newton needs no change); :func:`preallocate_with` returns a new matrix with the
same layout and local-to-global maps. Nothing rebar-specific: any coupling exposing dense
element blocks can use them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from petsc4py import PETSc


def _preallocator(A: PETSc.Mat, blocks: Sequence[np.ndarray]):
    """A MATPREALLOCATOR with the pattern of the assembled ``A`` plus the dense blocks;
    also returns ``A``'s CSR (owned rows, global columns, values)."""
    comm = A.getComm()
    rmap, cmap = A.getLGMap()
    P = PETSc.Mat().create(comm)
    P.setType(PETSc.Mat.Type.PREALLOCATOR)
    P.setSizes(A.getSizes())
    P.setLGMap(rmap, cmap)
    P.setUp()
    indptr, indices, values = A.getValuesCSR()  # owned rows, global columns
    P.setValuesCSR(indptr, indices, np.zeros(indices.size, dtype=PETSc.ScalarType),
                   addv=PETSc.InsertMode.INSERT_VALUES)
    for r in blocks:
        r = np.ascontiguousarray(r, dtype=PETSc.IntType)
        if r.size:
            P.setValuesLocalRCV(r, r, np.zeros((r.shape[0], r.shape[1], r.shape[1])),
                                addv=PETSc.InsertMode.INSERT_VALUES)
    P.assemble()
    return P, (indptr, indices, values)


def extend_pattern(A: PETSc.Mat, blocks: Sequence[np.ndarray]) -> None:
    """Re-preallocate ``A`` in place to its pattern plus the dense ``blocks`` (matrix local
    indices, (n_elements, m) each) and put its values back; ``A`` is final-assembled first
    if needed and left flushed (ready for more ADD_VALUES), ``MAT_NEW_NONZERO_ALLOCATION_ERR``
    false. Collective. Same layout, local-to-global maps and values."""
    if not A.assembled:
        A.assemble()
    P, (indptr, indices, values) = _preallocator(A, blocks)
    P.preallocatorPreallocate(A, fill=True)
    P.destroy()
    A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
    A.setValuesCSR(indptr, indices, values, addv=PETSc.InsertMode.INSERT_VALUES)
    A.assemble(PETSc.Mat.AssemblyType.FLUSH)


def preallocate_with(A: PETSc.Mat, blocks: Sequence[np.ndarray]) -> PETSc.Mat:
    """A new matrix whose pattern is ``A``'s (assembled: its nonzero structure is read)
    plus the dense blocks ``blocks[k][e] x blocks[k][e]`` (matrix *local* indices, shape
    (n_elements, m)). Same type, sizes and local-to-global maps as ``A``; zero values;
    ``MAT_NEW_NONZERO_ALLOCATION_ERR`` false as a safety net. Collective."""
    comm = A.getComm()
    rmap, cmap = A.getLGMap()
    P, _ = _preallocator(A, blocks)
    B = PETSc.Mat().create(comm)
    B.setType(A.getType())
    B.setSizes(A.getSizes())
    B.setLGMap(rmap, cmap)
    P.preallocatorPreallocate(B, fill=True)
    B.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, False)
    P.destroy()
    return B
