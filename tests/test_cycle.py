"""`bake_cli.py cycle`: a walk cycle cut from a synthetic take (tests/takes.py: walking in, a turn, a
steady straight stretch, a stop, noise on every channel), measured as Blender plays it, and baked."""

import hashlib
import json
import math
import os
import re
import subprocess
import sys

import bpy
import builders as B
import numpy as np
import pytest
import takes as T
from evaluate import gaps

from walker_addon.blender import actions, demo
from walker_addon.core import takes as cuts
from walker_addon.core.errors import WalkerError
from walker_addon.core.names import resolve_contacts
from walker_addon.core.pose import ROLES
from walker_addon.pipeline import Settings, bake
from walker_addon.pipeline.cycle import make_cycle

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
LINE = re.compile(
    r"^walker: cycle '(.+)': frames (\d+)-(\d+) \((\d+) frames\), ([\d.]+) m/s, "
    r"seam's largest jump ([\d.]+) mm -> (.+)$"
)
CIRCLE = ((300, 1.4, 720.0),)  # walking round and round: never straight
SHORT = ((40, 1.4, 0.0),)  # a cycle and a half


def scene_with_takes():
    """The demo rig with its five walks and the takes: the long one, a circle, a short one; and another
    rig with a take of its own."""
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = T.FPS, 1.0
    ob = demo.build_rig(scene)
    demo.build_walks(ob)
    T.take(ob)
    T.take(ob, "circle", CIRCLE)
    T.take(ob, "short", SHORT)
    other = B.rig("Other")
    other.data.bones["hips"].name = "pelvis"
    action, slot = actions.new_action("other_walk", other)
    action.use_fake_user = True
    bag = actions.channelbag(action, slot, create=True)
    actions.write_fcurve(bag, 'pose.bones["pelvis"].location', 1, np.arange(1.0, 200.0), np.linspace(0, 8, 199))
    return ob


@pytest.fixture(scope="module")
def takes_blend(tmp_path_factory):
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene_with_takes()
    path = str(tmp_path_factory.mktemp("takes") / "takes.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def run_cycle(*args):
    return subprocess.run([sys.executable, CLI, "cycle", *args], capture_output=True, text=True, timeout=300, cwd=ROOT)


def played(ob, action, frames):
    """(F, points, 3) world heads and tails of every bone, and (F, 3) the hips' head, as Blender plays
    `action` on `frames`."""
    actions.assign(ob, action, actions.object_slot(action, ob) or action.slots[0])
    out = []
    for f in frames:
        bpy.context.scene.frame_set(int(f))
        out.append([ob.matrix_world @ getattr(pb, end) for pb in ob.pose.bones for end in ("head", "tail")])
    out = np.array(out)
    hips = [pb.name for pb in ob.pose.bones].index("hips")
    return out, out[:, 2 * hips]


def seam(points, hips):
    """The largest distance a bone point moves from the first frame to the last, the hips' horizontal
    travel taken out."""
    travel = (hips[-1] - hips[0]) * [1.0, 1.0, 0.0]
    return float(np.linalg.norm(points[-1] - points[0] - travel, axis=-1).max())


def test_cycle_on_the_command_line_cuts_the_steady_stretch_and_bakes(takes_blend, tmp_path, clean_bpy):
    out, report = str(tmp_path / "cycle.blend"), str(tmp_path / "cycle.json")
    args = ["--blend", takes_blend, "--armature", "Walker", "--action", "take", "--name", "walk_taken"]
    run = run_cycle(*args, "--out", out, "--report", report)
    assert run.returncode == 0, run.stderr
    said = LINE.match(run.stdout.strip().splitlines()[-1])
    assert said, run.stdout
    name, first, last, length = said.group(1), int(said.group(2)), int(said.group(3)), int(said.group(4))
    figures = json.load(open(report))
    assert (name, [first, last], length) == ("walk_taken", figures["frames"], figures["length"])
    # Within the steady, straight stretch, and one cycle of it long (the take walks 1 s a cycle there).
    assert T.STEADY[0] <= first < last <= T.STEADY[1]
    assert last - first == T.FPS and length == last - first + 1

    bpy.ops.wm.open_mainfile(filepath=out)
    ob, cycle, take = bpy.data.objects["Walker"], bpy.data.actions["walk_taken"], bpy.data.actions["take"]
    assert tuple(cycle.frame_range) == (1, length) and cycle.use_cyclic and cycle.use_fake_user
    points, hips = played(ob, cycle, range(1, length + 1))
    cut, cut_hips = played(ob, take, range(first, last + 1))
    # The seam: the last frame is the first, and the cut's own jump is the one reported, within 1 cm.
    assert seam(points, hips) < 1e-4
    assert seam(cut, cut_hips) <= 0.01
    assert abs(seam(cut, cut_hips) * 1000 - figures["seam_jump_mm"]) < 0.05
    # The blend moves no point more than 1 cm further from one frame to the next than the take does.
    steps = np.linalg.norm(np.diff(points, axis=0), axis=-1)
    assert np.abs(steps - np.linalg.norm(np.diff(cut, axis=0), axis=-1)).max() <= 0.01
    # Root travel kept along the rig's forward axis (-Y), at the take's speed.
    travel = hips[-1] - hips[0]
    assert math.degrees(math.atan2(abs(travel[0]), -travel[1])) < 0.5
    speed = float(np.linalg.norm(travel[:2])) * T.FPS / (length - 1)
    assert abs(speed - figures["speed_m_s"]) < 1e-3 and abs(speed - 1.4) < 0.02

    # Baked as the flat walk with the other four, it is cyclic by Walker's own check and plays on the ground.
    walks = {role: bpy.data.actions[f"walk_{role}"] for role in ROLES}
    walks["flat"] = cycle
    ground = B.plane()
    path = B.curve("Path", [(0, 0, 0), (4, 1, 0), (8, 0, 0), (12, -2, 0)], kind="BEZIER")
    result = bake(ob, ground, path, walks, Settings(action_name="Walker_walk"))
    assert result.warnings == []
    fs, fe = result.report["summary"]["frame_range"]
    contacts = {role: f"{b}:{end}" for role, (b, end) in resolve_contacts(ob.data.bones.keys())[1].items()}
    heights = gaps(ob, ground, contacts, range(fs, fe + 1))
    assert np.abs(heights.min(axis=1)).max() < 0.001  # every frame stands on the ground, within 1 mm


def test_given_frames_are_honoured(takes_blend, tmp_path, clean_bpy):
    out = str(tmp_path / "given.blend")
    args = ["--blend", takes_blend, "--action", "take", "--armature", "Walker", "--out", out]
    run = run_cycle(*args, "--frame-start", "190", "--frame-end", "215")
    assert run.returncode == 0, run.stderr
    said = LINE.match(run.stdout.strip().splitlines()[-1])
    assert said and said.group(1, 2, 3, 4) == ("take_cycle", "190", "215", "26"), run.stdout
    bpy.ops.wm.open_mainfile(filepath=out)
    ob, cycle = bpy.data.objects["Walker"], bpy.data.actions["take_cycle"]
    assert tuple(cycle.frame_range) == (1, 26)
    points, hips = played(ob, cycle, range(1, 27))
    cut, _ = played(ob, bpy.data.actions["take"], range(190, 216))
    assert seam(points, hips) < 1e-4
    assert off_rigid(points[6:20], cut[6:20]) < 1e-4  # away from the seam blend, the take turned and moved


REFUSED = [
    (
        "no steady stretch",
        ["--action", "circle"],
        "take 'circle' (frames 1-300) has no steady, straight stretch of walking: no cycle between left-foot "
        "strikes walks faster than 0.3 m/s with the cycles either side at its speed and heading; give the "
        "cycle's frames with --frame-start and --frame-end",
    ),
    (
        "too short",
        ["--action", "short"],
        "take 'short' (frames 1-40) is too short to find a walk cycle in: its left foot lands 1 time(s), and "
        "Walker needs 4 (a steady cycle and one either side); give a longer take, or the cycle's frames with "
        "--frame-start and --frame-end",
    ),
    (
        "not on that rig",
        ["--action", "other_walk"],
        "Action 'other_walk' keys no bone of armature 'Walker'; pick a take recorded on this rig",
    ),
    (
        "frames outside the take",
        ["--action", "take", "--frame-start", "400", "--frame-end", "500"],
        "--frame-end 500 is outside take 'take', keyed over frames 1-450; give frames within it",
    ),
]


@pytest.mark.parametrize("case, args, message", REFUSED, ids=[c[0] for c in REFUSED])
def test_bad_takes_are_refused_and_nothing_is_written(takes_blend, tmp_path, case, args, message):
    out = str(tmp_path / "out.blend")
    before = hashlib.sha256(open(takes_blend, "rb").read()).hexdigest()
    run = run_cycle("--blend", takes_blend, "--armature", "Walker", "--out", out, *args)
    assert (run.returncode, run.stderr) == (2, f"walker: error: {message}\n")
    assert not os.listdir(tmp_path)
    assert hashlib.sha256(open(takes_blend, "rb").read()).hexdigest() == before


def test_an_output_that_is_the_input_is_refused(takes_blend):
    before = hashlib.sha256(open(takes_blend, "rb").read()).hexdigest()
    run = run_cycle("--blend", takes_blend, "--armature", "Walker", "--action", "take", "--out", takes_blend)
    real = os.path.realpath(takes_blend)
    message = f"--out and --blend are the same file '{real}'; the input is never written: give --out a file of its own"
    assert (run.returncode, run.stderr) == (2, f"walker: error: {message}\n")
    assert hashlib.sha256(open(takes_blend, "rb").read()).hexdigest() == before


@pytest.mark.parametrize("case, args, message", REFUSED, ids=[c[0] for c in REFUSED])
def test_bad_takes_write_no_action(clean_bpy, case, args, message):
    ob = scene_with_takes()
    before = sorted(a.name for a in bpy.data.actions)
    take = bpy.data.actions[args[1]]
    frames = (int(args[3]), int(args[5])) if len(args) > 2 else None
    with pytest.raises(WalkerError) as exc:
        make_cycle(ob, take, "walk_taken", frames)
    assert str(exc.value) == message
    assert sorted(a.name for a in bpy.data.actions) == before


MORE = [
    (
        "name taken",
        dict(name="walk_flat"),
        "an Action named 'walk_flat' already exists; pass --replace or choose another --name",
    ),
    (
        "the take's own name",
        dict(name="take"),
        "--name 'take' is the take's own name; give the walk cycle a name of its own",
    ),
    (
        "frames too close",
        dict(frames=(5, 6)),
        "--frame-start 5 and --frame-end 6 leave no walk cycle; give a cycle's frames, from one left-foot strike "
        "to the next",
    ),
    (
        "no travel",
        dict(take="in_place"),
        "take 'in_place' keys the location of no bone over both feet of armature 'Walker', so it carries no "
        "travel to find a walk in; key its root's location (an in-place cycle is a walk already)",
    ),
]


@pytest.mark.parametrize("case, given, message", MORE, ids=[c[0] for c in MORE])
def test_more_refusals_write_no_action(clean_bpy, case, given, message):
    ob = scene_with_takes()
    action, slot = actions.new_action("in_place", ob)  # a spine that sways, nothing that travels
    bag = actions.channelbag(action, slot, create=True)
    actions.write_fcurve(bag, 'pose.bones["spine"].rotation_euler', 2, np.arange(1.0, 300.0), np.zeros(299))
    before = sorted(a.name for a in bpy.data.actions)
    take = bpy.data.actions[given.get("take", "take")]
    with pytest.raises(WalkerError) as exc:
        make_cycle(ob, take, given.get("name", "walk_taken"), given.get("frames"))
    assert str(exc.value) == message
    assert sorted(a.name for a in bpy.data.actions) == before


def test_one_frame_option_without_the_other_is_refused(takes_blend, tmp_path):
    run = run_cycle(
        "--blend", takes_blend, "--action", "take", "--out", str(tmp_path / "o.blend"), "--frame-start", "5"
    )
    message = "give --frame-start and --frame-end together, or neither to find the cycle"
    assert (run.returncode, run.stderr) == (2, f"walker: error: {message}\n")
    assert not os.listdir(tmp_path)


def test_a_cycle_blender_plays_open_at_the_seam_is_not_written(clean_bpy, monkeypatch):
    """The check of the written cycle as Blender evaluates it: with the seam blend left out, the cut's
    own jump is refused, no Action is left, and the one it was to replace keeps its name and keys."""
    ob = scene_with_takes()
    before, flat = B.written(), bpy.data.actions["walk_flat"]
    monkeypatch.setattr(cuts, "seam_blend", lambda values, drift, quat_cols: values)
    with pytest.raises(WalkerError, match=r"^Blender plays the new Action 'walk_flat' with its last frame 26 off"):
        make_cycle(ob, bpy.data.actions["take"], "walk_flat", replace=True)
    assert B.written() == before and bpy.data.actions["walk_flat"] == flat
    monkeypatch.undo()
    cycle = make_cycle(ob, bpy.data.actions["take"], "walk_flat", replace=True)
    assert cycle.action.name == "walk_flat" and cycle.action != flat and len(bpy.data.actions) == len(before)


def test_a_take_keyed_in_euler_cuts_a_cycle_that_plays_as_the_take(clean_bpy):
    """The root's turn solved back into Euler angles (as Blender's BVH importer keys them) or a
    quaternion: either way, away from the seam blend, the cycle plays the take's frames turned and moved."""
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = T.FPS, 1.0
    for mode in ("QUATERNION", "ZXY"):
        ob = demo.build_rig(scene)
        take = T.take(ob, f"take_{mode}", mode=mode)
        cycle = make_cycle(ob, take, f"cycle_{mode}")
        points, _ = played(ob, cycle.action, range(1, cycle.length + 1))
        cut, _ = played(ob, take, range(cycle.frames[0], cycle.frames[1] + 1))
        assert off_rigid(points[6:20], cut[6:20]) < 1e-4, mode


def off_rigid(points, other):
    """The largest distance between `points` and `other` (frames, points, 3) once `other` is turned about
    the vertical and moved horizontally onto them as well as one such motion can (2D Kabsch)."""
    a, b = points.reshape(-1, 3), other.reshape(-1, 3)
    a0, b0 = a[:, :2] - a[:, :2].mean(axis=0), b[:, :2] - b[:, :2].mean(axis=0)
    angle = math.atan2(np.sum(b0[:, 0] * a0[:, 1] - b0[:, 1] * a0[:, 0]), np.sum(b0 * a0))
    c, s = math.cos(angle), math.sin(angle)
    turned = b0 @ np.array([[c, s], [-s, c]])
    return float(np.linalg.norm(np.column_stack([turned - a0, b[:, 2] - a[:, 2]]), axis=1).max())
