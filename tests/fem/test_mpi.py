"""The same curve (random fields included) on 1 and 2 ranks, through the CLI under mpirun."""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest
from conftest import DEMO, ROOT

RANDOM = ["--set", "materials.concrete.eps0_law=normal", "--set", "materials.concrete.eps0_cv=0.08",
          "--set", "materials.weak.eps0_law=normal", "--set", "materials.weak.eps0_cv=0.08",
          "--set", "materials.concrete.B0_law=lognormal", "--set", "materials.concrete.B0_cv=0.1",
          "--set", "random.seed=7", "--set", "output.png=false", "--set", "mesh.size=0.02"]


def _run(out, nranks: int, extra=(), read: bool = True):
    cmd = [sys.executable, "-m", "qfwall", "run", str(DEMO), "--out", str(out), *RANDOM, *extra]
    if nranks > 1:
        cmd = [shutil.which("mpirun"), "-n", str(nranks), *cmd]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    if not read:
        return None
    with open(out / "curves.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    h5 = sorted(out.glob("fields*.h5"))[0]  # fields.h5 (restart writes fields_from_stepN)
    with h5py.File(h5, "r") as f:
        t = sorted(f["Function/eps0"].keys(), key=float)[0]
        eps0 = np.sort(f[f"Function/eps0/{t}"][:].ravel())
        B0 = np.sort(f[f"Function/B0/{t}"][:].ravel())
    return {float(r["load_factor"]): float(r["reaction"]) for r in rows}, eps0, B0


@pytest.mark.mpi
def test_same_curve_on_one_and_two_ranks(tmp_path):
    """Random eps0 and B0 fields; the 2-rank run also exercises restart under MPI."""
    c1, e1, b1 = _run(tmp_path / "r1", 1)
    # the 2-rank run is interrupted after 12 steps and restarted from its step-10 checkpoint
    stop = ["--set", "loading.max_steps=12", "--set", "output.checkpoint_every=5"]
    _run(tmp_path / "r2", 2, stop, read=False)
    c2, e2, b2 = _run(tmp_path / "r2", 2, ["--restart", "--set", "output.checkpoint_every=5"])
    assert "restart from checkpoint at step 10" in (tmp_path / "r2" / "log.txt").read_text()
    # the random fields are the same cell values (outputs are ordered differently per rank)
    np.testing.assert_array_equal(e1, e2)
    np.testing.assert_array_equal(b1, b2)
    assert e1.std() / e1.mean() > 0.04  # the field is really random
    peak = max(abs(v) for v in c1.values())
    r1 = {round(k, 12): v for k, v in c1.items()}
    r2 = {round(k, 12): v for k, v in c2.items()}
    common = sorted(set(r1) & set(r2))
    assert len(common) >= 0.8 * min(len(c1), len(c2))
    for lam in common:
        assert abs(r1[lam] - r2[lam]) <= 1e-6 * peak, (lam, r1[lam], r2[lam])
    assert min(abs(v) for v in c1.values() if v) < 0.05 * peak  # went through the softening
