"""``qfwall point`` and the demos under demos/material (fast settings), envelope physics."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import make

from qfwall.cases.config import CaseError
from qfwall.cases.point import run_case
from qfwall.material import biaxial_envelope, uniaxial_stress

DEMOS = Path(__file__).resolve().parents[2] / "demos" / "material"
FAST = {"envelope.toml": ["loading.angles=8", "loading.steps=80", "loading.u_max=4e-3"],
        # 20 steps per segment reach a limit point of the lateral equilibrium (non-associated
        # sliding makes K_yy negative; no sigma_yy = 0 state near the committed one): 60 pass
        "deep_compression.toml": ["loading.steps=60"]}


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("demo", sorted(p.name for p in DEMOS.glob("*.toml")))
def test_demo_fast(demo, tmp_path):
    out = tmp_path / "out"
    assert run_case(DEMOS / demo, out, FAST.get(demo, ["loading.steps=20"])) == 0
    assert (out / "case.toml").is_file() and (out / "log.txt").is_file()
    if demo == "envelope.toml":
        rows = read_csv(out / "envelope.csv")
        assert (out / "envelope.png").stat().st_size > 10_000
        assert all(r["reached"] == "1" for r in rows)
        t = [r for r in rows if float(r["angle_deg"]) == 0.0]
        assert all(abs(float(r["sxx"]) - 3e6) < 0.15e6 for r in t)  # coarse steps: E eps0
    else:
        rows = read_csv(out / "curves.csv")
        assert len(rows) > 20
        for name in ("stress_strain", "damage", "theta", "energies"):
            assert (out / f"{name}.png").stat().st_size > 10_000
        for r in rows:
            assert float(r["w_D"]) >= 0 and float(r["w_mu"]) >= 0
            assert 0 <= float(r["D"]) < 1
    # the resolved case re-runs as is
    assert run_case(out / "case.toml", tmp_path / "again") == 0


def test_cli_command_and_errors(tmp_path):
    case = tmp_path / "c.toml"
    case.write_text('[material]\nformulation = "mazars"\nclosure = false\n'
                    "[[loading.segments]]\nstrain = [2e-4]\n")
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "qfwall", "point", str(case), "--out", str(out),
           "--set", "loading.steps=50", "--set", "output.plots=false"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    rows = read_csv(out / "curves.csv")
    # uniaxial: peak E eps0 at eps0 then the softening of spec §1
    s = np.array([float(r["sxx"]) for r in rows])
    e = np.array([float(r["exx"]) for r in rows])
    assert s.max() == pytest.approx(3e6, rel=1e-9) and e[s.argmax()] == pytest.approx(1e-4)
    assert np.abs([float(r["syy"]) for r in rows]).max() < 1e-3
    with pytest.raises(CaseError, match="nu"):
        run_case(case, tmp_path / "bad", ["material.nu=0.7"])
    with pytest.raises(CaseError, match="unknown key"):
        run_case(case, tmp_path / "bad", ["material.Gf=10.0"])
    with pytest.raises(CaseError, match="control"):
        run_case(case, tmp_path / "bad", ["loading.control='eexsss'"])
    # G_F / h alternative to B0
    assert run_case(case, tmp_path / "gf", ["material.G_F=100.0", "material.h=0.05",
                                            "output.plots=false"]) == 0
    with pytest.raises(CaseError, match="largest admissible size"):
        run_case(case, tmp_path / "gf2", ["material.G_F=100.0", "material.h=1.0"])


def test_biaxial_envelope_physics():
    """Fig. 4.14: uniaxial points equal the uniaxial-stress peaks; symmetric in xx <-> yy;
    k0 (dissipation) leaves the tension quadrant and widens compression."""
    angles = np.radians([0.0, 45.0, 90.0, 180.0, 225.0, 270.0])
    pm = make(formulation="mazars", closure=False, friction=False)
    pd = make(formulation="dissipation", k0=0.2, closure=False, friction=False)
    rm = biaxial_envelope(pm, angles, 6e-3, 600)
    rd = biaxial_envelope(pd, angles, 6e-3, 600)
    assert rm["reached"].all() and rd["reached"].all()
    e = -np.linspace(0, 6e-3, 601)[1:]
    for p, r in ((pm, rm), (pd, rd)):
        assert r["sig_peak"][0, 0] == pytest.approx(p.E * p.eps0, rel=1e-3)
        sc = uniaxial_stress(p, e)["stress"][:, 0, 0].min()
        assert r["sig_peak"][3, 0] == pytest.approx(sc, rel=1e-6)
        assert np.allclose(r["sig_peak"][[2, 5]], r["sig_peak"][[0, 3]][:, ::-1], rtol=1e-6,
                           atol=1.0)
        assert abs(r["sig_peak"][[0, 2, 3, 5], 1 - np.array([0, 1, 0, 1])]).max() < 1.0
    assert np.allclose(rd["sig_peak"][:3], rm["sig_peak"][:3], rtol=1e-9)  # tension unchanged
    assert np.all(np.abs(rd["sig_peak"][3:]) >= np.abs(rm["sig_peak"][3:]))
    assert abs(rd["sig_peak"][4, 0]) > 1.5 * abs(rm["sig_peak"][4, 0])
