"""PNG figures of a run folder, made in-process with matplotlib."""

from __future__ import annotations

import csv
from pathlib import Path


def read_curves(path: Path) -> dict[str, list[float]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in (rows[0] if rows else {})}


def plot_curve(curves: Path, png: Path, x: str = "control", y: str = "reaction") -> None:
    """Load-displacement curve ``y`` against ``x`` (columns of ``curves.csv``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = read_curves(curves)
    if not data:
        return
    if x not in data:
        raise ValueError(f"output.curve_x = {x!r}: not a column of curves.csv "
                         f"({', '.join(data)})")
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot(data[x], data[y], "o-", ms=2.5, lw=1)
    ax.set_xlabel(x)
    ax.set_ylabel(f"{y} (N)")
    ax.ticklabel_format(style="sci", scilimits=(-3, 4))
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png, dpi=130)
    plt.close(fig)
