"""θ, φ and the tan weights on real tilted planes, read back from the bake's report."""

import math

import builders as B
import numpy as np
import pytest
from mathutils import Matrix, Vector

from walker_addon.pipeline import Settings, bake


def expected_slopes(terrain, heading_deg):
    """θ, φ from three world points of the plane: the surface line above the heading, then n × v."""
    m = terrain.matrix_world
    a, b, c = (m @ Vector(p) for p in ((0, 0, 0), (1, 0, 0), (0, 1, 0)))
    n = (b - a).cross(c - a).normalized()
    if n.z < 0:
        n = -n
    h = Vector((math.cos(math.radians(heading_deg)), math.sin(math.radians(heading_deg)), 0))

    def height(x, y):  # the plane through a with normal n
        return a.z - (n.x * (x - a.x) + n.y * (y - a.y)) / n.z

    v = Vector((h.x, h.y, height(h.x, h.y) - height(0, 0))).normalized()
    left = n.cross(v).normalized()
    return math.asin(v.z), math.asin(left.z)


def bake_over(terrain, heading_deg, length=4.0):
    ob = B.rig()
    walks = B.five_walks(ob)
    path = B.line(heading_deg=heading_deg, length=length)
    return bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))


@pytest.mark.parametrize("heading", range(0, 360, 45))
@pytest.mark.parametrize("downhill_dir", [20.0, 200.0])
def test_slopes_and_weights_on_tilted_plane(clean_bpy, heading, downhill_dir):
    terrain = B.tilted_plane(25.0, downhill_dir)
    result = bake_over(terrain, heading)
    theta, phi = expected_slopes(terrain, heading)
    rows = result.report["frames"]
    got_t = np.radians([r["theta"] for r in rows])
    got_p = np.radians([r["phi"] for r in rows])
    assert np.allclose(got_t, theta, atol=1e-5)
    assert np.allclose(got_p, phi, atol=1e-5)
    assert np.allclose([r["w_fb"] for r in rows], min(abs(math.tan(theta)), 1), atol=1e-4)
    assert np.allclose([r["w_lr"] for r in rows], min(abs(math.tan(phi)), 1), atol=1e-4)
    # Signs: walking against the downhill direction is uphill; the ground rises to the left when
    # the downhill direction lies to the walker's right (clockwise of the heading).
    rel = math.radians(heading - downhill_dir)
    assert np.sign(got_t[0]) == -np.sign(math.cos(rel))
    assert np.sign(got_p[0]) == np.sign(math.sin(rel))


def test_straight_up_and_across(clean_bpy):
    terrain = B.tilted_plane(30.0, 180.0)  # falls toward -X: walking +X is straight uphill
    up = bake_over(terrain, 0.0).report["frames"][0]
    assert up["theta"] == pytest.approx(30.0, abs=1e-3) and up["phi"] == pytest.approx(0.0, abs=1e-3)
    across = bake_over(terrain, -90.0).report["frames"][0]  # heading -Y: uphill (+X) is on the left
    assert across["theta"] == pytest.approx(0.0, abs=1e-3) and across["phi"] == pytest.approx(30.0, abs=1e-3)
    assert across["w_lr"] == pytest.approx(math.tan(math.radians(30)), abs=1e-4)


def test_rotated_scaled_moved_terrain(clean_bpy):
    matrix = (
        Matrix.Translation((3.0, -2.0, 5.0))
        @ Matrix.Rotation(0.7, 4, "Z")
        @ Matrix.Rotation(0.3, 4, "X")
        @ Matrix.Diagonal((2.0, 3.0, 1.5, 1.0))
    )
    terrain = B.plane(size=60.0, matrix=matrix)
    for heading in (10.0, 100.0, 235.0):
        result = bake_over(terrain, heading)
        theta, phi = expected_slopes(terrain, heading)
        row = result.report["frames"][3]
        assert math.radians(row["theta"]) == pytest.approx(theta, abs=1e-5)
        assert math.radians(row["phi"]) == pytest.approx(phi, abs=1e-5)
        # The ground point lies on the transformed plane, not the untransformed one.
        local = matrix.inverted() @ Vector(row["ground"])
        assert abs(local.z) < 1e-4
        for w in result.warnings:
            assert "past 45" not in w


def test_slopes_past_45_are_clamped_with_a_warning(clean_bpy):
    terrain = B.tilted_plane(55.0, 180.0)
    result = bake_over(terrain, 0.0)
    rows = result.report["frames"]
    assert rows[0]["theta"] == pytest.approx(55.0, abs=1e-3)
    assert all(r["w_fb"] == 1.0 for r in rows)
    assert any("past 45" in w and "frames 1-" in w for w in result.warnings)
