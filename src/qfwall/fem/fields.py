"""Per-cell random material fields, the same on any number of ranks (continuum spec §1).

Each cell's value is drawn from a counter-based generator keyed by ``(seed, stream, global
input cell index)``: a SplitMix64 hash of the key gives uniform numbers, transformed by the
inverse CDF of the wanted law. No sequential random state is involved, so the value of a
cell does not depend on the partition (thesis §5.2.1.4, table 5.3).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize, special, stats

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLD = np.uint64(0x9E3779B97F4A7C15)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser (Steele et al. 2014), vectorised on uint64 (wrapping)."""
    with np.errstate(over="ignore"):
        z = x + _GOLD
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
        return z ^ (z >> np.uint64(31))


def uniform(seed: int, stream: int, index: np.ndarray) -> np.ndarray:
    """Uniform numbers in (0, 1), one per ``index``, a pure function of (seed, stream, index)."""
    idx = np.asarray(index, dtype=np.uint64)
    with np.errstate(over="ignore"):
        key = _splitmix64(np.uint64(seed) * np.uint64(0x100000001B3) + np.uint64(stream))
        z = _splitmix64(idx ^ key)
        z = _splitmix64(z + key)
    return ((z >> np.uint64(11)).astype(np.float64) + 0.5) / float(1 << 53)


def truncated_normal(mean: float, cv: float, lower: float, u: np.ndarray) -> np.ndarray:
    """Normal law of ``mean`` and coefficient of variation ``cv`` truncated below ``lower``
    (inverse CDF of the truncated law, so no value is clamped)."""
    if cv == 0.0:
        return np.full(u.shape, mean)
    sd = cv * mean
    a = special.ndtr((lower - mean) / sd)
    return mean + sd * special.ndtri(a + u * (1.0 - a))


def lognormal(mean: float, cv: float, u: np.ndarray) -> np.ndarray:
    """Log-normal law with the given mean and coefficient of variation."""
    s2 = math.log(1.0 + cv * cv)
    return mean * np.exp(-0.5 * s2 + math.sqrt(s2) * special.ndtri(u))


def weibull(mean: float, cv: float, u: np.ndarray) -> np.ndarray:
    """Weibull law with the given mean and coefficient of variation (shape from cv)."""

    def cv_of(k: float) -> float:
        g1, g2 = special.gamma(1 + 1 / k), special.gamma(1 + 2 / k)
        return math.sqrt(g2 / g1**2 - 1.0)

    k = optimize.brentq(lambda k: cv_of(k) - cv, 0.05, 200.0)
    scale = mean / special.gamma(1 + 1 / k)
    return stats.weibull_min.ppf(u, k, scale=scale)


LAWS = ("none", "normal", "lognormal", "weibull")


def draw(law: str, mean: float, cv: float, seed: int, stream: int, index: np.ndarray,
         lower_fraction: float = 0.05) -> np.ndarray:
    """Per-cell values of a random field (``law = 'none'``: the mean everywhere).

    ``normal`` is truncated below ``lower_fraction * mean`` (a small positive value).
    """
    index = np.asarray(index)
    if law == "none" or cv == 0.0:
        return np.full(index.shape, float(mean))
    if not 0.0 < cv < 1.0:
        raise ValueError(f"cv = {cv!r}: coefficient of variation must be in (0, 1)")
    u = uniform(seed, stream, index)
    if law == "normal":
        return truncated_normal(mean, cv, lower_fraction * mean, u)
    if law == "lognormal":
        return lognormal(mean, cv, u)
    if law == "weibull":
        return weibull(mean, cv, u)
    raise ValueError(f"random law {law!r}: valid laws are {', '.join(LAWS)}")
