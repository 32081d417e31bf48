"""The paper's grounding: the support point lands on the surface on every frame, as Blender plays it."""

import math

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import gaps
from mathutils import Vector

from walker_addon.core.errors import WalkerError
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


def test_blender_check_refuses_what_the_pipeline_does_not_model(clean_bpy):
    """A driver Walker knows nothing of puts the armature in its rest position from frame 5 on (the
    read stage sees it in its pose position): Blender's playback check sees the contact points far
    from where Walker put them and the bake is refused, nothing written; accepted on purpose with
    --allow-ground-error, it bakes, and the warning and the report say so."""
    terrain = B.tilted_plane(20.0, 0.0)
    ob = B.rig()
    walks = B.five_walks(ob)
    driver = ob.data.driver_add("pose_position").driver
    driver.type, driver.expression = "SCRIPTED", "frame >= 5"  # a simple expression: no Python runs

    def state():
        return {a.name for a in bpy.data.actions}, ob.animation_data and ob.animation_data.action

    before, path = state(), B.line(heading_deg=180.0, length=4.0)
    with pytest.raises(WalkerError) as err:
        bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    said = str(err.value)
    assert (
        said.startswith("as Blender plays the bake, a contact point is ")
        and " mm from where Walker put it on frame " in said
    )
    assert "; nothing was written. The rig does something Walker's FK does not model" in said
    assert state() == before
    result = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, allow_ground_error=5000.0))
    assert result.report["summary"]["worst_ground_error_mm"] > 50  # the rest pose: 96 mm off
    assert result.report["summary"]["allowed_ground_error_mm"] == 5000.0
    assert any(w.endswith("accepted by --allow-ground-error 5000") for w in result.warnings), result.warnings


def test_allow_ground_error_must_be_a_positive_number(clean_bpy):
    ob = B.rig()
    walks = B.five_walks(ob)
    for value in (-1.0, 0.0, float("nan")):
        with pytest.raises(WalkerError) as err:
            bake(ob, B.plane(), B.line(length=2.0), walks, Settings(contacts=B.CONTACTS, allow_ground_error=value))
        assert str(err.value) == f"--allow-ground-error {value} must be a positive number of millimetres"
