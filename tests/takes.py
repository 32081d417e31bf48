"""A synthetic motion-capture take on the demo rig: the demo's flat walk cycle carried along a course
(walking in, a turn, a steady straight stretch, a stop and standing), with noise on every channel."""

import math

import bpy
import numpy as np
from mathutils import Matrix, Quaternion, Vector

from walker_addon.blender import actions, demo

FPS = 25
STRIDE = 1.4  # metres per cycle of the demo's flat walk (its preset's stride)
# (frames, speed at the end m/s, heading turned by the end, degrees): speeds and headings ramp linearly
LEGS = ((100, 1.0, 0.0), (50, 1.4, 90.0), (200, 1.4, 0.0), (50, 0.0, 0.0), (50, 0.0, 0.0))
STEADY = (150, 350)  # the frames (from 1) of the straight, steady stretch
NOISE = (0.0005, 0.001)  # standard deviation of the noise on locations (metres) and rotations


def course(legs=LEGS):
    """(n,) speed and heading (radians) on each frame of the take, and its (n, 3) travel in armature space."""
    speed, heading, v, h = [], [], legs[0][1], 0.0
    for n, v_end, turn in legs:
        speed += list(np.linspace(v, v_end, n, endpoint=False) + (v_end - v) / n)
        heading += list(h + np.radians(turn) * (np.arange(1, n + 1) / n))
        v, h = v_end, h + math.radians(turn)
    speed, heading = np.array(speed), np.array(heading)
    forward = np.stack([np.sin(heading), -np.cos(heading), np.zeros_like(heading)], 1)  # the rig faces -Y
    travel = np.cumsum(forward * speed[:, None] / FPS, axis=0)
    return speed, heading, travel


def take(ob, name="take", legs=LEGS, seed=3, mode="QUATERNION"):
    """The take keyed on every frame from 1 on `ob` (the demo rig), with the demo walks' channels, over
    `legs` (the course above by default); its hips' rotation keyed in `mode` (the pose bone set to it),
    Euler angles kept continuous from frame to frame as an importer keys them."""
    walk = demo.load_walks_preset()["walks"]["flat"]
    cycle = walk["frame_end"] - walk["frame_start"]
    speed, heading, travel = course(legs)
    phase = np.cumsum(speed / (STRIDE * FPS))  # cycles walked by each frame
    at = np.mod(phase, 1.0) * cycle
    channels = {}
    for ch in walk["channels"]:
        values = np.asarray(ch["values"], float)
        channels[(ch["bone"], ch["path"], ch["index"])] = np.interp(at, np.arange(len(values)), values)
    rest = ob.data.bones["hips"].matrix_local
    loc = np.stack([channels[("hips", "location", i)] for i in range(3)], 1)
    rot = np.stack([channels[("hips", "rotation_quaternion", i)] for i in range(4)], 1)
    for f in range(len(at)):
        basis = Matrix.Translation(Vector(loc[f])) @ Quaternion(rot[f]).normalized().to_matrix().to_4x4()
        world = Matrix.Translation(Vector(travel[f])) @ Matrix.Rotation(heading[f], 4, "Z")
        moved = rest.inverted() @ world @ rest @ basis
        loc[f], rot[f] = moved.to_translation(), moved.to_quaternion()
    for i in range(3):
        channels[("hips", "location", i)] = loc[:, i]
    if mode == "QUATERNION":
        for i in range(4):
            channels[("hips", "rotation_quaternion", i)] = rot[:, i]
    else:
        for i in range(4):
            del channels[("hips", "rotation_quaternion", i)]
        euler = [Quaternion(rot[0]).to_euler(mode)]
        for q in rot[1:]:
            euler.append(Quaternion(q).to_euler(mode, euler[-1]))
        for i in range(3):
            channels[("hips", "rotation_euler", i)] = np.array([e[i] for e in euler])
        ob.pose.bones["hips"].rotation_mode = mode
    rng = np.random.default_rng(seed)
    action, slot = actions.new_action(name, ob)
    bag = actions.channelbag(action, slot, create=True)
    frames = np.arange(1, len(at) + 1, dtype=float)
    for (bone, prop, index), values in channels.items():
        noisy = values + rng.normal(0.0, NOISE[prop != "location"], len(values))
        path = f'pose.bones["{bpy.utils.escape_identifier(bone)}"].{prop}'
        actions.write_fcurve(bag, path, index, frames, noisy, group=bone)
    action.use_fake_user = True
    return action
