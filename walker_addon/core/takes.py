"""A walk cycle from a take, on arrays: the feet's strikes, the steady stretch of walking, the cycle
turned onto the forward axis, and its loop seam blended (docs/method.md, *A walk cycle from a take*)."""

import math

import numpy as np

from .gait import PLANTED_HEIGHT
from .runs import intervals

STANCE_SPEED = 0.25  # m/s: a foot this slow over the ground, and near it, is planted
MIN_STANCE = 0.1  # seconds: a planted run or a lift shorter than this is noise
WALK_SPEED = 0.3  # m/s: a cycle slower than this stands rather than walks
STEADY_SPREAD = 0.1  # a steady cycle's speed and length are within 10 % of its neighbours'
STEADY_TURN = math.radians(10.0)  # and its heading within this of theirs
SEAM_FRAMES = 4  # frames on each side of the seam that share its closing


def planted(feet, fps):
    """(n, 2) whether each foot is planted on each frame of a take: its slowest contact point moves
    slower than STANCE_SPEED over the ground and its lowest is within PLANTED_HEIGHT of the lowest
    it rests at (a low percentile, so a point that dips for a frame does not set the ground).

    feet: (n, 2 feet, points, 3) contact points in the upright frame, metres."""
    speed = np.linalg.norm(np.gradient(feet[..., :2], axis=0), axis=-1).min(axis=2) * fps
    low = feet[..., 2].min(axis=2)
    down = (speed < STANCE_SPEED) & (low < np.percentile(low, 5, axis=0) + PLANTED_HEIGHT)
    shortest = max(1, round(MIN_STANCE * fps))
    return np.stack([_debounced(down[:, foot], shortest) for foot in range(2)], 1)


def _debounced(mask, shortest):
    """`mask` with gaps shorter than `shortest` frames filled, then runs shorter than it dropped."""
    out = mask.copy()
    for value in (True, False):
        for a, b in intervals(out != value):
            if b - a + 1 < shortest and a > 0 and b < len(out) - 1:
                out[a : b + 1] = value
    return out


def strikes(down):
    """Frames at which a foot lands: the first frame of each planted run after the take's first."""
    return np.array([a for a, _ in intervals(down) if a > 0], dtype=int)


def steady_cycle(root, left_strikes, fps):
    """(start, end) frames of the steadiest gait cycle, from one left strike to the next, or None.

    A cycle is steady when it walks (faster than WALK_SPEED) and the cycles either side of it have its
    speed, length and heading (its root's horizontal travel over the cycle) within STEADY_SPREAD and
    STEADY_TURN: neither a turn nor a stop is near. Of the longest run of steady cycles, the middle one.
    root: (n, 3) the root's head in the upright frame."""
    if len(left_strikes) < 4:
        return None
    chord = root[left_strikes[1:], :2] - root[left_strikes[:-1], :2]
    length = np.diff(left_strikes) / fps
    speed = np.linalg.norm(chord, axis=1) / length
    heading = np.arctan2(chord[:, 1], chord[:, 0])
    steady = np.zeros(len(chord), dtype=bool)
    for k in range(1, len(chord) - 1):
        near = [k - 1, k + 1]
        steady[k] = (
            speed[k] > WALK_SPEED
            and np.all(np.abs(speed[near] / speed[k] - 1) <= STEADY_SPREAD)
            and np.all(np.abs(length[near] / length[k] - 1) <= STEADY_SPREAD)
            and np.all(np.abs(np.angle(np.exp(1j * (heading[near] - heading[k])))) <= STEADY_TURN)
        )
    runs = intervals(steady)
    if not runs:
        return None
    a, b = max(runs, key=lambda run: run[1] - run[0])
    k = (a + b) // 2
    return int(left_strikes[k]), int(left_strikes[k + 1])


def heading_turn(root):
    """The angle about Z that turns the root's horizontal travel from its first frame to its last onto +X."""
    dx, dy = root[-1, :2] - root[0, :2]
    return -math.atan2(dy, dx)


def seam_blend(values, drift, quat_cols):
    """A cycle's (m, width) channel values with its seam closed: each channel's last frame minus its first
    becomes `drift` (its root travel; 0 elsewhere), half the gap taken off each end, faded out over
    SEAM_FRAMES frames either side with a cosine, and quaternion groups (G, 4) of columns renormalised."""
    out = values.copy()
    gap = values[-1] - values[0] - drift
    frames = min(SEAM_FRAMES, (len(values) - 1) // 2)
    fade = 0.5 * (1 + np.cos(np.pi * np.arange(frames) / frames))[:, None]
    out[:frames] += 0.5 * gap * fade
    out[len(values) - frames :] -= 0.5 * gap * fade[::-1]
    if len(quat_cols):
        q = out[:, quat_cols]
        out[:, quat_cols] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return out
