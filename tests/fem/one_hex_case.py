"""The one-hexahedron elastic bar shared by the load-option and coupling tests."""

from __future__ import annotations

from qfwall.cases.run import resolve_case

E, L_BAR, A_BAR, F = 30e9, 0.2, 0.04 * 0.04, 2.0e3


def one_hex_case(tractions: list[dict], history: list[float], monitors: list[dict] | None = None,
                 loading: dict | None = None, extra: dict | None = None) -> dict:
    """One elastic hexahedron, rollers on xmin/ymin/zmin, ``tractions``; monitor ``u_end`` at
    the far corner plus ``monitors``; ``loading`` keys added, ``extra`` top-level sections."""
    return resolve_case({
        "mesh": {"kind": "box", "length": [L_BAR, 0.04, 0.04], "size": 0.2},
        "materials": {"m": {"E": E, "nu": 0.2, "elastic": True, "B0": 1e-3}},
        "dirichlet": [{"boundary": "xmin", "components": [0]},
                      {"boundary": "ymin", "components": [1]},
                      {"boundary": "zmin", "components": [2]}],
        "tractions": tractions,
        "monitors": [{"name": "u_end", "point": [L_BAR, 0.04, 0.04]}] + (monitors or []),
        "loading": {"history": history, "increment": 0.5, "reaction_boundary": "xmin",
                    **(loading or {})},
        "output": {"fields": False, "png": False},
        **(extra or {}),
    })
