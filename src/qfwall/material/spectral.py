"""Closed-form spectral helpers for symmetric 3x3 tensors in Mandel notation (Numba).

Only first derivatives of isotropic spectral functions enter the consistent tangent of the law
(continuum spec §4): the gradient of ``1/2 sum f(e_i)`` is ``sum f'(e_i) P_i``, and for
``f(e) = <e>^2`` it is ``<eps>_+`` itself, which is well defined at repeated principal values.
``<t>_+`` / ``<t>_-`` are built from Sylvester projectors
``P_i = (t - e_j 1)(t - e_k 1) / ((e_i - e_j)(e_i - e_k))`` applied only to a principal value
that is separated in sign from the other two, so the denominator never vanishes: repeated
principal values on the same side of zero need no special case (no perturbation, no limit).
Numba's per-file cache stamps miss edits of this module (it is inlined into the kernel):
:mod:`qfwall.material.jitcache` stamps every cached function with the whole package.
Eigenvalues: hybrid closed form (:func:`eigvals`); LAPACK (np.linalg.eigh) would cost ~1 us
per point in Numba, several times the whole budget of an update.
"""

from __future__ import annotations

import math

import numba

from qfwall.material import jitcache  # noqa: F401  (cache stamp over this package: first)

SQRT2 = math.sqrt(2.0)
#: LLVM fast-math flags that keep NaN/inf semantics (the kernel flags non-finite results).
#: Not "reassoc": with it the machine code numba runs right after compiling differs in the
#: last bits from the same function loaded from its on-disk cache (2000 points x 39 steps:
#: different SHA-1 of sigma/tangent/state between a fresh and a cached run; without it they
#: are identical). The wall's Newton amplifies those bits: the Quick start on a fresh clone
#: took 74 steps and 12 min 42 s, the same commit with a warm cache 56 steps and 8 min 40 s
#: (session 5/6). Cost: 0.695 against 0.667 us per point (+4 % on the kernel).
FASTMATH = {"nsz", "arcp", "contract", "afn"}
INV_SQRT2 = 1.0 / SQRT2


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def eigvals(m):
    """Principal values ``e1 >= e2 >= e3`` of the Mandel 6-vector ``m``.

    Hybrid method (as Kopp 2008): the trigonometric formula (Smith 1961) locates the
    best-isolated principal value; its direction comes from a cross product of two rows of the
    shifted deviator, its value from the Rayleigh quotient, and the other two from the 2x2
    block on the orthogonal plane (stable closed form). Unlike the plain trigonometric
    formula, whose nearly repeated pair is off by ~1e-8 relative (acos near +-1), every value
    is accurate to round-off of ``|m|``: uniaxial states (two equal lateral strains) matter.
    """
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
    ip = 1.0 / p
    b00 = a00 * ip
    b11 = a11 * ip
    b22 = a22 * ip
    b01 = a01 * ip
    b02 = a02 * ip
    b12 = a12 * ip
    detb = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
            + b02 * (b01 * b12 - b11 * b02))
    r = 0.5 * detb
    # isolated value of the scaled deviator (eigenvalues 2 cos(phi + 2k pi/3)): the largest
    # if r >= 0, else the smallest; 2 cos(acos(r)/3) is evaluated as the root of
    # t^3 - 3 t - 2 r = 0 in [1, 2] (Newton from t = 2, monotone) to avoid acos/cos
    ra = abs(r)
    if ra >= 1.0:
        t = 2.0
    else:
        t = 2.0
        for _ in range(60):
            f = t * t * t - 3.0 * t - 2.0 * ra
            d = 3.0 * t * t - 3.0
            if d <= 0.0:
                break
            dt = f / d
            t -= dt
            if dt <= 1e-10 * t:  # the Rayleigh quotient below squares the error
                break
        if t < 1.0:
            t = 1.0
    lam = t if r >= 0.0 else -t
    # rows of (b - lam 1); its null vector by the largest cross product
    r00 = b00 - lam
    r11 = b11 - lam
    r22 = b22 - lam
    c0x = b01 * b12 - b02 * r11  # row0 x row1
    c0y = b02 * b01 - r00 * b12
    c0z = r00 * r11 - b01 * b01
    c1x = b01 * r22 - b02 * b12  # row0 x row2
    c1y = b02 * b02 - r00 * r22
    c1z = r00 * b12 - b01 * b02
    c2x = r11 * r22 - b12 * b12  # row1 x row2
    c2y = b12 * b02 - b01 * r22
    c2z = b01 * b12 - r11 * b02
    n0 = c0x * c0x + c0y * c0y + c0z * c0z
    n1 = c1x * c1x + c1y * c1y + c1z * c1z
    n2 = c2x * c2x + c2y * c2y + c2z * c2z
    if n0 >= n1 and n0 >= n2:
        vx, vy, vz, nn = c0x, c0y, c0z, n0
    elif n1 >= n2:
        vx, vy, vz, nn = c1x, c1y, c1z, n1
    else:
        vx, vy, vz, nn = c2x, c2y, c2z, n2
    inv = 1.0 / math.sqrt(nn)
    vx *= inv
    vy *= inv
    vz *= inv
    # an orthonormal pair (u, w) spanning the plane orthogonal to v
    if abs(vx) > abs(vz):
        ux, uy, uz = -vy, vx, 0.0
    else:
        ux, uy, uz = 0.0, -vz, vy
    inv = 1.0 / math.sqrt(ux * ux + uy * uy + uz * uz)
    ux *= inv
    uy *= inv
    uz *= inv
    wx = vy * uz - vz * uy
    wy = vz * ux - vx * uz
    wz = vx * uy - vy * ux
    # Rayleigh quotient and 2x2 block of the (unscaled) deviator a
    avx = a00 * vx + a01 * vy + a02 * vz
    avy = a01 * vx + a11 * vy + a12 * vz
    avz = a02 * vx + a12 * vy + a22 * vz
    ev = vx * avx + vy * avy + vz * avz
    aux = a00 * ux + a01 * uy + a02 * uz
    auy = a01 * ux + a11 * uy + a12 * uz
    auz = a02 * ux + a12 * uy + a22 * uz
    awx = a00 * wx + a01 * wy + a02 * wz
    awy = a01 * wx + a11 * wy + a12 * wz
    awz = a02 * wx + a12 * wy + a22 * wz
    buu = ux * aux + uy * auy + uz * auz
    bww = wx * awx + wy * awy + wz * awz
    buw = ux * awx + uy * awy + uz * awz
    mid = 0.5 * (buu + bww)
    rad = math.sqrt(0.25 * (buu - bww) ** 2 + buw * buw)
    e1 = q + ev
    e2 = q + mid + rad
    e3 = q + mid - rad
    # sort descending
    if e2 > e1:
        e1, e2 = e2, e1
    if e3 > e2:
        e2, e3 = e3, e2
    if e2 > e1:
        e1, e2 = e2, e1
    return e1, e2, e3


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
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


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def add_projector(m, m2, ei, ej, ek, c, out):
    """``out += c * P_i`` with ``P_i = (m - ej)(m - ek)/((ei - ej)(ei - ek))`` (Sylvester)."""
    f = c / ((ei - ej) * (ei - ek))
    s = ej + ek
    pr = ej * ek
    for a in range(6):
        out[a] += f * (m2[a] - s * m[a])
    for a in range(3):
        out[a] += f * pr


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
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


@numba.njit(cache=True, inline="always", error_model="numpy", fastmath=FASTMATH)
def negative_part_iso(m, m2, e1, e2, e3, t, s1, s2, s3, out):
    """``out = <t>_-`` for ``t`` coaxial with ``m`` with principal values ``s1 >= s2 >= s3``
    paired with ``e1 >= e2 >= e3`` of ``m`` (e.g. ``t = C : m``), using the projectors of
    ``m`` (``m2 = m.m``): no second square. Returns ``sum <s_i>_-^2``."""
    for a in range(6):
        out[a] = 0.0
    if s3 >= 0.0:
        return 0.0
    if s1 < 0.0:
        for a in range(6):
            out[a] = t[a]
        return s1 * s1 + s2 * s2 + s3 * s3
    if s2 >= 0.0:  # only s3 < 0 (then e3 < e2 <= e1)
        add_projector(m, m2, e3, e1, e2, s3, out)
        return s3 * s3
    # s2, s3 < 0 <= s1: <t>_- = t - s1 P1 (e1 > e2 >= e3)
    for a in range(6):
        out[a] = t[a]
    add_projector(m, m2, e1, e2, e3, -s1, out)
    return s2 * s2 + s3 * s3
