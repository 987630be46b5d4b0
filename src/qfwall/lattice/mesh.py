"""Particle mesh of the lattice (thesis §2.3.1): random centres, Voronoi particles, beams.

* one centre per cell of a grid of spacing ``l_p``, placed at random inside its cell
  (randomness ``a``: 0 = cell centre, 1 = anywhere in the cell);
* Voronoi diagram of the centres clipped to the specimen outline = the particles;
* the beams are the Delaunay edges of the centres whose Voronoi edge lies inside the
  outline; the beam height ``h_b`` is the length of that shared edge (spec "Cohesion").

The Voronoi diagram is computed with :class:`scipy.spatial.Voronoi` on the centres plus
their mirror images across the four sides of the bounding rectangle: the cells of the
original centres are then exactly the Voronoi cells clipped to the rectangle, and the
ridges between two original centres are exactly the Delaunay edges of the clipped diagram.
Notches are cut out of the outline with shapely afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy.spatial import Voronoi

#: maximum vertices stored per particle polygon (Voronoi cells of a jittered grid have <= ~10)
MAXV = 16


@dataclass
class Lattice:
    """Geometry of one realization (no material, no state).

    Particle arrays have length ``n``; beam arrays length ``nb``. ``verts[i, :nverts[i]]``
    are the polygon vertices of particle ``i`` relative to its centre, counter-clockwise.
    ``row``/``col`` are the grid cell of each centre (used to find support layers).
    """

    centres: np.ndarray  # (n, 2)
    verts: np.ndarray  # (n, MAXV, 2) relative to centres
    nverts: np.ndarray  # (n,)
    area: np.ndarray  # (n,)
    row: np.ndarray  # (n,)
    col: np.ndarray  # (n,)
    bi: np.ndarray  # (nb,) first particle of each beam (bi < bj)
    bj: np.ndarray  # (nb,)
    l_b: np.ndarray  # (nb,) beam length
    h_b: np.ndarray  # (nb,) shared Voronoi edge length
    width: float
    height: float
    l_p: float
    nx: int
    ny: int
    notches: list = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.centres)

    @property
    def nb(self) -> int:
        return len(self.bi)

    @property
    def diameter(self) -> np.ndarray:
        """Diameter of the disc of the particle's area (spec "Reference parameter sets")."""
        return 2.0 * np.sqrt(self.area / np.pi)

    @property
    def radius(self) -> np.ndarray:
        """Bounding radius of each polygon about its centre (broad phase)."""
        r = np.linalg.norm(self.verts, axis=2)
        mask = np.arange(MAXV)[None, :] < self.nverts[:, None]
        return np.where(mask, r, 0.0).max(axis=1)

    def outline(self) -> shapely.Geometry:
        return _outline(self.width, self.height, self.notches)

    def polygons(self, u: np.ndarray | None = None) -> list[np.ndarray]:
        """Particle polygons (absolute coordinates), moved by ``u`` (n, 3) if given."""
        out = []
        for i in range(self.n):
            v = self.verts[i, : self.nverts[i]]
            x = self.centres[i].copy()
            if u is not None:
                c, s = np.cos(u[i, 2]), np.sin(u[i, 2])
                v = v @ np.array([[c, s], [-s, c]])
                x = x + u[i, :2]
            out.append(v + x)
        return out


def _outline(width: float, height: float, notches: list) -> shapely.Geometry:
    shape = shapely.box(0.0, 0.0, width, height)
    for x0, y0, x1, y1 in notches:
        shape = shape.difference(shapely.box(x0, y0, x1, y1))
    return shape


def _check(width: float, height: float, l_p: float, randomness: float, notches: list) -> None:
    for name, v in (("width", width), ("height", height), ("l_p", l_p)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"specimen.{name} = {v!r}: must be a finite number > 0")
    if not 0.0 <= randomness <= 1.0:
        raise ValueError(f"specimen.randomness = {randomness!r}: must be in [0, 1]")
    if min(width, height) < 3 * l_p:
        raise ValueError(
            f"specimen.l_p = {l_p!r}: need at least 3 particles across "
            f"(width {width}, height {height})"
        )
    for k, nt in enumerate(notches):
        if len(nt) != 4 or not (nt[0] < nt[2] and nt[1] < nt[3]):
            raise ValueError(
                f"specimen.notches[{k}] = {nt!r}: expected [x0, y0, x1, y1] with x0 < x1, y0 < y1"
            )


def generate(
    width: float,
    height: float,
    l_p: float,
    seed: int | np.random.Generator,
    randomness: float = 1.0,
    notches: list | None = None,
) -> Lattice:
    """Random particle mesh of a ``width`` x ``height`` rectangle minus rectangular notches.

    Reproducible: the same ``seed`` gives the same mesh. Cells whose square overlaps a
    notch get no centre. Particles cut by a notch are replaced by the convex hull of the
    clipped cell (contact needs convex polygons; only cells touching a notch corner change).
    """
    notches = [list(map(float, nt)) for nt in (notches or [])]
    _check(width, height, l_p, randomness, notches)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    nx = max(int(round(width / l_p)), 1)
    ny = max(int(round(height / l_p)), 1)
    dx, dy = width / nx, height / ny
    col, row = np.meshgrid(np.arange(nx), np.arange(ny))
    col, row = col.ravel(), row.ravel()
    jitter = randomness * (rng.random((nx * ny, 2)) - 0.5)
    pts = np.column_stack(((col + 0.5 + jitter[:, 0]) * dx, (row + 0.5 + jitter[:, 1]) * dy))
    keep = np.ones(len(pts), bool)
    for x0, y0, x1, y1 in notches:
        inside = (col * dx < x1) & ((col + 1) * dx > x0) & (row * dy < y1) & ((row + 1) * dy > y0)
        keep &= ~inside
    pts, col, row = pts[keep], col[keep], row[keep]
    n = len(pts)
    # mirror images across the 4 sides: cells of the originals = cells clipped to the box
    mirrors = [pts]
    for axis, value in ((0, 0.0), (0, width), (1, 0.0), (1, height)):
        m = pts.copy()
        m[:, axis] = 2 * value - m[:, axis]
        mirrors.append(m)
    vor = Voronoi(np.vstack(mirrors))
    outline = _outline(width, height, notches)

    verts = np.zeros((n, MAXV, 2))
    nverts = np.zeros(n, np.int64)
    area = np.zeros(n)
    for i in range(n):
        region = vor.regions[vor.point_region[i]]
        if -1 in region or len(region) < 3:  # cannot happen with the mirrors
            raise RuntimeError(f"unbounded Voronoi cell for particle {i}")
        xy = vor.vertices[region]
        if notches:  # without notches the mirrored cell is already the clipped one
            cell = shapely.Polygon(xy).intersection(outline)
            if cell.geom_type != "Polygon" or not _is_convex(cell):
                cell = cell.convex_hull
            xy = np.asarray(cell.exterior.coords)[:-1]
        if _signed_area(xy) < 0:
            xy = xy[::-1]
        xy = _drop_duplicates(xy, 1e-9 * l_p)
        if len(xy) > MAXV:
            raise RuntimeError(f"particle {i} has {len(xy)} vertices > {MAXV}")
        verts[i, : len(xy)] = xy - pts[i]
        nverts[i] = len(xy)
        area[i] = _signed_area(xy)

    rp = vor.ridge_points
    both = (rp[:, 0] < n) & (rp[:, 1] < n)
    rp = np.sort(rp[both], axis=1)
    ridge_v = [vor.ridge_vertices[k] for k in np.flatnonzero(both)]
    seg = np.array([vor.vertices[rv] for rv in ridge_v])  # (nr, 2, 2), all finite
    lines = shapely.linestrings(seg)
    if notches:
        h_b = shapely.length(shapely.intersection(lines, outline))
    else:
        h_b = shapely.length(lines)
    ok = h_b > 1e-6 * l_p
    bi, bj, h_b = rp[ok, 0], rp[ok, 1], h_b[ok]
    order = np.lexsort((bj, bi))
    bi, bj, h_b = bi[order], bj[order], h_b[order]
    l_b = np.linalg.norm(pts[bj] - pts[bi], axis=1)
    return Lattice(
        centres=pts, verts=verts, nverts=nverts, area=area, row=row, col=col,
        bi=bi.astype(np.int64), bj=bj.astype(np.int64), l_b=l_b, h_b=h_b,
        width=float(width), height=float(height), l_p=float(l_p), nx=nx, ny=ny,
        notches=notches,
    )


def _signed_area(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _is_convex(poly: shapely.Polygon) -> bool:
    return abs(poly.area - poly.convex_hull.area) <= 1e-12 * max(poly.area, 1e-300)


def _drop_duplicates(xy: np.ndarray, tol: float) -> np.ndarray:
    d = np.linalg.norm(xy - np.roll(xy, -1, axis=0), axis=1)
    return xy[d > tol]
