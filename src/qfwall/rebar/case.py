"""The ``[rebar]`` section of ``qfwall run`` cases: schema and coupling builder.

Registered with :func:`qfwall.fem.coupling.register_coupling` when this module is imported
(``"qfwall.rebar.case"`` must be listed in ``qfwall.fem.coupling.COUPLING_MODULES``).

Bar families come from the mesh (a mesh builder that returns ``edge_tags`` and ``bars``
name -> tag, e.g. ``kind = "wall"``; with ``families = {}`` every bar group of the mesh is
used with the diameters the mesh gives) or are located geometrically: ``segments`` lists
straight segments, and every mesh edge lying on one (both vertices within ``tol`` of the
segment) belongs to the family (any mesh kind, e.g. a box with a bar along its edges).
"""

from __future__ import annotations

from typing import Any

import dolfinx
import numpy as np

from qfwall.cases.config import CaseError, Key, Table, non_negative, positive
from qfwall.fem.coupling import Coupling, register_coupling

from .embed import RebarCoupling
from .family import ELEMENTS, STEEL_MATRICES, BarFamily
from .steel import TABLE_5_2, Steel

STEEL = {
    "E": Key(TABLE_5_2["E"], "Young's modulus (Pa), table 5.2", float, check=positive),
    "fy": Key(TABLE_5_2["fy"], "yield stress (Pa), table 5.2", float, check=positive),
    "fu": Key(TABLE_5_2["fu"], "stress at eps_u (Pa), table 5.2 (linear hardening to it)",
              float, check=positive),
    "eps_u": Key(TABLE_5_2["eps_u"], "strain of fu (ASSUMED 10 %, thesis: standard value)",
                 float, check=positive),
    "nu": Key(TABLE_5_2["nu"], "Poisson's ratio (ASSUMED), for G and the shear factor", float),
}

FAMILY = {
    "group": Key("", "bar group of the mesh (edge tag name); '' = the family's own name, "
                 "unless segments are given", str),
    "segments": Key([], "straight segments [[x0, y0, z0, x1, y1, z1], ...] (m): the mesh "
                    "edges on them form the family (instead of a mesh group)", list),
    "diameter": Key(0.0, "bar diameter (m); 0 = the diameter the mesh gives for the group",
                    float, check=non_negative),
    "element": Key("default", "element type; 'default' = rebar.element", str,
                   choices=("default", *ELEMENTS)),
    "steel": Key("default", "name of a [rebar.steels.NAME] table; 'default' = table 5.2 "
                 "unless [rebar.steels.default] is given", str),
}

SCHEMA = {
    "element": Key("timoshenko", "element of the bars (figure 5.13: bars and Euler-Bernoulli "
                   "beams give an overly brittle wall)", str, choices=ELEMENTS),
    "n_r": Key(4, "fibre rings of the circular section (>= 2: exact EI)", int),
    "n_theta": Key(12, "fibre sectors of the circular section (>= 3)", int),
    "tol": Key(1e-6, "distance (m) of an edge vertex to a family segment", float,
               check=positive),
    "fixed_rotations": Key([], "points [[x, y, z], ...] where the bar rotations are fixed "
                           "(clamped bar ends; embedded bars need none; moot for trusses)", list),
    "secant_steel": Key("elastic", "steel matrix while the concrete uses the secant Newton "
                        "matrix: elastic (initial stiffness E for yielding fibres: no "
                        "near-mechanism where a yielding bar crosses an open crack), secant "
                        "(incremental secant modulus from the committed fibre state, between "
                        "Et and E) or tangent (elastoplastic); the residual, hence the "
                        "equilibria, are the same", str, choices=tuple(STEEL_MATRICES)),
    "secant_steel_retry": Key("", "steel matrix as secant_steel, in the attempts of a load "
                              "step after one has failed (cut, or load control handing over "
                              "to the monitor); \"\" = secant_steel throughout. "
                              "secant_steel = \"secant\" with \"elastic\" here: the fast "
                              "secant first, the robust initial stiffness on the retries",
                              str, choices=("", *STEEL_MATRICES)),
    "steels": Table(STEEL, "steel grades by name ([rebar.steels.NAME]; table 5.2 defaults)"),
    "families": Table(FAMILY, "bar families ([rebar.families.NAME]); none = every bar group "
                      "of the mesh"),
}


def segment_edges(msh: dolfinx.mesh.Mesh, segments: list, tol: float) -> np.ndarray:
    """Local edges (owned and ghost) whose two vertices lie within ``tol`` of a segment."""
    msh.topology.create_entities(1)
    msh.topology.create_connectivity(1, msh.topology.dim)
    n = msh.topology.index_map(1).size_local + msh.topology.index_map(1).num_ghosts
    x = msh.geometry.x[dolfinx.mesh.entities_to_geometry(
        msh, 1, np.arange(n, dtype=np.int32))]  # (n, 2, 3)
    sel = np.zeros(n, dtype=bool)
    for i, s in enumerate(segments):
        s = np.asarray(s, dtype=float)
        if s.shape != (6,):
            raise CaseError(f"rebar segment {i} = {segments[i]!r}: expected [x0, y0, z0, x1, "
                            "y1, z1]")
        a, b = s[:3], s[3:]
        L = np.linalg.norm(b - a)
        if L <= tol:
            raise CaseError(f"rebar segment {i} = {segments[i]!r}: zero length")
        t = (b - a) / L
        r = x - a
        along = r @ t
        dist = np.linalg.norm(r - along[..., None] * t, axis=-1)
        on = (dist <= tol) & (along >= -tol) & (along <= L + tol)
        sel |= on.all(axis=1)
    return np.flatnonzero(sel).astype(np.int32)


def _steel(cfg: dict, name: str) -> Steel:
    steels = cfg["steels"]
    if name == "default" and name not in steels:
        return Steel()
    if name not in steels:
        raise CaseError(f"rebar steel {name!r}: valid steels are "
                        f"{', '.join(sorted(steels)) or '(none defined)'} or 'default'")
    try:
        return Steel(**steels[name])
    except ValueError as exc:
        raise CaseError(f"rebar.steels.{name}: {exc}") from exc


def build(cfg: dict, problem: Any) -> list[Coupling]:
    """One :class:`RebarCoupling` with every family of ``[rebar]`` (see module docstring)."""
    md = problem.mesh_data
    msh = md.mesh
    mesh_tags = getattr(md, "edge_tags", None)
    groups: dict[str, int] = dict(getattr(md, "bars", {}) or {})
    diam: dict[str, float] = dict(getattr(md, "bar_diameters", {}) or {})
    fams = cfg["families"] or {g: {"group": g, "segments": [], "diameter": 0.0,
                                   "element": "default", "steel": "default"} for g in groups}
    if not fams:
        raise CaseError("[rebar]: no [rebar.families.NAME] and the mesh has no bar groups")
    families = []
    for name, f in fams.items():
        if f["segments"]:
            e = segment_edges(msh, f["segments"], cfg["tol"])
            group = None
        else:
            group = f["group"] or name
            if group not in groups or mesh_tags is None:
                raise CaseError(f"rebar.families.{name}.group = {group!r}: valid mesh bar groups"
                                f" are {', '.join(sorted(groups)) or '(none)'}; or give "
                                "segments")
            e = mesh_tags.find(groups[group])
        d = f["diameter"] or (diam.get(group, 0.0) if group else 0.0)
        if d <= 0:
            raise CaseError(f"rebar.families.{name}.diameter = {f['diameter']!r}: give the "
                            "diameter (m); the mesh gives none for this family")
        element = cfg["element"] if f["element"] == "default" else f["element"]
        try:
            fam = BarFamily(name, d, _steel(cfg, f["steel"]), element, cfg["n_r"],
                            cfg["n_theta"])
        except ValueError as exc:
            raise CaseError(f"rebar.families.{name}: {exc}") from exc
        families.append((fam, e))
    try:
        cp = RebarCoupling(msh, families)
    except ValueError as exc:
        raise CaseError(f"[rebar]: {exc}") from exc
    for p in cfg["fixed_rotations"]:
        cp.fix_rotation_at(np.asarray(p, dtype=float))
    cp.secant_steel = cfg["secant_steel"]
    cp.secant_steel_retry = cfg["secant_steel_retry"]
    return [cp]


register_coupling("rebar", SCHEMA, build)
