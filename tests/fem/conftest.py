"""Helpers of the fem tests: build a case from the demo or from a dict, run it in-process."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from qfwall.cases.config import load_case, merge
from qfwall.cases.run import resolve_case, run_case

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "demos" / "bar_tension.toml"


def bar_case(overrides: list[str] | None = None, extra: dict | None = None,
             edit=None) -> dict:
    """The bar_tension demo, resolved, with ``--set`` overrides, a merged dict and an
    ``edit(data)`` callback (for arrays of tables, which ``--set`` cannot index)."""
    data = load_case(DEMO, overrides)
    if extra:
        data = merge(data, extra)
    if edit is not None:
        edit(data)
    return resolve_case(data)


def run_script(script: str | Path, out: Path, nranks: int, *args: str) -> dict:
    """``[mpirun -n N] python3 SCRIPT [ARGS] OUT`` from the repository root (a test file that
    is also a script writing JSON to OUT on rank 0); the JSON it wrote."""
    cmd = [sys.executable, str(script), *args, str(out)]
    if nranks > 1:
        cmd = [shutil.which("mpirun"), "-n", str(nranks), *cmd]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return json.loads(Path(out).read_text())


@pytest.fixture
def run():
    """``run(case, out=None, **kw)`` -> Driver."""

    def _run(case, out=None, **kw):
        return run_case(case, out, **kw)

    return _run
