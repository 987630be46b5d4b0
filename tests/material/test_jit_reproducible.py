"""The kernel gives the same bits right after compiling and when loaded from numba's cache.

With the fast-math flag ``reassoc`` they differed in the last bits, and the wall's Newton
amplified that into another load path (the Quick start: 74 against 56 steps between a fresh
clone and a warm cache). Two processes share one empty cache directory: the first compiles,
the second loads; both print a SHA-1 of stresses, tangents and states along a history.
"""

from __future__ import annotations

import os
import subprocess
import sys

SCRIPT = r"""
import hashlib
import numpy as np
from qfwall.material import layout as L
from qfwall.material.kernel import update
from qfwall.material.params import MaterialParams
p = MaterialParams.from_mapping(dict(E=22e9, nu=0.2, eps0=1.5e-4, k0=4.5,
    formulation="consolidation", alpha0=6.5, mu0=2.89, closure=True, friction=True, B0=3.53e-3))
n = 500
props = p.props(n)
rng = np.random.default_rng(1)
state = np.zeros((n, L.NSTATE))
h = hashlib.sha1()
for step in range(1, 25):
    eps = rng.normal(size=(n, 6)) * 3e-5 * step ** 0.5
    sig = np.zeros((n, 6)); K = np.zeros((n, 6, 6)); new = np.zeros_like(state)
    update(eps, state, props, sig, K, new, np.zeros(n, np.int32), 1e-2)
    state = new
    for a in (sig, K, new):
        h.update(a.tobytes())
print(h.hexdigest())
"""


def test_fresh_compile_and_cache_load_give_the_same_bits(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    out = [subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                          text=True, check=True, timeout=600).stdout.strip()
           for _ in range(2)]
    assert any((tmp_path / "numba").rglob("*.nbi")), "the first run wrote no cache"
    assert out[0] == out[1]
