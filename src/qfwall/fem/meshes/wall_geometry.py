"""Dimensions, bars and points of the ConCrack / CEOS.fr RC shear wall (thesis ch. 5 §3).

Everything comes from one TOML file (``demos/wall/geometry.toml``) validated by
:data:`GEOMETRY_SCHEMA`; :func:`wall_layout` turns it into plain numbers: region boxes, bar
segments per family, named points and the *planes* of the structured mesh. No gmsh here.

Coordinates (m): ``x`` along the wall (origin at the web's mid-length), ``y`` up (origin at
the web's bottom edge = top face of the bottom beam), ``z`` across the thickness (origin at
the web's mid-plane). Regions: web ``[-L/2, L/2] x [0, H] x [-t/2, t/2]``, top beam above it
(``y in [H, H + h_top]``, centred in x and z), bottom beam below it (``y in [-h_bot, 0]``).

The mesh is a tensor product of intervals between *planes* (one list per axis): every region
face, every bar axis, every bar end and every named point lies on planes, so every bar is a
chain of mesh edges and every point a mesh vertex, for any element size (see
:mod:`qfwall.fem.meshes.wall`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from qfwall.cases.config import CaseError, Key, non_negative, positive, resolve

REGION_TAGS = {"web": 1, "top_beam": 2, "bottom_beam": 3}


def _box(doc: str, length: float, height: float, thickness: float) -> dict:
    return {
        "length": Key(length, f"{doc} length along x (m)", float, check=positive),
        "height": Key(height, f"{doc} height along y (m)", float, check=positive),
        "thickness": Key(thickness, f"{doc} thickness along z (m)", float, check=positive),
    }


GEOMETRY_SCHEMA = {
    "web": _box("web", 4.20, 1.05, 0.15),
    "top_beam": _box("top beam", 4.20, 0.60, 0.40),
    "bottom_beam": _box("bottom beam", 5.20, 0.80, 0.60),
    "anchors": {
        "offset": Key(0.30, "distance (m) of the anchor bars beyond each end of the web", float,
                      check=positive),
        "z": Key(0.20, "distance (m) of each anchor from the mid-plane z = 0 (two per end, "
                 "at z = +-z)", float, check=positive),
        "force": Key(0.5e6, "prestress force per anchor (N), applied downwards on the top "
                     "face of the bottom beam", float, check=non_negative),
        "bars": Key(False, "also mesh the anchor bars as lines from the anchor point down to "
                    "the clamped face (family 'anchor_bars')", bool),
        "diameter": Key(0.036, "anchor bar diameter (m), if meshed", float, check=positive),
    },
    "web_bars": {
        "diameter": Key(0.012, "diameter (m) of the vertical and horizontal web bars", float,
                        check=positive),
        "spacing": Key(0.15, "spacing (m) of the bars in both directions", float,
                       check=positive),
        "cover": Key(0.03, "distance (m) from each web face to the plane of the bar axes of "
                     "the mesh on that face (both directions in that plane)", float,
                     check=positive),
        "anchorage_top": Key(0.50, "length (m) of the vertical bars inside the top beam",
                             float, check=non_negative),
        "anchorage_bottom": Key(0.50, "length (m) of the vertical bars inside the bottom beam",
                                float, check=non_negative),
    },
    "beam_bars": {
        "enabled": Key(False, "reinforce the beams (false: beams are plain elastic concrete)",
                       bool),
        "diameter": Key(0.016, "diameter (m) of the 4 longitudinal bars of each beam", float,
                        check=positive),
        "stirrup_diameter": Key(0.008, "stirrup diameter (m)", float, check=positive),
        "cover": Key(0.05, "distance (m) from the beam faces to the bar axes", float,
                     check=positive),
        "stirrup_spacing": Key(0.15, "stirrup spacing (m): a whole multiple of "
                               "web_bars.spacing (stirrups sit on the vertical-bar grid)",
                               float, check=positive),
    },
}


@dataclass
class BarSet:
    """Straight bars of one family: ``segments`` (n, 2, 3) end points, diameter (m)."""

    segments: np.ndarray
    diameter: float

    @property
    def length(self) -> float:
        """Total bar length (m)."""
        return float(np.linalg.norm(self.segments[:, 1] - self.segments[:, 0], axis=1).sum())


@dataclass
class WallLayout:
    """The wall as numbers: region boxes, bar families, named points, mesh planes."""

    geometry: dict
    regions: dict[str, tuple[np.ndarray, np.ndarray]]
    bars: dict[str, BarSet]
    points: dict[str, np.ndarray]  # name -> (k, 3)
    planes: list[np.ndarray] = field(default_factory=list)  # per axis, sorted

    def volume(self, region: str) -> float:
        lo, hi = self.regions[region]
        return float(np.prod(hi - lo))

    @property
    def web_box(self) -> tuple[np.ndarray, np.ndarray]:
        return self.regions["web"]


def load_geometry(path: str | Path, overrides: dict | None = None) -> dict:
    """Read and validate a geometry TOML file; ``overrides`` (nested dict) win. ``path = ""``
    gives the schema defaults (the values of ``demos/wall/geometry.toml``)."""
    from qfwall.cases.config import merge, read_toml

    if str(path) == "":
        return resolve(overrides or {}, GEOMETRY_SCHEMA, "geometry")
    data = read_toml(path, f"mesh.geometry = {str(path)!r}: geometry file not found")
    return resolve(merge(data, overrides or {}), GEOMETRY_SCHEMA, "geometry")


def centred_grid(length: float, spacing: float, clearance: float) -> np.ndarray:
    """Positions ``-(n-1)s/2 + k s`` of the most bars at ``spacing`` that keep ``clearance``
    from both ends of ``[-length/2, length/2]`` (the grid is centred)."""
    n = int(np.floor((length - 2 * clearance) / spacing + 1e-9)) + 1
    if n < 2:
        raise CaseError(f"web_bars.spacing = {spacing!r}: fewer than 2 bars fit in {length} m "
                        f"with cover {clearance} m")
    return (np.arange(n) - (n - 1) / 2) * spacing


def _check(ok: bool, key: str, value: float, what: str) -> None:
    if not ok:
        raise CaseError(f"geometry.{key} = {value!r}: {what}")


def wall_layout(g: dict) -> WallLayout:
    """Region boxes, bars, points and mesh planes of the resolved geometry ``g``."""
    web, top, bot = g["web"], g["top_beam"], g["bottom_beam"]
    L, H, t = web["length"], web["height"], web["thickness"]
    _check(top["length"] >= L, "top_beam.length", top["length"], f"must be >= web.length {L}")
    _check(bot["length"] > L, "bottom_beam.length", bot["length"], f"must be > web.length {L}")
    for name, b in (("top_beam", top), ("bottom_beam", bot)):
        _check(b["thickness"] >= t, f"{name}.thickness", b["thickness"],
               f"must be >= web.thickness {t}")
    regions = {
        "web": (np.array([-L / 2, 0.0, -t / 2]), np.array([L / 2, H, t / 2])),
        "top_beam": (np.array([-top["length"] / 2, H, -top["thickness"] / 2]),
                     np.array([top["length"] / 2, H + top["height"], top["thickness"] / 2])),
        "bottom_beam": (np.array([-bot["length"] / 2, -bot["height"], -bot["thickness"] / 2]),
                        np.array([bot["length"] / 2, 0.0, bot["thickness"] / 2])),
    }
    wb, an = g["web_bars"], g["anchors"]
    c, s = wb["cover"], wb["spacing"]
    _check(c < t / 2, "web_bars.cover", c, f"must be < web.thickness/2 = {t / 2}")
    _check(wb["anchorage_top"] < top["height"], "web_bars.anchorage_top",
           wb["anchorage_top"], f"must be < top_beam.height {top['height']}")
    _check(wb["anchorage_bottom"] < bot["height"], "web_bars.anchorage_bottom",
           wb["anchorage_bottom"], f"must be < bottom_beam.height {bot['height']}")
    xa = L / 2 + an["offset"]
    _check(xa < bot["length"] / 2, "anchors.offset", an["offset"],
           f"anchors must lie inside the bottom beam (|x| < {bot['length'] / 2})")
    _check(an["z"] < bot["thickness"] / 2, "anchors.z", an["z"],
           f"must be < bottom_beam.thickness/2 = {bot['thickness'] / 2}")

    # web meshes: vertical and horizontal bars in the planes z = +-(t/2 - c)
    xv = centred_grid(L, s, c)
    yh = H / 2 + centred_grid(H, s, c)
    zf = (-(t / 2 - c), t / 2 - c)
    y0, y1 = -wb["anchorage_bottom"], H + wb["anchorage_top"]
    bars = {
        "vertical_bars": BarSet(np.array([[[x, y0, z], [x, y1, z]] for z in zf for x in xv]),
                                wb["diameter"]),
        "horizontal_bars": BarSet(np.array([[[xv[0], y, z], [xv[-1], y, z]]
                                            for z in zf for y in yh]), wb["diameter"]),
    }
    anchors = np.array([[sx * xa, 0.0, sz * an["z"]] for sx in (-1, 1) for sz in (-1, 1)])
    if an["bars"]:
        bars["anchor_bars"] = BarSet(
            np.array([[a, a - [0.0, bot["height"], 0.0]] for a in anchors]), an["diameter"])
    if g["beam_bars"]["enabled"]:
        bars.update(_beam_bars(g, regions, xv))
    points = {
        "p8": np.array([[-top["length"] / 2, H + top["height"] / 2, 0.0]]),
        "p9": np.array([[0.0, H, 0.0]]),
        "p10": np.array([[0.0, 0.0, 0.0]]),
        "anchors": anchors,
    }
    layout = WallLayout(g, regions, bars, points)
    layout.planes = _planes(layout)
    return layout


def _beam_bars(g: dict, regions: dict, xv: np.ndarray) -> dict[str, BarSet]:
    """4 corner bars per beam along x and closed rectangular stirrups in y-z planes, both at
    ``beam_bars.cover`` from the faces; stirrups on every m-th vertical web-bar position
    (m = stirrup_spacing / web_bars.spacing), extended over each beam's length."""
    bb, s = g["beam_bars"], g["web_bars"]["spacing"]
    m = bb["stirrup_spacing"] / s
    _check(abs(m - round(m)) < 1e-9 and round(m) >= 1, "beam_bars.stirrup_spacing",
           bb["stirrup_spacing"], f"must be a whole multiple of web_bars.spacing = {s}")
    step = round(m) * s
    cb = bb["cover"]
    longs, stirrups = [], []
    for name in ("top_beam", "bottom_beam"):
        lo, hi = regions[name]
        _check(2 * cb < min(hi[1] - lo[1], hi[2] - lo[2]), "beam_bars.cover", cb,
               f"does not fit in the {name} section")
        k0 = np.ceil((lo[0] + cb - xv[0]) / step - 1e-9)
        k1 = np.floor((hi[0] - cb - xv[0]) / step + 1e-9)
        xs = xv[0] + step * np.arange(k0, k1 + 1)
        ys, zs = (lo[1] + cb, hi[1] - cb), (lo[2] + cb, hi[2] - cb)
        for y in ys:
            for z in zs:
                longs.append([[xs[0], y, z], [xs[-1], y, z]])
        for x in xs:
            corners = [[x, ys[0], zs[0]], [x, ys[1], zs[0]], [x, ys[1], zs[1]], [x, ys[0], zs[1]]]
            stirrups += [[corners[i], corners[(i + 1) % 4]] for i in range(4)]
    return {"beam_long_bars": BarSet(np.array(longs, float), bb["diameter"]),
            "stirrups": BarSet(np.array(stirrups, float), bb["stirrup_diameter"])}


def _unique(values: list[float], tol: float = 1e-9) -> np.ndarray:
    v = np.sort(np.asarray(values, dtype=float))
    keep = np.concatenate([[True], np.diff(v) > tol])
    return v[keep]


def _planes(layout: WallLayout) -> list[np.ndarray]:
    """Per axis: every region bound, bar end and point coordinate (deduplicated)."""
    coords: list[list[float]] = [[], [], []]
    for lo, hi in layout.regions.values():
        for a in range(3):
            coords[a] += [lo[a], hi[a]]
    for bs in layout.bars.values():
        for a in range(3):
            coords[a] += bs.segments[:, :, a].ravel().tolist()
    for p in layout.points.values():
        for a in range(3):
            coords[a] += p[:, a].tolist()
    return [_unique(c) for c in coords]


def interval_divisions(layout: WallLayout, h: float, h_beam: float) -> list[np.ndarray]:
    """Elements per plane interval: ``ceil(length / size)`` (so ``size`` is the largest
    element edge, as for the ``box`` mesh kind), ``size = h`` inside the web's extent along
    that axis, ``max(h, h_beam)`` outside it (beams only)."""
    if not h > 0:
        raise CaseError(f"mesh.size = {h!r}: must be > 0")
    if not h_beam > 0:
        raise CaseError(f"mesh.beam_size = {h_beam!r}: must be > 0")
    lo, hi = layout.web_box
    out = []
    for a, p in enumerate(layout.planes):
        mid = 0.5 * (p[1:] + p[:-1])
        size = np.where((mid > lo[a]) & (mid < hi[a]), h, max(h, h_beam))
        out.append(np.maximum(1, np.ceil(np.diff(p) / size - 1e-9)).astype(int))
    return out
