"""--preview and --plot: both pictures are written, the preview shows something and follows the frame,
the preview leaves the scene as it was, and a plot without matplotlib says how to get it."""

import os
import re
import subprocess
import sys

import bpy
import numpy as np
import pytest

from walker_addon.blender import demo, preview
from walker_addon.core.errors import WalkerError
from walker_addon.pipeline import Settings, bake
from walker_cli import plot

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
SMALL = (160, 120)
DATA = ("objects", "meshes", "cameras", "images", "materials", "worlds", "actions", "armatures", "collections")


def pixels(path):
    return preview.read_png(path)[..., :3]


@pytest.fixture
def baked(clean_bpy):
    built = demo.build_demo(bpy.context.scene)
    result = bake(built["armature"], built["terrain"], built["path"], built["walks"], Settings())
    return built["armature"], result


def test_cli_writes_both_pictures_for_the_demo(tmp_path):
    out, pv, pl = (str(tmp_path / n) for n in ("demo.blend", "preview.png", "plot.png"))
    p = subprocess.run(
        [sys.executable, CLI, "--demo", "--out", out, "--preview", pv, "--plot", pl],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
        # the environment a shell gives it: bpy 5.3, imported here, sets OCIO in C's, where a child
        # would inherit it and say "color_management | Using config from OCIO: ..."
        env=dict(os.environ),
    )
    assert p.returncode == 0, p.stderr
    for path in (out, pv, pl):
        assert os.path.getsize(path) > 1000, path
    # Walker's own lines only: no Blender line naming the temporary file it saved, no EGL or Vulkan noise.
    said = p.stdout + p.stderr
    assert "Saved copy as" not in said and "EGL Error" not in said, said
    assert not re.search(r"\.(demo\.blend|preview\.png|plot\.png)\.\w+", said), said
    assert p.stderr == "", p.stderr
    assert all(line.startswith(("walker: ", "|")) for line in p.stdout.splitlines()), p.stdout
    assert f"-> {pv}" in p.stdout and f"-> {out}" in p.stdout
    assert not [n for n in os.listdir(tmp_path) if n.startswith(".") and n.endswith(".png")], "temporary files left"
    sheet = pixels(pv)
    assert sheet.var() > 0.002, "the preview is blank"
    # The walker's orange body is in it (the grey terrain and the blue sky are not orange): the rig shows.
    body = sheet[..., 0] - sheet[..., 2] > 0.2
    assert body.mean() > 0.002
    assert pixels(pl).var() > 0.002
    # The saved file did not gain the preview's temporary objects.
    bpy.ops.wm.open_mainfile(filepath=out)
    assert not [ob.name for ob in bpy.data.objects if ob.name.startswith("walker_preview")]
    assert bpy.context.scene.camera.name == "Camera"


def scene_state(scene):
    """What a preview must give back: the file's data, the camera, frame and render settings."""
    return (
        [set(getattr(bpy.data, k)) for k in DATA],
        scene.camera,
        scene.frame_current,
        scene.render.engine,
        scene.render.resolution_x,
        scene.render.filepath,
        scene.display.shading.color_type,
        scene.view_settings.view_transform,
    )


def test_preview_changes_with_the_frame_and_restores_the_scene(baked):
    armature, result = baked
    scene = bpy.context.scene
    frames = [row["frame"] for row in result.report["frames"]]
    scene.frame_set(frames[3])
    before = scene_state(scene)
    a = preview.contact_sheet(armature, [frames[0]], size=SMALL)
    b = preview.contact_sheet(armature, [frames[len(frames) // 2]], size=SMALL)
    after = scene_state(scene)
    assert after == before
    assert a.shape == b.shape == (SMALL[1] + 2 * preview.GAP, SMALL[0] + 2 * preview.GAP, 4)
    assert a[..., :3].var() > 0.002 and b[..., :3].var() > 0.002
    assert np.abs(a - b).mean() > 0.01, "the preview did not change with the frame"
    assert preview.spread_frames(frames) == sorted(set(preview.spread_frames(frames)))
    assert preview.spread_frames(frames)[0] == frames[0] and preview.spread_frames(frames)[-1] == frames[-1]


def test_plot_without_matplotlib_says_so(baked, tmp_path, monkeypatch):
    _, result = baked
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.delitem(sys.modules, "matplotlib.figure", raising=False)
    with pytest.raises(WalkerError, match="--plot needs matplotlib; pip install matplotlib"):
        plot.write_plot(str(tmp_path / "plot.png"), result.report)
    assert not os.path.exists(tmp_path / "plot.png")


def test_cli_plot_without_matplotlib_fails_before_writing(tmp_path):
    out, pl = str(tmp_path / "demo.blend"), str(tmp_path / "plot.png")
    code = (
        "import runpy, sys; sys.modules['matplotlib'] = None; "
        f"sys.argv = [{CLI!r}, '--demo', '--out', {out!r}, '--plot', {pl!r}]; "
        f"runpy.run_path({CLI!r}, run_name='__main__')"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "walker: error: --plot needs matplotlib; pip install matplotlib into Blender's Python" in p.stderr
    assert "Traceback" not in p.stderr
    assert os.listdir(tmp_path) == [], "something was written"
