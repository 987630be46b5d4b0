"""Virtual tests (thesis chapters 3–5): boundary conditions, load paths, measured curves.

Kinds (``test.kind``):

* ``tension`` / ``compression`` — the axial test of §3.3.2.3/§5.2.1 along ``axis``: two
  particle layers at each loaded face; first layer prescribed in both directions (and in
  rotation: a rigid platen), second layer in the loading direction only; the beams between
  support particles of the same face are unbreakable and scaled by ``k_p`` (for ``k_p = 0``
  one second-layer particle is also pinned across the load, against rigid sliding). The
  control variable is the nominal strain ``u/H`` (signed, tension positive), or the stress
  (Pa) under force control (uniform forces on the first layer).
* ``cyclic`` — the axial test along y with the rotation perturbation of the top support
  (eq. 3.3–3.4): during each loading phase ``Δθ = arctan(α Δu_T / l)``, applied as a linear
  gradient of vertical displacement over the width (and as the rotation of the first layer).
* ``shear`` — simple shear: bottom layers fixed, top layers moved along x (``γ = u_x/H``).
* ``biaxial`` — proportional path ``ε_x = ratio ε_y`` on the four faces (one sliding layer
  each, normal displacement prescribed).
* ``bending`` — three-point bending of a ``width`` x ``height`` beam: point supports at
  ``width/2 ± span/2`` on the bottom row, deflection ``δ`` imposed at mid-span on the top
  row (control variable in m, response = force per unit thickness... times ``t``, N); the
  beams of the loaded and supporting particles are unbreakable (no local crushing).

Every kind reports the curve columns ``x`` and ``y`` named in ``Problem.info``, plus the
central-zone strains ``eps_xx_c``, ``eps_yy_c`` (least-squares displacement gradient of the
particles in the middle half of the specimen) used for E and ν.
"""

from __future__ import annotations

import numpy as np

from qfwall.lattice.mesh import Lattice
from qfwall.lattice.solver import Problem


def discretise(points: list, increment: float) -> np.ndarray:
    """Piecewise linear path through ``points`` with steps no larger than ``increment``."""
    out = [float(points[0])]
    for a, b in zip(points[:-1], points[1:], strict=True):
        n = max(int(np.ceil(abs(b - a) / increment - 1e-9)), 1)
        out.extend(np.linspace(a, b, n + 1)[1:].tolist())
    return np.array(out)


def _central_gradient(lattice: Lattice):
    X = lattice.centres
    W, H = lattice.width, lattice.height
    sel = np.flatnonzero(
        (X[:, 0] > 0.25 * W) & (X[:, 0] < 0.75 * W) & (X[:, 1] > 0.25 * H) & (X[:, 1] < 0.75 * H)
    )
    A = np.column_stack((np.ones(len(sel)), X[sel, 0], X[sel, 1]))
    pinv = np.linalg.pinv(A)
    return sel, pinv


def _gauge(lattice, sel, pinv):
    fits = {}  # removed particles: the refit's pseudo-inverse per set of gauge particles

    def measure(solver, u):
        U = u.reshape(-1, 3)
        ok = solver.active[sel]
        if ok.all():
            gx, gy = pinv @ U[sel, 0], pinv @ U[sel, 1]
        else:  # removed particles: refit on what is left
            s = sel[ok]
            key = ok.tobytes()
            if key not in fits:
                fits.clear()
                A = np.column_stack((np.ones(len(s)), lattice.centres[s]))
                fits[key] = np.linalg.pinv(A)
            p = fits[key]
            gx, gy = p @ U[s, 0], p @ U[s, 1]
        return {"eps_xx_c": float(gx[1]), "eps_yy_c": float(gy[2]),
                "gamma_c": float(gx[2] + gy[1])}

    return measure


def _dofs(particles: np.ndarray, comp: int) -> np.ndarray:
    return 3 * particles + comp


class _Builder:
    """Collects prescribed dofs with their linear dependence on the load channels."""

    def __init__(self, lattice: Lattice, nch: int):
        self.L, self.nch = lattice, nch
        self.rows: dict[int, np.ndarray] = {}

    def fix(self, dofs: np.ndarray, coef: np.ndarray | None = None, ch: int = 0) -> None:
        coef = np.zeros(len(dofs)) if coef is None else np.broadcast_to(coef, (len(dofs),))
        for d, c in zip(dofs.tolist(), coef.tolist(), strict=True):
            r = self.rows.setdefault(d, np.zeros(self.nch))
            r[ch] += c

    def arrays(self):
        fixed = np.array(sorted(self.rows), np.int64)
        R = np.array([self.rows[d] for d in fixed.tolist()]).reshape(len(fixed), self.nch)
        return fixed, R


def _support_beams(lattice: Lattice, groups: list[np.ndarray], k_p: float):
    scale = np.ones(lattice.nb)
    breakable = np.ones(lattice.nb, bool)
    for g in groups:
        m = np.zeros(lattice.n, bool)
        m[g] = True
        both = m[lattice.bi] & m[lattice.bj]
        scale[both] = k_p
        breakable[both] = False
    return scale, breakable


def build(lattice: Lattice, spec) -> Problem:
    """The :class:`Problem` of ``spec.test.kind`` on ``lattice``."""
    kind = spec.test.kind
    if kind in ("tension", "compression", "cyclic"):
        return _axial(lattice, spec)
    if kind == "shear":
        return _shear(lattice, spec)
    if kind == "biaxial":
        return _biaxial(lattice, spec)
    if kind == "bending":
        return _bending(lattice, spec)
    raise ValueError(f"test.kind = {kind!r}: unknown")


def _axial(lattice: Lattice, spec) -> Problem:
    t = spec.test
    axis = 1 if (t.axis == "y" or t.kind == "cyclic") else 0
    lat = 1 - axis
    idx = lattice.row if axis == 1 else lattice.col
    nmax = lattice.ny if axis == 1 else lattice.nx
    size = lattice.height if axis == 1 else lattice.width
    span = lattice.width if axis == 1 else lattice.height
    force = t.control == "force"
    p = np.arange(lattice.n)
    lo1, lo2 = p[idx == 0], p[idx == 1]
    hi1, hi2 = p[idx == nmax - 1], p[idx == nmax - 2]
    path0 = discretise(spec.loading.path, spec.loading.increment)
    nch = 2
    b = _Builder(lattice, nch)
    for g in (lo1,):
        b.fix(_dofs(g, 0))
        b.fix(_dofs(g, 1))
        b.fix(_dofs(g, 2))
    b.fix(_dofs(lo2, axis))
    xc = 0.5 * span
    F = np.zeros((3 * lattice.n, nch))
    if force:
        b.fix(_dofs(hi1, lat))
        b.fix(_dofs(hi1, 2))
        F[_dofs(hi1, axis), 0] = span * spec.material.thickness / len(hi1)
    else:
        b.fix(_dofs(hi1, lat))
        for g in (hi1, hi2):
            b.fix(_dofs(g, axis), size, 0)
            b.fix(_dofs(g, axis), lattice.centres[g, lat] - xc, 1)
        b.fix(_dofs(hi1, 2), 1.0, 1)
    if t.k_p == 0.0:
        mid = lo2[np.argmin(np.abs(lattice.centres[lo2, lat] - xc))]
        b.fix(_dofs(np.array([mid]), lat))
    fixed, R = b.arrays()
    scale, breakable = _support_beams(lattice, [np.r_[lo1, lo2], np.r_[hi1, hi2]], t.k_p)
    # rotation channel (eq. 3.4): increments only while the tensile displacement grows
    tan_theta = np.zeros_like(path0)
    if t.rotation_alpha != 0.0:
        theta = 0.0
        for k in range(1, len(path0)):
            du = (path0[k] - path0[k - 1]) * size
            if du > 0:
                theta += np.arctan(t.rotation_alpha * du / span)
            tan_theta[k] = np.tan(theta)
    path = np.column_stack((path0, tan_theta))
    sel, pinv = _central_gradient(lattice)
    gauge = _gauge(lattice, sel, pinv)
    top_dofs = _dofs(np.r_[hi1, hi2], axis)
    top1 = _dofs(hi1, axis)
    area = span * spec.material.thickness

    def measure(solver, u, f_ext, lam):
        out = gauge(solver, u)
        if force:
            act = solver.active[hi1]
            strain = float(np.mean(u[top1][act])) / size if act.any() else np.nan
            stress = float(lam[0])
        else:
            strain = float(lam[0])
            stress = float(np.sum(f_ext[top_dofs])) / area
        out.update(strain=strain, stress=stress, theta=float(np.arctan(lam[1])))
        return out

    info = {"x": "strain", "y": "stress", "axis": "xy"[axis], "lateral": "xy"[lat]}
    return Problem(fixed, R, F, path, scale, breakable, measure, info)


def _shear(lattice: Lattice, spec) -> Problem:
    p = np.arange(lattice.n)
    ny = lattice.ny
    lo1, lo2 = p[lattice.row == 0], p[lattice.row == 1]
    hi1, hi2 = p[lattice.row == ny - 1], p[lattice.row == ny - 2]
    b = _Builder(lattice, 1)
    for c in range(3):
        b.fix(_dofs(lo1, c))
    b.fix(_dofs(lo2, 0))
    b.fix(_dofs(hi1, 1))
    b.fix(_dofs(hi1, 2))
    b.fix(_dofs(hi1, 0), lattice.height)
    b.fix(_dofs(hi2, 0), lattice.height)
    fixed, R = b.arrays()
    scale, breakable = _support_beams(lattice, [np.r_[lo1, lo2], np.r_[hi1, hi2]], spec.test.k_p)
    path = discretise(spec.loading.path, spec.loading.increment)[:, None]
    sel, pinv = _central_gradient(lattice)
    gauge = _gauge(lattice, sel, pinv)
    top = _dofs(np.r_[hi1, hi2], 0)
    area = lattice.width * spec.material.thickness

    def measure(solver, u, f_ext, lam):
        out = gauge(solver, u)
        out.update(strain=float(lam[0]), stress=float(np.sum(f_ext[top])) / area)
        return out

    F = np.zeros((3 * lattice.n, 1))
    return Problem(fixed, R, F, path, scale, breakable, measure,
                   {"x": "strain", "y": "stress", "axis": "xy", "lateral": ""})


def _biaxial(lattice: Lattice, spec) -> Problem:
    p = np.arange(lattice.n)
    bot, top = p[lattice.row == 0], p[lattice.row == lattice.ny - 1]
    left, right = p[lattice.col == 0], p[lattice.col == lattice.nx - 1]
    b = _Builder(lattice, 2)
    b.fix(_dofs(bot, 1))
    b.fix(_dofs(left, 0))
    b.fix(_dofs(top, 1), lattice.height, 0)
    b.fix(_dofs(right, 0), lattice.width, 1)
    fixed, R = b.arrays()
    ey = discretise(spec.loading.path, spec.loading.increment)
    path = np.column_stack((ey, spec.test.biaxial_ratio * ey))
    sel, pinv = _central_gradient(lattice)
    gauge = _gauge(lattice, sel, pinv)
    t = spec.material.thickness

    def measure(solver, u, f_ext, lam):
        out = gauge(solver, u)
        out.update(strain=float(lam[0]), strain_xx=float(lam[1]),
                   stress=float(np.sum(f_ext[_dofs(top, 1)])) / (lattice.width * t),
                   stress_xx=float(np.sum(f_ext[_dofs(right, 0)])) / (lattice.height * t))
        return out

    F = np.zeros((3 * lattice.n, 2))
    return Problem(fixed, R, F, path, np.ones(lattice.nb), np.ones(lattice.nb, bool), measure,
                   {"x": "strain", "y": "stress", "axis": "y", "lateral": "x"})


def _bending(lattice: Lattice, spec) -> Problem:
    W, lp = lattice.width, lattice.l_p
    span = spec.test.span or (W - 4 * lp)
    if not 0 < span < W:
        raise ValueError(f"test.span = {spec.test.span!r}: must be in (0, width = {W})")
    p = np.arange(lattice.n)
    X = lattice.centres
    bot = p[lattice.row == 0]
    top = p[lattice.row == lattice.ny - 1]

    def near(group, x):
        d = np.abs(X[group, 0] - x)
        return group[d <= max(d.min(), 0.75 * lp)]

    s_left, s_right = near(bot, 0.5 * (W - span)), near(bot, 0.5 * (W + span))
    load = near(top, 0.5 * W)
    b = _Builder(lattice, 1)
    b.fix(_dofs(s_left, 0))
    b.fix(_dofs(s_left, 1))
    b.fix(_dofs(s_right, 1))
    b.fix(_dofs(load, 1), -1.0)
    fixed, R = b.arrays()
    touch = np.zeros(lattice.n, bool)
    touch[np.r_[s_left, s_right, load]] = True
    breakable = ~(touch[lattice.bi] | touch[lattice.bj])
    path = discretise(spec.loading.path, spec.loading.increment)[:, None]
    ld = _dofs(load, 1)

    def measure(solver, u, f_ext, lam):
        return {"deflection": float(lam[0]), "force": -float(np.sum(f_ext[ld]))}

    F = np.zeros((3 * lattice.n, 1))
    return Problem(fixed, R, F, path, np.ones(lattice.nb), breakable, measure,
                   {"x": "deflection", "y": "force", "axis": "y", "lateral": ""})
