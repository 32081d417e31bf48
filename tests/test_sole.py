"""The whole sole on the ground (issue 15): every point of it, not only Walker's two contact points,
measured as Blender plays every frame of the bake against the terrain as Blender evaluates it."""

import bpy
import mocap
import numpy as np
import pytest
from evaluate import ground_height

from walker_addon.blender import demo, retarget
from walker_addon.core.feet import sole, toes
from walker_addon.core.rotations import axis_angle_matrix
from walker_addon.pipeline import Settings, bake

UNDER = 0.002  # m: a sole point may be this far under the terrain, no more
ON_GROUND = 0.001  # m: the lower contact point of a planted foot (as tests/test_rigs.py asks)


def _sole(ob):
    """{label: (bone, end)}: each foot's heel corners (Rigify's heel.02 head and tail) or its heel
    point (the demo rig's heel head), the ball (the toe bone's head) and the toe tip."""
    out = {}
    for side in "LR":
        heel = f"heel.02.{side}" if f"heel.02.{side}" in ob.pose.bones else f"heel.{side}"
        ends = ("head", "tail") if heel.startswith("heel.02") else ("head",)
        out.update({f"{heel}:{end}": (heel, end) for end in ends})
        out.update({f"toe.{side}:head": (f"toe.{side}", "head"), f"toe.{side}:tail": (f"toe.{side}", "tail")})
    return out


def _played(ob, terrain, result):
    """(labels, frames, (F, k) heights of the sole's points over the terrain) on every frame of the bake."""
    points = _sole(ob)
    first, last = result.report["summary"]["frame_range"]
    frames = np.arange(first, last + 1)
    heights = np.empty((len(frames), len(points)))
    for i, f in enumerate(frames):
        bpy.context.scene.frame_set(int(f))
        xyz = np.array([ob.matrix_world @ getattr(ob.pose.bones[b], end) for b, end in points.values()])
        heights[i] = xyz[:, 2] - ground_height(terrain, xyz[:, :2])
    return list(points), frames, heights


def _assert_sole_on_or_over(ob, terrain, result):
    labels, frames, heights = _played(ob, terrain, result)
    for k, label in enumerate(labels):
        worst = int(heights[:, k].argmin())
        assert heights[worst, k] > -UNDER, (
            f"{label} {-heights[worst, k] * 1000:.1f} mm under the terrain at frame {frames[worst]} "
            f"({(heights[:, k] < -UNDER).sum()} of {len(frames)} frames)"
        )
    return labels, heights


@pytest.fixture(scope="module")
def metarig():
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    yield retarget.build_demo(bpy.context.scene, "rigify-metarig")
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)


def test_the_metarigs_whole_sole_stays_on_the_demo_course(metarig):
    """Toe-off pivots about the ball (the toe bends up, its tip planted), and a heel corner does not dig
    into a cross slope: heel.02's head and tail, the ball and the tip all stay on or over the ground,
    while the lower contact point of each planted foot stays on it."""
    ob, terrain = metarig["armature"], metarig["terrain"]
    result = bake(ob, terrain, metarig["path"], metarig["walks"], Settings())
    labels, heights = _assert_sole_on_or_over(ob, terrain, result)
    for side in "LR":
        contacts = heights[:, [labels.index(f"heel.02.{side}:head"), labels.index(f"toe.{side}:tail")]]
        planted = contacts.min(axis=1) < 0.01  # the foot on the ground (or meant to be)
        assert np.abs(contacts[planted].min(axis=1)).max() < ON_GROUND


def test_the_metarigs_whole_sole_stays_on_a_bumpy_course(metarig):
    """The same walks over bumps (tests/mocap.py's course), along a curving path: slopes change under
    each foot."""
    ob = metarig["armature"]
    terrain, path = mocap.course()
    result = bake(ob, terrain, path, metarig["walks"], Settings(action_name="metarig_bumps"))
    _assert_sole_on_or_over(ob, terrain, result)


def test_the_demo_rigs_sole_stays_on_the_demo_course(clean_bpy):
    """The demo rig has no heel corners: its heel point, ball and tip."""
    built = demo.build_demo(bpy.context.scene)
    ob, terrain = built["armature"], built["terrain"]
    result = bake(ob, terrain, built["path"], built["walks"], Settings())
    _assert_sole_on_or_over(ob, terrain, result)


def test_a_sunk_heel_corner_is_rolled_up_about_the_heel_toe_line():
    """On arrays: the turn keeps heel and tip where they are and brings the corner up to the ground."""
    heel, tip = np.array([[0.0, 0.0, 0.0]]), np.array([[0.03, -0.2, 0.0]])
    corner = np.array([[0.08, 0.0, -0.009]])
    turn = sole.lift_corner(heel, tip, corner, np.array([0.0]))
    np.testing.assert_allclose(turn[0] @ (tip - heel)[0], (tip - heel)[0], atol=1e-12)
    assert (turn[0] @ (corner - heel)[0])[2] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(sole.lift_corner(heel, tip, corner, np.array([-0.01])), [np.eye(3)])  # not under


def test_a_sunk_ball_is_lifted_by_turning_the_toe_about_its_tip():
    """On arrays: the toe turns about its tip (upward only) until the ball is on the ground."""
    ball, tip = np.array([[0.0, 0.0, -0.017]]), np.array([[0.0, -0.07, 0.0]])
    axis, angle = toes.lift_ball(ball, tip, np.array([0.0]))
    lifted = tip + axis_angle_matrix(axis, angle)[0] @ (ball - tip)[0]
    assert angle[0] > 0 and lifted[0, 2] == pytest.approx(0.0, abs=1e-9)
    assert toes.lift_ball(ball, tip, np.array([-0.02]))[1][0] == 0.0  # over the ground: left as it is
