"""The legs: which bones they are, analytic two-bone IK, and how far a leg can reach."""

from dataclasses import dataclass

import numpy as np

from ..rotations import rotation_between, unit

REACH = 0.999  # never straighten a leg past this fraction of its length
SLIDE = 0.001  # metres a leg may fall short of a locked foot before the lock gives way


@dataclass
class Leg:
    thigh: int
    shin: int
    foot: int
    toe: int | None = None  # the foot's child that carries the toe point, if it has one


def feet_and_toes(rig, contacts):
    """Per foot, (foot, toe): the foot is the deepest bone over both its heel and toe points (-1 if
    none), the toe the foot's child on the way to the toe point (a toe bone), or None where the toe
    point is on the foot bone itself."""
    out = []
    for heel, toe in (("left_heel", "left_toe"), ("right_heel", "right_toe")):
        a, b = rig.chain([contacts[heel][0]]), rig.chain([contacts[toe][0]])
        shared = [x for x in a if x in set(b)]
        foot = shared[-1] if shared else -1
        below = b[b.index(foot) + 1 :] if foot in b else []  # the toe point's ancestors under the foot
        out.append((foot, below[0] if below else None))
    return out


def find_legs(rig, contacts):
    """Per foot, its (thigh, shin, foot, toe) bones (feet_and_toes gives foot and toe), the shin the
    foot's parent and the thigh the shin's, the two legs sharing none of them. None where the rig has
    no such chain."""
    legs = []
    for foot, toe in feet_and_toes(rig, contacts):
        shin = int(rig.parents[foot]) if foot >= 0 else -1
        thigh = int(rig.parents[shin]) if shin >= 0 else -1
        legs.append(Leg(thigh, shin, foot, toe) if thigh >= 0 else None)
    if all(legs) and {legs[0].thigh, legs[0].shin} & {legs[1].thigh, legs[1].shin}:
        return [None, None]  # the "legs" meet below the pelvis: these are not two two-bone legs
    return legs


def two_bone(hip, knee, ankle, target, reach=REACH, lengths=None):
    """Knee positions that bring the ankle to `target` (or as near as the leg allows), all (N, 3).

    The thigh and shin keep their lengths in the given pose (hip-knee, knee-ankle), or `lengths`
    (l1, l2), the knee stays in the plane the pose bends it in, and the leg never straightens past
    `reach` of its length. Returns (knee, ankle reached, hyperextended) where the last flags the
    frames the target was out of reach.
    """
    l1, l2 = lengths or (np.linalg.norm(knee - hip, axis=-1), np.linalg.norm(ankle - knee, axis=-1))
    direction = unit(target - hip)
    # The knee bends in the plane the pose bends it in, turned to hold the new hip-ankle line, and
    # to the same side of that line as in the pose (so it never folds backward).
    posed = unit(ankle - hip)
    posed_bend = (knee - hip) - np.sum((knee - hip) * posed, axis=-1, keepdims=True) * posed
    normal = np.cross(posed, posed_bend)
    bend = np.cross(normal, direction)
    bend *= np.where(np.sum(bend * posed_bend, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    fallback = unit(np.cross(direction, [1.0, 0.0, 0.0]))  # a straight posed leg: bend it forward-ish
    bend = np.where(np.linalg.norm(bend, axis=-1, keepdims=True) > 1e-12, unit(bend), fallback)
    new_knee, reached, d = place_knee(hip, target, l1, l2, bend, reach)
    return new_knee, reached, d > (l1 + l2) * reach


def place_knee(hip, target, l1, l2, bend, reach):
    """The knee (N, 3) of a thigh of length l1 and a shin of length l2 from `hip` toward `target`,
    bending toward the unit `bend` (square to the hip-target line); where the ankle then is (N, 3): on
    the hip-target line, the leg never straighter than `reach` of l1 + l2 nor folded tighter than its
    lengths allow; and the hip-target distance (N,).
    """
    to = target - hip
    d = np.linalg.norm(to, axis=-1)
    direction = unit(to)
    dc = np.clip(d, np.abs(l1 - l2) + 1e-6, (l1 + l2) * reach)
    a = (l1**2 - l2**2 + dc**2) / (2 * dc)
    h = np.sqrt(np.maximum(l1**2 - a**2, 0.0))
    return hip + direction * a[..., None] + bend * h[..., None], hip + direction * dc[..., None], d


def reach_excess(hip, targets, lengths, most):
    """(F,) how far the body must come down for every foot's ankle target to be in reach, each foot
    asking at most `most` (F, 2) of it (inf for a planted foot, 0 for one that asks nothing).

    hip, targets: (F, 2, 3) world positions with the body at its current height; lengths (F, 2).
    """
    dxy = np.linalg.norm(targets[..., :2] - hip[..., :2], axis=-1)
    longest = lengths * REACH
    dz_max = np.sqrt(np.maximum(longest**2 - dxy**2, 0.0))
    excess = (hip[..., 2] - targets[..., 2]) - dz_max
    return np.clip(excess, 0.0, most).max(axis=1)


def within_reach(hip, targets, lengths, planted):
    """Ankle targets (F, 2, 3) with each planted one a leg falls more than SLIDE short of slid toward
    its hip until it can reach it, and the (F, 2) mask of those slid: a lock the leg cannot hold gives
    way as a slide (a shorter miss is left to the IK, which stretches the leg toward it)."""
    longest = lengths * REACH
    rise = hip[..., 2] - targets[..., 2]
    flat = targets[..., :2] - hip[..., :2]
    dxy = np.linalg.norm(flat, axis=-1)
    allowed = np.sqrt(np.maximum(longest**2 - rise**2, 0.0))
    slide = planted & (np.hypot(dxy, rise) > longest + SLIDE)
    out = targets.copy()
    out[slide, :2] = hip[slide, :2] + flat[slide] * (allowed[slide] / np.maximum(dxy[slide], 1e-9))[:, None]
    return out, slide


def solve_leg(mats, leg, ankle_target, foot_rot, lengths=None):
    """New armature-space matrices of thigh, shin and foot that put the ankle at `ankle_target` with
    the foot turned to `foot_rot` (both armature space, (F, 3) and (F, 3, 3)), the thigh and shin as
    long as the pose has them or `lengths` (two_bone).

    The knee stays in the plane the blended pose bends it in. Returns the matrices and the frames
    where the target was beyond the leg's reach.
    """
    thigh, shin, foot = mats[leg.thigh], mats[leg.shin], mats[leg.foot]
    hip, knee, ankle = thigh[:, :3, 3], shin[:, :3, 3], foot[:, :3, 3]
    new_knee, reached, beyond = two_bone(hip, knee, ankle, ankle_target, REACH, lengths)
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
