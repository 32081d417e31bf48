"""The add-on inside Blender: registration, settings, operators, undo, panels, and the CLI's saved settings.

Registered from the repository (`import walker_addon; walker_addon.register()`) for the whole module.

How pip bpy behaves here (checked on 5.0.1 and 5.3.0):
- An operator whose poll() fails raises RuntimeError "Operator bpy.ops.walker.X.poll() <message>", and
  the message is exactly what poll_message_set received, so poll messages are read from that exception.
- An operator that reports ERROR and returns CANCELLED raises RuntimeError "Error: <report text>"; the
  {'CANCELLED'} itself never reaches Python. INFO and WARNING reports are printed ("Info: ...",
  "Warning: ..."), so they are read from the captured output.
- Undo is off in background mode until ed.undo_push() initialises it; after that it works (see
  test_bake_is_one_undo_step).
- There is no region to draw panels into, so panels draw into a recording stub of UILayout (`Layout`
  below), checked against UILayout's RNA, via Panel.draw(SimpleNamespace(layout=stub), bpy.context).
"""

import json
import math
import os
import re
import subprocess
import sys
from types import SimpleNamespace

import bpy
import builders as B
import evaluate
import numpy as np
import pytest
from evaluate import gaps
from mathutils import Matrix
from test_hierarchy import take

import walker_addon
from walker_addon.blender import actions
from walker_addon.core.grounding import CONTACT_ROLES
from walker_addon.core.pose import ROLES
from walker_addon.pipeline import history
from walker_addon.ui import live, operators, panels, props

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
CLASSES = (*props.classes, *operators.classes, *panels.classes)
OPS = ("bake", "clear_bake", "add_demo", "assign_walks", "detect_contacts", "analyze_course", "make_cycle")


# ------------------------------------------------------------------------------------- fixtures
def _keymap_items():
    kc = bpy.context.window_manager.keyconfigs.addon
    if kc is None:
        return []
    return [(km.name, kmi.idname) for km in kc.keymaps for kmi in km.keymap_items if kmi.idname.startswith("walker.")]


def _state():
    """What registration can leave behind: types, the Object property, app handlers, keymap items."""
    handlers = {
        name: list(getattr(bpy.app.handlers, name))
        for name in dir(bpy.app.handlers)
        if isinstance(getattr(bpy.app.handlers, name), list)
    }
    return {
        "types": {n for n in dir(bpy.types) if n.startswith(("WALKER_", "Walker"))},
        "registered": sorted(c.__name__ for c in CLASSES if c.is_registered),
        "object_prop": hasattr(bpy.types.Object, "walker") or "walker" in bpy.types.Object.bl_rna.properties,
        "handlers": handlers,
        "keymaps": _keymap_items(),
    }


@pytest.fixture(scope="module")
def addon():
    assert not hasattr(bpy.types.Object, "walker"), "Walker was already registered before this module"
    baseline = _state()
    walker_addon.register()
    yield baseline
    walker_addon.unregister()
    assert _state() == baseline


@pytest.fixture
def scene(addon, clean_bpy):
    return bpy.context.scene


def demo():
    assert bpy.ops.walker.add_demo() == {"FINISHED"}
    return bpy.context.active_object


def set_contacts(st, contacts=B.CONTACTS):
    for role, spec in contacts.items():
        bone, end = spec.split(":")
        point = getattr(st, role)
        point.bone, point.end = bone, end


def set_rig(terrain=None, path=None, walks=True, contacts=True, name="Hero"):
    """The builders' rig, active, with its five walks, and the given terrain and path in its settings."""
    ob = B.rig(name)
    st = ob.walker
    if walks:
        for role, action in B.five_walks(ob).items():
            setattr(st, role, action)
    st.terrain, st.path = terrain, path
    if contacts:
        set_contacts(st)
    bpy.context.view_layer.objects.active = ob
    return ob


def poll_message(name):
    """poll() is False and the message poll_message_set received (from the exception pip bpy raises)."""
    op = getattr(bpy.ops.walker, name)
    assert op.poll() is False
    with pytest.raises(RuntimeError) as exc:
        op()
    text = str(exc.value)
    assert text.startswith(f"Operator bpy.ops.walker.{name}.poll() "), text
    return text.split(".poll() ", 1)[1].strip()


def error_of(name, **kw):
    """The ERROR report an operator cancels with (pip bpy raises it as RuntimeError 'Error: ...')."""
    with pytest.raises(RuntimeError) as exc:
        getattr(bpy.ops.walker, name)(**kw)
    text = str(exc.value).strip()
    assert text.startswith("Error: "), text
    return text[len("Error: ") :]


def action_names():
    return sorted(a.name for a in bpy.data.actions)


# --------------------------------------------------------------------------------- registration
def test_register_unregister_three_times_leaves_nothing(addon):
    baseline = addon
    for _ in range(3):
        walker_addon.unregister()
        assert _state() == baseline
        walker_addon.register()
        now = _state()
        assert {f"WALKER_OT_{n}" for n in OPS} <= now["types"]
        assert {c.__name__ for c in panels.classes} <= now["types"]
        assert now["registered"] == sorted(c.__name__ for c in CLASSES)
        assert now["object_prop"]
        added = {name: funcs[len(baseline["handlers"][name]) :] for name, funcs in now["handlers"].items()}
        assert {name: funcs for name, funcs in added.items() if funcs} == {  # live preview's, re-armed on load
            "load_post": [live.on_load],
            "undo_post": [live.on_file_change],
            "redo_post": [live.on_file_change],
        }
        assert now["keymaps"] == baseline["keymaps"] == []
    for name in OPS:  # the operators work again after the cycle
        assert getattr(bpy.ops.walker, name).get_rna_type().identifier == f"WALKER_OT_{name}"


def test_operators_have_one_line_tooltips_and_undo():
    for cls in operators.classes:
        doc = (cls.__doc__ or "").strip()
        assert doc and "\n" not in doc and not doc.endswith("."), (cls.__name__, doc)
        if cls.bl_idname != "walker.analyze_course":  # analyze changes no data; the rest must be undoable
            assert "UNDO" in cls.bl_options, cls.__name__


# -------------------------------------------------------------------------------------- settings
def test_settings_survive_save_and_reload(scene, tmp_path):
    ob = set_rig(contacts=False)
    st = ob.walker
    walks = [getattr(st, r) for r in ROLES]
    mesh, curve = B.plane("Ground"), B.line("Route")
    extra = [B.walk(ob, n) for n in ("old_bake", "older_walk")]
    values = {
        # the slots shuffled, so each must come back as itself, not just "some walk"
        **{r: walks[(i + 2) % 5] for i, r in enumerate(ROLES)},
        "terrain": mesh,
        "path": curve,
        "use_scene_start": False,
        "frame_start": 7,
        "to_path_end": False,
        "frame_end": 99,
        "speed_mode": "FIXED",
        "speed": 2.25,
        "forward_axis": "X",
        "paper": True,
        "action_name": "HeroBake",
        "replace": True,
        "allow_ground_error": 12.5,
        "verify_all": True,
        "baked_action": extra[0],
        "previous_action": extra[1],
        "last_summary": '{"action": "old_bake"}',
        "live_error": "path 'Path' has no splines; draw a curve",
        "live_slot": "OBRig",
        "foot_ik": False,
        "foot_align": False,
        "foot_lock": False,
        "swing_clearance": 0.125,
        "smoothing": False,
        "smoothing_window": 0.75,
        "holes": "hold",
        "root_motion": "bone",
    }
    points = {
        "left_heel": ("foot.L", "tail"),
        "left_toe": ("chest", "tail"),
        "right_heel": ("foot.R", "tail"),
        "right_toe": ("hips", "tail"),
    }
    defaults = props.WalkerSettings.bl_rna.properties
    # live plans the rig as it is set (test_live.py saves and opens a live rig)
    every = {p.identifier for p in defaults if p.identifier not in ("rna_type", "name", "live")}
    assert every == set(values) | set(points), "a WalkerSettings property is missing from this test"
    for key, value in values.items():
        prop = defaults[key]
        if prop.type != "POINTER":
            assert getattr(prop, "default", None) != value, key
        setattr(st, key, value)
        assert getattr(st, key) == value, key  # the pointer polls accepted it
    for role, (bone, end) in points.items():
        getattr(st, role).bone, getattr(st, role).end = bone, end
    expected = {k: (v.name if isinstance(v, bpy.types.ID) else v) for k, v in values.items()}
    path = str(tmp_path / "settings.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    assert "Hero" not in bpy.data.objects
    bpy.ops.wm.open_mainfile(filepath=path)
    st = bpy.data.objects["Hero"].walker
    got = {k: (getattr(st, k).name if isinstance(getattr(st, k), bpy.types.ID) else getattr(st, k)) for k in values}
    assert got == expected
    assert {r: (getattr(st, r).bone, getattr(st, r).end) for r in points} == points


def test_walk_slots_offer_only_actions_that_key_this_rig(scene):
    ob = set_rig(walks=False)
    own = B.walk(ob, "walk_own")
    foreign_bones, slot = actions.new_action("keys_no_bone_of_hero", ob)
    actions.write_fcurve(
        actions.channelbag(foreign_bones, slot, create=True), 'pose.bones["tail"].location', 0, [1, 2], [0.0, 1.0]
    )
    st = ob.walker
    # Python may assign any Action (Blender checks a pointer's poll only in the UI picker), so the
    # picker's poll functions are called directly, as the picker would.
    polls = {name: props.WalkerSettings.__annotations__[name].keywords["poll"] for name in (*ROLES, "terrain", "path")}
    for role in ROLES:
        assert polls[role](st, own) and not polls[role](st, foreign_bones), role
    mesh, curve, empty = B.plane("Ground"), B.line("Route"), B.link(bpy.data.objects.new("Empty", None))
    assert [polls["terrain"](st, o) for o in (mesh, curve, empty, ob)] == [True, False, False, False]
    assert [polls["path"](st, o) for o in (mesh, curve, empty, ob)] == [False, True, False, False]


# ----------------------------------------------------------------------------------------- polls
def test_poll_messages_with_no_active_object(scene):
    bpy.context.view_layer.objects.active = None
    assert poll_message("bake") == "Walker needs an active armature"
    for name in ("clear_bake", "assign_walks", "detect_contacts", "analyze_course"):
        assert poll_message(name) == "Make an armature the active object", name
    assert bpy.ops.walker.add_demo.poll()


def test_poll_messages_with_an_active_mesh(scene):
    bpy.context.view_layer.objects.active = B.plane("Ground")
    assert poll_message("bake") == "Walker needs an active armature"
    for name in ("clear_bake", "assign_walks", "detect_contacts", "analyze_course"):
        assert poll_message(name) == "Make an armature the active object", name


def test_poll_messages_name_what_the_armature_lacks(scene):
    ob = set_rig(walks=False)
    assert poll_message("bake") == "Walker needs the flat walk, terrain, path"  # slope walks may be left out
    assert poll_message("analyze_course") == "Walker needs terrain and path"
    assert poll_message("clear_bake") == "This armature has no Walker bake to clear"
    for role, action in B.five_walks(ob).items():
        setattr(ob.walker, role, action)
    ob.walker.path = B.line("Route")
    assert poll_message("bake") == "Walker needs terrain"
    assert poll_message("analyze_course") == "Walker needs terrain"
    ob.walker.terrain = B.plane("Ground")
    assert bpy.ops.walker.bake.poll() and bpy.ops.walker.analyze_course.poll()
    ob.walker.uphill = None
    assert bpy.ops.walker.bake.poll()
    ob.walker.flat = None
    assert poll_message("bake") == "Walker needs the flat walk"


@pytest.mark.parametrize("rig", ["walker", "rigify-metarig"])
def test_add_demo_leaves_its_armature_active_and_ready_to_bake(scene, rig):
    """Add Walker Demo then Bake Walk, nothing clicked in between: the rig added is the active object,
    the only one selected, and the bake runs (the metarig's used to leave no active object)."""
    other = B.plane("Ground")  # something else in the scene, active and selected before the demo is added
    bpy.context.view_layer.objects.active = other
    other.select_set(True)
    assert bpy.ops.walker.add_demo(rig=rig) == {"FINISHED"}
    ob = bpy.context.active_object
    assert ob is not None and ob.type == "ARMATURE" and ob.walker.terrain is not None
    assert "heel.02.L" in ob.data.bones if rig == "rigify-metarig" else "heel.L" in ob.data.bones
    assert [o.name for o in bpy.context.selected_objects] == [ob.name]
    assert bpy.ops.walker.bake.poll()
    assert bpy.ops.walker.bake() == {"FINISHED"}
    assert ob.animation_data.action.name == f"{ob.name}_walk"


def test_add_demo_on_a_generated_rigify_rig_bakes_only_its_controls(scene, capfd):
    """Rig = Rigify: the rig Rigify generates from the metarig is added active, the only one selected, in
    IK, its Walker settings pointing at the terrain, the path and the five walks keyed on its controls, the
    metarig hidden beside it; Bake Walk then keys the controls alone (no ORG-, MCH- or DEF- bone)."""
    assert bpy.ops.walker.add_demo(rig="rigify") == {"FINISHED"}
    ob, metarig = bpy.context.active_object, bpy.data.objects["metarig"]
    assert ob.name == "rig" and [o.name for o in bpy.context.selected_objects] == ["rig"]
    assert "Added the Walker demo: armature 'rig', terrain 'Terrain', path 'Path'" in capfd.readouterr().out
    assert metarig.hide_get() and not ob.hide_get()
    assert [ob.pose.bones[f"thigh_parent.{side}"]["IK_FK"] for side in "LR"] == [0.0, 0.0]
    st = ob.walker
    assert (st.terrain.name, st.path.name) == ("Terrain", "Path")
    assert [getattr(st, role).name for role in ROLES] == [f"rig_walk_{role}" for role in ROLES]
    assert (st.left_heel.bone, st.left_toe.bone) == ("ORG-heel.02.L", "ORG-toe.L")
    assert bpy.ops.walker.bake() == {"FINISHED"}
    action = ob.animation_data.action
    assert action.name == "rig_walk" and st.baked_action == action
    keyed = {path.split('"')[1] for path, _ in evaluate.keys(action) if path.startswith("pose.bones")}
    assert {"torso", "foot_ik.L", "foot_ik.R", "toe_ik.L", "toe_ik.R"} <= keyed
    assert not [b for b in keyed if b.startswith(("ORG-", "MCH-", "DEF-"))]


def test_add_demo_poll_needs_object_mode(scene):
    B.rig("Hero")  # leaves it active
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        assert poll_message("add_demo") == "Switch to Object Mode first"
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")


# ----------------------------------------------------------------------------------------- bakes
def test_bake_assigns_and_clear_bake_restores(scene, capfd):
    ob = demo()
    st = ob.walker
    before = ob.animation_data.action
    assert before is not None and before.name == "walk_flat"
    names = action_names()
    assert bpy.ops.walker.bake() == {"FINISHED"}
    out = capfd.readouterr().out
    assert f"Info: Baked '{ob.name}_walk': " in out
    assert action_names() == sorted(names + [f"{ob.name}_walk"])
    assert ob.animation_data.action.name == f"{ob.name}_walk" and ob.animation_data.action_slot is not None
    assert st.baked_action == ob.animation_data.action and st.previous_action == before
    summary = json.loads(st.last_summary)
    assert summary["action"] == f"{ob.name}_walk" and summary["frames"] > 100
    assert summary["worst_ground_error_mm"] < 1.0

    assert bpy.ops.walker.clear_bake() == {"FINISHED"}
    assert "Info: Removed 'Walker_walk'; 'walk_flat' is assigned again" in capfd.readouterr().out
    assert action_names() == names
    assert ob.animation_data.action == before
    assert ob.animation_data.action_slot == actions.object_slot(before, ob)
    assert st.baked_action is None and st.previous_action is None and st.last_summary == ""
    assert poll_message("clear_bake") == "This armature has no Walker bake to clear"


def test_rebake_replaces_its_own_last_bake(scene):
    ob = demo()
    before = ob.animation_data.action
    names = action_names()
    for _ in range(2):
        assert bpy.ops.walker.bake() == {"FINISHED"}
    assert action_names() == sorted(names + [f"{ob.name}_walk"])
    assert ob.animation_data.action.name == f"{ob.name}_walk"
    assert ob.walker.previous_action == before  # not the first bake
    assert bpy.ops.walker.clear_bake() == {"FINISHED"}
    assert ob.animation_data.action == before and action_names() == names


def test_bake_error_cancels_and_writes_nothing(scene):
    ob = set_rig(terrain=B.plane("Small", size=10.0), path=B.line("Long", length=30.0))
    flat = ob.walker.flat
    actions.assign(ob, flat, actions.object_slot(flat, ob) or flat.slots[0])
    names = action_names()
    assert bpy.ops.walker.bake.poll()
    msg = error_of("bake")
    assert msg.startswith("terrain 'Small' has no ground under path 'Long' at frames "), msg
    assert action_names() == names
    assert ob.animation_data.action == flat
    st = ob.walker
    assert st.baked_action is None and st.previous_action is None and st.last_summary == ""


def test_bake_error_for_a_base_walk_name(scene):
    ob = set_rig(terrain=B.plane("Ground"), path=B.line("Route"))
    ob.walker.action_name = "walk_flat"
    names = action_names()
    assert error_of("bake") == "output Action 'walk_flat' is one of the base walks; choose another --action-name"
    assert action_names() == names and ob.walker.baked_action is None


# ----------------------------------------------------------------------------------- helpers ops
def test_assign_walks_fills_the_five_slots(scene, capfd):
    ob = set_rig(walks=False)
    walks = B.five_walks(ob)
    decoy, slot = actions.new_action("walk_flat_of_another_rig", ob)  # keys no bone of Hero: not a candidate
    actions.write_fcurve(
        actions.channelbag(decoy, slot, create=True), 'pose.bones["tail"].location', 0, [1, 2], [0.0, 1.0]
    )
    bpy.context.view_layer.objects.active = ob
    assert bpy.ops.walker.assign_walks() == {"FINISHED"}
    assert {r: getattr(ob.walker, r) for r in ROLES} == walks
    assert "Info: Assigned flat: walk_flat, uphill: walk_uphill" in capfd.readouterr().out
    # Nothing left to fill: an ERROR, and the slots stay.
    msg = error_of("assign_walks")
    assert msg.startswith("No Action of armature 'Hero' matched an empty slot by name"), msg
    ob.walker.flat = walks["uphill"]
    assert bpy.ops.walker.assign_walks(overwrite=True) == {"FINISHED"}
    assert ob.walker.flat == walks["flat"]


def test_detect_contacts_on_the_demo_rig(scene, capfd):
    ob = demo()
    for role in CONTACT_ROLES:
        getattr(ob.walker, role).bone, getattr(ob.walker, role).end = "", "head"
    assert ob.walker.contacts() is None
    assert bpy.ops.walker.detect_contacts() == {"FINISHED"}
    assert "Info: Heel and toe points from the Walker demo bone names" in capfd.readouterr().out
    assert ob.walker.contacts() == {
        "left_heel": "heel.L:head",
        "left_toe": "toe.L:tail",
        "right_heel": "heel.R:head",
        "right_toe": "toe.R:tail",
    }


def test_detect_contacts_on_unknown_bones_is_an_error(scene):
    ob = set_rig(contacts=False)  # feet that are root bones: no legs in the hierarchy
    assert error_of("detect_contacts").startswith(
        "armature 'Hero': cannot find heel and toe bones by name, nor two legs in its hierarchy"
    )
    assert ob.walker.contacts() is None
    ob.walker.flat = None  # no walk to find legs with: the names alone
    assert error_of("detect_contacts").startswith("cannot find heel and toe bones on this armature")


def test_detect_contacts_finds_the_legs_of_a_biped_take_from_its_hierarchy(scene, capfd):
    ob, walks = take("biped")
    ob.walker.flat = walks["flat"]
    assert bpy.ops.walker.detect_contacts() == {"FINISHED"}
    legs = "left leg Bip01_L_Thigh > Bip01_L_Calf > Bip01_L_Foot > Bip01_L_Toe0, right leg Bip01_R_Thigh > "
    legs += "Bip01_R_Calf > Bip01_R_Foot > Bip01_R_Toe0"
    assert f"Info: Heel and toe points on the legs found from the hierarchy: {legs}" in capfd.readouterr().out
    assert ob.walker.contacts() == {
        "left_heel": "Bip01_L_Foot:sole",
        "left_toe": "Bip01_L_Toe0:sole",
        "right_heel": "Bip01_R_Foot:sole",
        "right_toe": "Bip01_R_Toe0:sole",
    }


def _ranges(out):
    m = re.search(r"θ (-?\d+\.\d)° to (-?\d+\.\d)°, φ (-?\d+\.\d)° to (-?\d+\.\d)°", out)
    assert m, out
    return [float(v) for v in m.groups()]


def test_analyze_course_ranges_and_off_terrain(scene, capfd):
    # A 10 m square tilted 10° (descending toward +X), a 30 m line along +X from its centre.
    slope = B.plane("Slope", size=10.0, matrix=Matrix.Rotation(math.radians(10.0), 4, "Y"))
    set_rig(terrain=slope, path=B.line("Long", length=30.0))
    names = action_names()
    assert bpy.ops.walker.analyze_course() == {"FINISHED"}
    out = capfd.readouterr().out
    assert "Info: Path 'Long': 30.00 m; θ " in out
    t0, t1, p0, p1 = _ranges(out)
    assert abs(abs(t0) - 10.0) <= 0.05 and abs(abs(t1) - 10.0) <= 0.05 and t0 * t1 > 0  # downhill all along
    assert abs(p0) <= 0.05 and abs(p1) <= 0.05
    m = re.search(r"Warning: Off terrain 'Slope' at (\d+\.\d)-(\d+\.\d) m along the path", out)
    assert m, out
    edge = 5.0 * math.cos(math.radians(10.0))  # 4.92 m: where the tilted square ends under the path
    assert abs(float(m.group(1)) - edge) <= 0.1 and float(m.group(2)) == 30.0
    assert "Steeper" not in out
    assert action_names() == names  # analysing bakes nothing


def test_analyze_course_steep_stretches(scene, capfd):
    steep = B.plane("Cliff", size=10.0, matrix=Matrix.Rotation(math.radians(60.0), 4, "Y"))
    set_rig(terrain=steep, path=B.line("Short", start=(-1, 0, 0), length=2.0))
    assert bpy.ops.walker.analyze_course() == {"FINISHED"}
    out = capfd.readouterr().out
    t0, t1, _, _ = _ranges(out)
    assert abs(abs(t0) - 60.0) <= 0.05 and abs(abs(t1) - 60.0) <= 0.05
    assert "Warning: Steeper than 45° at 0.0-2.0 m along the path" in out
    assert "Off terrain" not in out


def test_analyze_course_on_the_demo(scene, capfd):
    demo()
    assert bpy.ops.walker.analyze_course() == {"FINISHED"}
    out = capfd.readouterr().out
    t0, t1, p0, p1 = _ranges(out)
    assert t0 < -10 < 10 < t1 and p0 < -10 < 10 < p1  # the demo climbs, descends and crosses slopes
    assert "Off terrain" not in out and "Steeper" not in out


# ------------------------------------------------------------------------------------------ undo
def test_bake_is_one_undo_step(scene):
    """pip bpy runs in background mode, where undo is off until `ed.undo_push()` initialises it
    (ed.undo's poll says so: "Undo disabled at startup in background-mode (call `ed.undo_push()` to
    explicitly initialize the undo-system)"). After that, operators called with undo=True (the second
    positional argument of a bpy.ops call) push their own step, and ed.undo / ed.redo work."""
    bpy.ops.ed.undo_push(message="Walker test start")
    assert bpy.ops.walker.add_demo("EXEC_DEFAULT", True) == {"FINISHED"}
    if not bpy.ops.ed.undo.poll():
        pytest.skip("headless undo: ed.undo.poll() is False after ed.undo_push() and an undoable operator")
    rig = bpy.context.active_object.name
    names = action_names()
    assert bpy.ops.walker.bake("EXEC_DEFAULT", True) == {"FINISHED"}
    assert bpy.data.objects[rig].animation_data.action.name == f"{rig}_walk"

    assert bpy.ops.ed.undo() == {"FINISHED"}  # one step takes the whole bake back ...
    ob = bpy.data.objects[rig]  # undo reloads the data: old Python references are gone
    assert action_names() == names
    assert ob.animation_data.action.name == "walk_flat"
    assert ob.walker.baked_action is None and ob.walker.previous_action is None and ob.walker.last_summary == ""
    assert ob.walker.flat is not None and ob.walker.terrain is not None  # ... and only the bake

    assert bpy.ops.ed.redo() == {"FINISHED"}
    ob = bpy.data.objects[rig]
    assert action_names() == sorted(names + [f"{rig}_walk"])
    assert ob.animation_data.action.name == f"{rig}_walk" and ob.walker.baked_action == ob.animation_data.action

    assert bpy.ops.ed.undo() == {"FINISHED"} and bpy.ops.ed.undo() == {"FINISHED"}  # and the demo before it
    assert rig not in bpy.data.objects


# ---------------------------------------------------------------------------------------- panels
class Layout:
    """A recording stand-in for UILayout: there is no window (no region to draw into) in pip bpy.

    Every call is checked against UILayout's RNA: the function and keyword names, icon names, that a
    prop()'s property exists on its data and that an operator() is registered. Calls are recorded
    with whether the layout they were made on (or any parent) was flagged alert / inactive.
    """

    FUNCS = bpy.types.UILayout.bl_rna.functions
    ATTRS = {p.identifier for p in bpy.types.UILayout.bl_rna.properties}
    ICONS = set(bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items.keys())
    SUBLAYOUTS = ("row", "column", "box", "split", "column_flow", "grid_flow")

    def __init__(self, log=None, parent=None, kind="layout"):
        object.__setattr__(self, "_log", [] if log is None else log)
        object.__setattr__(self, "_parent", parent)
        object.__setattr__(self, "_kind", kind)
        object.__setattr__(self, "_attrs", {})

    def __setattr__(self, name, value):
        assert name in self.ATTRS, f"UILayout has no attribute {name!r}"
        self._attrs[name] = value

    def _flag(self, name, default):
        node = self
        while node is not None:
            if name in node._attrs and node._attrs[name] != default:
                return node._attrs[name]
            node = node._parent
        return default

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        if name in self.ATTRS:
            return self._attrs.get(name)
        assert name in self.FUNCS, f"UILayout has no function {name!r}"
        params = [p.identifier for p in self.FUNCS[name].parameters if not p.is_output]

        def call(*args, **kw):
            assert len(args) <= len(params), (name, args)
            bound = dict(zip(params, args))
            assert not set(bound) & set(kw), (name, bound, kw)
            bound.update(kw)
            unknown = set(bound) - set(params)
            assert not unknown, f"UILayout.{name}() has no parameter(s) {sorted(unknown)}"
            if bound.get("icon", "NONE") != "NONE":
                assert bound["icon"] in self.ICONS, f"unknown icon {bound['icon']!r}"
            if name in ("prop", "prop_search"):
                assert bound["property"] in bound["data"].bl_rna.properties, (name, bound["property"])
            if name == "prop_search":
                assert bound["search_property"] in bound["search_data"].bl_rna.properties
            if name == "operator":
                mod, op = bound["operator"].split(".")
                getattr(getattr(bpy.ops, mod), op).get_rna_type()  # raises if not registered
            if name in self.SUBLAYOUTS:
                return Layout(self._log, self, name)
            self._log.append(
                SimpleNamespace(
                    func=name,
                    args=bound,
                    alert=bool(self._flag("alert", False)),
                    active=self._flag("active", True),
                    within=self._kind,
                )
            )
            return SimpleNamespace()  # an operator's properties: nothing to set here

        return call

    # queries over what was drawn
    def calls(self, func):
        return [c for c in self._log if c.func == func]

    def props(self):
        return {c.args["property"]: c for c in self._log if c.func in ("prop", "prop_search")}

    def operators(self):
        return [c.args["operator"] for c in self.calls("operator")]

    def labels(self):
        return [c.args.get("text", "") for c in self.calls("label")]


def draw(panel_cls):
    layout = Layout()
    panel_cls.draw(SimpleNamespace(layout=layout), bpy.context)
    return layout


def test_panels_draw_with_no_active_object(scene):
    bpy.context.view_layer.objects.active = None
    main = draw(panels.WALKER_PT_main)
    assert main.labels() == ["Select an armature to bake"]
    assert main.operators() == ["walker.add_demo"]
    for cls in panels.classes[1:]:
        assert cls.poll(bpy.context) is False, cls.__name__
    assert all(
        cls.bl_space_type == "VIEW_3D" and cls.bl_region_type == "UI" and cls.bl_category == "Walker"
        for cls in panels.classes
    )
    assert {cls.bl_parent_id for cls in panels.classes[1:]} == {"WALKER_PT_main"}


def test_panels_draw_for_an_empty_armature(scene):
    ob = set_rig(walks=False, contacts=False)
    for cls in panels.classes[1:]:
        assert cls.poll(bpy.context), cls.__name__
    main = draw(panels.WALKER_PT_main)
    gaps = history.missing(ob)
    assert len(gaps) == 4 and gaps[-1] == "heel and toe points"
    assert main.labels() == ["Needs:", *gaps]
    assert all(c.alert and c.within == "box" for c in main.calls("label"))
    assert main.operators() == ["walker.bake", "walker.add_demo"]

    walks = draw(panels.WALKER_PT_walks).props()
    assert list(walks) == list(ROLES) and walks["flat"].alert  # the slope walks are shown left out
    assert [walks[r].args.get("text") for r in ROLES[1:]] == [
        "Uphill (left out)",
        "Downhill (left out)",
        "Across, Left High (left out)",
        "Across, Right High (left out)",
    ]
    assert not any(walks[r].alert for r in ROLES[1:])
    course = draw(panels.WALKER_PT_course)
    p = course.props()
    assert p["terrain"].alert and p["path"].alert
    assert not p["frame_start"].active and not p["frame_end"].active  # scene start, path end by default
    assert "speed" not in p and course.operators() == ["walker.analyze_course"]
    feet = draw(panels.WALKER_PT_feet)
    assert feet.labels() == ["Found from bone names at bake time"]
    assert [c.args["text"] for c in feet.calls("prop_search")] == ["Left Heel", "Left Toe", "Right Heel", "Right Toe"]
    assert feet.operators() == ["walker.detect_contacts"] and "paper" in feet.props()
    output = draw(panels.WALKER_PT_output)
    assert output.props()["action_name"].args["placeholder"] == "Hero_walk"
    assert output.operators() == ["walker.bake", "walker.clear_bake"] and output.labels() == []


def test_panels_draw_for_a_baked_demo(scene):
    ob = demo()
    assert bpy.ops.walker.bake() == {"FINISHED"}
    st = ob.walker
    st.speed_mode = "FIXED"
    st.use_scene_start = False
    main = draw(panels.WALKER_PT_main)
    assert main.labels() == [] and main.operators() == ["walker.bake", "walker.add_demo"]
    walks = draw(panels.WALKER_PT_walks)
    assert list(walks.props()) == list(ROLES) and not any(c.alert for c in walks.props().values())
    assert walks.operators() == ["walker.assign_walks", "walker.make_cycle"]
    p = draw(panels.WALKER_PT_course).props()
    assert set(p) == {
        "terrain",
        "path",
        "use_scene_start",
        "frame_start",
        "to_path_end",
        "frame_end",
        "speed_mode",
        "speed",
        "forward_axis",
        "holes",
    }
    assert not p["terrain"].alert and not p["path"].alert and p["frame_start"].active
    feet = draw(panels.WALKER_PT_feet)
    assert feet.labels() == []
    assert [c.args["data"].bone for c in feet.calls("prop_search")] == ["heel.L", "toe.L", "heel.R", "toe.R"]
    output = draw(panels.WALKER_PT_output)
    s = st.summary()
    labels = output.labels()
    assert labels[0] == f"Last bake: {ob.name}_walk"
    assert labels[1] == f"Frames {s['frame_range'][0]}-{s['frame_range'][1]} ({s['frames']})"
    assert labels[2].startswith("θ ") and labels[3].startswith("φ ")
    assert labels[4].startswith("Worst ground error ") and labels[5].startswith("Penetration ")
    assert labels[6].startswith("Stance drift ") and labels[7].startswith("Baked in ")
    assert output.operators() == ["walker.bake", "walker.clear_bake"]


def test_make_walk_cycle_cuts_a_take_that_bakes_from_the_panel(scene, capfd):
    """Make Walk Cycle (Base Walks panel) cuts the take's steady stretch into a cyclic Action that bakes
    from the panel as the flat walk, every frame on the ground; a take of another rig is refused,
    writing nothing."""
    import takes as T

    scene.render.fps, scene.render.fps_base = T.FPS, 1.0
    ob = demo()
    T.take(ob)
    assert "walker.make_cycle" in draw(panels.WALKER_PT_walks).operators()
    before = action_names()
    assert error_of("make_cycle", take="walk_none") == (
        "no Action named 'walk_none' in the file; pick the take to cut the cycle from"
    )
    other = B.rig("Other")
    other.data.bones["hips"].name = "pelvis"
    bpy.context.view_layer.objects.active = ob
    other_take, slot = actions.new_action("other_take", other)
    actions.write_fcurve(
        actions.channelbag(other_take, slot, create=True), 'pose.bones["pelvis"].location', 1, [1, 2], [0, 1]
    )
    assert error_of("make_cycle", take="other_take") == (
        "Action 'other_take' keys no bone of armature 'Walker'; pick a take recorded on this rig"
    )
    assert action_names() == sorted([*before, "other_take"])

    assert bpy.ops.walker.make_cycle(take="take", cycle_name="walk_taken") == {"FINISHED"}
    cycle = bpy.data.actions["walk_taken"]
    assert cycle.use_cyclic and tuple(cycle.frame_range) == (1, T.FPS + 1)
    st = ob.walker
    st.flat = cycle
    capfd.readouterr()
    assert bpy.ops.walker.bake() == {"FINISHED"}
    assert "Warning" not in capfd.readouterr().out  # the cycle is cyclic by Walker's own check, and in step
    s = st.summary()
    frames = range(s["frame_range"][0], s["frame_range"][1] + 1)
    heights = gaps(ob, st.terrain, {r: f"{p.bone}:{p.end}" for r in CONTACT_ROLES for p in [getattr(st, r)]}, frames)
    assert np.abs(heights.min(axis=1)).max() < 0.001  # every frame stands on the ground, within 1 mm


# ------------------------------------------------------------------------------------------- CLI
def test_cli_takes_the_saved_settings(scene, tmp_path):
    """Only --blend/--out: the rig, terrain, path, walks, contacts, speed, axis and frames come from the
    armature's Walker settings (the file has decoys, so guessing by type or name could not find them)."""
    ob = set_rig(terrain=B.plane("Ground"), path=B.line("Route", length=10.0))
    B.plane("Decoy")
    B.line("OtherRoute", heading_deg=90.0)
    B.walk(ob, "flat_decoy")  # two Actions now match "flat" by name
    st = ob.walker
    st.use_scene_start, st.frame_start = False, 5
    st.to_path_end, st.frame_end = False, 40
    st.speed_mode, st.speed = "FIXED", 1.0
    st.forward_axis = "X"
    st.action_name = "HeroBake"
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 24, 1.0
    blend, out = str(tmp_path / "saved.blend"), str(tmp_path / "out.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    p = subprocess.run(
        [sys.executable, CLI, "--blend", blend, "--out", out], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert p.returncode == 0, p.stdout + p.stderr
    for line in ["terrain: 'Ground'", "path: 'Route'", *(f"{r} walk: 'walk_{r}'" for r in ROLES)]:
        assert f"walker: {line} (from the armature's Walker settings)" in p.stdout, p.stdout
    assert "walker: baked 'HeroBake': 36 frames" in p.stdout

    bpy.ops.wm.open_mainfile(filepath=out)
    hero = bpy.data.objects["Hero"]
    action = hero.animation_data.action
    assert action.name == "HeroBake" and tuple(action.frame_range) == (5.0, 40.0)
    bag = actions.channelbag(action, hero.animation_data.action_slot)
    x = bag.fcurves.find("location", index=0)
    assert abs(x.evaluate(5) - 0.0) < 1e-5 and abs(x.evaluate(40) - 35 / 24) < 1e-4  # 1 m/s at 24 fps
    assert hero.rotation_mode == "XYZ"
    yaw = bag.fcurves.find("rotation_euler", index=2)
    assert abs(yaw.evaluate(5)) < 1e-5  # forward X already faces the path's +X: no turn


# ------------------------------------------------------------------- the panel and the CLI agree
def test_cli_rebakes_a_file_baked_in_the_panel(scene, tmp_path):
    """The command line bakes again a file baked in the panel, from the settings saved in it (cut here
    to 80 frames, so its bake is told from the panel's): in its output the re-bake is the one Action of
    that name (no `.001` copy: the panel's is gone), it is assigned and recorded, the walk played before
    the panel's bake is still the one Clear Bake gives back, and as Blender plays the re-bake the
    lowest contact point is on the terrain on every frame."""
    ob = demo()
    assert bpy.ops.walker.bake() == {"FINISHED"}
    names = action_names()
    panel_range = tuple(ob.animation_data.action.frame_range)
    assert ob.walker.previous_action.name == "walk_flat" and panel_range[1] > 200
    ob.walker.to_path_end, ob.walker.frame_end = False, 80
    blend, again = str(tmp_path / "baked.blend"), str(tmp_path / "again.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    p = subprocess.run(
        [sys.executable, CLI, "--blend", blend, "--out", again], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert p.returncode == 0, p.stderr
    assert "walker: baked 'Walker_walk': 80 frames" in p.stdout, p.stdout

    bpy.ops.wm.open_mainfile(filepath=again)
    ob = bpy.data.objects["Walker"]
    st, action = ob.walker, ob.animation_data.action
    assert action_names() == names  # the five walks and one Walker_walk
    assert action.name == "Walker_walk" and tuple(action.frame_range) == (1.0, 80.0) != panel_range
    assert ob.animation_data.action_slot == actions.object_slot(action, ob)
    assert st.baked_action == action and st.previous_action == bpy.data.actions["walk_flat"]
    assert json.loads(st.last_summary)["frames"] == 80
    frames = np.arange(1, 81)
    lowest = gaps(ob, st.terrain, st.contacts(), frames).min(axis=1)
    assert np.abs(lowest).max() < 1e-3, f"frame {frames[np.abs(lowest).argmax()]}: {lowest[np.abs(lowest).argmax()]} m"
    bpy.context.scene.frame_set(1)
    start = ob.matrix_world.translation.copy()
    bpy.context.scene.frame_set(80)
    assert (ob.matrix_world.translation - start).length > 2.5  # about 1.35 m/s for 79 frames at 25 fps: it walks


def test_panel_rebakes_and_clears_a_cli_bake(scene, tmp_path):
    """A file baked by the command line, baked again in the panel: the panel's bake takes the place of
    the CLI's (one Action of that name, a new one, assigned and recorded; the CLI's is gone from
    bpy.data.actions), and Clear Bake gives back the walk the rig played before either bake."""
    demo()
    names = action_names()  # the five walks
    blend, out = str(tmp_path / "demo.blend"), str(tmp_path / "cli.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    p = subprocess.run(
        [sys.executable, CLI, "--blend", blend, "--out", out], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert p.returncode == 0, p.stderr
    bpy.ops.wm.open_mainfile(filepath=out)
    ob = bpy.data.objects["Walker"]
    bpy.context.view_layer.objects.active = ob
    st, flat = ob.walker, bpy.data.actions["walk_flat"]
    cli_bake = ob.animation_data.action
    assert cli_bake.name == "Walker_walk" and st.baked_action == cli_bake and st.previous_action == flat
    assert action_names() == sorted(names + ["Walker_walk"])
    cli_uid = cli_bake.session_uid  # the Python reference dies with the Action: keep its id
    assert bpy.ops.walker.clear_bake.poll()

    assert bpy.ops.walker.bake() == {"FINISHED"}
    assert action_names() == sorted(names + ["Walker_walk"])  # one of that name: no .001, no replaced copy
    panel_bake = bpy.data.actions["Walker_walk"]
    assert panel_bake.session_uid != cli_uid and cli_uid not in {a.session_uid for a in bpy.data.actions}
    assert ob.animation_data.action == panel_bake and st.baked_action == panel_bake
    assert ob.animation_data.action_slot == actions.object_slot(panel_bake, ob)
    assert st.previous_action == flat  # still the walk before the CLI's bake, not the CLI's bake
    bag = actions.channelbag(panel_bake, ob.animation_data.action_slot)
    assert len(bag.fcurves) > 50 and all(
        len(fc.keyframe_points) == json.loads(st.last_summary)["frames"] for fc in bag.fcurves
    )

    assert bpy.ops.walker.clear_bake() == {"FINISHED"}
    assert action_names() == names
    assert ob.animation_data.action == flat and ob.animation_data.action_slot == actions.object_slot(flat, ob)
    assert st.baked_action is None and st.previous_action is None and st.last_summary == ""


def test_unfindable_heel_and_toe_are_flagged_before_baking(scene):
    ob = set_rig(terrain=B.plane("Ground"), path=B.line("Route"), contacts=False)  # bones foot.L / foot.R
    assert history.missing(ob) == ["heel and toe points"]
    with pytest.raises(RuntimeError, match="poll.. Walker needs heel and toe points"):
        bpy.ops.walker.bake()
