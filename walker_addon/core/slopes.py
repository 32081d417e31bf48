"""Slopes along and across the heading (docs/method.md eq. 4-6) and the tan weights (eq. 1-3)."""

from dataclasses import dataclass

import numpy as np

# Where a walk left out gives its weight (docs/method.md, "Fewer than five walks"): the walk below it.
BELOW = {
    "uphill": "the flat walk's side blend",
    "downhill": "the flat walk's side blend",
    "cross_left_high": "the flat walk",
    "cross_right_high": "the flat walk",
}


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


@dataclass
class Weights:
    """Per frame (or route sample), the blend weights and the side walks they choose (eq. 2-3)."""

    fb: np.ndarray  # w_fb, toward the uphill or downhill walk
    lr: np.ndarray  # w_lr, toward the left-high or right-high walk
    uphill: np.ndarray  # θ >= 0: the uphill walk, else the downhill one
    left_high: np.ndarray  # φ >= 0: the left-high walk, else the right-high one

    @classmethod
    def of(cls, theta, phi, left_out=()):
        """The slopes' weights, 0 where the walk a sign picks is left out (`left_out`, roles): its
        weight goes to the walk below it (BELOW), in every blend of the walks."""
        fb, lr = weights(theta, phi)
        uphill, left_high = theta >= 0, phi >= 0
        fb = np.where(np.where(uphill, "uphill" in left_out, "downhill" in left_out), 0.0, fb)
        lr = np.where(np.where(left_high, "cross_left_high" in left_out, "cross_right_high" in left_out), 0.0, lr)
        return cls(fb, lr, uphill, left_high)

    def blend(self, values):
        """eq. 2-3 applied to per-walk values (ROLES order), each (F,) or (F, ...) per frame."""
        flat, up, down, lh, rh = values
        extra = (1,) * (np.ndim(flat) - 1)

        def per_frame(a):
            return a.reshape(a.shape + extra)

        w_fb, w_lr = per_frame(self.fb), per_frame(self.lr)
        a_lr = np.where(per_frame(self.left_high), lh, rh) * w_lr + flat * (1 - w_lr)
        return np.where(per_frame(self.uphill), up, down) * w_fb + a_lr * (1 - w_fb)


def left_out_notes(left_out):
    """A line for each walk left out, saying where its weight goes."""
    return [f"no {role.replace('_', ' ')} walk: its weight goes to {BELOW[role]}" for role in left_out]
