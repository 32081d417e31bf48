"""The paper's grounding: the support point lands on the surface on every frame, as Blender plays it."""

import builders as B
import numpy as np
import pytest
from evaluate import gaps

from walker_addon.bake import Settings, bake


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
