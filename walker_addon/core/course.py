"""The course: how far along the route the walker is on each frame, and the ground under it."""

import math

import numpy as np

from .gait import blend_scalar
from .slopes import slopes, weights

GRID = 0.05  # metres between the route samples that the stride-matched timing is integrated over


def sample(route, ground, s):
    """Position, heading, ground point, normal, hit mask, θ, φ, w_fb, w_lr at arc lengths `s`."""
    pos, heading = route.sample(s)
    point, normal, hit = ground.cast(pos)
    theta, phi = slopes(heading, np.where(hit[:, None], normal, (0.0, 0.0, 1.0)))
    w_fb, w_lr = weights(theta, phi)
    return dict(pos=pos, heading=heading, ground=point, normal=normal, hit=hit, theta=theta, phi=phi,
                w_fb=w_fb, w_lr=w_lr)


def along(route, ground, s_max=None):
    """The course sampled every GRID metres along the whole route, whatever the walker's speed; with
    `s_max`, only as far as the first of those samples at or past it (the same samples, fewer casts)."""
    s = np.linspace(0.0, route.length, max(int(math.ceil(route.length / GRID)), 1) + 1)
    if s_max is not None:
        s = s[:max(int(np.searchsorted(s, s_max, side="left")) + 1, 2)]
    c = sample(route, ground, s)
    c["s"] = s
    return c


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
    stride = blend_scalar(strides, grid["w_fb"], grid["w_lr"], grid["theta"] >= 0, grid["phi"] >= 0)
    per_metre = cycle / stride
    frames_at = np.r_[0.0, np.cumsum(np.diff(grid["s"]) * (per_metre[:-1] + per_metre[1:]) / 2)]
    n = int(math.floor(frames_at[-1] + 1e-6)) + 1  # a walk that ends on a frame, despite rounding
    n = n if n_max is None else min(n, n_max)
    return np.interp(np.arange(n), frames_at, grid["s"])


def footprint_slopes(grid, s, heading, window):
    """θ, φ from the terrain's mean normal over the footprint [s - window/2, s + window/2] along the
    route: one box filter that both takes the slope under the whole foot span and keeps the
    weights from jittering on a noisy mesh."""
    n = np.where(grid["hit"][:, None], grid["normal"], (0.0, 0.0, 1.0))
    ds = np.diff(grid["s"])[:, None]
    integral = np.vstack([np.zeros(3), np.cumsum((n[:-1] + n[1:]) / 2 * ds, axis=0)])
    a = np.clip(s - window / 2, 0.0, grid["s"][-1])
    b = np.clip(s + window / 2, 0.0, grid["s"][-1])
    mean = np.stack([np.interp(b, grid["s"], integral[:, k]) - np.interp(a, grid["s"], integral[:, k])
                     for k in range(3)], axis=1)
    point = b - a < 1e-9  # a zero-length window (or route): the normal at the point itself
    mean[point] = np.stack([np.interp(s[point], grid["s"], n[:, k]) for k in range(3)], axis=1)
    return slopes(heading, mean / np.linalg.norm(mean, axis=1, keepdims=True))


def stretches(mask, s):
    """[(from, to)] arc-length spans where `mask` holds, for sampled arc lengths `s`."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return [(float(s[a]), float(s[b - 1])) for a, b in zip(edges[::2], edges[1::2])]


def survey(route, ground):
    """The course along the whole route: θ and φ ranges (over the terrain), and the stretches
    steeper than 45° and off the terrain, in metres."""
    c = along(route, ground)
    s, hit = c["s"], c["hit"]
    th, ph = np.degrees(c["theta"][hit]), np.degrees(c["phi"][hit])
    steep = hit & (np.degrees(np.maximum(np.abs(c["theta"]), np.abs(c["phi"]))) > 45)
    return {
        "length_m": route.length,
        "theta_range_deg": [float(th.min()), float(th.max())] if hit.any() else None,
        "phi_range_deg": [float(ph.min()), float(ph.max())] if hit.any() else None,
        "steep_m": stretches(steep, s),
        "off_terrain_m": stretches(~hit, s),
    }
