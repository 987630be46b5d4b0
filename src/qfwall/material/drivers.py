"""Point drivers of the continuum law: strain paths, uniaxial stress, mixed control.

Public contract (issue 3): every driver starts from a virgin state and returns a dict of
NumPy arrays, one row per given step: ``"strain"``, ``"stress"`` (n, 3, 3), ``"D"``,
``"theta"``, ``"w_ext"``, ``"w_D"``, ``"w_mu"`` (n,) (energies per unit volume, cumulative),
plus ``"I_max"``, ``"eps_f"``, ``"sig_f"``, ``"eps_fp"``, ``"iterations"`` (Newton
iterations per step, summed over sub-steps). ``"theta"`` is the closure function of eq. 4.70
at the committed state, reported as 0 when closure is off (no stiffness recovery).

Mixed control: each of the six components ``xx, yy, zz, yz, xz, xy`` is given either in
strain or in stress at every step. The unknown strain components solve
``sig_u(eps) = sig_u*`` by Newton with the consistent tangent block ``K_uu`` (quadratic
convergence); a step that does not converge is bisected (sub-steps), up to ``max_bisect``
levels. The time loop is Python (one kernel call per iteration of one point).

Known limit: with friction, the lateral equilibrium of a stress-controlled component can
reach a limit point (the non-associated, trace-preserving return makes ``K_uu`` lose
positive definiteness); the driver then raises ``RuntimeError`` naming the step. Seen with
coarse steps (20 per segment) on the deep-compression demo; finer steps pass.
"""

from __future__ import annotations

import numpy as np

from qfwall.material import layout as L
from qfwall.material.kernel import theta_of_state, update
from qfwall.material.params import MaterialParams
from qfwall.material.tensors import from_mandel, to_mandel


class _Point:
    """One point: committed state + scratch arrays for the kernel.

    Controls act on ``u = Q^T eps`` and ``s = Q^T sig`` (Mandel, ``Q`` orthogonal 6x6,
    identity by default), so ``u . s = eps : sig`` and any orthonormal combination of
    components (e.g. a stress ratio) can be prescribed.
    """

    def __init__(self, props_row: np.ndarray, Q: np.ndarray | None = None):
        self.props = np.ascontiguousarray(props_row, dtype=float).reshape(1, L.NPROPS)
        self.Q = np.eye(6) if Q is None else np.asarray(Q, dtype=float)
        if self.Q.shape != (6, 6) or not np.allclose(self.Q.T @ self.Q, np.eye(6), atol=1e-12):
            raise ValueError("basis: expected an orthogonal (6, 6) matrix")
        self.state = np.zeros((1, L.NSTATE))
        self.trial = np.zeros((1, L.NSTATE))
        self.sig = np.zeros((1, 6))
        self.K = np.zeros((1, 6, 6))
        self.status = np.zeros(1, dtype=np.int32)
        E = self.props[0, L.P_E]
        nu = self.props[0, L.P_NU]
        lam = E * nu / ((1 + nu) * (1 - 2 * nu))
        C = np.eye(6) * E / (1 + nu)
        C[:3, :3] += lam
        self.K_committed = self.Q.T @ C @ self.Q
        self.s = np.zeros(6)
        self.Ku = self.K_committed.copy()
        self.eps0 = self.props[0, L.P_EPS0]
        self.scale = E * self.eps0  # stress scale of the residual tolerance

    def u_n(self) -> np.ndarray:
        return self.Q.T @ self.state[0, L.EPS]

    def s_n(self) -> np.ndarray:
        return self.Q.T @ self.state[0, L.SIG]

    def evaluate(self, u: np.ndarray) -> bool:
        eps = (self.Q @ u).reshape(1, 6)
        nfail = update(eps, self.state, self.props, self.sig, self.K, self.trial, self.status)
        self.s = self.Q.T @ self.sig[0]
        self.Ku = self.Q.T @ self.K[0] @ self.Q
        return nfail == 0

    def commit(self) -> None:
        self.state[:] = self.trial
        self.K_committed = self.Ku.copy()


def _solve_substep(pt: _Point, known: np.ndarray, eps_k: np.ndarray, sig_u: np.ndarray,
                   tol: float, tol_eps: float, max_iter: int, residuals: list | None) -> int:
    """Newton for one (sub)step; on success leaves the trial state evaluated, returns the
    number of iterations; returns -1 on failure (state untouched)."""
    unk = ~known
    eps_n = pt.u_n()
    sig_n = pt.s_n()
    eps = eps_n.copy()
    eps[known] = eps_k
    hist = []
    if unk.any():
        # predictor with the committed tangent
        K = pt.K_committed
        rhs = (sig_u - sig_n[unk]) - K[np.ix_(unk, known)] @ (eps_k - eps_n[known])
        try:
            eps[unk] = eps_n[unk] + np.linalg.solve(K[np.ix_(unk, unk)], rhs)
        except np.linalg.LinAlgError:
            pass
    for it in range(max_iter + 1):
        if not pt.evaluate(eps):
            return -1
        if not unk.any():
            return 0
        r = pt.s[unk] - sig_u
        rn = float(np.max(np.abs(r)))
        hist.append(rn)
        try:
            delta = np.linalg.solve(pt.Ku[np.ix_(unk, unk)], -r)
        except np.linalg.LinAlgError:
            return -1
        if not np.all(np.isfinite(delta)):
            return -1
        # converged: small stress residual AND small strain correction (the latter matters
        # when the damaged stiffness is tiny and a small stress misfit is a large strain one)
        if (rn <= tol * max(pt.scale, float(np.max(np.abs(pt.s))))
                and float(np.max(np.abs(delta))) <= tol_eps * max(float(np.max(np.abs(eps))),
                                                                  pt.eps0)):
            if residuals is not None:
                residuals.append(hist)
            return it
        if it == max_iter:
            return -1
        eps[unk] += delta
    return -1  # pragma: no cover


def _advance(pt: _Point, known, eps_k, sig_u, tol, tol_eps, max_iter, depth, max_bisect,
             residuals) -> int:
    """Reach the targets from the committed state, bisecting on failure; commits."""
    it = _solve_substep(pt, known, eps_k, sig_u, tol, tol_eps, max_iter, residuals)
    if it >= 0:
        pt.commit()
        return it
    if depth >= max_bisect:
        return -1
    eps0 = pt.u_n()[known]
    sig0 = pt.s_n()[~known]
    total = 0
    for frac in (0.5, 1.0):
        r = _advance(pt, known, eps0 + frac * (eps_k - eps0), sig0 + frac * (sig_u - sig0),
                     tol, tol_eps, max_iter, depth + 1, max_bisect, residuals)
        if r < 0:
            return -1
        total += r
    return total


def _props_row(params: MaterialParams | np.ndarray) -> np.ndarray:
    if isinstance(params, MaterialParams):
        return params.props_row()
    row = np.asarray(params, dtype=float)
    if row.shape != (L.NPROPS,):
        raise ValueError(f"params: expected MaterialParams or a props row of shape "
                         f"({L.NPROPS},), got shape {row.shape}")
    return row


def mixed_control(params: MaterialParams | np.ndarray, strain: np.ndarray | None = None,
                  stress: np.ndarray | None = None, strain_given: np.ndarray | None = None,
                  *, tol: float = 1e-10, tol_eps: float = 1e-9, max_iter: int = 25,
                  max_bisect: int = 12,
                  return_residuals: bool = False) -> dict[str, np.ndarray]:
    """Drive one point along a mixed strain/stress path from a virgin state.

    ``strain``, ``stress``: (n, 3, 3) prescribed values (only the components selected by
    ``strain_given`` are read from ``strain``, the others from ``stress``; either may be
    ``None`` if unused, meaning zero). ``strain_given``: bool, shape (6,) or (n, 6), order
    ``xx, yy, zz, yz, xz, xy``; True = strain prescribed (default: all True). Stress targets
    are met to ``tol * max(E eps0, |sigma|)`` with a last Newton correction below
    ``tol_eps * max(|eps|, eps0)``. With ``return_residuals`` the dict also has
    ``"residuals"``: per converged (sub)step, the list of residual max-norms per iteration.
    """
    row = _props_row(params)
    shapes = [np.shape(x) for x in (strain, stress) if x is not None]
    if not shapes:
        raise ValueError("mixed_control: give strain and/or stress, shape (n, 3, 3)")
    n = shapes[0][0]
    for s in shapes:
        if len(s) != 3 or s[1:] != (3, 3) or s[0] != n:
            raise ValueError(f"mixed_control: strain/stress must both be (n, 3, 3); got {shapes}")
    e_m = to_mandel(strain) if strain is not None else np.zeros((n, 6))
    s_m = to_mandel(stress) if stress is not None else np.zeros((n, 6))
    mask = np.ones((n, 6), dtype=bool) if strain_given is None else np.asarray(strain_given)
    if mask.dtype != bool or mask.shape not in ((6,), (n, 6)):
        raise ValueError(f"strain_given: expected bool array of shape (6,) or ({n}, 6), "
                         f"got {mask.dtype} {mask.shape}")
    mask = np.broadcast_to(mask, (n, 6))
    if not np.all(np.isfinite(e_m[mask])) or not np.all(np.isfinite(s_m[~mask])):
        raise ValueError("mixed_control: prescribed strain/stress values must be finite")

    return mixed_mandel(row, e_m, s_m, mask, tol=tol, tol_eps=tol_eps, max_iter=max_iter,
                        max_bisect=max_bisect, return_residuals=return_residuals)


def mixed_mandel(params: MaterialParams | np.ndarray, u: np.ndarray, s: np.ndarray,
                 mask: np.ndarray, basis: np.ndarray | None = None, *, tol: float = 1e-10,
                 tol_eps: float = 1e-9, max_iter: int = 25, max_bisect: int = 12,
                 return_residuals: bool = False) -> dict[str, np.ndarray]:
    """:func:`mixed_control` on Mandel components of ``u = Q^T eps`` / ``s = Q^T sig``.

    ``u``, ``s`` (n, 6) prescribed values, ``mask`` (n, 6) True where ``u`` is prescribed,
    ``basis`` = ``Q`` (6, 6) orthogonal (identity if None). Outputs are in the physical frame.
    """
    row = _props_row(params)
    n = u.shape[0]
    mask = np.broadcast_to(np.asarray(mask, dtype=bool), (n, 6))
    pt = _Point(row, basis)
    states = np.zeros((n, L.NSTATE))
    iters = np.zeros(n, dtype=int)
    residuals: list | None = [] if return_residuals else None
    for k in range(n):
        known = mask[k]
        it = _advance(pt, known, u[k, known], s[k, ~known], tol, tol_eps, max_iter, 0,
                      max_bisect, residuals)
        if it < 0:
            raise RuntimeError(f"mixed_control: step {k} did not converge after {max_bisect} "
                               f"bisections (strain {u[k]}, stress target {s[k]})")
        iters[k] = it
        states[k] = pt.state[0]
    out = state_outputs(states, np.tile(pt.props, (n, 1)))
    out["iterations"] = iters
    if return_residuals:
        out["residuals"] = residuals
    return out


def state_outputs(states: np.ndarray, props: np.ndarray) -> dict[str, np.ndarray]:
    """Driver outputs from committed kernel states (n, NSTATE) and props (n, NPROPS)."""
    theta = np.zeros(states.shape[0])
    theta_of_state(np.ascontiguousarray(states), np.ascontiguousarray(props), theta)
    return {
        "strain": from_mandel(states[:, L.EPS]),
        "stress": from_mandel(states[:, L.SIG]),
        "D": states[:, L.D].copy(),
        "theta": theta,
        "w_ext": states[:, L.W_EXT].copy(),
        "w_D": states[:, L.W_D].copy(),
        "w_mu": states[:, L.W_MU].copy(),
        "I_max": states[:, L.I_MAX].copy(),
        "eps_f": from_mandel(states[:, L.EPS_F]),
        "sig_f": from_mandel(states[:, L.SIG_F]),
        "eps_fp": from_mandel(states[:, L.EPS_FP]),
    }


def strain_history(params: MaterialParams | np.ndarray, strains: np.ndarray,
                   **kw) -> dict[str, np.ndarray]:
    """Total strain ``strains`` (n, 3, 3) prescribed at each step, from a virgin state."""
    strains = np.asarray(strains, dtype=float)
    return mixed_control(params, strain=strains, strain_given=np.ones(6, dtype=bool), **kw)


def uniaxial_stress(params: MaterialParams | np.ndarray, exx: np.ndarray,
                    **kw) -> dict[str, np.ndarray]:
    """Uniaxial stress: ``eps_xx = exx`` (n,) prescribed, all other stress components zero."""
    exx = np.asarray(exx, dtype=float)
    if exx.ndim != 1:
        raise ValueError(f"exx: expected shape (n,), got {exx.shape}")
    strain = np.zeros((exx.size, 3, 3))
    strain[:, 0, 0] = exx
    mask = np.array([True, False, False, False, False, False])
    return mixed_control(params, strain=strain, stress=np.zeros_like(strain), strain_given=mask,
                         **kw)


def segments(points: np.ndarray, steps: int | np.ndarray) -> np.ndarray:
    """Piecewise-linear path through ``points`` (m, ...) with ``steps`` steps per segment
    (int or one per segment); the first point is the start (not repeated in the output)."""
    points = np.asarray(points, dtype=float)
    nseg = points.shape[0] - 1
    steps = np.broadcast_to(np.asarray(steps, dtype=int), (nseg,))
    if nseg < 1 or np.any(steps < 1):
        raise ValueError(f"segments: need >= 2 points and steps >= 1, got {points.shape[0]} "
                         f"points and steps {steps.tolist()}")
    parts = []
    for i in range(nseg):
        t = np.arange(1, steps[i] + 1) / steps[i]
        t = t.reshape((-1,) + (1,) * (points.ndim - 1))
        parts.append(points[i] + t * (points[i + 1] - points[i]))
    return np.concatenate(parts)
