"""Runs of a boolean array: where it holds, as index ranges."""

import numpy as np


def intervals(mask):
    """[(start, end)] inclusive index ranges where a boolean array holds."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(edges[::2], edges[1::2] - 1))


def circular_runs(mask):
    """[(start, end)] inclusive index ranges where a circular boolean array holds, `end` past the
    array's end where a run wraps; [] if it holds everywhere or nowhere."""
    if mask.all() or not mask.any():
        return []
    shift = int(np.flatnonzero(~mask)[0])  # start the count on a False, so no run wraps
    return [(s + shift, e + shift) for s, e in intervals(np.roll(mask, -shift))]


def last_true(mask):
    """Per index along the first axis of a boolean array, the last index at or before it where `mask`
    holds (-1 before the first such), each column on its own."""
    at = np.arange(len(mask)).reshape(-1, *[1] * (mask.ndim - 1))
    return np.maximum.accumulate(np.where(mask, at, -1), axis=0)


def next_true(mask):
    """Per index along the first axis of a boolean array, the first index at or after it where `mask`
    holds (len(mask) after the last such), each column on its own."""
    at = np.arange(len(mask)).reshape(-1, *[1] * (mask.ndim - 1))
    return np.flip(np.minimum.accumulate(np.flip(np.where(mask, at, len(mask)), 0), axis=0), 0)
