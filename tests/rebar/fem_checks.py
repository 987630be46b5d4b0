"""Rebar through the fem room's own Newton (qfwall.cases.run.run_case, [rebar] section):
run in-process by test_rebar_fem.py and under ``mpirun -n 2`` by its mpi test."""

from __future__ import annotations

import sys

import numpy as np
from mpi4py import MPI

import qfwall.rebar.case  # noqa: F401  (registers the [rebar] section)
from qfwall.cases.run import resolve_case, run_case
from qfwall.rebar.section import shear_factor_circle
from qfwall.rebar.steel import Steel

D = 0.012
ST = Steel()
A = np.pi * D**2 / 4
EI = ST.E * np.pi * D**4 / 64
KGA = shear_factor_circle(ST.nu) * ST.G * A
TIP = [1.0, 0.1, 0.1]


def box_case(element: str, force: list, history: list, increment: float) -> dict:
    """A very soft elastic hex block 1 x 0.2 x 0.2 m (E_c = 1e-3 Pa), clamped at x = 0, with
    one bar along the mesh edges of its axis (y = z = 0.1), a point force at the bar tip."""
    return resolve_case({
        "mesh": {"kind": "box", "length": [1.0, 0.2, 0.2], "size": 0.1, "cell": "hexahedron"},
        "materials": {"soft": {"E": 1e-3, "nu": 0.2, "elastic": True, "B0": 1.0}},
        "dirichlet": [{"boundary": "xmin", "components": [0, 1, 2]}],
        "point_forces": [{"point": TIP, "force": force}],
        "monitors": [{"name": "u_tip_x", "point": TIP, "component": 0},
                     {"name": "u_tip_y", "point": TIP, "component": 1}],
        "loading": {"history": history, "increment": increment, "max_increment": increment,
                    "reaction_boundary": "xmin"},
        "solver": {"rtol": 1e-10, "atol": 1e-7},  # N; round-off floor ~1e-9 N
        "output": {"fields": False, "png": False, "checkpoint_every": 0},
        "rebar": {"element": element, "fixed_rotations": [[0.0, 0.1, 0.1]],
                  "families": {"bar": {"segments": [[0.0, 0.1, 0.1, 1.0, 0.1, 0.1]],
                                       "diameter": D}}},
    })


def check_fem_cantilever() -> None:
    """Tip deflection through the fem Newton vs P L^3/3EI + P L/kGA (rel. 1e-6)."""
    for element, shear in (("timoshenko", True), ("euler_bernoulli", False)):
        P = 20.0
        drv = run_case(box_case(element, [0.0, P, 0.0], [0.0, 1.0], 1.0), None)
        row = drv.rows[-1]
        w = P / (3 * EI) + (P / KGA if shear else 0.0)
        assert abs(row["u_tip_y"] / w - 1) < 1e-6, (element, row["u_tip_y"], w)
        assert abs(row["w_steel_elastic"] / (0.5 * P * row["u_tip_y"]) - 1) < 1e-6


def check_fem_cyclic_bar() -> None:
    """Bar pulled and pushed beyond yield through the fem Newton (force control): tip
    displacement / L vs the hardening law at every step; dissipation > 0."""
    F = 620e6 * A  # load factor 1 -> 620 MPa
    for element in ("truss", "timoshenko"):
        drv = run_case(box_case(element, [F, 0.0, 0.0], [0.0, 1.0, -1.0, 1.0], 0.25), None)
        eps_p, p = 0.0, 0.0
        for row in drv.rows[1:]:
            s = row["load_factor"] * 620e6
            sy = ST.fy + ST.H * p
            if abs(s) > sy:
                dp = (abs(s) - sy) / ST.H
                p += dp
                eps_p += np.sign(s) * dp
            e = s / ST.E + eps_p
            assert abs(row["u_tip_x"] - e) < 1e-8 * max(abs(e), 1e-3), (element, s, row)
        assert drv.rows[-1]["w_steel_dissipation"] > 0
        assert abs(drv.rows[-1]["w_steel_dissipation"] / (ST.fy * p * A) - 1) < 1e-8


CHECKS = {f.__name__: f for f in (check_fem_cantilever, check_fem_cyclic_bar)}

if __name__ == "__main__":
    for name in sys.argv[1:] or list(CHECKS):
        CHECKS[name]()
        if MPI.COMM_WORLD.rank == 0:
            print(f"{name}: ok", flush=True)
