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

Fibre modulus in the matrix (``k_mode``): ``K_TANGENT`` the consistent ``Et`` of the return
map; ``K_ELASTIC`` the initial ``E``; ``K_SECANT`` the incremental secant from the committed
state, ``(sigma - sigma_n) / (eps - eps_n)`` with ``sigma_n = E (eps_n - eps_p_n)``
(``E`` where ``eps = eps_n``): between ``E H / (E + H)`` and ``E`` for this law, the fixed
point's modulus for a fibre that yields within the step (see :func:`fibre_modulus`).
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
#: fibre modulus of the element matrix (module docstring)
K_TANGENT, K_ELASTIC, K_SECANT = 0, 1, 2


@numba.njit(cache=True)
def fibre_modulus(k_mode, E, Et, sig, eps, eps_c, eps_p_c):
    """Fibre modulus of the matrix for ``k_mode`` (module docstring): ``Et`` (consistent),
    ``E`` (initial) or the incremental secant ``(sig - E (eps_c - eps_p_c)) / (eps - eps_c)``
    from the committed strain ``eps_c`` and plastic strain ``eps_p_c``."""
    if k_mode == K_TANGENT:
        return Et
    if k_mode == K_ELASTIC:
        return E
    de = eps - eps_c
    if de == 0.0:
        return E
    return (sig - E * (eps_c - eps_p_c)) / de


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
def beam_elements(X, q, eps_c, eps_p_c, p_c, fib_y, fib_z, fib_A, E, fy, H, kGA, GJ, EI,
                  timoshenko, want_K, k_mode, F, K, eps_t, eps_p_t, p_t, out):
    """Internal forces ``F`` (n, 12), tangents ``K`` (n, 12, 12), trial state, outputs.

    ``X`` (n, 2, 3) node coordinates; ``q`` (n, 12) global dofs; committed fibre state
    ``eps_c, eps_p_c, p_c`` (n, 2, n_fibres: strain, plastic strain, cumulated plastic
    strain) -> trial ``eps_t, eps_p_t, p_t``; ``k_mode`` the fibre modulus of ``K`` (module
    docstring); ``out`` (n, N_OUT):
    axial force N (mean over Gauss points), area-weighted mean fibre plastic strain,
    elastic energy (J), largest |fibre strain|. With ``B_g`` the rows (eps, kappa_3,
    kappa_psi) at Gauss point g and ``S_g = sum_f A_f sigma_f (1, -y_f, -z_f)``:
    ``F = T^T [sum_g (L/2) B_g^T S_g + L kGA gamma . dgamma + L GJ phi' dphi']``.
    Scalar loops and work arrays allocated once (no temporaries per element or fibre).
    """
    n = X.shape[0]
    nf = fib_A.size
    Aall = fib_A.sum()
    ql = np.empty(12)
    b_eps = np.zeros(12)
    b_chi2 = np.zeros(12)
    b_chi3 = np.zeros(12)
    b_dth3 = np.zeros(12)
    b_dpsi = np.zeros(12)
    b_tw = np.zeros(12)
    B = np.empty((3, 12))
    DB = np.empty((3, 12))
    D = np.empty((3, 3))
    fl = np.empty(12)
    Kl = np.empty((12, 12))
    KR = np.empty((12, 12))
    for e in range(n):
        R, L = frame(X[e, 0], X[e, 1])
        for blk in range(4):
            for i in range(3):
                ql[3 * blk + i] = (R[i, 0] * q[e, 3 * blk] + R[i, 1] * q[e, 3 * blk + 1]
                                   + R[i, 2] * q[e, 3 * blk + 2])
        Phi = 12.0 * EI / (kGA * L * L) if timoshenko else 0.0
        mu = 1.0 / (1.0 + Phi)
        iL = 1.0 / L
        # generalised-strain rows (local dofs; module docstring)
        b_eps[0], b_eps[3] = -iL, iL
        b_chi2[1], b_chi2[4], b_chi2[8], b_chi2[11] = -iL, iL, -0.5, -0.5  # w=u2, theta3
        b_chi3[2], b_chi3[5], b_chi3[7], b_chi3[10] = -iL, iL, 0.5, 0.5  # w=u3, psi=-theta2
        b_dth3[8], b_dth3[11] = -iL, iL
        b_dpsi[7], b_dpsi[10] = iL, -iL
        b_tw[6], b_tw[9] = -iL, iL
        chi2 = 0.0
        chi3 = 0.0
        tw = 0.0
        for i in range(12):
            chi2 += b_chi2[i] * ql[i]
            chi3 += b_chi3[i] * ql[i]
            tw += b_tw[i] * ql[i]
        fl[:] = 0.0
        if want_K:
            Kl[:, :] = 0.0
        W = 0.0
        Nsum = 0.0
        epsp_sum = 0.0
        emax = 0.0
        w = 0.5 * L
        for g in range(2):
            c = 6.0 * mu * GAUSS_S[g] * iL
            g0 = 0.0
            g1 = 0.0
            g2 = 0.0
            for i in range(12):
                B[0, i] = b_eps[i]
                B[1, i] = b_dth3[i] - c * b_chi2[i]
                B[2, i] = b_dpsi[i] - c * b_chi3[i]
                g0 += B[0, i] * ql[i]
                g1 += B[1, i] * ql[i]
                g2 += B[2, i] * ql[i]
            S0 = 0.0
            S1 = 0.0
            S2 = 0.0
            D00 = D01 = D02 = D11 = D12 = D22 = 0.0
            for f in range(nf):
                ay = -fib_y[f]
                az = -fib_z[f]
                eps_f = g0 + ay * g1 + az * g2
                sig, Et, ep, pp = return_map(eps_f, eps_p_c[e, g, f], p_c[e, g, f], E, fy, H)
                eps_t[e, g, f] = eps_f
                eps_p_t[e, g, f] = ep
                p_t[e, g, f] = pp
                Af = fib_A[f]
                s = Af * sig
                S0 += s
                S1 += s * ay
                S2 += s * az
                if want_K:
                    k = Af * fibre_modulus(k_mode, E, Et, sig, eps_f, eps_c[e, g, f],
                                           eps_p_c[e, g, f])
                    D00 += k
                    D01 += k * ay
                    D02 += k * az
                    D11 += k * ay * ay
                    D12 += k * ay * az
                    D22 += k * az * az
                W += w * s * sig / (2.0 * E)
                epsp_sum += Af * ep
                emax = max(emax, abs(eps_f))
            Nsum += S0
            for i in range(12):
                fl[i] += w * (B[0, i] * S0 + B[1, i] * S1 + B[2, i] * S2)
            if want_K:
                D[0, 0], D[0, 1], D[0, 2] = D00, D01, D02
                D[1, 0], D[1, 1], D[1, 2] = D01, D11, D12
                D[2, 0], D[2, 1], D[2, 2] = D02, D12, D22
                for a in range(3):
                    for j in range(12):
                        DB[a, j] = D[a, 0] * B[0, j] + D[a, 1] * B[1, j] + D[a, 2] * B[2, j]
                for i in range(12):
                    for j in range(12):
                        Kl[i, j] += w * (B[0, i] * DB[0, j] + B[1, i] * DB[1, j]
                                         + B[2, i] * DB[2, j])
        # elastic shear (constant, gamma = mu Phi chi) and torsion
        g2s = mu * Phi * chi2
        g3s = mu * Phi * chi3
        cs = L * kGA * mu * Phi
        ct = L * GJ * tw
        for i in range(12):
            fl[i] += cs * (g2s * b_chi2[i] + g3s * b_chi3[i]) + ct * b_tw[i]
        W += 0.5 * L * (kGA * (g2s * g2s + g3s * g3s) + GJ * tw * tw)
        if want_K:
            ck = L * kGA * (mu * Phi) ** 2
            cg = L * GJ
            for i in range(12):
                for j in range(12):
                    Kl[i, j] += (ck * (b_chi2[i] * b_chi2[j] + b_chi3[i] * b_chi3[j])
                                 + cg * b_tw[i] * b_tw[j])
        # back to global axes: f = T^T fl, K = T^T Kl T, T = diag(R, R, R, R)
        for blk in range(4):
            for i in range(3):
                F[e, 3 * blk + i] = (R[0, i] * fl[3 * blk] + R[1, i] * fl[3 * blk + 1]
                                     + R[2, i] * fl[3 * blk + 2])
        if want_K:
            for i in range(12):  # KR = Kl T
                for bj in range(4):
                    for j in range(3):
                        KR[i, 3 * bj + j] = (Kl[i, 3 * bj] * R[0, j] + Kl[i, 3 * bj + 1] * R[1, j]
                                             + Kl[i, 3 * bj + 2] * R[2, j])
            for bi in range(4):  # K = T^T KR
                for i in range(3):
                    for j in range(12):
                        K[e, 3 * bi + i, j] = (R[0, i] * KR[3 * bi, j] + R[1, i] * KR[3 * bi + 1, j]
                                               + R[2, i] * KR[3 * bi + 2, j])
        out[e, OUT_N] = 0.5 * Nsum
        out[e, OUT_EPS_P] = epsp_sum / (2.0 * Aall)
        out[e, OUT_W_EL] = W
        out[e, OUT_EPS_MAX] = emax


@numba.njit(cache=True)
def truss_elements(X, q, eps_c, eps_p_c, p_c, A, E, fy, H, want_K, k_mode, F, K, eps_t,
                   eps_p_t, p_t, out):
    """Bar elements: ``F`` (n, 6), ``K`` (n, 6, 6), state (n, 1, 1), ``out`` (n, N_OUT).

    ``eps = e1 . (u_b - u_a) / L``, ``N = A sigma(eps)``, ``F = N [-e1, e1]``,
    ``K = A E_k / L [[e1 e1, -e1 e1], [-e1 e1, e1 e1]]`` (``E_k``: :func:`fibre_modulus`).
    """
    n = X.shape[0]
    for e in range(n):
        d = X[e, 1] - X[e, 0]
        L = np.sqrt(d @ d)
        e1 = d / L
        eps = e1 @ (q[e, 3:6] - q[e, 0:3]) / L
        sig, Et, ep, pp = return_map(eps, eps_p_c[e, 0, 0], p_c[e, 0, 0], E, fy, H)
        eps_t[e, 0, 0] = eps
        eps_p_t[e, 0, 0] = ep
        p_t[e, 0, 0] = pp
        N = A * sig
        F[e, 0:3] = -N * e1
        F[e, 3:6] = N * e1
        if want_K:
            c = A * fibre_modulus(k_mode, E, Et, sig, eps, eps_c[e, 0, 0], eps_p_c[e, 0, 0]) / L
            for i in range(3):
                for j in range(3):
                    k = c * e1[i] * e1[j]
                    K[e, i, j] = k
                    K[e, 3 + i, 3 + j] = k
                    K[e, i, 3 + j] = -k
                    K[e, 3 + i, j] = -k
        out[e, OUT_N] = N
        out[e, OUT_EPS_P] = ep
        out[e, OUT_W_EL] = L * A * sig * sig / (2.0 * E)
        out[e, OUT_EPS_MAX] = abs(eps)
