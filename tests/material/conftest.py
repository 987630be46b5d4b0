"""Shared parameters and helpers of the material tests (thesis values, spec §5)."""

from __future__ import annotations

import numpy as np
import pytest

from qfwall.material import MaterialParams, update
from qfwall.material import layout as L

#: spec §5 reference set (consolidation, alpha0 and mu0 of the thesis)
BASE = dict(E=30e9, nu=0.2, eps0=1e-4, B0=4e-3, k0=4.5, formulation="consolidation",
            alpha0=6.5, mu0=2.89, closure=True, friction=False)


def make(**kw) -> MaterialParams:
    return MaterialParams.from_mapping({**BASE, **kw})


def call(eps: np.ndarray, state: np.ndarray, props: np.ndarray):
    """Kernel on arrays of points: returns sig, tangent, state_new, status, nfail."""
    n = eps.shape[0]
    sig = np.zeros((n, 6))
    K = np.zeros((n, 6, 6))
    new = np.zeros((n, L.NSTATE))
    status = np.zeros(n, dtype=np.int32)
    nfail = update(np.ascontiguousarray(eps), state, props, sig, K, new, status)
    return sig, K, new, status, nfail


@pytest.fixture
def base() -> dict:
    return dict(BASE)
