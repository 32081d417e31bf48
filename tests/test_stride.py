"""Speed: stride-matched, a foot in stance stays put on a straight path, in-place or root-motion walks; a
fixed speed plays the walks at the cadence that matches it, within their play rates."""

import math

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import contact_points

from walker_addon.blender import actions
from walker_addon.core.errors import WalkerError
from walker_addon.core.pose import ROLES
from walker_addon.pipeline import Settings, bake


def stance_drift(ob, frames, contacts, side, start_phase, length):
    """(largest XY travel of a foot's heel during any of its whole stances, how many whole stances).

    A stance is the closed half cycle, phase start..start+0.5: the builders' walks have the foot down
    at both ends (it lands at the first and lifts after the last), so a bake one frame out of phase
    either way puts a swing frame into the window."""
    pts = contact_points(ob, contacts, frames)
    heel = pts[:, 0 if side == "L" else 2, :2]
    phase = np.mod(frames - frames[0], length) / length
    worst, whole = 0.0, 0
    in_stance = np.mod(phase - start_phase + 1e-9, 1.0) <= 0.5 + 2e-9
    starts = np.flatnonzero(in_stance & ~np.r_[False, in_stance[:-1]])
    for s in starts:
        e = s
        while e + 1 < len(frames) and in_stance[e + 1]:
            e += 1
        if e - s == length // 2:  # whole stances only: length / 2 + 1 frames
            whole += 1
            worst = max(worst, np.linalg.norm(heel[s : e + 1] - heel[s], axis=1).max())
    return worst, whole


def test_in_place_stance_foot_does_not_slide(clean_bpy):
    """As Blender plays the bake, each heel stays put through every whole stance of a 6 m walk (it
    moves 0.5 µm, float32's grain at a few metres). 10 µm is far below what a regression gives: the
    bake one frame out of phase either way moves a heel 100 mm in a stance, a stride 1 % off 6 mm."""
    ob = B.rig()
    walks = B.five_walks(ob)
    result = bake(ob, B.plane(), B.line(heading_deg=35.0, length=6.0), walks, Settings(contacts=B.CONTACTS))
    assert result.report["summary"]["strides_m"]["flat"] == pytest.approx(1.2, abs=1e-6)
    frames = np.arange(1, result.report["summary"]["frames"] + 1)
    for side, start in (("L", 0.0), ("R", 0.5)):
        drift, whole = stance_drift(ob, frames, B.CONTACTS, side, start, 24)
        assert whole >= 4, (side, whole)
        assert drift < 1e-5, (side, drift)


def test_a_fixed_speed_plays_the_walks_at_the_cadence_that_matches_it(clean_bpy):
    """At --speed 1.5, 1.25x the walks' own 1.2 m/s, they play 1.25x as fast (a cycle every 19.2
    frames), so as Blender plays the bake each heel stays put through every whole stance; played at
    their own cadence (24 frames a cycle) each stance would slide a quarter stride."""
    ob = B.rig()
    walks = B.five_walks(ob)
    settings = Settings(contacts=B.CONTACTS, speed=1.5)
    result = bake(ob, B.plane(), B.line(heading_deg=35.0, length=6.0), walks, settings)
    frames = np.arange(1, result.report["summary"]["frames"] + 1)
    for side, start in (("L", 0.0), ("R", 0.5)):
        drift, whole = stance_drift(ob, frames, B.CONTACTS, side, start, 24 / 1.25)
        assert whole >= 4, (side, whole)
        assert drift < 1e-5, (side, drift)


def test_a_speed_beyond_the_walks_play_rates_is_refused(clean_bpy):
    """The walks play at most 1.4x faster or 0.7x slower than keyed: beyond that a fixed speed is
    refused before anything is written, naming the speeds the walks can cover."""
    ob = B.rig()
    walks = B.five_walks(ob)
    before, plane, path = {a.name for a in bpy.data.actions}, B.plane(), B.line(length=5.0)
    for speed in (2.0, 0.5):
        with pytest.raises(WalkerError) as err:
            bake(ob, plane, path, walks, Settings(contacts=B.CONTACTS, speed=speed))
        assert str(err.value) == (
            f"--speed {speed:g} m/s is beyond what the walks can cover along path 'Path': at their own cadence "
            f"they walk 1.20 m/s there, and Walker plays them at 0.7x to 1.4x their keyed rate, which covers "
            f"--speed 0.84 to 1.68 m/s; or leave --speed out to match their stride"
        )
    assert {a.name for a in bpy.data.actions} == before


def root_motion_rig(static_base=False):
    """A root bone carrying the walk forward, with feet under it that stay planted in stance;
    with `static_base`, under an unkeyed bone above it all (as Rigify's root is)."""
    ob = bpy.data.objects.new("Mover", bpy.data.armatures.new("Mover"))
    B.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    eb = ob.data.edit_bones
    root = eb.new("root")
    root.head, root.tail = (0, 0, 0), (0, -0.3, 0)
    if static_base:
        base = eb.new("base")
        base.head, base.tail = (0, 0, 0), (0, 0, 0.5)
        root.parent = base
    for side, x in (("L", 0.1), ("R", -0.1)):
        foot = eb.new(f"foot.{side}")
        foot.head, foot.tail, foot.parent = (x, 0.05, 0.0), (x, -0.15, 0.0), root
    bpy.ops.object.mode_set(mode="OBJECT")
    return ob


def root_motion_walk(ob, name, stride, length=24):
    action, slot = actions.new_action(name, ob)
    bag = actions.channelbag(action, slot, create=True)
    frames = 1 + np.arange(length + 1, dtype=float)
    phase = (frames - 1) / length
    travel = -stride * phase  # the root walks toward -Y
    rest = np.array(ob.data.bones["root"].matrix_local)[:3, :3]
    local = np.stack([0 * phase, travel, 0 * phase], 1) @ rest
    for i in range(3):
        actions.write_fcurve(bag, 'pose.bones["root"].location', i, frames, local[:, i], "root")
    for side, shift in (("L", 0.0), ("R", 0.5)):
        y, z = B.foot_track(phase + shift, stride)
        rest_f = np.array(ob.data.bones[f"foot.{side}"].matrix_local)[:3, :3]
        rel = np.linalg.inv(rest) @ rest_f  # foot rest frame relative to the root's
        local_f = np.stack([0 * y, y, z], 1) @ rest @ rel
        for i in range(3):
            actions.write_fcurve(bag, f'pose.bones["foot.{side}"].location', i, frames, local_f[:, i], f"foot.{side}")
    action.use_fake_user = True
    return action


@pytest.mark.parametrize("static_base", [False, True])
def test_root_motion_walks_use_their_root_travel(clean_bpy, static_base):
    ob = root_motion_rig(static_base)
    walks = {role: root_motion_walk(ob, f"rm_{role}", s) for role, s in zip(ROLES, (1.3, 0.9, 1.0, 1.1, 1.1))}
    result = bake(ob, B.plane(), B.line(heading_deg=-20.0, length=5.0), walks, Settings(contacts=B.CONTACTS))
    assert result.report["summary"]["strides_m"]["flat"] == pytest.approx(1.3, abs=1e-6)
    frames = np.arange(1, result.report["summary"]["frames"] + 1)
    # The drift is taken out: the root stays over the object origin, and the feet plant.
    bpy.context.scene.frame_set(13)
    assert abs(ob.pose.bones["root"].head.y) < 1e-6 and abs(ob.pose.bones["root"].head.x) < 1e-6
    for side, start in (("L", 0.0), ("R", 0.5)):
        drift, whole = stance_drift(ob, frames, B.CONTACTS, side, start, 24)
        assert whole >= 3 and drift < 1e-5, (side, whole, drift)  # 0.5 µm measured, as in place


def test_speed_override(clean_bpy):
    ob = B.rig()
    walks = B.five_walks(ob)
    result = bake(ob, B.plane(), B.line(length=5.0), walks, Settings(contacts=B.CONTACTS, speed=1.5))
    rows = result.report["frames"]
    step = np.diff([r["position"][0] for r in rows])
    assert np.allclose(step, 1.5 / 24.0, atol=2e-5)  # 24 fps in the factory scene; positions rounded to 10 µm
    assert result.report["summary"]["frames"] == math.floor(5.0 / (1.5 / 24.0)) + 1


def test_the_rest_height_quantile_is_numpys_to_the_bit():
    """gait._percentile (the lower quartile a foot rests at, without np.percentile's overhead) gives
    np.percentile's very number: sizes from one to a few hundred, repeats, float32, NaN, a lone -0. (Of
    zeros of both signs, sorting and numpy's partition may pick either: equal numbers.)"""
    from walker_addon.core import gait

    rng = np.random.default_rng(7)
    for n in list(range(1, 40)) + [57, 131, 400]:
        for scale in (1e-5, 1.0, 300.0):
            values = rng.normal(size=n) * scale
            values[rng.random(n) < 0.2] = values[0]  # repeated values
            for v in (values, values.astype(np.float32)):
                for q in (0, 5, 25, 50, 75, 100, 33.3):
                    assert gait._percentile(v, q) == np.percentile(v, q)
    assert np.isnan(gait._percentile(np.array([1.0, np.nan, 2.0]), 25))
    assert np.signbit(gait._percentile(np.array([-0.0]), 25))
