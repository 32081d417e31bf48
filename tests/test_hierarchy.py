"""Legs found from the hierarchy and the motion where no preset's bone names match: BVH takes written
with a 3ds Max Biped's names (a Toe0Nub past the toes), a MocapBank skeleton's (no toe joint) and
arbitrary ones (j0, j1, ..., the right leg first in the file) and a CMU-like one (a bone from the hips
to each thigh) with names no preset knows, imported with Blender's BVH importer;
the legs asserted by name, and bakes on a bumpy terrain played by Blender on every frame. A rig with
one leg or four is refused."""

import json
import os
import subprocess
import sys

import bpy
import builders as B
import mocap
import pytest
from test_mocap import DIP, baked_right

from walker_addon.core.errors import WalkerError
from walker_addon.pipeline import Settings, bake
from walker_addon.pipeline.cycle import make_cycle
from walker_addon.pipeline.job import prepare

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")

BIPED = {"Hips": "Bip01", "Spine": "Bip01 Spine", "Spine1": "Bip01 Spine1", "Head": "Bip01 Head"} | {
    f"{side}{joint}": f"Bip01 {side[0]} {biped}"
    for side in ("Left", "Right")
    for joint, biped in (("UpLeg", "Thigh"), ("Leg", "Calf"), ("Foot", "Foot"), ("Toe", "Toe0"), ("ToeNub", "Toe0Nub"))
}
MOCAPBANK = {"Spine": "Chest", "Spine1": "Neck"} | {
    f"{side}{joint}": f"{side}{bank}"
    for side in ("Left", "Right")
    for joint, bank in (("UpLeg", "Hip"), ("Leg", "Knee"), ("Foot", "Ankle"))
}
# j0..j11 in the file's order, the right leg first
ARBITRARY = {
    j: f"j{k}"
    for k, j in enumerate(
        ["Hips", *(f"Right{j}" for j in mocap.LEG), *(f"Left{j}" for j in mocap.LEG), "Spine", "Spine1", "Head"]
    )
}
# a CMU-like skeleton (a bone from the hips to each thigh, LHipJoint) with names no preset knows
CMU_LIKE = {
    f"{side}{joint}": f"{side[0]}{short}"
    for side in ("Left", "Right")
    for joint, short in (("HipJoint", "hj"), ("UpLeg", "a"), ("Leg", "b"), ("Foot", "c"), ("Toe", "d"))
}
SKELETONS = {
    "biped": dict(names=BIPED, nub=True, toe_end=(0, 0, mocap.TOE_LENGTH)),
    "mocapbank": dict(names=MOCAPBANK, toe=False),
    "arbitrary": dict(names=ARBITRARY, sides=("Right", "Left")),
    "hip joints": dict(names=CMU_LIKE, hip_joint=True),
}
LEGS = {  # each side's thigh, shin, foot and toe (None: the foot bone carries the toe point)
    "biped": [
        tuple(f"Bip01_{s}_{b}" for b in ("Thigh", "Calf", "Foot", "Toe0")) for s in "LR"
    ],  # '_' for ' ', as imported
    "mocapbank": [(f"{s}Hip", f"{s}Knee", f"{s}Ankle", None) for s in ("Left", "Right")],
    "arbitrary": [("j5", "j6", "j7", "j8"), ("j1", "j2", "j3", "j4")],
    "hip joints": [tuple(f"{s}{b}" for b in "abcd") for s in "LR"],  # the thigh under the hip joint's bone
}


def take(skeleton="biped", **options):
    """The skeleton's BVH take (with DIP and 1 mm of noise on the ankles) imported, and its five walks."""
    motion = mocap.walk_take(dip=DIP, noise=0.1, cycles=5)
    ob = mocap.import_bvh(mocap.bvh_text(motion, **(SKELETONS[skeleton] | options)))
    return ob, mocap.cut_walks(ob)


def chain(leg):
    return " > ".join(b for b in leg if b is not None)


@pytest.mark.parametrize("skeleton", SKELETONS)
def test_legs_are_found_from_the_hierarchy_and_the_motion(clean_bpy, skeleton):
    ob, walks = take(skeleton)
    job = prepare(ob, *mocap.course(), walks, Settings())
    names = job.rig.names
    found = [tuple(names[b] if b is not None else None for b in (g.thigh, g.shin, g.foot, g.toe)) for g in job.legs]
    assert found == LEGS[skeleton]
    left, right = LEGS[skeleton]
    assert job.preset == f"found from the hierarchy: left leg {chain(left)}, right leg {chain(right)}"
    bones = {role: names[b] for role, (b, _) in job.contacts.items()}
    toe = [leg[3] or leg[2] for leg in LEGS[skeleton]]  # the toe bone, or the foot where it has none
    assert bones == {"left_heel": left[2], "left_toe": toe[0], "right_heel": right[2], "right_toe": toe[1]}
    assert all(not isinstance(end, str) for _, end in job.contacts.values())  # sole points derived on the ground


@pytest.mark.parametrize("skeleton", SKELETONS)
def test_a_take_with_legs_found_from_the_hierarchy_bakes_with_its_feet_on_bumpy_ground(clean_bpy, skeleton):
    result = baked_right(*take(skeleton))
    assert result.report["summary"]["contacts"].startswith("found from the hierarchy: left leg ")


@pytest.mark.parametrize(
    "options, count, legs",
    [
        (dict(sides=("Left",)), 1, "Bip01_L_Thigh > Bip01_L_Calf > Bip01_L_Foot > Bip01_L_Toe0"),
        (
            dict(front=("Left", "Right")),
            4,
            "Bip01_L_Thigh > Bip01_L_Calf > Bip01_L_Foot > Bip01_L_Toe0; "
            "FrontLeftUpLeg > FrontLeftLeg > FrontLeftFoot > FrontLeftToe; "
            "Bip01_R_Thigh > Bip01_R_Calf > Bip01_R_Foot > Bip01_R_Toe0; "
            "FrontRightUpLeg > FrontRightLeg > FrontRightFoot > FrontRightToe",
        ),
    ],
    ids=["one leg", "four legs"],
)
def test_a_rig_without_two_legs_is_refused(clean_bpy, options, count, legs):
    ob, walks = take(**options)
    before = B.written()
    with pytest.raises(WalkerError) as exc:
        bake(ob, *mocap.course(), walks, Settings())
    assert str(exc.value) == (
        "armature 'Take': cannot find heel and toe bones by name, nor two legs in its hierarchy (chains of "
        f"three or more bones down to its lowest moving leaves; found {count}: {legs}); pass --contacts "
        "left_heel=BONE:sole,left_toe=BONE:sole,right_heel=BONE:sole,right_toe=BONE:sole with each foot's "
        "ankle bone and toe bone"
    )
    assert B.written() == before and "Take_walk" not in bpy.data.actions


def run_cli(tmp_path, *args, **options):
    """bake_cli.py on a saved shot of the take (take(**options)) on the bumpy course."""
    take(**options)
    mocap.course()
    shot = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(shot))
    cmd = [sys.executable, CLI, "--blend", str(shot), "--armature", "Take", "--terrain", "Bumps", "--path", "Path"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, cwd=ROOT, timeout=600)


def test_the_command_line_refuses_a_one_legged_rig_writing_nothing(clean_bpy, tmp_path):
    p = run_cli(tmp_path, "--out", str(tmp_path / "never.blend"), sides=("Left",))
    assert p.returncode == 2, p.stderr
    [line] = p.stderr.strip().splitlines()
    assert line.startswith("walker: error: armature 'Take': cannot find heel and toe bones by name, nor two legs")
    assert "found 1: Bip01_L_Thigh > Bip01_L_Calf > Bip01_L_Foot > Bip01_L_Toe0); pass --contacts " in line
    assert "Traceback" not in p.stdout + p.stderr
    assert sorted(os.listdir(tmp_path)) == ["shot.blend"]


def test_the_command_line_says_which_legs_it_found(clean_bpy, tmp_path):
    out, report = tmp_path / "baked.blend", tmp_path / "report.json"
    p = run_cli(tmp_path, "--out", str(out), "--report", str(report), skeleton="mocapbank")
    assert p.returncode == 0, p.stderr
    found = (
        "found from the hierarchy: left leg LeftHip > LeftKnee > LeftAnkle, right leg RightHip > RightKnee > RightAnkle"
    )
    assert f"walker: heel and toe points: {found}\n" in p.stdout
    summary = json.loads(report.read_text())["summary"]
    assert summary["contacts"] == found
    assert [v.split(":")[0] for v in summary["contact_points"].values()] == [
        "LeftAnkle",
        "LeftAnkle",
        "RightAnkle",
        "RightAnkle",
    ]


def test_a_foot_with_no_toe_and_a_made_up_tail_is_refused(clean_bpy):
    """A MocapBank-like take whose ankles end in zero-length End Sites: nothing shows where the toes are."""
    ob, walks = take("mocapbank", foot_end=(0, 0, 0))
    before = B.written()
    with pytest.raises(WalkerError) as exc:
        bake(ob, *mocap.course(), walks, Settings())
    assert str(exc.value) == (
        "armature 'Take': the left leg ends at its foot 'LeftAnkle', which has no toe bone and a tail the importer "
        "made up (a zero-length BVH End Site), so nothing shows where its sole and toes are; pass --contacts with "
        "its heel and toe as offsets on it (LeftAnkle:X/Y/Z)"
    )
    assert B.written() == before and "Take_walk" not in bpy.data.actions


@pytest.mark.parametrize("skeleton", ["lafan", "biped", "mocapbank"])
def test_a_walk_cycle_cut_from_a_take_bakes_as_the_flat_walk_alone(clean_bpy, skeleton):
    """`cycle` finds the feet of a take whose legs come from the hierarchy (and of a LaFAN1-like one, whose
    sole points it took for offsets, a traceback on main): one 32-frame cycle from a left strike, at the
    take's speed, its seam closed."""
    motion = mocap.walk_take(cycles=6, noise=0.1)
    ob = mocap.import_bvh(mocap.bvh_text(motion, **SKELETONS.get(skeleton, {})))
    made = make_cycle(ob, ob.animation_data.action)
    from_strike = (made.frames[0] - 1) % mocap.CYCLE  # the take's left foot strikes on frames 1, 33, ...
    assert made.frames[1] - made.frames[0] == mocap.CYCLE and min(from_strike, mocap.CYCLE - from_strike) <= 2
    assert abs(made.speed - mocap.STRIDE * mocap.CM * mocap.FPS / mocap.CYCLE) < 0.01 and made.seam_jump < 0.01
    ob.animation_data.action = made.action
    baked_right(ob, {"flat": made.action})
