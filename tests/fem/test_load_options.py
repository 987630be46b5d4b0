"""Case options of loads and monitors: one-sided tractions (sign), monitor scale."""

from __future__ import annotations

import pytest
from one_hex_case import A_BAR, L_BAR, E, F, one_hex_case

from qfwall.cases.config import CaseError
from qfwall.cases.run import build_driver


def _case(tractions: list[dict], history: list[float], monitors: list[dict] | None = None,
          control: str = "load") -> dict:
    """One elastic hexahedron, rollers on xmin/ymin/zmin, tractions on xmax."""
    return one_hex_case(tractions, history, monitors,
                        {"control": control, "monitor": "u_end" if control == "indirect" else ""})


def _rows(case):
    d = build_driver(case, None)
    d.run()
    return {round(r["load_factor"], 12): r for r in d.rows}


def test_one_sided_tractions_act_for_their_sign_only():
    """sign = positive pulls with F for lambda > 0 only, sign = negative with 3F for lambda < 0
    only: u_end = lambda F L/(EA) for lambda > 0 and 3 lambda F L/(EA) for lambda < 0."""
    t = [{"boundary": "xmax", "traction": [F / A_BAR, 0, 0], "sign": "positive"},
         {"boundary": "xmax", "traction": [3 * F / A_BAR, 0, 0], "sign": "negative"}]
    rows = _rows(_case(t, [0.0, 1.0, 0.0, -1.0]))
    c = F * L_BAR / (E * A_BAR)
    assert rows[1.0]["u_end"] == pytest.approx(c, rel=1e-10)
    assert rows[-1.0]["u_end"] == pytest.approx(-3 * c, rel=1e-10)
    assert rows[0.5]["reaction"] == pytest.approx(-0.5 * F, rel=1e-10)
    assert rows[-1.0]["reaction"] == pytest.approx(3.0 * F, rel=1e-10)


def test_one_sided_tractions_under_indirect_control():
    """Indirect control uses d f_ext / d lambda of the active side: u_end = -3c gives
    lambda = -1 (negative side, 3F), u_end = c gives lambda = 1."""
    t = [{"boundary": "xmax", "traction": [F / A_BAR, 0, 0], "sign": "positive"},
         {"boundary": "xmax", "traction": [3 * F / A_BAR, 0, 0], "sign": "negative"}]
    c = F * L_BAR / (E * A_BAR)
    case = _case(t, [0.0, c, 0.0, -3 * c], control="indirect")
    case["loading"]["increment"] = c / 2
    d = build_driver(case, None)
    d.run()
    lam = {round(r["control"] / c, 9): r["load_factor"] for r in d.rows}
    assert lam[1.0] == pytest.approx(1.0, rel=1e-9)
    assert lam[-3.0] == pytest.approx(-1.0, rel=1e-9)


def test_monitor_scale_multiplies_the_value():
    """scale = -1 on the support reaction gives the applied force (global equilibrium)."""
    t = [{"boundary": "xmax", "traction": [F / A_BAR, 0, 0]}]
    mon = [{"name": "force", "kind": "reaction", "boundary": "xmin", "component": 0,
            "scale": -1.0},
           {"name": "u_mm", "point": [L_BAR, 0.04, 0.04], "scale": 1e3}]
    rows = _rows(_case(t, [0.0, 1.0], mon))
    assert rows[1.0]["force"] == pytest.approx(F, rel=1e-10)
    assert rows[1.0]["force"] == pytest.approx(-rows[1.0]["reaction"], rel=1e-12)
    assert rows[1.0]["u_mm"] == pytest.approx(1e3 * rows[1.0]["u_end"], rel=1e-12)


def test_bad_sign_names_the_key():
    with pytest.raises(CaseError, match="sign"):
        _case([{"boundary": "xmax", "traction": [1.0, 0, 0], "sign": "up"}], [0.0, 1.0])
