"""The ``--out`` folder every case writes: resolved ``case.toml``, ``log.txt``, CSV curves.

Only rank 0 writes the shared files (pass ``rank``); nothing is written outside ``out``.
"""

from __future__ import annotations

import csv
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TextIO

from qfwall.cases.config import dump_toml


class RunLog:
    """Progress lines to stdout and ``out/log.txt`` (rank 0 only), with elapsed time."""

    def __init__(self, out: Path | None, rank: int = 0, stream: TextIO | None = None):
        self.rank = rank
        self.t0 = time.perf_counter()
        self.stream = stream or sys.stdout
        self.file = open(out / "log.txt", "a") if (out is not None and rank == 0) else None

    def __call__(self, text: str) -> None:
        if self.rank != 0:
            return
        line = f"[{time.perf_counter() - self.t0:9.2f} s] {text}"
        print(line, file=self.stream, flush=True)
        if self.file:
            self.file.write(line + "\n")
            self.file.flush()

    def close(self) -> None:
        if self.file:
            self.file.close()
            self.file = None


def prepare_out(out: str | Path, resolved: Mapping, rank: int = 0) -> Path:
    """Create ``out`` and write the resolved case as ``out/case.toml`` (rank 0)."""
    out = Path(out)
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        (out / "case.toml").write_text(
            "# resolved case: defaults filled in and --set overrides applied\n"
            + dump_toml(resolved)
        )
    return out


def truncate_curves(path: Path, step: int) -> None:
    """Keep the header and the rows of ``curves.csv`` with ``step <= step`` (a restart
    appends after them; a step taken back is dropped)."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines(keepends=True)
    keep = [lines[0]] + [ln for ln in lines[1:] if ln.strip() and int(ln.split(",")[0]) <= step]
    path.write_text("".join(keep))


class CurveWriter:
    """``curves.csv`` written row by row (flushed), so an interrupted run keeps its steps."""

    def __init__(self, path: Path, columns: Sequence[str], rank: int = 0, append: bool = False):
        self.columns = list(columns)
        self.rank = rank
        self.path = path
        self._f = None
        if rank == 0:
            new = not (append and path.exists())
            self._f = open(path, "w" if new else "a", newline="")
            self._w = csv.writer(self._f)
            if new:
                self._w.writerow(self.columns)
                self._f.flush()

    def write(self, row: Mapping[str, float]) -> None:
        if self._f is None:
            return
        missing = [c for c in self.columns if c not in row]
        if missing:
            raise KeyError(f"curves.csv row lacks columns {missing}")
        cells = [row[c] for c in self.columns]
        self._w.writerow([f"{x:.12g}" if isinstance(x, float) else x for x in cells])
        self._f.flush()

    def keep_steps(self, step: int) -> None:
        """Drop the rows whose ``step`` column exceeds ``step`` (a step taken back)."""
        if self._f is None:
            return
        self._f.close()
        truncate_curves(self.path, step)
        self._f = open(self.path, "a", newline="")
        self._w = csv.writer(self._f)

    def close(self) -> None:
        if self._f:
            self._f.close()
            self._f = None
