"""docker/check-image: build docker/Dockerfile with podman (no daemon) and smoke-test the image.

The slow test runs the script for real. It needs root and podman (or apt-get to install it) on
a real host: the project environment of ``docker/run`` is a chroot (and the image a container)
where podman cannot run, so there it skips and says so. Run it on the host, e.g. with any
Python that has pytest (the test needs no part of the FE stack):
``python3 -m pytest tests/docker -m slow -p no:cacheprovider``, or run ``docker/check-image``.
``QFWALL_CHECK_IMAGE_ARGS`` (shell words) adds options, e.g. ``--main-job CMD`` or ``--patch F``.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "docker" / "check-image"


def _cannot_build() -> str | None:
    """Why podman cannot build images here, or None when it can."""
    if Path("/.qfwall-packages").exists():
        return ("inside the docker/run chroot (the project environment): podman cannot run "
                "nested here; run docker/check-image (or this test with -m slow) on the host")
    if os.geteuid() != 0:
        return "not root: podman build --isolation chroot and mmdebstrap need root"
    if shutil.which("podman") is None:
        if shutil.which("apt-get") is None:
            return "no podman and no apt-get to install it"
    else:  # /.dockerenv alone proves nothing: this sandbox is a container where podman works
        r = subprocess.run(["podman", "info"], capture_output=True, text=True, timeout=60)
        if r.returncode != 0:
            return f"podman does not work here: {r.stderr.strip()[-300:]}"
    if shutil.which("git") is None:
        return "no git (the build context is git archive HEAD)"
    return None


def _run(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout)


def test_usage_and_bad_input():
    """--help prints the usage (exit 2); a bad package name or option is refused up front,
    naming the value, before podman is touched."""
    r = _run("--help")
    assert r.returncode == 2
    assert "usage: docker/check-image" in r.stderr and "--add-package PKG" in r.stderr
    r = _run("--add-package", "Not A Package")
    assert r.returncode == 1 and "'Not A Package' is not a Debian package name" in r.stderr
    r = _run("--frobnicate")
    assert r.returncode == 2 and "unknown argument '--frobnicate'" in r.stderr


@pytest.mark.slow
def test_image_builds_and_passes_smoke_checks():
    """The image builds from a clean copy of HEAD and every smoke check passes inside it."""
    reason = _cannot_build()
    if reason:
        pytest.skip(reason)
    r = _run(*shlex.split(os.environ.get("QFWALL_CHECK_IMAGE_ARGS", "")), timeout=3600)
    summary = r.stdout[r.stdout.find("== docker/check-image summary"):]
    assert r.returncode == 0, summary + r.stderr[-3000:]
    for check in ("packages", "doctor", "tests"):
        assert any(line.split()[:2] == [check, "PASS"] for line in summary.splitlines()), (
            f"{check} did not pass:\n{summary}")
    assert "missing: none" in summary
    main = [line.split() for line in summary.splitlines() if "main-job" in line]
    assert main and main[0][1] in ("PASS", "SKIP"), summary
