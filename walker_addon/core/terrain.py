"""Vertical ray casts against the terrain, built as a BVH tree in world space."""

import copy
import math

import numpy as np
from mathutils import Vector
from mathutils.bvhtree import BVHTree

from .errors import WalkerError

REUSE = 0.01  # metres: the cell within which a point already cast answers for others in its triangle
RAYS = 8192  # rays cast per batch
POINTS = 65536  # points answered per batch
CORRIDOR_CELLS = 4_000_000  # the most cells a corridor's grid takes (16 MB of counts)
CELLS_ACROSS = 8  # cells across a corridor's half width: finer hugs the route closer, with fewer triangles


def heights(ground, xy):
    """The terrain's height under points xy (..., 2), in their shape, -inf where there is none; `ground`
    is a Ground or anything that casts as it does (holes.HeldGround)."""
    cast, _, hit = ground.cast(np.reshape(xy, (-1, 2)), normals=False)
    return np.where(hit, cast[:, 2], -np.inf).reshape(np.shape(xy)[:-1])


class Corridor:
    """The ground a walker on a route can touch: the cells of an XY grid within `half_width` of it.

    The route is sampled a cell apart, so every point within half_width of it is within
    reach = half_width + cell / 2 of a sample; the cells marked around each sample's are those whose
    nearest point is within reach of that cell's. A vertical ray at a point in a marked cell meets
    only triangles whose XY bounds overlap that cell, so a tree of the triangles overlapping marked
    cells answers it as the whole terrain's tree would.
    """

    def __init__(self, route, half_width):
        lo, hi = route.points.min(axis=0), route.points.max(axis=0)
        area = float(np.prod(hi - lo + 2 * half_width))
        self.cell = max(half_width / CELLS_ACROSS, math.sqrt(area / CORRIDOR_CELLS))
        samples, _ = route.sample(np.linspace(0.0, route.length, int(route.length / self.cell) + 2))
        reach = half_width + self.cell / 2
        r = int(reach // self.cell) + 1
        offsets = np.stack(np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1)), axis=-1).reshape(-1, 2)
        gap = np.maximum(np.abs(offsets) - 1, 0) * self.cell  # from a cell to the nearest point of another
        offsets = offsets[(gap**2).sum(axis=1) <= reach**2]
        self.origin = samples.min(axis=0) - (r + 1) * self.cell
        at = self._index(samples)
        self.marked = np.zeros(tuple(at.max(axis=0) + r + 2), dtype=bool)
        for dx, dy in offsets:
            self.marked[at[:, 0] + dx, at[:, 1] + dy] = True
        self._counts = np.pad(self.marked.cumsum(0, dtype=np.int32).cumsum(1), ((1, 0), (1, 0)))

    def _index(self, xy):
        return np.floor((np.asarray(xy, dtype=float) - self.origin) / self.cell).astype(np.int64)

    def covers(self, xy):
        """(N,) whether each point lies in a marked cell."""
        at = self._index(xy)
        inside = ((at >= 0) & (at < self.marked.shape)).all(axis=1)
        covered = np.zeros(len(at), dtype=bool)
        covered[inside] = self.marked[at[inside, 0], at[inside, 1]]
        return covered

    def faces(self, xy, corners, starts):
        """(F,) whether each face (its corners' vertex indices `corners`, face f's from starts[f]) of
        vertices `xy` overlaps a marked cell: a summed-area count over the cells of its XY bounds."""
        top = np.array(self.marked.shape) - 1
        size = len(corners) // len(starts)
        same = len(corners) == size * len(starts) and np.array_equal(starts, np.arange(0, len(corners), size))
        ok = np.ones(len(starts), dtype=bool)
        lo, hi = [], []
        for k in range(2):  # one axis at a time: a temporary of one cell a corner
            cells = np.floor((xy[:, k] - self.origin[k]) / self.cell).astype(np.int32)[corners]
            if same:  # faces of one size (a grid's quads, a scan's triangles): corner by corner, far faster
                cells = cells.reshape(-1, size)
                a, b = cells[:, 0].copy(), cells[:, 0].copy()
                for j in range(1, size):
                    np.minimum(a, cells[:, j], out=a)
                    np.maximum(b, cells[:, j], out=b)
            else:
                a, b = np.minimum.reduceat(cells, starts), np.maximum.reduceat(cells, starts)
            np.maximum(a, 0, out=a)
            np.minimum(b, top[k], out=b)
            ok &= a <= b
            lo.append(np.minimum(a, top[k]))  # faces off the grid still index it, and are not ok
            hi.append(np.maximum(b, 0) + 1)
        c, w = self._counts.ravel(), self._counts.shape[1]  # flat indices: far faster than 2-D ones
        a0, b0 = lo[0] * w, hi[0] * w
        return ok & (c[b0 + hi[1]] - c[a0 + hi[1]] - c[b0 + lo[1]] + c[a0 + lo[1]] > 0)


class Ground:
    """World-space triangles; `cast` drops rays from above the terrain's bounds.

    With corner normals ((T, 3, 3): the normal each triangle's corners shade with), the normal at a
    hit is interpolated across its triangle from them: as the mesh is shaded, smooth faces change
    slope smoothly from one triangle to the next, flat faces and sharp edges keep their face's own
    normal. Without them it is the triangle's own normal.

    With a `corridor`, `tris` (and their corner normals) are those of the terrain that overlap it, and
    `whole()` gives all of them (tris, corner normals): a point outside the corridor, which no bake
    Walker plans should reach, is cast against the whole terrain rather than answered wrongly.
    `verts` are the whole terrain's either way, so the rays start from the same height.
    """

    def __init__(self, verts, tris, corner_normals=None, name="terrain", corridor=None, whole=None):
        verts = np.asarray(verts, dtype=float)
        if len(tris) == 0 and corridor is None:
            raise WalkerError(f"terrain '{name}' has no faces; give it a mesh with faces")
        if not np.isfinite(verts).all():
            raise WalkerError(f"terrain '{name}' has NaN or infinite coordinates; fix its transform")
        self.name = name
        self.verts, self.corridor, self._whole = verts, corridor, whole
        self._use(tris, corner_normals)
        self.top = float(verts[:, 2].max()) + 1.0
        self.depth = self.top - float(verts[:, 2].min()) + 1.0
        self.casts = 0
        self.reused = 0
        self._keys = np.zeros(0, dtype=np.int64)  # sorted cells of points cast, and the triangle hit there
        self._tris = np.zeros(0, dtype=np.int64)
        self._pending, self._waiting = [], 0

    def _use(self, tris, corner_normals):
        """Cast against triangles `tris` of self.verts: their tree built from the vertices they use."""
        self.tris = np.asarray(tris)
        self.corner_normals = None if corner_normals is None else np.asarray(corner_normals, dtype=float)
        used = np.zeros(len(self.verts), dtype=bool)
        used[self.tris] = True
        local = np.cumsum(used, dtype=np.int32) - 1  # each used vertex's index among them
        self.tree = BVHTree.FromPolygons(self.verts[used].tolist(), local[self.tris].tolist())

    def _widen(self, xy):
        """Cast against the whole terrain from now on if a point of `xy` lies outside the corridor."""
        if self.corridor is None or self.corridor.covers(xy).all():
            return
        self._use(*self._whole())
        self.corridor, self._whole = None, None
        self._keys, self._tris, self._pending, self._waiting = self._keys[:0], self._tris[:0], [], 0

    def cast(self, xy, normals=True):
        """Ground points (N, 3), upward unit normals (N, 3) and a hit mask (N,) under points `xy`;
        with normals=False, None for the normals, which are then not worked out.

        A point within the same REUSE-metre cell as one already cast, and inside the triangle that
        ray hit, is answered from that triangle's plane without a ray: the same answer, since a
        vertical ray there meets that triangle (a terrain has no second layer within a centimetre).
        Points of one call that share a cell count as well: the first of them is cast and answers the
        others (a planted foot's points, frame after frame). `casts` counts the rays, `reused` the
        points answered so.
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        self._widen(xy)
        pts = np.full((len(xy), 3), np.nan)
        nrm = np.full((len(xy), 3), np.nan)
        tri = np.zeros(len(xy), dtype=int)
        keys = self._cells(xy)
        # Each point's answer depends on it alone (and on what was cast before this call), so the work
        # goes a batch of points at a time: the same numbers, without temporaries the size of a long bake.
        batches = [slice(a, a + POINTS) for a in range(0, len(xy), POINTS)]
        known = np.zeros(len(xy), dtype=bool)
        for b in batches:
            at = self._cached(keys[b])
            cand = np.flatnonzero(at >= 0)
            known[b] = self._planes(xy[b], cand, self._tris[at[cand]], pts[b], nrm[b], tri[b])
        todo = np.flatnonzero(~known)
        _, first, which = np.unique(keys[todo], return_index=True, return_inverse=True)
        leads = todo[first]  # the first point of each cell left: cast
        self._cast(xy, leads, pts, nrm, tri)
        others = np.ones(len(todo), dtype=bool)
        others[first] = False
        follow, by = todo[others], leads[which.ravel()[others]]  # the rest, and their cell's first point
        answered = np.zeros(len(follow), dtype=bool)
        for a in range(0, len(follow), POINTS):
            f, lead = follow[a : a + POINTS], by[a : a + POINTS]
            cand = np.flatnonzero(~np.isnan(pts[lead, 0]))
            p, n, t = pts[f], nrm[f], tri[f]
            answered[a : a + POINTS] = self._planes(xy[f], cand, tri[lead[cand]], p, n, t)
            pts[f], nrm[f], tri[f] = p, n, t
        again = follow[~answered]  # outside their cell's first triangle, or under a miss: cast too
        self._cast(xy, again, pts, nrm, tri)
        rays = np.concatenate([leads, again])
        self.casts += len(rays)
        self.reused += len(xy) - len(rays)
        hit = ~np.isnan(pts[:, 0])
        self._remember(keys[rays[hit[rays]]], tri[rays[hit[rays]]])
        if not normals:
            return pts, None, hit
        for b in batches:
            h, n = hit[b], nrm[b]
            if self.corner_normals is not None and h.any():
                n[h] = self._interpolated(pts[b][h], tri[b][h], np.sign(n[h, 2:3]))
            n[h] *= np.where(n[h, 2:3] < 0, -1.0, 1.0)
        return pts, nrm, hit

    def _cast(self, xy, rows, pts, nrm, tri):
        for a in range(0, len(rows), RAYS):  # the rays' answers are Python objects: a batch at a time
            self._rays(xy, rows[a : a + RAYS], pts, nrm, tri)

    def _rays(self, xy, rows, pts, nrm, tri):
        """Cast the rays under xy[rows] into pts, nrm and tri (rows with no hit are left as they are)."""
        down, top, depth, ray = Vector((0.0, 0.0, -1.0)), self.top, self.depth, self.tree.ray_cast
        found = [ray((x, y, top), down, depth) for x, y in xy[rows].tolist()]
        got = [i for i, r in enumerate(found) if r[0] is not None]  # (location, normal, index, distance)
        if got:
            # The point from the hit triangle's plane in float64, as a cached cell answers it, not the
            # tree's float32 location: where triangles meet, whichever of them a tree finds, the same point.
            at, hit = rows[got], np.array([found[i][2] for i in got])
            pts[at], nrm[at] = self._on_planes(xy[at], hit)
            for i in np.flatnonzero(~np.isfinite(pts[at, 2])):  # a triangle seen edge-on: the tree's point
                pts[at[i]] = found[got[i]][0]
            tri[at] = hit

    def fresh(self):
        """The same terrain and tree with no casts counted or remembered: for another bake."""
        other = copy.copy(self)
        other.casts, other.reused = 0, 0
        other._keys, other._tris, other._pending, other._waiting = self._keys[:0], self._tris[:0], [], 0
        return other

    def _cells(self, xy):
        """int64 keys of the REUSE-metre cells points fall in."""
        c = np.floor(xy / REUSE).astype(np.int64)
        return (c[:, 0] << 32) ^ (c[:, 1] & 0xFFFFFFFF)

    def _remember(self, keys, tris):
        """Cache the triangles rays hit in their cells; small batches wait until they are worth a merge
        (an eighth of what is cached), so merging stays linear in the casts."""
        self._pending.append((keys, tris))
        self._waiting += len(keys)
        if self._waiting < max(64, len(self._keys) // 8):
            return
        keys = np.concatenate([self._keys] + [k for k, _ in self._pending])
        tris = np.concatenate([self._tris] + [t for _, t in self._pending])
        self._pending, self._waiting = [], 0
        keys, first = np.unique(keys[::-1], return_index=True)  # the latest triangle of each cell
        self._keys, self._tris = keys, tris[::-1][first]

    def _cached(self, keys):
        """Each key's index among the cached cells; -1 where its cell is not cached."""
        if not len(self._keys):
            return np.full(len(keys), -1, dtype=np.int64)
        at = np.minimum(np.searchsorted(self._keys, keys), len(self._keys) - 1)
        return np.where(self._keys[at] == keys, at, -1)

    def _planes(self, xy, cand, t, pts, nrm, tri):
        """Fill in the points xy[cand] that lie inside triangles `t` from those triangles' planes; the
        (len(xy),) mask of the points so answered."""
        known = np.zeros(len(xy), dtype=bool)
        if not len(cand):
            return known
        a, b, c = (self.verts[self.tris[t, i]] for i in range(3))
        p = xy[cand]
        e1, e2, d = b[:, :2] - a[:, :2], c[:, :2] - a[:, :2], p - a[:, :2]
        den = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            w1 = (d[:, 0] * e2[:, 1] - d[:, 1] * e2[:, 0]) / den
            w2 = (e1[:, 0] * d[:, 1] - e1[:, 1] * d[:, 0]) / den
        inside = (np.abs(den) > 1e-12) & (w1 >= 1e-9) & (w2 >= 1e-9) & (w1 + w2 <= 1 - 1e-9)
        cand = cand[inside]
        pts[cand], nrm[cand] = self._on_planes(xy[cand], t[inside])
        tri[cand] = t[inside]
        known[cand] = True
        return known

    def _on_planes(self, xy, t):
        """Points (N, 3) above `xy` on the planes of triangles `t`, and those planes' unit normals."""
        a, b, c = (self.verts[self.tris[t, i]] for i in range(3))
        u, v = b - a, c - a  # their cross product, as np.cross works it out, without its overhead
        n = np.column_stack(
            [
                u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1],
                u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2],
                u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0],
            ]
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            z = a[:, 2] - ((xy[:, 0] - a[:, 0]) * n[:, 0] + (xy[:, 1] - a[:, 1]) * n[:, 1]) / n[:, 2]
        return np.column_stack([xy, z]), n / np.linalg.norm(n, axis=1, keepdims=True)

    def _interpolated(self, pts, tri, face_up):
        """Corner normals blended by the barycentric weights of each point in its triangle."""
        a, b, c = (self.verts[self.tris[tri, i]] for i in range(3))
        v0, v1, v2 = b - a, c - a, pts - a
        d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
        d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
        den = d00 * d11 - d01 * d01
        w1 = (d11 * d20 - d01 * d21) / den
        w2 = (d00 * d21 - d01 * d20) / den
        vn = self.corner_normals[tri]  # (n, 3 corners, 3)
        vn = vn * np.where((vn @ np.array([0.0, 0.0, 1.0])) * face_up < 0, -1.0, 1.0)[..., None]  # one side
        n = vn[:, 0] * (1 - w1 - w2)[:, None] + vn[:, 1] * w1[:, None] + vn[:, 2] * w2[:, None]
        return n / np.linalg.norm(n, axis=1, keepdims=True)
