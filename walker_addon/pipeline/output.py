"""The write stage: the bake's channels, simplified if asked, written into a new Action and checked
as Blender plays it before the Action takes its name."""

import bpy
import numpy as np
from mathutils import Euler

from ..blender import write
from ..core import simplify
from ..core.feet.channels import rotation_prop
from ..core.fk import basis_matrices
from ..core.rotations import (
    continuous,
    matrix_to_euler,
    matrix_to_quat,
    mode_matrix,
    quat_multiply,
    quat_to_axis_angle,
    quat_to_matrix,
    unit_columns,
)
from . import checks, drive
from .job import channel_layout


def write_checked(job, name, course, placed, progress):
    """(the new Action, its checks.Playback, the simplify summary or None)."""
    keyed, simplified = _simplified(job, course.frames, channels(job, course, placed))
    if simplified and job.driven is None:  # a driven rig's keys play through constraints: checks.grounding
        moved = np.linalg.norm(_played_points(job, course.frames, keyed) - placed.points, axis=2).max(axis=1)
        checks.refuse_simplified(job, course.frames, moved)
    played = []

    def check():  # with the Action assigned, before it takes its name: an interruption here leaves none
        progress(0.9, "Checking the grounding as Blender plays the bake")
        played.append(checks.grounding(job, course, placed))
        checks.refuse_played(job, played[0], placed.ik)

    action = write.write_bake(job.armature, name, course.frames, keyed, set(job.walks.values()), check)
    return action, played[0], simplified


def channels(job, course, placed):
    """[(data path, index, group, values (F,))]: the travel and turning along the path, on the object
    (with --root-motion bone, on the root bone), and every keyed pose channel, one value a frame."""
    turned = _turned(job.tilt, course.yaw)
    place = np.column_stack([course.pos, placed.offset])
    layout = pose_layout(job)
    if job.driven is not None:
        if job.settings.root_motion == "bone":
            return drive.control_channels(job, course, placed, _carried(job.armature, turned, place))
        return _object_channels(job.armature, turned, place) + drive.control_channels(job, course, placed)
    if job.root is None:
        out, pose = _object_channels(job.armature, turned, place), placed.pose
    else:
        out, pose = [], _root_pose(job, layout, placed.pose, turned, place)
    for bone, prop in layout.groups:
        sl = layout.slices[(bone, prop)]
        data_path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].{prop}'
        out += [(data_path, i, bone, pose[:, sl.start + i]) for i in range(sl.stop - sl.start)]
    return out


def pose_layout(job):
    """The Layout of the pose channels keyed: the walks', and with --root-motion bone the root bone's
    location and rotation, which carry the travel; a driven rig's controls'."""
    if job.driven is not None:
        return job.driven.controls
    if job.root is None:
        return job.layout
    name = job.rig.names[job.root]
    travel = {(name, "location"), (name, rotation_prop(job.rig.modes[job.root]))}
    return channel_layout(job.rig, set(job.layout.groups) | travel, job.layout.fill)


def _turned(tilt, yaw):
    """(F, 4) the armature's rotation in the world on every frame: its tilt, turned about Z by `yaw`."""
    return quat_multiply(np.column_stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)]), matrix_to_quat(tilt))


def _object_channels(ob, turned, place):
    """The object's location and rotation channels that put its origin at `place` (F, 3), turned by
    `turned` (F, 4). Blender puts the delta transforms before the keyed ones (delta @ rotation), so
    they are taken out here."""
    location = place - np.array(ob.delta_location)
    rot_path, rotation = _in_mode(quat_multiply(matrix_to_quat(_delta_rotation(ob).T), turned), ob.rotation_mode)
    out = [("location", i, "Object Transforms", location[:, i]) for i in range(3)]
    return out + [(rot_path, i, "Object Transforms", rotation[:, i]) for i in range(rotation.shape[1])]


def _root_pose(job, layout, pose, turned, place):
    """(F, width of `layout`, pose_layout's) the pose with the root bone carrying the travel: the object
    stays where it is (`_standing`), and the root's armature-space matrix on each frame becomes
    standing⁻¹ @ what the object would be on the path @ the root's own, so the world motion is the one
    the object's channels would give. The root's scale is kept: only its location and rotation change."""
    rig, b = job.rig, job.root
    out = np.empty((len(pose), layout.width))
    for group, sl in job.layout.slices.items():
        out[:, layout.slices[group]] = pose[:, sl]
    turn0, _, _ = _standing(job.armature)
    moved = quat_multiply(matrix_to_quat(turn0.T), turned)  # the object on the path, in its standing frame
    carried = _carried(job.armature, turned, place)
    rest = rig.rest[b]
    to_rest = matrix_to_quat(rest[:3, :3])
    basis = basis_matrices(rig, job.layout, pose, b)
    own = matrix_to_quat(unit_columns(basis[:, :3, :3]))
    rotation = continuous(quat_multiply(quat_multiply(quat_multiply(to_rest * [1, -1, -1, -1], moved), to_rest), own))
    frame = rest[:3, :3] if rig.local_location[b] else np.eye(3)  # the axes the root's location moves along
    head = basis[:, :3, 3] @ frame.T + rest[:3, 3]
    head = np.einsum("fij,fj->fi", carried[:, :3, :3], head) + carried[:, :3, 3]
    out[:, layout.slices[(rig.names[b], "location")]] = (head - rest[:3, 3]) @ frame
    prop, values = _in_mode(rotation, rig.modes[b])
    out[:, layout.slices[(rig.names[b], prop)]] = values
    return out


def _carried(ob, turned, place):
    """(F, 4, 4) what the object would do on the path, in the frame it stands in: armature space onto
    armature space, for a root bone to carry instead."""
    turn0, origin0, scale = _standing(ob)
    out = np.zeros((len(turned), 4, 4))
    out[:, :3, :3] = turn0.T @ quat_to_matrix(turned)
    out[:, :3, 3] = (place - origin0) @ turn0 / scale
    out[:, 3, 3] = 1.0
    return out


def _standing(ob):
    """((3, 3) rotation, (3,) location, scale) of the armature object where it stands, deltas included;
    its scale is uniform (read.check_rig_object)."""
    basis = np.array(ob.matrix_basis)
    return unit_columns(basis[:3, :3]), basis[:3, 3], float(np.linalg.norm(basis[:3, 0]))


def _simplified(job, frames, keyed):
    """The channels with each curve's own key frames, within --simplify of the dense bake, and what
    that kept; the channels as they are without it."""
    tol = job.settings.simplify
    if tol is None:
        return keyed, None
    dense = np.column_stack([ch[3] for ch in keyed])
    keys = simplify.reduce(frames, dense, tol)
    summary = {
        "tolerance": tol,
        "dense_keys": dense.size,
        "keys": int(sum(len(kf) for kf, _ in keys)),
        "max_error": float(simplify.max_error(frames, dense, keys).max()),
    }
    return [(path, i, group, kv, kf) for (path, i, group, _), (kf, kv) in zip(keyed, keys)], summary


def _played_points(job, frames, keyed):
    """(F, 4, 3) the heel and toe points in the world on every frame as Blender will interpolate the
    simplified keys: Walker's FK of the curves, each LINEAR between its float32 keys."""
    values = np.column_stack([np.interp(frames, kf, np.float32(kv).astype(float)) for _, _, _, kv, kf in keyed])
    ob, layout = job.armature, pose_layout(job)
    pose = values[:, len(keyed) - layout.width :]  # the pose channels come last, in the layout's order
    upright, _ = job.contact_points(pose, layout)  # tilt @ scale @ the armature-space points
    if job.root is None:
        turn = _delta_rotation(ob) @ mode_matrix(values[:, 3 : len(keyed) - layout.width], ob.rotation_mode)
        place = values[:, :3] + np.array(ob.delta_location)
    else:
        turn, place, _ = _standing(ob)
        turn = np.broadcast_to(turn, (len(frames), 3, 3))
    world = np.einsum("fij,jk,fpk->fpi", turn, job.tilt.T, upright)
    return world + place.reshape(-1, 1, 3)


def _delta_rotation(ob):
    """(3, 3) the object's delta rotation in its rotation mode (axis-angle has none), which Blender
    puts before the keyed one: delta @ rotation."""
    if ob.rotation_mode == "QUATERNION":
        return np.array(ob.delta_rotation_quaternion.to_matrix())
    if ob.rotation_mode == "AXIS_ANGLE":
        return np.eye(3)
    return np.array(Euler(ob.delta_rotation_euler, ob.rotation_mode).to_matrix())


def _in_mode(q, mode):
    """(data path, (F, n) values) of rotations given as quaternions (F, 4), in a Blender rotation mode;
    Euler angles unwrapped over the frames, so a turn past half a circle keeps on turning."""
    if mode == "QUATERNION":
        return "rotation_quaternion", q
    if mode == "AXIS_ANGLE":
        return "rotation_axis_angle", quat_to_axis_angle(q)
    return "rotation_euler", np.unwrap(matrix_to_euler(quat_to_matrix(q), mode), axis=0)
