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
    assert "paths" not in m["build"] and "/walker_cli/" in m["build"]["paths_exclude_pattern"]
