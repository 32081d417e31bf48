"""Runs of a boolean array: where it holds, as index ranges."""

import numpy as np


def intervals(mask):
    """[(start, end)] inclusive index ranges where a boolean array holds."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(edges[::2], edges[1::2] - 1))


def longest_circular_run_start(mask):
    """Index at which the longest circular run of True in `mask` starts; None if all or none are True."""
    if mask.all() or not mask.any():
        return None
    shift = int(np.flatnonzero(~mask)[0])  # start the count on a False, so no run wraps
    starts, ends = np.array(intervals(np.roll(mask, -shift))).T
    return int((starts[np.argmax(ends - starts)] + shift) % len(mask))
