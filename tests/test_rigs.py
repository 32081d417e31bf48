"""Rig presets (presets/rigs/*.json), the Rigify metarig and the demo walks retargeted onto it."""

import bpy
import numpy as np
import pytest
from evaluate import gaps

from walker_addon.blender import actions, demo, retarget
from walker_addon.core.names import match_rig, resolve_contacts, rig_presets
from walker_addon.core.pose import ROLES
from walker_addon.pipeline import Settings, bake


def _armature(names):
    """An armature with the given bones, each parented to the previous one of its side."""
    ob = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    for i, n in enumerate(names):
        eb = ob.data.edit_bones.new(n)
        eb.head, eb.tail = (0.0, 0.0, 0.1 * i), (0.0, -0.1, 0.1 * i)
    bpy.ops.object.mode_set(mode="OBJECT")
    return [b.name for b in ob.data.bones]


def test_every_preset_loads():
    presets = rig_presets()
    assert [p["name"] for p in presets] == [
        "Walker demo",
        "Rigify metarig",
        "Rigify generated",
        "Mixamo",
        "Generic names",
    ]
    for p in presets:
        assert set(p["contacts"]) == {"left_heel", "left_toe", "right_heel", "right_toe"}
        assert p["description"]


@pytest.mark.parametrize(
    "bones, preset, left_heel, right_toe",
    [
        (
            ["hips", "thigh.L", "shin.L", "foot.L", "toe.L", "heel.L", "foot.R", "toe.R", "heel.R"],
            "Walker demo",
            ("heel.L", "head"),
            ("toe.R", "tail"),
        ),
        (
            ["spine", "thigh.L", "foot.L", "toe.L", "heel.02.L", "foot.R", "toe.R", "heel.02.R"],
            "Rigify metarig",
            ("heel.02.L", "head"),
            ("toe.R", "tail"),
        ),
        (
            [
                "root",
                "DEF-foot.L",
                "DEF-toe.L",
                "ORG-foot.L",
                "ORG-toe.L",
                "ORG-heel.02.L",
                "DEF-foot.R",
                "DEF-toe.R",
                "ORG-foot.R",
                "ORG-toe.R",
                "ORG-heel.02.R",
            ],
            "Rigify generated",
            ("ORG-heel.02.L", "head"),
            ("ORG-toe.R", "tail"),
        ),
        (
            [f"mixamorig:{s}{b}" for s in ("Left", "Right") for b in ("UpLeg", "Leg", "Foot", "ToeBase", "Toe_End")],
            "Mixamo",
            ("mixamorig:LeftFoot", "sole"),  # no heel bone: the sole, found from the walk (tests/test_mocap.py)
            ("mixamorig:RightToeBase", "sole"),
        ),
        (
            [f"mixamorig:{s}{b}" for s in ("Left", "Right") for b in ("Foot", "ToeBase", "Toe_End", "Heel")],
            "Mixamo",
            ("mixamorig:LeftHeel", "head"),
            ("mixamorig:RightToeBase", "sole"),
        ),
        (
            ["Hips"] + [f"{b}_{s}" for s in "lr" for b in ("Thigh", "Calf", "Foot", "Ball", "Heel")],
            "Generic names",
            ("Heel_l", "head"),
            ("Ball_r", "sole"),
        ),
        (
            ["pelvis"]
            + [f"{s}_{b}" for s in ("Left", "Right") for b in ("UpperLeg", "LowerLeg", "Foot", "Toes", "ToeEnd")],
            "Generic names",
            ("Left_Foot", "sole"),
            ("Right_Toes", "sole"),
        ),
    ],
)
def test_contacts_detected_for_each_preset(clean_bpy, bones, preset, left_heel, right_toe):
    names = _armature(bones)
    found, points = resolve_contacts(names)
    assert found == preset
    assert points["left_heel"] == left_heel and points["right_toe"] == right_toe


def test_generic_patterns_map_legs():
    _, mapping, _ = match_rig(
        [
            "Hips",
            "Spine",
            "LeftUpLeg",
            "LeftLeg",
            "LeftFoot",
            "LeftToeBase",
            "RightUpLeg",
            "RightLeg",
            "RightFoot",
            "RightToeBase",
        ]
    )
    assert mapping["thigh.L"] == "LeftUpLeg" and mapping["shin.L"] == "LeftLeg"
    assert mapping["foot.R"] == "RightFoot" and mapping["toe.R"] == "RightToeBase"


# ------------------------------------------------------------------------------- the metarig
@pytest.fixture(scope="module")
def metarig_demo():
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    built = retarget.build_demo(bpy.context.scene, "rigify-metarig")
    ref = demo.build_rig(bpy.context.scene)  # the demo rig beside it, for reference
    built["reference"] = (ref, demo.build_walks(ref))
    yield built
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)


def test_rigify_is_not_left_registered(metarig_demo):
    import addon_utils  # importable once bpy is

    assert "rigify" not in bpy.context.preferences.addons
    assert not addon_utils.check("rigify")[1]
    left = [
        f"{name}: {f.__module__}.{f.__name__}"
        for name in dir(bpy.app.handlers)
        if isinstance(getattr(bpy.app.handlers, name), list)
        for f in getattr(bpy.app.handlers, name)
        if f.__module__.startswith("rigify")
    ]
    assert left == []  # Rigify's unregister leaves its load_post handler; retarget.py removes it
    ob = metarig_demo["armature"]
    assert ob.type == "ARMATURE" and "heel.02.L" in ob.data.bones and "spine.006" in ob.data.bones
    assert set(metarig_demo["walks"]) == set(ROLES)


def _sample(ob, act, frames, points):
    actions.assign(ob, act, actions.object_slot(act, ob))
    out = np.empty((len(frames), len(points), 3))
    for i, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        for j, (bone, end) in enumerate(points):
            pb = ob.pose.bones[bone]
            out[i, j] = ob.matrix_world @ (pb.head if end == "head" else pb.tail)
    return out


@pytest.mark.parametrize("role", ROLES)
def test_retargeted_feet_follow_the_demo_feet(metarig_demo, role):
    """As Blender plays them: the metarig's walks are cyclic, the lower of heel and toe is on the walk's
    plane all through stance and slides back at the scaled stride; while the demo foot stands on its
    heel, the metarig's heel follows the demo heel's path scaled by the leg ratio."""
    ob = metarig_demo["armature"]
    walks = demo.load_walks_preset()["walks"]
    frames = range(1, 27)
    pts = _sample(
        ob,
        metarig_demo["walks"][role],
        frames,
        [("heel.02.L", "head"), ("toe.L", "tail"), ("heel.02.R", "head"), ("toe.R", "tail")],
    )
    assert np.abs(pts[0] - pts[-1]).max() < 1e-5
    rig, rig_walks = metarig_demo["reference"]
    ref = _sample(
        rig, rig_walks[role], frames, [("heel.L", "head"), ("toe.L", "tail"), ("heel.R", "head"), ("toe.R", "tail")]
    )
    k = 0.9908 / 0.86
    n = retarget.PLANES[role]  # the walk's unit ground normal
    speed = k * walks[role]["stride"] / 25.0
    d, dr = pts @ n, ref @ n
    for side in (0, 2):
        low, low_ref = d[:, side : side + 2].min(axis=1), dr[:, side : side + 2].min(axis=1)
        stance = np.abs(low_ref) < 1e-4
        assert 14 <= stance[:25].sum() <= 17
        assert np.abs(low[stance]).max() < 1e-4, role  # the stance foot stands on the plane
        assert low[~stance].min() > 0.0
        heel_on = np.abs(d[:, side]) < 1e-4
        for i in range(25):
            if heel_on[i] and heel_on[i + 1]:
                assert pts[i + 1, side, 1] - pts[i, side, 1] == pytest.approx(speed, rel=0.01)
        on_heel = dr[:, side] < dr[:, side + 1] - 0.005  # the demo foot stands on (or swings heel-low)
        shift = pts[on_heel, side] - k * ref[on_heel, side]
        assert np.ptp(shift[:, 1]) < 0.002  # along the walk: the same path, scaled


def test_metarig_bake_grounded_every_frame(metarig_demo):
    built = metarig_demo
    ob, terrain = built["armature"], built["terrain"]
    result = bake(ob, terrain, built["path"], built["walks"], Settings())
    s = result.report["summary"]
    assert s["contacts"] == "Rigify metarig"
    assert s["worst_ground_error_mm"] < 1.0
    frames = np.arange(s["frame_range"][0], s["frame_range"][1] + 1)
    contacts = {
        "left_heel": "heel.02.L:head",
        "left_toe": "toe.L:tail",
        "right_heel": "heel.02.R:head",
        "right_toe": "toe.R:tail",
    }
    lowest = gaps(ob, terrain, contacts, frames).min(axis=1)
    assert np.abs(lowest).max() < 1e-3, f"frame {frames[np.abs(lowest).argmax()]}: {lowest.min()} m"
