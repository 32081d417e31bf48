"""A bake adds one Action and changes nothing it was given."""

import bpy
import builders as B
import numpy as np
from evaluate import keys

from walker_addon.blender import actions
from walker_addon.pipeline import Settings, bake


def snapshot(action):
    return keys(action, props=("co", "handle_left")), tuple(action.frame_range), action.name


def test_base_actions_and_scene_are_left_as_they_were(clean_bpy):
    ob = B.rig()
    walks = B.five_walks(ob)
    terrain, path = B.bumpy(), B.line(length=6.0)
    ob.animation_data_create().action = walks["flat"]
    ob.animation_data.action_slot = walks["flat"].slots[0]
    walks["flat"].use_fake_user = False
    before = {r: snapshot(a) for r, a in walks.items()}
    meshes = {m.name: len(m.vertices) for m in bpy.data.meshes}
    objects = sorted(bpy.data.objects.keys())
    result = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    for role, action in walks.items():
        after = snapshot(action)
        assert after[1:] == before[role][1:]
        assert after[0].keys() == before[role][0].keys()
        for key, values in before[role][0].items():
            assert np.array_equal(after[0][key], values), (role, key)
    assert sorted(bpy.data.objects.keys()) == objects
    assert {m.name: len(m.vertices) for m in bpy.data.meshes} == meshes
    assert sorted(a.name for a in bpy.data.actions) == sorted([*(a.name for a in walks.values()), "Rig_walk"])
    assert ob.animation_data.action == result.action
    # The flat walk lost its only user to the bake; it is kept for saving rather than dropped.
    assert walks["flat"].use_fake_user


def test_every_frame_keyed_in_bulk(clean_bpy):
    ob = B.rig()
    walks = B.five_walks(ob)
    result = bake(ob, B.plane(), B.line(length=4.0), walks, Settings(contacts=B.CONTACTS))
    n = result.report["summary"]["frames"]
    bag = actions.channelbag(result.action, result.action.slots[0])
    paths = {(fc.data_path, fc.array_index) for fc in bag.fcurves}
    assert {("location", i) for i in range(3)} | {("rotation_euler", i) for i in range(3)} <= paths
    assert ('pose.bones["foot.L"].location', 1) in paths and ('pose.bones["hips"].rotation_quaternion', 0) in paths
    for fc in bag.fcurves:
        frames = np.empty(2 * len(fc.keyframe_points))
        fc.keyframe_points.foreach_get("co", frames)
        assert np.array_equal(frames[0::2], np.arange(1, n + 1)), fc.data_path
        assert all(k.interpolation == "LINEAR" for k in fc.keyframe_points)
