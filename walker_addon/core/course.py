"""The course: how far along the route the walker is on each frame, and the ground under it."""

import math
from dataclasses import dataclass, replace

import numpy as np

from .runs import intervals
from .slopes import Weights, slopes

STEEP = 45.0  # degrees: past this the tan weights clamp at 1, the steepest the walks are made for
GRID = 0.05  # metres between the route samples that the stride-matched timing is integrated over


@dataclass
class Course:
    """The route sampled at arc lengths `s`: each sample's place, heading, the ground under it and
    its slopes; for a bake, one sample a frame (`frames`) and the route's `grid` beside it."""

    s: np.ndarray  # (N,) metres along the route
    pos: np.ndarray  # (N, 2) world XY
    heading: np.ndarray  # (N, 2) unit, horizontal
    ground: np.ndarray  # (N, 3) the terrain's point under each sample
    normal: np.ndarray  # (N, 3) its normal there
    hit: np.ndarray  # (N,) whether the terrain has ground there
    theta: np.ndarray  # (N,) slope along the heading, radians (uphill > 0)
    phi: np.ndarray  # (N,) slope across it (ground rising to the left > 0)
    frames: np.ndarray | None = None  # (N,) the frame of each sample, for a bake's course
    phase: np.ndarray | None = None  # (N,) the walk cycles' phase on each frame, in [0, 1)
    paced: bool = False  # the phases are paced to a fixed --speed (gait.paced_phases)
    grid: "Course | None" = None  # the route every GRID metres, from along()
    left_out: tuple = ()  # the walks left out (roles): their weight goes to the walk below them

    @property
    def weights(self):
        return Weights.of(self.theta, self.phi, self.left_out)

    @property
    def yaw(self):
        """(N,) the heading's angle about Z, unwrapped so it turns smoothly."""
        return np.unwrap(np.arctan2(self.heading[:, 1], self.heading[:, 0]))

    def with_slopes(self, theta, phi):
        return replace(self, theta=theta, phi=phi)


def sample(route, ground, s, left_out=()):
    """The course at arc lengths `s`, for a bake whose `left_out` walks are left out."""
    pos, heading = route.sample(s)
    point, normal, hit = ground.cast(pos)
    theta, phi = slopes(heading, np.where(hit[:, None], normal, (0.0, 0.0, 1.0)))
    return Course(
        s=s, pos=pos, heading=heading, ground=point, normal=normal, hit=hit, theta=theta, phi=phi, left_out=left_out
    )


def along(route, ground, s_max=None, left_out=()):
    """The course sampled every GRID metres along the whole route, whatever the walker's speed; with
    `s_max`, only as far as the first of those samples at or past it (the same samples, fewer casts)."""
    s = np.linspace(0.0, route.length, max(int(math.ceil(route.length / GRID)), 1) + 1)
    if s_max is not None:
        s = s[: max(int(np.searchsorted(s, s_max, side="left")) + 1, 2)]
    return sample(route, ground, s, left_out)


def arc_lengths(route, grid, strides, cycle, step=None, n_max=None):
    """Arc length on each frame from the first, until the route's end or `n_max` frames.

    With a fixed `step` (metres per frame) the walker moves uniformly. Otherwise the stride is
    matched: at every point of the route (`grid`, from along()) the walker covers the stride the
    blend gives there in one cycle, so the frames it takes to reach each arc length are the
    integral of cycle/stride, and the frames' arc lengths are that integral inverted.
    """
    if step is not None:
        n = int(math.floor(route.length / step + 1e-6)) + 1
        return np.arange(n if n_max is None else min(n, n_max)) * step
    per_metre = cycle / grid.weights.blend(strides)
    frames_at = np.r_[0.0, np.cumsum(np.diff(grid.s) * (per_metre[:-1] + per_metre[1:]) / 2)]
    n = int(math.floor(frames_at[-1] + 1e-6)) + 1  # a walk that ends on a frame, despite rounding
    n = n if n_max is None else min(n, n_max)
    return np.interp(np.arange(n), frames_at, grid.s)


def footprint_slopes(grid, s, heading, window):
    """θ, φ from the terrain's mean normal over the footprint [s - window/2, s + window/2] along the
    route: one box filter that both takes the slope under the whole foot span and keeps the
    weights from jittering on a noisy mesh."""
    n = np.where(grid.hit[:, None], grid.normal, (0.0, 0.0, 1.0))
    ds = np.diff(grid.s)[:, None]
    integral = np.vstack([np.zeros(3), np.cumsum((n[:-1] + n[1:]) / 2 * ds, axis=0)])
    a = np.clip(s - window / 2, 0.0, grid.s[-1])
    b = np.clip(s + window / 2, 0.0, grid.s[-1])
    mean = np.stack(
        [np.interp(b, grid.s, integral[:, k]) - np.interp(a, grid.s, integral[:, k]) for k in range(3)], axis=1
    )
    point = b - a < 1e-9  # a zero-length window (or route): the normal at the point itself
    mean[point] = np.stack([np.interp(s[point], grid.s, n[:, k]) for k in range(3)], axis=1)
    return slopes(heading, mean / np.linalg.norm(mean, axis=1, keepdims=True))


def stretches(mask, s):
    """[(from, to)] arc-length spans where `mask` holds, for sampled arc lengths `s`."""
    return [(float(s[a]), float(s[b])) for a, b in intervals(mask)]


def steepest(theta, phi):
    """The steeper of |θ| and |φ| (radians), in degrees."""
    return np.degrees(np.maximum(np.abs(theta), np.abs(phi)))


def survey(route, ground):
    """The course along the whole route: θ and φ ranges (over the terrain), and the stretches
    steeper than STEEP and off the terrain, in metres."""
    c = along(route, ground)
    th, ph = np.degrees(c.theta[c.hit]), np.degrees(c.phi[c.hit])
    steep = c.hit & (steepest(c.theta, c.phi) > STEEP)
    return {
        "length_m": route.length,
        "theta_range_deg": [float(th.min()), float(th.max())] if c.hit.any() else None,
        "phi_range_deg": [float(ph.min()), float(ph.max())] if c.hit.any() else None,
        "steep_m": stretches(steep, c.s),
        "off_terrain_m": stretches(~c.hit, c.s),
    }
