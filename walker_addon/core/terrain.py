"""Vertical ray casts against the terrain, built as a BVH tree in world space."""

import numpy as np
from mathutils import Vector
from mathutils.bvhtree import BVHTree

from .errors import WalkerError


class Ground:
    """World-space triangles; `cast` drops rays from above the terrain's bounds.

    With vertex normals, the normal at a hit is interpolated across its triangle from the normals of
    the triangle's vertices, so slopes change smoothly from one triangle to the next instead of
    jumping at every edge; without them it is the triangle's own normal.
    """

    def __init__(self, verts, tris, name="terrain", vertex_normals=None):
        verts = np.asarray(verts, dtype=float)
        if len(tris) == 0:
            raise WalkerError(f"terrain '{name}' has no faces; give it a mesh with faces")
        if not np.isfinite(verts).all():
            raise WalkerError(f"terrain '{name}' has NaN or infinite coordinates; fix its transform")
        self.name = name
        self.verts, self.tris = verts, np.asarray(tris)
        self.vertex_normals = None if vertex_normals is None else np.asarray(vertex_normals, dtype=float)
        self.tree = BVHTree.FromPolygons(verts.tolist(), self.tris.tolist())
        self.top = float(verts[:, 2].max()) + 1.0
        self.depth = self.top - float(verts[:, 2].min()) + 1.0
        self.casts = 0

    def cast(self, xy):
        """Ground points (N, 3), upward unit normals (N, 3) and a hit mask (N,) under points `xy`."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        pts = np.full((len(xy), 3), np.nan)
        nrm = np.full((len(xy), 3), np.nan)
        tri = np.zeros(len(xy), dtype=int)
        down = Vector((0.0, 0.0, -1.0))
        ray = self.tree.ray_cast
        for k, (x, y) in enumerate(xy):
            loc, n, index, _ = ray(Vector((x, y, self.top)), down, self.depth)
            if loc is not None:
                pts[k], nrm[k], tri[k] = loc, n, index
        self.casts += len(xy)
        hit = ~np.isnan(pts[:, 0])
        if self.vertex_normals is not None and hit.any():
            nrm[hit] = self._interpolated(pts[hit], tri[hit], np.sign(nrm[hit, 2:3]))
        nrm[hit] *= np.where(nrm[hit, 2:3] < 0, -1.0, 1.0)
        return pts, nrm, hit

    def _interpolated(self, pts, tri, face_up):
        """Vertex normals blended by the barycentric weights of each point in its triangle."""
        a, b, c = (self.verts[self.tris[tri, i]] for i in range(3))
        v0, v1, v2 = b - a, c - a, pts - a
        d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
        d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
        den = d00 * d11 - d01 * d01
        w1 = (d11 * d20 - d01 * d21) / den
        w2 = (d00 * d21 - d01 * d20) / den
        vn = self.vertex_normals[self.tris[tri]]  # (n, 3 vertices, 3)
        vn = vn * np.where((vn @ np.array([0.0, 0.0, 1.0])) * face_up < 0, -1.0, 1.0)[..., None]  # one side
        n = vn[:, 0] * (1 - w1 - w2)[:, None] + vn[:, 1] * w1[:, None] + vn[:, 2] * w2[:, None]
        return n / np.linalg.norm(n, axis=1, keepdims=True)
