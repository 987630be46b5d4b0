"""Closed-form spectral helpers for symmetric 3x3 tensors in Mandel notation (Numba).

Only first derivatives of isotropic spectral functions enter the consistent tangent of the law
(continuum spec §4): the gradient of ``1/2 sum f(e_i)`` is ``sum f'(e_i) P_i``, and for
``f(e) = <e>^2`` it is ``<eps>_+`` itself, which is well defined at repeated principal values.
``<t>_+`` / ``<t>_-`` are built from Sylvester projectors
``P_i = (t - e_j 1)(t - e_k 1) / ((e_i - e_j)(e_i - e_k))`` applied only to a principal value
that is separated in sign from the other two, so the denominator never vanishes: repeated
principal values on the same side of zero need no special case (no perturbation, no limit).
Eigenvalues come from the trigonometric formula (Smith 1961); LAPACK (np.linalg.eigh) would
cost ~1 us per point in Numba, ten times the whole budget of an update.
"""

from __future__ import annotations

import math

import numba

SQRT2 = math.sqrt(2.0)
INV_SQRT2 = 1.0 / SQRT2


@numba.njit(cache=True, inline="always")
def eigvals(m):
    """Principal values ``e1 >= e2 >= e3`` of the Mandel 6-vector ``m`` (trigonometric form)."""
    q = (m[0] + m[1] + m[2]) / 3.0
    a00 = m[0] - q
    a11 = m[1] - q
    a22 = m[2] - q
    a12 = m[3] * INV_SQRT2
    a02 = m[4] * INV_SQRT2
    a01 = m[5] * INV_SQRT2
    p2 = (a00 * a00 + a11 * a11 + a22 * a22 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)) / 6.0
    if p2 <= 1e-300 or p2 <= (1e-32 * q * q):
        return q, q, q
    p = math.sqrt(p2)
    b00 = a00 / p
    b11 = a11 / p
    b22 = a22 / p
    b01 = a01 / p
    b02 = a02 / p
    b12 = a12 / p
    detb = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
            + b02 * (b01 * b12 - b11 * b02))
    r = 0.5 * detb
    if r <= -1.0:
        phi = math.pi / 3.0
    elif r >= 1.0:
        phi = 0.0
    else:
        phi = math.acos(r) / 3.0
    e1 = q + 2.0 * p * math.cos(phi)
    e3 = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    e2 = 3.0 * q - e1 - e3
    # keep the order exact under round-off
    if e2 > e1:
        e1, e2 = e2, e1
    if e3 > e2:
        e2, e3 = e3, e2
    if e2 > e1:
        e1, e2 = e2, e1
    return e1, e2, e3


@numba.njit(cache=True, inline="always")
def square(m, out):
    """``out = m . m`` (matrix square of a symmetric tensor), Mandel in and out."""
    a00 = m[0]
    a11 = m[1]
    a22 = m[2]
    a12 = m[3] * INV_SQRT2
    a02 = m[4] * INV_SQRT2
    a01 = m[5] * INV_SQRT2
    out[0] = a00 * a00 + a01 * a01 + a02 * a02
    out[1] = a01 * a01 + a11 * a11 + a12 * a12
    out[2] = a02 * a02 + a12 * a12 + a22 * a22
    out[3] = SQRT2 * (a01 * a02 + a11 * a12 + a12 * a22)
    out[4] = SQRT2 * (a00 * a02 + a01 * a12 + a02 * a22)
    out[5] = SQRT2 * (a00 * a01 + a01 * a11 + a02 * a12)


@numba.njit(cache=True, inline="always")
def add_projector(m, m2, ei, ej, ek, c, out):
    """``out += c * P_i`` with ``P_i = (m - ej)(m - ek)/((ei - ej)(ei - ek))`` (Sylvester)."""
    f = c / ((ei - ej) * (ei - ek))
    s = ej + ek
    pr = ej * ek
    for a in range(6):
        out[a] += f * (m2[a] - s * m[a])
    for a in range(3):
        out[a] += f * pr


@numba.njit(cache=True, inline="always")
def positive_part(m, m2, e1, e2, e3, sgn, out):
    """``out = <m>_+`` (``sgn = 1``) or ``<m>_-`` (``sgn = -1``) from sorted principal values.

    ``m2 = m.m``. Returns ``sum <e_i>_(+/-)^2``. Each branch only divides by gaps between
    principal values of opposite sign (never zero).
    """
    for a in range(6):
        out[a] = 0.0
    if sgn < 0:  # <m>_- of (e1 >= e2 >= e3) is -<-m>_+ : reorder so "kept" values come first
        f1, f2, f3 = -e3, -e2, -e1
    else:
        f1, f2, f3 = e1, e2, e3
    # f1 >= f2 >= f3 are the principal values of sgn*m; keep those > 0
    if f1 <= 0.0:
        return 0.0
    if f3 > 0.0:  # all kept: <m> = m
        for a in range(6):
            out[a] = m[a]
        return f1 * f1 + f2 * f2 + f3 * f3
    # projectors are polynomials of m (not sgn*m): principal value of m is sgn*f
    if f2 <= 0.0:  # only f1 kept: out = sgn * f1 * P1 (as tensor of m), P1 of value sgn*f1
        add_projector(m, m2, sgn * f1, sgn * f2, sgn * f3, sgn * f1, out)
        return f1 * f1
    # f1, f2 kept, f3 not: <sgn m>_+ = sgn m - f3 P3  ->  out = m - sgn f3 P3
    for a in range(6):
        out[a] = m[a]
    add_projector(m, m2, sgn * f3, sgn * f1, sgn * f2, -sgn * f3, out)
    return f1 * f1 + f2 * f2
