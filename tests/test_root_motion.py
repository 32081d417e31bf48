"""--root-motion bone: the travel and turning along the path keyed on the rig's one top-level bone, the
armature object left where it stands, and the world motion the object's keys give, frame for frame."""

import math
import os
import subprocess
import sys

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import gaps

import walker_addon
from walker_addon.blender import actions
from walker_addon.core.errors import WalkerError
from walker_addon.pipeline import Settings, bake, history

CLI = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scripts", "bake_cli.py")
POINTS = ("hips:head", "foot.L:head", "foot.R:head", "toe.L:head", "toe.R:head", "head:tail")
FRAME_END = 200  # over the demo's first hill and through its first bend
DEMO_CONTACTS = {
    "left_heel": "heel.L:head",
    "left_toe": "toe.L:tail",
    "right_heel": "heel.R:head",
    "right_toe": "toe.R:tail",
}


def _played(ob, frames):
    """(F, len(POINTS), 3) the points in the world as Blender plays each frame, and (F, 4, 4) the object's
    world matrix."""
    points, matrices = np.empty((len(frames), len(POINTS), 3)), np.empty((len(frames), 4, 4))
    for i, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        for j, point in enumerate(POINTS):
            bone, end = point.split(":")
            points[i, j] = ob.matrix_world @ getattr(ob.pose.bones[bone], end)
        matrices[i] = np.array(ob.matrix_world)
    return points, matrices


def _bake(root_motion, mode, **settings):
    """The demo (its hips in rotation `mode`) with the armature moved, turned and scaled off the path's
    start, baked; (the rig, the bake's frames, the Result, the terrain)."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    built = B.demo_course({} if mode == "QUATERNION" else {"hips": mode})  # the demo's own hips: quaternions
    ob = built["armature"]
    ob.location, ob.rotation_euler, ob.scale = (1.5, -2.0, 0.25), (0.0, 0.0, math.radians(40)), (1.1, 1.1, 1.1)
    result = bake(
        ob,
        built["terrain"],
        built["path"],
        built["walks"],
        Settings(frame_end=FRAME_END, root_motion=root_motion, **settings),
    )
    f0, f1 = result.report["summary"]["frame_range"]
    return ob, np.arange(f0, f1 + 1), result, built["terrain"]


@pytest.mark.parametrize("mode", ["QUATERNION", "XYZ", "AXIS_ANGLE"])
def test_the_root_bone_carries_the_travel_and_the_world_motion_is_the_objects(clean_bpy, mode):
    """Played on every frame, the bone mode's hips, ankles, balls and head are within 0.5 mm of where the
    object mode's bake puts them, while the armature object stays where it stood before the bake; its
    Action keys no object channel and the hips' location and rotation. (The object's location, heading
    and scale all enter the root's keys: one left out would move the walker by decimetres.)"""
    ob, frames, _, _ = _bake("object", mode)
    by_object, _ = _played(ob, frames)
    ob, frames, result, _ = _bake("bone", mode)
    standing = np.array(ob.matrix_world)
    by_bone, matrices = _played(ob, frames)
    apart = np.linalg.norm(by_bone - by_object, axis=2).max()
    print(f"\n--root-motion bone, hips in {mode}: {apart * 1000:.4f} mm from the object mode's bake")
    assert apart < 0.0005
    assert np.abs(matrices - standing).max() < 1e-6
    assert np.linalg.norm(standing[:3, 3] - [1.5, -2.0, 0.25]) < 1e-6
    paths = {fc.data_path for fc in actions.channelbag(result.action, ob.animation_data.action_slot).fcurves}
    rotation = {"QUATERNION": "rotation_quaternion", "AXIS_ANGLE": "rotation_axis_angle"}.get(mode, "rotation_euler")
    assert {'pose.bones["hips"].location', f'pose.bones["hips"].{rotation}'} <= paths
    assert not [p for p in paths if not p.startswith("pose.bones")]
    assert np.ptp(by_bone[:, 0, :2], axis=0).max() > 3.0  # it walked


def test_simplified_keys_on_the_root_bone_are_modelled_and_play_on_the_ground(clean_bpy):
    """--simplify's refusal models the simplified keys on the root bone: a model that missed where the
    bone carries the walker would put the points metres off and refuse the bake. Played on every frame,
    the lowest contact point is on the ground."""
    ob, frames, result, terrain = _bake("bone", "QUATERNION", simplify=0.00005)
    assert result.report["summary"]["simplify"]["keys"] < result.report["summary"]["simplify"]["dense_keys"]
    lowest = gaps(ob, terrain, DEMO_CONTACTS, frames).min(axis=1)
    assert np.abs(lowest).max() < 1e-3


def _second_top_bone(ob, name="ik_target.L"):
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    bone = ob.data.edit_bones.new(name)
    bone.head, bone.tail = (0.3, 0.0, 0.0), (0.3, 0.0, 0.1)
    bpy.ops.object.mode_set(mode="OBJECT")


def test_a_rig_with_several_top_level_bones_is_refused_for_root_bone_motion(clean_bpy):
    built = B.demo_course()
    ob = built["armature"]
    _second_top_bone(ob)
    before = B.written()
    with pytest.raises(WalkerError) as refused:
        bake(ob, built["terrain"], built["path"], built["walks"], Settings(frame_end=50, root_motion="bone"))
    assert str(refused.value) == (
        "armature 'Walker' has 2 top-level bones (hips, ik_target.L), and --root-motion bone keys the travel on "
        "the one bone all others hang from; parent them to a single root bone, or pass --root-motion object"
    )
    assert B.written() == before


def test_the_command_line_refuses_several_top_level_bones_writing_nothing(clean_bpy, tmp_path):
    built = B.demo_course()
    _second_top_bone(built["armature"])
    source, out = str(tmp_path / "in.blend"), tmp_path / "out.blend"
    bpy.ops.wm.save_as_mainfile(filepath=source)
    run = subprocess.run(
        [
            sys.executable,
            CLI,
            "--blend",
            source,
            "--root-motion",
            "bone",
            "--out",
            str(out),
            "--export",
            str(tmp_path / "a.glb"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 2
    assert run.stderr.strip().splitlines()[-1] == (
        "walker: error: armature 'Walker' has 2 top-level bones (hips, ik_target.L), and --root-motion bone keys "
        "the travel on the one bone all others hang from; parent them to a single root bone, or pass "
        "--root-motion object"
    )
    assert sorted(os.listdir(tmp_path)) == ["in.blend"]


def test_the_armatures_saved_setting_gives_root_bone_motion(clean_bpy):
    """The panel's Root Motion setting, saved on the armature, is the bake's (history.bake_settings)."""
    walker_addon.register_settings()
    try:
        ob = B.rig()
        assert history.bake_settings(ob.walker).root_motion == "object"
        ob.walker.root_motion = "bone"
        assert history.bake_settings(ob.walker).root_motion == "bone"
    finally:
        walker_addon.unregister_settings()


def test_root_motion_must_be_object_or_bone(clean_bpy):
    built = B.demo_course()
    before = B.written()
    with pytest.raises(WalkerError, match=r"^--root-motion 'hips' must be one of object, bone$"):
        bake(built["armature"], built["terrain"], built["path"], built["walks"], Settings(root_motion="hips"))
    assert B.written() == before
