"""``qfwall identify`` end to end on a CI-sized campaign (tiny lattice, few realizations),
and its parameter file accepted by the FE solver's configuration loader."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from qfwall.cli import main as cli

DEMO = Path(__file__).resolve().parents[2] / "demos" / "identify" / "gregoire.toml"

#: CI setting of the demo: 8 x 8 particles, 3 tension realizations, one cycle level
FAST = ["lattice.width=0.016", "lattice.height=0.016", "campaign.realizations=3",
        "campaign.cycle_realizations=1", "campaign.peak_realizations=1", "campaign.workers=2",
        "tension.increment=2e-5", "tension.steps=1000", "cracks.levels=[2e-4]",
        "cracks.increment=2e-5", "cracks.steps_per_unit=5e5", "k0.increment=5e-5",
        "k0.contact=false", "k0.points=6", "k0.compression_strain_min=-3e-3", "mu0.points=8",
        "damage.h_c=0.016"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("identify")
    args = ["identify", str(DEMO), "--out", str(out)]
    for s in FAST:
        args += ["--set", s]
    assert cli(args) == 0
    return out


def test_outputs(run):
    for f in ("case.toml", "log.txt", "parameters.toml", "identification.json",
              "report/report.md", "report/tension.png", "report/histograms.png",
              "report/closure.png", "report/k0.png"):
        assert (run / f).is_file(), f
    doc = tomllib.loads((run / "parameters.toml").read_text())
    for sec in ("material", "elasticity", "damage", "cracks", "provenance"):
        assert sec in doc
    d = doc["damage"]
    assert d["eps0"]["distribution"] == "normal" and d["eps0"]["n"] == 3
    assert d["B0"]["h_c"] == 0.016 and d["B0_at_h_c"] > 0 and d["G_F"] > 0
    summary = json.loads((run / "identification.json").read_text())
    # the file's eps0 and G_F are the statistics of the per-realization values
    per = summary["per_realization"]
    assert doc["material"]["eps0"] == pytest.approx(sum(per["eps0"]) / 3, rel=1e-12)
    assert d["G_F"] == pytest.approx(sum(per["E_F0"]) / 3 / (0.016 * 1.0), rel=1e-12)
    report = (run / "report" / "report.md").read_text()
    assert "| E (GPa) |" in report and "37" in report and "Run time of the chain" in report
    for name in ("elastic", "alpha0", "k0"):
        assert name in summary["inverses"]
        assert summary["inverses"][name]["residual"] >= 0


def test_parameter_file_accepted_by_fem_loader(run):
    """[material] used verbatim as a qfwall-run material: the case resolves and the FE
    problem builds its per-cell properties (random eps0, G_F regularised per element)."""
    pytest.importorskip("dolfinx")
    from mpi4py import MPI

    from qfwall.cases.run import resolve_case
    from qfwall.fem.mesh import MESH_BUILDERS
    from qfwall.fem.problem import build_problem
    from qfwall.material import layout as L

    mat = tomllib.loads((run / "parameters.toml").read_text())["material"]
    case = resolve_case({"mesh": {"kind": "box", "length": [0.016, 0.016, 0.016],
                                  "size": 0.008},
                         "materials": {"concrete": dict(mat)},
                         "loading": {"reaction_boundary": "xmax"}})
    assert case["materials"]["concrete"]["eps0"] == mat["eps0"]
    md = MESH_BUILDERS["box"][1](case["mesh"], MPI.COMM_WORLD)
    problem = build_problem(case, md)
    props = problem.state.props
    assert props[:, L.P_E] == pytest.approx(mat["E"])
    assert props[:, L.P_ALPHA0] == pytest.approx(mat["alpha0"])
    assert (props[:, L.P_B0] > 0).all()


def test_bad_keys_are_named(tmp_path, capsys):
    # one line on stderr naming the command and the key, exit status 2
    assert cli(["identify", str(DEMO), "--out", str(tmp_path), "--set",
                "campaign.realizations=0"]) == 2
    assert "qfwall identify: campaign.realizations = 0" in capsys.readouterr().err
    assert cli(["identify", str(DEMO), "--out", str(tmp_path), "--set", "damage.h=0.1"]) == 2
    assert "unknown key 'damage.h'" in capsys.readouterr().err
    assert cli(["identify", "--keys"]) == 0
    assert "campaign.realizations" in capsys.readouterr().out


def test_reuse_lattice_records(run, tmp_path):
    """--lattice-from re-identifies from the saved records: the energy equivalences give
    the same values, another h_c gives B0 of eq. 5.6 at that size."""
    args = ["identify", str(DEMO), "--out", str(tmp_path), "--lattice-from", str(run)]
    for s in FAST + ["damage.h_c=0.008", "mu0.points=4", "k0.points=3", "cracks.passes=1"]:
        args += ["--set", s]
    assert cli(args) == 0
    a = tomllib.loads((run / "parameters.toml").read_text())
    b = tomllib.loads((tmp_path / "parameters.toml").read_text())
    assert b["material"]["eps0"] == a["material"]["eps0"]
    assert b["damage"]["G_F"] == a["damage"]["G_F"]
    assert b["damage"]["B0"]["h_c"] == 0.008
    # B0 = 2h/(G_F - Y0 h) per realization: smaller h, smaller B0 for the same energies
    assert b["damage"]["B0_at_h_c"] < a["damage"]["B0_at_h_c"]
