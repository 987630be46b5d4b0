"""The wall geometry file and layout (no gmsh, no dolfinx): analytic bar grid and checks."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from qfwall.cases.config import CaseError, Key, resolve
from qfwall.fem.meshes.wall_geometry import (
    GEOMETRY_SCHEMA,
    centred_grid,
    interval_divisions,
    load_geometry,
    wall_layout,
)

GEOMETRY = Path(__file__).resolve().parents[2] / "demos" / "wall" / "geometry.toml"


def _defaults(schema: dict) -> dict:
    return {k: (v.default if isinstance(v, Key) else _defaults(v)) for k, v in schema.items()}


def test_geometry_file_is_complete_and_matches_the_defaults():
    """Every key is written in the documented file, with the schema's default value."""
    data = tomllib.loads(GEOMETRY.read_text())
    assert resolve(data, GEOMETRY_SCHEMA) == _defaults(GEOMETRY_SCHEMA)
    assert {k: set(v) for k, v in data.items()} == \
        {k: set(v) for k, v in GEOMETRY_SCHEMA.items()}
    text = GEOMETRY.read_text()
    for key in ("top_beam", "bottom_beam", "offset", "cover", "spacing", "enabled"):
        line = next(x for x in text.splitlines() if x.startswith(key) or f"[{key}]" in x)
        block = text[text.index(line):].split("\n\n")[0]
        assert "ASSUMED" in block, key


def test_web_bar_grid_is_centred_with_cover():
    lay = wall_layout(load_geometry(GEOMETRY))
    v = lay.bars["vertical_bars"].segments
    h = lay.bars["horizontal_bars"].segments
    assert v.shape == (2 * 28, 2, 3) and h.shape == (2 * 7, 2, 3)
    xs = np.unique(v[:, 0, 0])
    assert np.allclose(np.diff(xs), 0.15) and np.isclose(xs[0], -xs[-1])
    assert 2.1 - xs[-1] >= 0.03 and 2.1 - xs[-1] - 0.15 < 0.03  # no room for one more bar
    ys = np.unique(h[:, 0, 1])
    assert np.allclose(np.diff(ys), 0.15) and np.isclose(ys[0] + ys[-1], 1.05)
    assert np.allclose(np.unique(v[:, 0, 2]), [-0.045, 0.045])
    # analytic lengths: vertical bars from -0.5 to 1.05 + 0.5, horizontal between end bars
    assert np.isclose(lay.bars["vertical_bars"].length, 56 * (0.5 + 1.05 + 0.5))
    assert np.isclose(lay.bars["horizontal_bars"].length, 14 * (xs[-1] - xs[0]))
    assert np.isclose(lay.volume("web"), 4.2 * 1.05 * 0.15)
    # reinforcement ratio of the assumed layout, ~1 % per direction (spec)
    rho_v = 2 * np.pi * 0.012**2 / 4 / (0.15 * 0.15)
    assert 0.009 < rho_v < 0.011


def test_every_bar_and_point_is_on_mesh_planes():
    lay = wall_layout(load_geometry(GEOMETRY, {"beam_bars": {"enabled": True},
                                               "anchors": {"bars": True}}))
    for bs in lay.bars.values():
        for a in range(3):
            c = bs.segments[..., a].ravel()
            assert np.abs(c[:, None] - lay.planes[a][None]).min(axis=1).max() < 1e-12
    for p in lay.points.values():
        for a in range(3):
            assert np.abs(p[:, a, None] - lay.planes[a][None]).min(axis=1).max() < 1e-12
    assert np.allclose(lay.points["p9"], [[0, 1.05, 0]])
    assert np.allclose(lay.points["p10"], [[0, 0, 0]])
    assert np.allclose(np.abs(lay.points["anchors"]), [[2.4, 0, 0.2]] * 4)


def test_divisions_bound_the_element_size():
    lay = wall_layout(load_geometry(GEOMETRY))
    lo, hi = lay.web_box
    for h in (0.10, 0.05, 0.03):
        for a, n in enumerate(interval_divisions(lay, h, 0.2)):
            p = lay.planes[a]
            size = np.diff(p) / n
            web = (p[1:] > lo[a]) & (p[:-1] < hi[a])
            assert size[web].max() <= h + 1e-12
            long = np.diff(p) >= h  # ceil: such an interval's elements are > h/2
            assert (size[web & long] > h / 2).all()
            assert size[~web].max() <= 0.2 + 1e-12


@pytest.mark.parametrize("override,key", [
    ({"web_bars": {"cover": 0.08}}, "web_bars.cover"),
    ({"bottom_beam": {"length": 4.0}}, "bottom_beam.length"),
    ({"anchors": {"z": 0.4}}, "anchors.z"),
    ({"web_bars": {"anchorage_top": 0.7}}, "web_bars.anchorage_top"),
    ({"beam_bars": {"enabled": True, "stirrup_spacing": 0.2}}, "beam_bars.stirrup_spacing"),
    ({"web_bars": {"spacing": -0.1}}, "web_bars.spacing"),
    ({"web": {"colour": 1}}, "web.colour"),
])
def test_bad_geometry_names_the_key(override, key):
    with pytest.raises(CaseError, match=key.replace(".", r"\.")):
        wall_layout(load_geometry(GEOMETRY, override))


def test_centred_grid():
    assert np.allclose(centred_grid(1.0, 0.3, 0.05), [-0.45, -0.15, 0.15, 0.45])
    with pytest.raises(CaseError):
        centred_grid(0.2, 0.3, 0.05)
