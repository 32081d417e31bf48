"""The paper's grounding: the support point lands on the surface on every frame, as Blender plays it."""

import math

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import gaps
from mathutils import Vector

from walker_addon.pipeline import Settings, bake


@pytest.mark.parametrize("terrain_kind", ["tilted", "bumpy"])
def test_lowest_contact_on_surface_every_frame(clean_bpy, terrain_kind):
    terrain = B.tilted_plane(22.0, 60.0) if terrain_kind == "tilted" else B.bumpy()
    ob = B.rig()
    walks = B.five_walks(ob)
    path = B.curve("Path", [(-6, -3, 0), (0, 3, 2), (6, -3, 0)], "BEZIER")
    result = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    frames = np.arange(result.report["summary"]["frame_range"][0], result.report["summary"]["frame_range"][1] + 1)
    g = gaps(ob, terrain, B.CONTACTS, frames)
    lowest = g.min(axis=1)
    assert np.abs(lowest).max() < 1e-3, f"worst frame {frames[np.abs(lowest).argmax()]}: {lowest.min()} m"
    assert result.report["summary"]["worst_ground_error_mm"] < 1.0
    # The frames really differ: the body rides the terrain rather than sitting at one height.
    offsets = np.array([r["body_offset"] for r in result.report["frames"]])
    assert np.ptp([r["ground"][2] for r in result.report["frames"]]) > 0.3
    assert np.isfinite(offsets).all()


def test_object_delta_transforms_are_honoured(clean_bpy):
    terrain = B.bumpy()
    ob = B.rig()
    walks = B.five_walks(ob)
    ob.delta_location = (0.0, 0.0, 1.0)
    ob.delta_rotation_euler = (0.0, 0.0, math.radians(90))
    path = B.line(heading_deg=40.0, length=5.0)
    result = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    frames = np.arange(1, result.report["summary"]["frames"] + 1)
    assert np.abs(gaps(ob, terrain, B.CONTACTS, frames).min(axis=1)).max() < 1e-3
    bpy.context.scene.frame_set(10)
    facing = ob.matrix_world.to_3x3() @ Vector((0, -1, 0))
    assert math.degrees(math.atan2(facing.y, facing.x)) == pytest.approx(40.0, abs=0.01)


def test_blender_check_reports_what_the_pipeline_does_not_model(clean_bpy):
    """An object constraint Walker knows nothing of clamps the body: the report's figure shows it."""
    terrain = B.tilted_plane(20.0, 0.0)
    ob = B.rig()
    walks = B.five_walks(ob)
    con = ob.constraints.new("LIMIT_LOCATION")
    con.use_max_z, con.max_z = True, -0.5
    result = bake(ob, terrain, B.line(heading_deg=180.0, length=4.0), walks, Settings(contacts=B.CONTACTS))
    assert result.report["summary"]["worst_ground_error_mm"] > 100
    assert any("Walker's FK does not model" in w for w in result.warnings)
