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
  back at the scaled stride (the heel while it is lower, the toe once the heel has risen); the two-bone
  IK of core/feet/legs.py turns the ankle into thigh and shin, the knee bending toward the demo knee.
"""

import math
from collections import namedtuple
from dataclasses import dataclass

import bpy
import numpy as np

from ..choices import DEMO_RIGS
from ..core import names
from ..core.feet.legs import REACH, Leg, knee_bend, place_knee
from ..core.feet.lock import smoothstep
from ..core.fk import armature_matrices, parent_transform
from ..core.gait import DEMO_WALK_NORMALS
from ..core.pose import ROLES, Layout
from ..core.rotations import continuous, matrix_to_quat, quat_to_matrix, rotation_between, unit
from . import demo, read, rigify

# The demo walks' ground planes (through the origin), by upward unit normal in the demo rig's armature
# space (core/gait.py; scripts/make_demo_walks.py made the walks on them).
PLANES = dict(zip(ROLES, DEMO_WALK_NORMALS))
PIVOT_BLEND = 0.004  # m of heel-over-toe height over which the foot's reference moves from heel to toe
STRAIGHTEST = 0.99999  # the IK's limit (fraction of thigh + shin); past REACH the hips come down first


# ------------------------------------------------------------------------------------ the metarig
def add_rigify_metarig(scene, name="metarig"):
    """Rigify's human metarig in `scene` (Rigify is enabled for the call only, unless it already was)."""
    for other in bpy.context.view_layer.objects:
        if other is not None:
            other.select_set(False)
    with rigify.rigify_enabled(), bpy.context.temp_override(scene=scene):
        bpy.ops.object.armature_human_metarig_add()
    ob = bpy.context.view_layer.objects.active
    ob.name = name
    return ob


# ------------------------------------------------------------------------------------ retarget
@dataclass
class _Mapped:
    """One rig of the retarget: its arrays, its role -> bone map and its contact points (bone, end)."""

    rig: object
    map: dict
    pts: dict

    def bone(self, role):
        return self.rig.index(self.map[role])

    def point(self, contact, mats=None):
        """A contact point at rest (3,), or posed by the armature-space matrices `mats` (F, 3)."""
        return _point(self.rig, *self.pts[contact], mats)


# A walk's ground plane: unit normal n, the rig's left along it, the projection onto it, and the rotation
# taking the rest pose (standing on z = 0, facing -Y) onto it.
_Plane = namedtuple("_Plane", "n left inplane rp")


def _plane(normal):
    n = np.asarray(normal, float)
    f = unit(np.array([0.0, -1.0, 0.0]) - n * (-n[1]))
    return _Plane(n, np.cross(n, f), np.eye(3) - np.outer(n, n), np.column_stack([np.cross(-f, n), -f, n]))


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


def _point(rig, bone, end, mats=None):
    """Position (armature space) of a bone's head or tail: at rest (3,), or posed by `mats` (F, 3)."""
    b = rig.index(bone)
    m = rig.rest[b] if mats is None else mats[b]
    return m[..., :3, 3] + (m[..., :3, 1] * rig.lengths[b] if end == "tail" else 0.0)


def _turn(rig, mats, b):
    """(F, 3, 3) how a bone is turned from its rest, in armature space."""
    return mats[b][:, :3, :3] @ rig.rest[b][:3, :3].T


def retarget_walk(src, src_map, src_pts, dst, dst_map, dst_pts, walk, plane):
    """{bone: {prop: (F, n) values}} of the target rig for one demo walk (JSON data) on the ground plane
    of unit normal `plane` (PLANES)."""
    s, t = _Mapped(src, src_map, src_pts), _Mapped(dst, dst_map, dst_pts)
    layout, pose = _demo_pose(src, walk)
    mats = armature_matrices(src, layout, pose, list(range(len(src.names))))
    k = leg_length(dst, dst_map) / leg_length(src, src_map)
    want = _wanted_rotations(s, t, mats)
    hips = _hips_position(s, t, mats, want, k)
    ankles = {side: _ankle_target(s, t, mats, k, _plane(plane), side) for side in "LR"}
    poles = {
        side: knee_bend(mats, Leg(*(s.bone(f"{r}.{side}") for r in ("thigh", "shin", "foot")))) for side in "LR"
    }  # each target knee bends toward the demo knee
    out, reach, poses = _solve(t, want, hips, ankles, poles, 0.0)
    if reach > REACH:  # the hips lowered (once per walk) so that both legs reach
        out, _, _ = _solve(t, want, hips, ankles, poles, _needed_drop(t, poses, ankles))
    keep = set(want) | {t.bone("hips")}
    return {dst.names[b]: v for b, v in out.items() if b in keep}


def _wanted_rotations(s, t, mats):
    """{target bone: (F, 3, 3) armature-space rotation}: every bone both rigs map, turned from its rest
    as the demo's bone is turned from its own."""
    want = {}
    for role in (r for r in s.map if r in t.map and r in names.ROLES_RETARGET):
        want[t.bone(role)] = _turn(s.rig, mats, s.bone(role)) @ t.rig.rest[t.bone(role)][:3, :3]
    return want


def _hips_position(s, t, mats, want, k):
    """(F, 3) the target's hips head: its hip joints (the thighs' heads) where the demo's are, scaled by k
    about the origin, then shifted so they stand as high over the heels, relative to the target's own
    standing height, as the demo's do."""
    src, dst, hips_t = s.rig, t.rig, t.bone("hips")
    thighs_s = [s.bone(f"thigh.{side}") for side in "LR"]
    thighs_t = [t.bone(f"thigh.{side}") for side in "LR"]
    mid_s = 0.5 * sum(mats[b][:, :3, 3] for b in thighs_s)
    stand_s = np.mean([src.rest[b][2, 3] for b in thighs_s]) - s.point("left_heel")[2]
    stand_t = np.mean([dst.rest[b][2, 3] for b in thighs_t]) - t.point("left_heel")[2]
    off_t = 0.5 * sum(dst.rest[b][:3, 3] for b in thighs_t) - dst.rest[hips_t][:3, 3]
    return k * mid_s + np.array([0.0, 0.0, stand_t - k * stand_s]) - want[hips_t] @ (dst.rest[hips_t][:3, :3].T @ off_t)


def _ankle_target(s, t, mats, k, plane, side):
    """(F, 3) the target's ankle for one foot: the foot turned as the demo foot is, and placed so that
    whichever of heel and toe the demo foot stands on stays on the plane and slides back at the scaled
    stride (the heel while it is lower, the toe once the heel has risen)."""
    lr = "left" if side == "L" else "right"
    d_foot = _turn(s.rig, mats, s.bone(f"foot.{side}"))
    d_toe = _turn(s.rig, mats, s.bone(f"toe.{side}"))
    heel_d, toe_d = s.point(f"{lr}_heel", mats), s.point(f"{lr}_toe", mats)
    h_rest_d, t_rest_d = s.point(f"{lr}_heel"), s.point(f"{lr}_toe")
    h_rest_t, t_rest_t = t.point(f"{lr}_heel"), t.point(f"{lr}_toe")
    ball_t = t.rig.rest[t.bone(f"toe.{side}")][:3, 3]
    ankle_t = t.rig.rest[t.bone(f"foot.{side}")][:3, 3]
    n, left, inplane, rp = plane
    # in the plane, the target heel is the scaled demo heel moved sideways to the target's foot width;
    # the target toe, the scaled demo toe moved by how the target's foot differs from the scaled demo's
    lat = (h_rest_t[0] - k * h_rest_d[0]) / left[0] * left
    o_toe = lat + inplane @ (rp @ (t_rest_t - h_rest_t - k * (t_rest_d - h_rest_d)))
    toe_off = (d_foot @ (ball_t - h_rest_t)) + d_toe @ (t_rest_t - ball_t)  # the target toe from its heel, posed
    by_heel = (k * heel_d + lat) @ inplane
    by_toe = (k * toe_d + o_toe) @ inplane - toe_off @ inplane
    # the heel follows the demo heel while that is the lower, and the demo toe once the heel has risen
    hh, ht = heel_d @ n, toe_d @ n
    w = smoothstep(np.clip((hh - ht) / PIVOT_BLEND + 0.5, 0.0, 1.0))[:, None]
    heel = (1 - w) * by_heel + w * by_toe
    lowest = np.minimum(0.0, toe_off @ n)
    heel = heel + (k * np.minimum(hh, ht) - lowest)[:, None] * n
    return np.einsum("fij,j->fi", d_foot, ankle_t - h_rest_t) + heel


def _solve(t, want, hips, ankles, poles, drop):
    """The target's local values {bone: {prop: (F, n)}}, parents first, with the hips `drop` lower than
    `hips` and each leg re-solved to reach its ankle; the worst leg reach (fraction of thigh + shin);
    and the armature-space matrices {bone: (F, 4, 4)}."""
    dst, hips_t = t.rig, t.bone("hips")
    thighs = {t.bone(f"thigh.{side}"): side for side in "LR"}
    shins = {t.bone(f"shin.{side}"): side for side in "LR"}
    out, poses, knees, reach = {}, {}, {}, 0.0
    for b in dst.chain(list(want) + [hips_t]):
        rotscale, loc = _parent_frames(dst, b, poses, len(hips))
        head = hips - np.array([0.0, 0.0, drop]) if b == hips_t else loc[:, :3, 3]
        rot = want.get(b)
        if rot is None:
            current = quat_to_matrix(np.broadcast_to(dst.current["rotation_quaternion"][b], (len(hips), 4)))
            rot = rotscale[:, :3, :3] @ current
        if b in thighs:
            side = thighs[b]
            lengths = dst.lengths[b], dst.lengths[t.bone(f"shin.{side}")]
            knees[side], r = _knee(head, ankles[side], poles[side], *lengths)
            reach = max(reach, r)
            rot = _aim(rot, knees[side] - head)
        elif b in shins:
            rot = _aim(rot, ankles[shins[b]] - knees[shins[b]])
        poses[b] = _matrix(rot, head)
        out[b] = _local(rot, head, rotscale, loc, b == hips_t)
    return out, reach, poses


def _parent_frames(rig, b, poses, n_frames):
    """(F, 4, 4) rotscale and loc matrices placing bone b's basis (core/fk.py parent_transform)."""
    p = int(rig.parents[b])
    rotscale, loc = parent_transform(rig, b, poses[p] if p >= 0 else None)
    if p < 0:
        return np.broadcast_to(rotscale, (n_frames, 4, 4)), np.broadcast_to(loc, (n_frames, 4, 4))
    return rotscale, loc


def _matrix(rot, head):
    m = np.zeros((len(head), 4, 4))
    m[:, 3, 3] = 1
    m[:, :3, 3] = head
    m[:, :3, :3] = rot
    return m


def _local(rot, head, rotscale, loc, with_location):
    """A bone's local values from its armature-space rotation (and head, when its location is keyed)."""
    basis_rot = np.linalg.inv(rotscale[:, :3, :3]) @ rot
    out = {"rotation_quaternion": continuous(matrix_to_quat(basis_rot))}
    if with_location:
        out["location"] = np.einsum("fij,fj->fi", np.linalg.inv(loc[:, :3, :3]), head - loc[:, :3, 3])
    return out


def _aim(rot, y_to):
    """rot (F, 3, 3) turned by the shortest rotation taking its Y axis onto y_to (F, 3)."""
    return rotation_between(rot[:, :, 1], y_to) @ rot


def _knee(hip, ankle, pole, l1, l2):
    """Knee positions (F, 3) of a two-bone leg from `hip` to `ankle`, bending toward `pole` (turned square
    to the hip-ankle line), and the leg's worst reach (fraction of l1 + l2)."""
    u = unit(ankle - hip)
    bend = unit(pole - np.sum(pole * u, axis=1)[:, None] * u)
    knee, _, d = place_knee(hip, ankle, l1, l2, bend, STRAIGHTEST)
    return knee, float((d / (l1 + l2)).max())


def _needed_drop(t, poses, ankles):
    """How far to lower the hips (one value for the walk) so that no leg is past REACH."""
    drop = 0.0
    for side in "LR":
        thigh, shin = t.bone(f"thigh.{side}"), t.bone(f"shin.{side}")
        limit = REACH * (t.rig.lengths[thigh] + t.rig.lengths[shin])
        hip = poses[thigh][:, :3, 3]
        d = hip - ankles[side]
        horiz = np.minimum(np.sum(d[:, :2] ** 2, axis=1), limit**2)
        zmax = math.inf if not len(d) else (ankles[side][:, 2] + np.sqrt(limit**2 - horiz)) - hip[:, 2]
        drop = max(drop, float(-np.min(zmax)))
    return drop + 1e-4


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
    """demo.build_demo with the chosen rig: 'walker' (the demo rig), 'rigify-metarig', or 'rigify' (the rig
    Rigify generates from the metarig, the walks keyed on its controls, legs in IK, the metarig hidden
    beside it); the armature Walker bakes is left the active object, and the only one selected, so Bake
    Walk can follow at once."""
    if rig not in DEMO_RIGS:
        raise ValueError(f"rig {rig!r} must be one of {', '.join(DEMO_RIGS)}")
    scene = scene or bpy.context.scene
    built = demo.build_demo(scene)
    if rig != "walker":
        _on_metarig(scene, built)
    if rig == "rigify":
        _on_generated_rig(built)
    demo.make_active(built["armature"])
    return built


def _on_metarig(scene, built):
    """The demo's walks moved from the demo rig, which is removed, onto Rigify's human metarig."""
    old = built["armature"]
    for act in built["walks"].values():
        bpy.data.actions.remove(act)
    arm = old.data
    bpy.data.objects.remove(old)
    bpy.data.armatures.remove(arm)
    bpy.context.view_layer.update()
    built["armature"] = ob = add_rigify_metarig(scene)
    built["walks"] = apply_demo_walks(ob, scene)  # builds and removes the demo rig: no active object left


def _on_generated_rig(built):
    """The metarig demo's walks moved onto the controls of the rig Rigify generates from the metarig, which
    is hidden, kept (with its own walks) to generate from again."""
    metarig = built["metarig"] = built["armature"]
    built["armature"] = rig = rigify.generate(metarig)
    built["walks"] = rigify.walks_on_controls(metarig, rig, built["walks"])
    metarig.hide_set(True)
