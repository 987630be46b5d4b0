"""Rebars embedded in dolfinx meshes (block system [u, theta]), on 1 and 2 ranks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import embed_checks
import pytest

CHECKS = Path(__file__).with_name("embed_checks.py")


@pytest.mark.parametrize("name", sorted(embed_checks.CHECKS))
def test_embedded_serial(name):
    embed_checks.CHECKS[name]()


@pytest.mark.mpi
def test_embedded_two_ranks():
    r = subprocess.run(["mpirun", "-n", "2", sys.executable, str(CHECKS)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    for name in embed_checks.CHECKS:
        assert f"{name}: ok" in r.stdout
