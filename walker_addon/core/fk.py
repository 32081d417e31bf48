"""Forward kinematics of pose bones for all frames at once, as stacked 4x4 matrices."""

from dataclasses import dataclass

import numpy as np

from .rotations import mode_matrix


@dataclass
class Rig:
    """An armature's rest data and its pose bones' current values, as arrays."""

    names: list
    parents: np.ndarray  # (B,) parent index or -1; parents come before children
    rest: np.ndarray  # (B, 4, 4) bone.matrix_local, armature space
    lengths: np.ndarray  # (B,)
    connected: np.ndarray  # (B,) bool: a connected bone's location is ignored
    inherit_rotation: np.ndarray  # (B,) bool
    inherit_scale: list  # bone.inherit_scale: one of INHERIT_SCALE
    local_location: np.ndarray  # (B,) bool
    modes: list  # pose bone rotation_mode
    current: dict  # prop -> (B, n) current pose-bone values, used where nothing is keyed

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

    prop = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(mode, "rotation_euler")
    rot = mode_matrix(values(prop), mode)
    m = np.zeros((n, 4, 4))  # T @ R @ S
    m[:, :3, :3] = rot * values("scale")[:, None, :]
    if not rig.connected[bone]:
        m[:, :3, 3] = values("location")
    m[:, 3, 3] = 1
    return m


INHERIT_SCALE = ("FULL", "NONE", "NONE_LEGACY", "AVERAGE")  # the modes parent_transform() reproduces


def times(stack, m):
    """stack @ m for a stack of matrices (..., n, k) and one matrix m (k, j), as one product: numpy
    multiplies a stack by a matrix a matrix at a time, six times slower for 4,000 frames."""
    return (stack.reshape(-1, stack.shape[-1]) @ m).reshape(*stack.shape[:-1], m.shape[-1])


def _unit_columns(m):
    """The matrix with its rotation-scale columns normalised (its scale taken out), translation kept."""
    out = m.copy()
    out[..., :3, :3] /= np.linalg.norm(m[..., :3, :3], axis=-2, keepdims=True)
    return out


def parent_transform(rig, b, parent_pose):
    """(rotscale, loc) matrices that place bone b's basis, as Blender's
    BKE_bone_parent_transform_calc_from_matrices does for the inheritance settings Walker supports."""
    p = int(rig.parents[b])
    if p < 0:
        loc = rig.rest[b].copy()
        if not rig.local_location[b]:
            loc[:3, :3] = np.eye(3)
        return rig.rest[b], loc
    offs = np.linalg.inv(rig.rest[p]) @ rig.rest[b]
    mode = rig.inherit_scale[b]
    full = rig.inherit_rotation[b] and mode == "FULL"
    if full:
        rotscale = times(parent_pose, offs)
    else:
        if rig.inherit_rotation[b]:
            tmat = _unit_columns(parent_pose)  # the parent's rotation without its scale
        else:
            tmat = np.broadcast_to(rig.rest[p], parent_pose.shape).copy()
            if mode == "FULL":
                tmat[..., :3, :3] *= np.linalg.norm(parent_pose[..., :3, :3], axis=-2)[..., None, :]
        if mode == "AVERAGE":
            tmat[..., :3, :3] *= np.cbrt(np.abs(np.linalg.det(parent_pose[..., :3, :3])))[..., None, None]
        rotscale = times(tmat, offs)
    if not rig.local_location[b]:
        loc = parent_pose.copy()  # the parent's orientation, at this bone's head
        loc[..., :, 3] = parent_pose @ offs[:, 3]
    elif not full:
        loc = times(parent_pose, offs)
    else:
        loc = rotscale
    return rotscale, loc


CHUNK = 8192  # frames whose matrices armature_matrices works out at a time


def armature_matrices(rig, layout, pose, bones, chunk=CHUNK):
    """{bone: (frames, 4, 4) pose matrix in armature space} for `bones` and their ancestors.

    A frame's matrices follow from its own pose alone, so long bakes are worked out `chunk` frames at
    a time into the result: the same numbers, without a dozen temporaries the size of the result.
    """
    chain = rig.chain(bones)
    n = len(pose)
    if n <= chunk:
        return _chain_matrices(rig, layout, pose, chain)
    out = {b: np.empty((n, 4, 4)) for b in chain}
    for a in range(0, n, chunk):
        for b, m in _chain_matrices(rig, layout, pose[a : a + chunk], chain).items():
            out[b][a : a + chunk] = m
    return out


def _chain_matrices(rig, layout, pose, chain):
    out = {}
    for b in chain:
        p = int(rig.parents[b])
        rotscale, loc = parent_transform(rig, b, out[p] if p >= 0 else None)
        basis = basis_matrices(rig, layout, pose, b)
        m = rotscale @ basis
        m[..., :3, 3] = (loc[..., :3, :3] @ basis[..., :3, 3:])[..., 0] + loc[..., :3, 3]
        out[b] = m
    return out


def bone_point(rig, mats, bone, end):
    """(frames, 3) armature-space position of a bone's head, its tail, or a point at an (x, y, z)
    offset from its head along its own axes (a sole point derived from the motion)."""
    m = mats[bone]
    if end == "head":
        return m[:, :3, 3].copy()
    if end == "tail":
        return m[:, :3, 3] + m[:, :3, 1] * rig.lengths[bone]
    return m[:, :3, 3] + m[:, :3, :3] @ np.asarray(end, dtype=float)
