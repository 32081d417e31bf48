"""Full mode's feet: lock, align and reach the planted feet, and set the body height, for all frames.

The steps, each switchable (Settings.uses): stance locking (the planted foot keeps its landing
position and yaw), foot alignment (planted feet pitched and rolled from the ground the blended walk
was made for onto the terrain under them), leg IK (two-bone, the knee in the blended pose's plane)
that brings every planted foot to the ground and keeps swing feet above it, and a body height that
follows the lowest planted foot, damped, and lowered where a leg would otherwise be too short.
"""

import numpy as np

from ..fk import parent_transform
from ..rotations import inverse3, matrix_to_euler, matrix_to_quat, quat_to_axis_angle, unit, unit_columns
from . import body, lock, sole, toes
from .legs import hyperextended, knee_bend, reach_excess, solve_leg, within_reach

ROTATION_PROP = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}


def rotation_prop(mode):
    return ROTATION_PROP.get(mode, "rotation_euler")



def write_rotation(rig, layout, pose, bone, rot):
    """Put rotation matrices (F, 3, 3) into a bone's rotation columns, in its rotation mode, keeping
    each frame's values next to what was there (quaternion sign, Euler turns)."""
    mode = rig.modes[bone]
    sl = layout.slices[(rig.names[bone], rotation_prop(mode))]
    old = pose[:, sl]
    if mode == "QUATERNION":
        q = matrix_to_quat(rot)
        pose[:, sl] = np.where(np.sum(q * old, axis=1, keepdims=True) < 0, -q, q)
    elif mode == "AXIS_ANGLE":
        pose[:, sl] = quat_to_axis_angle(matrix_to_quat(rot))
    else:
        e = matrix_to_euler(rot, mode)
        pose[:, sl] = e + 2 * np.pi * np.round((old - e) / (2 * np.pi))


def local_rotation(rig, layout, pose, bone, parent_matrix, matrix):
    """The basis rotation that gives `bone` the armature-space `matrix` under `parent_matrix`."""
    rotscale, _ = parent_transform(rig, bone, parent_matrix)
    basis = inverse3(rotscale[..., :3, :3]) @ matrix[:, :3, :3]
    sl = layout.slices.get((rig.names[bone], "scale"))
    scale = pose[:, sl] if sl is not None else np.broadcast_to(rig.current["scale"][bone], (len(pose), 3))
    return basis / scale[:, None, :]


def plant(*, rig, layout, pose, mats, legs, points0, ground_z, ground, planted, flat, clearance, body_rot,
          position, normal_assumed, uses, fps):
    """(pose, body height (F,), hyperextended (F, 2)) of full mode; `pose` is changed in place (a long
    bake's pose is the largest array it has).

    mats: the pose's armature-space matrices of the bones over the heel and toe points (fk);
    points0: (F, 4, 3) world heel/toe points with the body at height 0, and ground_z (F, 4) the
    terrain's height under them; body_rot: (F, 3, 3) object rotation and scale; position: (F, 2)
    route XY; planted, flat: (F, 2); clearance: (F, 2) how high each foot's lowest point is over the
    blended walk's own ground; normal_assumed: (F, 3) world normal of the ground the blended walk was
    made for.
    """
    n = len(pose)
    ik = uses("foot_ik") and all(legs)
    offset0 = np.column_stack([position, np.zeros(n)])

    def to_world(p):
        return np.einsum("fij,fj->fi", body_rot, p) + offset0

    release = max(2, int(round(0.2 * fps)))
    sigma = max(1.0, 0.1 * fps)
    need = np.full((n, 2), np.nan)      # body offset landing each planted foot
    clear = np.zeros((n, 2))            # body offset keeping each foot above the ground
    moved, foot_world, weights, toe_bends = [], [], [], []
    for j in range(2):
        pts = points0[:, 2 * j:2 * j + 2]
        ankle = to_world(mats[legs[j].foot][:, :3, 3]) if legs[j] else pts.mean(axis=1)
        w = lock.ramps(planted[:, j], release)

        bend = None  # the toe bone's turn in the foot's own frame (F, 3, 3), where the rig has one
        if uses("foot_lock") and ik:
            rot = unit_columns(body_rot @ mats[legs[j].foot][:, :3, :3])
            under = ground_z[:, 2 * j:2 * j + 2]
            toe = legs[j].toe
            balls = to_world(mats[toe][:, :3, 3]) if toe is not None else None

            def settle(frames, pivots, pts=pts, balls=balls):
                return sole.lay(ground, pts[frames], None if balls is None else balls[frames], pivots,
                                normal_assumed[frames], uses("foot_align"))

            d, t, bend = lock.lock(pts, ankle, rot, unit_columns(body_rot), under, planted[:, j],
                                   flat[:, j], release, settle, balls)
            if bend is not None:
                pts = np.stack([pts[:, 0], toes.bent(pts[:, 1], balls, rot, bend)], axis=1)
        elif uses("foot_align"):  # no lock: turn each frame's foot about its lowest point
            under, normal, hit = ground.cast(pts[..., :2].reshape(-1, 2))
            gap = pts[..., 2] - np.where(hit, under[:, 2], pts[..., 2].ravel()).reshape(n, 2)
            pivot = pts[np.arange(n), np.argmin(gap, axis=1)]
            d = sole.align(normal_assumed, unit(normal.reshape(n, 2, 3).mean(axis=1)), w)
            t = np.einsum("fij,fj->fi", d, ankle - pivot) + pivot - ankle
        else:
            d, t = np.broadcast_to(np.eye(3), (n, 3, 3)), np.zeros((n, 3))
        pts = np.einsum("fij,fkj->fki", d, pts - ankle[:, None]) + (ankle + t)[:, None]
        ankle = ankle + t
        under, _, _ = ground.cast(pts[..., :2].reshape(-1, 2))
        lowest = (under[:, 2].reshape(n, 2) - pts[..., 2]).max(axis=1)  # offset putting it on the ground
        need[planted[:, j], j] = lowest[planted[:, j]]
        clear[:, j] = lowest
        moved.append((pts, ankle))
        foot_world.append(d)
        toe_bends.append(bend)
        weights.append(w)

    z = body.body_height(need, None, sigma)
    if not ik:  # alignment alone turns the foot bones about their ankles
        for j, leg in enumerate(legs):
            if leg and uses("foot_align"):
                rot = inverse3(body_rot) @ foot_world[j] @ body_rot @ mats[leg.foot][:, :3, :3]
                m = mats[leg.foot].copy()
                m[:, :3, :3] = rot
                write_rotation(rig, layout, pose, leg.foot, local_rotation(rig, layout, pose, leg.foot,
                                                                         mats[leg.shin], m))
        return pose, z, np.zeros((n, 2), dtype=bool)

    def targets(z):
        """World ankle targets: planted feet onto the ground, swinging ones at least as high over the
        terrain as the walk swings them over its own ground, and eased from the ground to where the
        body carries them as the stance's correction eases out (never below that clearance, so a
        foot leaving the ground does not drag along it)."""
        out = []
        for j in range(2):
            land = clear[:, j] - z  # moves the foot's lowest point onto the ground
            gap = np.maximum(clearance[:, j], (1 - weights[j]) * -land)
            lift = land + np.where(planted[:, j], 0.0, gap)
            out.append(moved[j][1] + np.column_stack([np.zeros((n, 2)), z + lift]))  # carried, then moved
        return np.stack(out, axis=1)

    hips = np.stack([to_world(mats[leg.thigh][:, :3, 3]) for leg in legs], axis=1)
    lengths = np.stack([np.linalg.norm(mats[leg.shin][:, :3, 3] - mats[leg.thigh][:, :3, 3], axis=1)
                        + np.linalg.norm(mats[leg.foot][:, :3, 3] - mats[leg.shin][:, :3, 3], axis=1)
                        for leg in legs], axis=1)
    excess = reach_excess(hips + np.array([0, 0, 1.0]) * z[:, None, None], targets(z), lengths, planted)
    if excess.any():  # come down to reach, but crouch by at most LOWEST of the leg
        z = body.body_height(need, np.minimum(excess, body.LOWEST * lengths.min(axis=1)), sigma)
    wanted = targets(z)
    goal, slides = within_reach(hips + np.array([0, 0, 1.0]) * z[:, None, None], wanted, lengths, planted)
    for j in range(2):  # a slid foot is put down again on the ground where it slid to
        slid = slides[:, j]
        if slid.any():
            shift = np.column_stack([goal[slid, j, :2] - wanted[slid, j, :2], np.zeros(slid.sum())])
            pts = moved[j][0][slid] + shift[:, None]
            under, _, hit = ground.cast(pts[..., :2].reshape(-1, 2))
            top = (goal[slid, j, 2] - moved[j][1][slid, 2])[:, None]  # how far the foot was raised
            drop = np.where(hit, under[:, 2], -np.inf).reshape(-1, 2) - (pts[..., 2] + top)
            goal[slid, j, 2] += np.where(np.isfinite(drop.max(axis=1)), drop.max(axis=1), 0.0)
    hyper = np.zeros((n, 2), dtype=bool)
    for a in range(0, n, IK_CHUNK):  # each frame's legs follow from its own goals: a chunk at a time
        f = slice(a, a + IK_CHUNK)
        hyper[f] = _solve_legs(rig, layout, pose[f], {b: m[f] for b, m in mats.items()}, legs, goal[f],
                               [w[f] for w in foot_world], [None if b is None else b[f] for b in toe_bends],
                               body_rot[f], np.column_stack([position[f], z[f]]))
    return pose, z, hyper


IK_CHUNK = 16384  # frames whose legs are solved at a time: a long bake's temporaries stay small


def _solve_legs(rig, layout, pose, mats, legs, goal, foot_world, toe_bends, body_rot, origin):
    """Solve both legs to their world ankle goals (F, 2, 3) and write the thigh, shin, foot and toe
    rotations into `pose` (in place); the (F, 2) frames where a knee bends the wrong way."""
    inverse = inverse3(body_rot)
    hyper = np.zeros((len(pose), 2), dtype=bool)
    for j, leg in enumerate(legs):
        bend = knee_bend(mats, leg)
        local_goal = np.einsum("fij,fj->fi", inverse, goal[:, j] - origin)
        foot_rot = inverse @ foot_world[j] @ body_rot @ mats[leg.foot][:, :3, :3]
        solved, _ = solve_leg(mats, leg, local_goal, foot_rot)
        hyper[:, j] = hyperextended({**mats, **solved}, leg, bend)
        parent = mats[int(rig.parents[leg.thigh])] if rig.parents[leg.thigh] >= 0 else None
        if toe_bends[j] is not None:  # the toe turned in the foot's frame: unit(new foot) B unit(old foot)^T
            solved[leg.toe] = mats[leg.toe].copy()
            solved[leg.toe][:, :3, :3] = (unit_columns(solved[leg.foot][:, :3, :3]) @ toe_bends[j]
                                          @ np.transpose(unit_columns(mats[leg.foot][:, :3, :3]), (0, 2, 1))
                                          @ mats[leg.toe][:, :3, :3])
        for bone, up in ((leg.thigh, parent), (leg.shin, solved[leg.thigh]), (leg.foot, solved[leg.shin]),
                         (leg.toe, solved[leg.foot])):
            if bone in solved:
                write_rotation(rig, layout, pose, bone, local_rotation(rig, layout, pose, bone, up, solved[bone]))
    return hyper
