"""The legs of a rig whose bone names no preset knows, found from its hierarchy and its walk.

Over one cycle of the flat walk, the feet are the lowest moving leaves. The legs are the branches
they hang from, parting under the deepest bone over all of them (the pelvis), each a chain of at
least three bones that goes down at rest. On each, the knee is the joint whose angle changes most
over the walk: the bone it heads is the shin, its parent the thigh, its child the foot (the bone from
the ankle), and the foot's child on the way to the leaf the toe (none where the foot is the leaf).
"""

import numpy as np

from ..rotations import unit
from .legs import Leg

LOW = 0.2  # of the rig's height: a moving leaf whose lowest point comes this near the lowest one's is a foot
MOVING = 0.02  # of the rig's height: a leaf whose head moves less than this about its root is no foot
LEG_BONES = 3  # a thigh, a shin and a foot
DOWN = 0.25  # of the rig's height: a leg's foot is at least this far under the top of its chain at rest


def find_chains(rig, mats, up, left):
    """The legs (core.feet.legs.Leg) found, left first (by their feet's rest position along `left`).

    mats: (n, B, 4, 4) every bone's armature-space pose matrix over one cycle of the flat walk; up,
    left: (3,) unit directions in armature space. Two legs are a biped's; any other count is for the
    caller to refuse.
    """
    heads = mats[..., :3, 3]
    lowest = (heads @ up).min(axis=0)
    size = np.ptp(rig.rest[:, :3, 3] @ up)
    parents = set(rig.parents.tolist())
    roots = [rig.chain([b])[0] for b in range(len(rig.names))]
    travel = np.linalg.norm(np.ptp(heads - heads[:, roots], axis=0), axis=-1)  # about its root: no root travel
    moving = [b for b in range(len(rig.names)) if b not in parents and travel[b] > MOVING * size]
    if not moving:
        return []
    floor = lowest[moving].min()
    feet = [b for b in moving if lowest[b] < floor + LOW * size]
    legs = [_leg(rig, mats, path, size, up) for path in _paths(rig, feet, lowest)]
    legs = [leg for leg in legs if leg is not None]
    return sorted(legs, key=lambda leg: -(rig.rest[leg.foot][:3, 3] @ left))


def _paths(rig, feet, lowest, top=0):
    """The chain of each leg holding `feet`, from `top` deep in their chains down to its lowest foot:
    the feet split into the branches their chains part into where each branch is long enough to be a
    leg (the pelvis parting into legs, not a foot into a heel and a toe)."""
    chains = {f: rig.chain([f]) for f in feet}  # parents first: the path from the root
    depth = len(set.intersection(*map(set, chains.values())))
    branches = {}
    for f in sorted(feet, key=lowest.__getitem__):
        if depth < len(chains[f]):
            branches.setdefault(chains[f][depth], []).append(f)
    if len(branches) > 1 and all(len(chains[fs[0]]) - depth >= LEG_BONES for fs in branches.values()):
        return [path for fs in branches.values() for path in _paths(rig, fs, lowest, depth)]
    return [chains[min(feet, key=lowest.__getitem__)][top:]]


def _leg(rig, mats, path, size, up):
    """The Leg on a chain (top first), or None where it is shorter than three bones or does not go down."""
    rest_heights = rig.rest[path, :3, 3] @ up
    if len(path) < LEG_BONES or rest_heights[0] - rest_heights[-1] < DOWN * size:
        return None
    knee = max(path[1:-1], key=lambda b: np.ptp(_bend(mats, int(rig.parents[b]), b)))
    i = path.index(knee)
    return Leg(path[i - 1], knee, path[i + 1], path[i + 2] if i + 2 < len(path) else None)


def _bend(mats, parent, bone):
    """(n,) the angle between a bone and its parent (their Y axes) over the walk."""
    a, b = unit(mats[:, parent, :3, 1]), unit(mats[:, bone, :3, 1])
    return np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0))


def chain_text(rig, leg):
    """'LeftHip > LeftKnee > LeftAnkle > LeftToe': a leg's bones by name, hip first."""
    return " > ".join(rig.names[b] for b in (leg.thigh, leg.shin, leg.foot, leg.toe) if b is not None)
