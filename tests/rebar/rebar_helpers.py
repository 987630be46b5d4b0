"""Helpers of the rebar tests: assemble a line of beam elements with NumPy (no dolfinx)."""

from __future__ import annotations

import numpy as np


def line_dofs(n_el: int, ndofs: int) -> np.ndarray:
    """Global dof numbers of each element for a chain of nodes 0..n_el, 6 dofs per node
    ``[u(3), theta(3)]``; element order ``[u_a, u_b, theta_a, theta_b]`` (truss: first 6)."""
    rows = []
    for e in range(n_el):
        a, b = 6 * e, 6 * (e + 1)
        d = [a, a + 1, a + 2, b, b + 1, b + 2, a + 3, a + 4, a + 5, b + 3, b + 4, b + 5]
        rows.append(d[:ndofs])
    return np.array(rows)


def assemble(F: np.ndarray, K: np.ndarray, dofs: np.ndarray, n: int):
    f = np.zeros(n)
    A = np.zeros((n, n))
    for e in range(dofs.shape[0]):
        d = dofs[e]
        np.add.at(f, d, F[e])
        A[np.ix_(d, d)] += K[e]
    return f, A
