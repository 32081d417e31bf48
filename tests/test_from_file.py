"""The README's path from a motion-capture file to a bake (*From motion capture to a bake*), its
commands run as given: a BVH take written by tests/mocap.py and a Mixamo-style FBX made through
Blender's FBX exporter, each imported into a shot, cut to a walk cycle and baked with it as the flat
walk alone; the bake opened and played on every frame, its feet measured against the terrain."""

import json
import os
import re
import shlex
import subprocess
import sys

import bpy
import builders as B
import mocap
import numpy as np
import pytest
from evaluate import gaps

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LIMIT = 0.005  # m: no point under the terrain, the lowest on it, each planted foot on it


def readme_commands():
    """[[command, ...] for each code block] of the README's section, as it stands there."""
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        text = f.read()
    section = text.split("### From motion capture to a bake", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```\n(.*?)```", section, re.S)
    return [[shlex.split(line) for line in block.splitlines()] for block in blocks]


def run(command, folder):
    """A README command in `folder`, as a shell runs it there (Blender 4.5 takes relative paths from
    $PWD): `python` is this Python, `scripts/` the repository's."""
    assert command[0] == "python" and command[1].startswith("scripts/"), command
    argv = [sys.executable, os.path.join(ROOT, command[1]), *command[2:]]
    env = os.environ | {"PWD": str(folder)}
    return subprocess.run(argv, capture_output=True, text=True, cwd=folder, env=env, timeout=600)


def shot(folder):
    """shot.blend: a bumpy terrain 'Ground' and a curving path 'Path', as the README names them."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    B.bumpy("Ground", amp=mocap.BUMPS)
    B.curve("Path", [(0, 0, 0), (4, 1, 0), (8, 4, 0), (10, 8, 0)], kind="BEZIER")
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "shot.blend"))


def takes(folder):
    """walk.bvh (six cycles of the known walk, with 1 mm of noise) and walk.fbx (the Mixamo-named rig)."""
    (folder / "walk.bvh").write_text(mocap.bvh_text(mocap.walk_take(cycles=6, noise=0.1)))
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    mocap.mixamo_fbx(str(folder), name="walk")


@pytest.mark.parametrize("kind", ["bvh", "fbx"])
def test_the_readme_path_from_a_file_to_a_bake_runs_as_given(clean_bpy, tmp_path, kind):
    blocks = readme_commands()
    assert len(blocks) == 2 and [b[0][2] for b in blocks] == ["walk.bvh", "walk.fbx"]
    takes(tmp_path)
    shot(tmp_path)
    outputs = []
    for command in blocks[["bvh", "fbx"].index(kind)]:
        p = run(command, tmp_path)
        assert p.returncode == 0, p.stdout + p.stderr
        assert "Traceback" not in p.stderr
        outputs.append(p.stdout)
    assert re.search(r"walker: imported armature 'walk', take '[^']+' \(frames 1-\d+\) -> take.blend", outputs[0])
    assert re.search(r"walker: cycle 'walk_flat': frames \d+-\d+ \(33 frames\)", outputs[1]), outputs[1]
    assert "walker: note: no uphill walk" in outputs[2]
    played_on_the_ground(tmp_path)


def played_on_the_ground(folder):
    """baked.blend opened and played on every frame: no contact point under the terrain, the lowest on
    it (median over the frames: no hovering), each planted foot on it."""
    report = json.loads((folder / "baked.json").read_text())
    bpy.ops.wm.open_mainfile(filepath=str(folder / "baked.blend"), use_scripts=False)
    ob = bpy.data.objects["walk"]
    assert ob.animation_data.action.name == "walk_walk"
    frames = np.array([r["frame"] for r in report["frames"]])
    planted = np.array([r["planted"] for r in report["frames"]])
    height = gaps(ob, bpy.data.objects["Ground"], report["summary"]["contact_points"], frames)
    lowest = height.reshape(len(frames), 2, 2).min(axis=2)
    assert planted.sum() > len(frames) / 2
    assert -height.min() < LIMIT
    assert np.median(height.min(axis=1)) < LIMIT
    assert np.abs(lowest[planted]).max() < LIMIT


REFUSALS = {
    "not a take's file": (
        ["shot.blend", "--out", "o.blend"],
        "'shot.blend' is no .bvh or .fbx file; give a take's file",
    ),
    "no such take": (["nope.bvh", "--out", "o.blend"], "'nope.bvh' is no .bvh or .fbx file; give a take's file"),
    "a BVH the importer cannot parse": (
        ["bad.bvh", "--out", "o.blend"],
        "Blender's importer cannot read 'bad.bvh' (IndexError: list index out of range); give a take's file",
    ),
    "an FBX of a mesh alone": (
        ["mesh.fbx", "--out", "o.blend"],
        "'mesh.fbx' holds no animated armature; give a take's file",
    ),
    "no such shot": (
        ["walk.bvh", "--blend", "nope.blend", "--out", "o.blend"],
        "--blend 'nope.blend': no such file; give the shot's .blend, or leave --blend out",
    ),
    "the output the shot": (
        ["walk.bvh", "--blend", "shot.blend", "--out", "shot.blend"],
        "--out and --blend are the same file 'shot.blend'; give --out a file of its own",
    ),
}


@pytest.mark.parametrize("args, message", REFUSALS.values(), ids=REFUSALS.keys())
def test_import_take_refuses_bad_input_writing_nothing(clean_bpy, tmp_path, args, message):
    (tmp_path / "walk.bvh").write_text(mocap.bvh_text(mocap.walk_take(cycles=1)))
    (tmp_path / "bad.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET\n")
    B.plane()
    bpy.ops.export_scene.fbx(filepath=str(tmp_path / "mesh.fbx"))
    shot(tmp_path)
    before = {f: (tmp_path / f).stat().st_mtime_ns for f in os.listdir(tmp_path)}
    p = run(["python", "scripts/import_take.py", *args], tmp_path)
    assert p.returncode == 2, p.stdout + p.stderr
    assert p.stderr.strip().splitlines()[-1] == f"walker: error: {message}"
    assert "Traceback" not in p.stdout + p.stderr
    assert {f: (tmp_path / f).stat().st_mtime_ns for f in os.listdir(tmp_path)} == before


def test_cycle_takes_the_armatures_own_action_and_refuses_one_with_none(clean_bpy, tmp_path):
    ob = mocap.import_bvh(mocap.bvh_text(mocap.walk_take()), "walk")
    take = ob.animation_data.action
    ob.animation_data.action = None
    take.use_fake_user = True
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "none.blend"))
    p = run(["python", "scripts/bake_cli.py", "cycle", "--blend", "none.blend", "--out", "o.blend"], tmp_path)
    assert p.returncode == 2, p.stdout + p.stderr
    assert p.stderr.strip().splitlines() == [
        "walker: error: give --action: armature 'walk' has no Action of its own to take the cycle from"
    ]
    assert sorted(os.listdir(tmp_path)) == ["none.blend"]
