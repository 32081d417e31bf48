"""Swing clearance on uneven ground: how high a swinging foot's sole is kept over the terrain.

A walk made on flat ground may pass its swing foot a couple of centimetres over its floor; over bumps
that scuffs the toes. Full mode keeps the sole at least a clearance over the terrain under it, eased
in after lift-off and out before strike, so the foot neither pops off the ground nor slams onto it,
and never below the ground under where it is on the next frame, so it does not pass through a rising
bump or a step's edge between two frames; stance is untouched (docs/method.md eq. 19).
"""

import numpy as np

from ..runs import last_true, next_true
from ..terrain import heights
from .lock import smoothstep

EASE = 0.2  # of a swing: the clearance eases in over its first 20 % and out over its last


def floor(planted, clearance):
    """(F, 2) the least height of each foot's sole over the terrain: 0 while planted, and over a swing
    from the lift-off frame a to the strike frame b, at frame f, with n = b - a,

        clearance · s((f - a) / (EASE n)) · s((b - f) / (EASE n)),   s(x) = smoothstep(min(x, 1)).

    A swing cut by the bake's first or last frame is not eased at that end (its lift-off or strike is
    not baked), and eased at the other as the longest whole swing of the bake is (n at least its)."""
    n_frames = len(planted)
    f = np.arange(n_frames)[:, None]
    lift, strike = last_true(planted), next_true(planted)  # the last planted frame so far, the next one
    n = strike - lift
    whole = ~planted & (lift >= 0) & (strike < n_frames)
    span = EASE * np.where(whole, n, np.maximum(n, n[whole].max(initial=0)))
    ease_in = np.where(lift < 0, 1.0, _ease(f - lift, span))
    ease_out = np.where(strike >= n_frames, 1.0, _ease(strike - f, span))
    return np.where(planted, 0.0, clearance * ease_in * ease_out)


def _ease(frames, span):
    return smoothstep(np.clip(frames / np.maximum(span, 1e-9), 0.0, 1.0))


def ahead(points, ground):
    """(F,) the offset putting a foot's lowest point (points: (F, k, 3), with the body at height 0) on
    the terrain under where it is on the next frame (on the last frame, under itself): the ground it
    moves onto; -inf where there is none."""
    nxt = np.concatenate([points[1:], points[-1:]])
    return (heights(ground, nxt[..., :2]) - points[..., 2]).max(axis=1)
