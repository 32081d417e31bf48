"""--holes hold: the terrain with its holes (and its edges) filled by the last ground before them."""

import numpy as np
from mathutils import Vector
from mathutils.kdtree import KDTree

from .errors import WalkerError
from .runs import last_true, next_true


class HeldGround:
    """A Ground whose rays never miss: where the terrain has no ground, the answer is the plane of
    the last ground point before that place along the route (the first one after it, for a hole at
    the route's start), with that point's normal.

    `grid` is course.along() of the route over the real terrain. Everything but `cast` is the
    terrain's own (its name, its counts).
    """

    def __init__(self, ground, grid, route_name):
        hit = grid.hit
        if not hit.any():
            raise WalkerError(
                f"terrain '{ground.name}' has no ground anywhere under path '{route_name}'; "
                f"move the path over the terrain"
            )
        self.base = ground
        last, first = last_true(hit), next_true(hit)
        self.held = np.where(last >= 0, last, first)  # per route sample: the ground sample it holds
        self.point, self.normal = grid.ground, grid.normal
        self._near = KDTree(len(hit))
        for k, (x, y) in enumerate(grid.pos):
            self._near.insert(Vector((x, y, 0.0)), k)
        self._near.balance()

    def __getattr__(self, name):
        if name == "base":
            raise AttributeError(name)
        return getattr(self.base, name)

    def holes(self, xy):
        """Whether the real terrain has no ground under each of points `xy`."""
        return ~self.base.cast(xy, normals=False)[2]

    def cast(self, xy, normals=True):
        pts, nrm, hit = self.base.cast(xy, normals)
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        for k in np.flatnonzero(~hit):
            x, y = xy[k]
            j = self.held[self._near.find(Vector((x, y, 0.0)))[1]]
            p, n = self.point[j], self.normal[j]
            pts[k] = x, y, p[2] - (n[0] * (x - p[0]) + n[1] * (y - p[1])) / n[2]
            if nrm is not None:
                nrm[k] = n
        return pts, nrm, np.ones(len(hit), dtype=bool)
