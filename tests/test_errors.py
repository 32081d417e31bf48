"""docs/errors.md, entry by entry: every bad input gets the message the catalogue gives, on real bpy.

Each test is named in the catalogue. Errors are WalkerError (the CLI prints them as one line and exits
2, the panel reports them and changes nothing); warnings are in the result and the report.
"""

import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import tracemalloc

import bpy
import builders as B
import evaluate
import numpy as np
import pytest
from mathutils import Matrix

from walker_addon.blender import actions
from walker_addon.core.errors import WalkerError
from walker_addon.pipeline import Settings, bake
from walker_addon.pipeline.job import MAX_CYCLE
from walker_addon.pipeline.plan import MAX_FRAMES
from walker_addon.ui import props

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
CONTACTS = ",".join(f"{k}={v}" for k, v in B.CONTACTS.items())


def settings(**kw):
    return Settings(**{"contacts": B.CONTACTS, **kw})


@pytest.fixture
def hero(clean_bpy):
    """The builders' rig 'Hero' and its five walks."""
    ob = B.rig("Hero")
    return ob, B.five_walks(ob)


def refused(ob, terrain, path, walks, message, **kw):
    """The bake raises WalkerError with `message` in it, and adds no Action."""
    before = sorted(a.name for a in bpy.data.actions)
    with pytest.raises(WalkerError) as exc:
        bake(ob, terrain, path, walks, settings(**kw))
    assert message in str(exc.value), str(exc.value)
    assert sorted(a.name for a in bpy.data.actions) == before
    return str(exc.value)


def warned(result, message):
    hits = [w for w in result.warnings if message in w]
    assert hits, result.warnings
    assert hits[0] in result.report["summary"]["warnings"]
    return hits[0]


def holed_plane(name="Holed", hole=(2.0, 3.5)):
    """A 20 m grid with a hole from x = hole[0] to hole[1] across y = -1..1."""
    xs = np.linspace(-10, 10, 41)
    x, y = np.meshgrid(xs, xs)
    verts = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    idx = np.arange(x.size).reshape(x.shape)
    quads = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    centres = verts[quads].mean(axis=1)
    keep = ~((centres[:, 0] > hole[0]) & (centres[:, 0] < hole[1]) & (np.abs(centres[:, 1]) < 1.0))
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts.tolist(), [], quads[keep].tolist())
    return B.link(bpy.data.objects.new(name, me))


# ------------------------------------------------------------------------------------- the armature
def test_armature_not_an_armature(hero):
    ob, walks = hero
    body = B.plane("Body")
    refused(
        body,
        B.plane(),
        B.line(length=3.0),
        walks,
        "armature 'Body' is a mesh, not an armature; pick an armature object",
    )


def test_armature_lacks_bones_the_walks_key(hero):
    """Bones the walks key and the armature lacks are ignored, with a warning naming them."""
    ob, walks = hero
    walks["flat"] = B.walk(ob, "walk_flat_chest", chest_euler=(0.1, 0.0, 0.0))
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    ob.data.edit_bones.remove(ob.data.edit_bones["chest"])
    bpy.ops.object.mode_set(mode="OBJECT")
    result = bake(ob, B.plane(), B.line(length=3.0), walks, settings())
    warned(result, "Action 'walk_flat_chest' keys bones armature 'Hero' lacks, ignored: chest")


def test_armature_lacks_heel_and_toe_bones(hero):
    ob, walks = hero
    refused(
        ob,
        B.plane(),
        B.line(length=3.0),
        walks,
        "no bone 'heel.L'",
        contacts={**B.CONTACTS, "left_heel": "heel.L:head"},
    )
    with pytest.raises(WalkerError, match="cannot find heel and toe bones"):
        bake(ob, B.plane(), B.line(length=3.0), walks, Settings())  # none given, none found by name


# ------------------------------------------------------------------------------------- the base walks
def test_walk_missing(hero):
    """Only the flat walk is needed (a slope walk left out bakes: tests/test_fewer.py); an unknown role
    is refused rather than left unused."""
    ob, walks = hero
    refused(
        ob,
        B.plane(),
        B.line(length=3.0),
        {**walks, "flat": None},
        "no Action for the flat walk; give one (the slope walks may be left out)",
    )
    refused(
        ob,
        B.plane(),
        B.line(length=3.0),
        {**walks, "sideways": walks["flat"]},
        "unknown walk role(s) 'sideways'; the roles are flat, uphill, downhill, cross_left_high, cross_right_high",
    )


def test_walk_without_keys(hero):
    ob, walks = hero
    empty = bpy.data.actions.new("empty_walk")
    refused(
        ob,
        B.plane(),
        B.line(length=3.0),
        {**walks, "uphill": empty},
        "Action 'empty_walk' (uphill walk) has no keys; key a walk cycle in it or pick another Action",
    )


def test_walk_for_another_rig(hero):
    ob, walks = hero
    other, slot = actions.new_action("walk_for_another_rig", ob)
    actions.write_fcurve(
        actions.channelbag(other, slot, create=True), 'pose.bones["tail"].location', 0, [1, 2], [0.0, 1.0]
    )
    refused(
        ob,
        B.plane(),
        B.line(length=3.0),
        {**walks, "downhill": other},
        "Action 'walk_for_another_rig' (downhill walk) has no keyed channels for the bones of armature "
        "'Hero'; pick a walk made for this rig",
    )


def test_walk_not_cyclic(hero):
    ob, walks = hero
    fc = actions.channelbag(walks["downhill"], walks["downhill"].slots[0]).fcurves.find(
        'pose.bones["hips"].location', index=1
    )
    fc.keyframe_points[-1].co.y = 0.2
    fc.update()
    result = bake(ob, B.plane(), B.line(length=3.0), walks, settings())
    warned(
        result,
        "walk 'walk_downhill' is not cyclic: its last frame 25 differs from its first 1 "
        "(hips location[1] by 0.2), so the bake jumps at every cycle; key its last frame as its first",
    )
    assert not any(
        "not cyclic" in w
        for w in bake(
            ob, B.plane("P2"), B.line("L2", length=3.0), B.five_walks(ob), settings(action_name="clean")
        ).warnings
    )


def test_walk_lengths_differ(clean_bpy):
    ob = B.rig("Hero")
    walks = B.five_walks(ob, lengths=(24, 24, 40, 24, 24))
    result = bake(ob, B.plane(), B.line(length=3.0), walks, settings())
    warned(
        result,
        "the walks' cycle lengths differ a lot (frames: 'walk_flat' 24, 'walk_uphill' 24, "
        "'walk_downhill' 40, 'walk_cross_left_high' 24, 'walk_cross_right_high' 24)",
    )
    assert not any("in step" in w for w in result.warnings)  # phases scale with the length


def channel(walk, data_path, index):
    return actions.channelbag(walk, walk.slots[0]).fcurves.find(data_path, index=index)


def plays_on_the_ground(ob, terrain, result):
    """Blender plays every frame of the bake with the lowest contact point within 1 mm of the terrain."""
    first, last = (int(f) for f in result.action.frame_range)
    frames = np.arange(first, last + 1)
    lowest = evaluate.gaps(ob, terrain, B.CONTACTS, frames).min(axis=1)
    assert np.abs(lowest).max() < 1e-3, f"frame {frames[np.abs(lowest).argmax()]}: {lowest}"
    return frames


def test_walk_manual_range_picks_the_cycle(hero):
    """A Manual Frame Range picks the cycle out of a longer take, as Blender's NLA plays it: a take of
    two cycles (frames 1-49) ranged over 13-37 bakes as that cycle keyed alone does, and Blender plays
    every frame with the feet on the ground."""
    ob, walks = hero
    take = B.walk(ob, "take", cycles=2)
    take.use_frame_range = True
    take.frame_start, take.frame_end = 13, 37
    alone = take.copy()
    alone.use_frame_range = False
    for fc in actions.channelbag(alone, alone.slots[0]).fcurves:
        for key in [k for k in fc.keyframe_points if not 13 <= k.co.x <= 37][::-1]:
            fc.keyframe_points.remove(key)
    terrain, path = B.bumpy(), B.line(length=4.0)
    of_alone = evaluate.keys(bake(ob, terrain, path, {**walks, "flat": alone}, settings(action_name="alone")).action)
    result = bake(ob, terrain, path, {**walks, "flat": take}, settings())
    plays_on_the_ground(ob, terrain, result)
    of_take = evaluate.keys(result.action)
    assert of_take.keys() == of_alone.keys()
    for channel_key, co in of_take.items():
        np.testing.assert_allclose(co, of_alone[channel_key], atol=1e-6, err_msg=str(channel_key))


def test_walk_range_past_its_keys(hero):
    """A frame range reaching past the walk's keys would hold a pose for part of each cycle: refused,
    naming the Action, its range and its keys' span; channels a Cycles modifier repeats hold nowhere."""
    ob, walks = hero
    flat = walks["flat"]
    flat.use_frame_range = True
    for start, end in ((1, 40), (-5, 25)):
        flat.frame_start, flat.frame_end = start, end
        refused(
            ob,
            B.plane(),
            B.line(length=3.0),
            walks,
            f"Action 'walk_flat' (flat walk) plays frames {start}-{end} but its channels are keyed over 1-25, "
            "so it would hold a pose for part of each cycle; set its Manual Frame Range to the walk cycle, "
            "within its keys",
        )
    flat.frame_start, flat.frame_end = 1, 49  # two turns of a cyclic walk
    for fc in actions.channelbag(flat, flat.slots[0]).fcurves:
        fc.modifiers.new("CYCLES")
    terrain = B.bumpy()
    plays_on_the_ground(ob, terrain, bake(ob, terrain, B.line(length=4.0), walks, settings()))


def test_walk_cycle_too_long(hero):
    """A walk keyed or ranged over 500,000 frames is refused at once (it ran out of memory asking for
    1.8 TiB), naming the Action, its length and the bound."""
    ob, walks = hero
    message = (
        "Action 'walk_flat' (flat walk) spans 500,000 frames, and Walker takes a walk cycle of at most "
        f"{MAX_CYCLE:,} frames; set its Manual Frame Range to one cycle or pick another Action"
    )
    flat = walks["flat"]
    flat.use_frame_range = True
    flat.frame_start, flat.frame_end = 1, 500_001
    for keyed in (False, True):
        if keyed:
            flat.use_frame_range = False
            actions.write_fcurve(
                actions.channelbag(flat, flat.slots[0]), 'pose.bones["chest"].location', 0, [1, 500_001], [0, 0]
            )
        start = time.perf_counter()
        refused(ob, B.plane(), B.line(length=3.0), walks, message)
        assert time.perf_counter() - start < 5.0  # at once (it took 16-95 s), with room for a loaded machine


@pytest.mark.parametrize(
    "what, value, shown",
    [
        ("co", math.nan, "a key of nan"),
        ("co", math.inf, "a key of inf"),
        ("co", -1e30, "a key of -1e+30"),
        ("handle_right", math.nan, "a key's right handle of nan"),
        ("handle_left", -math.inf, "a key's left handle of -inf"),
    ],
)
def test_walk_key_nan_or_infinite(hero, what, value, shown):
    """A NaN, infinite or absurd key or handle in a walk, written in bulk as an importer writes keys:
    one line naming the Action, the channel and the frame (it blamed the stride, or baked)."""
    ob, walks = hero
    fc = channel(walks["uphill"], 'pose.bones["foot.L"].location', 2)
    if what != "co":
        fc.keyframe_points[4].interpolation = "BEZIER"
    co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
    fc.keyframe_points.foreach_get(what, co)
    co[2 * 4 + 1] = value  # the key at frame 5
    fc.keyframe_points.foreach_set(what, co)
    refused(
        ob,
        B.plane(),
        B.line(length=3.0),
        walks,
        f"Action 'walk_uphill' (uphill walk) has {shown} at frame 5 in pose.bones[\"foot.L\"].location[2]; "
        "Walker takes keys and handles within ±1e+08: fix or delete that key",
    )


# ------------------------------------------------------------------------------------- the terrain
def test_terrain_not_a_mesh(hero):
    ob, walks = hero
    refused(
        ob,
        B.line("Route", length=3.0),
        B.line(length=3.0),
        walks,
        "terrain 'Route' is a curve, not a mesh; pick a mesh object",
    )


def test_terrain_without_faces(hero):
    ob, walks = hero
    me = bpy.data.meshes.new("Edges")
    me.from_pydata([(0, 0, 0), (1, 0, 0)], [(0, 1)], [])
    refused(
        ob,
        B.link(bpy.data.objects.new("Edges", me)),
        B.line(length=3.0),
        walks,
        "terrain 'Edges' has no faces; give it a mesh with faces",
    )


def test_terrain_holes_error_or_hold(hero):
    ob, walks = hero
    terrain, path = holed_plane(), B.line(length=6.0)
    message = refused(ob, terrain, path, walks, "terrain 'Holed' has no ground under path 'Path' at frames ")
    assert message.endswith(
        "; fill the holes, keep the path over the terrain, or pass --holes hold to walk on over them"
    )
    result = bake(ob, terrain, path, walks, settings(holes="hold"))
    text = warned(result, "terrain 'Holed' has no ground under path 'Path' at frames ")
    assert text.endswith(": the walker holds the last ground before them (--holes hold)")
    frames = [r for r in result.report["frames"]]
    over = [r for r in frames if 2.0 < r["position"][0] < 3.5]
    assert over and all(abs(r["ground"][2]) < 1e-6 for r in over)  # the plane before the hole, held
    assert result.report["summary"]["worst_ground_error_mm"] < 1.0
    refused(ob, terrain, path, walks, "--holes 'skip' must be one of error, hold", holes="skip", action_name="x")


def test_terrain_holes_option_on_the_command_line(clean_bpy, tmp_path):
    ob = B.rig("Hero")
    B.five_walks(ob)
    holed_plane("Ground")
    B.line("Route", length=6.0)
    blend = str(tmp_path / "holed.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    args = [sys.executable, CLI, "--blend", blend, "--contacts", CONTACTS]
    p = subprocess.run([*args, "--out", str(tmp_path / "a.blend")], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "or pass --holes hold" in p.stderr, p.stderr
    p = subprocess.run(
        [*args, "--out", str(tmp_path / "b.blend"), "--holes", "hold"], capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, p.stderr
    assert "walker: warning: terrain 'Ground' has no ground under path 'Route' at frames" in p.stderr


def step_mesh(name, height):
    """Flat ground with a vertical step `height` up at x = 2: a face whose normal is level."""
    h = height
    me = bpy.data.meshes.new(name)
    me.from_pydata(
        [(-10, -10, 0), (2, -10, 0), (2, 10, 0), (-10, 10, 0), (2, -10, h), (2, 10, h), (10, -10, h), (10, 10, h)],
        [],
        [(0, 1, 2, 3), (1, 4, 5, 2), (4, 6, 7, 5)],
    )
    return B.link(bpy.data.objects.new(name, me))


def test_terrain_vertical_cliff(hero):
    ob, walks = hero
    cliff = step_mesh("Cliff", 1.0)
    message = refused(
        ob,
        cliff,
        B.line(length=6.0),
        walks,
        "terrain 'Cliff' has a vertical cliff under path 'Path' 1.95 m along it, at frames ",
    )
    assert (
        "(the ground rises 1.00 m within 0.05 m); Walker cannot walk up or down a wall: route the path "
        "around it or give the terrain a slope there" in message
    )
    refused(
        ob,
        cliff,
        B.line("Back", start=(6, 0, 0), heading_deg=180, length=6.0),
        walks,
        "drops 1.00 m",
        action_name="back",
    )
    # A kerb is not a cliff: a vertical step of 15 cm is walked up.
    bake(ob, step_mesh("Kerb", 0.15), B.line("Over", length=6.0), walks, settings(action_name="kerb"))


def test_terrain_slopes_past_45(hero):
    ob, walks = hero
    result = bake(ob, B.tilted_plane(55.0), B.line(length=2.0), walks, settings())
    warned(result, "slopes past 45° at frames 1-")
    assert "the weights are clamped to 1" in warned(result, "slopes past 45°")
    assert max(r["w_fb"] for r in result.report["frames"]) == 1.0


def key_rise(ob, prop="location", frame=60):
    """Key `ob`'s `prop` at frame 1 as it is and at `frame` 0.5 m higher (or 1.0 for a value)."""
    ob.keyframe_insert(prop, frame=1)
    if prop == "location":
        ob.location.z += 0.5
    else:
        setattr(ob, prop, getattr(ob, prop) + 1.0)
    ob.keyframe_insert(prop, frame=frame)


def key_bump(ob):
    """`ob` keyed still but for a 0.5 m bump over frames 3-7, between the frames spread over the bake."""
    for frame, z in ((3, 0.0), (5, 0.5), (7, 0.0)):
        ob.location.z = z
        ob.keyframe_insert("location", frame=frame)


def scene_time_nodes(terrain):
    """Geometry nodes that raise the terrain by the scene's time (seconds): nothing is keyed."""
    tree = bpy.data.node_groups.new("Tide", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    n_in, n_out = tree.nodes.new("NodeGroupInput"), tree.nodes.new("NodeGroupOutput")
    time, offset = tree.nodes.new("GeometryNodeInputSceneTime"), tree.nodes.new("ShaderNodeCombineXYZ")
    move = tree.nodes.new("GeometryNodeSetPosition")
    tree.links.new(time.outputs["Seconds"], offset.inputs["Z"])
    tree.links.new(offset.outputs[0], move.inputs["Offset"])
    tree.links.new(n_in.outputs[0], move.inputs["Geometry"])
    tree.links.new(move.outputs[0], n_out.inputs[0])
    terrain.modifiers.new("Tide", "NODES").node_group = tree


def shape_key_swell(terrain):
    terrain.shape_key_add(name="Basis")
    swell = terrain.shape_key_add(name="Swell")
    for v in swell.data:
        v.co.z += 0.5
    swell.value = 0.0
    key_rise(swell, "value")


def animated_raft():
    raft = B.link(bpy.data.objects.new("Raft", None))
    key_rise(raft)
    return raft


def animated_parent(terrain):
    terrain.parent = animated_raft()


def child_of_raft(terrain):
    terrain.constraints.new("CHILD_OF").target = animated_raft()


def hooked(terrain, target):
    """A Hook modifier that holds every vertex of the terrain to `target`."""
    hook = terrain.modifiers.new("Hook", "HOOK")
    hook.object = target
    hook.vertex_indices_set(range(len(terrain.data.vertices)))


MOVING = {
    "location": (key_rise, "its location is animated"),
    "bump": (key_bump, "its location is animated"),
    "driver": (
        lambda t: setattr(t.driver_add("location", 2).driver, "expression", "frame / 100"),
        "its location is driven",
    ),
    "parent": (animated_parent, "its parent 'Raft' moves: its location is animated"),
    "constraint": (child_of_raft, "its constraint 'Child Of' (Child Of)"),
    "shape keys": (shape_key_swell, 'its shape keys\' key_blocks["Swell"].value is animated'),
    "modifier input": (
        lambda t: key_rise(t.modifiers.new("Sink", "DISPLACE"), "strength"),
        'its modifiers["Sink"].strength is animated',
    ),
    "wave": (lambda t: t.modifiers.new("Swell", "WAVE"), "its modifier 'Swell' changes with time"),
    "hook": (lambda t: hooked(t, animated_raft()), "its modifier 'Hook' follows 'Raft'"),
    "scene time": (scene_time_nodes, "its modifier 'Tide' changes with time"),
}


@pytest.mark.parametrize("case", list(MOVING))
def test_terrain_that_moves_over_the_bake(hero, case):
    ob, walks = hero
    terrain = B.bumpy("Sea", size=20.0, n=20)
    setup, cause = MOVING[case]
    setup(terrain)
    refused(
        ob,
        terrain,
        B.line(length=4.0),
        walks,
        f"terrain 'Sea' moves over the bake ({cause}); Walker casts against the terrain of one frame: "
        f"bake its animation out or apply it",
    )


def test_terrain_keyed_but_still_bakes(hero):
    """A keyed constant, or a Hook to an object that stays put, moves nothing the walker walks on: the
    bake goes on, and plays on the ground on every frame."""
    ob, walks = hero
    terrain = B.bumpy("Sea", size=20.0, n=20)
    terrain.keyframe_insert("location", frame=1)
    terrain.keyframe_insert("location", frame=500)
    hooked(terrain, B.link(bpy.data.objects.new("Still", None)))  # a Hook to an object that stays put
    result = bake(ob, terrain, B.line(length=4.0), walks, settings())
    frames = [r["frame"] for r in result.report["frames"]]
    lowest = evaluate.gaps(ob, terrain, B.CONTACTS, frames).min(axis=1)
    assert np.abs(lowest).max() < 1e-3


def test_terrain_that_moves_on_the_command_line(clean_bpy, tmp_path):
    ob = B.rig("Hero")
    B.five_walks(ob)
    key_rise(B.bumpy("Ground", size=20.0, n=20))
    B.line("Route", length=4.0)
    blend, out = str(tmp_path / "tide.blend"), str(tmp_path / "out.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    args = [sys.executable, CLI, "--blend", blend, "--contacts", CONTACTS, "--out", out]
    p = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip() == (
        "walker: error: terrain 'Ground' moves over the bake (its location is animated); Walker casts against "
        "the terrain of one frame: bake its animation out or apply it"
    )
    assert os.listdir(tmp_path) == ["tide.blend"]


def far_course(km, name="Road"):
    """A bumpy terrain and a 6 m path `km` kilometres from the origin, and the rig standing there."""
    offset = Matrix.Translation((km * 800.0, km * 600.0, 0.0))
    terrain = B.bumpy("Far", size=20.0, n=20)
    terrain.matrix_world = offset
    path = B.line(name, length=6.0)
    path.matrix_world = offset
    return terrain, path, offset.translation


def test_path_far_from_the_origin(hero):
    """Blender keys positions as float32: 100 km out (80 km in X) they round by 3.9 mm, most of the
    5 mm a foot may be off, and are refused before the bake; 30 km out (24 km in X), by 1 mm at most,
    they bake, and play on the ground on every frame."""
    ob, walks = hero
    terrain, path, at = far_course(100)
    ob.location = at
    refused(
        ob,
        terrain,
        path,
        walks,
        "path 'Road' runs 100.0 km from the world origin, where Blender's single-precision keys round positions "
        "by up to 3.9 mm; move the scene nearer the origin (within 32.8 km)",
    )
    terrain, path, at = far_course(30, "Lane")
    ob.location = at
    result = bake(ob, terrain, path, walks, settings())
    frames = [r["frame"] for r in result.report["frames"]]
    lowest = evaluate.gaps(ob, terrain, B.CONTACTS, frames).min(axis=1)
    assert np.abs(lowest).max() < 1e-3


# ------------------------------------------------------------------------------------- the path
def test_path_not_a_curve(hero):
    ob, walks = hero
    refused(ob, B.plane(), B.plane("Floor"), walks, "path 'Floor' is a mesh, not a curve; pick a curve object")


def test_path_of_zero_length(hero):
    ob, walks = hero
    refused(
        ob,
        B.plane(),
        B.curve("Dot", [(1, 1, 0), (1, 1, 3)]),
        walks,
        "path 'Dot' has zero length in XY; give it at least two distinct points",
    )


def test_path_leaves_the_terrain(hero):
    ob, walks = hero
    refused(
        ob,
        B.plane(size=4.0),
        B.line("OffEdge", length=6.0),
        walks,
        "terrain 'Ground' has no ground under path 'OffEdge' at frames ",
    )
    result = bake(ob, B.plane("Small", size=4.0), B.line("OffEdge2", length=6.0), walks, settings(holes="hold"))
    warned(result, "terrain 'Small' has no ground under path 'OffEdge2' at frames ")


# ------------------------------------------------------------------------------------- the numbers
@pytest.mark.parametrize("who", ["armature", "terrain", "path"])
def test_scaled_to_zero(hero, who):
    ob, walks = hero
    objects = {"armature": ob, "terrain": B.plane(), "path": B.line(length=3.0)}
    objects[who].scale = (0.0, 0.0, 0.0)
    name = objects[who].name
    message = {"armature": f"armature '{name}' is scaled to zero; give it a non-zero scale"}.get(
        who, f"{who} '{name}' is scaled to zero in X or Y; give it a non-zero scale"
    )
    refused(objects["armature"], objects["terrain"], objects["path"], walks, message)


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_a_terrain_vertex_of_nan_or_inf_is_refused(hero, value):
    """One vertex of the terrain at NaN or infinity (written in bulk, as an importer writes them: a
    property set to infinity keeps 3.4e38), far from the path: the terrain is refused by name.
    Coordinates whose float32 sum overflows, all finite, are not."""
    from walker_addon.core.terrain import check_finite

    ob, walks = hero
    terrain = B.plane(size=40.0)
    co = np.zeros(3 * len(terrain.data.vertices), dtype=np.float32)
    terrain.data.attributes["position"].data.foreach_get("vector", co)
    co[2] = value
    terrain.data.attributes["position"].data.foreach_set("vector", co)
    terrain.data.update()
    refused(ob, terrain, B.line(length=3.0), walks, f"terrain '{terrain.name}' has NaN or infinite coordinates")
    check_finite("huge", np.full(8, 3e38, dtype=np.float32))
    with pytest.raises(WalkerError, match="terrain 'huge' has NaN or infinite coordinates"):
        check_finite("huge", np.array([3e38, 3e38, np.inf, -np.inf], dtype=np.float32))


@pytest.mark.parametrize("who", ["armature", "terrain", "path"])
def test_nan_or_inf_in_a_transform(hero, who):
    ob, walks = hero
    objects = {"armature": ob, "terrain": B.plane(), "path": B.line(length=3.0)}
    target, name = objects[who], objects[who].name
    target.location.x = math.nan
    refused(
        ob,
        objects["terrain"],
        objects["path"],
        walks,
        f"{who} '{name}' has NaN or infinite values in its transform; fix its location, rotation and scale",
    )
    target.location.x = 0.0
    m = Matrix()
    m[1][3] = math.inf
    target.matrix_world = m  # a script's matrix keeps the infinity
    refused(ob, objects["terrain"], objects["path"], walks, f"{who} '{name}' has NaN or infinite values")
    target.matrix_world = Matrix()
    target.scale.x = math.inf  # typed or set as a property, Blender keeps ±3.4e38
    refused(
        ob,
        objects["terrain"],
        objects["path"],
        walks,
        f"{who} '{name}' has values past 1e+08 in its transform (Blender keeps an infinite value as ±3.4e+38)",
    )


def test_nan_or_inf_in_a_number(hero):
    ob, walks = hero
    for value in (math.nan, math.inf, -1.0):
        refused(ob, B.plane(), B.line(length=3.0), walks, f"--speed {value} must be a positive number", speed=value)
    refused(
        ob,
        B.plane(),
        B.line(length=3.0),
        walks,
        "--smoothing-window nan must be a positive number",
        smoothing_window=math.nan,
    )


def test_frame_range_empty_or_reversed(hero):
    ob, walks = hero
    refused(
        ob,
        B.plane(),
        B.line(length=3.0),
        walks,
        "the frame range 5-4 is empty or reversed; give an end after the start",
        frame_start=5,
        frame_end=4,
    )


def test_frame_start_before_blenders_first_frame(hero):
    """Blender plays frames from Scene.frame_current's minimum, -1048574 (frame_set clamps there; a
    scene's own range starts at 0 at the least): a --frame-start before it is refused (the bake's keys
    there played as frame -1048574's), a negative one after it bakes and plays on the ground. The
    panel's Start and End stop at the same frames."""
    ob, walks = hero
    first = bpy.types.Scene.bl_rna.properties["frame_current"].hard_min
    assert first == -1048574
    refused(
        ob,
        B.plane(),
        B.line(length=3.0),
        walks,
        "--frame-start -1048575 is before Blender's first frame -1048574; give a --frame-start of -1048574 or later",
        frame_start=first - 1,
    )
    terrain = B.plane()
    result = bake(ob, terrain, B.line(length=3.0), walks, settings(frame_start=-20))
    assert plays_on_the_ground(ob, terrain, result)[0] == -20
    for prop in ("frame_start", "frame_end"):
        bounds = props.WalkerSettings.__annotations__[prop].keywords
        assert (bounds["min"], bounds["max"]) == (first, 1048574)


def test_frame_range_of_a_million_frames(hero):
    """A bake of a million frames or more is refused with its message and no Action, and refused early:
    before a single frame is blended (the bake's progress stops at "Sampling the course"), having
    allocated next to nothing (0.2 MB traced at the peak; one float array over a million frames is
    8 MB, and a bake of 999,999 frames takes 1.3 GB)."""
    ob, walks = hero
    exactly_a_million = 3.0 * bpy.context.scene.render.fps / MAX_FRAMES
    before = sorted(a.name for a in bpy.data.actions)
    for speed in (1e-6, exactly_a_million):  # 72 million frames at 24 fps, and 1,000,000
        terrain, path, seen = B.plane(), B.line(length=3.0), []
        tracemalloc.start()
        try:
            with pytest.raises(WalkerError) as exc:
                bake(
                    ob,
                    terrain,
                    path,
                    walks,
                    settings(speed=speed),
                    progress=lambda _, text, seen=seen: seen.append(text),
                )
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert str(exc.value) == (
            "the bake would run 1,000,000 frames or more, and Walker bakes at most 999,999; "
            "give a shorter path, a faster --speed or an earlier --frame-end"
        )
        assert sorted(a.name for a in bpy.data.actions) == before
        assert seen == ["Reading the rig, walks, terrain and path", "Sampling the course"], (speed, seen)
        assert peak < 2 * 2**20, (speed, peak)
    # A million frames asked for on a short path: the path ends first, and the bake is an ordinary one.
    result = bake(ob, B.plane(), B.line(length=3.0), walks, settings(frame_end=2_000_000))
    assert result.report["summary"]["frames"] < 100
    refused(
        ob,
        B.plane(),
        B.line(length=3.0),
        walks,
        "past Blender's last frame 1048574",
        frame_start=1_048_570,
        action_name="late",
    )


# ------------------------------------------------------------------------------------- the output
def test_action_name_taken(hero):
    ob, walks = hero
    bpy.data.actions.new("Hero_walk").use_fake_user = True
    refused(
        ob,
        B.plane(),
        B.line(length=3.0),
        walks,
        "an Action named 'Hero_walk' already exists; pass --replace or choose another --action-name",
    )
    refused(
        ob,
        B.plane(),
        B.line(length=3.0),
        walks,
        "output Action 'walk_flat' is one of the base walks; choose another --action-name",
        action_name="walk_flat",
        replace=True,
    )
    assert bake(ob, B.plane(), B.line(length=3.0), walks, settings(replace=True)).action.name == "Hero_walk"


@pytest.fixture
def saved(clean_bpy, tmp_path):
    ob = B.rig("Hero")
    B.five_walks(ob)
    B.plane("Ground", size=60.0)
    B.curve("Route", [(-8, -4, 0), (-2, 3, 0), (3, -3, 0), (8, 4, 0)], "BEZIER")
    path = str(tmp_path / "shot.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def cli(*args):
    return subprocess.run([sys.executable, CLI, *args], capture_output=True, text=True, cwd=ROOT, timeout=300)


def one_line_error(p, message):
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("walker: error: "), p.stderr
    assert message in lines[0]


def test_output_path_cannot_be_written(saved, tmp_path):
    base = ["--blend", saved, "--contacts", CONTACTS]
    missing = str(tmp_path / "no_such_folder" / "x.blend")
    one_line_error(
        cli(*base, "--out", missing),
        f"cannot write '{missing}': folder '{os.path.dirname(missing)}' does not exist or is not writable",
    )
    folder = tmp_path / "a_folder.blend"
    folder.mkdir()
    one_line_error(cli(*base, "--out", str(folder)), f"cannot write '{folder}': it is a folder; give a file name")
    under_a_file = str(tmp_path / "shot.blend" / "x.json")
    one_line_error(cli(*base, "--out", str(tmp_path / "o.blend"), "--report", under_a_file), "cannot write")
    assert sorted(os.listdir(tmp_path)) == ["a_folder.blend", "shot.blend"]


@pytest.mark.parametrize("stage", [0.0, 0.2, 0.4, 0.6, 0.8, 0.9])
def test_interrupted_bake_leaves_the_file_as_it_was(hero, stage):
    """Ctrl-C (KeyboardInterrupt) at any stage of a bake, the last while Blender checks the written
    Action: no half-made Action is left, the Action it was to replace is still there, and the armature
    plays what it played before."""
    ob, walks = hero
    old = bake(ob, B.plane(), B.line(length=3.0), walks, settings()).action
    ob.animation_data.action = walks["flat"]
    before = sorted((a.name, a.users) for a in bpy.data.actions)
    seen = []

    def progress(fraction, text):
        seen.append(fraction)
        if fraction >= stage:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        bake(ob, B.plane("G2"), B.line("P2", length=3.0), walks, settings(replace=True), progress=progress)
    assert seen[-1] == stage
    assert sorted((a.name, a.users) for a in bpy.data.actions) == before
    assert bpy.data.actions["Hero_walk"] == old and len(actions.channelbag(old, old.slots[0]).fcurves) > 0
    assert ob.animation_data.action == walks["flat"]


PAUSED_RUN = """
import os, sys
sys.path.insert(0, {scripts!r})
import bake_cli
from walker_cli import outputs
stage = {stage!r}

def pause():  # until the test has done what it does here (sent a signal, changed a file) and said go
    print("READY", flush=True)
    sys.stdin.readline()

if stage == "bake":
    import walker_addon.pipeline.checks as wc
    real = wc.grounding
    def grounding(*a):  # with the new Action written and assigned, before it is named
        pause(); return real(*a)
    wc.grounding = grounding
elif stage == "rename":
    real_replace = os.replace
    def replace(*a):  # every output written, the first renamed into place, the others not yet
        real_replace(*a); os.replace = real_replace; pause()
    os.replace = replace
else:  # an output's path: its temporary file written whole, not yet renamed into place
    real_write = outputs.Outputs.write
    def write(self, path, write):
        def then_pause(tmp):
            write(tmp)
            if path == stage:
                pause()
        return real_write(self, path, then_pause)
    outputs.Outputs.write = write
sys.exit(bake_cli.main(["bake_cli.py", *{args!r}]))
"""


def paused(stage, args, then):
    """The CLI run with `args`, paused at `stage` (see PAUSED_RUN) while `then(process)` acts, then let go:
    (returncode, stdout, stderr)."""
    code = PAUSED_RUN.format(scripts=os.path.join(ROOT, "scripts"), stage=stage, args=args)
    p = subprocess.Popen(
        [sys.executable, "-u", "-c", code],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    watchdog = threading.Timer(300, p.kill)  # a run that never pauses fails the test, not the whole suite
    watchdog.start()
    try:
        for line in p.stdout:
            if line.startswith("READY"):
                break
        assert p.poll() is None, p.stderr.read()
        then(p)
        stdout, stderr = p.communicate("go\n", timeout=120)
    finally:
        watchdog.cancel()
        if p.poll() is None:
            p.kill()
    return p.returncode, stdout, stderr


def every_output(tmp_path, saved):
    """The CLI's arguments writing all four outputs into tmp_path, and those outputs by option."""
    files = {
        "--out": str(tmp_path / "out.blend"),
        "--report": str(tmp_path / "report.json"),
        "--preview": str(tmp_path / "preview.png"),
        "--plot": str(tmp_path / "plot.png"),
    }
    return ["--blend", saved, "--contacts", CONTACTS, *(w for pair in files.items() for w in pair)], files


def temporaries(folder):
    return sorted(n for n in os.listdir(folder) if n.startswith("."))


@pytest.mark.parametrize("stage", ["bake", "--out", "--report", "--preview", "--plot"])
def test_ctrl_c_leaves_no_partial_output(saved, tmp_path, stage):
    """SIGINT to a CLI bake writing a .blend, a report, a preview and a plot: while the Action is being
    checked, or once the temporary file of the .blend, of the report, of the preview or of the plot is
    written whole (the ones before it too) but none is renamed into place: exit 130, the input as it was,
    and no output file, temporary or final, left."""
    args, files = every_output(tmp_path, saved)
    before = md5(saved)
    written = list(files)[: list(files).index(stage) + 1] if stage in files else []

    def interrupt(p):
        for option in written:  # it was being written: the temporary files so far, and nothing in place
            assert [n for n in temporaries(tmp_path) if n.startswith("." + os.path.basename(files[option]))]
        assert len(temporaries(tmp_path)) == len(written)
        assert sorted(os.listdir(tmp_path)) == sorted(["shot.blend", *temporaries(tmp_path)])
        p.send_signal(signal.SIGINT)

    code, stdout, stderr = paused(files.get(stage, stage), args, interrupt)
    assert code == 130, stderr
    assert "walker: interrupted; nothing was written" in stderr
    assert sorted(os.listdir(tmp_path)) == ["shot.blend"]
    assert md5(saved) == before


@pytest.mark.parametrize("stage", ["bake", "--plot"])
def test_sigterm_leaves_no_temporary_file(saved, tmp_path, stage):
    """SIGTERM cleans up as Ctrl-C does: while the Action is being checked, or with every output's
    temporary file written and none renamed, exit 143, no half-made Action saved, no file left."""
    args, files = every_output(tmp_path, saved)
    before = md5(saved)
    code, stdout, stderr = paused(files.get(stage, stage), args, lambda p: p.send_signal(signal.SIGTERM))
    assert code == 143, stderr
    assert "walker: terminated (SIGTERM); nothing was written" in stderr
    assert "Traceback" not in stderr
    assert sorted(os.listdir(tmp_path)) == ["shot.blend"]
    assert md5(saved) == before


def test_ctrl_c_while_the_outputs_are_renamed_waits_for_all_of_them(saved, tmp_path):
    """The outputs are renamed into place the .blend last; a SIGINT between two renames waits until all
    are in place (exit 130, saying so): never some outputs without the others, never a report or a
    picture beside no .blend or a .blend without them."""
    args, files = every_output(tmp_path, saved)

    def interrupt(p):
        assert os.path.exists(files["--report"]) and not os.path.exists(files["--out"])
        p.send_signal(signal.SIGINT)

    code, stdout, stderr = paused("rename", args, interrupt)
    assert code == 130, stderr
    assert "walker: interrupted; every output was already in place, complete" in stderr
    assert sorted(os.listdir(tmp_path)) == sorted(["shot.blend", *(os.path.basename(f) for f in files.values())])
    with open(files["--report"], encoding="utf-8") as f:
        assert json.load(f)["summary"]["action"] == "Hero_walk"
    for png in (files["--preview"], files["--plot"]):
        with open(png, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    bpy.ops.wm.open_mainfile(filepath=files["--out"], load_ui=False)
    assert bpy.data.objects["Hero"].animation_data.action.name == "Hero_walk"


UNWRITABLE = {
    # what happens during the bake, the output it spoils, the message
    "the report's path made a folder": ("--report", "mkdir", "it is a folder; give a file name"),
    "the report's folder removed": ("--report", "rmdir", "No such file or directory"),
    "the preview's folder removed": ("--preview", "rmdir", "No such file or directory"),
    "the .blend's folder removed": ("--out", "rmdir", "No such file or directory"),
}


@pytest.mark.parametrize("case", list(UNWRITABLE))
def test_an_output_that_cannot_be_written_leaves_none(saved, tmp_path, case):
    """Every output's folder exists and is writable when the CLI checks it, before baking; during the
    bake one output becomes unwritable. It stops with one line, exit 2, and writes none of the others:
    no .blend beside a missing report, no temporary file."""
    option, how, message = UNWRITABLE[case]
    args, files = every_output(tmp_path, saved)
    spoilt = tmp_path / "spoilt"
    spoilt.mkdir()
    files[option] = str(spoilt / os.path.basename(files[option]))
    args = ["--blend", saved, "--contacts", CONTACTS, *(w for pair in files.items() for w in pair)]
    before = md5(saved)
    code, stdout, stderr = paused(
        "bake", args, lambda p: os.mkdir(files[option]) if how == "mkdir" else os.rmdir(spoilt)
    )
    assert code == 2, stderr
    lines = stderr.strip().splitlines()
    errors = [line for line in lines if line.startswith("walker: error: ")]
    assert errors == [f"walker: error: cannot write '{files[option]}': {message}"], stderr
    assert not [line for line in lines if "Traceback" in line]
    left = ["shot.blend", "spoilt"] if how == "mkdir" else ["shot.blend"]
    assert sorted(os.listdir(tmp_path)) == left
    if how == "mkdir":
        assert os.listdir(spoilt) == [os.path.basename(files[option])] and os.listdir(files[option]) == []
    assert md5(saved) == before


def md5(path):
    with open(path, "rb") as f:
        return hashlib.md5(f.read()).hexdigest()


def under_blender_b(blend, *args):
    """bake_cli.py as `blender -b BLEND --python bake_cli.py -- ARGS` runs it: BLEND open, no --blend."""
    code = (
        f"import bpy, sys, runpy; bpy.ops.wm.open_mainfile(filepath={blend!r}); "
        f"sys.argv = ['blender', '-b', {blend!r}, '--python', {CLI!r}, '--', *{list(args)!r}]; "
        f"runpy.run_path({CLI!r}, run_name='__main__')"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)


# option given the file, the option it clashes with, the file as given (IN: the input, OUT: --out), how run
SAME_FILE = {
    "report is the input": ("--report", "--blend", "IN", "cli"),
    "preview is the input, through '..'": ("--preview", "--blend", "DOTDOT", "cli"),
    "plot is the input, through a symlink": ("--plot", "--blend", "LINK", "cli"),
    "out is the input, through a symlink": ("--out", "--blend", "LINK", "cli"),
    "report is the out": ("--report", "--out", "OUT", "cli"),
    "preview is the out, through '..'": ("--preview", "--out", "OUTDOTDOT", "cli"),
    "plot is the preview": ("--plot", "--preview", "PNG", "cli"),
    "out is the file Blender opened": ("--out", "the file Blender opened (-b)", "IN", "-b"),
    "report is the file Blender opened": ("--report", "the file Blender opened (-b)", "LINK", "-b"),
}


@pytest.mark.parametrize("case", list(SAME_FILE))
def test_outputs_that_are_one_file_or_the_input_are_refused(saved, tmp_path, case):
    """--out, --report, --preview and --plot are each a file of their own, none of them the input
    (--blend, or the file Blender opened with -b), compared by real path: refused before anything is
    baked, naming both options and the file; the input is unchanged and no file appears."""
    option, other, given, how = SAME_FILE[case]
    os.symlink(saved, tmp_path / "link.blend")
    out, png = str(tmp_path / "o.blend"), str(tmp_path / "o.png")
    up = os.path.join(str(tmp_path), "..", tmp_path.name)
    path = {
        "IN": saved,
        "DOTDOT": os.path.join(up, "shot.blend"),
        "LINK": str(tmp_path / "link.blend"),
        "OUT": out,
        "OUTDOTDOT": os.path.join(up, "o.blend"),
        "PNG": png,
    }[given]
    outputs = {"--out": out, "--preview": png, option: path}
    args = [word for pair in outputs.items() for word in pair] + ["--contacts", CONTACTS]
    before, listed = md5(saved), sorted(os.listdir(tmp_path))
    p = cli("--blend", saved, *args) if how == "cli" else under_blender_b(saved, *args)
    one_line_error(
        p,
        f"{option} and {other} are the same file '{os.path.realpath(path)}'; "
        + (
            f"the input is never written: give {option} a file of its own"
            if given in ("IN", "DOTDOT", "LINK")
            else "give each output a file of its own"
        ),
    )
    assert "walker: baked" not in p.stdout
    assert md5(saved) == before
    assert sorted(os.listdir(tmp_path)) == listed
    assert os.readlink(tmp_path / "link.blend") == saved
