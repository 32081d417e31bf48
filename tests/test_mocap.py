"""Motion capture as users bring it (tests/mocap.py): a BVH take imported with Blender's BVH importer
and a Mixamo-named rig through Blender's FBX exporter and importer, five consecutive cycles of the take
as the five walks. The leg chains and soles found, the walks' ground, and bakes on a bumpy terrain
played by Blender on every frame."""

import json
import os
import re
import subprocess
import sys

import bpy
import builders as B
import mocap
import numpy as np
import pytest
from evaluate import contact_points, gaps

from walker_addon.core.errors import WalkerError
from walker_addon.core.feet.soles import invented_tail
from walker_addon.core.names import point_spec
from walker_addon.pipeline import Settings, bake, cycles
from walker_addon.pipeline.job import prepare

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
MM = 0.001
LIMIT = 5 * MM  # the issue's targets: the walks' ground, penetration, planted feet, hover
SIDES = ("Left", "Right")


DIP = (40, 0, 3.0)  # the take's row 40 (frame 41, the left foot flat) dips the left ankle 3 cm


def bvh_rig(**take):
    """The BVH take imported (by default with DIP and 1 mm of noise on the ankles), and its five walks."""
    ob = mocap.import_bvh(mocap.bvh_text(mocap.walk_take(**({"dip": DIP, "noise": 0.1} | take))))
    return ob, mocap.cut_walks(ob)


def mixamo_rig(folder):
    ob = mocap.mixamo_fbx(str(folder))
    return ob, mocap.cut_walks(ob)


def found(job):
    """The legs' bones and the contact points' bones, by name."""
    legs = [tuple(job.rig.names[b] for b in (leg.thigh, leg.shin, leg.foot, leg.toe)) for leg in job.legs]
    return legs, {role: job.rig.names[b] for role, (b, _) in job.contacts.items()}


def derived(job):
    return {role: point_spec(job.rig.names[b], end) for role, (b, end) in job.contacts.items()}


def assert_soles_on_the_floor(ob, walks, job, heel_joint, toe_joint):
    """As Blender plays the whole take, on the frames each foot lies flat (but the one it dips on): the
    heel point on the floor (height 0) under `heel_joint` and the toe point on it under `toe_joint`
    (points "BONE:head|tail", with {side} for Left or Right), within 5 mm."""
    points = derived(job)
    walks["flat"].use_frame_range = False  # the flat walk plays the whole take
    try:
        for j, side in enumerate(SIDES):
            frames = [f for f in mocap.flat_stance_frames(j) if f != DIP[0] + 1]
            joints = {r: (heel_joint if "heel" in r else toe_joint).format(side=side) for r in points}
            sole = contact_points(ob, points, frames)[:, 2 * j : 2 * j + 2]
            over = contact_points(ob, joints, frames)[:, 2 * j : 2 * j + 2]
            assert np.abs(sole[..., 2]).max() < LIMIT, side
            assert np.linalg.norm(sole[..., :2] - over[..., :2], axis=-1).max() < LIMIT, side
    finally:
        walks["flat"].use_frame_range = True


@pytest.mark.parametrize("toe_end, front", [((0, 0, 0), "head"), ((0, 0, mocap.TOE_LENGTH), "tail")])
def test_bvh_legs_and_soles_are_found_from_the_hierarchy_and_the_stance(clean_bpy, toe_end, front):
    """A LaFAN1-like take, its toes' End Sites of zero length: the toe point under the ball (the toe
    bone's head); a CMU-like one, its End Sites at the tips of the toes: under the tip (its tail)."""
    ob = mocap.import_bvh(mocap.bvh_text(mocap.walk_take(dip=DIP, noise=0.1), toe_end=toe_end))
    walks = mocap.cut_walks(ob)
    job = prepare(ob, *mocap.course(), walks, Settings())
    legs, bones = found(job)
    assert legs == [(f"{s}UpLeg", f"{s}Leg", f"{s}Foot", f"{s}Toe") for s in SIDES]
    assert bones == {"left_heel": "LeftFoot", "left_toe": "LeftToe", "right_heel": "RightFoot", "right_toe": "RightToe"}
    # Blender's importer makes a zero-length End Site's bone tail up, as long as its parent and along it
    assert invented_tail(job.rig, job.rig.index("LeftToe")) == (front == "head")
    assert not invented_tail(job.rig, job.rig.index("LeftFoot"))
    assert all(not isinstance(end, str) for _, end in job.contacts.values())  # derived, neither head nor tail
    assert_soles_on_the_floor(ob, walks, job, "{side}Foot:head", "{side}Toe:" + front)


def test_mixamo_legs_and_soles_are_found_past_the_end_leaves(clean_bpy, tmp_path):
    ob, walks = mixamo_rig(tmp_path)
    job = prepare(ob, *mocap.course(), walks, Settings())
    legs, bones = found(job)
    side_names = [f"mixamorig:{s}" for s in SIDES]
    assert legs == [(f"{s}UpLeg", f"{s}Leg", f"{s}Foot", f"{s}ToeBase") for s in side_names]
    assert bones == {
        "left_heel": "mixamorig:LeftFoot",
        "left_toe": "mixamorig:LeftToeBase",
        "right_heel": "mixamorig:RightFoot",
        "right_toe": "mixamorig:RightToeBase",
    }
    assert invented_tail(job.rig, job.rig.index("mixamorig:LeftToe_End"))
    assert not invented_tail(job.rig, job.rig.index("mixamorig:LeftToeBase"))
    assert job.preset == "Mixamo"
    # the toe point under the tip of the toes (the End leaf's head, the toe bone's tail)
    assert_soles_on_the_floor(ob, walks, job, "mixamorig:{side}Foot:head", "mixamorig:{side}Toe_End:head")


@pytest.mark.parametrize("dip", [(5, 0, 3.0), (20, 1, 6.0)])
def test_the_flat_walks_ground_is_where_its_planted_feet_rest(clean_bpy, dip):
    """Within 5 mm of the floor under each foot, with 1 mm of noise on the ankles and one of them
    dipping 3 or 6 cm for a frame in the flat walk (cycle 1 of the take), the foot lying flat.

    (The other walks are flat cycles too, and their ground is found level: see
    test_flat_cycles_as_slope_walks_land_as_the_flat_walk_alone.)"""
    ob, walks = bvh_rig(dip=dip, seed=3)
    assert dip[0] + 1 in mocap.flat_stance_frames(dip[1])
    measured = cycles.measure(prepare(ob, *mocap.course(), walks, Settings()))
    assert measured.grounds.shape == (5, 2)
    assert np.abs(measured.grounds[0]).max() < LIMIT, measured.grounds


def baked_right(ob, walks):
    """Bake full mode on the bumpy course, checking every frame; play every frame as Blender does and
    measure the derived contact points against the terrain: no point under it, the lowest on it
    (median over the frames: no hovering), each planted foot on it; and the report's figures agree."""
    terrain, path = mocap.course()
    result = bake(ob, terrain, path, walks, Settings(verify="all"))
    frames = np.array([r["frame"] for r in result.report["frames"]])
    planted = np.array([r["planted"] for r in result.report["frames"]])
    height = gaps(ob, terrain, result.report["summary"]["contact_points"], frames)
    lowest = height.reshape(len(frames), 2, 2).min(axis=2)
    assert planted.sum() > len(frames) / 2  # the feet are planted on most frames: the check is not vacuous
    assert -height.min() < LIMIT
    assert np.median(height.min(axis=1)) < LIMIT
    assert np.abs(lowest[planted]).max() < LIMIT
    full = result.report["summary"]["quality"]["full"]
    assert abs(full["penetration_max_mm"] - max(0.0, -height.min()) / MM) < 0.5
    assert abs(full["hover_median_mm"] - np.median(height.min(axis=1)) / MM) < 0.5
    assert full["stance_float_median_mm"] <= 5 and full["stance_drift_median_mm"] <= 5
    assert full["skating_ratio"] <= 0.02
    return result


def test_a_bvh_take_bakes_on_bumpy_ground_with_its_feet_on_it(clean_bpy):
    baked_right(*bvh_rig())


def swing_falls(ob, terrain, result):
    """(2,) the most each foot's lowest contact point falls toward the terrain in one frame, from a frame
    on which it swings (onto its strike frame included), as Blender plays every frame."""
    frames = np.array([r["frame"] for r in result.report["frames"]])
    planted = np.array([r["planted"] for r in result.report["frames"]])
    lowest = gaps(ob, terrain, result.report["summary"]["contact_points"], frames).reshape(len(frames), 2, 2)
    fall = lowest.min(axis=2)[:-1] - lowest.min(axis=2)[1:]
    return np.where(planted[:-1], 0.0, fall).max(axis=0)


def test_flat_cycles_as_slope_walks_land_as_the_flat_walk_alone(clean_bpy):
    """Five flat cycles as the five walks: each walk's ground is the plane its feet rest on (level, not
    its slot's 45°), noted by name, so no swinging foot is held up by a height measured along a 45°
    normal and dropped on its strike frame: each foot falls in one frame no more than 3 mm further than
    with the flat walk alone, every frame played."""
    ob, walks = bvh_rig()
    terrain, path = mocap.course()
    results, falls = {}, {}
    for name, given in (("five", walks), ("flat", {"flat": walks["flat"]})):
        results[name] = bake(ob, terrain, path, given, Settings(verify="all", action_name=f"baked_{name}"))
        falls[name] = swing_falls(ob, terrain, results[name])
    assert (falls["five"] < falls["flat"] + 3 * MM).all(), falls
    measured = cycles.measure(prepare(ob, terrain, path, walks, Settings()))
    assert np.degrees(np.arccos(measured.normals[:, 2])).max() < 1.0, measured.normals  # all five level
    notes = results["five"].ground_notes
    assert notes == results["five"].report["summary"]["ground_notes"]
    for role in ("uphill", "downhill", "cross_left_high", "cross_right_high"):
        name = role.replace("_", " ")
        said = rf"walk 'walk_{role}' \({name} walk\) was made on ground tilted [01]°, 4[456]° off the 45° its slot"
        assert any(re.match(said, note) for note in notes), notes


def test_a_mixamo_rig_bakes_on_bumpy_ground_with_its_feet_on_it(clean_bpy, tmp_path):
    baked_right(*mixamo_rig(tmp_path))


def test_a_contact_on_a_made_up_tail_is_refused(clean_bpy):
    ob, walks = bvh_rig()
    given = {"left_heel": "LeftFoot:head", "left_toe": "LeftToe:tail", "right_heel": "RightFoot:head"}
    given["right_toe"] = "RightToe:head"
    before = B.written()
    with pytest.raises(WalkerError) as exc:
        bake(ob, *mocap.course(), walks, Settings(contacts=given))
    assert str(exc.value) == (
        "contact left_toe='LeftToe:tail' is a point the importer made up (the tail of an end bone, or of a "
        "zero-length BVH End Site, which Blender makes as long as its parent); pass LeftToe:sole for the "
        "point on the ground under it, or a point of another bone"
    )
    assert B.written() == before and "Take_walk" not in bpy.data.actions


def test_a_take_whose_feet_never_rest_has_no_sole_and_is_refused(clean_bpy):
    held = np.repeat(mocap.walk_take()[:1], 5 * mocap.CYCLE + 1, axis=0)  # one pose, held
    ob = mocap.import_bvh(mocap.bvh_text(held))
    walks = mocap.cut_walks(ob)
    before = B.written()
    with pytest.raises(WalkerError) as exc:
        bake(ob, *mocap.course(), walks, Settings())
    assert str(exc.value) == (
        "walk 'walk_flat' never rests the left foot on the ground, so Walker cannot find its sole; pass "
        "--contacts with heel and toe points on the ground"
    )
    assert B.written() == before and "Take_walk" not in bpy.data.actions


def test_sole_points_on_bones_of_no_one_foot_are_refused(clean_bpy):
    ob = B.rig("Hero")  # its feet are two root bones
    walks = B.five_walks(ob)
    given = {
        "left_heel": "foot.L:sole",
        "left_toe": "foot.R:sole",
        "right_heel": "foot.R:head",
        "right_toe": "foot.R:tail",
    }
    before = B.written()
    with pytest.raises(WalkerError) as exc:
        bake(ob, B.plane(), B.line(length=3.0), walks, Settings(contacts=given))
    assert str(exc.value) == (
        "armature 'Hero': the heel and toe points (left_heel, left_toe) share no foot bone; pass --contacts "
        "with a heel and a toe point on each foot"
    )
    assert B.written() == before and "Hero_walk" not in bpy.data.actions


def run_cli(tmp_path, *args):
    """bake_cli.py on the saved shot (tests/mocap.py's shot: the take with DIP and noise), saved once."""
    shot = tmp_path / "shot.blend"
    if not shot.exists():
        mocap.shot(str(shot), dip=DIP, noise=0.1)
    cmd = [sys.executable, CLI, "--blend", str(shot), "--armature", "Take", "--terrain", "Bumps", "--path", "Path"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, cwd=ROOT, timeout=600)


def test_the_command_line_bakes_a_bvh_take_and_names_its_derived_points(clean_bpy, tmp_path):
    out, report = tmp_path / "baked.blend", tmp_path / "report.json"
    p = run_cli(tmp_path, "--out", str(out), "--report", str(report), "--verify", "all")
    assert p.returncode == 0, p.stderr
    summary = json.loads(report.read_text())["summary"]
    assert summary["contacts"] == "Generic names"
    points = summary["contact_points"]
    assert [v.split(":")[0] for v in points.values()] == ["LeftFoot", "LeftToe", "RightFoot", "RightToe"]
    full = summary["quality"]["full"]
    assert full["penetration_max_mm"] <= 5 and full["hover_median_mm"] <= 5
    assert full["stance_float_median_mm"] <= 5 and full["stance_drift_median_mm"] <= 5
    assert full["skating_ratio"] <= 0.02
    assert "| hover median mm |" in p.stdout
    # the derived points, given back as --contacts, name the same points
    given = ",".join(f"{role}={spec}" for role, spec in points.items())
    again = tmp_path / "again.json"
    p = run_cli(tmp_path, "--out", str(tmp_path / "again.blend"), "--report", str(again), "--contacts", given)
    assert p.returncode == 0, p.stderr
    assert json.loads(again.read_text())["summary"]["contact_points"] == points


def test_the_command_line_refuses_a_made_up_tail_writing_nothing(clean_bpy, tmp_path):
    given = "left_heel=LeftFoot:sole,left_toe=LeftToe:tail,right_heel=RightFoot:sole,right_toe=RightToe:sole"
    p = run_cli(tmp_path, "--out", str(tmp_path / "never.blend"), "--contacts", given)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines() == [
        "walker: error: contact left_toe='LeftToe:tail' is a point the importer made up (the tail of an end "
        "bone, or of a zero-length BVH End Site, which Blender makes as long as its parent); pass LeftToe:sole "
        "for the point on the ground under it, or a point of another bone"
    ]
    assert "Traceback" not in p.stdout + p.stderr
    assert sorted(os.listdir(tmp_path)) == ["shot.blend"]
