"""3x3 <-> Mandel conversions (vectorised NumPy) used at the public point-driver APIs."""

from __future__ import annotations

import numpy as np

SQRT2 = np.sqrt(2.0)
#: Mandel component order as (i, j) index pairs: xx, yy, zz, yz, xz, xy
PAIRS = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))
NAMES = ("xx", "yy", "zz", "yz", "xz", "xy")
_W = np.array([1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2])


def to_mandel(t: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` symmetric tensors -> ``(..., 6)`` Mandel vectors (symmetric part)."""
    t = np.asarray(t, dtype=float)
    if t.shape[-2:] != (3, 3):
        raise ValueError(f"expected tensors of shape (..., 3, 3), got {t.shape}")
    out = np.empty(t.shape[:-2] + (6,))
    for a, (i, j) in enumerate(PAIRS):
        out[..., a] = 0.5 * (t[..., i, j] + t[..., j, i]) * _W[a]
    return out


def from_mandel(m: np.ndarray) -> np.ndarray:
    """``(..., 6)`` Mandel vectors -> ``(..., 3, 3)`` symmetric tensors."""
    m = np.asarray(m, dtype=float)
    out = np.empty(m.shape[:-1] + (3, 3))
    for a, (i, j) in enumerate(PAIRS):
        out[..., i, j] = m[..., a] / _W[a]
        out[..., j, i] = m[..., a] / _W[a]
    return out
