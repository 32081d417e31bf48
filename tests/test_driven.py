"""A generated Rigify rig baked through its controls beyond the plain bake (tests/test_rigify.py): the
travel on its root control, --simplify, the live preview, and what it refuses (a leg between IK and FK,
a generated rig no preset drives), each refusal leaving the rig and the file as they were."""

import bpy
import numpy as np
import pytest
from builders import written
from evaluate import gaps

import walker_addon
from walker_addon.blender import actions, retarget, rigify
from walker_addon.core.errors import WalkerError
from walker_addon.pipeline.bake import bake
from walker_addon.pipeline.settings import Settings
from walker_addon.ui import live

# the sole's points on the bones the mesh follows, as evaluate.gaps takes them, four at a time: the heel's
# corners (the rig has no DEF- heel: ORG-heel.02's ends), the ball and the toe tip
SOLE = [
    {f"{side}_heel": f"ORG-heel.02.{s}:{heel}", f"{side}_toe": f"DEF-toe.{s}:{toe}"}
    for heel, toe in (("head", "tail"), ("tail", "head"))
    for side, s in (("left", "L"), ("right", "R"))
]
SOLE = [SOLE[0] | SOLE[1], SOLE[2] | SOLE[3]]


@pytest.fixture(scope="module")
def generated():
    """The metarig demo, the rig Rigify generates from it, and the demo walks keyed on its controls
    (legs in IK), with the generated rig's Walker settings set as the panel would have them."""
    walker_addon.register()
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    built = retarget.build_demo(bpy.context.scene, "rigify-metarig")
    built["rig"] = rig = rigify.generate(built["armature"])
    built["rig_walks"] = rigify.walks_on_controls(built["armature"], rig, built["walks"])
    st = rig.walker
    st.terrain, st.path = built["terrain"], built["path"]
    for role, walk in built["rig_walks"].items():
        setattr(st, role, walk)
    yield built
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    walker_addon.unregister()


def _keyed_bones(action):
    bag = actions.channelbag(action, action.slots[0])
    return {fc.data_path.split('"')[1] for fc in bag.fcurves if fc.data_path.startswith("pose.bones")}


def _object_keyed(action):
    bag = actions.channelbag(action, action.slots[0])
    return {fc.data_path for fc in bag.fcurves if not fc.data_path.startswith("pose.bones")}


def _sole_heights(rig, terrain, frames):
    """(F, 8) each sole point's height over the terrain as Blender plays `frames`."""
    return np.concatenate([gaps(rig, terrain, points, frames) for points in SOLE], axis=1)


def _sole_points(rig):
    """(8, 3) the sole's points in the world as Blender has posed the rig."""
    out = []
    for points in SOLE:
        for spec in points.values():
            bone, _, end = spec.rpartition(":")
            out.append(list(rig.matrix_world @ getattr(rig.pose.bones[bone], end)))
    return out


def test_the_travel_rides_on_the_root_control_with_root_motion_bone(generated):
    """--root-motion bone: the object stays where it stands and Rigify's `root` control carries the walk
    along the path; as Blender plays every frame the soles stay out of the ground and each foot in
    stance stands on it."""
    rig, terrain = generated["rig"], generated["terrain"]
    standing = rig.matrix_world.copy()
    result = bake(rig, terrain, generated["path"], generated["rig_walks"], Settings(root_motion="bone", replace=True))
    action = result.action
    assert not _object_keyed(action)
    assert "root" in _keyed_bones(action)
    first, last = (int(f) for f in action.frame_range)
    frames = np.arange(first, last + 1)
    heights = _sole_heights(rig, terrain, frames)
    assert heights.min() > -0.002, f"{heights.min() * 1000:.2f} mm under the ground"
    ends = []
    for f in (first, last):
        bpy.context.scene.frame_set(f)
        assert rig.matrix_world == standing
        ends.append(rig.matrix_world @ rig.pose.bones["root"].head)
    assert (ends[1] - ends[0]).length > 10  # the demo course winds 27 m from end to end 12.9 m apart


def test_simplified_keys_are_checked_on_every_frame_and_refused_leaving_the_rig_as_it_was(generated):
    """--simplify on a driven rig: only Blender shows where the simplified controls put the feet, so the
    playback check plays every frame; at 1 mm of channel tolerance the legs' IK puts a contact point
    2.8 mm off, so the bake is refused, nothing written and the armature where it stood, posed as it
    was (the check's last frame put it on the path's start)."""
    rig = generated["rig"]
    rig.location = (0.5, -0.25, 0.0)
    bpy.context.view_layer.update()
    before, where = written(), rig.matrix_world.copy()
    assigned = rig.animation_data.action
    with pytest.raises(WalkerError) as e:
        bake(
            rig, generated["terrain"], generated["path"], generated["rig_walks"], Settings(simplify=0.001, replace=True)
        )
    assert "--simplify 0.001 may put it there: lower it or leave it out" in str(e.value)
    assert "nothing was written" in str(e.value)
    assert written() == before and rig.animation_data.action == assigned
    bpy.context.view_layer.update()
    assert rig.matrix_world == where
    looser = bake(
        rig, generated["terrain"], generated["path"], generated["rig_walks"], Settings(simplify=0.0001, replace=True)
    )
    playback = looser.report["summary"]["playback"]
    assert playback["verify"] == "all" and playback["frames_checked"] == looser.report["summary"]["frames"]
    rig.location = (0.0, 0.0, 0.0)


def test_the_live_preview_of_a_generated_rig_poses_it_as_its_bake(generated):
    """Live preview on the generated rig: its controls posed on each frame change as the bake keys them,
    the deform feet where the bake puts them, and a frame change does not plan anew (its armature's
    drivers update it on every frame). Live goes on and the bake is made on frame 1, the rig playing
    the Action it has there (a bake before, whose place the test before set aside by hand): live holds
    that Action's slot and gives it back, and a bake reads the rig where it stands, at float32's
    precision (its place moves the bake's by up to 0.07 mm)."""
    rig, scene = generated["rig"], bpy.context.scene
    scene.frame_set(1)
    rig.walker.live = True
    try:
        scene.frame_set(3)
        assert rig.walker.live and not rig.walker.live_error
        preview = live._previews[rig.session_uid]
        frames = preview.course.frames[::11]
        shown = []
        for f in frames:
            scene.frame_set(int(f))
            shown.append(_sole_points(rig))
        assert live._previews[rig.session_uid] is preview
    finally:
        rig.walker.live = False
    scene.frame_set(1)
    bake(rig, generated["terrain"], generated["path"], generated["rig_walks"], Settings(replace=True))
    played = []
    for f in frames:
        scene.frame_set(int(f))
        played.append(_sole_points(rig))
    assert np.abs(np.array(shown) - np.array(played)).max() < 1e-5


def test_a_leg_between_ik_and_fk_is_refused(generated):
    rig = generated["rig"]
    before = written()
    rig.pose.bones["thigh_parent.R"]["IK_FK"] = 0.5
    try:
        with pytest.raises(WalkerError) as e:
            bake(rig, generated["terrain"], generated["path"], generated["rig_walks"], Settings(replace=True))
    finally:
        rig.pose.bones["thigh_parent.R"]["IK_FK"] = 0.0
    assert str(e.value) == (
        "armature 'rig': its R leg's IK_FK on 'thigh_parent.R' is 0.5, between its modes; set it to 0 (IK) "
        "or 1 (FK): Walker bakes each leg in one mode"
    )
    assert written() == before


def test_a_generated_rig_no_preset_drives_is_refused(generated):
    """A rig Rigify generated whose bones the preset does not name (a control renamed, as an older or
    customised Rigify names them) is refused by name, saying what to do."""
    rig = generated["rig"]
    before = written()
    rig.pose.bones["foot_ik.L"].name = "foot_ik_custom.L"
    try:
        with pytest.raises(WalkerError) as e:
            bake(rig, generated["terrain"], generated["path"], generated["rig_walks"], Settings(replace=True))
    finally:
        rig.pose.bones["foot_ik_custom.L"].name = "foot_ik.L"
    assert str(e.value) == (
        "armature 'rig' is a rig Rigify generated, but it lacks bones the 'Rigify generated' rig preset drives "
        "it by (its controls foot_ik, thigh_fk, torso and its ORG- leg bones); generate it again with this "
        "Blender's Rigify, or write a rig preset for it (presets/rigs/README.md)"
    )
    assert written() == before


def test_keys_on_helper_bones_are_ignored_and_the_bake_keys_only_controls(generated):
    """What a walk keys on ORG-, MCH- and DEF- bones (the preset's helpers: their constraints place them)
    is left out: the bake keys the controls the walks key, the placing controls and the root, no helper."""
    rig, flat = generated["rig"], generated["rig_walks"]["flat"]
    bag = actions.channelbag(flat, actions.object_slot(flat, rig))
    added = [bag.fcurves.new(f'pose.bones["{bone}"].location', index=0) for bone in ("ORG-spine", "DEF-foot.L")]
    for fc in added:
        fc.keyframe_points.insert(1, 0.05)
        fc.keyframe_points.insert(26, 0.05)
    try:
        result = bake(rig, generated["terrain"], generated["path"], generated["rig_walks"], Settings(replace=True))
    finally:
        for fc in added:
            bag.fcurves.remove(fc)
    keyed = _keyed_bones(result.action)
    walks = set().union(*(_keyed_bones(w) for w in generated["rig_walks"].values()))
    assert not [b for b in keyed if b.startswith(("ORG-", "MCH-", "DEF-"))]
    assert keyed == walks | {"root"}
