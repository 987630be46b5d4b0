"""Statistics over the realizations of a campaign (thesis §5.2.1.4, table 5.1).

Mean and coefficient of variation of each quantity, correlation of the two energies, and
maximum-likelihood fits of the laws the thesis recommends: normal for ``eps0`` (and
``E_E0``), Weibull and log-normal for ``B0`` (and ``E_F0``), each with its
Kolmogorov-Smirnov goodness of fit (scipy.stats does the fitting and the test).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

LAWS = ("normal", "weibull", "lognormal")


@dataclass(frozen=True)
class LawFit:
    """A fitted law: scipy distribution name, parameters, moments, KS statistic, p-value."""

    law: str
    params: tuple
    mean: float
    cv: float
    ks: float
    p_value: float

    def dist(self):
        return _frozen(self.law, self.params)

    def as_dict(self) -> dict:
        return {"law": self.law, "params": [float(x) for x in self.params],
                "mean": self.mean, "cv": self.cv, "ks": self.ks, "p_value": self.p_value}


def _frozen(law: str, params: tuple):
    if law == "normal":
        return stats.norm(*params)
    if law == "weibull":
        return stats.weibull_min(*params)
    if law == "lognormal":
        return stats.lognorm(*params)
    raise ValueError(f"law = {law!r}: valid values are {', '.join(LAWS)}")


def mean_cv(x: np.ndarray) -> tuple[float, float]:
    """Mean and coefficient of variation (sample standard deviation, ddof=1; cv = 0 for one
    value)."""
    x = np.asarray(x, dtype=float)
    if x.size == 0 or not np.all(np.isfinite(x)):
        raise ValueError(f"statistics of {x.size} values: need >= 1 finite value")
    m = float(x.mean())
    sd = float(x.std(ddof=1)) if x.size > 1 else 0.0
    return m, (sd / abs(m) if m != 0 else float("nan"))


def correlation(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Covariance (ddof=1) and Pearson correlation of two samples (nan below 2 values or with
    a constant sample)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.size < 2 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan"), float("nan")
    c = np.cov(x, y)
    return float(c[0, 1]), float(c[0, 1] / np.sqrt(c[0, 0] * c[1, 1]))


def fit_law(x: np.ndarray, law: str) -> LawFit:
    """Maximum-likelihood fit of ``law`` to the sample (Weibull/log-normal with location 0,
    the quantities are positive) and its KS goodness of fit. Needs >= 3 distinct values."""
    x = np.asarray(x, dtype=float)
    if x.size < 3 or np.ptp(x) == 0:
        raise ValueError(f"fit of a {law} law: need >= 3 distinct values, got {x.size}")
    if law == "normal":
        params = stats.norm.fit(x)
    elif law == "weibull":
        if np.any(x <= 0):
            raise ValueError("weibull fit: values must be > 0")
        params = stats.weibull_min.fit(x, floc=0.0)
    elif law == "lognormal":
        if np.any(x <= 0):
            raise ValueError("lognormal fit: values must be > 0")
        params = stats.lognorm.fit(x, floc=0.0)
    else:
        raise ValueError(f"law = {law!r}: valid values are {', '.join(LAWS)}")
    d = _frozen(law, params)
    ks = stats.kstest(x, d.cdf)
    m, sd = float(d.mean()), float(d.std())
    return LawFit(law, tuple(float(p) for p in params), m, sd / m, float(ks.statistic),
                  float(ks.pvalue))


def summarize(samples: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """``{name: {"mean", "cv", "n"}}`` for each sample (table 5.1)."""
    out = {}
    for k, v in samples.items():
        m, cv = mean_cv(v)
        out[k] = {"mean": m, "cv": cv, "n": int(np.size(v))}
    return out
