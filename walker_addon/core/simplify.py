"""Fewer keys for a dense bake: LINEAR keys that keep every curve within a tolerance of it.

Each channel is cut into straight segments greedily, all channels at once, one frame at a time: a
segment starts at a key (frame, value) and, for every later frame, the slopes that keep the line within
the tolerance of that frame's value narrow a cone of slopes. When the cone would empty, the segment
ends on the frame before, on the line through the middle of the cone so far, and that point is the next
key. So every frame of the dense bake is within the tolerance of the simplified curve (the keys need
not lie on the dense values), with no backtracking: time is linear in frames.

The keys are written as float32, as Blender stores them, and Blender interpolates in float32: the
tolerance is tightened by a few float32 steps of each channel's magnitude to leave room for that. A
channel too large for its tolerance at float32 precision keeps all its keys.
"""

import numpy as np

FLOAT32_STEPS = 8  # float32 rounding steps (of a channel's largest magnitude) kept out of the tolerance


def margin(values):
    """(C,) how much of the tolerance float32 storage and interpolation may use, per channel."""
    big = np.max(np.abs(values), axis=0) if len(values) else np.zeros(values.shape[1:])
    return FLOAT32_STEPS * np.spacing(np.maximum(big, 1.0).astype(np.float32)).astype(float)


def reduce(frames, values, tol):
    """[(key frames, key values)] per column of values (F, C), keyed at frames (F,) increasing.

    Every column evaluated (linearly) at every frame is within `tol` of values, allowing for float32.
    """
    frames = np.asarray(frames, dtype=float)
    dense = np.asarray(values, dtype=np.float32).astype(float)  # what a dense bake stores
    n, c = dense.shape
    if n < 3:
        return [(frames.copy(), dense[:, k].copy()) for k in range(c)]
    room = tol - margin(dense)
    keep_all = room <= 0
    room = np.where(keep_all, 0.0, room)
    anchor_f = np.full(c, frames[0])
    anchor_v = dense[0].copy()
    lo, hi = np.full(c, -np.inf), np.full(c, np.inf)
    ends_j, ends_c, ends_v = [], [], []
    for j in range(1, n):
        dt = frames[j] - anchor_f
        new_lo = np.maximum(lo, (dense[j] - room - anchor_v) / dt)
        new_hi = np.minimum(hi, (dense[j] + room - anchor_v) / dt)
        cut = (new_lo > new_hi) | keep_all
        if j == 1:
            cut &= keep_all  # the first segment always reaches frame 1
        if cut.any():
            k = np.flatnonzero(cut)
            prev = frames[j - 1]
            with np.errstate(invalid="ignore"):  # kept channels' cones are unbounded at first
                slope = np.where(keep_all[k], 0.0, (lo[k] + hi[k]) / 2)
            v = np.where(keep_all[k], dense[j - 1, k], anchor_v[k] + slope * (prev - anchor_f[k]))
            if j - 1 > 0:
                ends_j.append(np.full(len(k), j - 1))
                ends_c.append(k)
                ends_v.append(v)
            anchor_f[k], anchor_v[k] = prev, v
            new_lo[k] = (dense[j, k] - room[k] - v) / (frames[j] - prev)
            new_hi[k] = (dense[j, k] + room[k] - v) / (frames[j] - prev)
        lo, hi = new_lo, new_hi
    last = np.where(keep_all, dense[-1], anchor_v + (lo + hi) / 2 * (frames[-1] - anchor_f))
    ends_j.append(np.full(c, n - 1))
    ends_c.append(np.arange(c))
    ends_v.append(last)
    js, cs, vs = np.concatenate(ends_j), np.concatenate(ends_c), np.concatenate(ends_v)
    order = np.lexsort((js, cs))
    js, cs, vs = js[order], cs[order], vs[order]
    splits = np.searchsorted(cs, np.arange(1, c))
    out = []
    for k, (j, v) in enumerate(zip(np.split(js, splits), np.split(vs, splits))):
        out.append((np.r_[frames[0], frames[j]], np.r_[dense[0, k], v]))
    return out


def max_error(frames, values, keys):
    """(C,) largest difference, over every frame, between values (F, C) and the keyed curves."""
    dense = np.asarray(values, dtype=np.float32).astype(float)
    return np.array(
        [
            np.abs(np.interp(frames, kf, np.float32(kv).astype(float)) - dense[:, k]).max()
            for k, (kf, kv) in enumerate(keys)
        ]
    )
