"""``qfwall report DIR [--compare DIR2 ...] [--loads 2.0 4.2]``: figures and energy tables of
an RC-wall run folder (written by ``qfwall run demos/wall/*.toml --out DIR``).

Writes into DIR:

- ``force_u9_u10.png``: horizontal force vs ``u9_u10`` (thesis fig. 5.15a, 5.18, 5.21), the
  experimental failure load 4.71 MN marked; ``--compare`` overlays other runs (e.g. the three
  formulations, fig. 5.15);
- ``energy.csv`` / ``energy.png``: per half-cycle (``0 -> peak -> 0``: one *unloading* of the
  non-alternated history, one *reversal* of the alternated one; figs. 5.19, 5.23) the peak
  force, u9-u10 at the peak and at the end, the loop area ``int F d(u9 - u10)`` and the
  energy dissipated by concrete damage (``w_D_total``), concrete friction (``w_mu_total``)
  and steel plasticity (``w_steel_dissipation``), plus the external work, the energy
  balance error (external vs internal work) and the energy stored at the half-cycle's end
  (:func:`stored_energy`) when the ``[wall]`` observer columns exist;
- ``crack_<F>MN.png``: largest principal crack strain and ``eps_xx`` on the web (mean over the
  thickness) at the written step nearest to each ``--loads`` level (fig. 5.17);
- ``rebar_<F>MN.png``: axial plastic strain of the bars of the front face (fig. 5.20);
- ``report.txt``: the numbers (peak force, steps, Newton iterations, energies) and, from
  ``log.txt``, the run's cost (:func:`cost_lines`: wall clock, share of time per phase,
  attempts Newton did not converge and the Newton iterations they took, all iterations).

The force is the ``force`` column if the case defines it, else ``-reaction`` (the sum of the
x reactions of the clamped face: the applied horizontal force by global equilibrium).
"""

from __future__ import annotations

import argparse
import re
import tomllib
from pathlib import Path

import numpy as np

from qfwall.fem.plots import read_curves

FAILURE_LOAD = 4.71e6  # N, experiment (thesis ch. 5 §3.3.1)
MECHANISMS = {"damage": "w_D_total", "friction": "w_mu_total",
              "steel": "w_steel_dissipation"}


def force_of(c: dict[str, np.ndarray]) -> np.ndarray:
    """Applied horizontal force (N): the ``force`` column or ``-reaction``."""
    return c["force"] if "force" in c else -c["reaction"]


def read_run(folder: Path) -> tuple[dict[str, np.ndarray], dict]:
    folder = Path(folder)
    path = folder / "curves.csv"
    if not path.is_file():
        raise FileNotFoundError(f"qfwall report: {path} not found (run qfwall run first)")
    curves = {k: np.asarray(v) for k, v in read_curves(path).items()}
    if not curves:
        raise ValueError(f"qfwall report: {path} has no rows")
    case = tomllib.loads((folder / "case.toml").read_text()) \
        if (folder / "case.toml").is_file() else {}
    return curves, case


def half_cycles(control: np.ndarray, tol: float = 1e-9) -> list[tuple[int, int]]:
    """Row intervals ``[i0, i1]`` from a zero of the control to the next zero after a
    non-zero excursion (``0 -> peak -> 0``); a last excursion without return is omitted."""
    scale = max(float(np.abs(control).max()), 1.0)
    zero = np.abs(control) <= tol * scale
    out, start = [], None
    for i, z in enumerate(zero):
        if z:
            if start is not None and i > start + 1:
                out.append((start, i))
            start = i
    return out


def trapezoid(y: np.ndarray, x: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x)))


def external_work(c: dict[str, np.ndarray], i0: int, i1: int, case: dict) -> float | None:
    """Work of the loads between rows i0 and i1 (J): the horizontal force on the mean
    displacement of the loaded face(s) (``u_<boundary>`` of the ``[wall]`` observer) plus the
    held prestress on the anchors (``u_anchors_y``). ``None`` without observer columns."""
    sl = slice(i0, i1 + 1)
    F = force_of(c)[sl]
    tractions = [t for t in case.get("tractions", []) if t.get("loaded", True)]
    faces = [t["boundary"] for t in tractions]
    if not faces or any(f"u_{b}" not in c for b in faces):
        return None
    # share of the force on each two-sided face (tractions of equal area, x component);
    # a one-sided traction (sign = positive / negative) carries the force of its sign only
    both = [t for t in tractions if t.get("sign", "both") == "both"]
    wsum = sum(t["traction"][0] for t in both)
    W = 0.0
    for t in tractions:
        sign = t.get("sign", "both")
        if sign == "both":
            share = t["traction"][0] / wsum if wsum else 1.0 / len(both)
            Fk = share * F
        else:
            Fk = np.where(F > 0.0, F, 0.0) if sign == "positive" else np.where(F < 0.0, F, 0.0)
        W += trapezoid(Fk, c[f"u_{t['boundary']}"][sl])
    if "u_anchors_y" in c:
        fy = sum(p["force"][1] for p in case.get("point_forces", [])
                 if not p.get("loaded", True))
        W += fy * float(c["u_anchors_y"][i1] - c["u_anchors_y"][i0])
    return W


def internal_work(c: dict[str, np.ndarray], i0: int, i1: int) -> float:
    """Work of the concrete stresses + steel elastic and plastic work between rows (J)."""
    keys = [k for k in ("w_ext_total", "w_steel_elastic", "w_steel_plastic_work") if k in c]
    return float(sum(c[k][i1] - c[k][i0] for k in keys))


def stored_energy(c: dict[str, np.ndarray], i: int) -> float:
    """Energy stored at row ``i`` (J): the internal work since the run's start minus what the
    three mechanisms dissipated (the remainder, as the thesis defines the lattice's E_E, eq.
    5.2). From the unloaded start it cannot be negative for an admissible law; with the spec's
    crack stress it is once cracks close and reopen under shear (the incremental crack stress
    has no potential: ``tests/material/test_energy_bound.py``)."""
    dissipated = sum(float(c[k][i] - c[k][0]) for k in MECHANISMS.values() if k in c)
    return internal_work(c, 0, i) - dissipated


def history_column(c: dict[str, np.ndarray], case: dict) -> np.ndarray:
    """The quantity that follows ``loading.history``: the load factor under load control or
    with load-level targets (``loading.targets = "load"``), else the ``control`` column."""
    lc = case.get("loading", {})
    if lc.get("control", "load") == "load" or lc.get("targets", "control") == "load":
        return c["load_factor"]
    return c["control"]


def energy_table(c: dict[str, np.ndarray], case: dict) -> list[dict]:
    """One row per half-cycle (see module docstring)."""
    F, u = force_of(c), c["u9_u10"]
    rows = []
    for k, (i0, i1) in enumerate(half_cycles(history_column(c, case))):
        sl = slice(i0, i1 + 1)
        j = i0 + int(np.argmax(np.abs(F[sl])))
        row = {"half_cycle": k + 1, "step_start": int(c["step"][i0]),
               "step_end": int(c["step"][i1]), "peak_force": float(F[j]),
               "u9_u10_peak": float(u[j]), "u9_u10_end": float(u[i1]),
               "loop_area": trapezoid(F[sl], u[sl])}
        for name, col in MECHANISMS.items():
            row[f"dissipated_{name}"] = float(c[col][i1] - c[col][i0]) if col in c else 0.0
        W = external_work(c, i0, i1, case)
        if W is not None:
            Wi = internal_work(c, i0, i1)
            row["external_work"] = W
            row["internal_work"] = Wi
            row["balance_error"] = abs(W - Wi) / max(abs(W), 1e-300)
            row["stored_end"] = stored_energy(c, i1)
        rows.append(row)
    return rows


def write_csv(rows: list[dict], path: Path) -> None:
    if not rows:
        path.write_text("half_cycle\n")
        return
    cols = list(rows[0])
    lines = [",".join(cols)] + [",".join(f"{r[k]:.10g}" for k in cols) for r in rows]
    path.write_text("\n".join(lines) + "\n")


def _label(case: dict, folder: Path) -> str:
    web = case.get("materials", {}).get("web", {})
    parts = [folder.name, web.get("formulation", ""), case.get("rebar", {}).get("element", ""),
             f"h={case.get('mesh', {}).get('size', '')}"]
    out: list[str] = []
    for p in parts:  # (a folder named after its formulation: once)
        if p and str(p) not in out:
            out.append(str(p))
    return " ".join(out)


def plot_force(runs: list[tuple[Path, dict, dict]], png: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for folder, c, case in runs:
        ax.plot(1e3 * c["u9_u10"], 1e-6 * force_of(c), "-", lw=1.2, label=_label(case, folder))
    ax.axhline(1e-6 * FAILURE_LOAD, color="k", ls="--", lw=0.8)
    if any(force_of(c).min() < -0.05 * np.abs(force_of(c)).max() for _, c, _ in runs):
        # (alternated: both jacks)
        ax.axhline(-1e-6 * FAILURE_LOAD, color="k", ls="--", lw=0.8)
    ax.text(ax.get_xlim()[0], 1e-6 * FAILURE_LOAD, " experimental failure 4.71 MN",
            va="bottom", fontsize=8)
    ax.set_xlabel("u9 - u10 (mm)")
    ax.set_ylabel("horizontal force (MN)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=130)
    plt.close(fig)


def plot_energy(rows: list[dict], png: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    x = np.array([1e-6 * r["peak_force"] for r in rows])
    width = 0.8 * (np.min(np.abs(np.diff(x))) if x.size > 1 else 0.5)
    width = width if width > 0 else 0.2
    bottom = np.zeros(x.size)
    for name in MECHANISMS:
        v = np.array([r[f"dissipated_{name}"] for r in rows])
        ax.bar(x, v, width, bottom=bottom, label=f"{name}")
        bottom += v
    ax.plot(x, [r["loop_area"] for r in rows], "ko-", ms=3, label="loop area F d(u9-u10)")
    ax.set_xlabel("peak force of the half-cycle (MN)")
    ax.set_ylabel("energy (J)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=130)
    plt.close(fig)


def written_steps(folder: Path, series: str = "fields", field: str = "D") -> dict[int, Path]:
    """Steps written in a run folder's ``series`` (``fields``: ``fields.h5`` and, after
    restarts, ``fields_from_step<N>.h5``; ``rebar`` likewise) -> the HDF5 file holding them
    (a later file wins). Unreadable files (a run killed before closing them) are skipped."""
    import h5py

    files = sorted(folder.glob(f"{series}_from_step*.h5"),
                   key=lambda p: int(p.stem.rsplit("step", 1)[1]))
    out: dict[int, Path] = {}
    for h5 in [folder / f"{series}.h5", *files]:
        if not h5.is_file():
            continue
        try:
            with h5py.File(h5, "r") as f:
                out.update({int(k): h5 for k in f[f"Function/{field}"].keys()})
        except (OSError, KeyError):
            continue
    return out


def nearest_written_step(written: dict[int, Path], c: dict, load: float) -> int | None:
    """The step among ``written`` (:func:`written_steps`) whose force is nearest ``load``
    (N), on the first branch reaching it (|F| up to its first maximum at or beyond
    ``load``)."""
    if not written:
        return None
    F = force_of(c)
    steps = c["step"].astype(int)
    reach = np.flatnonzero(np.abs(F) >= abs(load) * (1 - 1e-9))
    end = int(reach[0]) if reach.size else F.size - 1
    cand = [i for i in range(end + 1) if steps[i] in written]
    if not cand:
        return None
    i = min(cand, key=lambda i: abs(abs(F[i]) - abs(load)))
    return int(steps[i])


def _web_material(case: dict) -> int:
    for i, (_, m) in enumerate(case.get("materials", {}).items()):
        if "web" in m.get("regions", []):
            return i
    return 0


def web_map(h5: Path, step: int, case: dict) -> dict[str, np.ndarray]:
    """Web cell fields of ``step`` in the fields file ``h5`` on the (x, y) grid,
    thickness-weighted mean over z: edges ``xe``, ``ye`` and images ``eps_f_max``,
    ``eps_xx`` (ny, nx)."""
    import h5py

    with h5py.File(h5, "r") as f:
        X = f["Mesh/mesh/geometry"][...]
        T = f["Mesh/mesh/topology"][...]
        mat = f[f"Function/material/{step}"][:, 0]
        ef = f[f"Function/eps_f_max/{step}"][:, 0]
        exx = f[f"Function/eps/{step}"][:, 0]
    web = np.isclose(mat, _web_material(case))
    xc = X[T[web]]  # (n, 8, 3)
    lo, hi = xc.min(axis=1), xc.max(axis=1)
    r = 1e-7
    xe = np.unique(np.round(np.concatenate([lo[:, 0], hi[:, 0]]) / r) * r)
    ye = np.unique(np.round(np.concatenate([lo[:, 1], hi[:, 1]]) / r) * r)
    ix = np.searchsorted(xe, np.round(lo[:, 0] / r) * r)
    iy = np.searchsorted(ye, np.round(lo[:, 1] / r) * r)
    dz = hi[:, 2] - lo[:, 2]
    out = {"xe": xe, "ye": ye}
    for name, v in (("eps_f_max", ef[web]), ("eps_xx", exx[web])):
        num = np.zeros((ye.size - 1, xe.size - 1))
        den = np.zeros_like(num)
        np.add.at(num, (iy, ix), v * dz)
        np.add.at(den, (iy, ix), dz)
        out[name] = num / np.where(den > 0, den, 1.0)
    return out


def web_stress_state(h5: Path, step: int, case: dict) -> dict[str, float]:
    """Where the web is damaged and how it is stressed at ``step`` of the fields file
    ``h5``: volume fractions
    of the web with ``D > 0.5`` (``damaged``), of those the part whose most compressive
    principal stress exceeds in magnitude 3 x the largest (``compressed``: a strut, crushing
    side) vs the rest (tension cracks), and the volume-weighted 1 % quantile and minimum of
    the most compressive principal stress ``sig_3`` (Pa) over the web."""
    import h5py

    with h5py.File(h5, "r") as f:
        X = f["Mesh/mesh/geometry"][...]
        T = f["Mesh/mesh/topology"][...]
        mat = f[f"Function/material/{step}"][:, 0]
        D = f[f"Function/D/{step}"][:, 0]
        sig = f[f"Function/sig/{step}"][...].reshape(-1, 3, 3)
    web = np.isclose(mat, _web_material(case))
    xc = X[T[web]]
    vol = np.prod(xc.max(axis=1) - xc.min(axis=1), axis=1)  # axis-aligned hexahedra
    s = np.linalg.eigvalsh(0.5 * (sig[web] + sig[web].transpose(0, 2, 1)))
    s1, s3 = s[:, -1], s[:, 0]
    dmg = D[web] > 0.5
    comp = dmg & (s3 < 0) & (-s3 > 3.0 * np.maximum(s1, 0.0))
    order = np.argsort(s3)
    cum = np.cumsum(vol[order]) / vol.sum()
    return {"damaged": float(vol[dmg].sum() / vol.sum()),
            "compressed": float(vol[comp].sum() / vol.sum()),
            "tension": float(vol[dmg & ~comp].sum() / vol.sum()),
            "sig3_q01": float(s3[order][np.searchsorted(cum, 0.01)]),
            "sig3_min": float(s3.min()), "sig1_max": float(s1.max())}


def plot_crack(h5: Path, step: int, force: float, case: dict, png: Path) -> None:
    import matplotlib.pyplot as plt

    m = web_map(h5, step, case)
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for ax, name, cmap in ((axes[0], "eps_f_max", "magma_r"), (axes[1], "eps_xx", "RdBu_r")):
        img = m[name]
        if name == "eps_xx":
            v = float(np.abs(img).max()) or 1.0
            pc = ax.pcolormesh(m["xe"], m["ye"], img, cmap=cmap, vmin=-v, vmax=v)
        else:
            pc = ax.pcolormesh(m["xe"], m["ye"], img, cmap=cmap, vmin=0.0)
        fig.colorbar(pc, ax=ax, label=name)
        ax.set_aspect("equal")
        ax.set_ylabel("y (m)")
    axes[0].set_title(f"web at {1e-6 * force:.2f} MN (step {step}), mean over the thickness")
    axes[1].set_xlabel("x (m)")
    fig.tight_layout()
    fig.savefig(png, dpi=130)
    plt.close(fig)


def plot_rebar(h5: Path | None, step: int, force: float, png: Path) -> float | None:
    """Bars of the front face (z > 0) coloured by axial plastic strain at ``step`` of the
    rebar file ``h5``; returns its max (None without a file)."""
    import h5py
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    if h5 is None:
        return None
    with h5py.File(h5, "r") as f:
        X = f["Mesh/mesh/geometry"][...]
        T = f["Mesh/mesh/topology"][...]
        ep = f[f"Function/rebar_eps_p/{step}"][:, 0]
    seg = X[T]
    front = (seg[:, :, 2] > 0).all(axis=1)
    fig, ax = plt.subplots(figsize=(8, 3.2))
    lc = LineCollection(seg[front][:, :, :2], array=np.abs(ep[front]), cmap="viridis", lw=2)
    ax.add_collection(lc)
    ax.autoscale()
    ax.set_aspect("equal")
    fig.colorbar(lc, ax=ax, label="|axial plastic strain|")
    ax.set_title(f"front-face bars at {1e-6 * force:.2f} MN (step {step})")
    fig.tight_layout()
    fig.savefig(png, dpi=130)
    plt.close(fig)
    return float(np.abs(ep).max()) if ep.size else 0.0


def summary(c: dict[str, np.ndarray], rows: list[dict]) -> list[str]:
    F = force_of(c)
    its = c["newton_iterations"][1:]
    mean, mx = (its.mean(), int(its.max())) if its.size else (0.0, 0)
    # rows, not the last step number: a step taken back (loading.max_step_backs) is skipped
    gaps = int(c["step"][-1]) + 1 - c["step"].size
    lines = [f"steps {c['step'].size - 1}" + (f" ({gaps} abandoned and redone)" if gaps else "")
             + f", cuts {int(c['cuts'].sum())} in committed steps, Newton iterations per "
             f"step mean {mean:.2f} max {mx}",
             f"peak force {1e-6 * F.max():.4f} MN, min force {1e-6 * F.min():.4f} MN, "
             f"u9-u10 at peak {1e3 * c['u9_u10'][int(np.argmax(F))]:.4f} mm"]
    for k in ("w_D_total", "w_mu_total", "w_steel_dissipation", "w_ext_total"):
        if k in c:
            lines.append(f"{k} at the end {c[k][-1]:.6g} J")
    for r in rows:
        s = (f"half-cycle {r['half_cycle']}: peak {1e-6 * r['peak_force']:.3f} MN at u9-u10 "
             f"{1e3 * r['u9_u10_peak']:.2f} mm (end {1e3 * r['u9_u10_end']:.2f} mm), loop "
             f"{r['loop_area']:.4g} J, damage {r['dissipated_damage']:.4g} J, friction "
             f"{r['dissipated_friction']:.4g} J, steel {r['dissipated_steel']:.4g} J")
        if "balance_error" in r:
            s += (f", external work {r['external_work']:.4g} J, balance error "
                  f"{r['balance_error']:.2%}, stored at its end {r['stored_end']:.4g} J")
        lines.append(s)
    return lines


_HEADER = re.compile(r"qfwall run: (\d+) cells, (\d+) dofs, \d+ points/cell, (\d+) rank")
_TIMERS = re.compile(r"timers \(s, this rank\): (.*) total ([0-9.]+);.*Newton attempts "
                     r"(\d+) \((\d+) iterations\), not converged (\d+) \((\d+) iterations\)")
_LINSOLVE = re.compile(r"linear solver \(this rank\): (\d+) factorisations \(([0-9.]+) s\), "
                       r"(\d+) back-substitutions \(([0-9.]+) s\)")
_FLOOR = re.compile(r"attempts accepted at the residual floor: (\d+)")
_MEMORY = re.compile(r"attempts started with the secant matrix \(solver.secant_memory\): (\d+)")
_CARRIED = re.compile(r"attempts on carried factors \(solver.carry_iterations\): (\d+), "
                      r"converged (\d+), iterations of the others (\d+)")


def cost_lines(folder: Path, c: dict[str, np.ndarray]) -> list[str]:
    """The run's cost from the driver's last line in ``log.txt`` (rank 0's timers and its
    count of Newton attempts; a restarted run appends to the log, its parts are summed):
    wall clock of the run loop, share of each phase, attempts Newton did not converge and
    every Newton iteration done."""
    log = folder / "log.txt"
    if not log.exists():
        return []
    text = log.read_text()
    head = _HEADER.findall(text)
    timers = _TIMERS.findall(text)
    if not head or not timers:
        return []
    phases: dict[str, float] = {}
    total, n_all, failed = 0.0, 0, [0, 0]
    for body, t, _, its, n_failed, its_failed in timers:
        vals = body.split()
        for k, v in zip(vals[::2], vals[1::2], strict=True):
            phases[k] = phases.get(k, 0.0) + float(v)
        total += float(t)
        n_all += int(its)
        failed = [failed[0] + int(n_failed), failed[1] + int(its_failed)]
    committed = int(c["newton_iterations"].sum())
    cells, dofs, ranks = head[-1]
    share = ", ".join(f"{k} {v / total:.0%}" for k, v in phases.items()) if total else ""
    other = total - sum(phases.values())
    lines = [f"run: {cells} cells, {dofs} dofs, {ranks} rank(s), {len(timers)} part(s); wall "
             f"clock {total:.1f} s (rank 0): {share}, other {other / total:.0%}",
             f"failed attempts {failed[0]} ({failed[1]} Newton iterations); Newton "
             f"iterations in all {n_all} ({committed} in committed steps)"]
    lin = _LINSOLVE.findall(text)
    if len(lin) == len(timers):  # (older logs lack the line)
        n_f, t_f, n_b, t_b = (sum(float(x[i]) for x in lin) for i in range(4))
        lines.append(f"linear solver (rank 0): {n_f:.0f} factorisations ({t_f:.1f} s, "
                     f"{t_f / max(n_f, 1):.3f} s each), {n_b:.0f} back-substitutions "
                     f"({t_b:.1f} s)")
    for pattern, label in ((_FLOOR, "attempts accepted at the residual floor "
                                     "(solver.floor_factor)"),
                           (_MEMORY, "attempts started with the secant matrix "
                                     "(solver.secant_memory)")):
        found = pattern.findall(text)
        if found:  # (only logged with the option on)
            lines.append(f"{label}: {sum(int(x) for x in found)}")
    carried = _CARRIED.findall(text)
    if carried:
        tries, conv, wasted = (sum(int(x[i]) for x in carried) for i in range(3))
        lines.append(f"steps tried on carried factors (solver.carry_iterations): {tries}, "
                     f"converged {conv}; the others' iterations {wasted}")
    return lines


def peak_lines(fields: dict[int, Path], c: dict[str, np.ndarray], case: dict) -> list[str]:
    """Web stress state (:func:`web_stress_state`) at the written step (``fields``, from
    :func:`written_steps`) nearest the peak force, and at the last written step when the
    run went past the peak."""
    F = force_of(c)
    steps = c["step"].astype(int)
    k = int(np.argmax(np.abs(F)))
    out = []
    for label, i in (("peak", k), ("end", F.size - 1)):
        if label == "end" and i == k:
            continue
        # (the end: the last committed step written; a run stopped right after a step-back
        # has the abandoned step's fields beyond its last row of curves.csv)
        step = nearest_written_step(fields, c, float(abs(F[i]))) if label == "peak" \
            else max(set(fields).intersection(steps.tolist()), default=None)
        if step is None:
            continue
        j = int(np.flatnonzero(steps == step)[0])
        st = web_stress_state(fields[step], step, case)
        out.append(f"web at the {label} (step {step}, {1e-6 * F[j]:.3f} MN): D > 0.5 in "
                   f"{st['damaged']:.1%} of the web ({st['tension']:.1%} tension cracks, "
                   f"{st['compressed']:.1%} compression-dominated), sig_3 1 % quantile "
                   f"{1e-6 * st['sig3_q01']:.2f} MPa, min {1e-6 * st['sig3_min']:.2f} MPa, "
                   f"sig_1 max {1e-6 * st['sig1_max']:.2f} MPa")
    return out


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", help="run folder (qfwall run ... --out DIR)")
    parser.add_argument("--compare", nargs="*", default=[], metavar="DIR",
                        help="other run folders overlaid on the force curve")
    parser.add_argument("--loads", nargs="*", type=float, default=[2.0, 4.2],
                        help="force levels (MN) of the crack-pattern and rebar figures")


def main(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    folder = Path(args.dir)
    try:
        c, case = read_run(folder)
        runs = [(folder, c, case)] + [(Path(d), *read_run(Path(d))) for d in args.compare]
    except (FileNotFoundError, ValueError) as exc:
        raise SystemExit(str(exc)) from exc
    for f, cc, _ in runs:
        if "u9_u10" not in cc:
            raise SystemExit(f"qfwall report: {f}/curves.csv has no u9_u10 column")
    plot_force(runs, folder / "force_u9_u10.png")
    rows = energy_table(c, case)
    write_csv(rows, folder / "energy.csv")
    if rows:
        plot_energy(rows, folder / "energy.png")
    lines = summary(c, rows)
    fields = written_steps(folder)  # step -> file, read once
    rebar = written_steps(folder, "rebar", "rebar_eps_p")
    for load in args.loads:
        step = nearest_written_step(fields, c, 1e6 * load)
        if step is None:
            lines.append(f"{load} MN: no written fields (or fields.h5 unreadable)")
            continue
        i = int(np.flatnonzero(c["step"].astype(int) == step)[0])
        F = float(force_of(c)[i])
        plot_crack(fields[step], step, F, case, folder / f"crack_{load:g}MN.png")
        ep = plot_rebar(rebar.get(step), step, F, folder / f"rebar_{load:g}MN.png")
        lines.append(f"{load} MN: step {step} at {1e-6 * F:.3f} MN"
                     + (f", max |rebar plastic strain| {ep:.3g}" if ep is not None else ""))
    lines += peak_lines(fields, c, case)
    lines += cost_lines(folder, c)
    (folder / "report.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0
