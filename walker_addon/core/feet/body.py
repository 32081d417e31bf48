"""The body's height: it follows the lowest planted foot, damped, and comes down where a leg could
not otherwise reach its foot."""

import numpy as np

LOWEST = 0.3  # the body crouches by at most this fraction of the leg to reach a foot


def gaussian(values, sigma):
    """Zero-phase Gaussian smoothing along frames (edges held), so it neither lags nor leads."""
    if sigma <= 0 or len(values) < 2:
        return values.copy()
    half = int(np.ceil(3 * sigma))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    padded = np.pad(values, (half, half), mode="edge")
    return np.convolve(padded, kernel, mode="valid")


def running_max(values, half):
    padded = np.pad(values, (half, half), mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    return windows.max(axis=1)


def body_height(planted_gap, reach_excess, sigma):
    """Body heights (F,): the offset that lands the lowest planted foot, damped, lowered where a
    planted foot could not otherwise be reached.

    planted_gap: (F, 2) how far each planted foot's pivot must move down to meet the ground with the
    body at height 0 (NaN when the foot is not planted). Frames with no planted foot take the height
    interpolated from their neighbours.
    """
    need = np.min(np.where(np.isnan(planted_gap), np.inf, planted_gap), axis=1)  # the lowest planted foot
    known = np.isfinite(need)
    if not known.any():
        return np.zeros(len(need))
    frames = np.arange(len(need))
    need = np.interp(frames, frames[known], need[known])
    z = gaussian(need, sigma)
    return z if reach_excess is None else lowered(z, reach_excess, sigma)


def lowered(z, excess, sigma):
    """Body heights z (F,) brought down by each frame's excess (F,), damped as body_height damps."""
    # A running max as wide as the smoothing kernel, so the smoothed lowering meets every frame's need.
    return z - gaussian(running_max(excess, int(np.ceil(3 * sigma))), sigma)
