"""Array layouts shared by the kernel and its callers (one place, documented).

Conventions (architecture spec): SI units, tension positive, symmetric tensors as
Mandel 6-vectors ``[xx, yy, zz, sqrt2*yz, sqrt2*xz, sqrt2*xy]`` in kernels, state arrays
shaped ``(points, components)`` with points ordered cell by cell.

State per point (continuum spec §3), committed only when a load step converges:
"""

from __future__ import annotations

SQRT2 = 2.0**0.5

# --- state columns -------------------------------------------------------------------
D = 0  #: scalar damage
I_MAX = 1  #: max over time of tr(eps_f) (eq. 4.69)
EPS_F = slice(2, 8)  #: crack strain eps_f = D eps (eq. 4.65), Mandel
SIG_F = slice(8, 14)  #: crack stress sigma_f (eq. 4.66-4.67), Mandel
EPS_FP = slice(14, 20)  #: frictional sliding strain eps_f'p (eq. 4.75-4.80), Mandel
SIG = slice(20, 26)  #: total stress sigma = sigma_m + sigma_f (eq. 4.37), Mandel
EPS = slice(26, 32)  #: total strain, Mandel
W_EXT = 32  #: cumulative external work per volume (trapezoid)
W_D = 33  #: cumulative damage dissipation per volume
W_MU = 34  #: cumulative friction dissipation per volume
NSTATE = 35

STATE_NAMES: dict[str, int | slice] = {
    "D": D, "I_max": I_MAX, "eps_f": EPS_F, "sig_f": SIG_F, "eps_fp": EPS_FP,
    "sig": SIG, "eps": EPS, "w_ext": W_EXT, "w_D": W_D, "w_mu": W_MU,
}

# --- per-point material properties (columns of the props array) ----------------------
P_E = 0
P_NU = 1
P_EPS0 = 2
P_B0 = 3
P_K0 = 4
P_ALPHA0 = 5
P_MU0 = 6
P_DMAX = 7
P_FORMULATION = 8  #: 0 mazars, 1 dissipation, 2 consolidation (as float)
P_CLOSURE = 9  #: 1.0 on, 0.0 off
P_FRICTION = 10  #: 1.0 on, 0.0 off
#: closure reference floor in units of eps0: r = max(I_max, floor * eps0) (eq. 4.70);
#: 0.0 (a zero-initialised props array) means the spec's 1e-3 (kernel.R_FLOOR)
P_CLOSURE_FLOOR = 11
#: 1.0: friction cone mirrored on open cracks, q <= mu0 |tr sig_f| (option beyond the spec)
P_OPEN_CAP = 12
NPROPS = 13

FORMULATIONS = ("mazars", "dissipation", "consolidation")

# --- status codes returned per point ------------------------------------------------
OK = 0
FAILED = 1  #: non-finite input or result, or local iteration failure
