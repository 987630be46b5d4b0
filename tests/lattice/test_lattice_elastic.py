"""Elastic properties: convergence with particle count and isotropy (§3.2.1)."""

import numpy as np

from qfwall.lattice.run import elastic_properties


def _mean(lp, axis, seeds=range(3), size=0.06):
    r = [elastic_properties({"specimen": {"l_p": lp, "width": size, "height": size},
                             "test": {"axis": axis}}, s) for s in seeds]
    return np.mean([x["E"] for x in r]), np.mean([x["nu"] for x in r])


def test_isotropic_within_5_percent():
    Ey, nuy = _mean(0.002, "y")
    Ex, nux = _mean(0.002, "x")
    assert abs(Ex - Ey) / Ey < 0.05
    assert abs(nux - nuy) < 0.05


def test_converges_with_particle_count():
    """Same specimen, finer lattices: the central-zone modulus settles (successive
    differences shrink) and stays near the thesis' 37 GPa for the Grégoire set."""
    E = [_mean(lp, "y")[0] for lp in (0.006, 0.004, 0.003, 0.002)]
    d = np.abs(np.diff(E)) / E[-1]
    assert d[-1] < 0.03
    assert d[-1] <= d[0] + 0.01
    assert 33e9 < E[-1] < 41e9
