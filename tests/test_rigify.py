"""A rig Rigify itself generates from the metarig, the demo walks moved onto its controls (legs in IK,
in FK, one of each), and the rig baked on its controls (issue 15): measured as Blender plays every
frame of the bake, at the deform bones, the rig left live."""

import os
import subprocess
import sys

import bpy
import mocap
import numpy as np
import pytest
from evaluate import ground_height
from real_take import measure

from walker_addon.blender import actions, retarget, rigify
from walker_addon.core.pose import ROLES
from walker_addon.pipeline import Settings, bake

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
# the sole's points on the generated rig's ORG- and DEF- bones, and the metarig's bones they stand for:
# the heel's corners (the rig has no DEF- heel), the ankle, the ball, the toe tip
SOLE = (("ORG-heel.02", "heel.02"), ("DEF-foot", "foot"), ("DEF-toe", "toe"))
ENDS = ("head", "tail")
# the four contact points (each foot's heel and toe, as CONTACT_ROLES) and the balls, as indices
# into a side's sole points (bone by bone, head then tail): ORG-heel.02's head, DEF-toe's tail and head
HEEL, TIP, BALL = 0, 5, 4

# the legs' modes the walks are keyed in, and the metarig walks moved onto the controls in each
MODES = {
    "IK": ({"L": "IK", "R": "IK"}, ROLES),
    "FK": ({"L": "FK", "R": "FK"}, ("flat", "downhill")),
    "mixed": ({"L": "IK", "R": "FK"}, ("flat",)),
}
# keys a frame of the walks on the controls (walks_on_controls's steps). Keying the IK walks 2 or 4 times
# a frame changes nothing the bake comparison measures (15.47, 15.47, 15.46 mm apart at most at 1, 2, 4,
# for 50, 80, 120 s of fixture), so they are keyed once; the mixed walk twice, to keep the steps in use.
STEPS = {"IK": 1, "FK": 1, "mixed": 2}
# the controls a bake places from the skeleton, besides those the walks key: the body's, each leg's
PLACING = {"body": ("torso", "root"), "IK": ("foot_ik", "toe_ik"), "FK": ("thigh_fk", "shin_fk", "foot_fk", "toe_fk")}

UNDER = 0.002  # m: a sole point may be this far under the terrain, no more
FLOAT = DRIFT = 5.0  # mm: stance float and drift medians
SKATING = 0.02  # GMD's skating ratio
SAME_FEET = 0.005  # m: the rig's deform feet from the metarig's, baked from the same walks
MOVE, MOVED = 0.02, 2e-4  # m: a foot_ik key moved, and how near the deform foot follows it


@pytest.fixture(scope="module")
def generated():
    """The metarig demo, a rig generated from the metarig and the metarig's walks
    keyed on the rig's controls in each of MODES (the rig left in IK, as Rigify generates it); the
    bakes made of them, kept as they are made (`_baked`)."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    built = retarget.build_demo(bpy.context.scene, "rigify-metarig")
    meta = built["armature"]
    built["rig"] = rig = rigify.generate(meta)
    built["courses"] = {"demo": (built["terrain"], built["path"])}
    built["moved"] = {}
    for mode in ("FK", "mixed", "IK"):
        legs, roles = MODES[mode]
        walks = {role: built["walks"][role] for role in roles}
        suffix = "" if mode == "IK" else f"_{mode.lower()}"
        built["moved"][mode] = rigify.walks_on_controls(meta, rig, walks, legs, suffix, STEPS[mode])
    built["rig_walks"] = built["moved"]["IK"]
    built["bakes"] = {}
    yield built
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)


def _baked(generated, mode, course, on="rig"):
    """The Result of MODES[mode]'s walks baked on `course` onto the generated rig (its legs set in the
    mode) or the metarig (`on` "metarig"), each bake made once."""
    key = (on, mode, course)
    if key not in generated["bakes"]:
        rig = on == "rig"
        ob = generated["rig"] if rig else generated["armature"]
        walks = generated["moved"][mode] if rig else {r: generated["walks"][r] for r in MODES[mode][1]}
        if rig:
            rigify.set_modes(ob, "thigh_parent", MODES[mode][0])
        settings = Settings(action_name=f"{on}_{mode}_{course}")
        generated["bakes"][key] = bake(ob, *_course(generated, course), walks, settings)
    return generated["bakes"][key]


def _course(generated, course):
    """(terrain, path) of the demo course or of the bumpy one ("bumps": tests/mocap.py's), built once."""
    if course not in generated["courses"]:
        generated["courses"][course] = mocap.course()
    return generated["courses"][course]


def _play(ob, result):
    """`ob` playing its bake's Action (the slot it was baked with), its legs in the bake's modes."""
    action = result.action
    actions.assign(ob, action, actions.object_slot(action, ob))
    return np.arange(result.report["summary"]["frame_range"][0], result.report["summary"]["frame_range"][1] + 1)


def _soles(frames, *posed):
    """[(F, 2, P, 3)] for each (armature, bones) of `posed`: the world heads and tails of its `bones` on
    each side, as Blender plays each frame."""
    out = [np.empty((len(frames), 2, len(ENDS) * len(bones), 3)) for _, bones in posed]
    for i, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        for (ob, bones), got in zip(posed, out):
            for s, side in enumerate("LR"):
                pbs = [ob.pose.bones[f"{b}.{side}"] for b in bones]
                got[i, s] = [ob.matrix_world @ getattr(pb, end) for pb in pbs for end in ENDS]
    return out


def _keyed_bones(action, slot=None):
    bag = actions.channelbag(action, slot or action.slots[0])
    return {fc.data_path.split('"')[1] for fc in bag.fcurves if fc.data_path.startswith("pose.bones")}


def _sole(ob, bones, side):
    """(P, 3) the heads and tails of `bones` on one side, in armature space, as Blender poses them."""
    return np.array([list(getattr(ob.pose.bones[f"{b}.{side}"], end)) for b in bones for end in ENDS])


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
            bag = actions.channelbag(walk, walk.slots[0])
            first, last = walk.frame_range
            assert {len(fc.keyframe_points) for fc in bag.fcurves} == {int((last - first) * STEPS[mode]) + 1}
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


@pytest.mark.parametrize("course", ["demo", "bumps"])
@pytest.mark.parametrize("mode", list(MODES))
def test_the_generated_rig_bakes_on_its_controls_with_its_feet_on_the_ground(generated, mode, course):
    """Baked on its controls, as Blender plays every frame of the bake (the rig's constraints and
    drivers and all): no point of either sole (the heel's corners on ORG-heel.02, the ankle, ball and
    toe tip on DEF-foot and DEF-toe) under the terrain, and each planted foot on it, still, not skating."""
    rig, terrain = generated["rig"], _course(generated, course)[0]
    result = _baked(generated, mode, course)
    rigify.set_modes(rig, "thigh_parent", MODES[mode][0])
    frames = _play(rig, result)
    (soles,) = _soles(frames, (rig, [b for b, _ in SOLE]))  # (F, side, point, xyz)
    ground = ground_height(terrain, soles[..., :2].reshape(-1, 2)).reshape(soles.shape[:-1])
    heights = soles[..., 2] - ground
    planted = np.array([r["planted"] for r in result.report["frames"]], dtype=bool)
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    contacts = [HEEL, TIP]
    figures = measure(
        soles[:, :, contacts].reshape(-1, 4, 3),
        ground[:, :, contacts].reshape(-1, 4),
        planted,
        soles[:, :, BALL],
        ground[:, :, BALL],
        fps,
    )
    worst = np.unravel_index(int(heights.argmin()), heights.shape)
    under = f"{-heights.min() * 1000:.2f} mm under at frame {frames[worst[0]]}"
    print(
        f"{mode} {course}: {len(frames)} frames, the sole {under}, "
        + ", ".join(f"{k} {figures[k]:.3g}" for k in figures)
    )
    assert heights.min() > -UNDER, under
    assert figures["stance_float_median_mm"] <= FLOAT, figures
    assert figures["stance_drift_median_mm"] <= DRIFT, figures
    assert figures["skating_ratio"] <= SKATING, figures


@pytest.mark.parametrize("mode", ["IK", "FK"])
def test_the_generated_rigs_bake_stands_where_the_metarigs_does(generated, mode):
    """The same walks baked on the metarig and on the rig generated from it, on the same course: on
    every frame, each point of the rig's sole (its ORG-heel.02 and DEF- bones) stands where the
    metarig's does."""
    meta, rig = generated["armature"], generated["rig"]
    theirs, ours = _baked(generated, mode, "demo", on="metarig"), _baked(generated, mode, "demo")
    rigify.set_modes(rig, "thigh_parent", MODES[mode][0])
    frames = _play(rig, ours)
    assert np.array_equal(_play(meta, theirs), frames)
    a, b = _soles(frames, (rig, [b for b, _ in SOLE]), (meta, [b for _, b in SOLE]))
    apart = np.linalg.norm(a - b, axis=-1)
    worst = np.unravel_index(int(apart.argmax()), apart.shape)
    print(
        f"{mode}: the feet {apart.max() * 1000:.2f} mm apart at most (frame {frames[worst[0]]}), "
        f"{np.median(apart.max(axis=(1, 2))) * 1000:.2f} mm median"
    )
    assert apart.max() < SAME_FEET, f"{apart.max() * 1000:.2f} mm apart at frame {frames[worst[0]]}"


@pytest.mark.parametrize("mode", list(MODES))
def test_the_bake_keys_only_the_controls(generated, mode):
    """The baked Action keys the controls the walks key and the ones the bake places (torso, and
    foot_ik and toe_ik of an IK leg, thigh_fk to toe_fk of an FK leg) and the root (at rest, the object
    carrying the travel: never where a former Action left it): never an ORG-, MCH- or DEF- bone, whose
    constraints and drivers the rig evaluates from the controls."""
    result = _baked(generated, mode, "demo")
    legs, roles = MODES[mode]
    walks = set().union(*(_keyed_bones(generated["moved"][mode][role]) for role in roles))
    placing = {*PLACING["body"], *(f"{c}.{side}" for side, leg in legs.items() for c in PLACING[leg])}
    keyed = _keyed_bones(result.action, actions.object_slot(result.action, generated["rig"]))
    assert not [b for b in keyed if b.startswith(("ORG-", "MCH-", "DEF-"))]
    assert keyed == walks | placing


@pytest.mark.parametrize("on", ["walk", "bake"])
def test_a_moved_foot_ik_key_moves_the_deform_foot(generated, on):
    """The rig stays live: moving a foot_ik.L key of a walk or of the baked Action by 2 cm moves the
    left DEF- foot and toe by as much, and not the right."""
    rig = generated["rig"]
    rigify.set_modes(rig, "thigh_parent", MODES["IK"][0])
    action = generated["rig_walks"]["flat"] if on == "walk" else _baked(generated, "IK", "demo").action
    frame = 10 if on == "walk" else 200
    actions.assign(rig, action, actions.object_slot(action, rig))
    bag = actions.channelbag(action, actions.object_slot(action, rig))
    curve = bag.fcurves.find('pose.bones["foot_ik.L"].location', index=1)
    bones = ["DEF-foot", "DEF-toe"]
    bpy.context.scene.frame_set(frame)
    left, right = _sole(rig, bones, "L"), _sole(rig, bones, "R")
    key = next(k for k in curve.keyframe_points if k.co[0] == frame)
    for attr in ("co", "handle_left", "handle_right"):
        getattr(key, attr)[1] += MOVE
    try:
        bpy.context.scene.frame_set(frame + 1)
        bpy.context.scene.frame_set(frame)
        moved = np.linalg.norm(_sole(rig, bones, "L") - left, axis=1)
        assert moved == pytest.approx(np.full(4, MOVE), abs=MOVED)
        assert np.abs(_sole(rig, bones, "R") - right).max() < 1e-6
    finally:
        for attr in ("co", "handle_left", "handle_right"):
            getattr(key, attr)[1] -= MOVE
        actions.assign(rig, generated["rig_walks"]["flat"], actions.object_slot(generated["rig_walks"]["flat"], rig))


def test_the_command_line_bakes_a_generated_rig(generated, tmp_path):
    """From the command line, the generated rig (legs in IK) bakes on its controls: exit 0, the Action
    in the file written, the preset that drove it named."""
    rig = generated["rig"]
    rigify.set_modes(rig, "thigh_parent", MODES["IK"][0])
    shot, out = tmp_path / "rigify.blend", tmp_path / "out.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot), copy=True)
    args = [sys.executable, CLI, "--blend", str(shot), "--out", str(out), "--armature", "rig"]
    args += ["--terrain", generated["terrain"].name, "--path", generated["path"].name]
    args += [arg for role in ROLES for arg in ("--" + role.replace("_", "-"), generated["rig_walks"][role].name)]
    p = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert "walker: heel and toe points: the Rigify generated bone names" in lines, p.stdout
    assert any(line.startswith("walker: baked 'rig_walk': 506 frames") for line in lines), p.stdout
    with bpy.data.libraries.load(str(out)) as (baked, _):
        assert "rig_walk" in baked.actions


def test_the_metarig_beside_its_generated_rig_bakes_from_the_command_line(generated, tmp_path):
    """In the animator's file (the metarig, the rig generated from it and its 200-odd widget meshes)
    the metarig bakes from the command line with no --terrain, the widgets (bones' custom shapes) never
    taken for the terrain (the bake itself: tests/test_rigs.py)."""
    for ob in generated["courses"].pop("bumps", ()):  # the file's one terrain the demo's
        bpy.data.objects.remove(ob)
    generated["bakes"] = {key: result for key, result in generated["bakes"].items() if key[2] != "bumps"}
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
