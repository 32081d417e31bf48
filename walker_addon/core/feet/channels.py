"""Solved bone rotations written back into the pose's own channels, in each bone's rotation mode."""

import numpy as np

from ..fk import parent_transform
from ..rotations import inverse3, matrix_to_euler, matrix_to_quat, quat_to_axis_angle

ROTATION_PROP = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}


def rotation_prop(mode):
    return ROTATION_PROP.get(mode, "rotation_euler")


def write_rotation(rig, layout, pose, bone, rot):
    """Put rotation matrices (F, 3, 3) into a bone's rotation columns, in its rotation mode (put_rotation)."""
    mode = rig.modes[bone]
    put_rotation(pose, layout.slices[(rig.names[bone], rotation_prop(mode))], mode, rot)


def put_rotation(pose, sl, mode, rot):
    """Put rotation matrices (F, 3, 3) into the columns `sl` of `pose` in rotation `mode`, keeping each
    frame's values next to what was there (quaternion sign, Euler turns)."""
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
