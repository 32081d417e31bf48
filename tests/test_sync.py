"""Walks in step (docs/method.md eq. 9c): each walk's foot events found, and walks whose feet land
at other phases time-warped onto the flat walk's before they blend."""

import math

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import contact_points, gaps

from walker_addon.blender import actions
from walker_addon.core import sync
from walker_addon.core.pose import ROLES
from walker_addon.pipeline import Settings, bake, cycles
from walker_addon.pipeline.job import prepare

DEMO_CONTACTS = {
    "left_heel": "heel.L:head",
    "left_toe": "toe.L:tail",
    "right_heel": "heel.R:head",
    "right_toe": "toe.R:tail",
}
RIGHT_LEG = ("thigh.R", "shin.R", "foot.R", "heel.R", "toe.R")
SYNC_WARNING = "could not be brought in step"


def stepping(ob, name, strikes=(0.0, 0.5), duty=0.6, stride=1.2, length=24, start=1, lean=0.0):
    """An in-place walk of B.rig: each foot strikes at its phase in `strikes` (left, right), moves
    back at `stride` a cycle for `duty` of the cycle, then swings forward, lifted, to its next strike.
    Its true events: strike at strikes[i], lift at strikes[i] + duty."""
    action, slot = actions.new_action(name, ob)
    bag = actions.channelbag(action, slot, create=True)
    frames = start + np.arange(length + 1, dtype=float)
    phase = (frames - start) / length
    for side, strike in zip(("L", "R"), strikes):
        u = np.mod(phase - strike, 1.0)
        stance = u < duty
        swing = (u - duty) / (1.0 - duty)
        y = np.where(stance, -stride * duty / 2 + stride * u, stride * duty / 2 - stride * duty * swing)
        z = np.where(stance, 0.0, 0.08 * np.sin(math.pi * swing))
        rest = np.array(ob.data.bones[f"foot.{side}"].matrix_local)[:3, :3]
        local = np.stack([np.zeros_like(y), y, z], 1) @ rest  # world delta -> bone-local
        for i in range(3):
            actions.write_fcurve(bag, f'pose.bones["foot.{side}"].location', i, frames, local[:, i], f"foot.{side}")
    q = np.array([math.cos(lean / 2), math.sin(lean / 2), 0.0, 0.0])
    for i in range(4):
        actions.write_fcurve(
            bag, 'pose.bones["hips"].rotation_quaternion', i, frames, np.full(len(frames), q[i]), "hips"
        )
    action.use_fake_user = True
    return action


def true_events(strikes, duty):
    return np.array([strikes[0], strikes[0] + duty, strikes[1], strikes[1] + duty]) % 1.0


def frames_apart(a, b, length):
    return np.abs((a - b + 0.5) % 1.0 - 0.5) * length


def found_events(ob, walks):
    job = prepare(ob, B.plane(), B.line(length=3.0), walks, Settings(contacts=B.CONTACTS))
    return job, cycles.foot_events(job, cycles.Cycles(*cycles.strides(job)).drift)


# Each walk's left and right strikes, stance share, cycle length and first frame: events on frames
# and between them, a walk with a double support longer on one side, and walks not starting on frame 1.
KNOWN = [
    ((0.0, 0.5), 0.6, 24, 1),
    ((0.13, 0.61), 0.58, 24, 1),
    ((0.8, 0.27), 0.62, 30, 5),
    ((0.3, 0.75), 0.55, 20, -3),
    ((0.55, 0.05), 0.65, 26, 11),
]


def test_foot_events_are_found_within_a_frame(clean_bpy):
    """On walks whose strikes and lifts are known, the four events are found within half a frame
    (0.31 at most, where an event falls between two keys), and each foot takes one step a cycle."""
    ob = B.rig("Hero")
    walks = {
        role: stepping(ob, f"walk_{role}", strikes, duty, length=n, start=start)
        for role, (strikes, duty, n, start) in zip(ROLES, KNOWN)
    }
    _, found = found_events(ob, walks)
    for (events, steps), (strikes, duty, n, _) in zip(found, KNOWN):
        assert frames_apart(events, true_events(strikes, duty), n).max() < 0.5, (events, strikes)
        assert steps.tolist() == [1, 1]


def test_a_phase_map_puts_the_events_on_the_flat_walks():
    """On arrays: the map takes each flat-walk event to the walk's own, is monotone and cyclic, and a
    walk whose events come in another order, or fall apart where the flat walk's fall together, is
    not matched, with the reason."""
    flat = true_events((0.0, 0.5), 0.6)
    walk = true_events((0.15, 0.62), 0.58)  # shifted, and its left/right gap unequal
    knots, why = sync.phase_map(flat, walk, 1 / 24)
    assert why is None
    assert np.abs(sync.warp(flat, knots) - walk).max() < 1e-12
    p = np.linspace(0.0, 1.0, 1001)
    own = np.unwrap(sync.warp(p, knots), period=1.0)
    assert (np.diff(own) > 0).all() and own[-1] - own[0] == pytest.approx(1.0)
    _, why = sync.phase_map(flat, true_events((0.0, 0.5), 0.4), 1 / 24)  # a run: each foot lifts before the other lands
    assert why == "its right lift does not come after its left strike, as the flat walk's does"
    tied = true_events((0.0, 0.5), 0.5)  # no double support: a lift on each strike
    _, why = sync.phase_map(tied, true_events((0.0, 0.4), 0.5), 1 / 24)
    assert why == "its right strike and left lift fall apart where the flat walk's fall together"


def rotate(walk, frames, bones=None):
    """Turn a cyclic walk's keys `frames` on in time (of `bones`' channels only, if given)."""
    for fc in actions.channelbag(walk, walk.slots[0]).fcurves:
        if bones is None or any(f'"{b}"' in fc.data_path for b in bones):
            co = np.empty(2 * len(fc.keyframe_points))
            fc.keyframe_points.foreach_get("co", co)
            values = np.roll(co[1::2][:-1], frames)
            co[1::2] = np.r_[values, values[0]]
            fc.keyframe_points.foreach_set("co", co)
            fc.update()


def played_drift(ob, terrain, result):
    """The largest distance (mm) a contact point slides over the ground while its foot is planted and
    it touches the terrain (within 2 mm), as Blender plays every frame of the bake."""
    frames = np.array([r["frame"] for r in result.report["frames"]])
    planted = np.array([r["planted"] for r in result.report["frames"]])
    pts = contact_points(ob, DEMO_CONTACTS, frames)
    gap = gaps(ob, terrain, DEMO_CONTACTS, frames)
    worst = 0.0
    for c in range(4):
        down = planted[:, c // 2]
        starts = np.flatnonzero(down & ~np.r_[False, down[:-1]])
        ends = np.flatnonzero(down & ~np.r_[down[1:], False])
        for s, e in zip(starts, ends):
            touching = s + np.flatnonzero(gap[s : e + 1, c] < 0.002)
            if len(touching) > 1:
                xy = pts[touching, c, :2]
                worst = max(worst, float(np.linalg.norm(xy - xy[0], axis=1).max()))
    return 1000 * worst, gap


def demo_bake(shifted):
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    course = B.demo_course()
    walks = course["walks"]
    if shifted:  # by up to 20 % of the 25-frame cycle
        rotate(walks["uphill"], 3)
        rotate(walks["downhill"], -4)
        rotate(walks["cross_left_high"], 5)
        rotate(walks["cross_right_high"], -2)
    result = bake(course["armature"], course["terrain"], course["path"], walks, Settings())
    return course, result


def test_walks_out_of_step_bake_as_well_as_walks_in_step(clean_bpy):
    """The demo's walks shifted by up to 5 of their 25 frames bake in full mode on the demo's hills,
    with no warning, as well as the walks in step: stance drift within 0.1 mm of theirs, in the report
    and as Blender plays every frame (the warped walks are sampled between their keys and their events
    are found to a tenth of a frame, which moves a planted foot by hundredths of a millimetre). Blended
    out of step, as before, the feet slid up to 14 mm. A walk whose left/right gap differs from the
    flat walk's, whose map is no pure shift, is the next test's."""
    figures = {}
    for shifted in (False, True):
        course, result = demo_bake(shifted)
        assert not [w for w in result.warnings if SYNC_WARNING in w or "contact frames" in w]
        drift, gap = played_drift(course["armature"], course["terrain"], result)
        planted = np.array([r["planted"] for r in result.report["frames"]])
        assert np.abs(gap.reshape(-1, 2, 2).min(axis=2)[planted]).max() < 0.005  # planted feet on the ground
        figures[shifted] = result.report["summary"]["quality"]["full"], drift
    (steady, steady_drift), (warped, warped_drift) = figures[False], figures[True]
    assert warped_drift <= steady_drift + 0.1, (warped_drift, steady_drift)
    for key in ("stance_drift_max_mm", "stance_drift_median_mm"):
        assert warped[key] <= steady[key] + 0.1, (key, warped[key], steady[key])
    assert warped["skating_ratio"] == 0.0


@pytest.mark.parametrize("later, most", [(1, 5.0), (4, 8.0)])
def test_a_walk_whose_feet_keep_another_rhythm_bakes_with_its_feet_planted(clean_bpy, later, most):
    """One walk's right leg a frame, or a sixth of a cycle (4 frames), later than its body and left
    leg: blended out of step, a planted foot was 49.8 mm off the ground at 4 frames and the bake was
    refused; warped onto the flat walk's events (left offset 0, right 4 frames: parts of it play at a
    third and at 1.7 times its speed) it bakes without a warning, every planted foot on the terrain as
    Blender plays it, its stance drift within the issue's 5 mm at a frame (4.2 mm: the leg out of time
    with the body lets the foot rock in stance, and its flat-foot phases differ from the in-step
    walk's by one or two of 26) and 8 mm at 4 frames (6.7 mm: its stance feet, played at other speeds,
    slide where the lock eases in and out)."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    course = B.demo_course()
    rotate(course["walks"]["cross_right_high"], later, RIGHT_LEG)
    result = bake(course["armature"], course["terrain"], course["path"], course["walks"], Settings())
    assert result.warnings == []
    drift, gap = played_drift(course["armature"], course["terrain"], result)
    planted = np.array([r["planted"] for r in result.report["frames"]])
    assert np.abs(gap.reshape(-1, 2, 2).min(axis=2)[planted]).max() < 0.005
    assert drift < most


def test_the_demo_walks_are_in_step_and_play_as_keyed(clean_bpy):
    """The demo's walks land within half a frame of the flat walk's: none is warped."""
    course = B.demo_course()
    job = prepare(course["armature"], course["terrain"], course["path"], course["walks"], Settings())
    cycles.measure(job)
    assert job.warps == [None] * 5


def test_walks_whose_steps_cannot_be_matched_are_warned(clean_bpy):
    """A walk taking two steps a foot in its cycle, and a run among walks (each foot lifting before
    the other lands), cannot be brought in step: each is warned of with the reason, and plays as
    keyed; the walk merely shifted is brought in step without a word."""
    ob = B.rig("Hero")
    walks = {role: stepping(ob, f"walk_{role}") for role in ROLES}
    walks["uphill"] = B.walk(ob, "double_uphill", stride=0.8, length=12, cycles=2)
    walks["downhill"] = stepping(ob, "run_downhill", duty=0.4)
    walks["cross_left_high"] = stepping(ob, "shifted_left_high", strikes=(0.2, 0.7))
    result = bake(ob, B.plane(), B.line(length=3.0), walks, Settings(contacts=B.CONTACTS))
    sync_warnings = [w for w in result.warnings if SYNC_WARNING in w]
    tail = "so blended they are out of step and the feet slip: make each walk one gait cycle with the flat walk's steps"
    assert sync_warnings == [
        "walk 'double_uphill' could not be brought in step with 'walk_flat' (its left and right feet take "
        f"2 and 2 steps a cycle, the flat walk's 1 and 1), {tail}",
        "walk 'run_downhill' could not be brought in step with 'walk_flat' (its right lift does not come "
        f"after its left strike, as the flat walk's does), {tail}",
    ]
