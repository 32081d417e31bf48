"""The route: the baked object rides the curve's XY projection and faces along its tangent."""

import math

import bpy
import builders as B
import numpy as np
import pytest
from mathutils import Matrix, Vector

from walker_addon.blender import actions
from walker_addon.pipeline import Settings, bake


def dense_curve(path):
    """Blender's own tessellation of the curve at a high resolution, in world XY."""
    path.data.resolution_u = 512
    dg = bpy.context.evaluated_depsgraph_get()
    ev = path.evaluated_get(dg)
    me = ev.to_mesh()
    pts = np.array([tuple(path.matrix_world @ v.co) for v in me.vertices])[:, :2]
    ev.to_mesh_clear()
    path.data.resolution_u = 12
    return pts


def baked_track(result, ob):
    """(F, 2) location XY and (F,) facing yaw of the baked object, read from its F-curves."""
    bag = actions.channelbag(result.action, result.action.slots[0])
    frames = np.arange(result.report["summary"]["frame_range"][0], result.report["summary"]["frame_range"][1] + 1)

    def curve(path, index):
        fc = bag.fcurves.find(path, index=index)
        return np.array([fc.evaluate(f) for f in frames])

    xy = np.column_stack([curve("location", 0), curve("location", 1)])
    yaw = curve("rotation_euler", 2)
    return xy, yaw


def check_track(result, ob, path):
    dense = dense_curve(path)
    xy, yaw = baked_track(result, ob)
    a, b = dense[:-1], dense[1:]
    t = np.clip(np.sum((xy[:, None] - a) * (b - a), axis=2) / np.sum((b - a) ** 2, axis=1), 0, 1)
    d = np.linalg.norm(xy[:, None] - (a + t[..., None] * (b - a)), axis=2)  # to every segment
    nearest = d.argmin(axis=1)
    assert d.min(axis=1).max() < 0.01
    tangent = b[nearest] - a[nearest]
    facing = np.column_stack([np.sin(yaw), -np.cos(yaw)])  # the rig's -Y turned by yaw about Z
    cosang = np.sum(facing * tangent, axis=1) / np.linalg.norm(tangent, axis=1)
    assert np.degrees(np.arccos(np.clip(cosang, -1, 1))).max() < 1.0
    start = dense[0]
    assert np.linalg.norm(xy[0] - start) < 1e-3
    return xy


S_POINTS = [(-8.0, -4.0, 0.0), (-3.0, 3.0, 1.5), (3.0, -3.0, -1.0), (8.0, 4.0, 0.5)]


@pytest.mark.parametrize("kind", ["BEZIER", "POLY", "NURBS"])
def test_s_curve_position_and_heading(clean_bpy, kind):
    terrain = B.bumpy()
    ob = B.rig()
    walks = B.five_walks(ob)
    path = B.curve("Path", S_POINTS, kind)
    result = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    xy = check_track(result, ob, path)
    # It walks the whole path: the last frame is within one step of the end.
    assert np.linalg.norm(xy[-1] - dense_curve(path)[-1]) < 0.06


def test_curve_transform_is_honoured(clean_bpy):
    terrain = B.bumpy()
    ob = B.rig()
    walks = B.five_walks(ob)
    path = B.curve("Path", S_POINTS, "BEZIER")
    path.matrix_world = Matrix.Translation((2.0, 1.0, 7.0)) @ Matrix.Rotation(0.6, 4, "Z") @ Matrix.Scale(0.8, 4)
    result = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    check_track(result, ob, path)


def played_track(ob, frames):
    """(F, 2) world XY of the object and (F, 2) unit XY of its facing (its local -Y), as Blender plays it."""
    xy, facing = np.empty((len(frames), 2)), np.empty((len(frames), 2))
    for i, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        m = np.array(ob.matrix_world)
        xy[i], facing[i] = m[:2, 3], -m[:2, 1] / np.linalg.norm(m[:2, 1])
    return xy, facing


def test_a_path_flattened_by_its_scale_is_followed_in_world_xy(clean_bpy):
    """A poly path moved, turned and scaled to nothing in Z (its matrix singular): as Blender plays
    the bake, the walker is on the polyline's world XY on every frame (0.5 µm off at most, 10 µm
    allowed), faces along the segment it is on (within 0.01°), and walks from the first point to the
    last, segment after segment, at most the flat walk's stride a cycle (0.05 m a frame)."""
    ob = B.rig()
    walks = B.five_walks(ob)
    path = B.curve("Path", S_POINTS, "POLY")
    path.location, path.rotation_euler, path.scale = (2.0, 1.0, 3.0), (0.0, 0.0, 0.6), (1.0, 1.0, 0.0)
    bpy.context.view_layer.update()
    corners = np.array([tuple(path.matrix_world @ Vector(p))[:2] for p in S_POINTS])  # moved and turned
    result = bake(ob, B.bumpy(), path, walks, Settings(contacts=B.CONTACTS))
    first, last = result.report["summary"]["frame_range"]
    frames = np.arange(first, last + 1)
    assert len(frames) > 100
    xy, facing = played_track(ob, frames)
    a, b = corners[:-1], corners[1:]
    t = np.clip(np.sum((xy[:, None] - a) * (b - a), axis=2) / np.sum((b - a) ** 2, axis=1), 0, 1)
    d = np.linalg.norm(xy[:, None] - (a + t[..., None] * (b - a)), axis=2)  # to each segment
    assert d.min(axis=1).max() < 1e-5
    on = d.argmin(axis=1)
    tangent = (b - a)[on] / np.linalg.norm(b - a, axis=1)[on, None]
    turned = np.degrees(np.arccos(np.clip(np.sum(facing * tangent, axis=1), -1, 1)))
    assert turned.max() < 0.01, f"frame {frames[turned.argmax()]}: {turned.max()}°"
    np.testing.assert_allclose(xy[0], corners[0], atol=1e-5)
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert step.max() <= 1.2 / 24 + 1e-5 and step.min() > 0.02
    assert np.all(np.diff(on) >= 0) and on[-1] == len(a) - 1  # segment after segment, to the last
    assert np.linalg.norm(xy[-1] - corners[-1]) < 1.2 / 24 + 1e-5  # the last frame within a step of the end


def test_only_the_first_spline_is_followed_with_a_warning(clean_bpy):
    ob = B.rig()
    walks = B.five_walks(ob)
    path = B.curve("Path", S_POINTS, "POLY")
    extra = path.data.splines.new("POLY")
    extra.points.add(1)
    extra.points[1].co = (5.0, 5.0, 0.0, 1.0)
    result = bake(ob, B.bumpy(), path, walks, Settings(contacts=B.CONTACTS))
    assert any("has 2 splines" in w and "ignores the other 1" in w for w in result.warnings)
    assert result.report["frames"][0]["position"] == pytest.approx(list(S_POINTS[0][:2]))


def test_cyclic_curve_turns_smoothly_across_its_seam(clean_bpy):
    ob = B.rig()
    walks = B.five_walks(ob)
    ring = [(6 * math.cos(a), 6 * math.sin(a), 0.0) for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)]
    path = B.curve("Ring", ring, "BEZIER")
    path.data.splines[0].use_cyclic_u = True
    result = bake(ob, B.bumpy(), path, walks, Settings(contacts=B.CONTACTS))
    heading = np.unwrap(np.radians([r["heading"] for r in result.report["frames"]]))
    assert np.degrees(heading[-1] - heading[0]) == pytest.approx(360.0, abs=3.0)  # once round
    assert np.degrees(np.abs(np.diff(heading))).max() < 2.0  # no kink where the curve closes


def test_heading_follows_forward_axis(clean_bpy):
    terrain = B.plane()
    ob = B.rig()
    walks = B.five_walks(ob)
    path = B.line(heading_deg=30.0, length=3.0)
    r_neg_y = bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    settings = Settings(contacts=B.CONTACTS, forward_axis="X", speed=1.0, action_name="x")
    r_pos_x = bake(ob, terrain, path, walks, settings)
    yaw_neg_y = baked_track(r_neg_y, ob)[1][0]
    yaw_pos_x = baked_track(r_pos_x, ob)[1][0]
    assert math.degrees(yaw_neg_y) == pytest.approx(30.0 + 90.0, abs=1e-3)
    assert math.degrees(yaw_pos_x) == pytest.approx(30.0, abs=1e-3)
