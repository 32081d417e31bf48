"""Vertical ray casts against the terrain, built as a BVH tree in world space."""

import numpy as np
from mathutils import Vector
from mathutils.bvhtree import BVHTree

from .errors import WalkerError


class Ground:
    """World-space triangles; `cast` drops rays from above the terrain's bounds."""

    def __init__(self, verts, tris, name="terrain"):
        verts = np.asarray(verts, dtype=float)
        if len(tris) == 0:
            raise WalkerError(f"terrain '{name}' has no faces; give it a mesh with faces")
        if not np.isfinite(verts).all():
            raise WalkerError(f"terrain '{name}' has NaN or infinite coordinates; fix its transform")
        self.name = name
        self.tree = BVHTree.FromPolygons(verts.tolist(), np.asarray(tris).tolist())
        self.top = float(verts[:, 2].max()) + 1.0
        self.depth = self.top - float(verts[:, 2].min()) + 1.0
        self.casts = 0

    def cast(self, xy):
        """Ground points (N, 3), upward unit normals (N, 3) and a hit mask (N,) under points `xy`."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        pts = np.full((len(xy), 3), np.nan)
        nrm = np.full((len(xy), 3), np.nan)
        down = Vector((0.0, 0.0, -1.0))
        ray = self.tree.ray_cast
        for k, (x, y) in enumerate(xy):
            loc, n, _, _ = ray(Vector((x, y, self.top)), down, self.depth)
            if loc is not None:
                pts[k] = loc
                nrm[k] = n
        self.casts += len(xy)
        hit = ~np.isnan(pts[:, 0])
        nrm[hit] *= np.where(nrm[hit, 2:3] < 0, -1.0, 1.0)
        return pts, nrm, hit
