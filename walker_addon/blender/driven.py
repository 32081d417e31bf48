"""The Blender end of rigs driven by controls (core/driven.py): which preset drives a rig and in which
mode its legs are, the skeleton that stands in for it, and the walks as Blender itself poses the rig
on evenly spaced frames of their cycles."""

import re

import bpy
import numpy as np
from mathutils import Matrix

from ..core import names
from ..core.driven import Drive, sides
from ..core.errors import WalkerError
from ..core.fk import Rig
from ..core.pose import DEFAULTS, PROPS
from . import actions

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
            placing = _placing(spec, "body", "")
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


SAMPLES_PER_FRAME = 2  # poses a frame of a walk (a frame_set of the rig each): interpolated between


def sample_times(first, last):
    """The n + 1 frames a walk is posed on, first to last, SAMPLES_PER_FRAME a frame."""
    return np.linspace(first, last, max(8, int(round(SAMPLES_PER_FRAME * (last - first)))) + 1)


def posed(ob, walks, ranges, bones, at_rest=()):
    """{role: (n + 1, len(bones), 4, 4)} the armature-space matrices Blender gives pose bones `bones`
    with each walk of `walks` ({role: Action}) playing, on the sample_times of its range (`ranges`
    {role: (first, last)}), the pose bones `at_rest` (which no walk keys) at rest: posed on a copy of
    the rig that holds only the bones those depend on, in a scene of its own (a frame of Rigify's
    706-bone rig costs 4-5 ms, of the 88 the feet and body depend on 0.7 ms), which is removed after;
    the rig itself, its Action and pose, and the scene's frame are never touched."""
    own, dup = _posing_copy(ob, bones)
    try:
        for name in at_rest:
            dup.pose.bones[name].matrix_basis = Matrix()
        at = np.array([dup.pose.bones.find(b) for b in bones])
        flat = np.empty(len(dup.pose.bones) * 16, dtype=np.float32)
        out = {}
        for role, walk in walks.items():
            actions.assign(dup, walk, actions.object_slot(walk, ob) or walk.slots[0])
            got = []
            for t in sample_times(*ranges[role]):
                whole = int(np.floor(t))
                own.frame_set(whole, subframe=float(t - whole))
                dup.pose.bones.foreach_get("matrix", flat)
                got.append(flat.reshape(-1, 4, 4)[at].transpose(0, 2, 1))  # Blender's are column-major
            out[role] = np.array(got, dtype=float)
    finally:
        arm = dup.data
        bpy.data.objects.remove(dup)
        bpy.data.armatures.remove(arm)
        bpy.data.scenes.remove(own)
    return out


_BONE = re.compile(r'pose\.bones\["((?:[^"\\]|\\.)*)"\]')
_DATA_BONE = re.compile(r'bones\["((?:[^"\\]|\\.)*)"\]')


def _targets(c):
    """(object, bone name) pairs a constraint reads."""
    out = [
        (getattr(c, "target", None), getattr(c, "subtarget", "")),
        (getattr(c, "pole_target", None), getattr(c, "pole_subtarget", "")),
    ]
    out += [(t.target, t.subtarget) for t in getattr(c, "targets", ())]
    return [(o, b) for o, b in out if o is not None]


def _needed(ob, bones):
    """The names of the bones `bones` depend on as Blender poses them: themselves, their parents and
    B-Bone handles, the bones their constraints target, and what the drivers on their channels and
    constraints read (bones, and bones' custom properties such as IK_FK), to closure."""
    drivers = {}
    for fc in ob.animation_data.drivers if ob.animation_data else ():
        m = _BONE.match(fc.data_path)
        if m:
            drivers.setdefault(m[1], []).append(fc.driver)
    pbs, out, todo = ob.pose.bones, set(), list(bones)
    while todo:
        name = todo.pop()
        if name in out:
            continue
        out.add(name)
        pb = pbs[name]
        deps = {pb.parent.name} if pb.parent else set()
        deps |= {b.name for b in (pb.bbone_custom_handle_start, pb.bbone_custom_handle_end) if b}
        deps |= {b for c in pb.constraints for o, b in _targets(c) if o == ob and b}
        for d in drivers.get(name, ()):
            for t in (t for v in d.variables for t in v.targets if t.id == ob):
                deps |= {t.bone_target} - {""} | set(_BONE.findall(t.data_path or ""))
        todo += [d for d in deps if d in pbs and d not in out]
    return out


def _posing_copy(ob, bones):
    """(scene, copy): a copy of `ob` and its armature in a scene of its own, reading itself where `ob`
    reads itself, with every bone but those `bones` depend on deleted, and their drivers."""
    keep = _needed(ob, bones)
    scene = bpy.data.scenes.new("Walker posing")
    dup = ob.copy()
    dup.data = ob.data.copy()
    scene.collection.objects.link(dup)
    for c in (c for pb in dup.pose.bones for c in pb.constraints):
        for attr in ("target", "pole_target"):
            if getattr(c, attr, None) == ob:
                setattr(c, attr, dup)
        for t in getattr(c, "targets", ()):
            if t.target == ob:
                t.target = dup
    for owner, pattern in ((dup, _BONE), (dup.data, _DATA_BONE)):  # the object's drivers, the armature's
        ad = owner.animation_data
        for fc in list(ad.drivers) if ad else ():
            m = pattern.match(fc.data_path)
            if m and m[1] not in keep:
                ad.drivers.remove(fc)
                continue
            for t in (t for v in fc.driver.variables for t in v.targets):
                t.id = {ob: dup, ob.data: dup.data}.get(t.id, t.id)
    layer = scene.view_layers[0]
    layer.objects.active = dup
    with bpy.context.temp_override(scene=scene, view_layer=layer, active_object=dup, object=dup):
        bpy.ops.object.mode_set(mode="EDIT")
        edit = dup.data.edit_bones
        for e in [e for e in edit if e.name not in keep]:
            edit.remove(e)
        bpy.ops.object.mode_set(mode="OBJECT")
    return scene, dup
