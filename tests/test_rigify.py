"""A rig Rigify itself generates from the metarig, the demo walks moved onto its controls (legs in IK),
and its bake refused until Walker bakes onto a generated rig's controls."""

import os
import subprocess
import sys

import bpy
import numpy as np
import pytest
from builders import written

from walker_addon.blender import actions, retarget, rigify
from walker_addon.core.errors import WalkerError
from walker_addon.core.pose import ROLES
from walker_addon.pipeline.bake import bake

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
# the sole's points on the generated rig's ORG- and DEF- bones, and the metarig's bones they stand for
SOLE = (("ORG-heel.02", "heel.02"), ("DEF-foot", "foot"), ("DEF-toe", "toe"))


# the legs' modes the walks are keyed in, and the metarig walks moved onto the controls in each
MODES = {
    "IK": ({"L": "IK", "R": "IK"}, ROLES),
    "FK": ({"L": "FK", "R": "FK"}, ("flat", "downhill")),
    "mixed": ({"L": "IK", "R": "FK"}, ("flat",)),
}


@pytest.fixture(scope="module")
def generated():
    """The metarig demo, a rig generated from it and the metarig's walks keyed on the rig's controls in
    each of MODES (the rig left in IK, as Rigify generates it)."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    built = retarget.build_demo(bpy.context.scene, "rigify-metarig")
    meta = built["armature"]
    built["rig"] = rig = rigify.generate(meta)
    built["moved"] = {}
    for mode in ("FK", "mixed", "IK"):
        legs, roles = MODES[mode]
        walks = {role: built["walks"][role] for role in roles}
        suffix = "" if mode == "IK" else f"_{mode.lower()}"
        built["moved"][mode] = rigify.walks_on_controls(meta, rig, walks, legs, suffix)
    built["rig_walks"] = built["moved"]["IK"]
    yield built
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)


def _keyed_bones(action):
    bag = actions.channelbag(action, action.slots[0])
    return {fc.data_path.split('"')[1] for fc in bag.fcurves}


def _sole(ob, bones, side):
    """(P, 3) the heads and tails of `bones` on one side, in armature space, as Blender poses them."""
    return np.array([list(getattr(ob.pose.bones[f"{b}.{side}"], end)) for b in bones for end in ("head", "tail")])


def test_the_walks_key_only_the_rigs_controls(generated):
    import addon_utils  # importable once bpy is

    rig = generated["rig"]
    assert "rigify" not in bpy.context.preferences.addons and not addon_utils.check("rigify")[1]
    assert [rig.pose.bones[f"{limb}.{s}"]["IK_FK"] for limb in ("thigh_parent", "upper_arm_parent") for s in "LR"] == [
        0.0,
        0.0,
        1.0,
        1.0,
    ]
    for mode, (legs, roles) in MODES.items():
        controls = {control for group in rigify.controls(legs) for control, _ in group}
        assert ("foot_ik.L" in controls, "thigh_fk.R" in controls) == (mode != "FK", mode != "IK")
        for role in roles:
            walk = generated["moved"][mode][role]
            suffix = "" if mode == "IK" else f"_{mode.lower()}"
            assert walk.name == f"rig_{generated['walks'][role].name.removeprefix('metarig_')}{suffix}"
            keyed = _keyed_bones(walk)
            assert keyed == controls
            assert not [b for b in keyed if b.startswith(("ORG-", "MCH-", "DEF-"))]
            assert tuple(walk.frame_range) == tuple(generated["walks"][role].frame_range) and walk.use_cyclic
    assert rig.animation_data.action == generated["rig_walks"]["flat"]


@pytest.mark.parametrize("mode, role", [(mode, role) for mode, (_, roles) in MODES.items() for role in roles])
def test_the_deform_feet_follow_the_metarigs_on_every_frame(generated, mode, role):
    """As Blender plays each walk on both rigs, the legs in IK, in FK or one of each, every point of the
    generated rig's sole (the heel's corners, the ankle, the ball, the toe tip, on its ORG- and DEF-
    bones) stands where the metarig's does."""
    meta, rig = generated["armature"], generated["rig"]
    walk, rig_walk = generated["walks"][role], generated["moved"][mode][role]
    rigify.set_modes(rig, "thigh_parent", MODES[mode][0])
    actions.assign(meta, walk, actions.object_slot(walk, meta))
    actions.assign(rig, rig_walk, actions.object_slot(rig_walk, rig))
    worst = 0.0
    for frame in range(int(walk.frame_range[0]), int(walk.frame_range[1]) + 1):
        bpy.context.scene.frame_set(frame)
        for side in "LR":
            ours = _sole(rig, [b for b, _ in SOLE], side)
            theirs = _sole(meta, [b for _, b in SOLE], side)
            worst = max(worst, float(np.linalg.norm(ours - theirs, axis=1).max()))
    rigify.set_modes(rig, "thigh_parent", MODES["IK"][0])
    assert worst < 0.001, f"{worst * 1000:.2f} mm"  # measured 0.25 mm in IK: Blender's IK, its leg stretch
    actions.assign(meta, generated["walks"]["flat"], actions.object_slot(generated["walks"]["flat"], meta))
    actions.assign(rig, generated["rig_walks"]["flat"], actions.object_slot(generated["rig_walks"]["flat"], rig))


def test_a_moved_foot_ik_key_moves_the_deform_foot(generated):
    """The rig stays live: moving a foot_ik.L key moves the left DEF- foot and toe with it, not the right."""
    rig, walk = generated["rig"], generated["rig_walks"]["flat"]
    bag = actions.channelbag(walk, actions.object_slot(walk, rig))
    curve = bag.fcurves.find('pose.bones["foot_ik.L"].location', index=1)
    bpy.context.scene.frame_set(10)
    left, right = _sole(rig, ["DEF-foot", "DEF-toe"], "L"), _sole(rig, ["DEF-foot", "DEF-toe"], "R")
    key = next(k for k in curve.keyframe_points if k.co[0] == 10)
    key.co[1] += 0.02
    key.handle_left[1] += 0.02
    key.handle_right[1] += 0.02
    try:
        bpy.context.scene.frame_set(11)
        bpy.context.scene.frame_set(10)
        moved = _sole(rig, ["DEF-foot", "DEF-toe"], "L") - left
        assert np.linalg.norm(moved, axis=1) == pytest.approx(np.full(4, 0.02), abs=2e-4)
        assert np.abs(_sole(rig, ["DEF-foot", "DEF-toe"], "R") - right).max() < 1e-6
    finally:
        for attr in ("co", "handle_left", "handle_right"):
            getattr(key, attr)[1] -= 0.02


def test_a_bake_of_a_generated_rig_is_refused_writing_nothing(generated, tmp_path):
    """Until Walker bakes onto a generated rig's controls, it refuses the rig before writing anything:
    the panel's and the Python API's bake, and the command line (exit 2, one line, no file)."""
    rig = generated["rig"]
    before = written()
    with pytest.raises(WalkerError) as e:
        bake(rig, generated["terrain"], generated["path"], generated["rig_walks"])
    message = str(e.value)
    assert message == (
        "armature 'rig' is a rig Rigify generated, whose feet follow its controls (foot_ik, thigh_fk, ...) "
        "through constraints that Walker does not bake onto yet; bake the walks on its metarig instead "
        "(Walker bakes bones keyed directly)"
    )
    assert written() == before and rig.animation_data.action == generated["rig_walks"]["flat"]
    shot, out = tmp_path / "rigify.blend", tmp_path / "out.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot), copy=True)
    args = [sys.executable, CLI, "--blend", str(shot), "--out", str(out), "--armature", "rig"]
    args += ["--terrain", generated["terrain"].name, "--path", generated["path"].name]
    args += [arg for role in ROLES for arg in ("--" + role.replace("_", "-"), generated["rig_walks"][role].name)]
    p = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines() == [f"walker: error: {message}"]
    assert not out.exists()


def test_the_metarig_beside_its_generated_rig_bakes_from_the_command_line(generated, tmp_path):
    """The refusal's advice, taken: in the animator's file (the metarig, the rig generated from it and
    its 200-odd widget meshes) the metarig bakes from the command line with no --terrain, the widgets
    (bones' custom shapes) never taken for the terrain (the bake itself: tests/test_rigs.py)."""
    shot, out = tmp_path / "rigify.blend", tmp_path / "out.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot), copy=True)
    widgets = [ob for ob in bpy.data.objects if ob.type == "MESH" and ob is not generated["terrain"]]
    assert len(widgets) > 100 and all(ob.name.startswith("WGT-") for ob in widgets)
    args = [sys.executable, CLI, "--blend", str(shot), "--out", str(out)]
    args += ["--armature", "metarig", "--path", generated["path"].name]
    args += [arg for role in ROLES for arg in ("--" + role.replace("_", "-"), generated["walks"][role].name)]
    p = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "walker: terrain: 'Terrain' (the only mesh in the file but the bones' custom shapes)" in p.stdout
    with bpy.data.libraries.load(str(out)) as (baked, _):
        assert "metarig_walk" in baked.actions
