"""Energy bound of the crack friction counter (spec §2-§3), a known defect kept visible.

Whatever the path, the energy dissipated from a virgin state cannot exceed the work done on
the point: ``w_D + w_mu <= w_ext + stored_0`` with ``stored_0 = 0``. Without friction (and
with it while the cracks stay open) the law satisfies it; the spec's friction counter
``dw_mu = s_{n+1} : (s_trial - s_{n+1}) / (2 G theta)`` does not when a crack slides while
theta is small (closing / reopening): the sliding strain is measured with the current theta
although the crack stress was built with other values (the incremental crack stress has no
potential). Measured, spec law: tension -> shear -> closing -> reopening, w_mu = 4105 J/m^3
for 1619 J/m^3 of work. The wall's alternated run shows the same (friction counter > work
per reversal). Kept as a strict xfail until the spec says how w_mu is to be counted.

The root cause, without friction: the crack stress ``d sig_f = theta C d eps_f`` (eq.
4.66-4.67) is not the derivative of an energy, because theta depends on ``tr eps_f`` while the
shear part of ``C d eps_f`` does not. A closed strain loop at fixed D and I_max (shear while
open, close, unshear while closed, reopen) leaves a crack shear stress locked in and does net
work of either sign, depending on the direction: one direction *creates* energy, with nothing
dissipated (``test_closed_strain_loop_does_no_net_work``, strict xfail)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import make

from qfwall.material import segments, strain_history


def _e(xx=0.0, yy=0.0, g=0.0) -> np.ndarray:
    a = np.zeros((3, 3))
    a[0, 0], a[1, 1] = xx, yy
    a[0, 1] = a[1, 0] = g / 2
    return a


OPEN = [_e(), _e(yy=6e-4), _e(yy=6e-4, g=4e-4), _e(yy=6e-4, g=-4e-4), _e(yy=6e-4)]
REOPEN = [_e(), _e(yy=6e-4), _e(yy=6e-4, g=4e-4), _e(yy=-2e-4, g=4e-4), _e(yy=6e-4, g=-4e-4),
          _e(yy=-2e-4, g=-4e-4), _e(yy=6e-4)]
WALL = dict(E=22e9, eps0=1.5e-4, B0=3.53e-3, alpha0=6.5, mu0=2.89, closure=True,
            friction=True)


def _dissipated_over_work(path, **kw) -> float:
    r = strain_history(make(**{**WALL, **kw}), segments(np.array(path), 400))
    return (r["w_D"][-1] + r["w_mu"][-1]) / r["w_ext"][-1]


@pytest.mark.parametrize("friction", [False, True])
def test_dissipation_bounded_by_work_with_open_cracks(friction):
    assert _dissipated_over_work(OPEN, friction=friction) <= 1.0 + 1e-9


@pytest.mark.xfail(strict=True, reason="spec's w_mu counter (s : ds / (2 G theta)) exceeds the "
                   "work when a crack slides while closing or reopening: 3.0x on this path")
def test_dissipation_bounded_by_work_through_closing_and_reopening():
    assert _dissipated_over_work(REOPEN) <= 1.0 + 1e-9


#: a closed loop in (eps_yy, gamma_xy) after pre-cracking to eps_yy = 6e-4: shear while open,
#: close, unshear while closed, reopen; below the damage threshold reached (D and I_max fixed)
P0 = _e(yy=3e-4)
LOOP = [_e(yy=3e-4, g=2e-4), _e(yy=-2e-4, g=2e-4), _e(yy=-2e-4), P0]


def _loop_work(loop: list[np.ndarray], steps: int = 2000) -> tuple[float, dict]:
    path = [_e(), _e(yy=6e-4), P0] + loop
    r = strain_history(make(**{**WALL, "friction": False}), segments(np.array(path), steps))
    i0 = 2 * steps - 1  # the loop's start (after the pre-cracking and the unloading to P0)
    assert np.allclose(r["strain"][-1], r["strain"][i0])
    assert np.ptp(r["D"][i0:]) == 0.0 and np.ptp(r["I_max"][i0:]) == 0.0  # no new damage
    assert r["w_mu"][-1] == 0.0
    return float(r["w_ext"][-1] - r["w_ext"][i0]), r


@pytest.mark.xfail(strict=True, reason="spec's incremental crack stress has no potential: the "
                   "reversed loop creates ~156 J/m^3 per cycle with nothing dissipated")
def test_closed_strain_loop_does_no_net_work():
    """A closed strain cycle at fixed internal variables (D, I_max, no sliding) must do no net
    work on an elastic-damage law whatever its direction (otherwise one direction creates
    energy). Measured (2000 steps a move): +153 / -156 J/m^3 per loop; the unshear-while-closed
    move locks in a crack shear stress of about -1.5 MPa."""
    w_fwd, _ = _loop_work(LOOP)
    w_back, _ = _loop_work(LOOP[-2::-1] + [P0])
    scale = 1e-3 * 0.5 * 22e9 * (2e-4) ** 2  # 0.1 % of the elastic energy of the loop's shear
    assert w_fwd >= -scale and w_back >= -scale, (w_fwd, w_back)
