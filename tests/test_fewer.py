"""Fewer than five walks: a slope walk left out gives its weight to the walk below it (docs/method.md,
*Fewer than five walks*), from bake(), the command line and the panel.

Oracles: the rule computed here from eq. 2-3; Blender's own NLA playing the stack without the walk
left out; the walker's distance per cycle against the walks' own strides; and the harsh terrain of
tests/test_feet.py played on every frame, the feet measured against the terrain as Blender evaluates it.
"""

import json
import math
import os
import subprocess
import sys

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import gaps, keys
from test_blend import NLA_SKIP, add_bones, compare_with_nla, key_extra, slope_plane
from test_feet import DEMO_CONTACTS, harsh_terrain

import walker_addon
from walker_addon.blender import demo
from walker_addon.core.pose import ROLES
from walker_addon.core.slopes import Weights
from walker_addon.pipeline import Settings, bake

FLAT, UPHILL, DOWNHILL, LEFT_HIGH, RIGHT_HIGH = ROLES
SLOPE_WALKS = ROLES[1:]
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
NOTES = {
    UPHILL: "no uphill walk: its weight goes to the flat walk's side blend",
    DOWNHILL: "no downhill walk: its weight goes to the flat walk's side blend",
    LEFT_HIGH: "no cross left high walk: its weight goes to the flat walk",
    RIGHT_HIGH: "no cross right high walk: its weight goes to the flat walk",
}
STRIDES = (1.2, 0.8, 0.9, 1.0, 1.0)  # builders.five_walks' strides, ROLES order
GROUND_TOL = 0.005  # metres: planted feet on the ground, and no contact point further under it


# ------------------------------------------------------------------------------------- the rule
@pytest.mark.parametrize("left_out", [(r,) for r in SLOPE_WALKS] + [(UPHILL, LEFT_HIGH), SLOPE_WALKS])
def test_the_weight_of_a_walk_left_out_goes_to_the_walk_below_it(left_out):
    """eq. 2-3 computed here with the walks left out taken away: uphill and downhill to the side blend
    A_lr, a cross-slope walk to the flat walk. Every sign of θ and φ, steep slopes included."""
    rng = np.random.default_rng(3)
    theta, phi = rng.uniform(-1.0, 1.0, 400), rng.uniform(-1.0, 1.0, 400)
    theta[:4], phi[:4] = 0.0, [0.0, 0.2, -0.2, 0.0]  # the signs' edges
    values = rng.normal(size=(5, 400, 3))  # per walk, per frame, a vector
    rows, roles = np.arange(400), np.array(ROLES)
    side, along = np.where(phi >= 0, 3, 4), np.where(theta >= 0, 1, 2)  # the walks the signs pick
    side_out, along_out = np.isin(roles[side], left_out), np.isin(roles[along], left_out)
    w_lr, w_fb = np.minimum(np.abs(np.tan(phi)), 1)[:, None], np.minimum(np.abs(np.tan(theta)), 1)[:, None]
    flat = values[0]
    a_lr = np.where(side_out[:, None], flat, values[side, rows] * w_lr + flat * (1 - w_lr))
    expected = np.where(along_out[:, None], a_lr, values[along, rows] * w_fb + a_lr * (1 - w_fb))
    got = Weights.of(theta, phi, left_out)
    np.testing.assert_array_equal(got.lr, np.where(side_out, 0.0, w_lr[:, 0]))
    np.testing.assert_array_equal(got.fb, np.where(along_out, 0.0, w_fb[:, 0]))
    np.testing.assert_allclose(got.blend(list(values)), expected, rtol=0, atol=1e-12)
    for role in left_out:  # the walks left out play no part: any values in their place blend the same
        values[ROLES.index(role)] = 1e6
    np.testing.assert_allclose(got.blend(list(values)), expected, rtol=0, atol=1e-12)


# Slopes where the walk left out is the one the sign of θ or φ picks.
PICKED = {UPHILL: (20.0, -15.0), DOWNHILL: (-25.0, 10.0), LEFT_HIGH: (20.0, 15.0), RIGHT_HIGH: (-25.0, -10.0)}


@pytest.mark.parametrize("left_out", SLOPE_WALKS)
def test_a_bake_with_a_walk_left_out_equals_blenders_nla_without_it(clean_bpy, left_out):
    """On a plane whose slope picks the walk left out, the bake plays what Blender's NLA plays for the
    Replace stack flat / side walk at w_lr / along walk at w_fb with that walk's strip taken away; the
    report's weights say so, and the walker covers, each cycle, the stride of the walk below."""
    theta_deg, phi_deg = PICKED[left_out]
    ob = B.rig()
    add_bones(ob)
    walks = B.five_walks(ob)
    key_extra(walks)
    given = {r: a for r, a in walks.items() if r != left_out}
    result = bake(ob, slope_plane(theta_deg, phi_deg), B.line(length=4.0), given, Settings(contacts=B.CONTACTS))
    summary = result.report["summary"]
    assert summary["left_out"] == [left_out] and result.notes == [NOTES[left_out]] == summary["notes"]
    assert summary["walks"] == {r: a.name for r, a in given.items()} and set(summary["strides_m"]) == set(given)
    assert not any(left_out.replace("_", " ") in w for w in result.warnings)  # a note, not a warning

    theta, phi = math.radians(theta_deg), math.radians(phi_deg)
    side = LEFT_HIGH if phi_deg >= 0 else RIGHT_HIGH
    along = UPHILL if theta_deg >= 0 else DOWNHILL
    w_lr = 0.0 if side == left_out else min(abs(math.tan(phi)), 1)
    w_fb = 0.0 if along == left_out else min(abs(math.tan(theta)), 1)
    rows = result.report["frames"]
    assert all(r["w_lr"] == pytest.approx(w_lr, abs=1e-5) and r["w_fb"] == pytest.approx(w_fb, abs=1e-5) for r in rows)

    twin = B.nla_twin(ob)
    cycle = walks[FLAT].frame_range[1] - walks[FLAT].frame_range[0]
    for role, influence in ((FLAT, 1.0), (side, w_lr), (along, w_fb)):
        if role != left_out:
            strip = B.replace_strip(twin, walks[role], role, 1, cycle, len(rows), role == FLAT)
            strip.influence = influence
            strip.keyframe_insert("influence", frame=1)
    compare_with_nla(ob, twin, result, NLA_SKIP)

    stride = dict(zip(ROLES, STRIDES))  # as the builders key them
    assert summary["strides_m"] == pytest.approx({r: stride[r] for r in given}, abs=1e-4)
    a_lr = stride[side] * w_lr + stride[FLAT] * (1 - w_lr) if side != left_out else stride[FLAT]
    expected = stride[along] * w_fb + a_lr * (1 - w_fb) if along != left_out else a_lr
    cycles = (len(rows) - 1) / cycle
    assert summary["distance_m"] / cycles == pytest.approx(expected, abs=5e-5 / cycles)  # distance_m to 0.1 mm


# ------------------------------------------------------------------------------- the harsh terrain
HARSH_PATHS = {
    "tight": [(6.0, -4.0, 0), (6.0, 0.0, 0), (3.5, 2.5, 0), (0.0, 1.0, 0), (-6.0, 1.0, 0)],
    "straight": [(8.0, 0.0, 0), (-8.0, 0.0, 0)],
}


@pytest.mark.parametrize("curve", list(HARSH_PATHS))
@pytest.mark.parametrize("left_out", [(r,) for r in SLOPE_WALKS] + [SLOPE_WALKS], ids=[*SLOPE_WALKS, "flat_alone"])
def test_harsh_terrain_with_walks_left_out(clean_bpy, left_out, curve):
    """tests/test_feet.py's harsh terrain (noise, a 40° ridge, a 15 cm step) with each slope walk left
    out in turn, and the flat walk alone, in full mode: played on every frame, each planted foot's
    lowest point within 5 mm of the terrain as Blender evaluates it, and no contact point more than
    5 mm under it."""
    terrain = harsh_terrain()
    built = demo.build_demo(bpy.context.scene)
    bpy.data.objects.remove(built["terrain"])
    path = B.curve("HarshPath", HARSH_PATHS[curve], "BEZIER")
    walks = {r: a for r, a in built["walks"].items() if r not in left_out}
    result = bake(built["armature"], terrain, path, walks, Settings())
    summary = result.report["summary"]
    assert summary["left_out"] == list(left_out) and result.notes == [NOTES[r] for r in left_out]
    assert summary["mode"] == "full"
    frames = np.array([r["frame"] for r in result.report["frames"]])
    planted = np.array([r["planted"] for r in result.report["frames"]])
    assert planted.any(axis=0).all() and (~planted).any(axis=0).all()  # both feet step
    gap = gaps(built["armature"], terrain, DEMO_CONTACTS, frames)
    lowest = gap.reshape(len(frames), 2, 2).min(axis=2)
    assert np.abs(lowest[planted]).max() <= GROUND_TOL
    assert gap.min() >= -GROUND_TOL
    for (data_path, _), values in keys(result.action).items():
        assert np.isfinite(values).all(), data_path


# ------------------------------------------------------------------------------- command line, panel
def run(*args):
    return subprocess.run([sys.executable, CLI, *args], capture_output=True, text=True, cwd=ROOT, timeout=300)


@pytest.fixture
def flat_only_file(clean_bpy, tmp_path):
    """The demo scene saved with its flat walk alone."""
    built = demo.build_demo(bpy.context.scene)
    for role in SLOPE_WALKS:
        bpy.data.actions.remove(built["walks"][role])
    path = str(tmp_path / "flat_only.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


@pytest.mark.parametrize("named", [False, True], ids=["by_name", "flat_given"])
def test_the_command_line_bakes_the_demo_with_its_flat_walk_alone(flat_only_file, tmp_path, named):
    out, report = str(tmp_path / "out.blend"), str(tmp_path / "r.json")
    p = run("--blend", flat_only_file, "--out", out, "--report", report, *(["--flat", "walk_flat"] if named else []))
    assert p.returncode == 0, p.stderr
    assert [line for line in p.stdout.splitlines() if line.startswith("walker: note: ")] == [
        f"walker: note: {NOTES[r]}" for r in SLOPE_WALKS
    ]
    assert "no uphill walk" not in p.stderr  # a note on stdout, not a warning
    summary = json.load(open(report))["summary"]
    assert summary["walks"] == {"flat": "walk_flat"} and summary["left_out"] == list(SLOPE_WALKS)
    assert summary["worst_ground_error_mm"] < 1.0 and os.path.exists(out)


def test_the_command_line_refuses_a_slope_walk_several_names_match(flat_only_file, tmp_path):
    """Left out only where no Action's name matches: two that do, and neither alone, are an error."""
    bpy.ops.wm.open_mainfile(filepath=flat_only_file)
    for name in ("walk_up_a", "walk_up_b"):
        bpy.data.actions["walk_flat"].copy().name = name
        bpy.data.actions[name].use_fake_user = True
    bpy.ops.wm.save_mainfile()
    out = str(tmp_path / "out.blend")
    p = run("--blend", flat_only_file, "--out", out)
    assert p.returncode == 2, p.stdout + p.stderr
    assert p.stderr.strip().splitlines() == [
        "walker: error: give --uphill: 2 Actions' names (walk_up_a, walk_up_b) match the uphill walk"
    ]
    assert not os.path.exists(out)


def test_a_job_file_bakes_with_its_flat_walk_alone(flat_only_file, tmp_path):
    """A job naming the flat walk and no other bakes, the report saying what was left out."""
    jobs = tmp_path / "jobs.toml"
    jobs.write_text(f'[[job]]\nblend = "{flat_only_file}"\nout = "b.blend"\nreport = "b.json"\nflat = "walk_flat"\n')
    p = run("batch", str(jobs), "--workers", "1")
    assert p.returncode == 0, p.stdout + p.stderr
    summary = json.load(open(tmp_path / "b.json"))["summary"]
    assert summary["left_out"] == list(SLOPE_WALKS) and summary["notes"] == [NOTES[r] for r in SLOPE_WALKS]
    assert os.path.exists(tmp_path / "b.blend")


@pytest.fixture
def addon():
    walker_addon.register()
    yield
    walker_addon.unregister()


def test_the_panel_bakes_with_walks_left_out(clean_bpy, addon, capfd):
    """Bake Walk with the demo's uphill and right-high walks left out: it bakes, reports where their
    weight went, and the bake plays on the ground on every frame."""
    assert bpy.ops.walker.add_demo() == {"FINISHED"}
    ob = bpy.context.active_object
    st = ob.walker
    st.uphill = st.cross_right_high = None
    assert bpy.ops.walker.bake.poll()
    assert bpy.ops.walker.bake() == {"FINISHED"}
    out = capfd.readouterr().out
    assert f"Info: {NOTES[UPHILL]}" in out and f"Info: {NOTES[RIGHT_HIGH]}" in out
    assert "Warning:" not in out
    assert ob.animation_data.action == st.baked_action and st.baked_action.name == f"{ob.name}_walk"
    first, last = json.loads(st.last_summary)["frame_range"]
    frames = np.arange(first, last + 1)
    gap = gaps(ob, st.terrain, DEMO_CONTACTS, frames)
    assert gap.min() >= -GROUND_TOL and np.abs(gap.min(axis=1)).max() <= GROUND_TOL
