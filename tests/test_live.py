"""Live preview (`Object.walker.live`, issue 17): the rig posed on every frame change as its bake
would be, edits followed, nothing written, several rigs, bad input turning it off.

Each preview is measured against the bake of the same settings as Blender plays it (`frame_set` on
every frame of the bake, and a frame before and after it), never against Walker's own numbers.
"""

import bpy
import numpy as np
import pytest
from mathutils import Quaternion, Vector

import walker_addon
from walker_addon.ui import live

TOLERANCE = 1e-5  # metres between a pose bone as the preview poses it and as the bake plays it: float32


@pytest.fixture(scope="module")
def addon():
    walker_addon.register()
    yield
    walker_addon.unregister()


@pytest.fixture
def scene(addon, clean_bpy):
    return bpy.context.scene


def demo(rig="walker"):
    assert bpy.ops.walker.add_demo(rig=rig) == {"FINISHED"}
    return bpy.context.active_object


def bone_points(ob):
    """(bones, 2, 3) every pose bone's head and tail in the world, as Blender has posed the rig."""
    m = ob.matrix_world
    return np.array([[m @ pb.head, m @ pb.tail] for pb in ob.pose.bones])


def play(obs, frames):
    """{object name: (frames, bones, 2, 3)} each rig's bone points as Blender plays `frames`."""
    out = {ob.name: [] for ob in obs}
    for f in frames:
        bpy.context.scene.frame_set(int(f), subframe=f % 1)
        for ob in obs:
            out[ob.name].append(bone_points(ob))
    return {name: np.array(points) for name, points in out.items()}


def _assigned(ob):
    ad = ob.animation_data
    return None if ad is None else (ad.action, ad.action_slot)


def bake(ob):
    """Bake Walk on `ob` as the panel runs it; the frames to compare on: every baked one, one before
    and one after (the first and last pose hold), and a subframe."""
    bpy.context.view_layer.objects.active = ob
    assert bpy.ops.walker.bake() == {"FINISHED"}
    first, last = (int(f) for f in ob.animation_data.action.frame_range)
    return np.r_[first - 1, np.arange(first, last + 1), last + 1, first + 10.5]


def bake_frames(ob):
    return live._previews[ob.session_uid].course.frames


def test_the_demo_live_poses_every_frame_as_its_bake_and_writes_nothing(scene):
    """The rig's own Action (the flat walk) stays assigned while live, with its users, through no slot
    (hold_slot); live off gives the slot back."""
    ob = demo()
    own, slot = _assigned(ob)
    before, users = sorted(a.name for a in bpy.data.actions), own.users
    ob.walker.live = True
    frames = np.r_[bake_frames(ob)[0] - 1, bake_frames(ob), bake_frames(ob)[-1] + 1, bake_frames(ob)[0] + 10.5]
    shown = play([ob], frames)[ob.name]
    assert (sorted(a.name for a in bpy.data.actions), _assigned(ob), own.users) == (before, (own, None), users)
    assert ob.walker.live and not ob.walker.live_error
    ob.walker.live = False
    assert _assigned(ob) == (own, slot) and not ob.walker.live_slot
    assert np.array_equal(bake(ob), frames)
    played = play([ob], frames)[ob.name]
    assert np.abs(shown - played).max() < TOLERANCE


def test_the_rigify_metarig_live_poses_as_its_bake(scene):
    ob = demo("rigify-metarig")
    ob.walker.live = True
    frames = bake_frames(ob)[::7]
    shown = play([ob], frames)[ob.name]
    ob.walker.live = False
    bake(ob)
    assert np.abs(shown - play([ob], frames)[ob.name]).max() < TOLERANCE


def _move_path_point(path, dx, dy):
    point = path.data.splines[0].bezier_points[1]
    for attr in ("co", "handle_left", "handle_right"):
        getattr(point, attr).x += dx
        getattr(point, attr).y += dy


@pytest.mark.parametrize("update", [True, False], ids=["view layer updated", "frame change only"])
def test_a_path_edit_is_followed_and_equals_a_bake_after_it(scene, update):
    ob = demo()
    ob.walker.live = True
    scene.frame_set(20)
    frames = bake_frames(ob)[::5]
    old = play([ob], frames)[ob.name]
    _move_path_point(ob.walker.path, 0.6, -0.4)
    if update:
        bpy.context.view_layer.update()
    shown = play([ob], frames)[ob.name]
    assert np.abs(shown - old).max() > 0.1  # the walker follows the new path
    ob.walker.live = False
    bake(ob)
    assert np.abs(shown - play([ob], frames)[ob.name]).max() < TOLERANCE


def test_a_feet_setting_change_keeps_the_course_and_equals_its_bake(scene):
    ob = demo()
    ob.walker.live = True
    scene.frame_set(30)
    kept = live._previews[ob.session_uid].course
    ob.walker.foot_lock = False  # fires no depsgraph update: seen on the next frame change
    frames = bake_frames(ob)[::3]
    shown = play([ob], frames)[ob.name]
    assert live._previews[ob.session_uid].course is kept
    ob.walker.speed_mode = "FIXED"  # the course changes: planned anew
    scene.frame_set(31)
    assert live._previews[ob.session_uid].course is not kept
    ob.walker.speed_mode = "STRIDE"
    ob.walker.live = False
    bake(ob)
    assert np.abs(shown - play([ob], frames)[ob.name]).max() < TOLERANCE


def test_a_swing_clearance_change_keeps_the_course(scene):
    """The swing clearance is read in the feet stage alone: a change re-places the feet on the course kept."""
    ob = demo()
    ob.walker.live = True
    scene.frame_set(30)
    kept = live._previews[ob.session_uid].course
    ob.walker.swing_clearance = 0.1
    scene.frame_set(31)
    preview = live._previews[ob.session_uid]
    assert preview.inputs.settings.swing_clearance == pytest.approx(0.1) and preview.course is kept
    ob.walker.live = False


def test_a_walk_key_edit_is_followed(scene):
    ob = demo()
    ob.walker.live = True
    scene.frame_set(1)
    frames = bake_frames(ob)[::5]
    old = play([ob], frames)[ob.name]
    bag = ob.walker.flat.layers[0].strips[0].channelbags[0]
    fc = next(
        fc for fc in bag.fcurves if fc.data_path.endswith('["chest"].rotation_quaternion') and fc.array_index == 1
    )
    for k in fc.keyframe_points:
        k.co.y += 0.1
    fc.update()
    bpy.context.view_layer.update()
    shown = play([ob], frames)[ob.name]
    assert np.abs(shown - old).max() > 0.01
    ob.walker.live = False
    bake(ob)
    assert np.abs(shown - play([ob], frames)[ob.name]).max() < TOLERANCE


def test_a_new_rig_not_evaluated_yet_goes_live(scene):
    """A rig object a script makes for an armature and gives an Action, then sets live on before Blender
    has evaluated it (so it has no pose yet): its pose is built, its Action's slot held and given back
    (unassigning the slot of a rig with no pose crashes Blender 4.5 and 5.0)."""
    ob = demo()
    twin = bpy.data.objects.new("Twin", ob.data)
    scene.collection.objects.link(twin)
    twin.animation_data_create().action = ob.walker.flat
    twin.animation_data.action_slot = ob.walker.flat.slots[0]
    for name in ("flat", "uphill", "downhill", "cross_left_high", "cross_right_high", "terrain", "path"):
        setattr(twin.walker, name, getattr(ob.walker, name))
    slot = twin.animation_data.action_slot
    assert twin.pose is None and slot is not None
    twin.walker.live = True
    scene.frame_set(10)
    assert twin.walker.live, twin.walker.live_error
    assert twin.animation_data.action_slot is None
    twin.walker.live = False
    assert twin.animation_data.action_slot == slot


def test_live_off_gives_the_rig_its_own_animation_back(scene):
    ob = demo()
    own = ob.walker.uphill  # the rig plays an Action of its own
    ob.animation_data_create().action = own
    ob.location = (1.0, 2.0, 0.0)  # the object is not keyed by it: its own place comes back too
    frames = [1, 5, 12, 40]
    mine = play([ob], frames)[ob.name]
    ob.walker.live = True
    assert live.on_frame_change in bpy.app.handlers.frame_change_post
    shown = play([ob], frames)[ob.name]
    assert np.abs(shown - mine).max() > 0.1
    ob.walker.live = False
    assert live.on_frame_change not in bpy.app.handlers.frame_change_post
    assert live.on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post
    assert ob.animation_data.action == own
    assert np.abs(play([ob], frames)[ob.name] - mine).max() < 1e-6


def test_a_still_rig_gets_its_own_pose_back(scene):
    ob = demo()
    scene.frame_set(3)
    mine = bone_points(ob)
    ob.walker.live = True
    scene.frame_set(60)
    ob.walker.live = False
    scene.frame_set(3)
    assert np.abs(bone_points(ob) - mine).max() < 1e-6


def test_live_set_on_again_while_on_still_gives_the_rig_its_own_pose_back(scene):
    """Setting live on when it is on (a script, an override) runs its update again: the rig's own pose
    is still the one from before live, not the preview's."""
    ob = demo()
    scene.frame_set(3)
    mine = bone_points(ob)
    ob.walker.live = True
    scene.frame_set(60)
    ob.walker.live = True
    scene.frame_set(80)
    assert ob.walker.live, ob.walker.live_error
    ob.walker.live = False
    scene.frame_set(3)
    assert np.abs(bone_points(ob) - mine).max() < 1e-6


def test_two_live_rigs_on_one_terrain(scene):
    first = demo()
    second = demo()
    terrain, path = first.walker.terrain, second.walker.path
    path.location.y += 2.0  # beside the first rig's path, on the first rig's terrain
    bpy.data.objects.remove(second.walker.terrain)
    second.walker.terrain = terrain
    first.walker.live = second.walker.live = True
    frames = bake_frames(first)[::4]
    shown = play([first, second], frames)
    assert np.abs(shown[first.name] - shown[second.name]).max() > 1.0
    first.walker.live = second.walker.live = False
    bake(first)
    bake(second)
    played = play([first, second], frames)
    for ob in (first, second):
        assert np.abs(shown[ob.name] - played[ob.name]).max() < TOLERANCE


def test_bake_walk_while_live_writes_what_the_preview_shows(scene):
    ob = demo()
    ob.walker.live = True
    frames = np.r_[bake_frames(ob), bake_frames(ob)[0] + 3.25]
    shown = play([ob], frames)[ob.name]
    bake(ob)
    assert ob.walker.live and ob.animation_data.action.name == "Walker_walk"
    ob.walker.live = False
    assert np.abs(shown - play([ob], frames)[ob.name]).max() < TOLERANCE


def _delete_flat_walk(ob):
    bpy.data.actions.remove(ob.walker.flat)


def _empty_path(ob):
    ob.walker.path.data.splines.clear()
    bpy.context.view_layer.update()


def _remove_terrain(ob):
    bpy.data.objects.remove(ob.walker.terrain)


@pytest.mark.parametrize(
    "spoil, words",
    [
        (_delete_flat_walk, ["armature 'Walker' needs the flat walk for its live preview; set it in the Walker panel"]),
        (_empty_path, ["path 'Path' has no splines; draw a curve"]),
        (_remove_terrain, ["armature 'Walker' needs terrain for its live preview; set it in the Walker panel"]),
    ],
    ids=["flat walk deleted", "path emptied", "terrain removed"],
)
def test_bad_input_turns_live_off_saying_why(scene, capsys, spoil, words):
    ob = demo()
    ob.walker.live = True
    scene.frame_set(10)
    actions = sorted(a.name for a in bpy.data.actions)
    spoil(ob)
    scene.frame_set(11)  # raises nothing
    assert not ob.walker.live
    for word in words:
        assert word in ob.walker.live_error
    said = capsys.readouterr().out
    assert f"walker: live preview of armature 'Walker' is off: {ob.walker.live_error}\n" in said
    assert live.on_frame_change not in bpy.app.handlers.frame_change_post
    assert {a.name for a in bpy.data.actions} <= set(actions)  # nothing written
    ob.walker.live = True  # a second try: the reason stays until it goes on again
    assert not ob.walker.live and ob.walker.live_error


def test_a_saved_live_rig_is_live_again_when_the_file_is_opened(scene, tmp_path):
    ob = demo()
    ob.walker.live = True
    scene.frame_set(5)
    path = str(tmp_path / "live.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    assert live.on_frame_change not in bpy.app.handlers.frame_change_post
    bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
    ob = bpy.data.objects["Walker"]
    assert ob.walker.live and live.on_frame_change in bpy.app.handlers.frame_change_post
    frames = np.arange(1, 300, 9)
    shown = play([ob], frames)[ob.name]
    ob.walker.live = False
    bake(ob)
    assert np.abs(shown - play([ob], frames)[ob.name]).max() < TOLERANCE


def test_a_live_rig_is_saved_in_its_own_pose_and_gets_it_back_after_opening(scene, tmp_path):
    """The file holds the rig's own pose and place, not the preview's (a command-line bake of it reads
    them): opened again and live turned off, the rig is as it was before live went on."""
    ob = demo()
    scene.frame_set(3)
    mine, place, slot = bone_points(ob), tuple(ob.location), ob.animation_data.action_slot.identifier
    ob.walker.live = True
    scene.frame_set(60)
    shown = tuple(ob.location)
    path = str(tmp_path / "live.blend")
    saved = []
    bpy.app.handlers.save_post.insert(0, look := lambda *args: saved.append(ob.animation_data.action_slot.identifier))
    try:
        bpy.ops.wm.save_as_mainfile(filepath=path)
    finally:
        bpy.app.handlers.save_post.remove(look)
    assert saved == [slot]  # the file holds the rig's own slot
    assert tuple(ob.location) == shown != place and ob.animation_data.action_slot is None  # live again after
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
    ob = bpy.data.objects["Walker"]
    assert ob.walker.live and ob.animation_data.action_slot is None and ob.walker.live_slot == slot
    ob.walker.live = False
    assert ob.animation_data.action_slot.identifier == slot
    bpy.context.scene.frame_set(3)
    assert tuple(ob.location) == place
    assert np.abs(bone_points(ob) - mine).max() < 1e-6


def test_undo_of_a_path_edit_plans_the_path_as_it_was(scene):
    """Undo reloads the data (headless undo needs ed.undo_push() first): the plans made from the old
    objects are dropped, the live rig stays live and follows the path as undo put it back."""
    bpy.ops.ed.undo_push(message="Walker test start")
    assert bpy.ops.walker.add_demo("EXEC_DEFAULT", True) == {"FINISHED"}
    if not bpy.ops.ed.undo.poll():
        pytest.skip("headless undo: ed.undo.poll() is False after ed.undo_push() and an undoable operator")
    ob = bpy.context.active_object
    ob.walker.live = True
    bpy.ops.ed.undo_push(message="live on")
    _move_path_point(ob.walker.path, 0.6, -0.4)
    bpy.context.view_layer.update()
    bpy.ops.ed.undo_push(message="path moved")
    frames = np.arange(1, 400, 11)
    moved = play([ob], frames)[ob.name]
    assert bpy.ops.ed.undo() == {"FINISHED"}
    ob = bpy.data.objects["Walker"]  # undo reloads the data: old Python references are gone
    assert ob.walker.live and live.on_frame_change in bpy.app.handlers.frame_change_post
    ob.walker.foot_lock = False  # a plan that kept the old objects would re-place with them
    shown = play([ob], frames)[ob.name]
    assert ob.walker.live, ob.walker.live_error
    assert np.abs(shown - moved).max() > 0.1
    ob.walker.live = False
    bake(ob)
    assert np.abs(shown - play([ob], frames)[ob.name]).max() < TOLERANCE


def test_live_in_bone_mode_moves_the_root_bone_and_leaves_the_object_still_as_its_bake(scene):
    """--root-motion bone live: the root bone carries the travel as the bone-mode bake plays it, the
    armature object stays where it stands."""
    ob = demo()
    ob.walker.root_motion = "bone"
    standing = np.array(ob.matrix_world)
    ob.walker.live = True
    frames = np.r_[bake_frames(ob)[::3], bake_frames(ob)[0] + 10.5]
    shown, matrices = [], []
    for f in frames:
        scene.frame_set(int(f), subframe=f % 1)
        shown.append(bone_points(ob))
        matrices.append(np.array(ob.matrix_world))
    assert ob.walker.live, ob.walker.live_error
    assert np.abs(np.array(matrices) - standing).max() < 1e-6
    ob.walker.live = False
    bake(ob)
    assert np.abs(np.array(shown) - play([ob], frames)[ob.name]).max() < TOLERANCE


def _root_above_hips(ob):
    """A top-level 'root' bone at the rig's origin that the walks do not key, the hips hung from it."""
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    root = ob.data.edit_bones.new("root")
    root.head, root.tail = (0.0, 0.0, 0.0), (0.0, 0.3, 0.0)
    ob.data.edit_bones["hips"].parent = root
    bpy.ops.object.mode_set(mode="OBJECT")


def test_bake_walk_while_live_on_a_root_bone_the_walks_do_not_key(scene):
    """With --root-motion bone on a root bone of its own, the preview keys its travel on the root: the
    bake while live (and a plan made anew while live) must start from the root's own pose, not the
    preview's."""
    ob = demo()
    _root_above_hips(ob)
    ob.walker.root_motion = "bone"
    ob.walker.live = True
    frames = bake_frames(ob)[::4]
    shown = play([ob], frames)[ob.name]
    scene.frame_set(int(frames[-1]))  # the preview has the root far along the path
    ob.walker.speed_mode = "FIXED"  # planned anew while live (twice) ...
    scene.frame_set(int(frames[-2]))
    ob.walker.speed_mode = "STRIDE"
    again = play([ob], frames)[ob.name]
    assert ob.walker.live, ob.walker.live_error
    assert np.abs(again - shown).max() < TOLERANCE
    bake(ob)  # ... and baked while live
    ob.walker.live = False
    assert np.abs(shown - play([ob], frames)[ob.name]).max() < TOLERANCE


@pytest.mark.parametrize("own", ["no Action", "its own Action"])
def test_a_live_rig_is_posed_before_the_frame_is_evaluated(scene, own):
    """A live rig is posed before Blender evaluates the frame, so the frame's one evaluation poses it (a
    pose written after it costs Blender a second evaluation): a frame_change_post handler that runs
    before Walker's already sees the preview's pose, on every frame, a subframe and the frames before
    and after the bake, and that pose is its bake's. An Action of its own (the demo's flat walk) stays
    assigned through no slot, which would otherwise play over that pose."""
    ob = demo()
    if own == "no Action":
        ob.animation_data.action = None
    seen = []
    bpy.app.handlers.frame_change_post.append(look := lambda scene, depsgraph: seen.append(bone_points(ob)))
    try:
        ob.walker.live = True  # Walker's handlers come after `look`
        frames = np.r_[bake_frames(ob)[0] - 1, bake_frames(ob)[::3], bake_frames(ob)[-1] + 1, bake_frames(ob)[0] + 10.5]
        shown = play([ob], frames)[ob.name]
    finally:
        bpy.app.handlers.frame_change_post.remove(look)
    assert ob.walker.live, ob.walker.live_error
    assert np.abs(np.array(seen) - shown).max() < 1e-6
    ob.walker.live = False
    bake(ob)
    assert np.abs(shown - play([ob], frames)[ob.name]).max() < TOLERANCE


@pytest.mark.parametrize("own", ["none", "uphill", "none, over a keyed terrain"])
def test_an_action_a_script_assigns_while_live_is_followed_on_the_next_frame(scene, own):
    """A script that unassigns the rig's Action, or assigns another, and changes frame straight after
    (no view layer update between them): the next frame change re-plans inside Blender's frame
    change, on the depsgraph it was given (asking Blender for one there crashed 4.5 and 5.0), and the
    rig is posed as its bake. A terrain keyed in place keeps the verdict of the check that it is still
    (playing frames there to check it again crashed them too)."""
    ob = demo()
    if own.endswith("keyed terrain"):
        for f in (1, 50):
            ob.walker.terrain.keyframe_insert("location", frame=f)
    ob.walker.live = True
    frames = bake_frames(ob)[::7]
    play([ob], frames[:1])
    ob.animation_data.action = ob.walker.uphill if own == "uphill" else None
    shown = play([ob], frames)[ob.name]
    assert ob.walker.live, ob.walker.live_error
    ob.walker.live = False
    bake(ob)
    assert np.abs(shown - play([ob], frames)[ob.name]).max() < TOLERANCE


def _unkeyed_leaf(ob):
    """A bone 'prop' hung from the hips, which no walk keys."""
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    leaf = ob.data.edit_bones.new("prop")
    leaf.head, leaf.tail = ob.data.edit_bones["hips"].head, ob.data.edit_bones["hips"].head + Vector((0.0, 0.0, 0.2))
    leaf.parent = ob.data.edit_bones["hips"]
    bpy.ops.object.mode_set(mode="OBJECT")
    return ob.pose.bones["prop"]


def test_a_pose_given_while_live_to_a_bone_the_walks_do_not_key_is_kept(scene):
    """An animator posing a bone no walk keys while live (the view layer updated, as the UI does after an
    edit): the preview shows it on every frame after, the bake while live holds it, and it stays the
    rig's own when live goes off."""
    ob = demo()
    leaf = _unkeyed_leaf(ob)
    hips = np.array(ob.pose.bones["hips"].rotation_quaternion)  # keyed by the walks: the preview's, not its own
    ob.walker.live = True
    frames = bake_frames(ob)[::5]
    play([ob], frames[:1])
    turned = Quaternion((0.0, 0.0, 1.0), 0.5)
    leaf.rotation_quaternion = turned
    bpy.context.view_layer.update()
    shown = play([ob], frames)[ob.name]
    assert ob.walker.live, ob.walker.live_error
    assert np.abs(np.array(leaf.rotation_quaternion) - turned).max() < 1e-6
    bake(ob)
    assert np.abs(shown - play([ob], frames)[ob.name]).max() < TOLERANCE
    ob.walker.live = False
    assert np.abs(np.array(leaf.rotation_quaternion) - turned).max() < 1e-6
    assert np.abs(np.array(ob.pose.bones["hips"].rotation_quaternion) - hips).max() < 1e-6


def test_a_bone_added_while_live_is_planned_anew(scene):
    """A bone added to the rig while live (Edit Mode, as a rigger adds one): the next frame change plans
    anew, the rig posed as its bake, and live going off gives every bone that was there its own pose
    back (the rig's own pose is kept by bone)."""
    ob = demo()
    hips = np.array(ob.pose.bones["hips"].rotation_quaternion)
    ob.walker.live = True
    frames = bake_frames(ob)[::9]
    play([ob], frames[:1])
    _unkeyed_leaf(ob)
    shown = play([ob], frames)[ob.name]
    assert ob.walker.live, ob.walker.live_error
    ob.walker.live = False
    assert np.abs(np.array(ob.pose.bones["hips"].rotation_quaternion) - hips).max() < 1e-6
    bake(ob)
    assert np.abs(shown - play([ob], frames)[ob.name]).max() < TOLERANCE


def test_a_keyed_terrain_edited_while_live_turns_live_off_saying_to_check_it_again(scene):
    """Whether a keyed terrain stays still over the bake is checked by playing frames, which cannot be
    done inside a frame change: when its keys change while live, live goes off saying so, and on again
    it checks (and here refuses) the terrain."""
    ob = demo()
    terrain = ob.walker.terrain
    for f in (1, 50):
        terrain.keyframe_insert("location", frame=f)
    ob.walker.live = True
    play([ob], bake_frames(ob)[:2])
    assert ob.walker.live, ob.walker.live_error
    fc = next(c for c in terrain.animation_data.action.layers[0].strips[0].channelbags[0].fcurves if c.array_index == 2)
    fc.keyframe_points[1].co.y += 0.3  # it now rises over the bake
    fc.update()
    bpy.context.view_layer.update()
    play([ob], bake_frames(ob)[2:4])
    assert not ob.walker.live
    assert "turn Live Preview off and on again" in ob.walker.live_error
    ob.walker.live = True
    assert not ob.walker.live and "moves over the bake" in ob.walker.live_error
