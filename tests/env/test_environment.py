"""The environment: imports, versions, MPI, a dolfinx solve, Dockerfile/list consistency."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


def _packages() -> list[str]:
    text = (REPO / "docker" / "debian-packages.txt").read_text()
    return sorted({w for line in text.splitlines() for w in line.split("#")[0].split()})


def test_stack_versions():
    import basix
    import dolfinx
    import mpi4py
    import numba
    from petsc4py import PETSc

    assert dolfinx.__version__.startswith("0.9"), dolfinx.__version__
    assert basix.__version__.startswith("0.9")
    assert mpi4py.__version__.startswith("4.")
    assert tuple(int(x) for x in numba.__version__.split(".")[:2]) >= (0, 59)
    assert PETSc.Sys.hasExternalPackage("mumps")


def test_qfwall_command():
    r = subprocess.run(["qfwall", "--version"], capture_output=True, text=True, check=True)
    import qfwall

    assert r.stdout.strip() == f"qfwall {qfwall.__version__}"
    r = subprocess.run(["qfwall", "doctor", "--no-screenshot"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    for name in ("dolfinx", "basix", "ufl", "petsc4py", "mpi4py", "numba", "gmsh", "meshio",
                 "pyvista", "MUMPS=yes", "Open MPI"):
        assert name in r.stdout


@pytest.mark.mpi
def test_mpirun_two_ranks():
    code = ("from mpi4py import MPI; c = MPI.COMM_WORLD; "
            "s = c.allreduce(c.rank + 1); print(f'rank {c.rank} of {c.size} sum {s}')")
    r = subprocess.run(["mpirun", "-n", "2", sys.executable, "-c", code], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    # OpenMPI 5 may join the two ranks' lines: match records, not lines.
    found = sorted(re.findall(r"rank \d of \d sum \d", r.stdout))
    assert found == ["rank 0 of 2 sum 3", "rank 1 of 2 sum 3"]


def test_dolfinx_poisson_exact():
    """-Δu = f with u = 1 + x² + 2y² on the unit square: P2 is exact up to roundoff."""
    import ufl
    from dolfinx import fem, mesh
    from dolfinx.fem.petsc import LinearProblem
    from mpi4py import MPI

    msh = mesh.create_unit_square(MPI.COMM_WORLD, 8, 8)
    V = fem.functionspace(msh, ("Lagrange", 2))
    x = ufl.SpatialCoordinate(msh)
    u_exact = 1 + x[0] ** 2 + 2 * x[1] ** 2
    uD = fem.Function(V)
    uD.interpolate(lambda X: 1 + X[0] ** 2 + 2 * X[1] ** 2)
    msh.topology.create_connectivity(1, 2)
    facets = mesh.exterior_facet_indices(msh.topology)
    bc = fem.dirichletbc(uD, fem.locate_dofs_topological(V, 1, facets))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    a = ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx
    L = fem.Constant(msh, -6.0) * v * ufl.dx
    opts = {"ksp_type": "preonly", "pc_type": "lu"}
    uh = LinearProblem(a, L, bcs=[bc], petsc_options=opts).solve()
    err = fem.assemble_scalar(fem.form((uh - u_exact) ** 2 * ufl.dx))
    err = np.sqrt(msh.comm.allreduce(err))
    assert err < 1e-10


def test_dockerfile_reads_the_package_list():
    """The Dockerfile installs exactly docker/debian-packages.txt: it COPYs and reads the file
    and names no package itself; docker/run reads the same file."""
    dockerfile = (REPO / "docker" / "Dockerfile").read_text()
    assert re.search(r"^COPY docker/debian-packages\.txt ", dockerfile, re.M)
    assert re.search(r"debian-packages\.txt \| xargs apt-get install", dockerfile)
    assert re.search(r"^ARG BASE=debian:trixie$", dockerfile, re.M)
    assert re.search(r"^FROM \$\{BASE\}$", dockerfile, re.M)
    code = "\n".join(x for x in dockerfile.splitlines() if not x.lstrip().startswith("#"))
    for pkg in _packages():
        assert not re.search(rf"(?<![\w-]){re.escape(pkg)}(?![\w-])", code), (
            f"{pkg} is named in the Dockerfile: install it through docker/debian-packages.txt")
    run = (REPO / "docker" / "run").read_text()
    assert 'LIST="$REPO/docker/debian-packages.txt"' in run
    assert "--include=\"$(packages | paste -sd,)\"" in run


def test_environment_has_every_listed_package():
    """What runs the tests (root, image or host) has every package of the list installed."""
    r = subprocess.run(["dpkg-query", "-W", "-f=${Package} ${Status}\n", *_packages()],
                       capture_output=True, text=True)
    ok = "install ok installed"
    installed = {ln.split()[0] for ln in r.stdout.splitlines() if ln.endswith(ok)}
    assert set(_packages()) <= installed, sorted(set(_packages()) - installed)
