"""Determinism: the same seed gives bitwise-identical results, in serial and in the pool."""

import numpy as np

from qfwall.lattice.campaign import load_result, run_campaign
from qfwall.lattice.run import run_test

# small notched cyclic test with the rotation of eq. 3.4: cracks open, close and slide,
# so the contact predictor-corrector, the friction history and the saw-tooth all run
CYCLIC = {"specimen": {"width": 0.06, "height": 0.12, "l_p": 0.01,
                       "notches": [[0.0, 0.05, 0.01, 0.07], [0.05, 0.05, 0.06, 0.07]]},
          "test": {"kind": "cyclic", "rotation_alpha": 0.1},
          "loading": {"path": [0.0, 3e-4, -1e-4, 4e-4, -1e-4], "increment": 2e-5}}


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_same_seed_bitwise_identical_serial_and_pool(tmp_path):
    a = run_test(CYCLIC, 4)
    b = run_test(CYCLIC, 4)
    assert a.curves["n_contacts"].max() > 0 and a.curves["E_mu"][-1] > 0
    _same(a.curves, b.curves)
    np.testing.assert_array_equal(a.broken, b.broken)
    np.testing.assert_array_equal(a.u, b.u)
    # the same realizations computed by 2 worker processes (spawned interpreters)
    run_campaign(CYCLIC, 2, seed0=4, workers=2, folder=tmp_path, log=lambda s: None)
    _same(a.curves, load_result(tmp_path, 0)["curves"])
    c = run_test(CYCLIC, 5)
    _same(c.curves, load_result(tmp_path, 1)["curves"])
