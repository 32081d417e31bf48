"""Rotation conversions on stacked arrays, in Blender's conventions.

Quaternions are (w, x, y, z); axis-angle is (angle, x, y, z); an Euler order "XYZ" applies X first,
so its matrix is Rz @ Ry @ Rx.
"""

import numpy as np

_AXIS = {"X": 0, "Y": 1, "Z": 2}


def quat_to_matrix(q):
    q = np.asarray(q)  # in its own precision (a float32 rig's current pose is worked out in float32)
    q = np.moveaxis(q, -1, 0).astype(np.result_type(q, 1.0), order="C")  # w, x, y, z each contiguous: 2x faster
    q /= np.sqrt((q * q).sum(axis=0))  # as a column of a pose array, or a row of quaternions, they are not
    w, x, y, z = q
    m = np.empty(q.shape[1:] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def axis_rotation(angle, axis):
    """Rotation matrices about one coordinate axis (0, 1, 2) by `angle` (any shape)."""
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros(np.shape(angle) + (3, 3))
    i, j = (axis + 1) % 3, (axis + 2) % 3
    m[..., axis, axis] = 1
    m[..., i, i] = c
    m[..., j, j] = c
    m[..., j, i] = s
    m[..., i, j] = -s
    return m


def euler_to_matrix(e, order="XYZ"):
    m = np.broadcast_to(np.eye(3), e.shape[:-1] + (3, 3))
    for axis_name in order:
        axis = _AXIS[axis_name]
        m = axis_rotation(e[..., axis], axis) @ m
    return m


def matrix_to_euler(m, order="XYZ"):
    """Euler angles of rotation matrices; permutes the order onto XYZ and flips odd parities."""
    i, j, k = (_AXIS[a] for a in order)
    perm = np.zeros((3, 3))
    perm[0, i] = perm[1, j] = perm[2, k] = 1
    parity = np.linalg.det(perm)
    mp = perm @ m @ perm.T
    sy = np.clip(-mp[..., 2, 0], -1.0, 1.0)
    b = np.arcsin(sy)
    locked = np.abs(sy) > 1 - 1e-9
    a = np.where(locked, np.arctan2(-mp[..., 1, 2], mp[..., 1, 1]), np.arctan2(mp[..., 2, 1], mp[..., 2, 2]))
    c = np.where(locked, 0.0, np.arctan2(mp[..., 1, 0], mp[..., 0, 0]))
    out = np.empty(m.shape[:-2] + (3,))
    out[..., i], out[..., j], out[..., k] = parity * a, parity * b, parity * c
    return out


def mode_matrix(values, mode):
    """(F, 3, 3) rotation matrices of (F, n) rotation values in a Blender rotation_mode: a quaternion,
    an axis-angle or an Euler order."""
    if mode == "QUATERNION":
        return quat_to_matrix(values)
    if mode == "AXIS_ANGLE":
        return quat_to_matrix(axis_angle_to_quat(values))
    return euler_to_matrix(values, mode)


def quat_multiply(a, b):
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def matrix_to_quat(m):
    """Unit quaternions (w >= 0) of rotation matrices, by Shepperd's method.

    The largest of |w|, |x|, |y|, |z| comes from the diagonal and the rest from the off-diagonal
    sums and differences, which stays exact for half turns, where w is 0.
    """
    d0, d1, d2 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    s21, s02, s10 = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    a01, a02, a12 = m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1]
    candidates = np.stack(
        [
            np.stack([1 + d0 + d1 + d2, s21, s02, s10], -1),
            np.stack([s21, 1 + d0 - d1 - d2, a01, a02], -1),
            np.stack([s02, a01, 1 - d0 + d1 - d2, a12], -1),
            np.stack([s10, a02, a12, 1 - d0 - d1 + d2], -1),
        ],
        -2,
    )  # row k is 4 * q * q[k]
    k = np.argmax(np.stack([d0 + d1 + d2, d0, d1, d2], -1), axis=-1)
    q = np.take_along_axis(candidates, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def axis_angle_to_quat(aa):
    angle = aa[..., 0]
    axis = aa[..., 1:]
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    axis = np.where(norm > 1e-12, axis / np.where(norm > 1e-12, norm, 1), [0.0, 1.0, 0.0])
    return np.concatenate([np.cos(angle / 2)[..., None], np.sin(angle / 2)[..., None] * axis], axis=-1)


def quat_to_axis_angle(q):
    """Axis-angle of quaternions; a zero rotation gets Blender's default axis (0, 1, 0)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    s = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2 * np.arctan2(s, q[..., 0])
    axis = np.where((s > 1e-12)[..., None], q[..., 1:] / np.where(s > 1e-12, s, 1)[..., None], [0.0, 1.0, 0.0])
    return np.concatenate([angle[..., None], axis], axis=-1)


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


def unit_columns(m):
    """Rotation matrices (F, 3, 3) from rotation-scale ones, by normalising their columns."""
    return m / np.linalg.norm(m, axis=-2, keepdims=True)


def continuous(q):
    """Quaternions (F, 4) with each one's sign flipped where needed to stay next to the one before (the
    same rotations, no half-turn jump for Blender's LINEAR keys to play through)."""
    flips = np.cumsum(np.sum(q[1:] * q[:-1], axis=1) < 0) % 2 == 1
    out = q.copy()
    out[1:][flips] *= -1
    return out
