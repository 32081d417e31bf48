"""The Blender end of rigs driven by controls (core/driven.py): which preset drives a rig and in which
mode its legs are, the skeleton that stands in for it, and the walks as Blender itself poses the rig
on evenly spaced frames of their cycles."""

import numpy as np
from mathutils import Matrix

from ..core import names
from ..core.driven import Drive, sides
from ..core.errors import WalkerError
from ..core.fk import Rig
from ..core.pose import DEFAULTS, PROPS
from . import actions
from .write import _give_back, own_state, put_state

SIDES = ("L", "R")


def find_drive(ob):
    """The Drive of the first rig preset with a "drive" section whose bones this rig has, its legs'
    modes read from the rig's own switch; None for a rig no such preset names."""
    bones = ob.data.bones
    for preset in names.rig_presets():
        spec = preset.get("drive")
        if spec is None:
            continue
        wanted = [*spec["skeleton"], *(c for part in ("body", "IK", "FK") for c in _controls(spec, part))]
        wanted += [spec["switch"][0], spec["root"]]
        if all(sides(n, s) in bones for n in wanted for s in SIDES):
            modes = {s: _mode(ob, spec, s) for s in SIDES}
            placing = [(c, b, m) for c, b, m in _placing(spec, "body", "")]
            for s in SIDES:
                placing += _placing(spec, modes[s], s)
            skeleton = list(dict.fromkeys(sides(n, s) for n in spec["skeleton"] for s in SIDES))
            return Drive(
                preset["name"], skeleton, placing, modes, tuple(spec["helpers"]), tuple(spec["deform"]), spec["root"]
            )
    return None


def _controls(spec, part):
    return [c for kind in ("moves", "turns") for c, _ in spec[part].get(kind, ())]


def _placing(spec, part, side):
    """[(control, skeleton bone, moves)] of one part ("body", "IK", "FK") of a preset's drive section."""
    return [
        (sides(c, side), sides(b, side), kind == "moves")
        for kind in ("moves", "turns")
        for c, b in spec[part].get(kind, ())
    ]


def _mode(ob, spec, side):
    """ "IK" or "FK": the leg's mode as the rig's switch property sets it."""
    bone, prop = sides(spec["switch"][0], side), spec["switch"][1]
    value = ob.pose.bones[bone].get(prop)
    for mode, at in spec["modes"].items():
        if value is not None and abs(float(value) - at) < 1e-6:
            return mode
    wanted = " or ".join(f"{at:g} ({mode})" for mode, at in spec["modes"].items())
    raise WalkerError(
        f"armature '{ob.name}': its {side} leg's {prop} on '{bone}' is {value}, between its modes; set it "
        f"to {wanted}: Walker bakes each leg in one mode"
    )


def skeleton_rig(ob, skeleton):
    """The fk.Rig of the skeleton's bones (parents first), each hanging from its nearest ancestor among
    them (a top-level bone where there is none), unconnected, inheriting its parent's rotation and
    scale, its location along its own axes and its rotation in quaternions: the plain hierarchy whose
    channels locals_of works out."""
    bones = [ob.data.bones[n] for n in skeleton]
    index = {n: i for i, n in enumerate(skeleton)}

    def parent(b):
        b = b.parent
        while b is not None and b.name not in index:
            b = b.parent
        return -1 if b is None else index[b.name]

    n = len(bones)
    return Rig(
        names=list(skeleton),
        parents=np.array([parent(b) for b in bones], dtype=int),
        rest=np.array([np.array(b.matrix_local) for b in bones]).reshape(-1, 4, 4),
        lengths=np.array([b.length for b in bones]),
        connected=np.zeros(n, dtype=bool),
        inherit_rotation=np.ones(n, dtype=bool),
        inherit_scale=["FULL"] * n,
        local_location=np.ones(n, dtype=bool),
        modes=["QUATERNION"] * n,
        current={p: np.tile(DEFAULTS[p], (n, 1)) for p in PROPS},
    )


SAMPLES_PER_FRAME = 4  # poses a frame of a walk: between them the skeleton's channels are interpolated


def sample_times(first, last):
    """The n + 1 frames a walk is posed on, first to last, SAMPLES_PER_FRAME a frame."""
    return np.linspace(first, last, max(8, int(round(SAMPLES_PER_FRAME * (last - first)))) + 1)


def posed(ob, walks, ranges, bones, scene, at_rest=()):
    """{role: (n + 1, len(bones), 4, 4)} the armature-space matrices Blender gives pose bones `bones`
    with each walk of `walks` ({role: Action}) playing, on the sample_times of its range (`ranges`
    {role: (first, last)}), the pose bones `at_rest` (which no walk keys) at rest. The armature plays
    its own Action again after, in its own pose, the scene on its frame."""
    ad = ob.animation_data
    before, state = (ad.action, ad.action_slot) if ad else None, own_state(ob)
    current = scene.frame_current, scene.frame_subframe
    at = np.array([ob.pose.bones.find(b) for b in bones])
    flat = np.empty(len(ob.pose.bones) * 16, dtype=np.float32)
    out = {}
    try:
        for name in at_rest:
            ob.pose.bones[name].matrix_basis = Matrix()
        for role, walk in walks.items():
            slot = actions.object_slot(walk, ob)
            actions.assign(ob, walk, slot or walk.slots[0])
            got = []
            for t in sample_times(*ranges[role]):
                whole = int(np.floor(t))
                scene.frame_set(whole, subframe=float(t - whole))
                ob.pose.bones.foreach_get("matrix", flat)
                got.append(flat.reshape(-1, 4, 4)[at].transpose(0, 2, 1))  # Blender's are column-major
            out[role] = np.array(got, dtype=float)
    finally:
        _give_back(ob, before)
        put_state(ob, state)
        scene.frame_set(current[0], subframe=current[1])
    return out
