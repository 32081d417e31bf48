"""The playback check: the frames Blender plays to verify a bake (every risky one by default, every
frame with verify "all"), and --simplify keys refused where they put the feet off."""

import json
import math
import os
import subprocess
import sys

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import gaps

from walker_addon.core.errors import WalkerError
from walker_addon.pipeline import Settings, bake

CLI = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scripts", "bake_cli.py")
OLD_CHECK_FRAMES = 16  # what the check played before it knew the risky frames: 16 spread evenly


def _scene():
    ob = B.rig()
    return ob, B.tilted_plane(10.0, 30.0), B.line(heading_deg=20.0, length=5.0), B.five_walks(ob)


def _stances(report):
    """[(foot, first frame, last frame)] of every stance, from the report's rows."""
    rows = report["frames"]
    out = []
    for foot in range(2):
        planted = np.array([r["planted"][foot] for r in rows])
        edges = np.flatnonzero(np.diff(np.r_[0, planted.astype(int), 0]))
        out += [(foot, rows[s]["frame"], rows[e - 1]["frame"]) for s, e in zip(edges[::2], edges[1::2])]
    return out


def _checked(report):
    return {f for a, b in report["summary"]["playback"]["frames"] for f in range(a, b + 1)}


def _old_checked(report):
    f0, f1 = report["summary"]["frame_range"]
    return set(np.linspace(f0, f1, OLD_CHECK_FRAMES).round().astype(int).tolist())


class _Nudge:
    """A frame_change_post handler, real Blender that Walker's model knows nothing of: on one frame it
    lifts the armature 3 cm, then brings the view layer up to date, so Blender plays that frame off."""

    def __init__(self, ob, frame):
        self.ob, self.frame = ob, frame

    def __call__(self, scene, depsgraph=None):
        if scene.frame_current == self.frame:
            self.ob.location.z += 0.03
            bpy.context.view_layer.update()

    def __enter__(self):
        bpy.app.handlers.frame_change_post.append(self)
        return self

    def __exit__(self, *exc):
        bpy.app.handlers.frame_change_post.remove(self)


def _state(ob):
    return {a.name for a in bpy.data.actions}, ob.animation_data.action


def test_a_normal_bake_checks_every_stance_edge_and_lists_its_frames(clean_bpy):
    ob, terrain, path, walks = _scene()
    report = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS)).report
    checked, playback = _checked(report), report["summary"]["playback"]
    n = report["summary"]["frames"]
    assert playback["verify"] == "risky" and playback["frames_checked"] == len(checked) < n
    assert sorted(checked) == report["summary"]["ground_error_frames"]
    stances = _stances(report)
    assert len(stances) >= 6
    for _, first, last in stances:
        assert {first, last} <= checked, (first, last)
        assert last == report["summary"]["frame_range"][1] or last + 1 in checked  # the lock lets go
    assert _old_checked(report) <= checked


def test_an_error_on_a_stance_edge_only_is_refused_naming_its_frame(clean_bpy):
    """The nudge on a stance's first frame that the old 16 evenly spread frames miss: refused, the
    frame named, nothing written."""
    ob, terrain, path, walks = _scene()
    report = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS)).report
    frame = next(first for _, first, _ in _stances(report) if first not in _old_checked(report) and first > 1)
    before = _state(ob)
    with _Nudge(ob, frame):
        with pytest.raises(WalkerError) as err:
            bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, action_name="again"))
    said = str(err.value)
    assert said.startswith("as Blender plays the bake, a contact point is 30.0 mm from where Walker put it on ")
    assert f" on frame {frame}, " in said and "; nothing was written. The rig does something" in said
    assert _state(ob) == before


def test_an_unremarkable_frame_is_checked_by_verify_all(clean_bpy):
    """A nudge on a frame that is neither risky nor spread is missed by the default check, and Blender
    plays it 30 mm off (the oracle sees it); verify "all" plays every frame and refuses it."""
    ob, terrain, path, walks = _scene()
    report = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS)).report
    f0, f1 = report["summary"]["frame_range"]
    frame = min(set(range(f0 + 1, f1)) - _checked(report))
    with _Nudge(ob, frame):
        missed = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, action_name="default"))
        assert frame not in _checked(missed.report)
        assert gaps(ob, terrain, B.CONTACTS, [frame]).min() == pytest.approx(0.03, abs=1e-3)
        before = _state(ob)
        with pytest.raises(WalkerError) as err:
            bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, action_name="every", verify="all"))
    assert f"mm from where Walker put it on frame {frame}, " in str(err.value)
    assert _state(ob) == before
    played = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, action_name="every", verify="all"))
    every = {"verify": "all", "frames_checked": f1 - f0 + 1, "frames": [[f0, f1]]}
    assert played.report["summary"]["playback"] == every


def test_verify_must_be_risky_or_all(clean_bpy):
    ob, terrain, path, walks = _scene()
    with pytest.raises(WalkerError) as err:
        bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, verify="some"))
    assert str(err.value) == "--verify 'some' must be one of risky, all"
    assert not any(a.name == "Rig_walk" for a in bpy.data.actions)


def test_simplify_that_puts_the_feet_off_is_refused_naming_it(clean_bpy):
    """--simplify 0.01 puts contact points centimetres from the dense bake: refused before anything
    is written, naming --simplify; 0.0001 bakes, and Blender plays every frame on the ground."""
    ob, terrain, path, walks = _scene()
    before = {a.name for a in bpy.data.actions}, None
    with pytest.raises(WalkerError) as err:
        bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, simplify=0.01))
    said = str(err.value)
    assert said.startswith("--simplify 0.01 puts a contact point ")
    assert " mm from where the dense bake puts it on frame " in said
    assert "; nothing was written. Lower --simplify 0.01 or leave it out, or pass --allow-ground-error " in said
    assert ({a.name for a in bpy.data.actions}, ob.animation_data and ob.animation_data.action) == before
    result = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, simplify=0.0001))
    assert result.report["summary"]["simplify"]["keys"] < result.report["summary"]["simplify"]["dense_keys"] / 2
    f0, f1 = result.report["summary"]["frame_range"]
    lowest = gaps(ob, terrain, B.CONTACTS, np.arange(f0, f1 + 1)).min(axis=1)
    assert np.abs(lowest).max() < 1e-3


def test_verify_all_on_the_command_line(tmp_path):
    out, report = str(tmp_path / "demo.blend"), str(tmp_path / "demo.json")
    p = subprocess.run(
        [sys.executable, CLI, "--demo", "--out", out, "--report", report, "--verify", "all"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    s = json.load(open(report))["summary"]
    f0, f1 = s["frame_range"]
    assert s["playback"] == {"verify": "all", "frames_checked": s["frames"], "frames": [[f0, f1]]}
    assert s["worst_ground_error_mm"] < 1.0


@pytest.mark.parametrize("mode", ["XYZ", "ZXY", "QUATERNION", "AXIS_ANGLE"])
def test_simplify_models_the_object_rotation_mode_and_delta_transforms(clean_bpy, mode):
    """The --simplify refusal plays the simplified keys through Walker's own FK: a wrong rotation mode,
    or a delta rotation or location left out or turned the wrong way, would put the points decimetres
    off and refuse a tight --simplify. It bakes, and Blender plays every frame on the ground."""
    ob, terrain, path, walks = _scene()
    ob.rotation_mode = mode
    ob.delta_location = (0.0, 0.0, 0.4)
    if mode == "QUATERNION":
        ob.delta_rotation_quaternion = (math.cos(0.6), 0.0, 0.0, math.sin(0.6))  # 69° about Z
    else:
        ob.delta_rotation_euler = (0.0, 0.0, 1.2)  # none in axis-angle mode: Blender leaves it out there
    result = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, simplify=0.0001))
    f0, f1 = result.report["summary"]["frame_range"]
    lowest = gaps(ob, terrain, B.CONTACTS, np.arange(f0, f1 + 1)).min(axis=1)
    assert np.abs(lowest).max() < 1e-3
