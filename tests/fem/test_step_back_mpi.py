"""``loading.max_step_backs`` on 2 ranks: the forced dead end of ``test_bar.py``'s
step-back test, redone the same way, gives the serial rows.

Also a script: ``[mpirun -n N] python3 tests/fem/test_step_back_mpi.py OUT.json`` runs the
case below and writes the rows and the step-back count (rank 0)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from conftest import run_script

HERE = Path(__file__).resolve().parent

SETS = ["output.png=false", "output.fields=false", "loading.max_steps=14",
        "loading.max_step_backs=1"]


def _script(out: Path) -> None:
    from conftest import bar_case
    from mpi4py import MPI

    from qfwall.cases.run import build_driver

    d = build_driver(bar_case(SETS), None)
    # every attempt of step 7 fails (the committed rows and the step-back count are the same
    # on every rank, so every rank fails the same iterations)
    d.newton.fail_hook = lambda it: len(d.rows) == 7 and d.step_backs == 0
    d.run()
    if MPI.COMM_WORLD.rank == 0:
        out.write_text(json.dumps({"rows": d.rows, "step_backs": d.step_backs}))


def _run(tmp_path: Path, n: int) -> dict:
    return run_script(__file__, tmp_path / f"np{n}.json", n)


@pytest.mark.mpi
def test_step_back_same_rows_on_one_and_two_ranks(tmp_path):
    """One step-back on both; the same committed steps (step 6 abandoned), load factors and
    Newton iterations, reactions within 1e-6 of the peak."""
    a, b = _run(tmp_path, 1), _run(tmp_path, 2)
    assert a["step_backs"] == b["step_backs"] == 1
    steps = [r["step"] for r in a["rows"]]
    assert 6 not in steps and steps[6] == 7
    assert steps == [r["step"] for r in b["rows"]]
    for key in ("load_factor", "newton_iterations"):
        assert [r[key] for r in a["rows"]] == pytest.approx([r[key] for r in b["rows"]],
                                                            rel=1e-9, abs=1e-12)
    peak = max(abs(r["reaction"]) for r in a["rows"])
    for x, y in zip(a["rows"], b["rows"], strict=True):
        assert y["reaction"] == pytest.approx(x["reaction"], abs=1e-6 * peak)


if __name__ == "__main__":
    sys.path.insert(0, str(HERE))
    _script(Path(sys.argv[1]))
