"""θ, φ and the tan weights on real tilted planes, read back from the bake's report."""

import math

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import gaps
from mathutils import Matrix, Vector

from walker_addon.pipeline import Settings, bake
from walker_addon.pipeline.bake import analyze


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


def steep_warnings(result):
    return [w for w in result.warnings if w.startswith("slopes past 45°")]


@pytest.mark.parametrize("slope", [75.0, 60.0])
@pytest.mark.parametrize("paper", [True, False])
def test_a_flat_shaded_ramp_gives_its_faces_slope(clean_bpy, slope, paper):
    """Flat faces and sharp edges slope as their faces: vertex normals averaged over the ramp's edges
    made a 75° ramp 37.5°. The bake plays with its lowest contact point on the ramp on every frame."""
    terrain = B.ramp(slope)
    ob = B.rig()
    path = B.line(start=(-3.0, 0.0, 0.0), length=8.0)
    result = bake(ob, terrain, path, B.five_walks(ob), Settings(contacts=B.CONTACTS, paper=paper))
    low, high = result.report["summary"]["theta_range_deg"]
    assert abs(low) < 0.01 and high == pytest.approx(slope, abs=0.5)
    assert any("the weights are clamped to 1" in w for w in steep_warnings(result)), result.warnings
    frames = [r["frame"] for r in result.report["frames"]]
    lowest = gaps(ob, terrain, B.CONTACTS, frames).min(axis=1)
    assert np.abs(lowest).max() < 1e-3, f"frame {frames[np.abs(lowest).argmax()]}"


def hill(smooth):
    """A gentle hill (up to about 17°) as a subdivided grid, shaded smooth or flat."""
    xs = np.linspace(-10, 10, 41)
    x, y = np.meshgrid(xs, xs)
    return B.grid_mesh("Hill", (xs, 1.5 * np.exp(-(x**2 + y**2) / 18.0)), smooth=smooth)


def test_a_smooth_shaded_hill_still_interpolates(clean_bpy):
    """Smooth faces blend their corners' normals: θ changes little from frame to frame over the hill's
    0.5 m faces, where the same hill shaded flat jumps at every edge (slopes from one point, to see it)."""
    ob = B.rig()
    walks = B.five_walks(ob)
    steps = {}
    for smooth in (True, False):
        terrain = hill(smooth)
        path = B.line(start=(-8.0, 0.5, 0.0), length=16.0)
        result = bake(
            ob, terrain, path, walks, Settings(contacts=B.CONTACTS, smoothing=False, action_name=f"w{smooth}")
        )
        theta = np.array([r["theta"] for r in result.report["frames"]])
        steps[smooth] = np.abs(np.diff(theta)).max()
        bpy.data.objects.remove(terrain)
    assert steps[True] < 0.5 < 2.0 < steps[False], steps


def test_a_short_steep_stretch_is_warned_of(clean_bpy):
    """A 60° rise of 5 cm (3 cm along the path) under the path: shorter than a frame's step and averaged
    away by the footprint, it is still warned of, in full and paper mode, at a fixed speed, and by analyze()."""
    terrain = B.ramp(60.0, rise=0.05)
    ob = B.rig()
    walks = B.five_walks(ob)
    path = B.line(start=(-3.0, 0.0, 0.0), length=8.0)
    averaged = "slopes past 45° under path 'Path' near frames "
    cases = [({}, averaged), ({"paper": True}, averaged), ({"speed": 1.0}, averaged)]
    cases.append(({"paper": True, "speed": 1.0}, "the weights are clamped to 1"))  # a frame lands on it
    for i, (kw, message) in enumerate(cases):
        result = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, action_name=f"w{i}", **kw))
        said = [w for w in steep_warnings(result) if message in w]
        assert len(said) == 1, (kw, result.warnings)
        assert said[0] in result.report["summary"]["warnings"]
        if message == averaged:
            assert "(60.0° at most), too short a stretch for the walker's slopes there" in said[0], said
            assert said[0].endswith("smooth the terrain or route the path around it if the walk looks wrong there")
    lines = analyze(terrain, path)["lines"]
    assert any(line.startswith("Steeper than 45° at 3.0-3.0 m") for line in lines), lines


def test_a_change_of_shading_is_read_anew(clean_bpy):
    """The terrain's cached tree is keyed by its shading too: shaded smooth, the ramp's edges blend
    (75° and 0° meet at 37.5°), shaded flat again it is 75° again."""
    from walker_addon.blender import read

    terrain = B.ramp(75.0)
    middle = [(0.8, 0.0)]  # halfway up the ramp

    def slope():
        normal = read.ground(terrain, bpy.context.evaluated_depsgraph_get()).cast(middle)[1][0]
        return math.degrees(math.acos(normal[2]))

    assert slope() == pytest.approx(75.0, abs=1e-3)
    terrain.data.shade_smooth()
    assert slope() == pytest.approx(37.5, abs=0.5)
    terrain.data.shade_flat()
    assert slope() == pytest.approx(75.0, abs=1e-3)
