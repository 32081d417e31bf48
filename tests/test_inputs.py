"""How the bake reads its inputs: modifiers, curve Z, frame ranges and heel/toe detection."""

import bpy
import builders as B
import numpy as np
import pytest

from walker_addon.blender import demo, read, retarget
from walker_addon.core.errors import WalkerError
from walker_addon.core.names import guess_walks, resolve_contacts
from walker_addon.pipeline import Settings, bake


def test_terrain_modifiers_count(clean_bpy):
    ob = B.rig()
    walks = B.five_walks(ob)
    terrain = B.plane(size=40.0)
    path = B.line(length=3.0)
    flat = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    mod = terrain.modifiers.new("Lift", "DISPLACE")
    mod.strength, mod.mid_level = 0.6, 0.0  # no texture: every vertex moves 0.6 m along its normal (+Z)
    lifted = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, action_name="lifted"))
    g0 = np.array([r["ground"][2] for r in flat.report["frames"]])
    g1 = np.array([r["ground"][2] for r in lifted.report["frames"]])
    np.testing.assert_allclose(g1 - g0, 0.6, atol=1e-5)


def test_poly_path_z_is_ignored(clean_bpy):
    ob = B.rig()
    walks = B.five_walks(ob)
    terrain = B.bumpy()
    pts = [(-6.0, -2.0), (-1.0, 3.0), (4.0, -1.0), (7.0, 2.0)]
    low = B.curve("Low", [(x, y, 0.0) for x, y in pts])
    high = B.curve("High", [(x, y, 5.0 * i) for i, (x, y) in enumerate(pts)])
    a = bake(ob, terrain, low, walks, Settings(contacts=B.CONTACTS, action_name="low"))
    b = bake(ob, terrain, high, walks, Settings(contacts=B.CONTACTS, action_name="high"))
    assert a.report["summary"]["frames"] == b.report["summary"]["frames"]
    np.testing.assert_allclose(
        [r["position"] for r in a.report["frames"]], [r["position"] for r in b.report["frames"]], atol=2e-5
    )  # report rounds to 10 µm


def test_frame_range(clean_bpy):
    ob = B.rig()
    walks = B.five_walks(ob)
    terrain, path = B.plane(), B.line(length=20.0)
    capped = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, frame_start=10, frame_end=60))
    assert capped.report["summary"]["frame_range"] == [10, 60]
    assert capped.report["frames"][0]["position"] == pytest.approx([0.0, 0.0])
    past_end = bake(
        ob,
        terrain,
        B.line("Short", length=2.0),
        walks,
        Settings(contacts=B.CONTACTS, frame_end=500, action_name="short"),
    )
    last = past_end.report["summary"]["frame_range"][1]
    assert last < 500 and any(f"at frame {last}" in w for w in past_end.warnings)
    with pytest.raises(WalkerError, match="empty or reversed"):
        bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, frame_start=5, frame_end=4, action_name="x"))


def test_heel_and_toe_found_on_the_rigify_metarig(clean_bpy):
    # Rigify's own metarig operator, with Rigify enabled for the call only and nothing of it left behind
    names = read.rig(retarget.add_rigify_metarig(bpy.context.scene)).names
    preset, points = resolve_contacts(names)
    assert preset == "Rigify metarig"
    assert points["left_heel"] == ("heel.02.L", "head") and points["right_toe"] == ("toe.R", "tail")


def test_given_contacts_are_checked():
    names = ["foot.L", "foot.R"]
    with pytest.raises(WalkerError, match="no bone 'heel.L'"):
        resolve_contacts(
            names,
            {
                "left_heel": "heel.L:head",
                "left_toe": "foot.L:tail",
                "right_heel": "foot.R:head",
                "right_toe": "foot.R:tail",
            },
        )
    for bad in ("middle", "0/0.1", "0/0.1/nan"):
        with pytest.raises(WalkerError) as exc:
            resolve_contacts(
                names,
                {
                    "left_heel": f"foot.L:{bad}",
                    "left_toe": "foot.L:tail",
                    "right_heel": "foot.R:head",
                    "right_toe": "foot.R:tail",
                },
            )
        assert (
            str(exc.value) == f"contact left_heel='foot.L:{bad}' must be BONE:head, BONE:tail, BONE:sole or BONE:X/Y/Z"
        )
    given = {"left_heel": "foot.L:0/-0.05/0.1", "left_toe": "foot.L:sole", "right_heel": "foot.R:head"}
    points = resolve_contacts(names, given | {"right_toe": "foot.R:tail"})[1]
    assert points["left_heel"] == ("foot.L", (0.0, -0.05, 0.1)) and points["left_toe"] == ("foot.L", "sole")
    with pytest.raises(WalkerError, match="cannot find heel and toe bones"):
        resolve_contacts(names)


def test_walk_names_are_guessed():
    names = ["Walk_Flat", "walk_uphill", "walk_downhill", "walk_cross_left_high", "walk_cross_right_high", "Idle"]
    assert guess_walks(names) == {
        "flat": "Walk_Flat",
        "uphill": "walk_uphill",
        "downhill": "walk_downhill",
        "cross_left_high": "walk_cross_left_high",
        "cross_right_high": "walk_cross_right_high",
    }
    assert "flat" not in guess_walks(["walk_flat_a", "walk_flat_b"])  # ambiguous: not guessed


def test_mirrored_armature_is_refused(clean_bpy):
    ob = B.rig()
    walks = B.five_walks(ob)
    ob.scale = (-1.0, 1.0, 1.0)
    with pytest.raises(WalkerError, match="negative scale"):
        bake(ob, B.plane(), B.line(length=3.0), walks, Settings(contacts=B.CONTACTS))


def test_walk_with_several_slots_needs_one_for_this_rig(clean_bpy):
    ob = B.rig()
    walks = B.five_walks(ob)
    walks["uphill"].slots[0].name_display = "SomeoneElse"
    walks["uphill"].slots.new(id_type="OBJECT", name="Another")
    with pytest.raises(WalkerError, match="has 2 slots and none is assigned to or named after armature 'Rig'"):
        bake(ob, B.plane(), B.line(length=3.0), walks, Settings(contacts=B.CONTACTS))


def test_a_driver_on_a_bone_that_places_a_foot_is_refused(clean_bpy):
    """A driver on the shin (not a contact bone: the bone above the foot) is refused by name before
    anything is written; a driver on an arm, which places no foot, is not."""
    built = demo.build_demo(bpy.context.scene)
    ob, walks = built["armature"], built["walks"]
    driven = ob.pose.bones["shin.L"].driver_add("rotation_quaternion", 1)
    driven.driver.type = "AVERAGE"  # no variables: it drives the channel to 0
    before, playing = B.written(), ob.animation_data.action
    with pytest.raises(WalkerError) as exc:
        bake(ob, built["terrain"], built["path"], walks, Settings(frame_end=40))
    assert str(exc.value) == (
        "bone 'shin.L' of armature 'Walker' has drivers on its transform; Walker evaluates "
        "keyed channels only: remove or bake the drivers"
    )
    assert B.written() == before and "Walker_walk" not in bpy.data.actions
    assert ob.animation_data.action == playing == walks["flat"]
    assert [fc.data_path for fc in ob.animation_data.drivers] == ['pose.bones["shin.L"].rotation_quaternion']
    ob.animation_data.drivers.remove(driven)
    ob.pose.bones["upper_arm.L"].driver_add("rotation_quaternion", 1).driver.type = "AVERAGE"
    result = bake(ob, built["terrain"], built["path"], walks, Settings(frame_end=40))
    assert result.action.name == "Walker_walk" and result.report["summary"]["frames"] == 40


def test_a_parented_armature_is_refused(clean_bpy):
    """An armature under another object is refused before anything is written; unparented, it bakes."""
    ob = B.rig("Hero")
    walks = B.five_walks(ob)
    holder = B.link(bpy.data.objects.new("Holder", None))
    ob.parent = holder
    terrain, path = B.plane(), B.line(length=3.0)
    before = B.written()
    with pytest.raises(WalkerError) as exc:
        bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    assert str(exc.value) == "armature 'Hero' is parented to 'Holder'; clear its parent first"
    assert B.written() == before and "Hero_walk" not in bpy.data.actions
    assert ob.animation_data is None or ob.animation_data.action is None
    ob.parent = None
    assert bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS)).action.name == "Hero_walk"
