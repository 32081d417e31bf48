"""Fuzzed bakes (hypothesis): random height-field terrains, random paths, random rotation modes.

Whatever the inputs, a bake either raises Walker's own error or gives an Action whose every key is
finite, whose feet Blender itself finds on the ground (the report's worst ground error, measured by
Blender's evaluation of the baked Action, under 1 mm), and after which the base walks are unchanged.
The default full mode (leg IK, alignment and stance locking) is fuzzed on the demo rig against full
mode's own targets, as Blender plays every frame: each planted foot within 5 mm of the terrain, no
contact point more than 2 mm under it.

Kept small so the suite stays fast: WALKER_FUZZ_EXAMPLES=200 runs more examples locally.
"""

import os

import bpy
import builders as B
import numpy as np
from evaluate import contact_points, ground_height_or_nan, keys
from hypothesis import HealthCheck, currently_in_test_context, event, given, note
from hypothesis import settings as hsettings
from hypothesis import strategies as st

from walker_addon.blender import demo
from walker_addon.core.errors import WalkerError
from walker_addon.core.pose import ROLES
from walker_addon.pipeline import Settings, bake

EXAMPLES = int(os.environ.get("WALKER_FUZZ_EXAMPLES", "15"))
# In CI the examples are the same every run (derandomize), so a red run is a regression, not luck;
# WALKER_FUZZ_EXAMPLES=N explores new ones.
FUZZ = hsettings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    derandomize="WALKER_FUZZ_EXAMPLES" not in os.environ,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
MODES = ["QUATERNION", "XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "AXIS_ANGLE"]

terrains = st.fixed_dictionaries(
    {
        "cells": st.integers(2, 10),  # quads per side of a 30 m square
        "amp": st.floats(0.0, 3.0),  # metres
        "seed": st.integers(0, 2**31 - 1),
        "tilt": st.floats(-0.6, 0.6),  # radians about X and Y: a sloping field
    }
)
paths = st.fixed_dictionaries(
    {
        "kind": st.sampled_from(["POLY", "BEZIER", "NURBS"]),
        "points": st.lists(st.tuples(st.floats(-18, 18), st.floats(-18, 18), st.floats(-3, 3)), min_size=2, max_size=5),
    }
)  # points past ±15 leave the terrain
options = st.fixed_dictionaries(
    {
        "holes": st.sampled_from(["error", "hold"]),
        "speed": st.one_of(st.none(), st.floats(0.3, 4.0)),
        "frame_end": st.one_of(st.none(), st.integers(1, 400)),
        "paper": st.booleans(),
    }
)
rigs = st.fixed_dictionaries(
    {
        "bone_mode": st.sampled_from(MODES),
        "object_mode": st.sampled_from(MODES),
        "heading": st.floats(-3.2, 3.2),
        "strides": st.tuples(*[st.floats(0.5, 1.6)] * 5),
        "lengths": st.tuples(*[st.integers(16, 32)] * 5),
    }
)


def height_field(t):
    """A grid over [-15, 15]² with random heights, tilted."""
    rng = np.random.default_rng(t["seed"])
    xs = np.linspace(-15.0, 15.0, t["cells"] + 1)
    x, y = np.meshgrid(xs, xs)
    z = t["amp"] * rng.uniform(-1.0, 1.0, x.shape) + np.tan(t["tilt"]) * (x + 0.5 * y)
    return B.grid_mesh("Terrain", (xs, z))


def snapshot(walks):
    out = {}
    for role, action in walks.items():
        for slot in action.slots:
            out.update({(role, slot.identifier, *key): co for key, co in keys(action, slot).items()})
        out[(role, "range")] = tuple(action.frame_range)
    return out


def check(ob, terrain, path, walks, worst_mm=1.0, **kw):
    """Bake and check the invariants; a WalkerError is an accepted answer (returned). The report's
    worst ground error (Blender's evaluation of the baked Action) must be under `worst_mm`."""
    before = snapshot(walks)
    try:
        result = bake(ob, terrain, path, walks, Settings(**kw))
    except WalkerError as exc:
        if currently_in_test_context():
            note(f"refused: {exc}")
            event(f"refused: {str(exc).split(';')[0].split(' at ')[0][:60]}")
        assert snapshot(walks).keys() == before.keys()
        return exc
    after = snapshot(walks)
    assert after.keys() == before.keys()
    for key, value in before.items():
        assert np.array_equal(after[key], value), f"base walk changed: {key}"
    baked = keys(result.action)
    assert len(baked) > 0
    for (path, index), co in baked.items():
        assert np.isfinite(co).all(), f"NaN or inf keyed in {path}[{index}]"
    s = result.report["summary"]
    if currently_in_test_context():
        note(f"{s['frames']} frames, warnings: {result.warnings}")
        event("baked")
    assert s["worst_ground_error_mm"] < worst_mm, (s["worst_ground_error_mm"], result.warnings)
    return result


@FUZZ
@given(terrain=terrains, path=paths, rig=rigs, opts=options)
def test_fuzzed_bakes_of_the_test_rig(clean_bpy, terrain, path, rig, opts):
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    ob = B.rig("Rig", rotation_mode=rig["bone_mode"])
    ob.rotation_mode = rig["object_mode"]
    ob.rotation_euler.z = rig["heading"] if rig["object_mode"] not in ("QUATERNION", "AXIS_ANGLE") else 0.0
    walks = B.five_walks(ob, lengths=rig["lengths"], strides=rig["strides"])
    check(ob, height_field(terrain), B.curve("Path", path["points"], path["kind"]), walks, contacts=B.CONTACTS, **opts)


@FUZZ
@given(terrain=terrains, path=paths, mode=st.sampled_from(MODES), opts=options)
def test_fuzzed_bakes_of_the_demo_rig(clean_bpy, terrain, path, mode, opts):
    """The demo rig has legs: leg IK and foot alignment run on the random terrain too. Stance locking
    is off here: with it, fuzzing finds the known failures below."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    ob = demo.build_rig(scene, demo.load_rig_preset())
    walks = demo.build_walks(ob, demo.load_walks_preset())
    ob.rotation_mode = mode
    assert set(walks) == set(ROLES)
    # Stance locking is fuzzed apart (below): on these rough random terrains a locked foot lands
    # within a millimetre or two of the surface, past this test's 1 mm.
    check(ob, height_field(terrain), B.curve("Path", path["points"], path["kind"]), walks, foot_lock=False, **opts)


full_options = st.fixed_dictionaries(
    {
        "holes": st.sampled_from(["error", "hold"]),
        "speed": st.one_of(st.none(), st.floats(0.3, 4.0)),
        "frame_end": st.integers(26, 250),  # a cycle of the demo walks at least; every frame is played: kept short
    }
)
FULL_FUZZ = hsettings(FUZZ, max_examples=int(os.environ.get("WALKER_FUZZ_EXAMPLES", "40")))
DEMO_CONTACTS = {
    "left_heel": "heel.L:head",
    "left_toe": "toe.L:tail",
    "right_heel": "heel.R:head",
    "right_toe": "toe.R:tail",
}


def demo_rig(mode="QUATERNION"):
    """A fresh file with the demo rig (legs: IK, alignment and locking work on it) and its five walks."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    ob = demo.build_rig(bpy.context.scene, demo.load_rig_preset())
    walks = demo.build_walks(ob, demo.load_walks_preset())
    ob.rotation_mode = mode
    return ob, walks


def full_mode_baked(ob, terrain, path, walks, **kw):
    """check() of a default (full mode) bake, with the report's worst ground error within full mode's
    5 mm; and as Blender plays every frame, each planted foot's lowest point within 5 mm of the terrain
    and no contact point more than 2 mm under it. Frames with a contact point over no ground (held
    with --holes hold) are not measured. A WalkerError is returned."""
    result = check(ob, terrain, path, walks, worst_mm=5.0, **kw)
    if isinstance(result, WalkerError):
        return result
    assert result.report["summary"]["mode"] == "full"
    frames = np.array([r["frame"] for r in result.report["frames"]])
    planted = np.array([r["planted"] for r in result.report["frames"]])
    pts = contact_points(ob, DEMO_CONTACTS, frames)
    height = pts[..., 2] - ground_height_or_nan(terrain, pts[..., :2].reshape(-1, 2)).reshape(len(frames), 4)
    measured = ~np.isnan(height).any(axis=1)
    if currently_in_test_context():
        note(
            f"{measured.sum()} of {len(frames)} frames over ground, {planted.sum()} planted feet; "
            f"{result.report['summary']['quality']['full']}"
        )
    frames, planted, height = frames[measured], planted[measured], height[measured].reshape(-1, 2, 2)
    if len(frames):
        off = np.abs(np.where(planted, height.min(axis=2), 0.0))  # (frame, foot): lowest of heel and toe
        assert off.max() < 5e-3, f"frame {frames[off.max(axis=1).argmax()]}: a planted foot {off.max()} m off"
        assert height.min() > -2e-3, f"frame {frames[height.min(axis=(1, 2)).argmin()]}: {height.min()} m under"
    return result


@FULL_FUZZ
@given(terrain=terrains, path=paths, mode=st.sampled_from(MODES), opts=full_options)
def test_fuzzed_full_mode_bakes_plant_the_demo_rig_on_the_ground(clean_bpy, terrain, path, mode, opts):
    """The default bake (full mode: leg IK, foot alignment and stance locking on) of the demo rig on
    the random terrains and paths: a refusal, or check()'s invariants with full mode's targets for
    planted feet as Blender plays the bake (full_mode_baked)."""
    ob, walks = demo_rig(mode)
    full_mode_baked(ob, height_field(terrain), B.curve("Path", path["points"], path["kind"]), walks, **opts)


def test_a_fixed_speed_past_the_walks_play_rate_is_refused_on_uneven_ground(clean_bpy):
    """Found by fuzzing the full mode, which left feet off the ground when the walks played at their
    own cadence: 2 m at --speed 3 over a plane sloping 31° (15° down the path, 29° across it) left the
    planted left foot 14.6 mm above it; 3 m at --speed 4 over 3 m cells of random heights put a contact
    point 5.4 mm under it. The walks cannot play that fast, so both are refused, naming the speeds they
    can cover; at such a speed the bake plants its feet."""
    slope = {"cells": 2, "amp": 0.0, "seed": 0, "tilt": -0.5}
    rough = {"cells": 10, "amp": 2.0, "seed": 0, "tilt": 0.0}
    for terrain, length, frames, fast, covered in (
        (slope, 2, 11, 3.0, "--speed 0.76 to 1.51 m/s"),
        (rough, 3, 18, 4.0, "--speed 0.89 to 1.75 m/s"),
    ):
        for speed in (fast, float(covered.split()[3])):
            ob, walks = demo_rig()
            path = B.curve("Path", [(0, 0, 0), (0, length, 0)])
            result = full_mode_baked(ob, height_field(terrain), path, walks, speed=speed, frame_end=frames)
            if speed == fast:
                assert isinstance(result, WalkerError) and f"which covers {covered};" in str(result), result
            else:
                assert not isinstance(result, WalkerError), result


def test_a_planted_foot_the_leg_cannot_bring_down_is_refused(clean_bpy):
    """Found by fuzzing the full mode: over 6 cells of 3 m random heights the left leg cannot bring its
    planted foot down on frame 14 (Walker's own figures say 14 mm off, as Blender plays it too; 18 mm
    while the other foot's ball sank 33.7 mm into the ground as it rolled off its toe, before the whole
    sole was kept out of it). It is refused before anything is written, naming the frame; accepted on
    purpose, it bakes with a warning."""
    ob, walks = demo_rig()
    terrain = height_field({"cells": 6, "amp": 3.0, "seed": 16039, "tilt": 0.0})
    path = B.curve("Path", [(-1.0, 0.0, 0.0), (0.0, 4.0, 0.0)], "POLY")
    result = check(ob, terrain, path, walks, frame_end=32)
    assert isinstance(result, WalkerError), result
    said = str(result)
    assert said.startswith("a planted foot is 14.1 mm off the ground on frame 14 (more than 5 mm off on frames ")
    assert said.endswith(
        "; nothing was written. The ground may be too steep or rough there for the walks: smooth it "
        "or route the path around it, or pass --allow-ground-error 15 to accept it"
    )
    result = check(ob, terrain, path, walks, worst_mm=25.0, frame_end=32, allow_ground_error=15.0)
    assert result.report["summary"]["allowed_ground_error_mm"] == 15.0
    assert any(w.startswith("a planted foot is 14.1 mm off") for w in result.warnings), result.warnings


def demo_rig_on_flat_ground():
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    ob = demo.build_rig(bpy.context.scene, demo.load_rig_preset())
    walks = demo.build_walks(ob, demo.load_walks_preset())
    xs = np.linspace(-15.0, 15.0, 3)
    return ob, walks, B.grid_mesh("Terrain", (xs, np.zeros((3, 3))))


def test_stance_lock_at_a_fast_fixed_speed(clean_bpy):
    """2 m at --speed 1.8, 1.34x the demo walk's own 1.344 m/s (its 1.4 m stride a 25-frame cycle at
    the factory scene's 24 fps), near the fastest it plays, 1.88 m/s; found by fuzzing at --speed 3,
    where a locked foot was left 23.9 mm off the ground."""
    ob, walks, terrain = demo_rig_on_flat_ground()
    result = check(ob, terrain, B.curve("Path", [(0, 0, 0), (0, 2, 0)]), walks, speed=1.8)
    assert not isinstance(result, WalkerError), result


def test_stance_lock_on_a_path_that_turns_right_back(clean_bpy):
    """Out 11.3 m and straight back along a poly path (found by fuzzing: 2.6 mm off at the turn)."""
    ob, walks, terrain = demo_rig_on_flat_ground()
    check(ob, terrain, B.curve("Path", [(0, 0, 0), (0, 11.3125, 0), (0, 0, 0)]), walks)
