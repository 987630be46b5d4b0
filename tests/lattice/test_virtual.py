"""Every virtual test kind runs on a small lattice and gives physically signed answers;
the demos' fast settings run through the ``qfwall lattice`` command."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qfwall.lattice.run import run_test

ROOT = Path(__file__).resolve().parents[2]
SMALL = {"width": 0.05, "height": 0.05, "l_p": 0.01}


def test_compression_confinement_by_k_p():
    """Glued supports (k_p = 1) carry more than sliding ones (k_p = 0) in compression."""
    peaks = []
    for k_p in (0.0, 1.0):
        r = run_test({"specimen": SMALL, "test": {"kind": "compression", "k_p": k_p},
                      "loading": {"path": [0.0, -1.5e-3], "increment": 5e-5}}, 1)
        assert r.curves["stress"][1] < 0
        peaks.append(-r.curves["stress"].min())
    assert peaks[1] > peaks[0]


def test_shear_and_biaxial_paths():
    s = run_test({"specimen": SMALL, "test": {"kind": "shear"},
                  "loading": {"path": [0.0, 1e-3], "increment": 5e-5}}, 2)
    assert s.curves["stress"][1] > 0 and s.scalars["G"] > 0
    b = run_test({"specimen": SMALL, "test": {"kind": "biaxial", "biaxial_ratio": -0.5},
                  "loading": {"path": [0.0, 5e-4], "increment": 5e-5}}, 2)
    assert b.curves["stress"][1] > 0 > b.curves["stress_xx"][1]


def test_three_point_bending_notched_is_weaker():
    common = {"width": 0.2, "height": 0.05, "l_p": 0.005}
    out = []
    for notches in ([], [[0.095, 0.0, 0.105, 0.01]]):
        r = run_test({"specimen": {**common, "notches": notches},
                      "test": {"kind": "bending", "span": 0.16},
                      "loading": {"path": [0.0, 1e-4], "increment": 5e-6}}, 3)
        out.append(r.scalars["peak"])
        assert r.curves["force"][1] > 0
    assert out[1] < out[0]


def test_cyclic_rotation_perturbation():
    r = run_test({"specimen": {"width": 0.06, "height": 0.12, "l_p": 0.01,
                               "notches": [[0.0, 0.05, 0.01, 0.07], [0.05, 0.05, 0.06, 0.07]]},
                  "test": {"kind": "cyclic", "rotation_alpha": 0.1},
                  "loading": {"path": [0.0, 3e-4, -1e-4], "increment": 2e-5}}, 4)
    c = r.curves
    k = int(np.argmax(c["strain"]))
    # eq. 3.4: theta grows only while loading, then stays
    np.testing.assert_allclose(c["theta"][k], np.arctan(0.1 * 3e-4 * 0.12 / 0.06), rtol=1e-6)
    assert np.all(np.diff(c["theta"][k:]) == 0)
    assert c["n_broken"][-1] > 0 and np.all(c["closed_ratio"] <= 1.0)


@pytest.mark.parametrize("demo,sets", [
    ("tension_gregoire.toml", ["specimen.l_p=0.01", "loading.path=[0.0,3e-4]",
                               "loading.increment=1e-5", "campaign.realizations=2",
                               "campaign.workers=1"]),
    ("cyclic_nouailletas.toml", ["specimen.l_p=0.015", "loading.increment=5e-5"]),
])
def test_demo_fast_setting(tmp_path, demo, sets):
    cmd = [sys.executable, "-m", "qfwall", "lattice", str(ROOT / "demos/lattice" / demo),
           "--out", str(tmp_path / "out")]
    for s in sets:
        cmd += ["--set", s]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    out = tmp_path / "out"
    summary = json.loads((out / "summary.json").read_text())
    n = 2 if "tension" in demo else 1
    assert summary["realizations"] == n and len(summary["per_realization"]) == n
    for k in ("E", "nu", "E_E0", "E_F0"):
        assert k in summary["mean"] and k in summary["cv"]
    for f in ("curves.csv", "case.toml", "log.txt", "response.png", "energies.png",
              "cracks.png", "closure.png"):
        assert (out / f).is_file(), f
    # resume: a second run finds the finished realizations and recomputes none
    again = subprocess.run(cmd, check=True, capture_output=True, text=True)
    assert "already finished" in again.stdout


def test_force_control_matches_displacement_control_elastically():
    common = {"specimen": SMALL, "loading": {"increment": 1.0}}
    d = run_test({**common, "loading": {"path": [0.0, 1e-6], "increment": 1e-6}}, 6)
    f = run_test({**common, "test": {"control": "force"},
                  "loading": {"path": [0.0, 2e4], "increment": 2e4}}, 6)
    assert f.curves["stress"][1] == pytest.approx(2e4)
    # uniform forces vs a rigid platen: same order, not identical boundary conditions
    assert f.scalars["E"] == pytest.approx(d.scalars["E"], rel=0.15)
