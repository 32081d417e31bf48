"""Generated Rigify rigs: Rigify enabled for a call, a rig generated from a metarig, and walks keyed on
the metarig moved onto the generated rig's controls, the rig animators animate.

A generated rig's `ORG-` bones stand at rest exactly where the metarig's bones do, and its `DEF-`
bones follow them; its controls place the `ORG-` bones through constraints and drivers that Walker's
FK does not model, so the controls' values are found with Blender itself: on each frame of a walk,
each control is set (`PoseBone.matrix`) so that the `ORG-` bone it drives stands where the metarig's
bone does, controls nearer the root first and Blender re-evaluating the rig in between. Each leg is
keyed in IK (`IK_FK` 0 on `thigh_parent.L/R`, Rigify's default: `foot_ik` places the foot, `toe_ik`
turns the toe and `thigh_ik`'s Y rotation, the only one Rigify leaves it, turns the knee) or in FK
(`IK_FK` 1: `thigh_fk`, `shin_fk`, `foot_fk`, `toe_fk`); the body by `torso`, the spine's FK, `neck`
and `head`; the arms in FK (`IK_FK` 1 on `upper_arm_parent.L/R`)."""

from contextlib import contextmanager

import bpy
import numpy as np
from mathutils import Matrix

from . import actions, demo

# Each generated rig's control with the metarig bone whose ORG- twin it places, in groups set in
# order: a control's parents before it, each group evaluated by Blender before the next is set. The
# body's, then each leg's by its mode (IK_FK 0 or 1 on thigh_parent), per side (".L", ".R").
BODY = (
    (("torso", "spine"),),
    (("spine_fk.002", "spine.002"), ("spine_fk.003", "spine.003")),
    (),
    (
        ("neck", "spine.004"),
        ("head", "spine.006"),
        ("upper_arm_fk.L", "upper_arm.L"),
        ("upper_arm_fk.R", "upper_arm.R"),
    ),
    (("forearm_fk.L", "forearm.L"), ("forearm_fk.R", "forearm.R")),
)
LEGS = {
    "IK": ((("foot_ik", "foot"),), (), (("toe_ik", "toe"), ("thigh_ik", "thigh")), (), ()),
    "FK": ((), (("thigh_fk", "thigh"),), (("shin_fk", "shin"),), (("foot_fk", "foot"),), (("toe_fk", "toe"),)),
}
IK_FK = {"IK": 0.0, "FK": 1.0}  # Rigify's IK_FK of a limb in each mode
PLACING = ("torso", "foot_ik.L", "foot_ik.R")  # the controls keyed by location as well as rotation
KNEES = {"thigh_ik.L": "L", "thigh_ik.R": "R"}  # the IK controls that turn each knee, about their Y axis
CORRECTIONS = 2  # passes setting the controls again from where Blender put their ORG- bones


@contextmanager
def rigify_enabled():
    """Rigify enabled over the block, unless it already was, and nothing of it left registered after:
    its unregister leaves its load_post handler (versioning_5_0, Blender 5.0), which would run on every
    file opened."""
    import addon_utils

    if "rigify" in bpy.context.preferences.addons:
        yield
        return
    handlers = _handlers()
    addon_utils.enable("rigify", default_set=True)
    try:
        yield
    finally:
        addon_utils.disable("rigify", default_set=True)
        for name, funcs in _handlers().items():
            for func in funcs:
                if func not in handlers.get(name, ()):
                    getattr(bpy.app.handlers, name).remove(func)


def _handlers():
    """Every app handler list (bpy.app.handlers.load_post, ...) by name, with the functions it holds."""
    return {
        name: list(getattr(bpy.app.handlers, name))
        for name in dir(bpy.app.handlers)
        if isinstance(getattr(bpy.app.handlers, name), list)
    }


def generate(metarig):
    """The rig Rigify generates from `metarig` (Generate Rig), its arms in FK. The metarig is
    posed at rest for it: Rigify builds some DEF- bones' rest from the metarig's pose (a walk playing
    on it moves the legs' DEF- bones off their ORG- bones)."""
    demo.make_active(metarig)  # Generate Rig generates from the active metarig
    with _posed_at_rest(metarig), rigify_enabled():
        bpy.ops.pose.rigify_generate()
        rig = metarig.data.rigify_target_rig  # a property of Rigify's, gone once it is disabled
    set_modes(rig, "upper_arm_parent", {"L": "FK", "R": "FK"})
    return rig


def controls(legs):
    """The control groups, in the order they are set, for legs in the modes `legs` {"L": "IK" | "FK", ...}."""
    groups = [list(group) for group in BODY]
    for side, mode in legs.items():
        for group, leg in zip(groups, LEGS[mode]):
            group += [(f"{control}.{side}", f"{bone}.{side}") for control, bone in leg]
    return groups


def set_modes(rig, limb, modes):
    """Each side's `limb` (thigh_parent, upper_arm_parent) of `rig` in its mode (IK_FK) of `modes`."""
    for side, mode in modes.items():
        rig.pose.bones[f"{limb}.{side}"]["IK_FK"] = IK_FK[mode]
    rig.update_tag()  # the drivers read IK_FK only once the rig is evaluated again
    bpy.context.view_layer.update()


@contextmanager
def _posed_at_rest(ob):
    """`ob` playing no Action and posed at rest over the block, then as it was."""
    played = ob.animation_data.action if ob.animation_data else None
    slot = ob.animation_data.action_slot if played else None
    poses = {pb.name: pb.matrix_basis.copy() for pb in ob.pose.bones}
    if played:
        ob.animation_data.action = None
    for pb in ob.pose.bones:
        pb.matrix_basis = Matrix()
    try:
        yield
    finally:
        for pb in ob.pose.bones:
            pb.matrix_basis = poses[pb.name]
        if played:
            actions.assign(ob, played, slot)


def walks_on_controls(metarig, rig, walks, legs=None, suffix="", steps=1):
    """{role: Action} of `rig` (generated from `metarig`): each of the metarig's `walks` ({role:
    Action}) keyed on the rig's controls `steps` times a frame over its range (between keys, an IK
    leg interpolates its foot's location where the metarig interpolates the leg's rotations: more
    keys a frame keep the two walks the same between frames), with each leg in its mode of
    `legs` ({"L": "IK" | "FK", "R": ...}; IK by default), set on the rig too, so that as Blender plays it
    the rig's ORG- bones stand where the metarig's bones do. Each Action is named after the rig and the
    walk, with `suffix` after. The metarig is left playing what it played, the scene on its frame."""
    legs = legs or {"L": "IK", "R": "IK"}
    groups = controls(legs)
    played = metarig.animation_data.action if metarig.animation_data else None
    current = bpy.context.scene.frame_current
    rig.animation_data_create().action = None  # keep its drivers, which place the ORG- bones
    set_modes(rig, "thigh_parent", legs)
    out = {}
    try:
        for role, walk in walks.items():
            actions.assign(metarig, walk, actions.object_slot(walk, metarig) or walk.slots[0])
            first, last = (int(f) for f in walk.frame_range)
            times = first + np.arange((last - first) * steps + 1) / steps
            values = [_controls_on(metarig, rig, groups, t) for t in times]
            channels = [
                (bone, prop, i, np.array([v[(bone, prop)][i] for v in values]))
                for bone, prop in values[0]
                for i in range(len(values[0][(bone, prop)]))
            ]
            name = f"{rig.name}_{walk.name.removeprefix(metarig.name + '_')}{suffix}"
            out[role] = demo.cycle_action(rig, name, {"frame_start": first, "frame_end": last}, channels, steps)
    finally:
        if played is not None:
            actions.assign(metarig, played, actions.object_slot(played, metarig) or played.slots[0])
        for pb in rig.pose.bones:
            pb.matrix_basis = Matrix()
        bpy.context.scene.frame_set(current)
    return demo.assign_flat(rig, out)


def _controls_on(metarig, rig, groups, time):
    """{(control, prop): values} of the controls in `groups` (controls()) placing the rig's ORG- bones
    where the metarig's bones are at `time` (a frame, maybe between two)."""
    whole = int(np.floor(time))
    bpy.context.scene.frame_set(whole, subframe=float(time - whole))
    bpy.context.view_layer.update()
    want = {bone: metarig.pose.bones[bone].matrix.copy() for group in groups for _, bone in group}
    knees = {control: KNEES[control] for group in groups for control, _ in group if control in KNEES}
    want |= {f"shin.{side}": metarig.pose.bones[f"shin.{side}"].matrix.copy() for side in knees.values()}
    for pb in rig.pose.bones:
        pb.matrix_basis = Matrix()
    for group in groups:  # the first guess: each control turned from its rest as the metarig's bone is
        for control, bone in group:
            turn = want[bone] @ metarig.data.bones[bone].matrix_local.inverted()
            _set(rig, control, turn @ rig.data.bones[control].matrix_local)
        bpy.context.view_layer.update()
    for _ in range(CORRECTIONS):  # then each turned by what its ORG- bone still lacks
        for group in groups:
            for control, bone in group:
                if control not in PLACING and control not in KNEES:
                    pb = rig.pose.bones[control]
                    _set(rig, control, want[bone] @ rig.pose.bones[f"ORG-{bone}"].matrix.inverted() @ pb.matrix)
            bpy.context.view_layer.update()
        for control, side in knees.items():
            rig.pose.bones[control].rotation_euler.y += _knee_error(rig, want[f"shin.{side}"], side)
        bpy.context.view_layer.update()
    out = {}
    for group in groups:
        for control, _ in group:
            pb = rig.pose.bones[control]
            if control in KNEES:
                out[(control, "rotation_euler")] = (0.0, pb.rotation_euler.y, 0.0)
            else:
                out[(control, "rotation_quaternion")] = tuple(pb.rotation_quaternion)
            if control in PLACING:
                out[(control, "location")] = tuple(pb.location)
    return out


def _set(rig, control, matrix):
    """Pose `control` at the armature-space `matrix`: its rotation alone, unless it places a body part
    (PLACING), and its Y rotation alone where it turns a knee (KNEES)."""
    pb = rig.pose.bones[control]
    pb.matrix = matrix
    if control not in PLACING:
        pb.location = (0.0, 0.0, 0.0)
    if control in KNEES:
        pb.rotation_euler = (0.0, pb.rotation_euler.y, 0.0)


def _knee_error(rig, shin, side):
    """The angle to turn thigh_ik about its Y axis by so that the knee (ORG-shin's head) bends toward
    the metarig's knee (`shin`'s head), both taken square to the hip-ankle line."""
    thigh = rig.pose.bones[f"ORG-thigh.{side}"]
    hip, ankle = thigh.head, rig.pose.bones[f"ORG-foot.{side}"].head
    axis = (ankle - hip).normalized()
    have, want = rig.pose.bones[f"ORG-shin.{side}"].head - hip, shin.translation - hip
    have, want = have - axis * have.dot(axis), want - axis * want.dot(axis)
    turn = have.angle(want, 0.0) * (1.0 if have.cross(want).dot(axis) > 0 else -1.0)
    y_axis = rig.pose.bones[f"thigh_ik.{side}"].matrix.col[1].to_3d()
    return turn if y_axis.dot(axis) > 0 else -turn
