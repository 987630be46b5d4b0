"""Numba element routines of the rebars, vectorised over elements.

Beam: 2-node 3D beam, 6 dofs per node, small strains (no corotation). Element dof order
``[u_a(3), u_b(3), theta_a(3), theta_b(3)]`` in global axes (translations first, so a
truss uses the first 6 only). Local axes: ``e1`` along the element, ``e2``/``e3`` from the
global axis least aligned with ``e1`` (any choice is valid for a circular section).

Shear locking is avoided by **exact (interdependent) interpolation** (IIE, e.g.
Friedman & Kosmatka 1993): the shape functions are the homogeneous solution of the
elastic Timoshenko beam (cubic w, quadratic theta) with ``Phi = 12 EI / (kappa G A L^2)``.
Per bending plane with ``chi = (w_b - w_a)/L - (theta_a + theta_b)/2`` this gives::

    gamma = mu Phi chi,                            mu = 1 / (1 + Phi)   (constant)
    kappa(s) = (theta_b - theta_a)/L - 6 mu s chi / L,     s in [-1, 1]  (linear)

Curvatures and the axial strain are integrated over the fibre section at 2 Gauss points
(exact for the elastic element, whose stiffness is then the exact Timoshenko matrix, so
nodal deflections match beam theory whatever the number of elements); shear (elastic,
``kappa G A``) and torsion (elastic, ``G J``) are constant. ``Phi`` is the elastic one and
stays fixed under plasticity (a displacement-based element with fixed shape functions,
hence a consistent tangent). The Euler-Bernoulli option is ``Phi = 0``: Hermite cubics,
``gamma = 0`` identically. Fibre strain ``eps_f = eps - y kappa_3 - z kappa_psi`` with
``kappa_3 = d theta_3/dx`` and ``kappa_psi = -d theta_2/dx``.

Truss: axial strain ``e1 . (u_b - u_a)/L`` on a one-fibre section, one point.
"""

from __future__ import annotations

import numba
import numpy as np

from .steel import return_map

GAUSS_S = (-1.0 / np.sqrt(3.0), 1.0 / np.sqrt(3.0))
N_GP_BEAM = 2
N_GP_TRUSS = 1
#: columns of the per-element output array
OUT_N, OUT_EPS_P, OUT_W_EL, OUT_EPS_MAX = 0, 1, 2, 3
N_OUT = 4


@numba.njit(cache=True)
def frame(xa: np.ndarray, xb: np.ndarray):
    """Rotation ``R`` (rows e1, e2, e3) and length of the element from node ``a`` to ``b``."""
    d = xb - xa
    L = np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    e1 = d / L
    k = np.argmin(np.abs(e1))
    ref = np.zeros(3)
    ref[k] = 1.0
    e2 = ref - (ref @ e1) * e1
    e2 /= np.sqrt(e2 @ e2)
    e3 = np.cross(e1, e2)
    R = np.empty((3, 3))
    R[0], R[1], R[2] = e1, e2, e3
    return R, L


@numba.njit(cache=True)
def beam_elements(X, q, eps_p_c, p_c, fib_y, fib_z, fib_A, E, fy, H, kGA, GJ, EI,
                  timoshenko, want_K, F, K, eps_p_t, p_t, out):
    """Internal forces ``F`` (n, 12), tangents ``K`` (n, 12, 12), trial state, outputs.

    ``X`` (n, 2, 3) node coordinates; ``q`` (n, 12) global dofs; committed fibre state
    ``eps_p_c, p_c`` (n, 2, n_fibres) -> trial ``eps_p_t, p_t``; ``out`` (n, N_OUT):
    axial force N (mean over Gauss points), area-weighted mean fibre plastic strain,
    elastic energy (J), largest |fibre strain|. ``F = sum_g (L/2) B_g^T S_g + ...``.
    """
    n = X.shape[0]
    nf = fib_A.size
    Aall = fib_A.sum()
    for e in range(n):
        R, L = frame(X[e, 0], X[e, 1])
        ql = np.empty(12)
        for blk in range(4):
            ql[3 * blk:3 * blk + 3] = R @ q[e, 3 * blk:3 * blk + 3]
        Phi = 12.0 * EI / (kGA * L * L) if timoshenko else 0.0
        mu = 1.0 / (1.0 + Phi)
        # rows of the generalised-strain operators (local dofs)
        b_eps = np.zeros(12)
        b_eps[0], b_eps[3] = -1.0 / L, 1.0 / L
        b_chi2 = np.zeros(12)  # plane (e1, e2): w = u2, theta = theta3
        b_chi2[1], b_chi2[4], b_chi2[8], b_chi2[11] = -1.0 / L, 1.0 / L, -0.5, -0.5
        b_chi3 = np.zeros(12)  # plane (e1, e3): w = u3, psi = -theta2
        b_chi3[2], b_chi3[5], b_chi3[7], b_chi3[10] = -1.0 / L, 1.0 / L, 0.5, 0.5
        b_dth3 = np.zeros(12)
        b_dth3[8], b_dth3[11] = -1.0 / L, 1.0 / L
        b_dpsi = np.zeros(12)
        b_dpsi[7], b_dpsi[10] = 1.0 / L, -1.0 / L
        b_tw = np.zeros(12)
        b_tw[6], b_tw[9] = -1.0 / L, 1.0 / L
        chi2 = b_chi2 @ ql
        chi3 = b_chi3 @ ql
        fl = np.zeros(12)
        Kl = np.zeros((12, 12))
        W = 0.0
        Nsum = 0.0
        epsp_sum = 0.0
        emax = 0.0
        B = np.empty((3, 12))
        for g in range(2):
            s = GAUSS_S[g]
            B[0] = b_eps
            B[1] = b_dth3 - (6.0 * mu * s / L) * b_chi2
            B[2] = b_dpsi - (6.0 * mu * s / L) * b_chi3
            gen = B @ ql
            S = np.zeros(3)
            D = np.zeros((3, 3))
            for f in range(nf):
                a = np.array([1.0, -fib_y[f], -fib_z[f]])
                eps_f = a @ gen
                sig, Et, ep, pp = return_map(eps_f, eps_p_c[e, g, f], p_c[e, g, f], E, fy, H)
                eps_p_t[e, g, f] = ep
                p_t[e, g, f] = pp
                Af = fib_A[f]
                S += (Af * sig) * a
                if want_K:
                    D += (Af * Et) * np.outer(a, a)
                W += 0.5 * L * Af * sig * sig / (2.0 * E)
                epsp_sum += Af * ep
                emax = max(emax, abs(eps_f))
            Nsum += S[0]
            fl += (0.5 * L) * (B.T @ S)
            if want_K:
                Kl += (0.5 * L) * (B.T @ D @ B)
        # elastic shear (constant) and torsion
        g2 = mu * Phi * chi2
        g3 = mu * Phi * chi3
        tw = b_tw @ ql
        c = L * kGA * mu * Phi
        fl += c * g2 * b_chi2 + c * g3 * b_chi3 + L * GJ * tw * b_tw
        W += 0.5 * L * (kGA * (g2 * g2 + g3 * g3) + GJ * tw * tw)
        if want_K:
            cs = L * kGA * (mu * Phi) ** 2
            Kl += cs * (np.outer(b_chi2, b_chi2) + np.outer(b_chi3, b_chi3))
            Kl += (L * GJ) * np.outer(b_tw, b_tw)
        # back to global axes: f = T^T fl, K = T^T Kl T, T = diag(R, R, R, R)
        RT = np.ascontiguousarray(R.T)
        for bi in range(4):
            F[e, 3 * bi:3 * bi + 3] = RT @ fl[3 * bi:3 * bi + 3]
            if want_K:
                for bj in range(4):
                    blk = np.ascontiguousarray(Kl[3 * bi:3 * bi + 3, 3 * bj:3 * bj + 3])
                    K[e, 3 * bi:3 * bi + 3, 3 * bj:3 * bj + 3] = RT @ blk @ R
        out[e, OUT_N] = 0.5 * Nsum
        out[e, OUT_EPS_P] = epsp_sum / (2.0 * Aall)
        out[e, OUT_W_EL] = W
        out[e, OUT_EPS_MAX] = emax


@numba.njit(cache=True)
def truss_elements(X, q, eps_p_c, p_c, A, E, fy, H, want_K, F, K, eps_p_t, p_t, out):
    """Bar elements: ``F`` (n, 6), ``K`` (n, 6, 6), state (n, 1, 1), ``out`` (n, N_OUT).

    ``eps = e1 . (u_b - u_a) / L``, ``N = A sigma(eps)``, ``F = N [-e1, e1]``,
    ``K = A Et / L [[e1 e1, -e1 e1], [-e1 e1, e1 e1]]``.
    """
    n = X.shape[0]
    for e in range(n):
        d = X[e, 1] - X[e, 0]
        L = np.sqrt(d @ d)
        e1 = d / L
        eps = e1 @ (q[e, 3:6] - q[e, 0:3]) / L
        sig, Et, ep, pp = return_map(eps, eps_p_c[e, 0, 0], p_c[e, 0, 0], E, fy, H)
        eps_p_t[e, 0, 0] = ep
        p_t[e, 0, 0] = pp
        N = A * sig
        F[e, 0:3] = -N * e1
        F[e, 3:6] = N * e1
        if want_K:
            k = (A * Et / L) * np.outer(e1, e1)
            K[e, 0:3, 0:3] = k
            K[e, 3:6, 3:6] = k
            K[e, 0:3, 3:6] = -k
            K[e, 3:6, 0:3] = -k
        out[e, OUT_N] = N
        out[e, OUT_EPS_P] = ep
        out[e, OUT_W_EL] = L * A * sig * sig / (2.0 * E)
        out[e, OUT_EPS_MAX] = abs(eps)
