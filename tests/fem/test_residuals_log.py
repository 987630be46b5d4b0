"""``output.residuals``: residuals.jsonl holds one line per Newton attempt, in order; the
last attempt of every step is the committed one."""

from __future__ import annotations

import json

from conftest import bar_case


def _lines(out):
    return [json.loads(s) for s in (out / "residuals.jsonl").read_text().splitlines()]


def test_residuals_jsonl_one_line_per_attempt(run, tmp_path):
    sets = ["output.png=false", "output.fields=false", "output.residuals=true",
            "loading.max_steps=12"]
    starts = []

    def hook(it):  # the 4th attempt (step 3) fails (forced) at its second iteration
        if it == 0:
            starts.append(it)
        return it == 1 and len(starts) == 4

    for out, h in ((tmp_path / "plain", None), (tmp_path / "cut", hook)):
        d = run(bar_case(sets), out, newton_hook=h)
        lines = _lines(out)
        assert [x["step"] for x in lines] == sorted(x["step"] for x in lines)
        for row in d.rows:
            last = [x for x in lines if x["step"] == row["step"]][-1]
            assert last["newton_converged"]
            assert len(last["residuals"]) == row["newton_iterations"] + 1
            assert last["lam"] == row["load_factor"]
        assert len(lines) == len(d.rows) + d.cuts_total  # (no load-first attempts here)
    forced = [x for x in _lines(tmp_path / "cut") if "forced failure" in x["reason"]]
    assert len(forced) == 1 and not forced[0]["newton_converged"]
    assert len(forced[0]["residuals"]) == 1  # iteration 0's residual, failed at iteration 1
