"""Analytic two-bone IK and the rotation algebra it needs, for all frames at once."""

import numpy as np


def unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def rotation_between(a, b):
    """(N, 3, 3) shortest-arc rotations taking directions a to b (N, 3); a half turn picks any axis."""
    a, b = unit(a), unit(b)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)
    k = np.zeros(a.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    opposite = c < -1 + 1e-9
    scale = np.where(opposite, 0.0, 1.0 / np.maximum(1 + c, 1e-9))[..., None, None]
    r = np.eye(3) + k + k @ k * scale
    if opposite.any():  # a half turn about any axis perpendicular to a
        axis = unit(np.cross(a[opposite], np.where(np.abs(a[opposite, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])))
        r[opposite] = 2 * axis[:, :, None] * axis[:, None, :] - np.eye(3)
    return r


def rotation_about_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    r = np.zeros(np.shape(angle) + (3, 3))
    r[..., 0, 0], r[..., 0, 1], r[..., 1, 0], r[..., 1, 1], r[..., 2, 2] = c, -s, s, c, 1
    return r


def two_bone(hip, knee, ankle, target, reach=0.999):
    """Knee positions that bring the ankle to `target` (or as near as the leg allows), all (N, 3).

    The thigh and shin keep their lengths in the given pose (hip-knee, knee-ankle), the knee stays
    in the plane the pose bends it in, and the leg never straightens past `reach` of its length.
    Returns (knee, ankle reached, hyperextended) where the last flags the frames the target was
    out of reach.
    """
    l1 = np.linalg.norm(knee - hip, axis=-1)
    l2 = np.linalg.norm(ankle - knee, axis=-1)
    to = target - hip
    d = np.linalg.norm(to, axis=-1)
    direction = unit(to)
    longest = (l1 + l2) * reach
    dc = np.clip(d, np.abs(l1 - l2) + 1e-6, longest)
    # The knee bends in the plane the pose bends it in, turned to hold the new hip-ankle line, and
    # to the same side of that line as in the pose (so it never folds backward).
    posed = unit(ankle - hip)
    posed_bend = (knee - hip) - np.sum((knee - hip) * posed, axis=-1, keepdims=True) * posed
    normal = np.cross(posed, posed_bend)
    bend = np.cross(normal, direction)
    bend *= np.where(np.sum(bend * posed_bend, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    fallback = unit(np.cross(direction, [1.0, 0.0, 0.0]))  # a straight posed leg: bend it forward-ish
    bend = np.where(np.linalg.norm(bend, axis=-1, keepdims=True) > 1e-12, unit(bend), fallback)
    a = (l1 ** 2 - l2 ** 2 + dc ** 2) / (2 * dc)
    h = np.sqrt(np.maximum(l1 ** 2 - a ** 2, 0.0))
    new_knee = hip + direction * a[..., None] + bend * h[..., None]
    return new_knee, hip + direction * dc[..., None], d > longest


def rotation_axis_angle(r):
    """Unit axes (F, 3) and angles (F,) of rotation matrices (F, 3, 3)."""
    angle = np.arccos(np.clip((np.trace(r, axis1=1, axis2=2) - 1) / 2, -1, 1))
    axis = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], 1)
    return unit(axis), angle


def axis_angle_matrix(axis, angle):
    """Rotations (..., 3, 3) by `angle` (...) about unit `axis` (..., 3) (Rodrigues)."""
    k = np.zeros(axis.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -axis[..., 2], axis[..., 1], -axis[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = axis[..., 2], -axis[..., 1], axis[..., 0]
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def inverse3(m):
    """Inverses of 3x3 matrices (..., 3, 3), by their adjugates: far quicker than np.linalg.inv on
    a stack of small matrices."""
    c0, c1, c2 = m[..., :, 0], m[..., :, 1], m[..., :, 2]
    rows = np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], axis=-2)
    return rows / np.sum(c0 * rows[..., 0, :], axis=-1)[..., None, None]
