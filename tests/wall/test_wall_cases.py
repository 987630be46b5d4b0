"""The wall demo cases: contents against the spec and the geometry file, elastic stiffness
convergence with h, a short cycle in CI (energy balance, report), 1 vs 2 ranks."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import wall_run  # noqa: E402

from qfwall.cases.config import load_case  # noqa: E402
from qfwall.cases.report import (  # noqa: E402
    energy_table,
    force_of,
    half_cycles,
    history_column,
    read_run,
)
from qfwall.cases.report import main as report_main  # noqa: E402
from qfwall.cases.run import resolve_case  # noqa: E402
from qfwall.fem.meshes.wall_geometry import load_geometry, wall_layout  # noqa: E402

CASES = ("monotonic", "cyclic", "alternated")
LEVELS = [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5]


@pytest.mark.parametrize("name", CASES)
def test_case_file_matches_spec_and_geometry(name):
    case = resolve_case(load_case(wall_run.DEMOS / f"{name}.toml"))
    g = load_geometry(wall_run.DEMOS / case["mesh"]["geometry"])
    lay = wall_layout(g)
    # prestress: 4 x 0.5 MN down at the anchor points, held (not x load factor)
    pf = case["point_forces"]
    assert len(pf) == 4 and not any(p["loaded"] for p in pf)
    assert np.allclose(sorted(map(tuple, (p["point"] for p in pf))),
                       sorted(map(tuple, lay.points["anchors"])))
    assert np.allclose([p["force"] for p in pf], [[0, -g["anchors"]["force"], 0]] * 4)
    # horizontal load: 1 MN per unit load factor on the left loading face (alternated: the
    # left jack pushes for F > 0, the right one for F < 0)
    area = g["top_beam"]["height"] * g["top_beam"]["thickness"]
    if name == "alternated":
        left, right = case["tractions"]
        assert (left["boundary"], left["sign"]) == ("loading_left", "positive")
        assert (right["boundary"], right["sign"]) == ("loading_right", "negative")
    else:
        (left,) = case["tractions"]
        assert left["boundary"] == "loading_left" and left["sign"] == "both"
    for t in case["tractions"]:
        assert t["loaded"]
        assert np.isclose(t["traction"][0] * area, 1e6) and t["traction"][1:] == [0.0, 0.0]
    mon = {m["name"]: m for m in case["monitors"]}
    # the force column (N): -(sum of the clamped x reactions)
    assert (mon["force"]["kind"], mon["force"]["boundary"], mon["force"]["scale"]) == \
        ("reaction", "clamped", -1.0)
    assert case["mesh"]["geometry"] == "geometry.toml"  # relative to the case file
    assert np.allclose(mon["u9_u10"]["point"], lay.points["p9"][0])
    assert np.allclose(mon["u9_u10"]["point2"], lay.points["p10"][0])
    assert np.allclose(mon["u8"]["point"], lay.points["p8"][0])
    assert case["dirichlet"][0]["boundary"] == "clamped"
    assert case["loading"]["reaction_boundary"] == "clamped"
    # the two documented deviations from the spec (continuity of sigma(eps) for Newton)
    web = case["materials"]["web"]
    assert (web["closure_floor"], web["open_crack_cap"]) == (1.0, True)
    lc = case["loading"]
    # the history gives force levels (MN); every step advances u9_u10 toward the next one
    assert (lc["control"], lc["targets"], lc["monitor"]) == ("indirect", "load", "u9_u10")
    h = lc["history"]
    if name == "monotonic":
        assert h == [0.0, 5.0]
    elif name == "cyclic":
        assert h == [0.0] + [x for lv in LEVELS for x in (lv, 0.0)]
    else:
        assert h == [0.0] + [x for lv in LEVELS for x in (lv, 0.0, -lv, 0.0)]


def _elastic(tmp_path: Path, h: float) -> float:
    """Secant stiffness F / (u9 - u10) of the elastic wall (web elastic, no rebar)."""
    d = wall_run.run(wall_run.DEMOS / "monotonic.toml", tmp_path / f"e{h}",
                     [f"mesh.size={h}", f"mesh.beam_size={h}", "materials.web.elastic=true",
                      "loading.history=[0.0, 1.0]", "loading.increment=1.0",
                      "output.fields=false"], drop=("rebar", "wall"))
    row = d.rows[-1]
    return -row["reaction"] / row["u9_u10"]


def test_elastic_stiffness_converges_with_h(tmp_path):
    """P1 hexahedra are too stiff: K decreases with h, the differences shrink, and the
    Richardson extrapolation (in-plane sizes 0.15, 0.075, 0.05 m) is within 2 % of the finest.

    The observed order is low (~0.4 measured): the re-entrant corners where the web meets
    the beams are singular, and the 4 element layers through the web thickness (fixed by the
    bar planes for h >= 0.045) are not refined in this sequence."""
    hs = np.array([0.15, 0.075, 0.05])
    K = np.array([_elastic(tmp_path, h) for h in hs])
    assert K[0] > K[1] > K[2] > 0
    r = (K[0] - K[1]) / (K[1] - K[2])
    ps = np.linspace(0.3, 4.0, 3701)
    p = ps[np.argmin(np.abs((hs[0]**ps - hs[1]**ps) / (hs[1]**ps - hs[2]**ps) - r))]
    assert p > 0.3, (K, p)
    K_inf = K[2] - (K[1] - K[2]) * hs[2]**p / (hs[1]**p - hs[2]**p)
    assert abs(K[2] - K_inf) < 0.02 * K_inf, (K, p, K_inf)


@pytest.fixture(scope="module")
def short_cycle(tmp_path_factory):
    """One load-unload cycle to 0.3 MN at the CI size (the web starts cracking at ~0.1 MN)."""
    out = tmp_path_factory.mktemp("wall") / "cycle"
    wall_run.run(wall_run.DEMOS / "cyclic.toml", out,
                 ["loading.history=[0.0, 0.3, 0.0]", "loading.increment=3e-5",
                  "loading.max_increment=3e-5", "solver.rtol=1e-4",  # the balance at 1e-4
                  "output.residuals=true"])
    return out


def test_short_cycle_energy_balance(short_cycle):
    c, case = read_run(short_cycle)
    assert np.allclose(c["force"], -c["reaction"], rtol=1e-12)
    assert {"u9_u10", "force", "reaction", "w_D_total", "w_mu_total", "w_steel_dissipation",
            "u_loading_left", "u_anchors_y"} <= set(c)
    # global equilibrium: -sum of clamped x reactions = applied force, to the Newton tolerance
    # (solver.rtol 1e-4 of the load norms: well under 5 kN)
    err = np.abs(force_of(c) - 1e6 * c["load_factor"]).max()
    assert err < 5e3, err
    # the force levels are reached exactly (landing steps under force control)
    lam = c["load_factor"]
    assert lam.max() == 0.3 and lam[-1] == 0.0 and np.all(np.diff(c["control"])[:2] > 0)
    assert half_cycles(history_column(c, case)) == [(0, len(c["step"]) - 1)]
    (row,) = energy_table(c, case)
    assert row["dissipated_damage"] > 0  # the cycle cracks the web
    assert row["balance_error"] < 0.01, row
    # external work = stored + dissipated, the stored part non-negative (unloaded start; at
    # this level no crack closes and reopens under shear, see report.stored_energy)
    dissipated = sum(row[f"dissipated_{k}"] for k in ("damage", "friction", "steel"))
    assert 0.0 <= row["stored_end"] < row["external_work"], row
    assert abs(row["external_work"] - row["stored_end"] - dissipated) < 0.01 * row["external_work"]
    # loading branch alone: external work = stored + dissipated within 1 % too
    i_peak = int(np.argmax(c["load_factor"]))
    assert (row["u9_u10_peak"], row["u9_u10_end"]) == (c["u9_u10"][i_peak], c["u9_u10"][-1])
    from qfwall.cases.report import external_work, internal_work
    W, Wi = external_work(c, 0, i_peak, case), internal_work(c, 0, i_peak)
    assert abs(W - Wi) < 0.01 * W


def test_report_writes_figures(short_cycle):
    assert report_main(Namespace(dir=str(short_cycle), compare=[], loads=[0.3])) == 0
    for name in ("force_u9_u10.png", "energy.png", "energy.csv", "crack_0.3MN.png",
                 "rebar_0.3MN.png", "report.txt"):
        assert (short_cycle / name).stat().st_size > 0, name
    # the cost lines (from log.txt) against the per-attempt residual log of the run
    attempts = [json.loads(line) for line in open(short_cycle / "residuals.jsonl")]
    failed = [len(a["residuals"]) - 1 for a in attempts if not a["newton_converged"]]
    total = sum(len(a["residuals"]) - 1 for a in attempts)
    text = (short_cycle / "report.txt").read_text()
    assert f"failed attempts {len(failed)} ({sum(failed)} Newton iterations)" in text, text
    assert f"Newton iterations in all {total} (" in text, text
    n_f, n_b = map(int, re.search(r"linear solver \(rank 0\): (\d+) factorisations .*, (\d+) "
                                  r"back-substitutions", text).groups())
    assert 0 < n_f <= n_b and n_f <= total + len(attempts), (n_f, n_b, total)
    shares = re.search(r"wall clock [0-9.]+ s \(rank 0\): (.*)", text).group(1)
    assert abs(sum(int(v) for v in re.findall(r"(-?\d+)%", shares)) - 100) <= 3, shares


@pytest.mark.mpi
def test_monotonic_same_curve_on_two_ranks(tmp_path):
    """The first steps of the monotonic case (random eps0 keyed by global cell index)."""
    sets = ["loading.history=[0.0, 0.5]", "loading.increment=1.5e-5",
            "loading.max_increment=1.5e-5", "loading.max_steps=4", "output.fields=false",
            "solver.rtol=1e-6",  # (the case's 5e-3 would compare Newton's tolerance)
            "solver.floor_factor=0"]  # (nor a floor iterate that rounding may pick apart)
    curves = {}
    for n in (1, 2):
        out = tmp_path / f"r{n}"
        r = subprocess.run(["mpirun", "-n", str(n), sys.executable, wall_run.__file__,
                            str(wall_run.DEMOS / "monotonic.toml"), str(out), *sets],
                           capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
        curves[n] = read_run(out)[0]
    a, b = curves[1], curves[2]
    assert np.array_equal(a["load_factor"], b["load_factor"])
    for k in ("u9_u10", "w_D_total", "w_ext_total"):
        scale = np.abs(a[k]).max()
        assert np.allclose(a[k], b[k], rtol=0, atol=1e-9 * scale), k


@pytest.mark.mpi
def test_restart_on_another_partition(tmp_path):
    """A 2-rank checkpoint restored on 1 and on 2 ranks gives the same continuation: fields
    by dof coordinates, quadrature states by original cell index, bar elements by their
    midpoints (the owners of the wall's shared vertices change from run to run, so even a
    2-rank restart used to fail: 'could not broadcast input array', session 10)."""
    import shutil

    sets = ["loading.history=[0.0, 0.3]", "loading.load_increment=0.05",
            "loading.max_load_increment=0.05", "output.fields=false",
            "output.checkpoint_every=2", "solver.rtol=1e-6", "solver.floor_factor=0"]

    def mpi(n, out, more):
        r = subprocess.run(["mpirun", "-n", str(n), sys.executable, wall_run.__file__,
                            str(wall_run.DEMOS / "monotonic.toml"), str(out), *more],
                           capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]

    a, b = tmp_path / "a", tmp_path / "b"
    mpi(2, a, [*sets, "loading.max_steps=3"])
    shutil.copytree(a, b)
    mpi(1, a, ["--restart", *sets])
    mpi(2, b, ["--restart", *sets])
    for d in (a, b):
        assert "restart from checkpoint at step 2" in (d / "log.txt").read_text()
    ca, cb = read_run(a)[0], read_run(b)[0]
    assert ca["step"].size > 4 and np.array_equal(ca["load_factor"], cb["load_factor"])
    assert ca["load_factor"][-1] == pytest.approx(0.3)
    # same states up to the rank count's rounding. With the case's rtol (5e-3) Newton carries
    # that rounding into its iterates (1.1e-5 x scale on w_steel_elastic at the last step,
    # 1.5e-5 on one CI run, session 22), which measures the tolerance, not the restart; with
    # rtol 1e-6 both continuations agree to the 12 digits of curves.csv (measured)
    for k in ("u9_u10", "w_D_total", "w_ext_total", "w_steel_elastic"):
        scale = np.abs(ca[k]).max()
        assert scale > 0 and np.allclose(ca[k], cb[k], rtol=0, atol=1e-9 * scale), k


def test_case_toml_written(short_cycle):
    case = tomllib.loads((short_cycle / "case.toml").read_text())
    assert case["mesh"]["kind"] == "wall" and case["mesh"]["size"] == 0.15


def test_restart_keeps_both_series_and_report_reads_them(tmp_path):
    """A restarted run writes fields_from_step<N>.xdmf and rebar_from_step<N>.xdmf (the
    series before the restart are kept) and ``qfwall report`` finds steps in either."""
    from qfwall.cases.report import written_steps
    from qfwall.cases.run import run_case

    out = tmp_path / "r"
    sets = ["loading.history=[0.0, 0.3]", "loading.load_increment=0.05",
            "loading.max_load_increment=0.05", "output.every=1", "output.checkpoint_every=2"]
    wall_run.run(wall_run.DEMOS / "monotonic.toml", out, sets + ["loading.max_steps=3"])
    case = resolve_case(load_case(wall_run.DEMOS / "monotonic.toml", wall_run.FAST + sets))
    run_case(case, out, restart=True, base_dir=wall_run.DEMOS)
    c, _ = read_run(out)
    steps = c["step"].astype(int)
    assert steps[-1] > 3 and np.array_equal(steps, np.arange(steps.size))
    fields, rebar = written_steps(out), written_steps(out, "rebar", "rebar_eps_p")
    assert set(fields) == set(steps) == set(rebar)
    assert {p.name for p in fields.values()} == {"fields.h5", "fields_from_step2.h5"}
    assert {p.name for p in rebar.values()} == {"rebar.h5", "rebar_from_step2.h5"}
    load = float(force_of(c)[-1]) / 1e6
    assert report_main(Namespace(dir=str(out), compare=[], loads=[load])) == 0
    assert (out / f"crack_{load:g}MN.png").stat().st_size > 0
    assert (out / f"rebar_{load:g}MN.png").stat().st_size > 0


def test_report_end_is_the_last_committed_step(monkeypatch):
    """A run stopped right after a step-back has the abandoned step's fields beyond the last
    row of curves.csv: the report's "end" line takes the last committed step that was
    written (a stand-in for the field reader)."""
    from qfwall.cases import report

    seen: list[int] = []

    def state(h5, step, case):
        seen.append(step)
        return {"damaged": 0.5, "tension": 0.3, "compressed": 0.2, "sig3_q01": -1e7,
                "sig3_min": -2e7, "sig1_max": 1e6}

    monkeypatch.setattr(report, "web_stress_state", state)
    c = {"step": np.array([0.0, 1.0, 2.0, 3.0]), "force": np.array([0.0, 2e6, 3e6, 1e6])}
    fields = {s: Path("fields.h5") for s in (0, 1, 2, 3, 4)}  # 4: abandoned
    lines = report.peak_lines(fields, c, {})
    assert seen == [2, 3] and "step 3, 1.000 MN" in lines[1]
