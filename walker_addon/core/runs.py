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
