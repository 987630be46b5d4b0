"""Figures of the identification report (matplotlib, Agg): figs. 5.3, 5.4, 5.8-5.10 and
the k0 sensitivity (figs. 4.12-4.13 style). Each function writes one PNG and returns its
file name."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from qfwall.identify.chain import Identification  # noqa: E402
from qfwall.identify.inverse import theta_of_ratio  # noqa: E402


def _save(fig, out: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def tension(res: Identification, out: Path) -> str:
    c = res.curves["tension"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].plot(c["strain"], c["lattice"] / 1e6, "k--", label="lattice (mean)")
    ax[0].plot(c["continuum_strain"], c["continuum"] / 1e6, "C0", label="continuum (1 point)")
    ax[0].set(xlabel="strain", ylabel="stress (MPa)", title="tension response (fig. 5.3)")
    ax[0].legend()
    ax[1].plot(c["strain"], c["lattice_E_E"], "C1--", label="lattice E_E")
    ax[1].plot(c["strain"], c["lattice_E_F"], "C3--", label="lattice E_F")
    ax[1].plot(c["continuum_strain"], c["continuum_E_E"], "C1", label="continuum E_E")
    ax[1].plot(c["continuum_strain"], c["continuum_E_F"], "C3", label="continuum E_F")
    ax[1].set(xlabel="strain", ylabel="energy (J)", title="energies (fig. 5.1)")
    ax[1].legend()
    return _save(fig, out, "tension.png")


def histograms(res: Identification, out: Path) -> str:
    names = ("E_E0", "E_F0", "eps0", "B0")
    fig, axes = plt.subplots(2, 4, figsize=(15, 6.5))
    for j, name in enumerate(names):
        x = np.sort(res.per_realization[name])
        ax, ax2 = axes[0, j], axes[1, j]
        ax.hist(x, bins=max(3, min(20, x.size // 3)), density=True, color="0.8",
                edgecolor="k")
        ecdf = np.arange(1, x.size + 1) / x.size
        ax2.step(x, ecdf, "k", where="post", label="empirical")
        xs = np.linspace(x.min() - 0.2 * np.ptp(x), x.max() + 0.2 * np.ptp(x), 200)
        for k, f in enumerate(f for key, f in res.fits.items()
                              if key.startswith(name + ":")):
            d = f.dist()
            lab = f"{f.law} (KS {f.ks:.3f}, p {f.p_value:.2f})"
            ax.plot(xs, d.pdf(xs), f"C{k}", label=lab)
            ax2.plot(xs, d.cdf(xs), f"C{k}", label=lab)
        ax.set(title=f"{name} (n = {x.size})", ylabel="density")
        ax2.set(xlabel=name, ylabel="CDF")
        ax.legend(fontsize=7)
        ax2.legend(fontsize=7)
    fig.suptitle("histograms with fitted laws (fig. 5.4) and goodness of fit")
    return _save(fig, out, "histograms.png")


def closure(res: Identification, out: Path) -> str | None:
    val = res.curves.get("closure")
    if not val:
        return None
    a0 = res.values["alpha0"]
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for k, v in enumerate(val):
        lab = f"eps_f_max = {v['eps_f_max']:.2e}"
        ax.plot(v["x"], v["closed"], f"C{k}o", ms=2.5, alpha=0.6, label=f"lattice, {lab}")
        ax.plot(v["continuum_ratio"], v["continuum_theta"], f"C{k}-",
                label=f"continuum theta (RMS {v['rms']:.3f})")
    xs = np.linspace(-1, 1, 201)
    ax.plot(xs, theta_of_ratio(xs, a0), "k:", label=f"eq. 4.70 with alpha0 = {a0:.3g}")
    prop = res.inverses["alpha0"].extra.get("proportion", "") if "alpha0" in res.inverses else ""
    ax.set(xlabel="eps / eps_u = tr eps_f / I_max (unloading)",
           ylabel=f"closed-crack proportion ({prop}) / theta",
           title="closure (figs. 5.8-5.9)")
    ax.legend(fontsize=7)
    return _save(fig, out, "closure.png")


def friction(res: Identification, out: Path) -> str | None:
    inv = res.inverses.get("mu0")
    fr = res.curves.get("friction")
    if inv is None or fr is None:
        return None
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    ok = np.isfinite(inv.response)
    ax[0].plot(inv.grid[ok], inv.response[ok], "C0.-", label="continuum E_mu(mu0)")
    if (~ok).any():
        ax[0].plot(inv.grid[~ok], np.zeros((~ok).sum()), "rx",
                   label="rejected: energy balance violated")
    ax[0].axhline(inv.target, color="k", ls="--", label="lattice E_mu")
    ax[0].axvline(inv.value, color="C3", ls=":", label=f"mu0 = {inv.value:.3g}")
    ax[0].set(xlabel="mu0 (sqrt(J2)/tr scale)", ylabel="friction energy, unload-reload (J)"
              if fr.get("window") == "cycle" else "friction energy of the path (J)",
              title="friction energy vs mu0 (fig. 5.10)")
    ax[0].legend(fontsize=8)
    c = fr["continuum"]
    t = np.arange(c["E_mu"].size) / max(c["E_mu"].size - 1, 1)
    tl = np.arange(fr["lattice_E_mu"].size) / max(fr["lattice_E_mu"].size - 1, 1)
    ax[1].plot(tl, fr["lattice_E_mu"], "k--", label="lattice")
    if "lattice_turn" in fr and fr.get("window") == "cycle":
        ax[1].axvline(tl[fr["lattice_turn"]], color="0.6", ls=":",
                      label="unloading starts (compared from here)")
    ax[1].plot(t, c["E_mu"], "C0", label=f"continuum, mu0 = {inv.value:.3g}")
    ax[1].set(xlabel="pseudo-time of the load-unload-reload cycle", ylabel="E_mu (J)",
              title=f"cycle at eps_f_max = {fr['eps_f_max']:.2e}")
    ax[1].legend(fontsize=8)
    return _save(fig, out, "friction.png")


def k0(res: Identification, out: Path) -> str | None:
    c = res.curves.get("k0")
    if not c:
        return None
    fig, axes = plt.subplots(1, len(c), figsize=(5.5 * len(c), 4.2), squeeze=False)
    for ax, (form, d) in zip(axes[0], c.items(), strict=True):
        ax.plot(d["grid"], np.asarray(d["peaks"]) / 1e6, "C0.-", label="continuum peak")
        ax.axhline(d["target"] / 1e6, color="k", ls="--", label="lattice peak")
        ax.axvline(d["value"], color="C3", ls=":", label=f"k0 = {d['value']:.3g}")
        ax.set(xlabel="k0", ylabel=f"{d['test']} peak (MPa)",
               title=f"{d['test']} peak vs k0 ({form}{', the case' if d['main'] else ''})")
        ax.legend(fontsize=8)
    return _save(fig, out, "k0.png")
