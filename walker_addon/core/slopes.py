"""Slopes along and across the heading (method.md eq. 4-6) and the tan weights (eq. 1-3)."""

import numpy as np


def slopes(heading, normal):
    """θ (uphill > 0) and φ (ground rising to the walker's left > 0), radians, per row."""
    hx, hy = heading[:, 0], heading[:, 1]
    n = normal / np.linalg.norm(normal, axis=1, keepdims=True)
    v = np.stack([hx, hy, -(hx * n[:, 0] + hy * n[:, 1]) / n[:, 2]], axis=1)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    left = np.cross(n, v)
    left /= np.linalg.norm(left, axis=1, keepdims=True)
    return np.arcsin(np.clip(v[:, 2], -1, 1)), np.arcsin(np.clip(left[:, 2], -1, 1))


def weights(theta, phi):
    """w_fb = min(|tan θ|, 1) and w_lr = min(|tan φ|, 1)."""
    return np.minimum(np.abs(np.tan(theta)), 1.0), np.minimum(np.abs(np.tan(phi)), 1.0)
