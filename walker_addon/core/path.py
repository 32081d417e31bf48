"""The route: a path's XY projection parameterised by arc length."""

import numpy as np

from .errors import WalkerError


class Route:
    """A polyline in XY; positions and unit headings at any arc length.

    `smooth` is for a tessellated smooth curve: the heading turns continuously between vertex
    tangents. A true polyline keeps each segment's own direction and turns at its corners.
    """

    def __init__(self, points_xy, name="path", smooth=True, closed=False):
        pts = np.asarray(points_xy, dtype=float)[:, :2]
        if len(pts) > 1:
            keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9]
            pts = pts[keep]
        if len(pts) < 2:
            raise WalkerError(f"path '{name}' has zero length in XY; give it at least two distinct points")
        self.name = name
        seg = np.diff(pts, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        self.points = pts
        self.s = np.r_[0.0, np.cumsum(seg_len)]
        self.length = float(self.s[-1])
        self.directions = seg / seg_len[:, None]
        self.smooth = smooth
        d = self.directions
        seam = d[:1] + d[-1:]  # a closed curve's two ends meet: its heading turns across the seam
        first, last = (seam, seam) if closed else (d[:1], d[-1:])
        tang = np.vstack([first, d[:-1] + d[1:], last])
        cusp = np.linalg.norm(tang, axis=1) < 1e-9  # the path turns right back: the way it goes on
        tang[cusp] = np.vstack([d, d[-1:]])[cusp]
        self.tangents = tang / np.linalg.norm(tang, axis=1, keepdims=True)

    def sample(self, s):
        """(positions (N, 2), unit headings (N, 2)) at arc lengths `s`, clamped to the route."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2)
        t = ((s - self.s[i]) / (self.s[i + 1] - self.s[i]))[:, None]
        pos = self.points[i] * (1 - t) + self.points[i + 1] * t
        if not self.smooth:
            return pos, self.directions[i]
        head = self.tangents[i] * (1 - t) + self.tangents[i + 1] * t
        norm = np.linalg.norm(head, axis=1, keepdims=True)
        turn = norm[:, 0] < 1e-9  # halfway round a turn back: the segment's own direction
        head[turn], norm[turn] = self.directions[i[turn]], 1.0
        return pos, head / norm
