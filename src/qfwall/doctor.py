"""``qfwall doctor``: versions of the stack and quick checks that it works.

Prints dolfinx, basix, ufl, petsc4py/PETSc (and whether MUMPS is there), mpi4py and the MPI
library, numba, gmsh, meshio, pyvista, and whether an off-screen pyvista screenshot works
(under ``xvfb-run`` when there is no display). Exit code 1 if a required piece is missing.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata as md
import os
import shutil
import subprocess
import sys
import tempfile

REQUIRED = ["dolfinx", "basix", "ufl", "petsc4py", "mpi4py", "numba", "gmsh", "meshio", "numpy",
            "scipy", "matplotlib", "h5py", "shapely"]
OPTIONAL = ["pyvista", "adios2"]

_SCREENSHOT = """
import pyvista as pv
pv.OFF_SCREEN = True
p = pv.Plotter(off_screen=True, window_size=(64, 64))
p.add_mesh(pv.Sphere())
img = p.screenshot(return_img=True)
p.close()
assert img.shape[0] == 64 and img.std() > 0, "blank image"
print("ok")
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-screenshot", action="store_true", help="skip the pyvista check")


def _version(name: str) -> str:
    mod = importlib.import_module(name)
    for attr in ("__version__", "version"):
        v = getattr(mod, attr, None)
        if isinstance(v, str):
            return v
    for dist in (name, f"fenics-{name}"):
        try:
            return md.version(dist)
        except md.PackageNotFoundError:
            pass
    sub = getattr(mod, "version", None)
    return str(getattr(sub, "version", "?"))


def screenshot_check() -> str:
    """Render a sphere off screen in a subprocess (under xvfb-run if no DISPLAY)."""
    cmd = [sys.executable, "-c", _SCREENSHOT]
    if not os.environ.get("DISPLAY"):
        xvfb = shutil.which("xvfb-run")
        if xvfb is None:
            return "no display and no xvfb-run (install xvfb)"
        cmd = [xvfb, "-a", *cmd]
    with tempfile.TemporaryDirectory() as tmp:
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=tmp)
        except subprocess.TimeoutExpired:
            return "timed out"
    if r.returncode == 0 and "ok" in r.stdout:
        return "ok" + (" (under xvfb-run)" if cmd[0] != sys.executable else "")
    return "failed: " + (r.stderr.strip().splitlines() or ["?"])[-1]


def main(args: argparse.Namespace) -> int:
    from qfwall import __version__

    print(f"qfwall {__version__}  python {sys.version.split()[0]}  ({sys.executable})")
    missing = []
    for name in REQUIRED + OPTIONAL:
        try:
            v = _version(name)
        except Exception as exc:  # noqa: BLE001 - report every failure
            v = f"MISSING ({type(exc).__name__}: {exc})"
            if name in REQUIRED:
                missing.append(name)
        print(f"  {name:12s} {v}")
    try:
        from petsc4py import PETSc

        ver = ".".join(map(str, PETSc.Sys.getVersion()))
        mumps = PETSc.Sys.hasExternalPackage("mumps")
        scalar = PETSc.ScalarType.__name__
        print(f"  {'PETSc':12s} {ver}  scalar={scalar}  MUMPS={'yes' if mumps else 'NO'}")
        from mpi4py import MPI

        mpi_lib = MPI.Get_library_version().replace("\x00", "").splitlines()[0].strip()
        print(f"  {'MPI library':12s} {mpi_lib}")
        import numba

        print(f"  {'numba cache':12s} {os.environ.get('NUMBA_CACHE_DIR', '(default)')}"
              f"  threads={numba.config.NUMBA_NUM_THREADS}")
    except Exception as exc:  # noqa: BLE001
        print(f"  PETSc/MPI check failed: {exc}")
        missing.append("petsc/mpi")
    if not args.no_screenshot:
        print(f"  {'screenshot':12s} {screenshot_check()}")
    if missing:
        print(f"missing: {', '.join(missing)}: install docker/debian-packages.txt "
              "(docker/run does)")
        return 1
    return 0
