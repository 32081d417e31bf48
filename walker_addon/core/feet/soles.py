"""Sole points from the motion, for rigs with no bone on the ground under the heel and toes.

A motion-capture skeleton (BVH, Mixamo) has joints inside the foot: the ankle some centimetres over
the floor, the ball of the foot near it, and no heel. Its sole is found from the flat walk's stance:
the walk's ground is the height at which the planted foot's lowest joint rests (gait.rest_height,
which noise and a one-frame dip do not move), the heel is the point on that ground under the ankle and
the toe the point on it under the foot's front (the toe bone's tail where the rig has that point, else
its head, the ball), each fixed to its bone as an offset along the bone's axes.
"""

import re

import numpy as np

from ..fk import bone_point
from ..gait import rest_height

STANCE_SPEED = 0.1  # of the swing's fastest: a foot moving slower than this over the ground is in stance
FLAT_RISE = 0.01  # metres: a foot in stance lies flat while its ankle is within this of its resting height
# The importer first lifts a zero-length End Site's tail a tenth of a file unit, then gives the bone its
# parent's vector: the two differ by well under this fraction of the parent's length.
PARENT_LIKE = 0.02
END_NAME = re.compile(r"(?:[_ .-][Ee]nd|(?<=[a-z])End)$")  # FBX leaf markers: LeftToe_End, HeadTop_End, ToeEnd


def invented_tail(rig, bone):
    """Whether an importer made up the bone's tail: a leaf whose rest vector is its parent's (Blender's
    BVH importer gives a zero-length End Site its parent's length and direction), or a leaf named as
    an end marker (an FBX `*_End` bone, of which only the head is a real point)."""
    if bone in rig.parents:
        return False
    if END_NAME.search(rig.names[bone]):
        return True
    parent = int(rig.parents[bone])
    if parent < 0:
        return False
    own, theirs = rig.rest[bone][:3, 1] * rig.lengths[bone], rig.rest[parent][:3, 1] * rig.lengths[parent]
    return bool(np.linalg.norm(own - theirs) <= PARENT_LIKE * rig.lengths[parent])


def stance(ankle_forward):
    """(n, 2) bool: the phases where each foot is in stance, from its ankle's position along the walk's
    forward axis (n, 2) over one cycle (root travel included, if the walk has it): where it moves over
    the ground much slower than at its swing's fastest. The foot lies still on the ground for well over
    a quarter of a cycle, so the speed a quarter of the cycle is slower than is the ground's."""
    speed = np.gradient(ankle_forward, axis=0)
    over_ground = np.percentile(speed, 25, axis=0)
    return np.abs(speed - over_ground) < STANCE_SPEED * (speed.max(axis=0) - over_ground)


def soles(foot_mats, toe_mats, joints, up, forward):
    """The sole points of the flat walk's two feet.

    foot_mats, toe_mats: (n, 2, 4, 4) armature-space pose matrices of each foot's foot and toe bones over
    one cycle; joints: (n, 2, 3, 3) each foot's ankle, ball and front (the toe bone's tail where the rig
    has it, else the ball again); up, forward: (3,) the walk's up and forward in armature space, as
    long as the armature's scale, so that heights are in world units.
    Returns (heel, toe): heel (2, 3) offsets in the foot bones' frames and toe (2, 3) in the toe bones',
    of the points on each foot's ground (the height it rests at, gait.rest_height) under the ankle and
    under the front, as a median over the frames the foot lies flat in stance (NaN where it never does).
    """
    heights = joints @ up  # (n, 2, 3)
    in_stance = stance(joints[:, :, 0] @ forward)
    ground = rest_height(heights.min(axis=2), in_stance)
    ankle_h = heights[:, :, 0]
    flat = in_stance & (np.abs(ankle_h - rest_height(ankle_h, in_stance)) < FLAT_RISE)
    drop = (heights - ground[None, :, None]) / (up @ up)
    on_ground = joints - drop[..., None] * up  # each joint dropped onto its foot's ground
    heel = _local(foot_mats, on_ground[:, :, 0])
    toe = _local(toe_mats, on_ground[:, :, 2])
    return _median_per_foot(heel, flat), _median_per_foot(toe, flat)


def _local(mats, points):
    """Points (..., 3) as offsets from the origins of matrices (..., 4, 4) along their axes."""
    return np.linalg.solve(mats[..., :3, :3], (points - mats[..., :3, 3])[..., None])[..., 0]


def _median_per_foot(values, mask):
    """(2, 3): the median of values (n, 2, 3) over each foot's frames of mask (n, 2); NaN for a foot with none."""
    return np.stack(
        [np.median(values[mask[:, j], j], axis=0) if mask[:, j].any() else np.full(3, np.nan) for j in range(2)]
    )


ACROSS = 0.5  # |cos| under which a heel bone lies across the foot (square to its heel-toe line and to up)


def heel_corners(rig, contacts, up):
    """Per foot, (bone, end) of the heel's other corner, or None: the far end of the heel point's bone
    where that bone lies across the foot at rest, flat (Rigify's heel.02, its head the heel point); `up`
    is the world's up in armature space."""
    rest = rig.rest[:, None]  # the bones' rest matrices as one frame of FK
    out = []
    for heel, toe in (("left_heel", "left_toe"), ("right_heel", "right_toe")):
        bone, end = contacts[heel]
        if end not in ("head", "tail"):
            out.append(None)
            continue
        across = rig.rest[bone][:3, 1]
        along = bone_point(rig, rest, *contacts[toe])[0] - bone_point(rig, rest, bone, end)[0]
        cosines = np.abs([along @ across / max(np.linalg.norm(along), 1e-12), up @ across / np.linalg.norm(up)])
        out.append((bone, "tail" if end == "head" else "head") if (cosines < ACROSS).all() else None)
    return out
