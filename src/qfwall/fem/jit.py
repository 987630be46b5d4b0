"""Compiler flags of the hot forms' generated C (the residual, the Newton matrices, the strain
interpolation): dolfinx JIT-compiles FFCx's code with ``-O2`` by default.

Why not the default: on the wall (P1 hexahedra, 8 quadrature points, quadrature-function
coefficients) the generated element kernels are most of the assembly time, and with
``-O3 -ffast-math`` gcc vectorises their quadrature sums (``-O3`` alone does not): on a box
of 6859 hexahedra, serial, the secant matrix assembles in 54 against 110 ms, the consistent
one in 73 against 133 ms, the residual in 3.4 against 5.5 ms, the strain in 3.9 against
4.9 ms (``docker/run python3 benchmarks/fem_jit.py``, session 24).
``-fno-finite-math-only`` keeps NaN and Inf arithmetic IEEE (a failed quadrature point's
NaN must reach the residual norm, never vanish into a comparison); what fast-math still
allows is reassociation of sums, so matrices and vectors differ from the ``-O2`` ones in the
last bits only. No ``-march``: the JIT cache (``~/.cache/fenics``) does not know the CPU,
and a container image may move between machines.

``QFWALL_JIT_CFLAGS`` (environment, space separated) replaces the flags, e.g.
``QFWALL_JIT_CFLAGS="-O2 -g0"`` for dolfinx's own.
"""

from __future__ import annotations

import os

DEFAULT_CFLAGS = ("-O3", "-ffast-math", "-fno-finite-math-only", "-g0")


def cflags() -> list[str]:
    """The flags in use: ``QFWALL_JIT_CFLAGS`` when set (non-empty), else the defaults."""
    env = os.environ.get("QFWALL_JIT_CFLAGS", "").split()
    return env or list(DEFAULT_CFLAGS)


def jit_options() -> dict:
    """``jit_options`` for ``dolfinx.fem.form`` / ``dolfinx.fem.Expression``."""
    return {"cffi_extra_compile_args": cflags()}
