"""A real motion-capture take, for the issue's targets (tests/test_real_take.py, benchmarks/mocap_targets.py):
a walking take on LaFAN1's skeleton from the download cache (scripts/fetch_mocap.sh), imported with Blender's BVH
importer as a user does, walk cycles cut from it with Walker's `cycle` (make_cycle), baked on a bumpy
terrain along a curving path, and measured as Blender plays every frame, by code of its own."""

import os

import bpy
import mocap
import numpy as np
from evaluate import contact_points, ground_height

from walker_addon.core import takes as cuts
from walker_addon.core.pose import ROLES
from walker_addon.pipeline import Settings, bake
from walker_addon.pipeline.cycle import make_cycle, read_take
from walker_addon.pipeline.job import _tilt, upright_of

CACHE = os.environ.get("WALKER_MOCAP_CACHE", os.path.expanduser("~/.cache/walker/mocap"))
TAKE = os.path.join(CACHE, "lafan1_walk.bvh")  # bvhtools 1.6.0's testBvhFiles/test.bvh
MISSING = f"the real take {TAKE} is not in the cache: run scripts/fetch_mocap.sh first"
GMD_CONTACT, GMD_SPEED, GMD_WINDOW = 0.05, 0.5, 5  # GMD's skating ratio: 5 cm, 0.5 m/s, a 5-frame mean
TOUCHING = 0.005  # m: a contact point this near the ground rests on it, for drift
TARGETS = {  # the issue's, in mm (the skating ratio a fraction)
    "penetration_max_mm": 5,
    "stance_float_median_mm": 5,
    "stance_drift_median_mm": 5,
    "skating_ratio": 0.02,
    "hover_median_mm": 5,
}


def import_take(path=TAKE):
    """The take as Blender's BVH importer gives it to a user: centimetres to metres, Y-up, from frame 1."""
    bpy.ops.import_anim.bvh(filepath=path, global_scale=0.01, frame_start=1, update_scene_fps=True)
    return bpy.context.active_object


def left_strikes(ob, take):
    """The take's left-foot strikes (frames), as `cycle` finds them (the rig's forward axis -Y, its default)."""
    upright = upright_of(ob, _tilt(ob, "-Y"))
    tk = read_take(ob, take, None, None, upright)
    feet = np.stack([tk.mats[b][:, :3, 3] for b, _ in tk.contact], 1) @ upright.T
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    return tk.frames[cuts.strikes(cuts.planted(feet.reshape(len(tk.frames), 2, 2, 3), fps)[:, 0])]


def walks(ob, count):
    """({role: walk cycle}, [the take's (first, last) frames of each]): `cycle`'s steadiest cycle of the
    take as the flat walk, and with count 5 the cycles around it (the two before it and the two after,
    left strike to left strike) as the slope walks. The take stays the armature's Action."""
    take = ob.animation_data.action
    flat = make_cycle(ob, take, "walk_flat")
    cycles = {"flat": flat}
    if count > 1:
        strikes = list(left_strikes(ob, take))
        k = strikes.index(flat.frames[0])
        others = [j for j in range(k - 2, k + 3) if j != k][: count - 1]
        for role, j in zip(ROLES[1:], others):
            cycles[role] = make_cycle(ob, take, f"walk_{role}", (strikes[j], strikes[j + 1]))
    ob.animation_data.action = take
    return {role: c.action for role, c in cycles.items()}, [c.frames for c in cycles.values()]


def baked(ob, walks_by_role):
    """Full mode on the bumpy course with its curving path, every frame checked; the Result."""
    terrain, path = mocap.course()
    return terrain, bake(ob, terrain, path, walks_by_role, Settings(verify="all"))


def played(ob, terrain, result):
    """The bake's figures as Blender plays every frame: the heel and toe points Walker names in its
    report and the balls of the feet (the toe bones' heads) against the terrain's own ray cast."""
    frames = np.array([r["frame"] for r in result.report["frames"]])
    planted = np.array([r["planted"] for r in result.report["frames"]])
    contacts = result.report["summary"]["contact_points"]
    points = contact_points(ob, contacts, frames)
    ground = np.stack([ground_height(terrain, points[:, j, :2]) for j in range(4)], 1)
    toes = [contacts[r].rpartition(":")[0] for r in ("left_toe", "right_toe")]
    balls = contact_points(
        ob,
        dict(
            zip(("left_heel", "left_toe", "right_heel", "right_toe"), [f"{toes[0]}:head"] * 2 + [f"{toes[1]}:head"] * 2)
        ),
        frames,
    )[:, ::2]
    ball_ground = np.stack([ground_height(terrain, balls[:, j, :2]) for j in range(2)], 1)
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    return measure(points, ground, planted, balls, ball_ground, fps)


def measure(points, ground, planted, balls, ball_ground, fps):
    """{figure: value} of TARGETS, and `swinging_skates`: the foot-frames GMD counts as skating while the
    foot swings. points (F, 4, 3) and their ground (F, 4); planted (F, 2) per foot; balls (F, 2, 3) and
    their ground (F, 2)."""
    gap = points[..., 2] - ground
    lowest = gap.reshape(len(gap), 2, 2).min(axis=2)
    drifts = []
    for foot in range(2):
        edges = np.flatnonzero(np.diff(np.r_[0, planted[:, foot].astype(int), 0]))
        for start, end in zip(edges[::2], edges[1::2]):
            far = 0.0
            for c in (2 * foot, 2 * foot + 1):
                resting = points[start:end][gap[start:end, c] < TOUCHING, c, :2]
                if len(resting) > 1:
                    far = max(far, np.linalg.norm(resting[:, None] - resting[None], axis=-1).max())
            drifts.append(far)
    return {
        "penetration_max_mm": max(0.0, -gap.min()) * 1000,
        "stance_float_median_mm": np.median(np.maximum(lowest[planted], 0.0)) * 1000,
        "stance_drift_median_mm": np.median(drifts) * 1000,
        "skating_ratio": skating(balls, ball_ground, fps),
        "hover_median_mm": np.median(gap.min(axis=1)) * 1000,
        "swinging_skates": int((skates(balls, ball_ground, fps) & ~planted).sum()),
    }


def skates(balls, ground, fps):
    """(F, 2) GMD's skating foot-frames: a ball (F, 2, 3) within GMD_CONTACT of its ground (F, 2) on this
    frame and the next moving faster than GMD_SPEED, on the frame and on average over GMD_WINDOW frames."""
    speed = np.r_[[[0.0, 0.0]], np.linalg.norm(np.diff(balls[..., :2], axis=0), axis=-1) * fps]
    box = np.ones(GMD_WINDOW) / GMD_WINDOW
    mean = np.stack([np.convolve(np.pad(s, GMD_WINDOW // 2, mode="edge"), box, "valid") for s in speed.T], 1)
    low = balls[..., 2] - ground < GMD_CONTACT
    contact = low & np.r_[low[1:], low[-1:]]
    return contact & (speed > GMD_SPEED) & (mean > GMD_SPEED)


def skating(balls, ground, fps):
    """GMD's skating ratio: the fraction of frames on which either foot skates."""
    return float(skates(balls, ground, fps).any(axis=1).mean())


def as_captured(ob, cycles):
    """The take's own skating ratio as Blender plays it over the (first, last) frames of `cycles` (each
    ball's ground the height it rests at there, its 1st percentile): what the bake starts from."""
    frames = np.concatenate([np.arange(a, b) for a, b in cycles])
    toes = {"left_heel": "LeftToe:head", "left_toe": "LeftToe:head"}
    balls = contact_points(ob, toes | {"right_heel": "RightToe:head", "right_toe": "RightToe:head"}, frames)[:, ::2]
    rest = np.percentile(balls[..., 2], 1, axis=0) + np.zeros((len(frames), 2))
    fps = bpy.context.scene.render.fps / bpy.context.scene.render.fps_base
    return {"skating_ratio": skating(balls, rest, fps)}
