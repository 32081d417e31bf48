"""Beyond the paper: planted feet reach the ground, never sink, stay put, and each switch works."""

import math

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import contact_points, ground_height, keys

from walker_addon.blender import demo
from walker_addon.pipeline import Settings, bake

DEMO_CONTACTS = {
    "left_heel": "heel.L:head",
    "left_toe": "toe.L:tail",
    "right_heel": "heel.R:head",
    "right_toe": "toe.R:tail",
}


def harsh_terrain():
    """Noisy bumps, a 40° ridge across the way and a 15 cm step, as a fine height field."""
    xs = np.linspace(-15, 15, 301)
    x, y = np.meshgrid(xs, xs)
    rng = np.random.default_rng(7)
    z = 0.03 * rng.standard_normal(x.shape)  # noise of a few centimetres
    z += np.clip(0.84 * (0.6 - np.abs(x - 3.0)), 0, None)  # a ridge with 40° flanks
    z += np.where(x < -3.0, 0.15, 0.0)  # a 15 cm step down
    return B.grid_mesh("Harsh", (xs, z))


def demo_bake(**settings):
    built = demo.build_demo(bpy.context.scene)
    result = bake(
        built["armature"],
        built["terrain"],
        built["path"],
        built["walks"],
        Settings(action_name=f"w{len(bpy.data.actions)}", **settings),
    )
    return built, result


def planted_gaps(ob, terrain, result):
    """(frames, planted (F, 2), lowest gap per foot (F, 2)) as Blender plays the bake."""
    frames = np.array([r["frame"] for r in result.report["frames"]])
    planted = np.array([r["planted"] for r in result.report["frames"]])
    pts = contact_points(ob, DEMO_CONTACTS, frames)
    gaps = pts[..., 2] - ground_height(terrain, pts[..., :2].reshape(-1, 2)).reshape(len(frames), 4)
    return frames, planted, gaps.reshape(len(frames), 2, 2)


def test_demo_full_mode_figures(clean_bpy):
    built, result = demo_bake()
    q = result.report["summary"]["quality"]
    full, paper = q["full"], q["paper"]
    assert full["penetration_max_mm"] <= 2.0
    assert full["stance_float_max_mm"] <= 5.0
    assert full["knee_hyperextension_frames"] == 0
    assert full["stance_drift_max_mm"] <= 5.0  # on every stance
    assert full["skating_ratio"] == 0.0
    # Beyond the paper is better than the paper on every figure it works on.
    assert full["stance_drift_max_mm"] < paper["stance_drift_max_mm"] / 3
    assert full["stance_float_max_mm"] < paper["stance_float_max_mm"] / 10
    assert full["pelvis_jerk_max_m_s3"] < paper["pelvis_jerk_max_m_s3"] / 3
    # As Blender plays it: each planted foot's lowest point on the surface, no contact point below it.
    frames, planted, gaps = planted_gaps(built["armature"], built["terrain"], result)
    lowest = gaps.min(axis=2)
    assert np.abs(lowest[planted]).max() < 1e-3  # the issue: planted feet reach the surface within 1 mm
    assert gaps.min() > -1e-3


def test_released_feet_blend_into_the_swing_without_a_pop(clean_bpy):
    """Kovar et al.: a lock let go in one frame pops the foot. Against the same course baked with the
    feet as the walk moves them (no IK, alignment or lock), Walker's correction to a swinging foot's
    heel and toe grows and fades gently: under 1 m/s and 25 m/s² horizontally (a 5 cm correction
    dropped in one frame would be 1.25 m/s and 31 m/s²)."""
    built, full = demo_bake()
    free, plain = demo_bake(foot_ik=False, foot_align=False, foot_lock=False)
    frames = np.array([r["frame"] for r in full.report["frames"]])
    assert len(plain.report["frames"]) == len(frames)
    swing = ~np.array([r["planted"] for r in full.report["frames"]])
    correction = (
        contact_points(built["armature"], DEMO_CONTACTS, frames)
        - contact_points(free["armature"], DEMO_CONTACTS, frames)
    )[..., :2]
    velocity = np.linalg.norm(np.diff(correction, axis=0), axis=2) * 25.0
    acceleration = np.linalg.norm(np.diff(correction, 2, axis=0), axis=2) * 25.0**2
    feet = np.repeat(swing, 2, axis=1)  # heel and toe of each foot
    assert velocity[feet[1:]].max() < 1.0
    assert acceleration[feet[1:-1]].max() < 25.0
    assert velocity[feet[1:]].max() > 0.2  # the lock did correct the swinging feet


@pytest.mark.parametrize("curve", ["tight", "straight"])
def test_harsh_terrain(clean_bpy, curve):
    terrain = harsh_terrain()
    built = demo.build_demo(bpy.context.scene)
    bpy.data.objects.remove(built["terrain"])
    if curve == "tight":  # a 2.5 m radius turn over the ridge and the step
        pts = [(6.0, -4.0, 0), (6.0, 0.0, 0), (3.5, 2.5, 0), (0.0, 1.0, 0), (-6.0, 1.0, 0)]
    else:
        pts = [(8.0, 0.0, 0), (-8.0, 0.0, 0)]
    path = B.curve("HarshPath", pts, "BEZIER")
    result = bake(built["armature"], terrain, path, built["walks"], Settings())
    full = result.report["summary"]["quality"]["full"]
    assert full["penetration_max_mm"] <= 2.0, full
    assert full["stance_float_max_mm"] <= 5.0, full
    assert full["stance_drift_max_mm"] <= 5.0, full
    assert full["skating_ratio"] == 0.0, full
    assert full["knee_hyperextension_frames"] == 0, full
    for (path, _), values in keys(result.action).items():
        assert np.isfinite(values).all(), path


def test_unreachable_ground_lowers_the_body(clean_bpy):
    """A planted foot on a 60 cm ledge beside the path: the leg cannot reach the other foot's
    ground without the body coming down, and nothing goes NaN."""
    xs = np.linspace(-10, 10, 201)
    x, y = np.meshgrid(xs, xs)
    z = np.where(y > 0.02, 0.0, -0.6)  # the walker's right foot walks beside a 60 cm drop
    terrain = B.grid_mesh("Ledge", (xs, z))
    built = demo.build_demo(bpy.context.scene)
    bpy.data.objects.remove(built["terrain"])
    path = B.curve("Edge", [(-6.0, 0.0, 0), (6.0, 0.0, 0)], "POLY")
    paper = bake(built["armature"], terrain, path, built["walks"], Settings(paper=True, action_name="p"))
    full = bake(built["armature"], terrain, path, built["walks"], Settings(action_name="f"))
    zp = np.array([r["body_offset"] + r["ground"][2] for r in paper.report["frames"]])
    zf = np.array([r["body_offset"] + r["ground"][2] for r in full.report["frames"]])
    assert np.isfinite(zf).all()
    assert np.median(zp - zf) > 0.1  # the body comes down to let the feet reach
    assert full.report["summary"]["quality"]["full"]["knee_hyperextension_frames"] == 0


def test_each_switch_switches_its_feature_off(clean_bpy):
    built, full = demo_bake()
    q = full.report["summary"]["quality"]["full"]
    no_lock = demo_bake(foot_lock=False)[1].report["summary"]["quality"]["full"]
    assert no_lock["stance_drift_median_mm"] > 3 * q["stance_drift_median_mm"]
    no_ik = demo_bake(foot_ik=False)[1].report["summary"]["quality"]["full"]
    assert no_ik["stance_float_max_mm"] > 10 * max(q["stance_float_max_mm"], 1.0)
    assert demo_bake(paper=True)[1].report["summary"]["mode"] == "paper"

    def tilt(result):
        """Mean gap of the higher end of a foot in mid-stance, where the walks hold it flat:
        alignment lays the sole on the ground."""
        ob = bpy.data.objects[result.action.slots[0].name_display]
        frames, planted, gaps = planted_gaps(ob, bpy.data.objects[built["terrain"].name], result)
        mid = []
        for j in range(2):
            edges = np.flatnonzero(np.diff(np.r_[0, planted[:, j].astype(int), 0]))
            for s, e in zip(edges[::2], edges[1::2]):
                third = (e - s) // 3
                mid += [gaps[f, j].max() for f in range(s + third, e - third)]
        return np.mean(mid)

    aligned = tilt(demo_bake()[1])
    unaligned = tilt(demo_bake(foot_align=False)[1])
    assert unaligned > 2 * aligned

    def jitter(result):
        w = np.array([r["w_fb"] for r in result.report["frames"]])
        return np.abs(np.diff(w, 2)).mean()

    xs = np.linspace(-12, 12, 241)
    terrain = B.grid_mesh("Noisy", (xs, 0.03 * np.random.default_rng(3).standard_normal((241, 241))))
    bpy.context.view_layer.objects.active = None
    ob, walks = built["armature"], built["walks"]
    path = B.line("Across", start=(-8, -1, 0), length=16.0)
    smooth = bake(ob, terrain, path, walks, Settings(action_name="s"))
    rough = bake(ob, terrain, path, walks, Settings(smoothing=False, action_name="r"))
    assert jitter(rough) > 3 * jitter(smooth)
    assert math.isclose(smooth.report["summary"]["distance_m"], 16.0, abs_tol=0.1)


def test_toe_bends_over_crests_and_hollows(clean_bpy):
    """Ridges and hollows 30 cm apart (15° facets, so a toe bends by up to 30°), walked across: the
    flat foot lays its sole along the ground under its heel and ball and bends its toe onto the ground
    under the tip, so heel, ball and tip all keep their flat-ground heights over the terrain, and the
    toe bone turns against the foot where the facets differ. Without the toe bend the heel-tip line
    cuts through a crest, and the ball sits 13 mm over the ground instead of 20."""
    xs = np.linspace(-6, 6, 241)  # 5 cm: every crest and hollow is a vertex row
    x, _ = np.meshgrid(xs, xs)
    z = 0.04 * (1 - np.abs(np.mod(x, 0.6) / 0.15 - 2)) + 0.04  # a triangle wave: slopes ±0.27
    terrain = B.grid_mesh("Corrugated", (xs, z))
    built = demo.build_demo(bpy.context.scene)
    bpy.data.objects.remove(built["terrain"])
    path = B.curve("Across", [(-4.0, 0.0, 0), (4.0, 0.0, 0)], "POLY")
    result = bake(built["armature"], terrain, path, built["walks"], Settings())
    ob = built["armature"]
    frames = np.array([r["frame"] for r in result.report["frames"]])
    planted = np.array([r["planted"] for r in result.report["frames"]])
    balls = {
        "left_heel": "heel.L:head",
        "left_toe": "toe.L:head",
        "right_heel": "heel.R:head",
        "right_toe": "toe.R:head",
    }
    tips = contact_points(ob, DEMO_CONTACTS, frames)
    ball = contact_points(ob, balls, frames)[:, 1::2]
    under = ground_height(terrain, np.concatenate([tips, ball], 1)[..., :2].reshape(-1, 2)).reshape(len(frames), 6)
    gap, ball_gap = tips[..., 2] - under[:, :4], ball[..., 2] - under[:, 4:]
    bends = []
    for j, side in enumerate("LR"):
        edges = np.flatnonzero(np.diff(np.r_[0, planted[:, j].astype(int), 0]))
        for s, e in zip(edges[::2], edges[1::2]):
            if s == 0 or e == len(frames):
                continue  # a stance the bake cuts
            mid = np.arange(s + 3, s + 7)  # the demo walks' foot flat: 10-30 % of the cycle from heel strike
            for f in mid:
                assert np.abs(gap[f, 2 * j : 2 * j + 2]).max() < 1e-3, (frames[f], side, gap[f])
                assert abs(ball_gap[f, j] - 0.02) < 3e-3, (frames[f], side, ball_gap[f, j])  # 2 cm up, as on the level
            bpy.context.scene.frame_set(int(frames[mid[len(mid) // 2]]))
            foot, toe = ob.pose.bones[f"foot.{side}"].matrix, ob.pose.bones[f"toe.{side}"].matrix
            bends.append(foot.to_3x3().col[1].angle(toe.to_3x3().col[1]))
    assert np.ptp(np.degrees(bends)) > 10  # the toe turns against the foot by what the ground asks


def test_two_bone_ik_meets_reachable_targets_and_stops_short_of_the_others():
    """Random bent legs and ankle targets up to 15 cm from the posed ankle: a reachable one is met
    exactly, bone lengths are kept and the knee bends to the side the pose bends it; an unreachable
    one is met as nearly as a leg straight to REACH of its length allows, and flagged."""
    from walker_addon.core.feet.legs import REACH, two_bone
    from walker_addon.core.rotations import unit

    rng = np.random.default_rng(5)
    n = 5000
    hip = rng.normal(size=(n, 3))
    down = unit(np.array([0.0, 0.0, -1.0]) + 0.3 * rng.normal(size=(n, 3)))
    forward = unit(np.cross(down, rng.normal(size=(n, 3))))
    knee = hip + 0.45 * unit(down + 0.2 * forward)
    ankle = knee + 0.43 * unit(down - 0.2 * forward)  # the knee bent forward, about 23°
    target = ankle + rng.uniform(-0.15, 0.15, (n, 3))
    new_knee, reached, beyond = two_bone(hip, knee, ankle, target, REACH)
    longest = (0.45 + 0.43) * REACH
    far = np.linalg.norm(target - hip, axis=1) > longest
    assert 0.1 < far.mean() < 0.6  # both kinds are tried
    np.testing.assert_array_equal(beyond, far)
    np.testing.assert_allclose(reached[~far], target[~far], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(reached[far] - hip[far], axis=1), longest, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(new_knee - hip, axis=1), 0.45, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(reached - new_knee, axis=1), 0.43, rtol=1e-9)
    axis = unit(reached - hip)
    off = (new_knee - hip) - np.sum((new_knee - hip) * axis, axis=1, keepdims=True) * axis
    assert (np.sum(off * forward, axis=1) > 0).all()  # never folds backward


def test_toe_bone_and_ball_found_under_a_toe_end_bone(clean_bpy):
    """A toe point on a bone below the toe bone (Mixamo's LeftToe_End) still finds the toe bone, the
    foot's child on the way to it, and the ball at its head; a toe point on the foot bone has none."""
    from walker_addon.blender import read
    from walker_addon.core.feet import legs

    ob = demo.build_demo(bpy.context.scene)["armature"]
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    for side in "LR":
        toe = ob.data.edit_bones[f"toe.{side}"]
        end = ob.data.edit_bones.new(f"toe_end.{side}")
        end.head, end.tail, end.parent = toe.tail, toe.tail + toe.vector * 0.3, toe
    bpy.ops.object.mode_set(mode="OBJECT")
    rig = read.rig(ob)

    def contacts(toe_point, end):
        return {
            f"{side}_{part}": (rig.index(bone.format(s=s)), e)
            for side, s in (("left", "L"), ("right", "R"))
            for part, bone, e in (("heel", "heel.{s}", "head"), ("toe", toe_point, end))
        }

    found = legs.feet_and_toes(rig, contacts("toe_end.{s}", "head"))
    assert [(rig.names[f], rig.names[t]) for f, t in found] == [("foot.L", "toe.L"), ("foot.R", "toe.R")]
    found_legs = legs.find_legs(rig, contacts("toe_end.{s}", "head"))
    assert [rig.names[leg.toe] for leg in found_legs] == ["toe.L", "toe.R"]
    assert [t for _, t in legs.feet_and_toes(rig, contacts("foot.{s}", "tail"))] == [None, None]


def test_drift_catches_a_foot_that_hovers_while_it_slides():
    """A planted foot 2.1 mm up, sliding 5 cm, drifts 5 cm; a heel that lifts off as the foot rolls
    onto its toe does not count once it is off the ground."""
    from walker_addon.core import quality

    n = 20
    pts = np.zeros((n, 4, 3))
    pts[:, 1, 0] = pts[:, 3, 0] = 0.2  # toes ahead of heels
    pts[:, 2:, 1] = 0.2  # the right foot beside the left
    pts[:, :2, 0] += np.linspace(0, 0.05, n)[:, None]  # the left foot slides 5 cm ...
    pts[:, :2, 2] = 0.0021  # ... hovering 2.1 mm
    pts[10:, 2, 2] = np.linspace(0.01, 0.1, 10)  # the right heel lifts off over the stance's second half
    pts[10:, 2, 0] -= np.linspace(0.01, 0.05, 10)  # and moves back as it rises
    planted = np.ones((n, 2), dtype=bool)
    q = quality.figures(pts, np.zeros((n, 4)), planted, 25.0, np.zeros(n), np.zeros((n, 2), bool), pts[:, 1::2])
    assert q["stance_drift_max_mm"] == pytest.approx(50.0, abs=0.01)
    assert q["stance_drift_median_mm"] == pytest.approx(25.0, abs=0.01)  # the right foot: 0 mm
