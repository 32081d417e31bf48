"""Laying the flat foot of every stance on the ground at once: the sole along its heel and ball,
then the toe bent at the ball so its tip stands on the ground too."""

import numpy as np

from ..rotations import axis_angle_matrix, rotation_axis_angle, rotation_between, unit
from . import toes

ALIGN_LIMIT = np.radians(45.0)  # planted feet pitch and roll to the surface by at most this much


def sole_align(heel, toe, ground_heel, ground_toe, normal_assumed, normal_ground):
    """(N, 3, 3) rotations that lay a flat foot on the ground: its heel-toe line onto the line between
    the ground under its heel and under its toe, then rolled about that line from the ground the walk
    was made for onto the terrain's, at most ALIGN_LIMIT in all. All arguments (N, 3)."""
    line = unit(ground_toe - ground_heel)
    q1 = rotation_between(toe - heel, line)

    def across(v):
        return unit(v - np.sum(v * line, axis=1, keepdims=True) * line)

    n1, n2 = across(np.einsum("nij,nj->ni", q1, normal_assumed)), across(normal_ground)
    roll = np.arctan2(np.sum(np.cross(n1, n2) * line, axis=1), np.sum(n1 * n2, axis=1))
    q = axis_angle_matrix(line, roll) @ q1
    axis, angle = rotation_axis_angle(q)
    return axis_angle_matrix(axis, np.minimum(angle, ALIGN_LIMIT))


def lay(ground, points, balls, pivots, normal_assumed, align):
    """Flat feet laid on the ground, K at once: (turns (K, 3, 3) about `pivots` (K, 3), none without
    `align`; the toes' bends as world axes (K, 3) and angles (K,); the heel's and the toe's gaps over
    the ground once placed (K, 2)).

    points: (K, 2, 3) heel and toe as animated; balls: (K, 3) the toe bones' heads, or None where the
    rig has no toe bone; normal_assumed: (K, 3) the ground the blended walk was made for. The sole is
    laid along the heel and the point of the sole under the ball (the toe point without a toe bone),
    onto the ground under them and once more under where that first turn puts them, since on rough
    ground the two differ; the toe then bends so its tip is as high over its ground as the heel over
    its own, again twice. A foot with no ground under a point keeps what it had, and NaN gaps there.
    """
    k = len(points)
    heel, tip = points[:, 0], points[:, 1]
    along = unit(tip - heel)
    end = tip if balls is None else heel + np.sum((balls - heel) * along, axis=1, keepdims=True) * along
    sole = np.stack([heel, end], axis=1)

    def placed(q, p):
        return np.einsum("kij,kmj->kmi", q, p - pivots[:, None]) + pivots[:, None]

    def under(p):  # the ground (K, m, 3) and its normals under points (K, m, 3), and where all have any
        g, nrm, hit = ground.cast(p[..., :2].reshape(-1, 2))
        return g.reshape(p.shape), nrm.reshape(p.shape), hit.reshape(p.shape[:2]).all(axis=1)

    q = np.broadcast_to(np.eye(3), (k, 3, 3)).copy()
    if align:
        for _ in range(2):
            g, nrm, ok = under(placed(q, sole))
            q[ok] = sole_align(
                sole[ok, 0], sole[ok, 1], g[ok, 0], g[ok, 1], normal_assumed[ok], unit(nrm[ok].mean(axis=1))
            )
    heel, tip = placed(q, points).transpose(1, 0, 2)
    axis, angle = np.zeros((k, 3)), np.zeros(k)
    if balls is not None and align:
        ball, unbent = placed(q, balls[:, None])[:, 0], tip
        for _ in range(2):  # again under where the first bend puts the tip
            g, _, ok = under(np.stack([heel, tip], axis=1))
            axis[ok], angle[ok] = toes.bend_to(ball[ok], unbent[ok], g[ok, 1, 2] + heel[ok, 2] - g[ok, 0, 2])
            tip = ball + np.einsum("kij,kj->ki", axis_angle_matrix(axis, angle), unbent - ball)
    placed_pts = np.stack([heel, tip], axis=1)
    g, _, _ = under(placed_pts)
    return q, axis, angle, placed_pts[..., 2] - g[..., 2]


def align(normal_assumed, normal_ground, weight):
    """(F, 3, 3) world rotations taking the ground the blended walk is made for onto the terrain
    under the foot, at most ALIGN_LIMIT, scaled by `weight` (F,)."""
    axis, angle = rotation_axis_angle(rotation_between(normal_assumed, normal_ground))
    return axis_angle_matrix(axis, np.minimum(angle, ALIGN_LIMIT) * weight)


def lift_corner(heel, tip, corner, ground_corner):
    """(N, 3, 3) turns about each foot's heel-tip line (through the heel) that raise its heel's other
    corner onto the ground under it (N,) where it is under it (a cross slope), by at most ALIGN_LIMIT;
    none elsewhere. heel, tip, corner: (N, 3) world points."""
    axis = unit(tip - heel)
    r = corner - heel
    r -= np.sum(r * axis, axis=1, keepdims=True) * axis  # the corner's arm about the line
    p, q = r[:, 2], np.cross(axis, r)[:, 2]  # turned by a, its height is p cos a + q sin a
    sink = np.maximum(ground_corner - corner[:, 2], 0.0)
    phi = np.arctan2(q, p)
    spread = np.arccos(np.clip((p + sink) / np.maximum(np.hypot(p, q), 1e-12), -1.0, 1.0))
    turns = np.angle(np.exp(1j * (phi[:, None] + np.array([-1.0, 1.0]) * spread[:, None])))  # the two a, wrapped
    angle = turns[np.arange(len(turns)), np.argmin(np.abs(turns), axis=1)]
    return axis_angle_matrix(axis, np.where(sink > 0, np.clip(angle, -ALIGN_LIMIT, ALIGN_LIMIT), 0.0))
