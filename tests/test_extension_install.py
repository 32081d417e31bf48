"""The extension zip: built by Blender's own builder, installed headless into a fresh user folder, run.

The install runs in a subprocess because BLENDER_USER_RESOURCES must be set before bpy is imported.
"""

import glob
import json
import os
import subprocess
import sys
import zipfile

import bpy
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

INSTALL = r"""
import json, sys
import bpy  # first: it puts Blender's modules (addon_utils) on sys.path
import addon_utils

zip_path = sys.argv[1]
out = {}
ret = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
out["install"] = sorted(ret)
out["prefs_addons"] = sorted(k for k in bpy.context.preferences.addons.keys() if "walker" in k)
out["enabled_modules"] = sorted(m.__name__ for m in addon_utils.modules()
                                if "walker" in m.__name__ and addon_utils.check(m.__name__)[1])
out["bake_module"] = bpy.types.WALKER_OT_bake.__module__ if hasattr(bpy.types, "WALKER_OT_bake") else None
bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
before = {a.name for a in bpy.data.actions}
out["add_demo"] = sorted(bpy.ops.walker.add_demo())
rig = bpy.context.active_object
out["rig"] = rig.name
added = {a.name for a in bpy.data.actions} - before
out["walks_added"] = sorted(added)
out["bake"] = sorted(bpy.ops.walker.bake())
out["new_actions"] = sorted({a.name for a in bpy.data.actions} - before - added)
ad = rig.animation_data
out["assigned"] = ad.action.name if ad and ad.action else None
out["slot"] = ad.action_slot.identifier if ad and ad.action_slot else None
print("RESULT " + json.dumps(out))
"""


def builder():
    (tool,) = glob.glob(
        os.path.join(bpy.utils.system_resource("SCRIPTS"), "addons_core", "bl_pkg", "cli", "blender_ext.py")
    )
    return tool


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    p = subprocess.run(
        [sys.executable, builder(), "build", "--source-dir", ROOT, "--output-dir", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    (path,) = glob.glob(str(out / "*.zip"))
    return path


SHIPPED = ("__init__.py", "LICENSE", "blender_manifest.toml")  # the files at the top of the zip
SHIPPED_FOLDERS = ("walker_addon", "presets")  # and these folders, whole


def test_zip_holds_the_add_on_and_nothing_else(built_zip):
    names = {n for n in zipfile.ZipFile(built_zip).namelist() if not n.endswith("/")}
    want = set(SHIPPED)
    for top in SHIPPED_FOLDERS:
        for folder, dirs, files in os.walk(os.path.join(ROOT, top)):
            dirs[:] = [d for d in dirs if d != "__pycache__"]
            want |= {os.path.relpath(os.path.join(folder, n), ROOT).replace(os.sep, "/") for n in files}
    assert names == want, (sorted(names - want), sorted(want - names))
    for left_out in (
        "walker_cli/batch.py",
        "scripts/make_demo_walks.py",
        "tests/conftest.py",
        "benchmarks/bench_bake.py",
    ):
        assert os.path.isfile(os.path.join(ROOT, left_out)) and left_out not in names


def test_install_enable_add_demo_and_bake(built_zip, tmp_path):
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    env.pop("PYTHONPATH", None)  # the installed extension, not the repository, must provide Walker
    p = subprocess.run(
        [sys.executable, "-u", "-c", INSTALL, built_zip],
        capture_output=True,
        text=True,
        env=env,
        cwd=str(tmp_path),
        timeout=300,
    )
    lines = [line for line in p.stdout.splitlines() if line.startswith("RESULT ")]
    assert p.returncode == 0 and lines, p.stdout + p.stderr
    r = json.loads(lines[-1][len("RESULT ") :])
    assert r["install"] == ["FINISHED"]
    assert r["prefs_addons"] == ["bl_ext.user_default.walker"]
    assert r["enabled_modules"] == ["bl_ext.user_default.walker"]
    assert r["bake_module"].startswith("bl_ext.user_default.walker."), r["bake_module"]
    assert r["add_demo"] == ["FINISHED"] and r["bake"] == ["FINISHED"]
    assert len(r["walks_added"]) == 5
    assert r["new_actions"] == [f"{r['rig']}_walk"]
    assert r["assigned"] == f"{r['rig']}_walk" and r["slot"]
    # It really was installed into the temp user folder.
    assert os.path.isfile(tmp_path / "user" / "extensions" / "user_default" / "walker" / "blender_manifest.toml")
