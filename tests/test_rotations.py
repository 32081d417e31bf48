"""walker_addon.core.rotations (numpy, stacked) against Blender's own mathutils.

mathutils stores single-precision floats, so references from it are good to about 1e-7; inputs are
kept away from the places where an inverse conversion amplifies that (gimbal lock, tiny angles), and
round trips are checked in double precision.
"""

import itertools
import math

import bpy  # noqa: F401  (makes mathutils importable)
import numpy as np
import pytest
from mathutils import Euler, Matrix, Quaternion, Vector

from walker_addon.core import rotations as R

ORDERS = ["".join(p) for p in itertools.permutations("XYZ")]
TOL = 1e-6


def m3(mat):
    return np.array([list(row) for row in mat], dtype=float)


def random_quats(n, seed=0):
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def random_eulers(n, seed=0, limit=math.pi):
    return np.random.default_rng(seed).uniform(-limit, limit, size=(n, 3))


def special_quats():
    """Identity, half turns about axes and diagonals (w = 0), near-half turns, tiny rotations."""
    axes = [
        (1, 0, 0),
        (0, 1, 0),
        (0, 0, 1),
        (1, 1, 0),
        (1, -1, 0),
        (0, 1, -1),
        (-1, 0, 1),
        (1, 1, 1),
        (1, -1, 1),
        (-1, -1, 1),
        (0.3, -0.8, 0.52),
    ]
    out = [(1.0, 0.0, 0.0, 0.0)]
    for ax in axes:
        for angle in (math.pi, math.pi - 1e-3, math.pi + 1e-3, 1e-7, 2.0, -2.5):
            out.append(tuple(Quaternion(Vector(ax).normalized(), angle)))
        axis = np.array(ax, dtype=float) / np.linalg.norm(ax)
        out.append((0.0, *axis))  # an exact half turn, in double precision
    return np.array(out)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_to_matrix_matches_mathutils(order):
    e = np.concatenate(
        [
            random_eulers(200, seed=1),
            [
                [0, 0, 0],
                [math.pi / 2, 0, 0],
                [0, math.pi / 2, 0],
                [0.3, -math.pi / 2, 1.1],
                [math.pi, math.pi, math.pi],
            ],
        ]
    )
    got = R.euler_to_matrix(e, order)
    want = np.array([m3(Euler(tuple(x), order).to_matrix()) for x in e])
    np.testing.assert_allclose(got, want, atol=TOL)


@pytest.mark.parametrize("order", ORDERS)
def test_matrix_to_euler_matches_mathutils_in_the_principal_range(order):
    # Where every angle is under 90° the Euler triple is unique, so both must return the same angles
    # (kept under 69° so that single precision in mathutils is not amplified near gimbal lock).
    e = random_eulers(300, seed=2, limit=1.2)
    mats = R.euler_to_matrix(e, order)
    got = R.matrix_to_euler(mats, order)
    want = np.array([tuple(Matrix(m.tolist()).to_euler(order)) for m in mats])
    np.testing.assert_allclose(got, want, atol=TOL)
    np.testing.assert_allclose(got, e, atol=TOL)


@pytest.mark.parametrize("order", ORDERS)
def test_matrix_to_euler_round_trips_any_rotation(order):
    # Any rotation, gimbal lock included: the angles may differ from mathutils' choice, the rotation not.
    mid = "XYZ".index(order[1])  # gimbal lock: the middle rotation at ±90°
    locked = np.random.default_rng(3).uniform(-math.pi, math.pi, size=(8, 3))
    locked[:, mid] = [math.pi / 2, -math.pi / 2] * 4
    locked[0] = 0
    locked[0, mid] = math.pi / 2
    e = np.concatenate([random_eulers(300, seed=3), locked, [[math.pi, 0, 0], [0, 0, 0]]])
    mats = R.euler_to_matrix(e, order)
    back = R.matrix_to_euler(mats, order)
    np.testing.assert_allclose(R.euler_to_matrix(back, order), mats, atol=TOL)
    via_mathutils = np.array([m3(Euler(tuple(x), order).to_matrix()) for x in back])
    np.testing.assert_allclose(via_mathutils, mats, atol=TOL)


def test_quat_to_matrix_matches_mathutils():
    q = np.concatenate([random_quats(300, seed=4), special_quats()])
    want = np.array([m3(Quaternion(tuple(x)).to_matrix()) for x in q])
    np.testing.assert_allclose(R.quat_to_matrix(q), want, atol=TOL)
    # Unnormalised input is normalised first, as Blender's pose evaluation does.
    np.testing.assert_allclose(R.quat_to_matrix(q * 3.7), want, atol=TOL)
    np.testing.assert_allclose(R.quat_to_matrix(-q), want, atol=TOL)


def test_matrix_to_quat_matches_mathutils():
    q = random_quats(300, seed=5)
    mats = R.quat_to_matrix(q)
    got = R.matrix_to_quat(mats)
    want = np.array([tuple(Matrix(m.tolist()).to_quaternion()) for m in mats])
    # The sign of a quaternion is a choice: Walker's has w >= 0; compare on that hemisphere.
    want *= np.where(want[:, :1] < 0, -1.0, 1.0)
    assert (got[:, 0] >= 0).all()
    np.testing.assert_allclose(got, want, atol=TOL)
    np.testing.assert_allclose(got, q * np.sign(q[:, :1]), atol=TOL)


def test_matrix_to_quat_round_trips_half_turns():
    """Rotations of 180° (w = 0) and near it, about off-axis directions, keep their axis."""
    q = special_quats()
    mats = R.quat_to_matrix(q)  # double precision: exactly orthonormal to 1e-16
    got = R.matrix_to_quat(mats)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=TOL)
    np.testing.assert_allclose(R.quat_to_matrix(got), mats, atol=TOL)
    np.testing.assert_allclose(np.array([m3(Quaternion(tuple(x)).to_matrix()) for x in got]), mats, atol=TOL)


def test_quat_multiply_matches_mathutils():
    a, b = random_quats(200, seed=6), random_quats(200, seed=7) * 1.5  # not only unit quaternions
    want = np.array([tuple(Quaternion(tuple(x)) @ Quaternion(tuple(y))) for x, y in zip(a, b, strict=True)])
    np.testing.assert_allclose(R.quat_multiply(a, b), want, atol=TOL)
    # and it composes rotations as matrices do: R(a b) = R(a) R(b)
    np.testing.assert_allclose(
        R.quat_to_matrix(R.quat_multiply(a, b)), R.quat_to_matrix(a) @ R.quat_to_matrix(b), atol=TOL
    )


def test_axis_angle_to_quat_matches_mathutils():
    rng = np.random.default_rng(8)
    axis = rng.normal(size=(200, 3))
    angle = rng.uniform(-2 * math.pi, 2 * math.pi, size=200)
    aa = np.column_stack([angle, axis * rng.uniform(0.2, 3.0, size=(200, 1))])  # axes need not be unit
    got = R.axis_angle_to_quat(aa)
    # Walker keeps the sign (cos(angle/2), ...) so that angles past 180° land in the other hemisphere;
    # mathutils wraps the angle into ±180° first, so compare its quaternion up to sign, and exactly below 180°.
    want = np.array([tuple(Quaternion(Vector(ax).normalized(), an)) for an, ax in zip(angle, axis, strict=True)])
    sign = np.sign(np.sum(got * want, axis=1))[:, None]
    np.testing.assert_allclose(got, want * sign, atol=TOL)
    below = np.abs(angle) < math.pi - 1e-3
    np.testing.assert_allclose(got[below], want[below], atol=TOL)
    half = angle / 2
    np.testing.assert_allclose(got[:, 0], np.cos(half), atol=TOL)


def test_axis_angle_zero_axis_is_identity():
    # Blender treats a zero axis as no rotation; Walker substitutes the default axis.
    q = R.axis_angle_to_quat(np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]))
    np.testing.assert_allclose(q, [[1, 0, 0, 0], [1, 0, 0, 0]], atol=TOL)


def test_quat_to_axis_angle_matches_mathutils():
    q = random_quats(300, seed=9)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)  # w >= 0: angle in [0, pi], where the result is unique
    q = q[np.linalg.norm(q[:, 1:], axis=1) > 0.2]  # angles over 23°: mathutils' float axis is accurate
    got = R.quat_to_axis_angle(q)
    for (angle, *axis), x in zip(got, q, strict=True):
        want_axis, want_angle = Quaternion(tuple(x)).to_axis_angle()
        assert angle == pytest.approx(want_angle, abs=TOL)
        np.testing.assert_allclose(axis, tuple(want_axis), atol=TOL)


def test_axis_angle_round_trips_keep_the_quaternion_sign():
    # Blending goes quaternion -> axis-angle -> (Blender) quaternion; the sign must survive, w < 0 too.
    q = np.concatenate([random_quats(300, seed=10), special_quats(), -special_quats()])
    aa = R.quat_to_axis_angle(q)
    np.testing.assert_allclose(R.axis_angle_to_quat(aa), q, atol=TOL)
    # mathutils agrees on the rotation (it wraps angles past 180°, so not on the sign)
    via_mathutils = np.array([m3(Quaternion(Vector(a[1:]), a[0]).to_matrix()) for a in aa])
    np.testing.assert_allclose(via_mathutils, R.quat_to_matrix(q), atol=TOL)
    np.testing.assert_allclose(np.linalg.norm(aa[:, 1:], axis=1), 1.0, atol=TOL)
    # identity: zero angle with Blender's default axis (0, 1, 0)
    np.testing.assert_allclose(R.quat_to_axis_angle(np.array([[1.0, 0, 0, 0]])), [[0, 0, 1, 0]], atol=TOL)


def test_axis_angle_from_mathutils_round_trips():
    rng = np.random.default_rng(11)
    axis = rng.normal(size=(100, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(-2 * math.pi, 2 * math.pi, size=100)
    aa = np.column_stack([angle, axis])
    back = R.quat_to_axis_angle(R.axis_angle_to_quat(aa))
    # same rotation (and same quaternion, sign included)
    np.testing.assert_allclose(R.axis_angle_to_quat(back), R.axis_angle_to_quat(aa), atol=TOL)
    want = np.array([m3(Quaternion(Vector(ax), an).to_matrix()) for an, ax in zip(angle, axis, strict=True)])
    np.testing.assert_allclose(R.quat_to_matrix(R.axis_angle_to_quat(back)), want, atol=TOL)


def test_stacked_shapes():
    e = random_eulers(24, seed=12).reshape(2, 3, 4, 3)
    assert R.euler_to_matrix(e, "ZXY").shape == (2, 3, 4, 3, 3)
    assert R.matrix_to_euler(R.euler_to_matrix(e, "ZXY"), "ZXY").shape == (2, 3, 4, 3)
    q = random_quats(24, seed=13).reshape(2, 3, 4, 4)
    assert R.quat_to_matrix(q).shape == (2, 3, 4, 3, 3)
    assert R.matrix_to_quat(R.quat_to_matrix(q)).shape == (2, 3, 4, 4)
    assert R.quat_to_axis_angle(q).shape == (2, 3, 4, 4)
