"""Rigs whose bones follow controls through constraints (a rig Rigify generates): the walks as Blender
poses such a rig on a few hundred frames of their cycles, a constraint-free skeleton of the bones that
carry the feet standing in for the rig in the bake, and the controls worked out from where the bake
puts that skeleton (docs/method.md, "Rigs driven by controls")."""

from dataclasses import dataclass

import numpy as np

from .rotations import continuous, matrix_to_quat, quat_to_matrix, unit_columns

RIGID = ("location", "rotation_quaternion")  # the channels a sampled transform is given as
TIE = 1e-6  # how much more than the least a rival anchor's offset may vary and still tie (float32 poses)


@dataclass
class Drive:
    """What a rig preset's "drive" section says of one rig, its legs' modes read: the skeleton's bones,
    parents first; the controls placed from it as (control, skeleton bone, moves), `moves` False for a
    control set by its rotation alone; the prefixes of bones the bake never keys; the deform bones'
    prefix for the skeleton's; the bone that carries the travel with --root-motion bone."""

    preset: str
    skeleton: list
    placing: list
    modes: dict  # side -> "IK" | "FK"
    helpers: tuple
    deform: tuple  # (skeleton prefix, deform prefix)
    root: str


def sides(template, side):
    return template.replace("{side}", side)


def rigid(mats):
    """(..., 4, 4) matrices with the scale taken out of their rotation part, the translation kept."""
    out = np.array(mats, dtype=float)
    out[..., :3, :3] = unit_columns(out[..., :3, :3])
    return out


def locals_of(parents, rest, mats):
    """(n, B, 4, 4) the basis matrices that give bones with `rest` matrices and `parents` (indices, -1
    for none, parents first) the armature-space matrices `mats` (n, B, 4, 4), scale left out: every
    bone inheriting its parent's rotation, its location along its own rest axes (Walker's FK of such a
    skeleton gives the matrices back, fk.parent_transform)."""
    mats = rigid(mats)
    out = np.empty_like(mats)
    for b, p in enumerate(parents):
        frame = rest[b] if p < 0 else mats[:, p] @ rigid_inverse(rest[p]) @ rest[b]
        out[:, b] = rigid_inverse(frame) @ mats[:, b]
    return out


def rigid_channels(mats):
    """{"location": (n, 3), "rotation_quaternion": (n, 4)} of rigid matrices (n, 4, 4) over a cycle,
    each quaternion in the hemisphere of the one before."""
    return {"location": mats[:, :3, 3], "rotation_quaternion": continuous(matrix_to_quat(mats[:, :3, :3]))}


def rigid_matrices(location, quaternion):
    """(n, 4, 4) matrices of (n, 3) locations and (n, 4) quaternions."""
    m = np.zeros((len(location), 4, 4))
    m[:, :3, :3] = quat_to_matrix(quaternion / np.linalg.norm(quaternion, axis=1, keepdims=True))
    m[:, :3, 3] = location
    m[:, 3, 3] = 1.0
    return m


class CycleSampler:
    """Channels sampled at n + 1 evenly spaced frames from a walk's first frame to its last, given at
    any frames as read.CurveSampler gives F-curves: linear between the samples (exact on them; a
    cubic overshoots where a walk's keys turn sharply, as a foot leaving the ground does), around the
    cycle, with the channel's drift over the cycle (last minus first, a walk's travel) taken out
    first and put back after. Quaternions come back unit length."""

    def __init__(self, first, last, channels):
        """`channels`: {(bone, prop, index): (n + 1,) values}."""
        self.first, self.last, self.keys = first, last, list(channels)
        values = np.array([channels[k] for k in self.keys])  # (K, n + 1)
        self.n = values.shape[1] - 1
        self.drift = values[:, -1] - values[:, 0]
        self.residual = values[:, :-1] - self.drift[:, None] * np.arange(self.n) / self.n
        starts = {}
        for i, (bone, prop, index) in enumerate(self.keys):
            if prop == "rotation_quaternion" and index == 0:
                starts[(bone, prop)] = i
        self.quats = np.array([[starts[(b, p)] + j for j in range(4)] for b, p in starts], dtype=int).reshape(-1, 4)

    def __call__(self, times):
        u = (np.asarray(times, dtype=float) - self.first) / (self.last - self.first) * self.n
        i = np.floor(u).astype(int)
        a, b = self.residual[:, i % self.n], self.residual[:, (i + 1) % self.n]
        got = a + (b - a) * (u - i) + self.drift[:, None] * u / self.n
        if self.quats.size:
            q = got[self.quats]
            got[self.quats] = q / np.linalg.norm(q, axis=1, keepdims=True)
        return dict(zip(self.keys, got))


def rigid_inverse(m):
    """(..., 4, 4) inverses of rigid matrices: the rotation transposed, the translation turned back."""
    out = np.zeros_like(m)
    rt = np.swapaxes(m[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -(rt @ m[..., :3, 3:])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def offset_name(control, which):
    """The name the sampled offsets of a placing control go by in the pose layout: "D" from the control
    to the skeleton bone it places, "F" from its anchor to the frame its basis turns in."""
    return f"{control} {which}"


def anchor(frames, skeleton):
    """The index of the skeleton bone (or -1, the armature itself) that the frame `frames` (n, 4, 4) of a
    control's basis moves with most rigidly over every sampled pose, `skeleton` (n, B, 4, 4): the one
    whose offset to that frame varies least (a control's parent follows some bone of the rig's through
    its constraints; the first bone, or the armature, where several tie)."""
    candidates = np.concatenate([np.broadcast_to(np.eye(4), frames[:, None].shape), skeleton], axis=1)
    rel = rigid_inverse(candidates) @ frames[:, None]
    spread = np.abs(rel - rel.mean(axis=0)).max(axis=(0, 2, 3))
    return int(np.argmax(spread <= spread.min() + TIE)) - 1


def placed_bases(target, offset, frame):
    """(F, 4, 4) the basis matrices that put a control where the skeleton bone it places stands at
    `target` (F, 4, 4): its pose is target @ offset⁻¹ (`offset` from the control to the bone), and
    its basis that pose in the `frame` (F, 4, 4) its parent gives it (parent pose @ parent rest⁻¹ @
    rest)."""
    return rigid_inverse(frame) @ target @ rigid_inverse(offset)
