"""The extension manifest passes Blender's own validator and says what the project promises."""

import glob
import os
import subprocess
import sys
import tomllib

import bpy

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_blender_validator_accepts_the_repository():
    scripts = bpy.utils.system_resource("SCRIPTS")
    (tool,) = glob.glob(os.path.join(scripts, "addons_core", "bl_pkg", "cli", "blender_ext.py"))
    p = subprocess.run([sys.executable, tool, "validate", ROOT], capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr


def test_manifest_fields():
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as f:
        m = tomllib.load(f)
    assert (m["id"], m["name"], m["blender_version_min"]) == ("walker", "Walker", "4.5.0")
    assert m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert len(m["tagline"]) <= 64 and m["tagline"][-1].isalnum()
    for path in m["build"]["paths"]:
        assert os.path.exists(os.path.join(ROOT, path)), path


def test_build_paths_list_every_shipped_file():
    """Blender's builder takes files, not folders: every module and preset must be listed."""
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as f:
        listed = set(tomllib.load(f)["build"]["paths"])
    shipped = set()
    for top in ("walker_addon", "presets"):
        for folder, dirs, files in os.walk(os.path.join(ROOT, top)):
            dirs[:] = [d for d in dirs if d != "__pycache__"]
            shipped |= {os.path.relpath(os.path.join(folder, n), ROOT) for n in files if not n.endswith(".pyc")}
    assert shipped <= listed, sorted(shipped - listed)
