"""A file STOP in the output folder ends a run cleanly: files closed, checkpoint written, and
``--restart`` continues it as if it had never stopped."""

from __future__ import annotations

import h5py
import numpy as np
from conftest import bar_case

from qfwall.cases.run import build_driver, run_case
from qfwall.fem.driver import STOP_FILE

SETS = ["output.png=false", "output.checkpoint_every=5", "loading.history=[0.0, 0.6]"]


def _assert_restart_continues(case: dict, out, n_done: int) -> None:
    """``--restart`` from ``out`` gives rows ``n_done:`` of the uninterrupted run."""
    rest = run_case(case, out, restart=True)
    ref = run_case(case, None)
    assert [r["step"] for r in rest.rows] == [r["step"] for r in ref.rows[n_done:]]
    for key in ("load_factor", "u_end", "reaction", "w_D_total"):
        np.testing.assert_allclose([r[key] for r in rest.rows],
                                   [r[key] for r in ref.rows[n_done:]], rtol=1e-9, atol=1e-12)


def test_stop_file_ends_the_run_and_restart_continues(tmp_path):
    case = bar_case(SETS)
    out = tmp_path / "run"
    d = build_driver(case, out)
    log = d.log

    def touch_after_step_3(msg: str) -> None:
        log(msg)
        if msg.startswith("step    3 "):
            (out / STOP_FILE).touch()

    d.log = touch_after_step_3
    try:
        d.run()
    finally:
        log.close()
    assert [r["step"] for r in d.rows] == [0, 1, 2, 3]
    assert not (out / STOP_FILE).exists()  # consumed: a restart does not stop at once
    with h5py.File(out / "fields.h5", "r") as f:  # closed, readable: every written step
        assert len(f["Function/u"]) == 4
    # the checkpoint of step 3 (not a multiple of checkpoint_every) continues the run
    _assert_restart_continues(case, out, 4)


def test_stop_file_before_the_first_step_writes_the_step_0_checkpoint(tmp_path):
    """STOP found at step 0 (no periodic checkpoint yet): the checkpoint of step 0 is written
    and ``--restart`` gives the uninterrupted run."""
    case = bar_case(SETS)
    out = tmp_path / "run"
    out.mkdir()
    (out / STOP_FILE).touch()
    first = run_case(case, out)
    assert [r["step"] for r in first.rows] == [0]
    _assert_restart_continues(case, out, 1)
