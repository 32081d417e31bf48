"""Forward kinematics of pose bones for all frames at once, as stacked 4x4 matrices."""

from dataclasses import dataclass

import numpy as np

from .rotations import axis_angle_to_quat, euler_to_matrix, quat_to_matrix


@dataclass
class Rig:
    """An armature's rest data and its pose bones' current values, as arrays."""

    names: list
    parents: np.ndarray   # (B,) parent index or -1; parents come before children
    rest: np.ndarray      # (B, 4, 4) bone.matrix_local, armature space
    lengths: np.ndarray   # (B,)
    connected: np.ndarray  # (B,) bool: a connected bone's location is ignored
    modes: list           # pose bone rotation_mode
    current: dict         # prop -> (B, n) current pose-bone values, used where nothing is keyed

    def index(self, name):
        return self.names.index(name)

    def chain(self, bones):
        """The given bone indices and all their ancestors, parents first."""
        keep = set()
        for b in bones:
            while b >= 0 and b not in keep:
                keep.add(b)
                b = int(self.parents[b])
        return sorted(keep)


def basis_matrices(rig, layout, pose, bone):
    """(frames, 4, 4) matrix_basis of one bone from the pose array (or its current values)."""
    name, mode = rig.names[bone], rig.modes[bone]
    n = len(pose)

    def values(prop):
        sl = layout.slices.get((name, prop))
        if sl is not None:
            return pose[:, sl]
        return np.broadcast_to(rig.current[prop][bone], (n, rig.current[prop].shape[1]))

    if mode == "QUATERNION":
        rot = quat_to_matrix(values("rotation_quaternion"))
    elif mode == "AXIS_ANGLE":
        rot = quat_to_matrix(axis_angle_to_quat(values("rotation_axis_angle")))
    else:
        rot = euler_to_matrix(values("rotation_euler"), mode)
    m = np.zeros((n, 4, 4))
    m[:, :3, :3] = rot * values("scale")[:, None, :]
    if not rig.connected[bone]:
        m[:, :3, 3] = values("location")
    m[:, 3, 3] = 1
    # Blender applies the location in the bone's rest frame before the rotation: T @ R @ S.
    return m


def armature_matrices(rig, layout, pose, bones):
    """{bone: (frames, 4, 4) pose matrix in armature space} for `bones` and their ancestors."""
    out = {}
    for b in rig.chain(bones):
        p = int(rig.parents[b])
        rel = rig.rest[b] if p < 0 else np.linalg.inv(rig.rest[p]) @ rig.rest[b]
        parent = out[p] if p >= 0 else np.eye(4)
        out[b] = parent @ rel @ basis_matrices(rig, layout, pose, b)
    return out


def bone_point(rig, mats, bone, end):
    """(frames, 3) armature-space position of a bone's head or tail."""
    m = mats[bone]
    if end == "head":
        return m[:, :3, 3].copy()
    return m[:, :3, 3] + m[:, :3, 1] * rig.lengths[bone]
