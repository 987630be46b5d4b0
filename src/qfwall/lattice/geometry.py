"""Contact geometry between particles (thesis §2.3.2.2): broad phase and the
intersection of two convex particle polygons, in Numba.

Broad phase: a grid of cell ``2 l_p`` over the centres, bounding-circle test (used by the
Verlet candidate list of :mod:`qfwall.lattice.detect`).
Narrow phase: intersection of the two convex particle polygons. The spec names the
O(n+m) algorithm of O'Rourke et al. (1982); here the Sutherland–Hodgman clip of one convex
polygon by the other is used instead (O(n m), n, m ~ 6): for such small polygons it is
as fast and has no degenerate-case logic to get wrong. Session 7, measured and reverted:
skipping the clip edges whose half-plane holds P's bounding disc (bitwise the same
polygon) did not change the contact linearisation's time (273 / 531 against 273 / 530 us
per call at 162 / 281 contacts): the test costs what the skipped vertex tests save.
From the intersection polygon: area ``S_r``, width ``L_c`` (longest segment = diameter of
the convex polygon, between two vertices), normal ``n`` perpendicular to it (oriented from
i to j), tangent ``t = (-n_y, n_x)``, application point ``C`` = centroid.
"""

from __future__ import annotations

import numba
import numpy as np

_BUF = 40  # vertex buffer of the clipped polygon (<= n + m vertices)


@numba.njit(cache=True)
def broad_phase(Xc: np.ndarray, radius: np.ndarray, active: np.ndarray, cell: float):
    """Candidate pairs (i < j) whose bounding circles overlap, via a uniform grid."""
    n = len(Xc)
    xmin = np.inf
    ymin = np.inf
    xmax = -np.inf
    ymax = -np.inf
    for i in range(n):
        if active[i]:
            xmin = min(xmin, Xc[i, 0])
            ymin = min(ymin, Xc[i, 1])
            xmax = max(xmax, Xc[i, 0])
            ymax = max(ymax, Xc[i, 1])
    # a diverging iterate may spread the particles far apart: keep the grid <= 4n cells
    while ((xmax - xmin) / cell + 1) * ((ymax - ymin) / cell + 1) > 4.0 * n + 16:
        cell *= 2.0
    nxc = int((xmax - xmin) / cell) + 1
    nyc = int((ymax - ymin) / cell) + 1
    ci = np.empty(n, np.int64)
    count = np.zeros(nxc * nyc + 1, np.int64)
    for i in range(n):
        if active[i]:
            cx = int((Xc[i, 0] - xmin) / cell)
            cy = int((Xc[i, 1] - ymin) / cell)
            ci[i] = cy * nxc + cx
            count[ci[i] + 1] += 1
        else:
            ci[i] = -1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    order = np.empty(start[-1], np.int64)
    for i in range(n):
        if ci[i] >= 0:
            order[fill[ci[i]]] = i
            fill[ci[i]] += 1
    cap = 8 * n + 16
    pi = np.empty(cap, np.int64)
    pj = np.empty(cap, np.int64)
    m = 0
    for i in range(n):
        if ci[i] < 0:
            continue
        cx = ci[i] % nxc
        cy = ci[i] // nxc
        for gy in range(max(cy - 1, 0), min(cy + 2, nyc)):
            for gx in range(max(cx - 1, 0), min(cx + 2, nxc)):
                c = gy * nxc + gx
                for q in range(start[c], start[c + 1]):
                    j = order[q]
                    if j <= i:
                        continue
                    dx = Xc[j, 0] - Xc[i, 0]
                    dy = Xc[j, 1] - Xc[i, 1]
                    r = radius[i] + radius[j]
                    if dx * dx + dy * dy < r * r:
                        if m == cap:
                            cap *= 2
                            pi2 = np.empty(cap, np.int64)
                            pj2 = np.empty(cap, np.int64)
                            pi2[:m] = pi[:m]
                            pj2[:m] = pj[:m]
                            pi = pi2
                            pj = pj2
                        pi[m] = i
                        pj[m] = j
                        m += 1
    return pi[:m], pj[:m]


@numba.njit(cache=True)
def _placed(X, u, verts, nverts, i, o, out):
    """Vertices of particle ``i`` at ``u``, relative to the current centre of particle ``o``
    (a local frame: see :func:`_geometry`)."""
    return _placed_cs(X, u, verts, nverts, i, o, np.cos(u[i, 2]), np.sin(u[i, 2]), out)


@numba.njit(cache=True)
def _placed_cs(X, u, verts, nverts, i, o, c, s, out):
    """:func:`_placed` with ``c, s = cos, sin`` of the rotation of ``i`` given."""
    ox = (X[i, 0] - X[o, 0]) + (u[i, 0] - u[o, 0])
    oy = (X[i, 1] - X[o, 1]) + (u[i, 1] - u[o, 1])
    for k in range(nverts[i]):
        vx = verts[i, k, 0]
        vy = verts[i, k, 1]
        out[k, 0] = ox + c * vx - s * vy
        out[k, 1] = oy + s * vx + c * vy
    return nverts[i]


@numba.njit(cache=True)
def clip_convex(P: np.ndarray, nP: int, Q: np.ndarray, nQ: int, out: np.ndarray) -> int:
    """Sutherland–Hodgman: ``P ∩ Q`` for convex CCW polygons; returns the vertex count."""
    return _clip_into(P, nP, Q, nQ, out, np.empty((_BUF, 2)))


@numba.njit(cache=True)
def _clip_into(P, nP, Q, nQ, out, buf) -> int:
    """:func:`clip_convex` with the scratch buffer ``buf`` given (it may be ``P``, which is
    then overwritten): the clipped polygon alternates between ``out`` and ``buf``, no
    allocation and no copy per edge (the contact linearisation clips ~5 M times per
    2500-particle tension test)."""
    src = P
    dst = out
    n = nP
    in_out = False  # the current polygon (src) is out
    for e in range(nQ):
        if n == 0:
            return 0
        ax = Q[e, 0]
        ay = Q[e, 1]
        bx = Q[(e + 1) % nQ, 0]
        by = Q[(e + 1) % nQ, 1]
        ex = bx - ax
        ey = by - ay
        m = 0
        for k in range(n):
            px = src[k, 0]
            py = src[k, 1]
            k1 = k + 1 if k + 1 < n else 0
            qx = src[k1, 0]
            qy = src[k1, 1]
            sp_ = ex * (py - ay) - ey * (px - ax)  # >= 0: inside (left of edge)
            sq = ex * (qy - ay) - ey * (qx - ax)
            if sp_ >= 0.0:
                dst[m, 0] = px
                dst[m, 1] = py
                m += 1
            if (sp_ >= 0.0) != (sq >= 0.0):
                tt = sp_ / (sp_ - sq)
                dst[m, 0] = px + tt * (qx - px)
                dst[m, 1] = py + tt * (qy - py)
                m += 1
            if m >= _BUF - 2:
                break
        n = m
        if e % 2 == 0:
            src = out
            dst = buf
        else:
            src = buf
            dst = out
        in_out = e % 2 == 0
    if not in_out:  # result in buf (or P, nQ = 0): copy to out
        for k in range(n):
            out[k, 0] = src[k, 0]
            out[k, 1] = src[k, 1]
    return n


@numba.njit(cache=True)
def _geometry(X, u, verts, nverts, i, j, P, Q, R):
    """:func:`_geometry_cs` with the rotations' cosines and sines computed from ``u``."""
    return _geometry_cs(X, u, verts, nverts, i, j, P, Q, R, np.cos(u[i, 2]), np.sin(u[i, 2]),
                        np.cos(u[j, 2]), np.sin(u[j, 2]))


@numba.njit(cache=True)
def _geometry_cs(X, u, verts, nverts, i, j, P, Q, R, ci_, si_, cj_, sj_):
    """Intersection of the placed polygons i, j: (S_r, L_c, n_x, n_y, C_x, C_y); S_r = 0
    if they do not overlap. ``n`` is normal to the longest segment, oriented from i to j.

    Computed in a frame centred on particle i (and the area relative to the first vertex
    of the intersection): with absolute coordinates (~0.1 m) the shoelace sum of a
    2e-3 m particle's overlap carried a roundoff of ~5e-18 m^2, i.e. ~1e-4 N of normal
    force with E = 46 GPa - measured on seed 100 of the 2500-particle tension test, where
    it was the whole residual (1e-4 N on the contact particles, 2e-6 N elsewhere) of the
    equilibria stuck at 5e-7 .. 1e-6 after the specimen separated. Local coordinates
    (~l_p) bring it to ~1e-21 m^2."""
    nP = _placed_cs(X, u, verts, nverts, i, i, ci_, si_, P)
    nQ = _placed_cs(X, u, verts, nverts, j, i, cj_, sj_, Q)
    nr = _clip_into(P, nP, Q, nQ, R, P)  # P is scratch from here on
    if nr < 3:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    x0 = R[0, 0]
    y0 = R[0, 1]
    a = 0.0
    cx = 0.0
    cy = 0.0
    for v in range(1, nr - 1):
        ax_ = R[v, 0] - x0
        ay_ = R[v, 1] - y0
        bx_ = R[v + 1, 0] - x0
        by_ = R[v + 1, 1] - y0
        cr = ax_ * by_ - bx_ * ay_
        a += cr
        cx += (ax_ + bx_) * cr
        cy += (ay_ + by_) * cr
    a *= 0.5
    if a <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    cx = cx / (6.0 * a) + x0
    cy = cy / (6.0 * a) + y0
    best = -1.0
    dx = 0.0
    dy = 0.0
    for v in range(nr):
        for w in range(v + 1, nr):
            ddx = R[w, 0] - R[v, 0]
            ddy = R[w, 1] - R[v, 1]
            d2 = ddx * ddx + ddy * ddy
            if d2 > best:
                best = d2
                dx = ddx
                dy = ddy
    L = np.sqrt(best)
    nx_ = -dy / L
    ny_ = dx / L
    xj = (X[j, 0] - X[i, 0]) + (u[j, 0] - u[i, 0])  # centre of j in the frame of i
    yj = (X[j, 1] - X[i, 1]) + (u[j, 1] - u[i, 1])
    if xj * nx_ + yj * ny_ < 0.0:
        nx_ = -nx_
        ny_ = -ny_
    return a, L, nx_, ny_, cx + (X[i, 0] + u[i, 0]), cy + (X[i, 1] + u[i, 1])


@numba.njit(cache=True)
def _pair_buffers(m):
    """Output arrays of a narrow phase over ``m`` candidates (keep, S_r, L_c, n, C) and the
    three polygon scratch buffers of :func:`_geometry`."""
    return (np.empty(m, np.int64), np.empty(m), np.empty(m), np.empty((m, 2)),
            np.empty((m, 2)), np.empty((_BUF, 2)), np.empty((_BUF, 2)), np.empty((_BUF, 2)))


@numba.njit(cache=True, inline="always")
def _keep_pair(k, q, a, L, nx_, ny_, cx, cy, keep, S, Lc, nrm, C):
    """Store overlapping candidate ``q`` as the ``k``-th contact of a narrow phase."""
    keep[k] = q
    S[k] = a
    Lc[k] = L
    nrm[k, 0] = nx_
    nrm[k, 1] = ny_
    C[k, 0] = cx
    C[k, 1] = cy


@numba.njit(cache=True)
def narrow_phase(X, u, verts, nverts, pi, pj, area_tol):
    """Intersection properties of candidate pairs; keeps those with ``S_r > area_tol``.

    Returns (keep index, S_r, L_c, n (k,2), C (k,2)).
    """
    keep, S, Lc, nrm, C, P, Q, R = _pair_buffers(len(pi))
    k = 0
    for q in range(len(pi)):
        a, L, nx_, ny_, cx, cy = _geometry(X, u, verts, nverts, pi[q], pj[q], P, Q, R)
        if a <= area_tol:
            continue
        _keep_pair(k, q, a, L, nx_, ny_, cx, cy, keep, S, Lc, nrm, C)
        k += 1
    return keep[:k], S[:k], Lc[:k], nrm[:k], C[:k]
