"""Motion capture as users bring it, for tests: the text of a BVH take with a walk known exactly
(a LaFAN1-like skeleton, Y-up, centimetres, zero-length End Sites under the toes), imported with
Blender's own BVH importer; a Mixamo-named rig (with `*_End` leaves) exported with Blender's FBX
exporter and imported with its FBX importer; and the five base walks cut from a take's cycles.

The walk is built by planar IK from foot paths chosen here: in stance the foot lies flat with its
ball joint on the floor (height 0) and its ankle ANKLE_HEIGHT above it, so the true ground is the
floor and the true heel is the floor under the ankle.
"""

import math
import os
import tempfile

import bpy
import builders as B
import numpy as np

from walker_addon.core.pose import ROLES

CYCLE = 32  # frames a gait cycle (a left strike to the next), at FPS
FPS = 30
STRIDE = 120.0  # cm a foot travels each cycle
THIGH, SHIN = 45.0, 45.0  # cm
ANKLE_HEIGHT, FOOT_LENGTH = 8.0, 13.0  # cm: the ankle over the ball, and the ball ahead of the ankle
HIP_WIDTH = 10.0  # cm from the hips to each thigh
HIPS_HEIGHT = 85.0  # cm, the mean
STANCE = 0.6  # of a cycle, the foot on the ground
STRIKE = 0.08  # of a cycle at the start of stance: the foot lands on its heel, toes up, and rolls flat
STRIKE_PITCH = math.radians(-15.0)  # the foot's pitch at heel strike (toes up)
ROLL = 0.15  # of a cycle at the end of stance: the heel rises, the foot pivots on its ball
ROLL_PITCH = math.radians(30.0)  # the foot's pitch at toe-off (heel up)
LIFT = 10.0  # cm the ball rises in swing; it lifts before it moves forward and comes down after
CM = 0.01  # metres a centimetre: Blender's importer at scale 0.01 gives a rig in metres


def _smooth(s):
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3 - 2 * s)


def _ball_about_heel(heel_forward, pitch):
    """The ball (forward, up) of a foot pivoting on its heel on the floor (the heel under the ankle)."""
    return heel_forward + FOOT_LENGTH * np.cos(pitch), -FOOT_LENGTH * np.sin(pitch)


def foot_path(t, offset, lift=LIFT, arrive=0.8):
    """Ball (forward, up) in cm and foot pitch (radians, heel up positive) at cycle times t (floats,
    any number of cycles), the foot striking at cycle time `offset` (0 left, 0.5 right): a heel strike,
    the foot flat with its ball on the floor, a roll onto the ball, and a swing lifting the ball `lift` cm,
    its forward travel done at `arrive` of the swing (1: still travelling into the strike, as captures do)."""
    u = t - offset
    c, p = np.floor(u), u - np.floor(u)
    planted = STRIDE * (c + STANCE / 2) + FOOT_LENGTH + STRIDE * offset  # ankle under the hips mid-stance
    strike = _smooth(p / STRIKE)
    forward, up = _ball_about_heel(planted - FOOT_LENGTH, STRIKE_PITCH * (1 - strike))
    flat = (p >= STRIKE) & (p < STANCE)
    forward, up = np.where(flat, planted, forward), np.where(flat, 0.0, up)
    pitch = np.where(p < STRIKE, STRIKE_PITCH * (1 - strike), ROLL_PITCH * _smooth((p - (STANCE - ROLL)) / ROLL))
    s = (p - STANCE) / (1 - STANCE)
    lands_forward, lands_up = _ball_about_heel(planted + STRIDE - FOOT_LENGTH, STRIKE_PITCH)
    swing = p >= STANCE
    forward = np.where(swing, planted + (lands_forward - planted) * _smooth((s - 0.2) / (arrive - 0.2)), forward)
    up = np.where(swing, lift * np.sin(math.pi * s) + lands_up * _smooth(s), up)
    pitch = np.where(swing, ROLL_PITCH + (STRIKE_PITCH - ROLL_PITCH) * _smooth(s), pitch)
    return forward, up, pitch


def hips_path(t):
    """Hips (forward, up) in cm at cycle times t: steady travel, a bob twice a cycle."""
    return STRIDE * t, HIPS_HEIGHT + 1.5 * np.cos(4 * math.pi * t)


def _leg_angles(hip, ankle):
    """Thigh and shin world pitch (radians about +X, 0 pointing down, positive swinging back)."""
    d = ankle - hip
    dist = np.minimum(np.hypot(*d.T), (THIGH + SHIN) * 0.999)
    bend = np.arccos(np.clip((THIGH**2 + dist**2 - SHIN**2) / (2 * THIGH * dist), -1, 1))
    line = np.arctan2(-d[:, 0], -d[:, 1])  # forward is +z, up +y: (0, -1) rotated back by the angle
    thigh = line - bend  # the knee ahead of the hip-ankle line
    knee = hip + THIGH * np.stack([-np.sin(thigh), -np.cos(thigh)], 1)
    e = ankle - knee
    return thigh, np.arctan2(-e[:, 0], -e[:, 1])


def walk_take(cycles=5, dip=None, noise=0.0, seed=0, lift=LIFT, arrive=0.8):
    """(frames, channels) of the take, cycles + 1 frames a cycle apart so the last equals the first of
    the next. dip: (frame index, side, cm) lowers that foot's ankle target for one frame (a capture
    glitch); noise: cm of Gaussian noise on the ankle targets; lift: cm the ball rises in swing; arrive:
    foot_path's."""
    t = np.arange(cycles * CYCLE + 1) / CYCLE
    hz, hy = hips_path(t)
    rng = np.random.default_rng(seed)
    rows = [np.stack([np.zeros_like(t), hy, hz, np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)], 1)]
    legs = []
    for side, offset in ((0, 0.0), (1, 0.5)):
        fz, fy, pitch = foot_path(t, offset, lift, arrive)
        # the ankle from the ball: the foot vector (up ANKLE_HEIGHT, back FOOT_LENGTH) pitched heel-up
        az = fz - FOOT_LENGTH * np.cos(pitch) + ANKLE_HEIGHT * np.sin(pitch)
        ay = fy + ANKLE_HEIGHT * np.cos(pitch) + FOOT_LENGTH * np.sin(pitch)
        ankle = np.stack([az, ay], 1) + rng.normal(0.0, noise, (len(t), 2))
        if dip is not None and dip[1] == side:
            ankle[dip[0], 1] -= dip[2]
        thigh, shin = _leg_angles(np.stack([hz, hy], 1), ankle)
        toe = -pitch  # the toes bend back as the heel rises: they lie flat on the floor through the roll
        zeros = np.zeros_like(t)
        local = (thigh, shin - thigh, pitch - shin, toe)  # heel up is the foot turned about +X, as the leg back
        legs.append([np.degrees(np.stack([zeros, a, zeros], 1)) for a in local])
    # channel order per joint Zrotation Xrotation Yrotation: column 1 is X
    for leg in legs:
        rows += leg
    rows.append(np.zeros((len(t), 9)))  # Spine, Spine1, Head
    return np.concatenate(rows, 1)


LEG = ("UpLeg", "Leg", "Foot", "Toe")  # walk_take's leg joints, each side, in its columns' order
JOINTS = ("Hips", *(f"{side}{j}" for side in ("Left", "Right") for j in LEG), "Spine", "Spine1", "Head")


def _skeleton(toe_end, toe, nub, sides, front, hip_joint, foot_end):
    """The joints under the hips: each (name, offset, [joints under it] or its End Site's offset)."""

    def leg(side, at=(0, 0)):
        ball = (0, -ANKLE_HEIGHT, FOOT_LENGTH)
        tip = [(f"{side}ToeNub", toe_end, (0, 0, 0))] if nub else toe_end
        foot = (f"{side}Foot", (0, -SHIN, 0), [(f"{side}Toe", ball, tip)] if toe else foot_end or ball)
        hip = (HIP_WIDTH if "Left" in side else -HIP_WIDTH, *at)
        thigh = (f"{side}UpLeg", hip, [(f"{side}Leg", (0, -THIGH, 0), [foot])])
        return (f"{side}HipJoint", (0, 0, 0), [thigh]) if hip_joint else thigh

    # front legs hang from Spine1 with their hips at the hips' height, 4 FOOT_LENGTHs ahead
    chest = [("Head", (0, 25, 0), (0, 15, 0))] + [leg(f"Front{side}", (-30, 4 * FOOT_LENGTH)) for side in front]
    return [leg(side) for side in sides] + [("Spine", (0, 10, 0), [("Spine1", (0, 20, 0), chest)])]


def _offset(offset):
    return f"  OFFSET {offset[0]:g} {offset[1]:g} {offset[2]:g}\n"


def _joint_text(joint, names, order):
    """A joint's text, its name renamed by `names`, appending the joints it holds to `order` as they come."""
    name, offset, below = joint
    order.append(name)
    inner = (
        "".join(_joint_text(j, names, order) for j in below)
        if isinstance(below, list)
        else f"End Site\n{{\n{_offset(below)}}}\n"
    )
    return (
        f"JOINT {names.get(name, name)}\n{{\n{_offset(offset)}  CHANNELS 3 Zrotation Xrotation Yrotation\n{inner}}}\n"
    )


def bvh_text(
    motion,
    toe_end=(0.0, 0.0, 0.0),
    names=None,
    toe=True,
    nub=False,
    sides=("Left", "Right"),
    front=(),
    hip_joint=False,
    foot_end=None,
):
    """The BVH file's text: Hips > {Left,Right}UpLeg > Leg > Foot > Toe > End Site (`toe_end`, zero
    length as in LaFAN1 by default), and Spine > Spine1 > Head; the character faces +Z, left is +X.

    Other skeletons: `names` renames joints ({"LeftUpLeg": "Bip01 L Thigh", ...}, "LeftToeNub" too);
    toe=False has no toe joint, the foot's End Site at `foot_end`, else at the ball (MocapBank); nub
    adds a joint past the toe at `toe_end`, its End Site of zero length (a 3ds Max Biped's Toe0Nub);
    `sides` is the order the legs come in the file; `front` ("Left", "Right") adds front legs
    (FrontLeftUpLeg, ...) walking as the hind ones do (a quadruped); hip_joint puts a bone from the
    hips to each thigh, as CMU's LHipJoint (its channels, like a nub's, are zero)."""
    names, order = names or {}, []
    joints = "".join(
        _joint_text(j, names, order) for j in _skeleton(toe_end, toe, nub, sides, front, hip_joint, foot_end)
    )
    header = (
        f"HIERARCHY\nROOT {names.get('Hips', 'Hips')}\n{{\n  OFFSET 0 0 0\n"
        "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n" + joints + "}\n"
    )
    columns = dict(zip(JOINTS, np.split(motion, np.cumsum([6] + [3] * (len(JOINTS) - 2)), axis=1)))
    nub_channels = np.zeros((len(motion), 3))
    rows = np.concatenate(
        [columns["Hips"]] + [columns.get(j.removeprefix("Front"), nub_channels) for j in order], axis=1
    )
    lines = "\n".join(" ".join(f"{v:.5f}" for v in row) for row in rows)
    return header + f"MOTION\nFrames: {len(rows)}\nFrame Time: {1 / FPS:.8f}\n{lines}\n"


def import_bvh(text, name="Take"):
    """Blender's BVH importer on the text, in metres, starting at frame 1; the armature object."""
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, f"{name}.bvh")
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
        bpy.ops.import_anim.bvh(filepath=path, global_scale=CM, frame_start=1, update_scene_fps=True)
    ob = bpy.context.active_object
    ob.name = name
    return ob


def cut_walks(ob):
    """The five base walks as consecutive cycles of the armature's take: copies of its Action, each
    with its Manual Frame Range on one cycle (the issue's trial), named as Walker guesses them.
    {role: Action}; the flat walk is assigned."""
    take, out = ob.animation_data.action, {}
    for k, role in enumerate(ROLES):
        walk = take.copy()
        walk.name = f"walk_{role}"
        walk.use_frame_range = True
        walk.frame_range = (1 + k * CYCLE, 1 + (k + 1) * CYCLE)
        walk.use_cyclic = True
        walk.use_fake_user = True  # saved with the file, as a user's walks are
        out[role] = walk
    ob.animation_data.action = out["flat"]
    return out


def flat_stance_frames(side, cycles=5):
    """The take's frames on which the foot (0 left, 1 right) lies flat on the floor."""
    first, end = math.ceil(STRIKE * CYCLE), math.ceil((STANCE - ROLL) * CYCLE)
    return [1 + c * CYCLE + side * CYCLE // 2 + i for c in range(cycles - side) for i in range(first, end)]


MIXAMO = {"Hips": "Hips", "Spine": "Spine", "Spine1": "Spine1", "Head": "Head"} | {
    f"{side}{bvh}": f"{side}{mixamo}"
    for side in ("Left", "Right")
    for bvh, mixamo in (("UpLeg", "UpLeg"), ("Leg", "Leg"), ("Foot", "Foot"), ("Toe", "ToeBase"))
}
TOE_LENGTH = 8.0  # cm from the ball to the tip of the toes, on the floor in stance


def mixamo_fbx(folder, name="Hero"):
    """A Mixamo-named rig walking the take, as users get it: built, exported with Blender's FBX
    exporter and imported with its FBX importer. Its toes reach TOE_LENGTH past the ball, each ending
    in a `*_End` leaf (mixamorig:LeftToe_End) whose tail the importer makes up. The armature object."""
    ob = import_bvh(bvh_text(walk_take(), toe_end=(0.0, 0.0, TOE_LENGTH)), name)
    for bone in ob.data.bones:
        bone.name = f"mixamorig:{MIXAMO[bone.name]}"
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    for side in ("Left", "Right"):
        toe = ob.data.edit_bones[f"mixamorig:{side}ToeBase"]
        end = ob.data.edit_bones.new(f"mixamorig:{side}Toe_End")
        end.head, end.tail, end.parent, end.use_connect = toe.tail, toe.tail + (toe.tail - toe.head) / 2, toe, True
    bpy.ops.object.mode_set(mode="OBJECT")
    path = os.path.join(folder, f"{name}.fbx")
    bpy.ops.export_scene.fbx(
        filepath=path, object_types={"ARMATURE"}, add_leaf_bones=False, bake_anim_use_nla_strips=False
    )
    bpy.data.objects.remove(ob)
    for action in list(bpy.data.actions):
        bpy.data.actions.remove(action)
    bpy.ops.import_scene.fbx(filepath=path)
    return next(o for o in bpy.context.selected_objects if o.type == "ARMATURE")


BUMPS = 0.15  # m: slopes to 7° under the path (the five walks are cycles of one take on flat ground)


def course():
    """A bumpy terrain ('Bumps') and a path curving over it ('Path')."""
    return B.bumpy(amp=BUMPS), B.curve("Path", [(0, 0, 0), (4, 1, 0), (8, 4, 0), (10, 8, 0)], kind="BEZIER")


def shot(path, **take):
    """Save a .blend to bake from the command line: the BVH take imported as the armature 'Take' (its
    Action 'Take' and the five walks cut from it), the bumpy course."""
    ob = import_bvh(bvh_text(walk_take(**take)))
    cut_walks(ob)
    course()
    bpy.ops.wm.save_as_mainfile(filepath=path)


if __name__ == "__main__":  # python tests/mocap.py SHOT.blend: the synthetic take's shot, for bake_cli.py
    import sys

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    shot(os.path.abspath(sys.argv[1]), dip=(40, 0, 3.0), noise=0.1)
