"""The ``qfwall`` command: one sub-command per case kind.

Each sub-command lives in a module of :mod:`qfwall.cases` (or :mod:`qfwall.doctor`) that
exposes ``configure(parser)`` (adds its arguments) and ``main(args) -> int``. Modules are
imported only when their command runs, so ``qfwall --version`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

from qfwall import __version__

#: command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("qfwall.cases.run", "run a finite-element case file (bar, wall, ...)"),
    "point": ("qfwall.cases.point", "drive the continuum law at one material point"),
    "lattice": ("qfwall.cases.lattice", "run lattice virtual tests and campaigns"),
    "identify": ("qfwall.cases.identify", "identify continuum parameters from the lattice"),
    "report": ("qfwall.cases.report", "post-process a finished run folder"),
    "doctor": ("qfwall.doctor", "print the versions of the stack and check it works"),
}


def _available() -> dict[str, tuple[str, str]]:
    """Commands whose module exists in this checkout."""
    found = {}
    for name, (module, text) in COMMANDS.items():
        try:
            spec = importlib.util.find_spec(module)
        except ModuleNotFoundError:
            spec = None
        if spec is not None:
            found[name] = (module, text)
    return found


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, tuple[str, str]]]:
    parser = argparse.ArgumentParser(
        prog="qfwall",
        description="qfwall: cyclic cracking of quasi-brittle materials (Vassaux 2015) on FEniCSx.",
    )
    parser.add_argument("--version", action="version", version=f"qfwall {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    commands = _available()
    for name, (_, text) in commands.items():
        sub.add_parser(name, help=text, description=text, add_help=False)
    return parser, commands


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser, commands = build_parser()
    if not argv or argv[0] not in commands:
        args = parser.parse_args(argv)
        parser.print_help()
        return 0 if not argv else 2
    name = argv[0]
    module = importlib.import_module(commands[name][0])
    sub = argparse.ArgumentParser(prog=f"qfwall {name}", description=commands[name][1])
    module.configure(sub)
    args = sub.parse_args(argv[1:])
    from qfwall.cases.config import CaseError

    try:
        return int(module.main(args) or 0)
    except CaseError as exc:  # bad input: one clear line, no traceback
        print(f"qfwall {name}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
