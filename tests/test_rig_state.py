"""The armature object's own state that Walker's model leaves out: refused before anything is written,
and what is allowed (muted, turned off, a uniform scale) baked and played right on every frame."""

import os
import subprocess
import sys

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import gaps

from walker_addon.blender import demo
from walker_addon.core.errors import WalkerError
from walker_addon.pipeline import Settings, bake

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
CONTACTS = demo.load_rig_preset()["contacts"]
FRAMES = 60
PLANTED_MM, UNDER_MM = 5.0, 5.0  # a planted foot's lowest point off the ground; any point under it


def demo_rig(name="Hero"):
    built = demo.build_demo(bpy.context.scene)
    built["armature"].name = name
    return built


def settings(**kw):
    return Settings(frame_end=FRAMES, **kw)


def refused(built, message):
    """Bake `built`; assert it is refused with `message` and that nothing was written."""
    ob = built["armature"]
    before, playing = B.written(), ob.animation_data.action
    with pytest.raises(WalkerError) as exc:
        bake(ob, built["terrain"], built["path"], built["walks"], settings())
    assert str(exc.value) == message
    assert B.written() == before and f"{ob.name}_walk" not in bpy.data.actions
    assert ob.animation_data.action == playing


def plays_right(built, name=None):
    """Bake `built` and play every frame of it: each planted foot's lowest point within PLANTED_MM of
    the terrain as Blender evaluates it, no contact point more than UNDER_MM under it."""
    ob, terrain = built["armature"], built["terrain"]
    result = bake(ob, terrain, built["path"], built["walks"], settings(action_name=name))
    frames = np.array([r["frame"] for r in result.report["frames"]])
    assert len(frames) == FRAMES and ob.animation_data.action == result.action
    planted = np.array([r["planted"] for r in result.report["frames"]])
    height = gaps(ob, terrain, CONTACTS, frames)
    lowest = height.reshape(FRAMES, 2, 2).min(axis=2)
    assert planted.sum() > FRAMES / 2  # the feet are planted on most frames: the check is not vacuous
    assert np.abs(lowest[planted]).max() * 1000 < PLANTED_MM
    assert -height.min() * 1000 < UNDER_MM
    return result


def test_object_constraints_are_refused_and_muted_ones_bake(clean_bpy):
    built = demo_rig()
    ob = built["armature"]
    holder = bpy.data.objects.new("Holder", None)
    bpy.context.scene.collection.objects.link(holder)
    holder.location = (0.0, 0.0, 0.5)
    child_of = ob.constraints.new("CHILD_OF")
    child_of.target = holder
    copy = ob.constraints.new("COPY_LOCATION")
    copy.target, copy.name = holder, "Follow"
    refused(
        built,
        "armature 'Hero' has object constraints (Child Of 'Child Of', Copy Location 'Follow') that move it "
        "as Blender plays the bake; apply, mute or remove them first",
    )
    child_of.mute = True
    refused(
        built,
        "armature 'Hero' has object constraints (Copy Location 'Follow') that move it as Blender plays "
        "the bake; apply, mute or remove them first",
    )
    copy.influence = 0.0
    plays_right(built)


def test_drivers_on_the_object_transform_are_refused_and_others_bake(clean_bpy):
    built = demo_rig()
    ob = built["armature"]
    for path, index in (("location", 2), ("delta_rotation_euler", 0)):
        ob.driver_add(path, index).driver.type = "AVERAGE"  # no variables: it drives the channel to 0
    refused(
        built,
        "armature 'Hero' has drivers on its transform (location[2], delta_rotation_euler[0]); Walker keys "
        "its location and rotation itself: remove or bake the drivers",
    )
    for fc in list(ob.animation_data.drivers):
        ob.animation_data.drivers.remove(fc)
    ob.driver_add("color", 0).driver.type = "AVERAGE"  # the viewport colour places nothing
    plays_right(built)


def _track(ob, name, action):
    track = ob.animation_data.nla_tracks.new()
    track.name = name
    track.strips.new(name, 1, action)
    return track


def test_nla_tracks_that_play_with_the_action_are_refused(clean_bpy):
    built = demo_rig()
    ob, walks = built["armature"], built["walks"]
    uphill = _track(ob, "Uphill", walks["uphill"])
    down = _track(ob, "Down", walks["downhill"])
    down.strips[0].mute = True  # a track whose only strip is muted plays nothing
    refused(
        built,
        "armature 'Hero' has NLA tracks (Uphill) that play with its Action as Blender plays the bake; "
        "mute the tracks or delete them first",
    )
    uphill.mute, down.is_solo = True, True
    refused(
        built,
        "armature 'Hero' has a solo NLA track (Down), so Blender plays it instead of the baked Action; "
        "turn its solo off first",
    )
    down.is_solo, uphill.mute = False, False
    ob.animation_data.action = None
    ob.animation_data.nla_tracks.active = uphill
    uphill.strips[0].select, down.strips[0].select = True, False
    ob.animation_data.use_tweak_mode = True
    refused(
        built,
        "armature 'Hero' is in NLA tweak mode, editing a strip of Action 'walk_uphill'; leave tweak mode "
        "(Tab in the NLA editor) first",
    )


def test_muted_nla_tracks_or_the_nla_turned_off_bake_right(clean_bpy):
    """Muted tracks leave the Action playing alone, at any influence and blend of the Action
    (Blender blends the Action by them only over a track that plays); so does the NLA turned off."""
    built = demo_rig()
    ob, walks = built["armature"], built["walks"]
    tracks = [_track(ob, "Uphill", walks["uphill"]), _track(ob, "Left", walks["cross_left_high"])]
    for track in tracks:
        track.mute = True
    ob.animation_data.action_influence = 0.5
    ob.animation_data.action_blend_type = "ADD"
    plays_right(built)
    for track in tracks:
        track.mute = False
    ob.animation_data.use_nla = False
    plays_right(built, "nla_off")


def test_the_rest_position_and_a_rig_disabled_in_viewports_are_refused(clean_bpy):
    """Rest Position, disabled in viewports, or in no collection the view layer evaluates: Blender does not
    play the bake. An armature only hidden (the eye) is still evaluated, and bakes."""
    built = demo_rig()
    ob = built["armature"]
    ob.data.pose_position = "REST"
    refused(
        built,
        "armature 'Hero' is set to Rest Position, so Blender plays its rest pose and not the bake; set its "
        "Armature > Pose Position to Pose Position first",
    )
    ob.data.pose_position = "POSE"
    ob.hide_viewport = True
    refused(
        built,
        "armature 'Hero' is disabled in viewports, so Blender does not play its pose; enable it "
        "(Object > Visibility > Show in Viewports) first",
    )
    ob.hide_viewport = False
    shot = bpy.data.collections.new("Shot")
    bpy.context.scene.collection.children.link(shot)
    for col in ob.users_collection:
        col.objects.unlink(ob)
    shot.objects.link(ob)
    hidden = "each is excluded or disabled in viewports"
    for where in ("exclude", "hide_viewport"):
        layer = bpy.context.view_layer.layer_collection.children["Shot"]
        setattr(layer if where == "exclude" else shot, where, True)
        refused(
            built,
            f"armature 'Hero' is in no collection view layer 'ViewLayer' evaluates ({hidden}), so Blender does "
            "not play its pose; include and enable one first",
        )
        setattr(layer if where == "exclude" else shot, where, False)
    bpy.context.view_layer.layer_collection.children["Shot"].hide_viewport = True  # hidden, still evaluated
    plays_right(built)


@pytest.mark.parametrize(
    "scale, said", [((1.0, 1.0, 1.3), "1, 1, 1.3"), ((1.2, 1.0, 1.0), "1.2, 1, 1"), ((1.0, 1.1, 1.0), "1, 1.1, 1")]
)
def test_a_non_uniform_scale_is_refused(clean_bpy, scale, said):
    built = demo_rig()
    built["armature"].scale = scale
    refused(
        built,
        f"armature 'Hero' has a non-uniform scale ({said}); apply it (Object > Apply > Scale) or make it uniform",
    )


def test_a_non_uniform_delta_scale_is_refused(clean_bpy):
    built = demo_rig()
    built["armature"].scale = (2.0, 2.0, 2.0)
    built["armature"].delta_scale = (1.0, 1.0, 0.5)
    refused(
        built,
        "armature 'Hero' has a non-uniform scale (2, 2, 1); apply it (Object > Apply > Scale) or make it uniform",
    )


def test_a_uniform_scale_bakes_right(clean_bpy):
    built = demo_rig()
    built["armature"].scale = (2.0, 2.0, 2.0)
    plays_right(built)


def test_a_centimetre_rig_at_scale_0_01_bakes_right(clean_bpy):
    """An FBX import's rig: bones and the walks' locations in centimetres, the object scaled by 0.01."""
    rig, walks = demo.load_rig_preset(), demo.load_walks_preset()
    for bone in rig["bones"]:
        bone["head"], bone["tail"] = [100 * v for v in bone["head"]], [100 * v for v in bone["tail"]]
    for walk in walks["walks"].values():
        for ch in walk["channels"]:
            if ch["path"] == "location":
                ch["values"] = [100 * v for v in ch["values"]]
    scene = bpy.context.scene
    scene.render.fps = 25  # as the demo's
    ob = demo.build_rig(scene, rig)
    ob.scale = (0.01, 0.01, 0.01)
    built = dict(
        armature=ob, walks=demo.build_walks(ob, walks), terrain=demo.build_terrain(scene), path=demo.build_path(scene)
    )
    plays_right(built)


def test_a_non_uniform_scale_on_the_command_line_exits_2(clean_bpy, tmp_path):
    built = demo_rig()
    built["armature"].scale = (1.0, 1.0, 1.3)
    blend, out = str(tmp_path / "shot.blend"), str(tmp_path / "never.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    cmd = [sys.executable, CLI, "--blend", blend, "--out", out, "--armature", "Hero", "--frame-end", "40"]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines() == [
        "walker: error: armature 'Hero' has a non-uniform scale (1, 1, 1.3); apply it (Object > Apply > Scale) "
        "or make it uniform"
    ]
    assert "Traceback" not in p.stdout + p.stderr
    assert os.listdir(tmp_path) == ["shot.blend"]
