"""Case files: TOML loading, ``--set`` overrides, schema validation, resolved dump.

A schema is a nested ``dict`` whose leaves are :class:`Key` objects::

    SCHEMA = {
        "mesh": {"size": Key(0.02, "element size h (m)", float, check=positive)},
        "materials": Table({...}),          # a table of user-named sub-tables
    }

:func:`resolve` fills defaults, converts types and rejects unknown keys with a message
naming the key, the value and what is valid. :func:`dump_toml` writes the resolved case
back (``case.toml`` in every output folder). Every command uses these, so every case file
behaves the same way.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REQUIRED = object()


class CaseError(ValueError):
    """A case file or override is invalid (the message names key, value and what is valid)."""


@dataclass
class Key:
    """One documented key: default (``REQUIRED`` if none), doc, type, optional checks."""

    default: Any
    doc: str
    type: type | tuple[type, ...] | None = None
    choices: tuple | None = None
    check: Callable[[Any], str | None] | None = None  # returns an error text or None

    def convert(self, path: str, value: Any) -> Any:
        t = self.type
        if t is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if t is not None and not isinstance(value, t):
            names = t.__name__ if isinstance(t, type) else " or ".join(x.__name__ for x in t)
            raise CaseError(f"{path} = {value!r}: expected {names}")
        if isinstance(value, float) and not math.isfinite(value):
            raise CaseError(f"{path} = {value!r}: must be a finite number")
        if self.choices is not None and value not in self.choices:
            valid = ", ".join(map(repr, self.choices))
            raise CaseError(f"{path} = {value!r}: valid values are {valid}")
        if self.check is not None:
            err = self.check(value)
            if err:
                raise CaseError(f"{path} = {value!r}: {err}")
        return value


@dataclass
class Table:
    """A table of user-named entries, each validated with ``entry`` (e.g. ``[materials.web]``)."""

    entry: dict
    doc: str = ""
    default: dict = field(default_factory=dict)


@dataclass
class ListOf:
    """An array of tables (``[[loading.segments]]``), each validated with ``entry``."""

    entry: dict
    doc: str = ""
    default: list = field(default_factory=list)


def positive(x: float) -> str | None:
    return None if x > 0 else "must be > 0"


def non_negative(x: float) -> str | None:
    return None if x >= 0 else "must be >= 0"


def in_range(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False):
    """A check for ``lo <= x <= hi`` (open ends on request)."""

    def check(x: float) -> str | None:
        ok_lo = x > lo if lo_open else x >= lo
        ok_hi = x < hi if hi_open else x <= hi
        if ok_lo and ok_hi:
            return None
        return f"must be in {'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"

    return check


def parse_overrides(items: list[str] | None) -> dict:
    """``["mesh.size=0.05", "loading.name='x'"]`` -> nested dict (values parsed as TOML).

    A value that is not valid TOML is taken as a string, so ``--set m.formulation=mazars``
    works without quotes.
    """
    out: dict = {}
    for item in items or []:
        if "=" not in item:
            raise CaseError(f"--set {item!r}: expected section.key=value")
        path, text = item.split("=", 1)
        keys = [k.strip() for k in path.strip().split(".")]
        if not all(keys):
            raise CaseError(f"--set {item!r}: empty key in {path!r}")
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        node = out
        for k in keys[:-1]:
            node = node.setdefault(k, {})
            if not isinstance(node, dict):
                raise CaseError(f"--set {item!r}: {k!r} is both a value and a table")
        node[keys[-1]] = value
    return out


def merge(base: dict, extra: Mapping) -> dict:
    """Deep merge ``extra`` into a copy of ``base`` (tables merge, values replace)."""
    out = dict(base)
    for k, v in extra.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(dict(out[k]), v)
        else:
            out[k] = v
    return out


def read_toml(path: str | Path, missing: str) -> dict:
    """Parse a TOML file; ``missing`` is the error text when it does not exist."""
    path = Path(path)
    if not path.is_file():
        raise CaseError(missing)
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{path}: invalid TOML: {exc}") from exc


def load_case(path: str | Path, overrides: list[str] | None = None) -> dict:
    """Read a TOML case file and apply ``--set`` overrides (not yet validated)."""
    data = read_toml(path, f"case file {str(path)!r} not found")
    return merge(data, parse_overrides(overrides))


def resolve(data: Mapping, schema: Mapping, where: str = "") -> dict:
    """Validate ``data`` against ``schema``: defaults filled, unknown keys rejected."""
    if not isinstance(data, Mapping):
        raise CaseError(f"{where or 'case'} = {data!r}: expected a table")
    unknown = sorted(set(data) - set(schema))
    if unknown:
        k = unknown[0]
        p = f"{where}.{k}" if where else k
        valid = ", ".join(sorted(schema))
        raise CaseError(f"unknown key {p!r} (value {data[k]!r}); valid keys here: {valid}")
    out: dict = {}
    for name, spec in schema.items():
        p = f"{where}.{name}" if where else name
        present = name in data
        if isinstance(spec, Key):
            if not present:
                if spec.default is REQUIRED:
                    raise CaseError(f"missing required key {p!r}: {spec.doc}")
                out[name] = spec.default
            else:
                out[name] = spec.convert(p, data[name])
        elif isinstance(spec, Table):
            entries = data.get(name, spec.default)
            if not isinstance(entries, Mapping):
                raise CaseError(f"{p} = {entries!r}: expected a table of named tables")
            out[name] = {k: resolve(v, spec.entry, f"{p}.{k}") for k, v in entries.items()}
        elif isinstance(spec, ListOf):
            items = data.get(name, spec.default)
            if not isinstance(items, list):
                raise CaseError(f"{p} = {items!r}: expected an array of tables ([[{p}]])")
            out[name] = [resolve(v, spec.entry, f"{p}[{i}]") for i, v in enumerate(items)]
        elif isinstance(spec, Mapping):
            out[name] = resolve(data.get(name, {}), spec, p)
        else:  # pragma: no cover - schema bug
            raise TypeError(f"bad schema entry at {p}: {spec!r}")
    return out


def document(schema: Mapping, where: str = "") -> str:
    """Markdown list of every key with its default and doc (for ``--help-keys`` and README)."""
    lines = []
    for name, spec in schema.items():
        p = f"{where}.{name}" if where else name
        if isinstance(spec, Key):
            d = "required" if spec.default is REQUIRED else f"default {spec.default!r}"
            extra = f"; one of {', '.join(map(repr, spec.choices))}" if spec.choices else ""
            lines.append(f"- `{p}` ({d}{extra}): {spec.doc}")
        elif isinstance(spec, (Table, ListOf)):
            form = f"[{p}.NAME]" if isinstance(spec, Table) else f"[[{p}]]"
            lines.append(f"- `{form}`: {spec.doc}")
            lines.append(document(spec.entry, f"{p}.NAME" if isinstance(spec, Table) else f"{p}[]"))
        else:
            lines.append(document(spec, p))
    return "\n".join(x for x in lines if x)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isfinite(v):
            return repr(v)
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if v is None:
        raise CaseError("None cannot be written to TOML")
    return _toml_value(float(v)) if hasattr(v, "__float__") else _toml_value(str(v))


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else _toml_value(k)


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, Mapping) for x in v)


def dump_toml(data: Mapping, prefix: str = "") -> str:
    """Write nested dicts (and arrays of tables) as TOML; inverse of ``tomllib.loads``."""
    scalars, tables, arrays = [], [], []
    for k, v in data.items():
        if isinstance(v, Mapping):
            tables.append((k, v))
        elif _is_table_array(v):
            arrays.append((k, v))
        else:
            scalars.append(f"{_toml_key(k)} = {_toml_value(v)}")
    parts = ["\n".join(scalars)] if scalars else []
    for k, v in tables:
        name = f"{prefix}{_toml_key(k)}"
        body = dump_toml(v, name + ".")
        has_scalars = any(not isinstance(x, Mapping) and not _is_table_array(x) for x in v.values())
        parts.append((f"[{name}]\n" if has_scalars or not v else "") + body)
    for k, v in arrays:
        name = f"{prefix}{_toml_key(k)}"
        for item in v:
            parts.append(f"[[{name}]]\n" + dump_toml(item, name + "."))
    return "\n\n".join(p.strip("\n") for p in parts if p.strip()) + "\n"


# --- the command-line front of the case commands (run, point, lattice, identify) ----------
def add_case_arguments(parser, case_help: str = "case file (TOML)") -> None:
    """``CASE``, ``--out DIR``, repeatable ``--set section.key=value`` and ``--keys``
    (alias ``--help-keys``): the arguments every case command shares."""
    parser.add_argument("case", nargs="?", help=case_help)
    parser.add_argument("--out", help="output folder")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override a key of the case file (repeatable)")
    parser.add_argument("--keys", "--help-keys", dest="keys", action="store_true",
                        help="print every case key with its default and meaning, and exit")


def case_from_args(args, resolver: Callable[[dict], dict],
                   keys_doc: Callable[[], str]) -> tuple[dict, dict] | None:
    """``(raw, resolved)`` case of a command line (:func:`add_case_arguments`), or ``None``
    after printing the key list (``--keys``). A missing argument or a bad case raises
    :class:`CaseError` (``qfwall`` prints it as one line after the command's name and exits
    with status 2; programmatic callers get the exception)."""
    if args.keys:
        print(keys_doc())
        return None
    if not args.case or not args.out:
        raise CaseError("give CASE.toml and --out DIR (or --keys)")
    raw = load_case(args.case, args.set)
    try:
        return raw, resolver(raw)
    except CaseError:
        raise
    except ValueError as exc:  # a resolver's own check (e.g. a lattice spec)
        raise CaseError(str(exc)) from exc
