"""The write stage: the bake's channels, simplified if asked, written into a new Action and checked
as Blender plays it before the Action takes its name."""

import bpy
import numpy as np
from mathutils import Euler

from ..blender import write
from ..core import simplify
from ..core.rotations import (
    matrix_to_euler,
    matrix_to_quat,
    mode_matrix,
    quat_multiply,
    quat_to_axis_angle,
    quat_to_matrix,
)
from . import checks


def write_checked(job, name, course, placed, progress):
    """(the new Action, its checks.Playback, the simplify summary or None)."""
    keyed, simplified = _simplified(job, course.frames, channels(job, course, placed))
    if simplified:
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
    """[(data path, index, group, values (F,))]: the route and heading on the object, every keyed
    pose channel, one value a frame."""
    location = np.column_stack([course.pos, placed.offset]) - np.array(job.armature.delta_location)
    rot_path, rotation = _object_rotation(job.armature, job.tilt, course.yaw)
    out = [("location", i, "Object Transforms", location[:, i]) for i in range(3)]
    out += [(rot_path, i, "Object Transforms", rotation[:, i]) for i in range(rotation.shape[1])]
    for bone, prop in job.layout.groups:
        sl = job.layout.slices[(bone, prop)]
        data_path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].{prop}'
        out += [(data_path, i, bone, placed.pose[:, sl.start + i]) for i in range(sl.stop - sl.start)]
    return out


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
    ob, n = job.armature, len(frames)
    rotation = values[:, 3 : len(keyed) - job.layout.width]
    pose = values[:, len(keyed) - job.layout.width :]  # the pose channels come last, in the layout's order
    turn = _delta_rotation(ob) @ mode_matrix(rotation, ob.rotation_mode)
    upright, _ = job.contact_points(pose)  # tilt @ scale @ the armature-space points
    world = np.einsum("fij,jk,fpk->fpi", turn, job.tilt.T, upright)
    return world + (values[:, :3] + np.array(ob.delta_location)).reshape(n, 1, 3)


def _delta_rotation(ob):
    """(3, 3) the object's delta rotation in its rotation mode (axis-angle has none), which Blender
    puts before the keyed one: delta @ rotation."""
    if ob.rotation_mode == "QUATERNION":
        return np.array(ob.delta_rotation_quaternion.to_matrix())
    if ob.rotation_mode == "AXIS_ANGLE":
        return np.eye(3)
    return np.array(Euler(ob.delta_rotation_euler, ob.rotation_mode).to_matrix())


def _object_rotation(ob, tilt, yaw):
    """(data path, (F, n) values) of the object's rotation: its tilt, turned about Z by `yaw`.

    Blender puts the delta rotation before the keyed one (delta @ rotation), so it is taken out here,
    as the delta location is taken out of the keyed location.
    """
    mode = ob.rotation_mode
    delta = _delta_rotation(ob)
    turned = quat_multiply(np.column_stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)]), matrix_to_quat(tilt))
    q = quat_multiply(matrix_to_quat(delta.T), turned)
    if mode == "QUATERNION":
        return "rotation_quaternion", q
    if mode == "AXIS_ANGLE":
        return "rotation_axis_angle", quat_to_axis_angle(q)
    return "rotation_euler", np.unwrap(matrix_to_euler(quat_to_matrix(q), mode), axis=0)
