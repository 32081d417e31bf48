"""Beyond the paper: planted feet locked in the world, aligned to the surface, reached by leg IK,
and a damped body height that follows the lowest planted foot. All frames at once.

Space conventions: `world` points are in the scene; `body` is the per-frame object transform
(route position, heading, body height) times the rig's upright tilt and scale; the armature-space
matrices are what forward kinematics gives. Feet are indexed 0 (left) and 1 (right); contact points
2j (heel) and 2j + 1 (toe) belong to foot j.
"""

from dataclasses import dataclass

import numpy as np

from . import toes
from .ik import axis_angle_matrix, rotation_axis_angle, rotation_between, two_bone, unit
from .sole import ALIGN_LIMIT

REACH = 0.999                   # never straighten a leg past this fraction of its length
LOWEST = 0.3                    # the body crouches by at most this fraction of the leg to reach a foot
SLIDE = 0.001                   # metres a leg may fall short of a locked foot before the lock gives way


@dataclass
class Leg:
    thigh: int
    shin: int
    foot: int
    toe: int | None = None  # the foot's child that carries the toe point, if it has one


def unit_columns(m):
    """Rotation matrices (F, 3, 3) from rotation-scale ones, by normalising their columns."""
    return m / np.linalg.norm(m, axis=-2, keepdims=True)


def intervals(mask):
    """[(start, end)] inclusive index ranges where a boolean array holds."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(edges[::2], edges[1::2] - 1))


def ramps(mask, length):
    """(F,) weight 1 on planted frames, easing to 0 over `length` frames before and after each stance
    (smoothstep), so foot corrections blend in before contact and out into swing without a pop."""
    w = mask.astype(float)
    if length < 1:
        return w
    for s, e in intervals(mask):
        for frames, edge in ((np.arange(max(s - length, 0), s), s), (np.arange(e + 1, min(e + 1 + length, len(w))), e)):
            t = 1 - np.abs(frames - edge) / (length + 1)
            w[frames] = np.maximum(w[frames], t * t * (3 - 2 * t))
    return w


def _runs(mask, s, e):
    """The longest run of True in mask[s:e + 1], as absolute (start, end), or None."""
    runs = [(a + s, b + s) for a, b in intervals(mask[s:e + 1])]
    return max(runs, key=lambda r: r[1] - r[0]) if runs else None


def _spans(starts, ends):
    """(frames, owner) of the inclusive ranges starts[i]..ends[i] laid end to end (empty where
    ends[i] < starts[i]): every frame of every range, and which range it is of."""
    lengths = np.maximum(ends - starts + 1, 0)
    owner = np.repeat(np.arange(len(starts)), lengths)
    offset = np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    return np.repeat(starts, lengths) + offset, owner


def _smoothstep(x):
    return x * x * (3 - 2 * x)


def _place(d, t, points, ankle, frames, end):
    """World positions (N, 3) of points[frames, end] under the corrections of those frames."""
    return np.einsum("fij,fj->fi", d[frames], points[frames, end] - ankle[frames]) + ankle[frames] + t[frames]


def lock(points, ankle, rot, body, ground_z, planted, flat, release, settle, balls=None):
    """Corrections that hold one foot still in the world while it is planted: per frame a rotation
    D (F, 3, 3) about the animated ankle and a translation T (F, 3), so a foot point p goes to
    D (p - ankle) + ankle + T, and the foot's rotation to D rot; and the toe bone's bend (F, 3, 3) in
    the foot's own frame (None without `balls` (F, 3), the toe bone's head).

    points: (F, 2, 3) world heel and toe as animated; ankle: (F, 3); rot: (F, 3, 3) the foot's
    world rotation; body: (F, 3, 3) the body's; ground_z: (F, 2) the terrain under heel and toe.
    While the foot is flat (the longest flat run of each stance) it is held rigid, heel and toe, at
    the place and yaw it has on the run's first frame, turned onto the ground about its lowest end by
    `settle(frames (K,), pivots (K, 3))`, which gives sole.lay's turns, toe bends and gaps for them;
    the toe bent so through the stance, easing from the walk's at touch-down and back by toe-off.
    Before and after that it rolls as the walk rolls it relative to the body (not as the body turns
    along a curve), about the end that is lower (the heel as it lands, the toe as it leaves, but
    later where the flat foot could not reach the ground with both), that end held where it was. The
    correction eases in before touch-down and out into the swing over at most `release` frames (half
    the swing when it is shorter), so nothing pops. All stances are worked out at once.
    """
    n = len(ankle)
    d = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    t = np.zeros((n, 3))
    bend = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    points = points.copy()
    stances = intervals(planted)
    if not stances:
        return d, t, (bend if balls is not None else None)
    s, e = (np.array(x) for x in zip(*stances))
    fs, fe = (np.array(x) for x in zip(*[_runs(flat, a, b) or (a, a) for a, b in stances]))  # cut: first frame
    last = np.arange(len(s)) == len(s) - 1
    into = np.minimum(release, np.where(np.arange(len(s)) > 0, (s - np.r_[0, e[:-1] + 1]) // 2, s))
    out = np.minimum(release, np.where(last, n - e - 1, (np.r_[s[1:], n] - e - 1) // 2))

    # Every flat foot laid on the ground at once, about its lowest end.
    anchors = points[fs, np.argmin(points[fs, :, 2] - ground_z[fs], axis=1)]
    turns, axes, angles, gaps = settle(fs, anchors)
    toe_up = np.nan_to_num(gaps[:, 1] - gaps[:, 0])  # how much higher the flat toe is off the ground than the heel
    placed = turns @ rot[fs]  # the flat foot's world rotation
    if balls is not None:
        # The bend, in the foot's frame: eased in from where the landing's correction starts to the
        # flat foot, kept while it rolls off its toe (the toe stays on the ground as the foot turns
        # about the same axis), eased out into the swing as the correction is.
        f, k = _spans(s - into, e + out)
        x = np.ones(len(f))
        x = np.where(f < fs[k], (f - s[k] + into[k] + 1) / (fs[k] - s[k] + into[k] + 1), x)
        x = np.where(f > e[k], (e[k] + out[k] + 1 - f) / (out[k] + 1), x)
        bend[f] = axis_angle_matrix(np.einsum("kji,kj->ki", placed, axes)[k], angles[k] * _smoothstep(x))
        points[f, 1] = toes.bent(points[f, 1], balls[f], rot[f], bend[f])
    f, k = _spans(fs, fe)
    d[f] = placed[k] @ np.transpose(rot[f], (0, 2, 1))
    t[f] = (np.einsum("kij,kj->ki", turns, ankle[fs] - anchors) + anchors)[k] - ankle[f]

    # Off the flat run the foot pitches and rolls as the walk rolls it relative to the body, but keeps
    # its yaw (the swing of a swing-twist split about the body's vertical), about whichever end is on
    # the ground, that end held still: before the run frames fs-1 down to s, after it fe+1 up to e.
    fb, kb = _spans(s, fs - 1)
    fa, ka = _spans(fe + 1, e)
    f, k = np.r_[fb, fa], np.r_[kb, ka]
    edge, step = np.r_[fs[kb], fe[ka]], np.r_[np.ones(len(fb), int), -np.ones(len(fa), int)]  # step: toward the edge
    in_body = np.transpose(body[f], (0, 2, 1)) @ rot[f]
    edge_in_body = np.transpose(body[edge], (0, 2, 1)) @ rot[edge]
    rel = np.transpose(edge_in_body, (0, 2, 1)) @ in_body  # the foot's own turn since the edge, in its own frame
    vertical = edge_in_body[:, 2, :]  # the body's vertical in the foot's frame at the edge
    swing = rotation_between(vertical, np.einsum("fij,fj->fi", rel, vertical))
    d[f] = d[edge] @ rot[edge] @ swing @ np.transpose(rot[f], (0, 2, 1))
    # The end nearer the ground: the toe once the foot, turned, has its toe lower against its heel
    # than when flat by more than the flat toe was up (the ground as under the flat foot).
    def rise(frames):
        return np.einsum("fij,fj->fi", d[frames], points[frames, 1] - points[frames, 0])[:, 2]

    lower = (toe_up[k] + rise(f) - rise(fs)[k] < 0).astype(int)  # 1: the toe, 0: the heel
    # Each run in order from its edge; where the lower end changes, it is held from where it was on the
    # frame before. The holds are worked out segment by segment: all runs' first segments, then second ...
    order = np.lexsort((np.abs(f - edge), 2 * k + (step < 0)))
    f, edge, step, lower, run = f[order], edge[order], step[order], lower[order], (2 * k + (step < 0))[order]
    starts = np.r_[True, (run[1:] != run[:-1]) | (lower[1:] != lower[:-1])]
    first = np.r_[True, run[1:] != run[:-1]]
    segment = np.cumsum(starts) - np.maximum.accumulate(np.where(first, np.cumsum(starts), 0))
    begin = np.maximum.accumulate(np.where(starts, np.arange(len(f)), 0))
    source = np.where(segment == 0, edge, f[begin] + step[begin])  # the frame each hold is taken from
    for r in range(int(segment.max()) + 1 if len(f) else 0):
        m = segment == r
        held = _place(d, t, points, ankle, source[m], lower[m])
        t[f[m]] = held - ankle[f[m]] - np.einsum("fij,fj->fi", d[f[m]], points[f[m], lower[m]] - ankle[f[m]])

    # The correction eases in before touch-down and out into the swing.
    for frames, stance, edges, length in (_spans(s - into, s - 1) + (s, into), _spans(e + 1, e + out) + (e, out)):
        x = _smoothstep(1 - np.abs(frames - edges[stance]) / (length[stance] + 1))
        axis, angle = rotation_axis_angle(d[edges])
        d[frames] = axis_angle_matrix(axis[stance], angle[stance] * x)
        t[frames] = t[edges][stance] * x[:, None]
    return d, t, (bend if balls is not None else None)


def smooth(values, sigma):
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
    z = smooth(need, sigma)
    if reach_excess is not None:
        # A running max as wide as the smoothing kernel, so the smoothed lowering meets every frame's need.
        z -= smooth(running_max(reach_excess, int(np.ceil(3 * sigma))), sigma)
    return z


def reach_excess(hip, targets, lengths, planted):
    """(F,) how far the body must come down for every planted foot's ankle target to be in reach.

    hip, targets: (F, 2, 3) world positions with the body at its current height; lengths (F, 2).
    """
    dxy = np.linalg.norm(targets[..., :2] - hip[..., :2], axis=-1)
    longest = lengths * REACH
    dz_max = np.sqrt(np.maximum(longest ** 2 - dxy ** 2, 0.0))
    excess = (hip[..., 2] - targets[..., 2]) - dz_max
    return np.where(planted, np.maximum(excess, 0.0), 0.0).max(axis=1)


def within_reach(hip, targets, lengths, planted):
    """Ankle targets (F, 2, 3) with each planted one a leg falls more than SLIDE short of slid toward
    its hip until it can reach it, and the (F, 2) mask of those slid: a lock the leg cannot hold gives
    way as a slide (a shorter miss is left to the IK, which stretches the leg toward it)."""
    longest = lengths * REACH
    rise = hip[..., 2] - targets[..., 2]
    flat = targets[..., :2] - hip[..., :2]
    dxy = np.linalg.norm(flat, axis=-1)
    allowed = np.sqrt(np.maximum(longest ** 2 - rise ** 2, 0.0))
    slide = planted & (np.hypot(dxy, rise) > longest + SLIDE)
    out = targets.copy()
    out[slide, :2] = hip[slide, :2] + flat[slide] * (allowed[slide] / np.maximum(dxy[slide], 1e-9))[:, None]
    return out, slide


def solve_leg(mats, leg, ankle_target, foot_rot):
    """New armature-space matrices of thigh, shin and foot that put the ankle at `ankle_target` with
    the foot turned to `foot_rot` (both armature space, (F, 3) and (F, 3, 3)).

    The knee stays in the plane the blended pose bends it in. Returns the matrices and the frames
    where the target was beyond the leg's reach.
    """
    thigh, shin, foot = mats[leg.thigh], mats[leg.shin], mats[leg.foot]
    hip, knee, ankle = thigh[:, :3, 3], shin[:, :3, 3], foot[:, :3, 3]
    new_knee, reached, beyond = two_bone(hip, knee, ankle, ankle_target, REACH)
    r1 = rotation_between(knee - hip, new_knee - hip)
    r2 = rotation_between(np.einsum("fij,fj->fi", r1, ankle - knee), reached - new_knee)
    t, s, f = thigh.copy(), shin.copy(), foot.copy()
    t[:, :3, :3] = r1 @ thigh[:, :3, :3]
    s[:, :3, :3] = r2 @ r1 @ shin[:, :3, :3]
    s[:, :3, 3] = new_knee
    f[:, :3, :3] = foot_rot
    f[:, :3, 3] = reached
    return {leg.thigh: t, leg.shin: s, leg.foot: f}, beyond


def hyperextended(mats, leg, bend):
    """(F,) frames where the knee bends against the way the blended pose bends it (or is straight)."""
    hip, knee, ankle = (mats[b][:, :3, 3] for b in (leg.thigh, leg.shin, leg.foot))
    axis = unit(ankle - hip)
    out = (knee - hip) - np.sum((knee - hip) * axis, axis=1, keepdims=True) * axis
    return np.sum(out * bend, axis=1) <= 1e-6


def knee_bend(mats, leg):
    """(F, 3) unit direction the knee bends toward, off the hip-ankle line, in armature space."""
    hip, knee, ankle = (mats[b][:, :3, 3] for b in (leg.thigh, leg.shin, leg.foot))
    axis = unit(ankle - hip)
    return unit((knee - hip) - np.sum((knee - hip) * axis, axis=1, keepdims=True) * axis)


def align(normal_assumed, normal_ground, weight):
    """(F, 3, 3) world rotations taking the ground the blended walk is made for onto the terrain
    under the foot, at most ALIGN_LIMIT, scaled by `weight` (F,)."""
    axis, angle = rotation_axis_angle(rotation_between(normal_assumed, normal_ground))
    return axis_angle_matrix(axis, np.minimum(angle, ALIGN_LIMIT) * weight)
