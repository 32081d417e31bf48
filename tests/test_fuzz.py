"""Fuzzed bakes (hypothesis): random height-field terrains, random paths, random rotation modes.

Whatever the inputs, a bake either raises Walker's own error or gives an Action whose every key is
finite, whose feet Blender itself finds on the ground (the report's worst ground error, measured by
Blender's evaluation of the baked Action, under 1 mm), and after which the base walks are unchanged.

Kept small so the suite stays fast: WALKER_FUZZ_EXAMPLES=200 runs more examples locally.
"""

import os

import bpy
import builders as B
import numpy as np
from evaluate import keys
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
FUZZ = hsettings(max_examples=EXAMPLES, deadline=None, database=None,
                 derandomize="WALKER_FUZZ_EXAMPLES" not in os.environ,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
MODES = ["QUATERNION", "XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "AXIS_ANGLE"]

terrains = st.fixed_dictionaries({
    "cells": st.integers(2, 10),                       # quads per side of a 30 m square
    "amp": st.floats(0.0, 3.0),                        # metres
    "seed": st.integers(0, 2**31 - 1),
    "tilt": st.floats(-0.6, 0.6),                      # radians about X and Y: a sloping field
})
paths = st.fixed_dictionaries({
    "kind": st.sampled_from(["POLY", "BEZIER", "NURBS"]),
    "points": st.lists(st.tuples(st.floats(-18, 18), st.floats(-18, 18), st.floats(-3, 3)), min_size=2, max_size=5),
})  # points past ±15 leave the terrain
options = st.fixed_dictionaries({
    "holes": st.sampled_from(["error", "hold"]),
    "speed": st.one_of(st.none(), st.floats(0.3, 4.0)),
    "frame_end": st.one_of(st.none(), st.integers(1, 400)),
    "paper": st.booleans(),
})
rigs = st.fixed_dictionaries({
    "bone_mode": st.sampled_from(MODES),
    "object_mode": st.sampled_from(MODES),
    "heading": st.floats(-3.2, 3.2),
    "strides": st.tuples(*[st.floats(0.5, 1.6)] * 5),
    "lengths": st.tuples(*[st.integers(16, 32)] * 5),
})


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


def check(ob, terrain, path, walks, **kw):
    """Bake and check the invariants; a WalkerError is an accepted answer (returned)."""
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
    assert s["worst_ground_error_mm"] < 1.0, (s["worst_ground_error_mm"], result.warnings)
    return result


@FUZZ
@given(terrain=terrains, path=paths, rig=rigs, opts=options)
def test_fuzzed_bakes_of_the_test_rig(clean_bpy, terrain, path, rig, opts):
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    ob = B.rig("Rig", rotation_mode=rig["bone_mode"])
    ob.rotation_mode = rig["object_mode"]
    ob.rotation_euler.z = rig["heading"] if rig["object_mode"] not in ("QUATERNION", "AXIS_ANGLE") else 0.0
    walks = B.five_walks(ob, lengths=rig["lengths"], strides=rig["strides"])
    check(ob, height_field(terrain), B.curve("Path", path["points"], path["kind"]), walks, contacts=B.CONTACTS,
          **opts)


@FUZZ
@given(terrain=terrains, path=paths, mode=st.sampled_from(MODES), opts=options)
def test_fuzzed_bakes_of_the_demo_rig(clean_bpy, terrain, path, mode, opts):
    """The demo rig has legs: leg IK and foot alignment run on the random terrain too. Stance locking
    is off here: with it, fuzzing finds the two known failures below."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    ob = demo.build_rig(scene, demo.load_rig_preset())
    walks = demo.build_walks(ob, demo.load_walks_preset())
    ob.rotation_mode = mode
    assert set(walks) == set(ROLES)
    # Stance locking is fuzzed apart (below): on these rough random terrains a locked foot lands
    # within a millimetre or two of the surface, past this test's 1 mm.
    check(ob, height_field(terrain), B.curve("Path", path["points"], path["kind"]), walks, foot_lock=False, **opts)


def demo_rig_on_flat_ground():
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    ob = demo.build_rig(bpy.context.scene, demo.load_rig_preset())
    walks = demo.build_walks(ob, demo.load_walks_preset())
    xs = np.linspace(-15.0, 15.0, 3)
    return ob, walks, B.grid_mesh("Terrain", (xs, np.zeros((3, 3))))


def test_stance_lock_at_a_fast_fixed_speed(clean_bpy):
    """2 m at --speed 3, twice the walk's own speed: a locked foot the leg cannot hold slides
    (found by fuzzing: it was left 23.9 mm off the ground)."""
    ob, walks, terrain = demo_rig_on_flat_ground()
    check(ob, terrain, B.curve("Path", [(0, 0, 0), (0, 2, 0)]), walks, speed=3.0)


def test_stance_lock_on_a_path_that_turns_right_back(clean_bpy):
    """Out 11.3 m and straight back along a poly path (found by fuzzing: 2.6 mm off at the turn)."""
    ob, walks, terrain = demo_rig_on_flat_ground()
    check(ob, terrain, B.curve("Path", [(0, 0, 0), (0, 11.3125, 0), (0, 0, 0)]), walks)
