"""Swing clearance on uneven ground (core/feet/swing.py, docs/method.md eq. 19): a BVH take whose swing
passes its foot low over its floor (tests/mocap.py), its flat walk baked on the bumpy course, every
frame played by Blender and measured by the test's own code; and the floor itself on arrays."""

import os
import subprocess
import sys

import bpy
import builders as B
import mocap
import numpy as np
import pytest
from evaluate import contact_points, ground_height

from walker_addon.core.errors import WalkerError
from walker_addon.core.feet import swing
from walker_addon.core.grounding import CONTACT_ROLES
from walker_addon.core.runs import intervals
from walker_addon.pipeline import Settings, bake

CLEARANCE = Settings().swing_clearance
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
MM = 0.001


def played(swing_clearance, frame_end=None):
    """The low-swinging take's flat walk baked on the bumpy course: ((F, 4, 3) heel and toe points as
    Blender plays every frame, (F, 4) the terrain under them, (F, 4) under where they are on the next
    frame, (F, 2) the planted feet)."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    ob = mocap.import_bvh(mocap.bvh_text(mocap.walk_take(lift=0.0)))  # the ball does not rise in swing
    walk = mocap.cut_walks(ob)["flat"]
    terrain, path = mocap.course()
    settings = Settings(swing_clearance=swing_clearance, frame_end=frame_end)
    result = bake(ob, terrain, path, {"flat": walk}, settings)
    frames = np.array([r["frame"] for r in result.report["frames"]])
    planted = np.array([r["planted"] for r in result.report["frames"]])
    points = contact_points(ob, result.report["summary"]["contact_points"], frames)
    nxt = np.concatenate([points[1:], points[-1:]])
    under = [np.stack([ground_height(terrain, p[:, j, :2]) for j in range(4)], 1) for p in (points, nxt)]
    return points, under[0], under[1], planted


def swings(planted):
    """[(foot, frames)] of every swing the bake has whole (lift-off and strike both baked)."""
    n = len(planted)
    return [(j, np.arange(s, e + 1)) for j in range(2) for s, e in intervals(~planted[:, j]) if s > 0 and e < n - 1]


def sole_gaps(points, under):
    """(F, 2) each foot's lowest contact point over `under`."""
    return (points[..., 2] - under).reshape(len(points), 2, 2).min(axis=2)


@pytest.fixture(scope="module")
def bakes():
    """The take baked with the default clearance and with it off."""
    return played(CLEARANCE), played(0.0)


def test_a_low_swing_clears_bumps_by_the_clearance_at_mid_swing(bakes):
    """Over the middle third of every swing the sole is at least the clearance over the terrain under
    it, and on every swing frame no lower than the ground under where it is on the next frame; with the
    clearance off the same walk passes its foot under 3 cm over the bumps at mid-swing, and below the
    ground it moves onto, as it did before there was a clearance."""
    (points, under, ahead, planted), (off_points, off_under, off_ahead, off_planted) = bakes
    assert (planted == off_planted).all()
    found = swings(planted)
    assert len(found) >= 20  # both feet, every cycle of the bake
    for j, frames in found:
        middle = frames[len(frames) // 3 : len(frames) - len(frames) // 3]
        assert sole_gaps(points, under)[middle, j].min() >= CLEARANCE - 0.5 * MM, (j, frames)
        assert sole_gaps(points, ahead)[frames, j].min() >= -0.5 * MM, (j, frames)
        assert sole_gaps(off_points, off_under)[middle, j].min() < 0.03, (j, frames)
    swinging = ~planted[:-1]  # the last frame has no next one
    assert sole_gaps(off_points, off_ahead)[:-1][swinging].min() < -10 * MM


def test_the_clearance_eases_in_and_out_and_leaves_stance_untouched(bakes):
    """Every contact point of a planted foot where Blender puts it with the clearance off (to 0.1 mm);
    on a swing's first and last frame the sole is no higher over the terrain under it than the walk
    has it, over the ground it moves onto, or 3/4 of the clearance (not eased, it would be the whole
    clearance), so the foot neither pops off the ground nor slams onto it."""
    (points, under, ahead, planted), (off_points, off_under, off_ahead, _) = bakes
    for j in range(2):
        rows = planted[:, j]
        moved = np.linalg.norm(points[rows, 2 * j : 2 * j + 2] - off_points[rows, 2 * j : 2 * j + 2], axis=-1)
        assert moved.max() < 0.1 * MM, (CONTACT_ROLES[2 * j], moved.max())
    clear, own = sole_gaps(points, under), sole_gaps(off_points, off_under)
    rising = clear - sole_gaps(points, ahead)  # how far the ground it moves onto is over the ground under it
    for j, frames in swings(planted):
        ends = [frames[0], frames[-1]]
        allowed = np.maximum.reduce([own[ends, j], rising[ends, j], np.full(2, 0.75 * CLEARANCE)])
        assert (clear[ends, j] <= allowed + 0.5 * MM).all(), (j, frames, clear[frames, j])


def test_a_stance_the_bakes_end_cuts_before_the_foot_is_flat_lands_as_the_walk_does(clean_bpy):
    """A bake ending two frames into a stance: the foot lands on its heel, toes up, as at every other
    strike, not laid flat on its strike frame (its toe dropping in one frame)."""
    points, under, _, planted = played(0.0)
    strikes = [(j, s) for j in range(2) for s, _ in intervals(planted[:, j]) if s > 0]
    j, last = max(strikes, key=lambda strike: strike[1])
    toe_up = [points[s, 2 * k + 1, 2] - under[s, 2 * k + 1] for k, s in strikes if k == j and s < last]
    cut, cut_under, _, cut_planted = played(0.0, frame_end=int(last) + 2)  # frames from 1: frame s + 1 is row s
    assert cut_planted[last:, j].all() and not cut_planted[last - 1, j]
    lifted = cut[last, 2 * j + 1, 2] - cut_under[last, 2 * j + 1]
    assert lifted > min(toe_up) - 2 * MM > 10 * MM, (lifted, toe_up)


def test_the_swing_floor_is_zero_in_stance_and_eased_over_a_swing():
    """On arrays: 0 on planted frames, the clearance over the middle of a swing, the smoothstep ease
    over its first and last EASE, symmetric; a swing the bake's start cuts not eased in (its lift-off
    is not baked) and eased out as the whole one is."""
    planted = np.ones((25, 2), dtype=bool)
    planted[5:16, 0] = False  # a swing lifting off frame 4 and striking on frame 16: n = 12
    planted[:3, 1] = False  # a swing the bake's start cuts
    h = swing.floor(planted, 0.05)
    span = swing.EASE * 12
    assert (h[planted] == 0).all()
    assert np.allclose(h[4 + int(np.ceil(span)) : 17 - int(np.ceil(span)), 0], 0.05)
    assert np.allclose(h[5:16, 0], h[5:16, 0][::-1])
    eased = 0.05 * np.array([x * x * (3 - 2 * x) for x in np.minimum(np.arange(1, 4) / span, 1)])
    assert np.allclose(h[5:8, 0], eased) and 0 < eased[0] < 0.05
    assert np.allclose(h[:3, 1], eased[::-1])


def test_paper_mode_and_zero_switch_the_clearance_off():
    assert Settings().uses("swing_clearance") and not Settings(paper=True).uses("swing_clearance")
    assert not Settings(swing_clearance=0.0).uses("swing_clearance")


@pytest.mark.parametrize("value", [-0.01, np.nan, np.inf])
def test_a_negative_or_nan_clearance_is_refused_before_anything_is_written(clean_bpy, value):
    ob = B.rig("Hero")
    walks = B.five_walks(ob)
    before = sorted(a.name for a in bpy.data.actions)
    with pytest.raises(WalkerError) as exc:
        bake(ob, B.plane(), B.line(length=3.0), walks, Settings(contacts=B.CONTACTS, swing_clearance=value))
    assert str(exc.value) == (
        f"--swing-clearance {value} must be a positive number of metres, or 0 to switch it off"
    ), str(exc.value)
    assert sorted(a.name for a in bpy.data.actions) == before


def test_the_command_line_refuses_a_negative_clearance_and_writes_nothing(tmp_path):
    out = tmp_path / "demo.blend"
    cmd = [sys.executable, CLI, "--demo", "--out", str(out), "--swing-clearance", "-0.01"]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines()[-1] == (
        "walker: error: --swing-clearance -0.01 must be a positive number of metres, or 0 to switch it off"
    ), p.stderr
    assert "Traceback" not in p.stderr and not out.exists()
