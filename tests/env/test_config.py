"""Case-file machinery shared by every command: overrides, validation, TOML round trip."""

from __future__ import annotations

import tomllib

import pytest

from qfwall.cases.config import (
    REQUIRED,
    CaseError,
    Key,
    ListOf,
    Table,
    dump_toml,
    in_range,
    parse_overrides,
    positive,
    resolve,
)

SCHEMA = {
    "mesh": {"size": Key(0.1, "element size (m)", float, check=positive),
             "kind": Key("box", "mesh kind", str, choices=("box", "file"))},
    "materials": Table({"E": Key(REQUIRED, "Young's modulus (Pa)", float, check=positive),
                        "nu": Key(0.2, "Poisson's ratio", float,
                                  check=in_range(-1, 0.5, True, True))}),
    "loading": {"segments": ListOf({"to": Key(REQUIRED, "target", float),
                                    "steps": Key(10, "steps", int, check=positive)})},
}


def test_overrides_parse_toml_values_and_bare_strings():
    o = parse_overrides(["mesh.size=0.05", "mesh.kind=file", "a.b.c=[1, 2]", "x.flag=true"])
    assert o == {"mesh": {"size": 0.05, "kind": "file"}, "a": {"b": {"c": [1, 2]}},
                 "x": {"flag": True}}
    with pytest.raises(CaseError, match="section.key=value"):
        parse_overrides(["nonsense"])


def test_resolve_fills_defaults_and_converts():
    r = resolve({"materials": {"web": {"E": 30e9}}, "loading": {"segments": [{"to": 1}]}}, SCHEMA)
    assert r["mesh"] == {"size": 0.1, "kind": "box"}
    assert r["materials"]["web"] == {"E": 30e9, "nu": 0.2}
    assert r["loading"]["segments"] == [{"to": 1.0, "steps": 10}]
    assert isinstance(r["loading"]["segments"][0]["to"], float)


@pytest.mark.parametrize(
    "data, words",
    [
        ({"mesh": {"sise": 0.1}}, ["mesh.sise", "0.1", "size"]),
        ({"mesh": {"size": -1.0}}, ["mesh.size", "-1.0", "> 0"]),
        ({"mesh": {"kind": "sphere"}}, ["mesh.kind", "sphere", "'box'"]),
        ({"materials": {"web": {"E": 1e9, "nu": 0.5}}}, ["materials.web.nu", "0.5", "(-1, 0.5)"]),
        ({"materials": {"web": {}}}, ["materials.web.E", "required"]),
        ({"mesh": {"size": "big"}}, ["mesh.size", "'big'", "float"]),
    ],
)
def test_resolve_errors_name_key_value_and_valid(data, words):
    with pytest.raises(CaseError) as exc:
        resolve(data, SCHEMA)
    for w in words:
        assert w in str(exc.value)


def test_dump_toml_round_trip():
    data = {"title": "wall \"A\"", "mesh": {"size": 0.1, "n": 3, "on": True, "v": [1.0, 2.5]},
            "materials": {"web": {"E": 3e10, "sub": {"x": 1}}},
            "loading": {"segments": [{"to": 1.0, "steps": 5}, {"to": -1.0, "steps": 7}]}}
    assert tomllib.loads(dump_toml(data)) == data


def test_cli_reports_bad_keys_without_traceback(tmp_path):
    import subprocess

    case = tmp_path / "c.toml"
    case.write_text("[material]\nE = 30e9\n")
    r = subprocess.run(["qfwall", "point", str(case), "--out", str(tmp_path / "o"),
                        "--set", "mesh.sise=1"], capture_output=True, text=True)
    assert r.returncode == 2
    assert "unknown key 'mesh'" in r.stderr and "Traceback" not in r.stderr
