"""Full mode's feet: lock, align and reach the planted feet, and set the body height, for all frames.

The steps, each switchable (Settings.uses): stance locking (the planted foot keeps its landing
position and yaw), foot alignment (planted feet pitched and rolled from the ground the blended walk
was made for onto the terrain under them), leg IK (two-bone, the knee in the blended pose's plane)
that brings every planted foot to the ground and keeps swing feet above it, and a body height that
follows the lowest planted foot, damped, and lowered where a leg would otherwise be too short; with
the IK, a swinging foot's sole is also kept a clearance over the terrain under it (feet.swing).
"""

from dataclasses import dataclass

import numpy as np

from ..fk import bone_point
from ..rotations import axis_angle_matrix, inverse3, unit, unit_columns
from ..terrain import heights
from . import body, lock, sole, swing, toes
from .channels import local_rotation, write_rotation
from .legs import hyperextended, knee_bend, reach_excess, solve_leg, within_reach

IK_CHUNK = 16384  # frames whose legs are solved at a time: a long bake's temporaries stay small
UP = np.array([0, 0, 1.0])


@dataclass
class Posed:
    """The blended pose (F, width), changed in place, with its rig, channel layout, legs (feet.legs.Leg
    per foot) and the armature-space matrices FK gave for the bones over the heel and toe points."""

    rig: object
    layout: object
    pose: np.ndarray
    mats: dict
    legs: list
    corners: list  # per foot soles.heel_corners' (bone, end), or None


@dataclass
class Body:
    """The armature object per frame before its height is set: rotation and scale (F, 3, 3) and route
    position (F, 2)."""

    rot: np.ndarray
    position: np.ndarray

    def to_world(self, p):
        """World points (F, 3) of armature-space points (F, 3), with the body at height 0."""
        return np.einsum("fij,fj->fi", self.rot, p) + np.column_stack([self.position, np.zeros(len(p))])

    def origin(self, z):
        return np.column_stack([self.position, z])


@dataclass
class Stance:
    """Which feet the blended walks plant (F, 2): `planted`, `flat` while both heel and toe are down,
    `clearance` how high the blended walk holds each foot's lowest point over its own ground; and
    `normal_assumed` (F, 3), the world normal of the ground the blended walk was made for."""

    planted: np.ndarray
    flat: np.ndarray
    clearance: np.ndarray
    normal_assumed: np.ndarray


@dataclass
class Foot:
    """One foot corrected in the world: its heel and toe (F, 2, 3) and ankle (F, 3) moved, the turn
    (F, 3, 3) about the ankle, the toe bone's bend (or None), the stance's ease-in/out weight (F,), the
    body offset (F,) that puts its lowest point on the ground, and the height (F,) taken off its swing
    as it comes down to a strike (lock.landing)."""

    points: np.ndarray
    ankle: np.ndarray
    turn: np.ndarray
    bend: np.ndarray | None
    weight: np.ndarray
    lowest: np.ndarray
    landing: np.ndarray


def plant(posed, placement, stance, points0, ground_z, ground, uses, fps, clearance):
    """(pose, body height (F,), hyperextended (F, 2)) of full mode; `posed.pose` is changed in place
    (a long bake's pose is the largest array it has).

    placement: the Body, the object's transform; points0: (F, 4, 3) world heel/toe points with the body
    at height 0, ground_z (F, 4) the terrain's height under them; uses: Settings.uses; clearance: the
    swing clearance in metres (0: none beyond the walk's own).
    """
    release, sigma = max(2, int(round(0.2 * fps))), max(1.0, 0.1 * fps)
    ik = uses("foot_ik") and all(posed.legs)
    feet = [
        _correct_foot(
            j,
            posed,
            placement,
            stance,
            points0[:, 2 * j : 2 * j + 2],
            ground_z[:, 2 * j : 2 * j + 2],
            ground,
            uses,
            release,
            ik,
        )
        for j in range(2)
    ]
    need = np.stack([np.where(stance.planted[:, j], f.lowest, np.nan) for j, f in enumerate(feet)], axis=1)
    z = body.body_height(need, None, sigma)
    n = len(posed.pose)
    if not ik:
        if uses("foot_align"):
            _turn_feet(posed, placement, feet)
        return posed.pose, z, np.zeros((n, 2), dtype=bool)
    rise = _swing_rise(stance, feet, ground, clearance)
    z, goal = _ankle_goals(posed, placement, stance, feet, need, z, sigma, ground, rise)
    hyper, origin = np.zeros((n, 2), dtype=bool), placement.origin(z)
    for a in range(0, n, IK_CHUNK):  # each frame's legs follow from its own goals: a chunk at a time
        f = slice(a, a + IK_CHUNK)
        hyper[f] = _solve_legs(
            posed,
            f,
            goal[f],
            [foot.turn[f] for foot in feet],
            [None if foot.bend is None else foot.bend[f] for foot in feet],
            placement.rot[f],
            origin[f],
        )
    return posed.pose, z, hyper


def _correct_foot(j, posed, placement, stance, pts, under, ground, uses, release, ik):
    """Foot j locked through its stances (with the IK), or else aligned frame by placement, or left as is."""
    n, leg, mats = len(pts), posed.legs[j], posed.mats
    ankle = placement.to_world(mats[leg.foot][:, :3, 3]) if leg else pts.mean(axis=1)
    w = lock.ramps(stance.planted[:, j], release)
    bend = None  # the toe bone's turn in the foot's own frame (F, 3, 3), where the rig has one
    rest = []  # the sole's points beyond heel and toe, as animated: the heel's other corner, the ball
    if uses("foot_lock") and ik:
        d, t, bend, pts, rest = _lock(j, posed, placement, stance, pts, ankle, under, ground, uses, release, w > 0)
    elif uses("foot_align"):  # no lock: turn each frame's foot about its lowest point
        cast, normal, hit = ground.cast(pts[..., :2].reshape(-1, 2))
        gap = pts[..., 2] - np.where(hit, cast[:, 2], pts[..., 2].ravel()).reshape(n, 2)
        pivot = pts[np.arange(n), np.argmin(gap, axis=1)]
        d = sole.align(stance.normal_assumed, unit(normal.reshape(n, 2, 3).mean(axis=1)), w)
        t = np.einsum("fij,fj->fi", d, ankle - pivot) + pivot - ankle
    else:
        d, t = np.broadcast_to(np.eye(3), (n, 3, 3)), np.zeros((n, 3))
    pts = np.einsum("fij,fkj->fki", d, pts - ankle[:, None]) + (ankle + t)[:, None]
    rest = np.einsum("fij,kfj->fki", d, np.reshape(rest, (-1, n, 3)) - ankle) + (ankle + t)[:, None]
    sole_pts = np.concatenate([pts, rest], axis=1)
    cast, _, _ = ground.cast(sole_pts[..., :2].reshape(-1, 2), normals=False)
    below = cast[:, 2].reshape(n, -1) - sole_pts[..., 2]
    below[:, 2:] = np.nan_to_num(below[:, 2:], nan=-np.inf)  # no ground under the rest of the sole: no say
    lowest = below.max(axis=1)  # the offset putting its lowest sole point on the ground
    landing = lock.landing(stance.planted[:, j], stance.clearance[:, j], release)
    return Foot(pts, ankle + t, d, bend, w, lowest, landing)


def _lock(j, posed, placement, stance, pts, ankle, under, ground, uses, release, near):
    """lock.lock's corrections of foot j (turn, shift, toe bend), with its whole sole kept out of the
    ground where it is `near` it (_sole_up); its heel and toe with the toe bent, and the rest of its sole
    as animated (the heel's other corner, the ball: those the rig has, each (F, 3))."""
    leg, mats = posed.legs[j], posed.mats
    rot = unit_columns(placement.rot @ mats[leg.foot][:, :3, :3])
    balls = placement.to_world(mats[leg.toe][:, :3, 3]) if leg.toe is not None else None

    def settle(frames, pivots):
        return sole.lay(
            ground,
            pts[frames],
            None if balls is None else balls[frames],
            pivots,
            stance.normal_assumed[frames],
            uses("foot_align"),
        )

    d, t, bend = lock.lock(
        pts,
        ankle,
        rot,
        unit_columns(placement.rot),
        under,
        stance.planted[:, j],
        stance.flat[:, j],
        release,
        settle,
        balls,
    )
    corner = None if posed.corners[j] is None else placement.to_world(bone_point(posed.rig, mats, *posed.corners[j]))
    d, t, bend = _sole_up(d, t, bend, pts, ankle, rot, balls, corner, ground, near)
    if bend is not None:
        pts = np.stack([pts[:, 0], toes.bent(pts[:, 1], balls, rot, bend)], axis=1)
    return d, t, bend, pts, [p for p in (corner, balls) if p is not None]


def _sole_up(d, t, bend, pts, ankle, rot, balls, corner, ground, near):
    """The lock's corrections (turn d, shift t, toe bend) turned and shifted where the foot is `near`
    the ground (F,) so that no point of its sole is lower over the terrain than its lower contact
    point, which the body height then puts on the ground: the foot rolled about its heel-toe line
    until its heel's other corner (or None) is that high, then its toe turned about its tip until the
    ball (the toe bone's head, or None) is, the foot following (it pivots about the ball, then the
    toe, as the heel rises). Points with the body at height 0."""

    def world(p):
        return np.einsum("fij,fj->fi", d, p - ankle) + ankle + t

    def tip():
        return world(pts[:, 1] if bend is None else toes.bent(pts[:, 1], balls, rot, bend))

    heel, end = world(pts[:, 0]), tip()
    level = np.fmin(heel[:, 2] - heights(ground, heel[:, :2]), end[:, 2] - heights(ground, end[:, :2]))
    level = np.where(near & np.isfinite(level), level, np.nan)  # the lower contact's height over the terrain

    if corner is not None:
        at = world(corner)
        turn = sole.lift_corner(heel, end, at, heights(ground, at[:, :2]) + level)
        t = np.einsum("fij,fj->fi", turn, ankle + t - heel) + heel - ankle
        d = turn @ d
    if bend is not None:
        ball, end = world(balls), tip()
        axis, angle = toes.lift_ball(ball, end, heights(ground, ball[:, :2]) + level)
        toe_turn = axis_angle_matrix(axis, angle)
        t = t + end + np.einsum("fij,fj->fi", toe_turn, ball - end) - ball
        foot = d @ rot  # the foot's world rotation: the toe's turn in its own frame
        bend = np.transpose(foot, (0, 2, 1)) @ toe_turn @ foot @ bend
    return d, t, bend


def _turn_feet(posed, placement, feet):
    """Alignment without the IK: each foot bone turned about its ankle."""
    for leg, foot in zip(posed.legs, feet):
        if leg:
            mats = posed.mats
            m = mats[leg.foot].copy()
            m[:, :3, :3] = inverse3(placement.rot) @ foot.turn @ placement.rot @ mats[leg.foot][:, :3, :3]
            write_rotation(
                posed.rig,
                posed.layout,
                posed.pose,
                leg.foot,
                local_rotation(posed.rig, posed.layout, posed.pose, leg.foot, mats[leg.shin], m),
            )


def _swing_rise(stance, feet, ground, clearance):
    """(F, 2) the offset that puts each swinging foot's sole the swing clearance over the terrain under
    it and on or over the ground it moves onto by the next frame (feet.swing), with the body at height
    0; -inf while planted, and None with no clearance."""
    if not clearance:
        return None
    lowest = np.stack([foot.lowest for foot in feet], axis=1)
    ahead = np.stack([swing.ahead(foot.points, ground) for foot in feet], axis=1)
    rise = np.maximum(lowest + swing.floor(stance.planted, clearance), ahead)
    return np.where(stance.planted, -np.inf, rise)


def _ankle_goals(posed, placement, stance, feet, need, z, sigma, ground, rise):
    """(body height, world ankle goals (F, 2, 3)): the body lowered where a planted foot is out of
    reach, and where a landing foot is, by at most its landing (crouching by at most body.LOWEST of
    the leg), and a lock the leg still cannot hold slid toward the hip and put down again on the
    ground there."""
    mats, legs = posed.mats, posed.legs
    joints = [[placement.to_world(mats[b][:, :3, 3]) for b in (leg.thigh, leg.shin, leg.foot)] for leg in legs]
    hips = np.stack([hip for hip, _, _ in joints], axis=1)
    lengths = np.stack(  # in the world, as the hips and targets are: the object's scale counts
        [np.linalg.norm(knee - hip, axis=1) + np.linalg.norm(ankle - knee, axis=1) for hip, knee, ankle in joints],
        axis=1,
    )
    lowest = body.LOWEST * lengths.min(axis=1)
    planted = np.where(stance.planted, np.inf, 0.0)
    excess = reach_excess(hips + UP * z[:, None, None], _targets(stance, feet, z, rise), lengths, planted)
    if excess.any():
        z = body.body_height(need, np.minimum(excess, lowest), sigma)
    # Then each landing foot, on the body lowered for the planted ones, asks it further down by at most
    # what its landing takes off its swing: a leg too short to bring it down would drop it on its strike.
    landing = np.where(stance.planted, 0.0, np.stack([foot.landing for foot in feet], axis=1))
    more = reach_excess(hips + UP * z[:, None, None], _targets(stance, feet, z, rise), lengths, landing)
    if more.any():
        crouched = body.body_height(need, None, sigma) - z
        z = body.lowered(z, np.minimum(more, np.maximum(lowest - crouched, 0.0)), sigma)
    wanted = _targets(stance, feet, z, rise)
    goal, slides = within_reach(hips + UP * z[:, None, None], wanted, lengths, stance.planted)
    for j in range(2):
        if slides[:, j].any():
            _put_down(goal, wanted, slides[:, j], j, feet[j], ground)
    return z, goal


def _targets(stance, feet, z, rise):
    """World ankle targets (F, 2, 3): planted feet onto the ground, swinging ones at least as high over
    the terrain as the walk swings them over its own ground, less the height it still has at the
    coming strike, eased in before it (foot.landing: the foot comes down onto the ground as the walk
    brings it down, never below the ground), and eased from the ground to where the body carries them
    as the stance's correction eases out (never below that clearance, so a foot leaving the ground does
    not drag along it); and no lower than `rise` (_swing_rise) puts them."""
    out = []
    for j, foot in enumerate(feet):
        land = foot.lowest - z  # moves the foot's lowest point onto the ground
        walk = stance.clearance[:, j]
        gap = np.maximum(np.minimum(walk, np.maximum(walk - foot.landing, 0.0)), (1 - foot.weight) * -land)
        lift = land + np.where(stance.planted[:, j], 0.0, gap)
        if rise is not None:
            lift = np.maximum(lift, rise[:, j] - z)
        out.append(foot.ankle + np.column_stack([np.zeros((len(z), 2)), z + lift]))  # carried, then moved
    return np.stack(out, axis=1)


def _put_down(goal, wanted, slid, j, foot, ground):
    """Foot j, slid on frames `slid`, put down again on the ground where it slid to (goal, in place)."""
    shift = np.column_stack([goal[slid, j, :2] - wanted[slid, j, :2], np.zeros(slid.sum())])
    pts = foot.points[slid] + shift[:, None]
    top = (goal[slid, j, 2] - foot.ankle[slid, 2])[:, None]  # how far the foot was raised
    drop = heights(ground, pts[..., :2]) - (pts[..., 2] + top)
    goal[slid, j, 2] += np.where(np.isfinite(drop.max(axis=1)), drop.max(axis=1), 0.0)


def _solve_legs(posed, frames, goal, foot_world, toe_bends, body_rot, origin):
    """Solve both legs on `frames` to their world ankle goals (F, 2, 3) and write the thigh, shin,
    foot and toe rotations into the pose (in place); the (F, 2) frames where a knee bends the wrong way."""
    rig, layout, pose = posed.rig, posed.layout, posed.pose[frames]
    mats = {b: m[frames] for b, m in posed.mats.items()}
    inverse = inverse3(body_rot)
    hyper = np.zeros((len(pose), 2), dtype=bool)
    for j, leg in enumerate(posed.legs):
        bend = knee_bend(mats, leg)
        local_goal = np.einsum("fij,fj->fi", inverse, goal[:, j] - origin)
        solved, _ = solve_leg(mats, leg, local_goal, inverse @ foot_world[j] @ body_rot @ mats[leg.foot][:, :3, :3])
        hyper[:, j] = hyperextended({**mats, **solved}, leg, bend)
        if toe_bends[j] is not None:  # the toe turned in the foot's frame: unit(new foot) B unit(old foot)^T
            solved[leg.toe] = mats[leg.toe].copy()
            solved[leg.toe][:, :3, :3] = (
                unit_columns(solved[leg.foot][:, :3, :3])
                @ toe_bends[j]
                @ np.transpose(unit_columns(mats[leg.foot][:, :3, :3]), (0, 2, 1))
                @ mats[leg.toe][:, :3, :3]
            )
        parent = mats[int(rig.parents[leg.thigh])] if rig.parents[leg.thigh] >= 0 else None
        for bone, up in (
            (leg.thigh, parent),
            (leg.shin, solved[leg.thigh]),
            (leg.foot, solved[leg.shin]),
            (leg.toe, solved[leg.foot]),
        ):
            if bone in solved:
                write_rotation(rig, layout, pose, bone, local_rotation(rig, layout, pose, bone, up, solved[bone]))
    return hyper
