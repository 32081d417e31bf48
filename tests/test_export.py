"""--export: the demo bake written by the command line with Blender's own glTF, FBX and USD exporters, in
both --root-motion modes, imported into an empty scene with Blender's own importers and played on every
frame: the feet and hips where the baked .blend puts them. And what --export refuses before a bake."""

import json
import os
import subprocess
import sys

import bpy
import numpy as np
import pytest

from walker_addon.blender import demo
from walker_cli import export, jobfile

CLI = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scripts", "bake_cli.py")
BONES = ("hips", "foot.L", "foot.R", "toe.L", "toe.R")  # their heads: the hips, the ankles, the balls
FRAME_END = 100  # four seconds of the demo, over its first hill and into its first bend
TOLERANCE_MM = {"glTF": 2.0, "USD": 2.0, "FBX": 5.0}
EXTENSIONS = (".glb", ".gltf", ".fbx", ".usd", ".usda", ".usdc")


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, CLI, *args], capture_output=True, text=True, timeout=timeout)


def _demo_with_body(path):
    """The demo scene with a mesh skinned to the rig (an Armature modifier, all on the hips), saved to `path`."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    built = demo.build_demo(bpy.context.scene)
    bpy.ops.mesh.primitive_cube_add(size=0.3, location=(0, 0, 1.0))
    body = bpy.context.active_object
    body.name = body.data.name = "Body"  # USD names the imported object after its mesh
    body.vertex_groups.new(name="hips").add(list(range(len(body.data.vertices))), 1.0, "REPLACE")
    body.modifiers.new("Armature", "ARMATURE").object = built["armature"]
    bpy.ops.wm.save_as_mainfile(filepath=path)


def _played(ob, frames, rate=1.0):
    """(F, len(BONES), 3) the bones' heads in the world as Blender plays `ob` at each of `frames`, scaled
    by `rate` (the scene's frames a frame of the bake), subframes included. USD names a bone 'foot_L'."""
    out = np.empty((len(frames), len(BONES), 3))
    for i, f in enumerate(frames):
        at = f * rate
        bpy.context.scene.frame_set(int(np.floor(at)), subframe=float(at - np.floor(at)))
        for j, name in enumerate(BONES):
            pb = ob.pose.bones.get(name) or ob.pose.bones[name.replace(".", "_")]
            out[i, j] = ob.matrix_world @ pb.head
    return out


@pytest.fixture(scope="module", params=["object", "bone"])
def baked(request, tmp_path_factory):
    """One command-line bake of the demo per --root-motion mode, exported in every format, and the
    bones' world positions on every frame as its .blend plays."""
    mode = request.param
    folder = tmp_path_factory.mktemp(f"export_{mode}")
    source, out, report = (str(folder / name) for name in ("in.blend", "out.blend", "report.json"))
    _demo_with_body(source)
    files = {ext: str(folder / f"walk{ext}") for ext in EXTENSIONS}
    run = _cli(
        *("--blend", source, "--terrain", "Terrain", "--path", "Path", "--frame-end", str(FRAME_END)),
        *("--root-motion", mode, "--out", out, "--report", report),
        *(f"--export={path}" for path in files.values()),
    )
    assert run.returncode == 0, run.stderr
    for path in files.values():
        assert f"as {export.format_of(path)} -> {path}" in run.stdout
    assert not [name for name in os.listdir(folder) if name.startswith(".")]  # no temporary file left
    f0, f1 = json.load(open(report))["summary"]["frame_range"]
    bpy.ops.wm.open_mainfile(filepath=out)
    frames = np.arange(f0, f1 + 1)
    return dict(
        mode=mode,
        files=files,
        frames=frames,
        fps=bpy.context.scene.render.fps,
        at=_played(bpy.data.objects["Walker"], frames),
    )


def _imported(path):
    """The file imported into an empty scene with Blender's own importer, as a user of it would: FBX with
    its automatic bone orientation off and no frame offset, glTF without its bone shapes."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    kind = export.format_of(path)
    if kind == "glTF":
        bpy.ops.import_scene.gltf(filepath=path, disable_bone_shape=True)
    elif kind == "FBX":
        bpy.ops.import_scene.fbx(filepath=path, automatic_bone_orientation=False, anim_offset=0.0)
    else:
        bpy.ops.wm.usd_import(filepath=path)
    return kind


@pytest.mark.parametrize("ext", EXTENSIONS)
def test_an_export_plays_back_as_the_bake_on_every_frame(baked, ext):
    """Imported into an empty scene, the character alone (the rig and its skinned mesh, not the terrain or
    path) plays the bake's frames at the bake's rate with the feet and hips where the .blend has them:
    glTF keeps seconds (played at the importer's 24 fps, the frames scaled), FBX its frame rate (the
    importer sets the scene's), USD its time codes (played frame for frame, as Blender's importer plays
    the travel it brings back as a Transform Cache constraint)."""
    kind = _imported(baked["files"][ext])
    scene = bpy.context.scene
    assert sorted((ob.type, ob.name) for ob in scene.objects if ob.type != "ARMATURE") == [("MESH", "Body")]
    (rig,) = [ob for ob in scene.objects if ob.type == "ARMATURE"]
    rate = 1.0
    if kind == "glTF":
        rate = scene.render.fps / scene.render.fps_base / baked["fps"]
    elif kind == "FBX":
        assert scene.render.fps == baked["fps"]
    if ext == ".usda":
        assert f"timeCodesPerSecond = {baked['fps']}" in open(baked["files"][ext]).read()
    error = np.linalg.norm(_played(rig, baked["frames"], rate) - baked["at"], axis=2).max() * 1000
    print(f"\nround trip {bpy.app.version_string} {ext} --root-motion {baked['mode']}: {error:.4f} mm")
    assert error < TOLERANCE_MM[kind]


def test_an_unknown_export_format_is_refused_before_the_bake(tmp_path):
    out, bad = tmp_path / "out.blend", tmp_path / "walk.obj"
    run = _cli("--demo", "--out", str(out), "--export", str(tmp_path / "walk.glb"), "--export", str(bad))
    assert run.returncode == 2
    assert run.stderr.strip() == (
        f"walker: error: --export '{bad}' is not a format Walker exports (.obj); give a file ending in "
        ".glb, .gltf, .fbx, .usd, .usda or .usdc"
    )
    assert "Traceback" not in run.stderr and "walker: baked" not in run.stdout
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("other", ["--blend", "--out", "--export"])
def test_an_export_onto_the_input_or_another_output_is_refused(tmp_path, other):
    source = str(tmp_path / "in.blend")
    _demo_with_body(source)
    before = os.path.getmtime(source)
    target = {"--blend": source, "--out": str(tmp_path / "out.blend"), "--export": str(tmp_path / "a.fbx")}[other]
    args = ["--blend", source, "--terrain", "Terrain", "--path", "Path", "--out", str(tmp_path / "out.blend")]
    run = _cli(*args, "--export", str(tmp_path / "a.fbx"), "--export", target)
    assert run.returncode == 2
    if other == "--blend":
        said = f"--export and --blend are the same file '{source}'; the input is never written"
    else:
        said = (
            f"--export and {other} are the same file '{os.path.realpath(target)}'; give each output a file of its own"
        )
    assert said in run.stderr
    assert sorted(os.listdir(tmp_path)) == ["in.blend"] and os.path.getmtime(source) == before


def test_a_job_file_exports_and_refuses_an_unknown_format(tmp_path):
    """A job file's export is a list of files (or one), each passed on as an --export; an unknown format is
    refused when the job file is read, before any job runs."""
    jobs = tmp_path / "jobs.toml"
    good = '[[job]]\nblend = "in.blend"\nout = "out.blend"\nexport = ["walk.glb", "walk.fbx"]\nroot_motion = "bone"\n'
    jobs.write_text(good + '[[job]]\nblend = "in.blend"\nout = "two.blend"\nexport = "walk.abc"\n')
    with pytest.raises(jobfile.InputError) as refused:
        jobfile.load(str(jobs))
    assert str(refused.value) == (
        f"job 2: field 'export' '{tmp_path / 'walk.abc'}' is not a format Walker exports (.abc); give a file "
        "ending in .glb, .gltf, .fbx, .usd, .usda or .usdc"
    )
    jobs.write_text(good)
    (task,) = jobfile.load(str(jobs))
    assert f"--export={tmp_path / 'walk.glb'}" in task.argv and f"--export={tmp_path / 'walk.fbx'}" in task.argv
    assert "--root-motion=bone" in task.argv
    assert str(tmp_path / "walk.fbx") in task.outputs


def test_exporting_leaves_the_scene_as_it_was(tmp_path):
    """The export selects the character and sets the bake's frames for the exporter, then puts back the
    selection, the active object, the frame range and the current frame."""
    source = str(tmp_path / "in.blend")
    _demo_with_body(source)
    scene, view_layer = bpy.context.scene, bpy.context.view_layer
    terrain = bpy.data.objects["Terrain"]
    terrain.select_set(True)
    view_layer.objects.active = terrain
    scene.frame_start, scene.frame_end, scene.frame_current = 5, 50, 17
    state = lambda: ([ob.name for ob in view_layer.objects if ob.select_get()], view_layer.objects.active.name)  # noqa: E731
    before = state()
    export.write(str(tmp_path / "walk.glb"), [bpy.data.objects["Walker"]], (1, 30))
    assert state() == before and (scene.frame_start, scene.frame_end, scene.frame_current) == (5, 50, 17)
    assert os.path.getsize(tmp_path / "walk.glb") > 0
