"""scripts/bake_cli.py end to end, in fresh processes: saved files, the demo, and bad input."""

import ctypes
import hashlib
import json
import os
import subprocess
import sys

import bpy
import builders as B
import evaluate
import numpy as np
import pytest

from walker_addon.blender import actions
from walker_addon.core.pose import ROLES
from walker_cli import quiet

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
CONTACTS = ",".join(f"{k}={v}" for k, v in B.CONTACTS.items())


def run(*args, code=None):
    """Run the CLI under this Python (which has bpy) and return the completed process."""
    cmd = [sys.executable, CLI, *args] if code is None else [sys.executable, "-c", code]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300)


def md5(path):
    with open(path, "rb") as f:
        return hashlib.md5(f.read()).hexdigest()


@pytest.fixture
def scene_file(clean_bpy, tmp_path):
    """A saved .blend with one rig, its five walks, a bumpy terrain, an S path and some bad inputs."""
    ob = B.rig("Hero")
    B.five_walks(ob)
    B.bumpy("Ground")
    B.curve("Route", [(-8, -4, 0), (-2, 3, 0), (3, -3, 0), (8, 4, 0)], "BEZIER")
    B.curve("Dot", [(1, 1, 0), (1, 1, 3)])  # zero length in XY
    B.curve("OffEdge", [(0, 0, 0), (60, 0, 0)])  # runs off the 60 m terrain
    foreign, slot = actions.new_action("walk_for_another_rig", ob)
    actions.write_fcurve(
        actions.channelbag(foreign, slot, create=True), 'pose.bones["tail"].location', 0, [1, 2], [0.0, 1.0]
    )
    foreign.use_fake_user = True
    path = str(tmp_path / "shot.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def base_args(blend, out):
    return [
        "--blend",
        blend,
        "--out",
        out,
        "--armature",
        "Hero",
        "--terrain",
        "Ground",
        "--path",
        "Route",
        "--contacts",
        CONTACTS,
    ]


def test_bake_saved_file(scene_file, tmp_path):
    out, report = str(tmp_path / "baked.blend"), str(tmp_path / "report.json")
    before = md5(scene_file)
    p = run(*base_args(scene_file, out), "--report", report)
    assert p.returncode == 0, p.stderr
    assert md5(scene_file) == before, "the input .blend was modified"
    data = json.load(open(report))
    assert {"frame", "theta", "phi", "w_fb", "w_lr", "ground", "body_offset"} <= set(data["frames"][0])
    assert data["summary"]["frames"] == len(data["frames"]) > 100
    assert data["summary"]["worst_ground_error_mm"] < 1.0
    # The walks were picked by name, and said so.
    assert "flat walk: 'walk_flat' (by name)" in p.stdout
    bpy.ops.wm.open_mainfile(filepath=out)
    hero = bpy.data.objects["Hero"]
    assert hero.animation_data.action.name == "Hero_walk"
    assert hero.animation_data.action_slot is not None
    assert {a.name for a in bpy.data.actions} >= {f"walk_{r}" for r in ("flat", "uphill", "downhill")}


def test_names_left_out_are_picked_and_reported(clean_bpy, tmp_path):
    ob = B.rig("Solo")
    B.five_walks(ob)
    B.bumpy("Only")
    B.curve("Way", [(-5, 0, 0), (5, 1, 0)], "BEZIER")
    blend = str(tmp_path / "solo.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    p = run("--blend", blend, "--out", str(tmp_path / "o.blend"), "--contacts", CONTACTS)
    assert p.returncode == 0, p.stderr
    for said in (
        "armature: 'Solo' (the only armature",
        "terrain: 'Only' (the only mesh",
        "path: 'Way' (the only curve",
    ):
        assert said in p.stdout


def test_demo(tmp_path):
    out, report = str(tmp_path / "demo.blend"), str(tmp_path / "demo.json")
    p = run("--demo", "--out", out, "--report", report)
    assert p.returncode == 0, p.stderr
    s = json.load(open(report))["summary"]
    assert s["frames"] >= 250  # at least 10 s at 25 fps
    assert s["theta_range_deg"][0] < -20 and s["theta_range_deg"][1] > 20
    assert s["phi_range_deg"][0] < -20 and s["phi_range_deg"][1] > 20
    assert s["worst_ground_error_mm"] < 1.0
    bpy.ops.wm.open_mainfile(filepath=out)
    scene, ob = bpy.context.scene, bpy.data.objects["Walker"]
    assert ob.animation_data.action.name == "Walker_walk"
    assert (scene.frame_start, scene.frame_end) == tuple(s["frame_range"])
    scene.frame_set(scene.frame_start)
    a = ob.matrix_world.translation.copy()
    scene.frame_set(scene.frame_start + 100)
    assert (ob.matrix_world.translation - a).length > 3.0  # it walks when played


def test_demo_on_a_generated_rigify_rig(tmp_path):
    """--rig rigify: the rig Rigify generates from the metarig plays the bake, keyed on its controls only,
    the metarig hidden beside it; played on every frame, its deform feet (DEF-foot's heel corner, the
    heel.02 head carried on it, and DEF-toe's tip) stand on the terrain within 1 mm and never below it."""
    out, report = str(tmp_path / "demo.blend"), str(tmp_path / "demo.json")
    p = run("--demo", "--rig", "rigify", "--out", out, "--report", report)
    assert p.returncode == 0, p.stderr
    s = json.load(open(report))["summary"]
    assert s["contacts"] == "Rigify generated" and s["action"] == "rig_walk" and s["frames"] >= 250
    assert "walker: heel and toe points: the Rigify generated bone names" in p.stdout
    for noise in ("Reloading external rigs", "Fetch rig", "Generate bones:", "Successfully generated"):
        assert noise not in p.stdout + p.stderr  # Rigify's progress
    bpy.ops.wm.open_mainfile(filepath=out)
    rig, metarig, terrain = (bpy.data.objects[n] for n in ("rig", "metarig", "Terrain"))
    action = rig.animation_data.action
    assert action.name == "rig_walk" and rig.animation_data.action_slot == actions.object_slot(action, rig)
    assert metarig.hide_get() and metarig.animation_data.action.name == "metarig_walk_flat"
    keyed = {path.split('"')[1] for path, _ in evaluate.keys(action) if path.startswith("pose.bones")}
    assert {"torso", "foot_ik.L", "foot_ik.R", "toe_ik.L"} <= keyed
    assert not [b for b in keyed if b.startswith(("ORG-", "MCH-", "DEF-"))]
    contacts = {"left_toe": "DEF-toe.L:tail", "right_toe": "DEF-toe.R:tail"}
    for role, side in (("left_heel", "L"), ("right_heel", "R")):
        bones = rig.data.bones
        at = bones[f"DEF-foot.{side}"].matrix_local.inverted() @ bones[f"ORG-heel.02.{side}"].head_local
        contacts[role] = f"DEF-foot.{side}:" + "/".join(repr(v) for v in at)
    frames = np.arange(s["frame_range"][0], s["frame_range"][1] + 1)
    heights = evaluate.gaps(rig, terrain, contacts, frames)
    lowest = heights.min(axis=1)
    assert np.abs(lowest).max() < 1e-3, f"frame {frames[np.abs(lowest).argmax()]}: {lowest[np.abs(lowest).argmax()]} m"
    assert heights.min() > -1e-3


def test_blender_noise_is_dropped_and_every_other_line_passed_on(clean_bpy, tmp_path, capfd):
    """quiet.filtered: Blender's "Saved copy as" and "Read blend" lines (a real save's and open's, printed
    from C), a later Blender's dropped editor regions and EGL errors are dropped; any other line written to
    file descriptor 1 or 2, from C or Python, comes out on its own."""
    libc = ctypes.CDLL(None)
    capfd.readouterr()
    with quiet.filtered():
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / ".x.blend.abc123.blend"), copy=True)
        bpy.ops.wm.open_mainfile(filepath=str(tmp_path / ".x.blend.abc123.blend"), load_ui=False)
        os.write(1, b'Warning: region type 11 missing in space type "Action" (id: 12) - removing region\n')
        os.write(1, b"Warning: something else in the file\n")
        os.write(2, b"EGL Error (0x3009): EGL_BAD_MATCH: Arguments are inconsistent.\n")
        os.write(1, b"00:00.714  gpu.vulkan       | WARNING Unable to initialize a Vulkan 1.1 instance.\n")
        os.write(1, b"00:00.715  gpu.vulkan       | ERROR Something else went wrong.\n")
        os.write(2, b"Error: a real one\n")
        libc.printf(b"from C, buffered\n")
        print("from Python")
    out, err = capfd.readouterr()
    assert os.path.getsize(tmp_path / ".x.blend.abc123.blend") > 1000
    assert "Saved" not in out + err and "EGL" not in out + err and "abc123" not in out + err
    assert "Unable to initialize" not in out + err and "Read blend" not in out + err and "region" not in out + err
    assert sorted(out.splitlines()) == [
        "00:00.715  gpu.vulkan       | ERROR Something else went wrong.",
        "Warning: something else in the file",
        "from C, buffered",
        "from Python",
    ]
    assert err.splitlines() == ["Error: a real one"]
    with pytest.raises(RuntimeError):  # a failing save: its error still gets out, and the descriptors come back
        with quiet.filtered():
            os.write(2, b"Error: cannot write\n")
            raise RuntimeError("save failed")
    os.write(1, b"after\n")
    out, err = capfd.readouterr()
    assert out == "after\n" and err == "Error: cannot write\n"


def test_open_file_in_place_of_blend(scene_file, tmp_path):
    """As under `blender -b IN.blend --python bake_cli.py -- ...`: the open file is the input. The input
    is left as it was, and the output holds the bake, assigned to Hero, keyed on every frame, which
    Blender plays along the route from its first point to its last with the feet on the ground."""
    out = str(tmp_path / "inside.blend")
    before = md5(scene_file)
    args = ["--out", out, "--armature", "Hero", "--terrain", "Ground", "--path", "Route", "--contacts", CONTACTS]
    code = (
        f"import bpy, sys, runpy; bpy.ops.wm.open_mainfile(filepath={scene_file!r}); "
        f"sys.argv = ['blender', '-b', {scene_file!r}, '--python', {CLI!r}, '--', *{args!r}]; "
        f"runpy.run_path({CLI!r}, run_name='__main__')"
    )
    p = run(code=code)
    assert p.returncode == 0, p.stderr
    assert md5(scene_file) == before, "the input .blend was modified"
    bpy.ops.wm.open_mainfile(filepath=out)
    hero, route, ground = bpy.data.objects["Hero"], bpy.data.objects["Route"], bpy.data.objects["Ground"]
    action = hero.animation_data.action
    assert action.name == "Hero_walk" and hero.animation_data.action_slot == actions.object_slot(action, hero)
    assert sorted(a.name for a in bpy.data.actions) == sorted(
        ["Hero_walk", "walk_for_another_rig", *(f"walk_{r}" for r in ROLES)]
    )
    first, last = (int(f) for f in action.frame_range)
    assert last - first > 100
    keyed = evaluate.keys(action)
    assert ("location", 0) in keyed and ('pose.bones["foot.L"].location', 1) in keyed
    assert all(len(co) == 2 * (last - first + 1) for co in keyed.values())  # a key a frame, every channel
    scene = bpy.context.scene
    ends = []
    for f in (first, last):
        scene.frame_set(f)
        ends.append(np.array(hero.matrix_world.translation)[:2])
    points = route.data.splines[0].bezier_points
    start, end = (np.array(route.matrix_world @ points[i].co)[:2] for i in (0, -1))
    assert np.linalg.norm(ends[0] - start) < 1e-4 and np.linalg.norm(ends[1] - end) < 0.06  # within a step
    frames = np.arange(first, last + 1)
    lowest = evaluate.gaps(hero, ground, B.CONTACTS, frames).min(axis=1)
    assert np.abs(lowest).max() < 1e-3, f"frame {frames[np.abs(lowest).argmax()]}"


BAD = {
    "missing object": (["--armature", "Nobody"], "'Nobody': no object of that name"),
    "wrong type": (["--terrain", "Route"], "terrain 'Route' is a curve, not a mesh"),
    "missing action": (["--flat", "no_such_walk"], "--flat 'no_such_walk': no Action of that name"),
    "action for another rig": (["--uphill", "walk_for_another_rig"], "has no keyed channels for the bones"),
    "zero-length path": (["--path", "Dot"], "path 'Dot' has zero length"),
    "terrain the rays miss": (["--path", "OffEdge"], "no ground under path 'OffEdge' at frames"),
    "reversed range": (["--frame-start", "10", "--frame-end", "5"], "empty or reversed"),
    "start before Blender's first frame": (["--frame-start", "-1048575"], "before Blender's first frame -1048574"),
    "bad contacts": (["--contacts", "left_heel=nope:head"], "contacts lacks"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_exits_2_with_one_line(scene_file, tmp_path, case):
    extra, message = BAD[case]
    out = str(tmp_path / "never.blend")
    args = base_args(scene_file, out)
    for flag, value in zip(extra[::2], extra[1::2]):
        if flag in args:
            args[args.index(flag) + 1] = value
        else:
            args += [flag, value]
    p = run(*args)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("walker: error: "), p.stderr
    assert message in lines[0]
    assert "Traceback" not in p.stdout + p.stderr
    assert not os.path.exists(out)
    assert os.listdir(tmp_path) == ["shot.blend"], "a partial output was left behind"


def test_a_nan_key_in_a_walk_exits_2_with_one_line(scene_file, tmp_path):
    """A NaN key in a walk, written in bulk as an importer writes keys: exit 2 and one line naming the
    Action, the channel and the frame; no numpy warning, no output file."""
    walk = bpy.data.actions["walk_uphill"]
    fc = actions.channelbag(walk, walk.slots[0]).fcurves.find('pose.bones["foot.L"].location', index=2)
    co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
    fc.keyframe_points.foreach_get("co", co)
    co[7] = np.nan  # the key at frame 4
    fc.keyframe_points.foreach_set("co", co)
    blend, out = str(tmp_path / "nan.blend"), str(tmp_path / "never.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    p = run(*base_args(blend, out))
    assert p.returncode == 2, p.stderr
    assert p.stderr.splitlines() == [
        "walker: error: Action 'walk_uphill' (uphill walk) has a key of nan at frame 4 in "
        'pose.bones["foot.L"].location[2]; Walker takes keys and handles within ±1e+08: fix or delete that key'
    ]
    assert not os.path.exists(out)


SYSTEM_PYTHON = "/usr/bin/python3"
WRONG_PYTHON = (
    "has no bpy: run bake_cli.py with .venv/bpy-5.0.1/bin/python (./scripts/demo.sh or scripts/setup_env.sh "
    "5.0.1 sets it up), or under Blender: blender -b IN.blend --python scripts/bake_cli.py -- ..."
)


def system_python_without_bpy():
    if not os.path.exists(SYSTEM_PYTHON):
        pytest.skip(f"no {SYSTEM_PYTHON}")
    if subprocess.run([SYSTEM_PYTHON, "-c", "import bpy"], capture_output=True).returncode == 0:
        pytest.skip(f"{SYSTEM_PYTHON} has bpy")
    return SYSTEM_PYTHON


@pytest.mark.parametrize("command", ["bake", "batch"])
@pytest.mark.parametrize("python", ["system", "venv without bpy"])
def test_a_python_without_bpy_is_told_which_python_to_use(tmp_path, python, command):
    """/usr/bin/python3 (no bpy, no numpy), and this venv's Python with bpy hidden (from the bake's bpy
    import, and the batch's check before any job): one line naming the Python the README sets up."""
    jobs = tmp_path / "jobs.toml"
    jobs.write_text('[[job]]\nblend = "a.blend"\nout = "baked/a.blend"\n')
    argv = ["--demo", "--out", str(tmp_path / "demo.blend")] if command == "bake" else ["batch", str(jobs)]
    if python == "system":
        exe = system_python_without_bpy()
        cmd = [exe, CLI, *argv]
    else:
        exe = sys.executable
        hide = f"import runpy, sys; sys.modules['bpy'] = None; sys.argv = [{CLI!r}, *{argv!r}]; "
        cmd = [exe, "-c", hide + f"runpy.run_path({CLI!r}, run_name='__main__')"]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert p.returncode == 2, p.stdout + p.stderr
    assert p.stderr == f"walker: error: this Python ({exe}) {WRONG_PYTHON}\n", p.stderr
    assert p.stdout == "" and sorted(os.listdir(tmp_path)) == ["jobs.toml"]


def test_unwritable_output_is_refused_before_baking(scene_file, tmp_path):
    p = run(*base_args(scene_file, str(tmp_path / "missing_dir" / "x.blend")))
    assert p.returncode == 2 and "cannot write" in p.stderr


def test_existing_action_needs_replace(scene_file, tmp_path):
    out = str(tmp_path / "twice.blend")
    assert run(*base_args(scene_file, out)).returncode == 0
    # Baking the baked file again replaces the rig's own bake, as the panel's re-bake does...
    p = run(*base_args(out, str(tmp_path / "third.blend")))
    assert p.returncode == 0, p.stderr
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "third.blend"))
    assert [a.name for a in bpy.data.actions if a.name.startswith("Hero_walk")] == ["Hero_walk"]
    # ...but any other Action of that name needs --replace.
    p = run(*base_args(out, str(tmp_path / "fourth.blend")), "--action-name", "walk_for_another_rig")
    assert p.returncode == 2 and "already exists; pass --replace" in p.stderr
    p = run(*base_args(out, str(tmp_path / "fourth.blend")), "--action-name", "walk_for_another_rig", "--replace")
    assert p.returncode == 0, p.stderr


@pytest.fixture
def crowd_file(clean_bpy, tmp_path):
    """Two rigs, A and B, sharing the five walks, a sixth flat walk, a plane and a path for each."""
    a = B.rig("A")
    B.rig("B")
    B.five_walks(a)
    B.walk(a, "walk_flat_b", stride=1.1)
    B.plane("Ground", size=60.0)
    B.line("P1", (-4, -2, 0), 0.0, 4.0)
    B.line("P2", (-4, 2, 0), 0.0, 4.0)
    path = str(tmp_path / "crowd.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def crowd_args(blend, out, walkers, *extra):
    return ["--blend", blend, "--out", out, "--flat", "walk_flat", "--terrain", "Ground", "--contacts", CONTACTS] + [
        "--walkers",
        json.dumps(walkers),
        *extra,
    ]


A1, B2 = {"armature": "A", "path": "P1"}, {"armature": "B", "path": "P2"}
CROWD_CLASHES = {
    "an armature twice": (
        [A1, B2, {"armature": "A", "path": "P2"}],
        [],
        "--walkers items 1 and 3 both walk armature 'A'; each armature walks once per crowd",
    ),
    "one action_name twice, with --replace": (
        [{**A1, "action_name": "crowd_walk"}, {**B2, "action_name": "crowd_walk"}],
        ["--replace"],
        "--walkers items 1 and 2 both write Action 'crowd_walk' (item 1: action_name; item 2: action_name), "
        "so one bake would replace the other; give each walker its own action_name",
    ),
    "one action_name twice, without --replace": (
        [{**A1, "action_name": "crowd_walk"}, {**B2, "action_name": "crowd_walk"}],
        [],
        "--walkers items 1 and 2 both write Action 'crowd_walk'",
    ),
    "one --action-name for the crowd, with --replace": (
        [A1, B2],
        ["--action-name", "crowd_walk", "--replace"],
        "--walkers items 1 and 2 both write Action 'crowd_walk' (item 1: action_name; item 2: action_name)",
    ),
    "an action_name that is another's default, with --replace": (
        [{**A1, "action_name": "B_walk"}, B2],
        ["--replace"],
        "--walkers items 1 and 2 both write Action 'B_walk' (item 1: action_name; item 2: the default, "
        "<armature>_walk), so one bake would replace the other; give each walker its own action_name",
    ),
    "an action_name that is another's base walk, with --replace": (
        [{**A1, "action_name": "walk_flat_b"}, {**B2, "flat": "walk_flat_b"}],
        ["--replace"],
        "--walkers item 1 writes Action 'walk_flat_b' (action_name), item 2's flat walk; "
        "give item 1 another action_name",
    ),
}


@pytest.mark.parametrize("case", list(CROWD_CLASHES))
def test_crowd_walkers_that_would_undo_each_other_are_refused(crowd_file, tmp_path, case):
    """A crowd whose walkers would lose a bake (an armature baked twice, one Action written twice or
    over another walker's base walk) is refused before any is baked: one line naming the walkers by
    their item in --walkers and the armature or Action, no bake's warning, no file written."""
    walkers, extra, message = CROWD_CLASHES[case]
    out = str(tmp_path / "crowd_baked.blend")
    before = md5(crowd_file)
    p = run(*crowd_args(crowd_file, out, walkers, *extra))
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("walker: error: "), p.stderr  # no bake ran: none warned
    assert message in lines[0]
    assert "walker: baked" not in p.stdout
    assert md5(crowd_file) == before
    assert os.listdir(tmp_path) == ["crowd.blend"]


def test_crowd_walkers_with_their_own_actions_all_bake(crowd_file, tmp_path):
    """The crowd check refuses clashes only: A under its default name and B under a name of its own, on
    the sixth flat walk, both baked, and every base walk kept."""
    out = str(tmp_path / "crowd_baked.blend")
    walkers = [A1, {**B2, "action_name": "A_walk_2", "flat": "walk_flat_b"}]
    p = run(*crowd_args(crowd_file, out, walkers, "--replace"))
    assert p.returncode == 0, p.stderr
    bpy.ops.wm.open_mainfile(filepath=out, load_ui=False)
    assert bpy.data.objects["A"].animation_data.action.name == "A_walk"
    assert bpy.data.objects["B"].animation_data.action.name == "A_walk_2"
    assert {"walk_flat", "walk_flat_b"} <= {a.name for a in bpy.data.actions}
