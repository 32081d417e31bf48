"""Walks in step (docs/method.md eq. 9c): each walk's foot events, and the piecewise-linear phase map
that puts a walk's events on the flat walk's."""

import numpy as np

from .runs import circular_runs

EVENTS = ("left strike", "left lift", "right strike", "right lift")
MIN_STEP = 0.1  # of a cycle: a foot moving backward for less than this is not taking a step


def foot_events(forward):
    """((4,) phases in [0, 1) of the left strike, left lift, right strike and right lift, or None;
    (2,) steps each foot takes a cycle) of one walk.

    forward: (n + 1, 2) each foot's forward position, root travel taken out, at phases 0 .. 1 (the
    last is the first again). A foot strikes where it starts its longest run of moving backward (its
    stance) and lifts where that run ends: where its speed crosses zero, found to a fraction of a
    sample by interpolating the speed between the samples' midpoints.
    """
    speed = np.diff(forward, axis=0)  # (n, 2) per interval, backward is negative
    n = len(speed)
    events, steps = [], []
    for v in speed.T:
        runs = circular_runs(v < 0)
        steps.append(sum(e - s + 1 >= MIN_STEP * n for s, e in runs))
        if not runs:
            events.append(None)
            continue
        s, e = max(runs, key=lambda r: r[1] - r[0])
        before, after = v[(s - 1) % n], v[(e + 1) % n]
        strike = s - 0.5 + before / (before - v[s % n])
        lift = e + 0.5 + v[e % n] / (v[e % n] - after)
        events.append((strike / n % 1.0, lift / n % 1.0))
    if None in events:
        return None, np.array(steps)
    return np.array([p for foot in events for p in foot]), np.array(steps)


def phase_map(flat, walk, tolerance):
    """The knots (x, offset) of a walk's phase map, eq. 9c: at the flat walk's phase x of each event,
    how far the walk's own event lies from it; events within `tolerance` of a phase apart in the flat
    walk make one knot. Returns (knots, None), or (None, why) when the events cannot be matched."""
    offset = (walk - flat + 0.5) % 1.0 - 0.5
    order = np.argsort(flat)
    gaps = np.diff(np.r_[flat[order], flat[order[0]] + 1.0])
    start = (int(np.argmax(gaps)) + 1) % 4  # start after the widest gap: no knot wraps
    x = np.r_[flat[order][start:], flat[order][:start] + 1.0]
    order = np.roll(order, -start)
    groups = np.split(np.arange(4), np.flatnonzero(np.diff(x) > tolerance) + 1)
    for g in groups:
        if np.ptp(offset[order[g]]) > tolerance:
            a, b = (EVENTS[order[i]] for i in (g[np.argmin(offset[order[g]])], g[np.argmax(offset[order[g]])]))
            return None, f"its {a} and {b} fall apart where the flat walk's fall together"
    knots = np.array([(x[g].mean(), offset[order[g]].mean()) for g in groups])
    own = knots[:, 0] + knots[:, 1]
    back = np.flatnonzero(np.diff(np.r_[own, own[0] + 1.0]) <= 0)
    if len(back):
        i = back[0]
        a, b = (EVENTS[order[groups[j % len(groups)][0]]] for j in (i, i + 1))
        return None, f"its {b} does not come after its {a}, as the flat walk's does"
    return knots, None


def warp(phase, knots):
    """Each flat-walk phase (n,) mapped to the walk's own phase in [0, 1): the phase plus the offset
    interpolated linearly, cyclically, between the knots."""
    return (phase + np.interp(phase, knots[:, 0], knots[:, 1], period=1.0)) % 1.0
