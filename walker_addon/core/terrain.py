"""Vertical ray casts against the terrain, into BVH trees of its world-space triangles."""

import copy
from collections.abc import Callable
from dataclasses import dataclass
from itertools import repeat
from operator import itemgetter

import numpy as np
from mathutils import Vector
from mathutils.bvhtree import BVHTree

from .corridor import Corridor
from .errors import WalkerError

REUSE = 0.01  # metres: the cell within which a point already cast answers for others in its triangle
RAYS = 8192  # rays cast per batch
POINTS = 65536  # points answered per batch


def heights(ground, xy):
    """The terrain's height under points xy (..., 2), in their shape, -inf where there is none; `ground`
    is a Ground or anything that casts as it does (holes.HeldGround)."""
    cast, _, hit = ground.cast(np.reshape(xy, (-1, 2)), normals=False)
    return np.where(hit, cast[:, 2], -np.inf).reshape(np.shape(xy)[:-1])


@dataclass
class Loader:
    """Where a Ground on a corridor gets its triangles: `load(cells)` gives (tris, split) of those whose
    XY bounds, widened by a hair (a ray's float32 hit may lie that far past them), overlap the True
    cells of a grid of the corridor's, `split` a row per triangle that `shade(split rows)` gives their
    corner normals from; `whole()` (verts, tris, corner normals) those of the whole terrain."""

    corridor: Corridor
    load: Callable
    shade: Callable
    whole: Callable


class Trees:
    """A Ground's triangles (indices of `verts`), their corner normals and their BVH trees, shared by
    its fresh() copies.

    With a Loader, the triangles a cast needs are loaded a corridor's cells at a time, as the points
    cast reach them, each load a tree of its own (loads only add, so triangle indices stay); `owner`
    says which tree answers a point in each cell. Their corner normals are worked out for the
    triangles rays hit, when first hit (most loaded triangles are never hit). Without a Loader, one
    tree holds them all, with their normals.
    """

    def __init__(self, verts, ids=None, loader=None):
        self.verts = verts
        self.ids = np.arange(len(verts)) if ids is None else ids  # each vertex's index in the terrain's mesh
        self.loader = loader
        self.tris = np.zeros((0, 3), dtype=np.int32)
        self.shaded = loader is not None  # whether the triangles have corner normals
        self._normals = np.zeros((0, 3, 3))  # NaN where not worked out yet
        self._split = None  # the loader's row of each triangle
        self.trees = []  # (BVHTree or None for no triangles, the index of its first triangle)
        self.owner = None if loader is None else np.full(loader.corridor.marked.shape, -1, dtype=np.int32)

    def add(self, tris, corner_normals=None, split=None):
        """Another tree, of triangles `tris` built from the vertices they use, with their corner normals
        or the loader's rows (`split`) to work them out from."""
        tris = np.asarray(tris).reshape(-1, 3)
        first = len(self.tris)
        self.tris = np.concatenate([self.tris, tris]) if first else tris
        if corner_normals is not None:
            self.shaded = True
        normals = np.full((len(tris), 3, 3), np.nan) if corner_normals is None else corner_normals
        self._normals = np.concatenate([self._normals, np.asarray(normals, dtype=float)])
        if split is not None:
            self._split = split if self._split is None else np.concatenate([self._split, split])
        tree = None
        if len(tris):
            used = np.zeros(len(self.verts), dtype=bool)
            used[tris] = True
            used = np.flatnonzero(used)
            local = np.empty(len(self.verts), dtype=np.int32)
            local[used] = np.arange(len(used), dtype=np.int32)  # each used vertex's index among them
            tree = BVHTree.FromPolygons(self.verts[used].tolist(), local[tris].tolist(), all_triangles=True)
        self.trees.append((tree, first))

    def normals(self, tri):
        """(N, 3, 3) corner normals of triangles `tri`, worked out for those not yet."""
        missing = np.unique(tri[np.isnan(self._normals[tri, 0, 0])])
        if len(missing):
            self._normals[missing] = self.loader.shade(self._split[missing])
        return self._normals[tri]

    def load(self, xy):
        """Load the triangles of the cells of points `xy` (all in the corridor) not loaded yet."""
        at = self.loader.corridor.index(xy)
        new = self.owner[at[:, 0], at[:, 1]] < 0
        if new.any():
            cells = np.zeros(self.owner.shape, dtype=bool)
            cells[at[new, 0], at[new, 1]] = True
            self.owner[cells] = len(self.trees)
            tris, split = self.loader.load(cells)
            self.add(tris, split=split)

    def which(self, xy):
        """(N,) the tree that answers a ray at each of points `xy` (loaded)."""
        if self.owner is None:
            return np.zeros(len(xy), dtype=np.int64)
        at = self.loader.corridor.index(xy)
        return self.owner[at[:, 0], at[:, 1]]


def check_finite(name, values):
    """Refuse a terrain whose coordinates `values` (an array) are not all finite: their sum is, unless
    one is not or they are too large for it."""
    with np.errstate(over="ignore", invalid="ignore"):
        finite = np.isfinite(np.sum(values))
    if not finite and not np.isfinite(values).all():
        raise WalkerError(f"terrain '{name}' has NaN or infinite coordinates; fix its transform")


class Ground:
    """World-space triangles; `cast` drops rays from above the terrain's bounds (`span`, its lowest
    and highest height: those of `verts` unless given).

    With corner normals ((T, 3, 3): the normal each triangle's corners shade with), the normal at a
    hit is interpolated across its triangle from them: as the mesh is shaded, smooth faces change
    slope smoothly from one triangle to the next, flat faces and sharp edges keep their face's own
    normal. Without them it is the triangle's own normal.

    With a `loader`, `verts` (and `ids`, their indices in the terrain's mesh) are those of the faces
    near its corridor, and the triangles are loaded as rays reach them (Trees): a point outside the
    corridor, which no bake Walker plans should reach, is cast against the whole terrain rather than
    answered wrongly.
    """

    def __init__(self, verts, tris, corner_normals=None, name="terrain", loader=None, span=None, ids=None):
        verts = np.asarray(verts, dtype=float)
        if len(tris) == 0 and loader is None:
            raise WalkerError(f"terrain '{name}' has no faces; give it a mesh with faces")
        check_finite(name, verts)
        self.name = name
        low, high = (verts[:, 2].min(), verts[:, 2].max()) if span is None else span
        self.top = float(high) + 1.0
        self.depth = self.top - float(low) + 1.0
        self.trees = Trees(verts, ids, loader)
        if loader is None:
            self.trees.add(tris, corner_normals)
        self.casts = 0
        self.reused = 0
        self._keys = np.zeros(0, dtype=np.int64)  # sorted cells of points cast, and the triangle hit there
        self._tris = np.zeros(0, dtype=np.int64)
        self._pending, self._waiting = [], 0

    verts = property(lambda self: self.trees.verts)
    ids = property(lambda self: self.trees.ids)
    tris = property(lambda self: self.trees.tris)
    corner_normals = property(lambda self: self.trees.normals(np.arange(len(self.tris))) if self.trees.shaded else None)
    corridor = property(lambda self: None if self.trees.loader is None else self.trees.loader.corridor)

    def _reach(self, xy):
        """Load the triangles rays under `xy` meet; cast against the whole terrain from now on if a
        point lies outside the corridor (its own Trees: other copies keep theirs)."""
        if self.corridor is None:
            return
        if self.corridor.covers(xy).all():
            self.trees.load(xy)
            return
        verts, tris, normals = self.trees.loader.whole()
        self.trees = Trees(verts)
        self.trees.add(tris, normals)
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
        self._reach(xy)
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
            if self.trees.shaded and h.any():
                n[h] = self._interpolated(pts[b][h], tri[b][h], np.sign(n[h, 2:3]))
            n[h] *= np.where(n[h, 2:3] < 0, -1.0, 1.0)
        return pts, nrm, hit

    def _cast(self, xy, rows, pts, nrm, tri):
        for a in range(0, len(rows), RAYS):  # the rays' answers are Python objects: a batch at a time
            self._rays(xy, rows[a : a + RAYS], pts, nrm, tri)

    def _rays(self, xy, rows, pts, nrm, tri):
        """Cast the rays under xy[rows] into pts, nrm and tri (rows with no hit are left as they are)."""
        down, top, depth = Vector((0.0, 0.0, -1.0)), self.top, self.depth
        which = self.trees.which(xy[rows])
        for k in np.unique(which):
            tree, first = self.trees.trees[k]
            these = rows[which == k]
            if tree is None:  # cells with no triangles: no ground
                continue
            # map over zipped tuples: a third less time a ray than a comprehension unpacking each point
            found = list(map(tree.ray_cast, zip(*xy[these].T.tolist(), repeat(top)), repeat(down), repeat(depth)))
            index = list(map(itemgetter(2), found))  # (location, normal, index, distance), or all None: no hit
            if None in index:  # the misses are left as they are
                got = [i for i, t in enumerate(index) if t is not None]
                these, found, index = these[got], [found[i] for i in got], [index[i] for i in got]
            if not index:
                continue
            # The point from the hit triangle's plane in float64, as a cached cell answers it, not the
            # tree's float32 location: where triangles meet, whichever of them a tree finds, the same point.
            hit = first + np.array(index)
            pts[these], nrm[these] = self._on_planes(xy[these], hit)
            for i in np.flatnonzero(~np.isfinite(pts[these, 2])):  # a triangle seen edge-on: the tree's point
                pts[these[i]] = found[i][0]
            tri[these] = hit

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
        a, b, c = (self.verts.take(self.tris[t, i], axis=0) for i in range(3))  # rows by take: thrice a[i]'s speed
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
        a, b, c = (self.verts.take(self.tris[t, i], axis=0) for i in range(3))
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
        a, b, c = (self.verts.take(self.tris[tri, i], axis=0) for i in range(3))
        v0, v1, v2 = b - a, c - a, pts - a
        d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
        d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
        den = d00 * d11 - d01 * d01
        w1 = (d11 * d20 - d01 * d21) / den
        w2 = (d00 * d21 - d01 * d20) / den
        vn = self.trees.normals(tri)  # (n, 3 corners, 3)
        vn = vn * np.where((vn @ np.array([0.0, 0.0, 1.0])) * face_up < 0, -1.0, 1.0)[..., None]  # one side
        n = vn[:, 0] * (1 - w1 - w2)[:, None] + vn[:, 1] * w1[:, None] + vn[:, 2] * w2[:, None]
        return n / np.linalg.norm(n, axis=1, keepdims=True)
