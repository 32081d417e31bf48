"""Apply the five demo walks to another rig, and build the Rigify human metarig to apply them to.

Both rigs are matched to their presets in ``presets/rigs/`` (core/names.py), which map roles
(``hips``, ``thigh.L``, ...) to bones. Per walk and frame:

* every mapped bone keeps the demo bone's rotation relative to its rest, in armature space: with R_d,
  R_t the two bones' 3x3 rest rotations in armature space, the target's local rotation is
  q_t = R_t^-1 · R_d · q_d · R_d^-1 · R_t whenever the parents agree, which is what composing
  "demo pose · demo rest^-1 · target rest" in armature space and converting to local gives;
* the hips' translation is scaled by the ratio of the legs (thigh + shin), about the armature origin,
  so the walk's ground plane (through the origin) stays where it is;
* each leg is re-solved for the target's proportions: the foot keeps the demo foot's orientation, and
  is placed so that whichever of heel and toe the demo foot stands on stays on the plane and slides
  back at the scaled stride (the heel while it is lower, the toe once the heel has risen); a two-bone
  IK in numpy turns the ankle into thigh and shin, the knee bending toward the demo knee.
"""

import math

import bpy
import numpy as np

from ..core import names
from ..core.fk import armature_matrices, parent_transform
from ..core.pose import ROLES, Layout
from ..core.rotations import matrix_to_quat, quat_to_matrix
from . import demo, read

# The demo walks' ground planes (through the origin), by upward normal; see presets/make_demo_walks.py.
PLANES = {
    "flat": (0.0, 0.0, 1.0),
    "uphill": (0.0, 1.0, 1.0),
    "downhill": (0.0, -1.0, 1.0),
    "cross_left_high": (-1.0, 0.0, 1.0),
    "cross_right_high": (1.0, 0.0, 1.0),
}
PIVOT_BLEND = 0.004 # m of heel-over-toe height over which the foot's reference moves from heel to toe
REACH = 0.999      # the straightest a re-solved leg may get (fraction of thigh + shin)
RIGS = ("walker", "rigify-metarig")


# ------------------------------------------------------------------------------------ the metarig
def add_rigify_metarig(scene, name="metarig"):
    """Rigify's human metarig in `scene` (Rigify is enabled for the call only, unless it already was)."""
    import addon_utils

    was_enabled = "rigify" in bpy.context.preferences.addons
    if not was_enabled:
        addon_utils.enable("rigify", default_set=True)
    try:
        for other in bpy.context.view_layer.objects:
            if other is not None:
                other.select_set(False)
        with bpy.context.temp_override(scene=scene):
            bpy.ops.object.armature_human_metarig_add()
        ob = bpy.context.view_layer.objects.active
    finally:
        if not was_enabled:
            addon_utils.disable("rigify", default_set=True)
    ob.name = name
    return ob


# --------------------------------------------------------------------------------- small maths
def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _align(rot, y_to):
    """rot (F, 3, 3) turned by the shortest rotation taking its Y axis onto y_to (F, 3)."""
    a = _unit(rot[:, :, 1])
    b = _unit(y_to)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=1)
    k = np.zeros((len(a), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    turn = np.eye(3) + k + k @ k / (1.0 + c)[:, None, None]
    return turn @ rot


def _smooth(u):
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3 - 2 * u)


# ------------------------------------------------------------------------------------ retarget
def _demo_pose(rig, walk):
    """Layout and (F, width) pose array of one walk's JSON channels on the demo rig."""
    groups = []
    for ch in walk["channels"]:
        g = (ch["bone"], ch["path"])
        if g not in groups:
            groups.append(g)
    groups.sort(key=lambda g: (rig.index(g[0]), g[1]))
    layout = Layout(groups)
    n = len(walk["channels"][0]["values"])
    pose = np.zeros((n, layout.width))
    for ch in walk["channels"]:
        pose[:, layout.slices[(ch["bone"], ch["path"])].start + ch["index"]] = ch["values"]
    return layout, pose


def leg_length(rig, mapping, side="L"):
    return sum(float(rig.lengths[rig.index(mapping[f"{r}.{side}"])]) for r in ("thigh", "shin"))


def _point(rig, bone, end):
    """Rest position (armature space) of a bone's head or tail."""
    m = rig.rest[rig.index(bone)]
    return m[:3, 3] + (m[:3, 1] * rig.lengths[rig.index(bone)] if end == "tail" else 0.0)


def retarget_walk(src, src_map, src_pts, dst, dst_map, dst_pts, walk, plane):
    """{bone: {prop: (F, n) values}} of the target rig for one demo walk (JSON data)."""
    layout, pose = _demo_pose(src, walk)
    n_frames = len(pose)
    mats = armature_matrices(src, layout, pose, list(range(len(src.names))))
    k = leg_length(dst, dst_map) / leg_length(src, src_map)
    n = _unit(np.asarray(plane, float))
    f = _unit(np.array([0.0, -1.0, 0.0]) - n * (-n[1]))
    left = np.cross(n, f)
    inplane = np.eye(3) - np.outer(n, n)
    rp = np.column_stack([np.cross(-f, n), -f, n])  # rest (standing on z = 0) onto the walk's plane
    roles = [r for r in src_map if r in dst_map and r in names.ROLES_RETARGET]
    want = {}  # target bone -> (F, 3, 3) armature-space rotation wanted
    for role in roles:
        sb, tb = src.index(src_map[role]), dst.index(dst_map[role])
        delta = mats[sb][:, :3, :3] @ src.rest[sb][:3, :3].T
        want[tb] = delta @ dst.rest[tb][:3, :3]
    hips_t = dst.index(dst_map["hips"])
    # The hip joints (the thighs' heads) scaled by k about the origin, then shifted so they stand as
    # high over the heels, relative to the target's own standing height, as the demo's do.
    thighs_s = [src.index(src_map[f"thigh.{s}"]) for s in "LR"]
    thighs_t = [dst.index(dst_map[f"thigh.{s}"]) for s in "LR"]
    mid_s = 0.5 * sum(mats[b][:, :3, 3] for b in thighs_s)
    stand_s = np.mean([src.rest[b][2, 3] for b in thighs_s]) - _point(src, *src_pts["left_heel"])[2]
    stand_t = np.mean([dst.rest[b][2, 3] for b in thighs_t]) - _point(dst, *dst_pts["left_heel"])[2]
    off_t = 0.5 * sum(dst.rest[b][:3, 3] for b in thighs_t) - dst.rest[hips_t][:3, 3]
    hips_pos = k * mid_s + np.array([0.0, 0.0, stand_t - k * stand_s]) - want[hips_t] @ (
        dst.rest[hips_t][:3, :3].T @ off_t)

    # The feet, placed for the target's proportions.
    ankles, poles = {}, {}
    for side, lr in (("L", "left"), ("R", "right")):
        sf, tf = src.index(src_map[f"foot.{side}"]), dst.index(dst_map[f"foot.{side}"])
        st_, tt = src.index(src_map[f"toe.{side}"]), dst.index(dst_map[f"toe.{side}"])
        d_foot = mats[sf][:, :3, :3] @ src.rest[sf][:3, :3].T
        d_toe = mats[st_][:, :3, :3] @ src.rest[st_][:3, :3].T
        (hb, he), (tb_, te) = src_pts[f"{lr}_heel"], src_pts[f"{lr}_toe"]
        heel_d = _posed(src, mats, hb, he)
        toe_d = _posed(src, mats, tb_, te)
        h_rest_d, t_rest_d = _point(src, hb, he), _point(src, tb_, te)
        h_rest_t, t_rest_t = _point(dst, *dst_pts[f"{lr}_heel"]), _point(dst, *dst_pts[f"{lr}_toe"])
        ball_t = dst.rest[tt][:3, 3]
        ankle_t = dst.rest[tf][:3, 3]
        lat = (h_rest_t[0] - k * h_rest_d[0]) / left[0] * left
        o_heel = lat
        o_toe = lat + inplane @ (rp @ (t_rest_t - h_rest_t - k * (t_rest_d - h_rest_d)))
        # target contact offsets from its heel point, posed
        toe_off = (d_foot @ (ball_t - h_rest_t)) + d_toe @ (t_rest_t - ball_t)
        by_heel = (k * heel_d + o_heel) @ inplane
        by_toe = (k * toe_d + o_toe) @ inplane - toe_off @ inplane
        hh, ht = heel_d @ n, toe_d @ n
        w = _smooth((hh - ht) / PIVOT_BLEND + 0.5)[:, None]
        heel = (1 - w) * by_heel + w * by_toe
        lowest = np.minimum(0.0, toe_off @ n)
        heel = heel + (k * np.minimum(hh, ht) - lowest)[:, None] * n
        ankles[side] = np.einsum("fij,j->fi", d_foot, ankle_t - h_rest_t) + heel
        # the knee bends toward the demo knee
        th, sh = src.index(src_map[f"thigh.{side}"]), src.index(src_map[f"shin.{side}"])
        hip_d, knee_d, ank_d = mats[th][:, :3, 3], mats[sh][:, :3, 3], mats[sf][:, :3, 3]
        u = _unit(ank_d - hip_d)
        kv = knee_d - hip_d
        poles[side] = _unit(kv - np.sum(kv * u, axis=1)[:, None] * u)

    # Local values, parents first; the hips lowered (once per walk) if a leg cannot reach.
    def solve(drop):
        out, poses = {}, {}
        reach = 0.0
        keep = set(dst.chain(list(want) + [hips_t]))
        for b in sorted(keep):
            p = int(dst.parents[b])
            rotscale, loc = parent_transform(dst, b, poses[p] if p >= 0 else None)
            if p < 0:
                rotscale = np.broadcast_to(rotscale, (n_frames, 4, 4))
                loc = np.broadcast_to(loc, (n_frames, 4, 4))
            m = np.zeros((n_frames, 4, 4))
            m[:, 3, 3] = 1
            rot = want.get(b)
            if rot is None:
                rot = rotscale[:, :3, :3] @ quat_to_matrix(np.broadcast_to(dst.current["rotation_quaternion"][b],
                                                                           (n_frames, 4)))
            m[:, :3, 3] = loc[:, :3, 3]
            if b == hips_t:
                m[:, :3, 3] = hips_pos - np.array([0.0, 0.0, drop])
            for side in "LR":
                thigh, shin = dst.index(dst_map[f"thigh.{side}"]), dst.index(dst_map[f"shin.{side}"])
                if b == thigh:
                    hip = m[:, :3, 3]
                    knee, r = _ik(hip, ankles[side], poles[side], dst.lengths[thigh], dst.lengths[shin])
                    reach = max(reach, r)
                    rot = _align(rot, knee - hip)
                    out[("knee", side)] = knee
                elif b == shin:
                    rot = _align(rot, ankles[side] - out[("knee", side)])
            m[:, :3, :3] = rot
            poses[b] = m
            basis_rot = np.linalg.inv(rotscale[:, :3, :3]) @ rot
            out[b] = {"rotation_quaternion": _continuous(matrix_to_quat(basis_rot))}
            if b == hips_t:
                out[b]["location"] = np.einsum("fij,fj->fi", np.linalg.inv(loc[:, :3, :3]),
                                               m[:, :3, 3] - loc[:, :3, 3])
        return out, reach, poses

    out, reach, poses = solve(0.0)
    if reach > REACH:
        drop = _needed_drop(dst, dst_map, poses, ankles)
        out, reach, poses = solve(drop)
    return {dst.names[b]: v for b, v in out.items() if not isinstance(b, tuple) and (b in want or b == hips_t)}


def _needed_drop(dst, dst_map, poses, ankles):
    """How far to lower the hips (one value for the walk) so that no leg is past REACH."""
    drop = 0.0
    for side in "LR":
        thigh, shin = dst.index(dst_map[f"thigh.{side}"]), dst.index(dst_map[f"shin.{side}"])
        limit = REACH * (dst.lengths[thigh] + dst.lengths[shin])
        hip = poses[thigh][:, :3, 3]
        d = hip - ankles[side]
        horiz = np.minimum(np.sum(d[:, :2] ** 2, axis=1), limit**2)
        zmax = math.inf if not len(d) else (ankles[side][:, 2] + np.sqrt(limit**2 - horiz)) - hip[:, 2]
        drop = max(drop, float(-np.min(zmax)))
    return drop + 1e-4


def _posed(rig, mats, bone, end):
    m = mats[rig.index(bone)]
    return m[:, :3, 3] + (m[:, :3, 1] * rig.lengths[rig.index(bone)] if end == "tail" else 0.0)


def _ik(hip, ankle, pole, l1, l2):
    """Knee positions (F, 3) of a two-bone leg and the worst reach ratio."""
    d_vec = ankle - hip
    d = np.linalg.norm(d_vec, axis=1)
    u = d_vec / d[:, None]
    w = _unit(pole - np.sum(pole * u, axis=1)[:, None] * u)
    dc = np.minimum(d, (l1 + l2) * 0.99999)
    cos_a = np.clip((l1 * l1 + dc * dc - l2 * l2) / (2 * l1 * dc), -1.0, 1.0)
    a = np.arccos(cos_a)[:, None]
    return hip + l1 * (np.cos(a) * u + np.sin(a) * w), float((d / (l1 + l2)).max())


def _continuous(q):
    q = q.copy()
    for i in range(1, len(q)):
        if q[i] @ q[i - 1] < 0:
            q[i] = -q[i]
    return q


# ------------------------------------------------------------------------------------ in Blender
def _match(ob):
    found = names.match_rig([b.name for b in ob.data.bones])
    if found is None:
        raise ValueError(f"armature '{ob.name}' matches no rig preset in presets/rigs/")
    return found


def apply_demo_walks(target, scene, walks_data=None):
    """The five demo walks retargeted onto `target`, as Actions (one OBJECT slot each), the flat one
    assigned. The demo rig is built for the call and removed again."""
    walks_data = walks_data or demo.load_walks_preset()
    src_ob = demo.build_rig(scene)
    try:
        src = read.rig(src_ob)
        _, src_map, src_pts = _match(src_ob)
    finally:
        arm = src_ob.data
        bpy.data.objects.remove(src_ob)
        bpy.data.armatures.remove(arm)
        bpy.context.view_layer.update()
    _, dst_map, dst_pts = _match(target)
    for role in names.ROLES_RETARGET:
        if role in dst_map:
            target.pose.bones[dst_map[role]].rotation_mode = "QUATERNION"
    dst = read.rig(target)
    result = {}
    for role in ROLES:
        w = walks_data["walks"][role]
        values = retarget_walk(src, src_map, src_pts, dst, dst_map, dst_pts, w, PLANES[role])
        channels = []
        for bone in dst.names:
            for prop, vals in values.get(bone, {}).items():
                vals = np.round(vals, 6)
                vals[-1] = vals[0]  # first key == last key
                channels += [(bone, prop, i, vals[:, i]) for i in range(vals.shape[1])]
        result[role] = demo.cycle_action(target, f"{target.name}_{w['name']}", w, channels)
    return demo.assign_flat(target, result)


def build_demo(scene=None, rig="walker"):
    """demo.build_demo with the chosen rig: 'walker' (the demo rig) or 'rigify-metarig'."""
    if rig not in RIGS:
        raise ValueError(f"rig {rig!r} must be one of {', '.join(RIGS)}")
    scene = scene or bpy.context.scene
    built = demo.build_demo(scene)
    if rig == "walker":
        return built
    old = built["armature"]
    for act in built["walks"].values():
        bpy.data.actions.remove(act)
    arm = old.data
    bpy.data.objects.remove(old)
    bpy.data.armatures.remove(arm)
    bpy.context.view_layer.update()
    ob = add_rigify_metarig(scene)
    built["armature"] = ob
    built["walks"] = apply_demo_walks(ob, scene)
    return built
