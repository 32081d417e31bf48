#!/usr/bin/env python3
"""Procedural generator of Walker's embedded demo content (numpy only).

Writes ``demo_rig.json`` (the armature) and ``demo_walks.json`` (the five base walk cycles) into the
repository's ``presets/`` folder.  Run with plain ``python3 scripts/make_demo_walks.py``; it takes the
walks' ground planes from ``walker_addon.core`` (numpy only, no bpy).

How the walks are built
-----------------------
Every walk is an in-place cycle of L = 25 frames (keys at frames 1..26, frame 26 == frame 1).
Per frame (phase s = (f - 1) / 25) we choose, in armature space (Z up, forward -Y, left +X):

* the pelvis position (bob / sway) and orientation (yaw, roll, pitch),
* the world orientation of the trunk, neck, head and arms,
* for each foot a rigid placement on the walk's ground plane: in stance it lies flat on the plane
  and slides backward (+Y) at exactly stride / 25 m per frame; in swing it is raised vertically and
  pitched (heel-up after toe-off, level by mid-swing, toe-up for the landing).  The swing is shaped
  against foot skating as GMD counts it (a foot within 5 cm of the ground moving faster than 0.5 m/s):
  the foot lifts off slowly (relative to the ground) while it rises above 6 cm, moves fast only while
  high (10..13 cm), and brakes to a slow landing before it comes down in the last two frames.

The ankle target follows from the foot placement; an analytic two-bone IK (knee pointing forward)
gives the thigh and shin; the foot rotation follows from its placement.  The pelvis height is
solved so that no leg is ever straighter than REACH of thigh + shin.  Armature-space ("world") pose
matrices are finally converted to Blender pose-bone local values (matrix_basis) with Blender's own
rule  pose = parent_pose @ parent_rest^-1 @ rest @ basis,  the rest matrices coming from Blender's
bone-roll convention (vec_roll_to_mat3, roll = 0).  FK of the written channels therefore reproduces
the targets exactly (up to the 6-decimal rounding).
"""

import json
import math
import os
import sys
from collections import namedtuple

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PRESETS = os.path.join(ROOT, "presets")
sys.path.insert(0, ROOT)
from walker_addon.core.gait import DEMO_WALK_NORMALS  # noqa: E402
from walker_addon.core.pose import ROLES  # noqa: E402

FPS = 25
L = 25  # cycle length in frames
FRAMES = np.arange(1, L + 2)  # 1..26
STANCE = 0.6  # stance fraction of the cycle

# ----------------------------------------------------------------------------------------- rig
BONES = [
    # name, parent, head, tail
    ("hips", None, (0.0, 0.0, 0.95), (0.0, 0.0, 1.05)),
    ("spine", "hips", (0.0, 0.0, 1.05), (0.0, 0.0, 1.25)),
    ("chest", "spine", (0.0, 0.0, 1.25), (0.0, 0.0, 1.45)),
    ("neck", "chest", (0.0, 0.0, 1.45), (0.0, 0.0, 1.55)),
    ("head", "neck", (0.0, 0.0, 1.55), (0.0, 0.0, 1.75)),
]
for side, sx in (("L", 1.0), ("R", -1.0)):
    BONES += [
        (f"upper_arm.{side}", "chest", (0.18 * sx, 0.0, 1.42), (0.18 * sx, 0.0, 1.14)),
        (f"forearm.{side}", f"upper_arm.{side}", (0.18 * sx, 0.0, 1.14), (0.18 * sx, 0.0, 0.88)),
        (f"thigh.{side}", "hips", (0.1 * sx, 0.0, 0.95), (0.1 * sx, 0.0, 0.52)),
        (f"shin.{side}", f"thigh.{side}", (0.1 * sx, 0.0, 0.52), (0.1 * sx, 0.0, 0.09)),
        (f"foot.{side}", f"shin.{side}", (0.1 * sx, 0.0, 0.09), (0.1 * sx, -0.13, 0.02)),
        (f"toe.{side}", f"foot.{side}", (0.1 * sx, -0.13, 0.02), (0.1 * sx, -0.20, 0.0)),
        (f"heel.{side}", f"foot.{side}", (0.1 * sx, 0.06, 0.0), (0.1 * sx, 0.06, 0.04)),
    ]
BONE = {b[0]: b for b in BONES}
ORDER = [b[0] for b in BONES]  # parents before children

CONTACTS = {
    "left_heel": "heel.L:head",
    "left_toe": "toe.L:tail",
    "right_heel": "heel.R:head",
    "right_toe": "toe.R:tail",
}


def vec_roll_to_mat3(nor, roll=0.0):
    """Blender's bone rest orientation (columns = bone X, Y, Z) for a unit Y direction and roll."""
    x, y, z = nor
    theta = 1.0 + y
    theta_alt = x * x + z * z
    m = np.zeros((3, 3))  # m[row, col]
    if theta > 6.1e-3 or theta_alt > (2.5e-4) ** 2:
        if theta <= 6.1e-3:
            theta = theta_alt * 0.5 + theta_alt * theta_alt * 0.125
        # Blender stores column-major bMatrix[col][row]; here m[row, col].
        m[:, 0] = (1 - x * x / theta, -x, -x * z / theta)
        m[:, 1] = (x, y, z)
        m[:, 2] = (-x * z / theta, -z, 1 - z * z / theta)
    else:
        m = np.diag([-1.0, -1.0, 1.0])
    if roll:
        c, s = math.cos(roll), math.sin(roll)
        rm = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]]).T  # rotation about local Y
        m = m @ rm
    return m


def rest_matrix(name):
    _, _, head, tail = BONE[name]
    head = np.array(head, float)
    d = np.array(tail, float) - head
    m = np.eye(4)
    m[:3, :3] = vec_roll_to_mat3(d / np.linalg.norm(d))
    m[:3, 3] = head
    return m


REST = {n: rest_matrix(n) for n in ORDER}
REST_INV = {n: np.linalg.inv(m) for n, m in REST.items()}


def head(name):
    return np.array(BONE[name][2], float)


def tail(name):
    return np.array(BONE[name][3], float)


# ------------------------------------------------------------------------------- small maths
def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def axis_angle(axis, a):
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(a) * k + (1 - math.cos(a)) * (k @ k)


def unit(v):
    return v / np.linalg.norm(v)


def mat_to_quat(m):
    """(w, x, y, z) of a rotation matrix, w >= 0."""
    t = np.trace(m)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def smooth01(u):
    """C1 ramp 0..1 (smoothstep)."""
    u = min(max(u, 0.0), 1.0)
    return u * u * (3 - 2 * u)


# --------------------------------------------------------------------------------- the walks
D2R = math.pi / 180.0

# Ground planes through the origin, by upward unit normal in armature space: flat z = 0, uphill z = -y,
# downhill z = y, cross_left_high z = x, cross_right_high z = -x.
PLANES = dict(zip(ROLES, DEMO_WALK_NORMALS))

# Foot phases, as fractions of the foot's own cycle (its heel strike at 0).
FOOT_FLAT = 0.10  # heel rocker 0 .. FOOT_FLAT: the foot turns down about the heel
HEEL_OFF = 0.30  # foot flat FOOT_FLAT .. HEEL_OFF; then the toe rocker: it turns up about the ball
# STANCE (0.6): toe off; swing STANCE .. 1

STYLE = {
    # stride: m per cycle (horizontal); lean: trunk pitch (deg, + forward); pitch, roll: pelvis (deg,
    # roll + = left side up); strike: foot pitch at heel strike (deg, toe up); push: foot pitch at toe
    # off (deg, heel up); lift: the top clearance of the swing foot's lowest point (m); arm: arm swing (deg);
    # ahead: how far the heel lands ahead of the hip joint (m, horizontal; less puts the centre of mass
    # further back); width: ankle half-width; reach: the straightest a leg gets, as a fraction of
    # thigh + shin; bob, peak: pelvis bob (m) and the phase of its top
    "flat": dict(
        stride=1.4,
        lean=4.0,
        pitch=2.0,
        roll=0.0,
        strike=16.0,
        push=60.0,
        lift=0.13,
        arm=22.0,
        ahead=0.28,
        width=0.1,
        reach=0.998,
        bob=0.025,
        peak=0.31,
    ),
    "uphill": dict(
        stride=0.7,
        lean=20.0,
        pitch=8.0,
        roll=0.0,
        strike=6.0,
        push=30.0,
        lift=0.13,
        arm=16.0,
        ahead=0.40,
        width=0.1,
        reach=0.99,
        bob=0.02,
        peak=0.25,
    ),
    "downhill": dict(
        stride=0.8,
        lean=-12.0,
        pitch=-4.0,
        roll=0.0,
        strike=10.0,
        push=25.0,
        lift=0.13,
        arm=14.0,
        ahead=0.05,
        width=0.1,
        reach=0.99,
        bob=0.02,
        peak=0.25,
    ),
    "cross_left_high": dict(
        stride=1.1,
        lean=2.0,
        pitch=1.0,
        roll=15.0,
        strike=12.0,
        push=40.0,
        lift=0.13,
        arm=18.0,
        ahead=0.22,
        width=0.11,
        reach=0.995,
        bob=0.02,
        peak=0.25,
    ),
    "cross_right_high": dict(
        stride=1.1,
        lean=2.0,
        pitch=1.0,
        roll=-15.0,
        strike=12.0,
        push=40.0,
        lift=0.13,
        arm=18.0,
        ahead=0.22,
        width=0.11,
        reach=0.995,
        bob=0.02,
        peak=0.25,
    ),
}

LEG_L1 = float(np.linalg.norm(tail("thigh.L") - head("thigh.L")))
LEG_L2 = float(np.linalg.norm(tail("shin.L") - head("shin.L")))


def plane_frame(role):
    """(n, f, l): plane normal (up), forward-in-plane (-Y side), left-in-plane (+X side)."""
    n = PLANES[role]
    fwd = np.array([0.0, -1.0, 0.0])
    f = unit(fwd - n * (fwd @ n))
    left = np.cross(n, f)
    return n, f, left


def plane_rotation(n, f):
    """Rotation taking rest axes to the plane: Z -> n, -Y -> f."""
    yv = -f
    xv = np.cross(yv, n)
    return np.column_stack([xv, yv, n])


def on_plane(n, x, y):
    """The point of the plane (through the origin, normal n) above (x, y)."""
    return np.array([x, y, -(n[0] * x + n[1] * y) / n[2]])


def hermite(u, p0, m0, p1, m1):
    h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
    h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
    return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1


def pchip(xk, yk, x, m0=None, m1=None):
    """Monotone piecewise-cubic (Fritsch-Carlson) interpolation of knots (xk, yk) at x; m0, m1 fix the
    end slopes."""
    xk, yk = np.asarray(xk, float), np.asarray(yk, float)
    h = np.diff(xk)
    delta = np.diff(yk) / h
    m = np.zeros(len(xk))
    for k in range(1, len(xk) - 1):
        if delta[k - 1] * delta[k] > 0:
            w1, w2 = 2 * h[k] + h[k - 1], h[k] + 2 * h[k - 1]
            m[k] = (w1 + w2) / (w1 / delta[k - 1] + w2 / delta[k])
    for k, (d0, d1, hh0, hh1) in ((0, (delta[0], delta[1], h[0], h[1])), (-1, (delta[-1], delta[-2], h[-1], h[-2]))):
        e = ((2 * hh0 + hh1) * d0 - hh0 * d1) / (hh0 + hh1)
        m[k] = 0.0 if e * d0 <= 0 else (3 * d0 if d0 * d1 < 0 and abs(e) > 3 * abs(d0) else e)
    if m0 is not None:
        m[0] = m0
    if m1 is not None:
        m[-1] = m1
    i = np.clip(np.searchsorted(xk, x, side="right") - 1, 0, len(xk) - 2)
    u = (x - xk[i]) / h[i]
    return hermite(u, yk[i], m[i] * h[i], yk[i + 1], m[i + 1] * h[i])


# The swing, as fractions u of it (toe off at 0, heel strike at 1).  Speed: the foot's horizontal speed
# relative to the ground (the mean of heel and toe tip), as a shape (normalised to the travel).  It leaves the
# toe-off spot slowly while it lifts, is fast only while high, and brakes to a slow landing (terminal
# swing) over the last two frames of the ten, as it comes down.
SWING_SPEED = ((0.0, 0.0), (0.1, 0.12), (0.2, 1.3), (0.3, 1.9), (0.6, 1.9), (0.72, 0.9), (0.8, 0.08), (1.0, 0.03))
# Clearance: the lowest of heel, ball and toe tip over the walk's ground, as a fraction of st["lift"]:
# up quickly after toe off, high through the fast part, down steeply in the last two frames.
SWING_LIFT = (
    (0.0, 0.0),
    (0.05, 0.25),
    (0.1, 0.48),
    (0.15, 0.65),
    (0.2, 0.76),
    (0.3, 0.9),
    (0.5, 1.0),
    (0.7, 0.98),
    (0.85, 0.88),
    (0.9, 0.62),
    (0.95, 0.3),
    (1.0, 0.0),
)
# Pitch: knots at these swing fractions: toe off; just after it, where the foot has kept turning heel-up
# at this fraction of its toe-off rate; then fractions of the way from the toe-off pitch to the
# heel-strike one; heel strike.
SWING_PITCH = ((0.0, 0.1, 0.4, 0.75, 1.0), (0.4, 0.72, 0.98))
_U = np.linspace(0.0, 1.0, 4001)
_V = pchip(*zip(*SWING_SPEED), _U)
_TRAVEL = np.r_[0.0, np.cumsum(0.5 * (_V[1:] + _V[:-1]) * np.diff(_U))]
_TRAVEL /= _TRAVEL[-1]


def swing_travel(u):
    """Fraction 0..1 of the swing's ground-relative travel done at swing fraction u."""
    return float(np.interp(u, _U, _TRAVEL))


def swing_clearance(u):
    """Fraction of st["lift"] the swing foot's lowest point clears the walk's ground by."""
    return float(pchip(*zip(*SWING_LIFT), np.array([u]))[0])


def stance_pitch(p, st):
    """Foot pitch in stance (rad, + = toe up) and its pivot: 'heel', 'flat' or 'ball'."""
    if p < FOOT_FLAT:
        return st["strike"] * D2R * (1.0 - smooth01(p / FOOT_FLAT)), "heel"
    if p <= HEEL_OFF:
        return 0.0, "flat"
    u = (p - HEEL_OFF) / (STANCE - HEEL_OFF)
    return -st["push"] * D2R * u * u, "ball"


# What a foot's placement is worked out from: the walk's plane (normal n, rotation rp from rest onto
# it), the foot's lateral axis on it, its rest heel, ball and toe tip points, and its heel's x.
Foot = namedtuple("Foot", "n rp axis heel ball tip x_heel")


def foot_geometry(role, side, st):
    n, f, _ = plane_frame(role)
    rp = plane_rotation(n, f)
    sx = 1.0 if side == "L" else -1.0
    x_heel = sx * st["width"] + (head(f"heel.{side}")[0] - head(f"foot.{side}")[0])
    return Foot(
        n, rp, rp @ np.array([1.0, 0.0, 0.0]), head(f"heel.{side}"), head(f"toe.{side}"), tail(f"toe.{side}"), x_heel
    )


def foot_pose(role, side, p, st):
    """Foot at its own phase p: (foot delta rotation, toe delta rotation, posed heel point).

    A rest point q of the foot goes to  D (q - heel_rest) + heel;  one of the toe bone to
    T (q - ball_rest) + ball, ball = D (ball_rest - heel_rest) + heel.
    """
    ft = foot_geometry(role, side, st)
    if p <= STANCE:
        return stance_pose(ft, st, p)[:3]
    return swing_pose(ft, st, (p - STANCE) / (1.0 - STANCE))


def stance_pose(ft, st, q):
    """(foot delta, toe delta, heel point, pitch) at stance phase q: flat on the plane, sliding back
    at the stride per cycle, rocking about its heel, flat, or about its ball (stance_pitch)."""
    a, pivot = stance_pitch(q, st)
    flat_heel = on_plane(ft.n, ft.x_heel, -st["ahead"] + st["stride"] * q)
    d = axis_angle(ft.axis, -a) @ ft.rp
    if pivot == "ball":
        ball = flat_heel + ft.rp @ (ft.ball - ft.heel)
        return d, ft.rp, ball + d @ (ft.heel - ft.ball), a
    return d, d, flat_heel, a


def contact_offsets(ft, d, t):
    """Heel, ball and toe tip relative to the heel, with the foot turned by d and the toe by t."""
    return [np.zeros(3), d @ (ft.ball - ft.heel), d @ (ft.ball - ft.heel) + t @ (ft.tip - ft.ball)]


def swing_pitch(ft, st, u):
    """Foot pitch at swing fraction u: a Hermite curve matching stance at both ends.  The foot keeps
    turning heel-up for a moment after toe off, swings level by mid-swing and is turned toe-up, ready
    to land, for the descent."""
    eps = 1e-4
    span = 1.0 - STANCE
    a0, a0m = stance_pose(ft, st, STANCE)[3], stance_pose(ft, st, STANCE - eps)[3]
    a1, a1p = stance_pose(ft, st, 0.0)[3], stance_pose(ft, st, eps)[3]
    da0, da1 = (a0 - a0m) / eps * span, (a1p - a1) / eps * span
    k = SWING_PITCH
    return float(
        pchip(
            k[0],
            [a0, a0 + k[1][0] * da0 * k[0][1], a0 + k[1][1] * (a1 - a0), a0 + k[1][2] * (a1 - a0), a1],
            np.array([u]),
            da0,
            da1,
        )[0]
    )


def swing_pose(ft, st, u):
    """(foot delta, toe delta, heel point) at swing fraction u.  The mean of heel and toe tip moves
    horizontally, relative to the ground, along the straight line from where it left to where it
    lands, on the SWING_SPEED profile; the foot is raised vertically (no horizontal motion from it,
    on any slope) until its lowest point clears the plane by the SWING_LIFT profile."""
    span = 1.0 - STANCE
    d0, t0, h0, a0 = stance_pose(ft, st, STANCE)
    d1, t1, h1, _ = stance_pose(ft, st, 0.0)
    a = swing_pitch(ft, st, u)
    bend = -a0 * (1.0 - smooth01(u / 0.6))  # the toe's bend against the foot, flat on the plane at toe off
    d = axis_angle(ft.axis, -a) @ ft.rp
    t = axis_angle(ft.axis, -(a + bend)) @ ft.rp
    m0 = h0 + 0.5 * contact_offsets(ft, d0, t0)[2]  # heel-toe mean at toe off ...
    m1 = h1 + 0.5 * contact_offsets(ft, d1, t1)[2]  # ... and at heel strike
    ground = np.array([0.0, st["stride"] * span, 0.0])  # the ground's motion over the swing (in place)
    r0, r1 = m0, m1 - ground
    mean = r0 + (r1 - r0) * swing_travel(u) + ground * u
    offs = contact_offsets(ft, d, t)
    xy = mean - 0.5 * offs[2]
    base = on_plane(ft.n, xy[0], xy[1])
    lowest = min(o @ ft.n for o in offs)
    clear = st["lift"] * swing_clearance(u)
    return d, t, base + np.array([0.0, 0.0, (clear - lowest) / ft.n[2]])


def pelvis_rotation(st, s):
    """Pelvis world rotation delta and yaw at phase s."""
    two_pi = 2 * math.pi
    yaw = -5.0 * D2R * math.cos(two_pi * s)  # left hip forward at left heel strike
    roll = st["roll"] * D2R - 3.0 * D2R * math.cos(two_pi * (s - 0.3))  # + = left side up
    pitch = st["pitch"] * D2R + 1.0 * D2R * math.cos(4 * math.pi * (s - 0.3))
    # rotation about +Y by +a lowers +X, so "left side up" is a negative Y rotation
    return rz(yaw) @ ry(-roll) @ rx(pitch), yaw


def sway(s):
    return 0.03 * math.sin(2 * math.pi * (s - 0.05))  # over the stance foot


def feet(role, s, st):
    """{side: (foot delta, toe delta, heel point)} at cycle phase s."""
    return {side: foot_pose(role, side, (s - (0.0 if side == "L" else 0.5)) % 1.0, st) for side in "LR"}


def ankle_of(side, placement):
    d, _, heel = placement
    return d @ (head(f"foot.{side}") - head(f"heel.{side}")) + heel


def max_height(role, s, st):
    """The highest pelvis (hips head) z at phase s with both legs within `reach`."""
    prot, _ = pelvis_rotation(st, s)
    limit = st["reach"] * (LEG_L1 + LEG_L2)
    zmax = np.inf
    for side, placement in feet(role, s, st).items():
        ankle = ankle_of(side, placement)
        off = prot @ (head(f"thigh.{side}") - head("hips"))
        hx, hy = sway(s) + off[0] - ankle[0], off[1] - ankle[1]
        zmax = min(zmax, ankle[2] - off[2] + math.sqrt(limit**2 - hx * hx - hy * hy))
    return zmax


def pelvis_heights(role, st, samples=200):
    """Pelvis height over the cycle as Fourier coefficients (k = 0..2): a mean height and a bob of
    st['bob'] m, highest at mid-stance, with the mean the highest keeping every leg within `reach`."""
    s = np.arange(samples) / samples
    zmax = np.array([max_height(role, x, st) for x in s])
    bob = st["bob"] * np.cos(4 * math.pi * (s - st["peak"]))
    mean = float((zmax - bob).min())
    return np.array([mean, 0.0, 0.5 * st["bob"] * np.exp(-4j * math.pi * st["peak"])])


def pelvis_height(coef, s):
    k = np.arange(len(coef))
    w = np.where(k == 0, 1.0, 2.0)
    return float(np.real(np.sum(w * coef * np.exp(2j * math.pi * k * s))))


def leg_ik(hip, ankle, pole):
    """Knee position and the hinge axis of an analytic two-bone IK."""
    d_vec = ankle - hip
    d = float(np.linalg.norm(d_vec))
    u = d_vec / d
    w = unit(pole - u * (pole @ u))
    d_c = min(d, (LEG_L1 + LEG_L2) * 0.99999)
    cos_a = (LEG_L1**2 + d_c**2 - LEG_L2**2) / (2 * LEG_L1 * d_c)
    alpha = math.acos(max(-1.0, min(1.0, cos_a)))
    knee = hip + LEG_L1 * (math.cos(alpha) * u + math.sin(alpha) * w)
    hinge = unit(np.cross(w, u))
    return knee, hinge, d / (LEG_L1 + LEG_L2)


def world_pose(role, s, st, coef):
    """Armature-space 4x4 pose matrices of all bones at phase s, plus the worst leg reach."""
    prot, yaw = pelvis_rotation(st, s)
    pos = np.array([sway(s), 0.0, pelvis_height(coef, s)])
    lean = st["lean"] * D2R
    delta = {
        "hips": prot,
        "spine": rz(-0.3 * yaw) @ rx(0.55 * lean),
        "chest": rz(-0.8 * yaw) @ rx(lean),
        "neck": rz(-0.5 * yaw) @ rx(0.6 * lean),
        "head": rz(-0.2 * yaw) @ rx(0.3 * lean),
    }
    arm = st["arm"] * D2R
    for side, sgn in (("L", 1.0), ("R", -1.0)):
        # + X rotation swings a hanging arm backward; the left arm is back at left heel strike
        th = sgn * arm * math.cos(2 * math.pi * s) + 0.35 * lean
        bend = -(12.0 + 8.0 * (1 - sgn * math.cos(2 * math.pi * s)) / 2) * D2R
        out = ry(sgn * -4.0 * D2R)  # slightly away from the body
        delta[f"upper_arm.{side}"] = rz(-0.8 * yaw) @ rx(th) @ out
        delta[f"forearm.{side}"] = rz(-0.8 * yaw) @ rx(th + bend) @ out
    poses = {}

    def place(name, rot_delta, h=None):
        parent = BONE[name][1]
        if h is None:
            h = (poses[parent] @ REST_INV[parent] @ np.append(REST[name][:3, 3], 1.0))[:3]
        m = np.eye(4)
        m[:3, :3] = rot_delta @ REST[name][:3, :3]
        m[:3, 3] = h
        poses[name] = m

    place("hips", delta["hips"], pos)
    for name in ("spine", "chest", "neck", "head"):
        place(name, delta[name])
    for side in ("L", "R"):
        place(f"upper_arm.{side}", delta[f"upper_arm.{side}"])
        place(f"forearm.{side}", delta[f"forearm.{side}"])
    worst = 0.0
    pole = prot @ np.array([0.0, -1.0, 0.0])
    for side, (d, t, heel) in feet(role, s, st).items():
        ankle = ankle_of(side, (d, t, heel))
        hip = (poses["hips"] @ REST_INV["hips"] @ np.append(head(f"thigh.{side}"), 1.0))[:3]
        knee, hinge, ratio = leg_ik(hip, ankle, pole)
        worst = max(worst, ratio)
        ty = unit(knee - hip)
        sy = unit(ankle - knee)
        for name, y_axis, h in ((f"thigh.{side}", ty, hip), (f"shin.{side}", sy, knee)):
            m = np.eye(4)
            m[:3, :3] = np.column_stack([hinge, y_axis, np.cross(hinge, y_axis)])
            m[:3, 3] = h
            poses[name] = m
        place(f"foot.{side}", d, ankle)
        place(f"heel.{side}", d)
        place(f"toe.{side}", t)
    return poses, worst


def local_values(poses):
    """matrix_basis of every bone from armature-space pose matrices."""
    out = {}
    for name in ORDER:
        parent = BONE[name][1]
        if parent is None:
            basis = REST_INV[name] @ poses[name]
        else:
            rel = REST_INV[parent] @ REST[name]
            basis = np.linalg.inv(rel) @ np.linalg.inv(poses[parent]) @ poses[name]
        out[name] = (basis[:3, 3].copy(), mat_to_quat(basis[:3, :3]))
    return out


def make_walk(role):
    st = STYLE[role]
    coef = pelvis_heights(role, st)
    n = L + 1
    loc = np.zeros((n, 3))
    quats = {name: np.zeros((n, 4)) for name in ORDER}
    for i in range(L):
        s = i / L
        poses, _ = world_pose(role, s, st, coef)
        vals = local_values(poses)
        loc[i] = vals["hips"][0]
        for name in ORDER:
            q = vals[name][1]
            if i and q @ quats[name][i - 1] < 0:
                q = -q
            quats[name][i] = q
    loc[L] = loc[0]
    for name in ORDER:
        quats[name][L] = quats[name][0]
        q = quats[name]
        assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0), (role, name)
    channels = []
    for name in ORDER:
        for k in range(4):
            channels.append(
                dict(
                    bone=name,
                    path="rotation_quaternion",
                    index=k,
                    values=[round(float(v), 6) for v in quats[name][:, k]],
                )
            )
    for k in range(3):
        channels.insert(
            4 + k, dict(bone="hips", path="location", index=k, values=[round(float(v), 6) for v in loc[:, k]])
        )
    walk = dict(name=f"walk_{role}", frame_start=1, frame_end=L + 1, stride=st["stride"], channels=channels)
    return walk, coef


def rig_data():
    bones = []
    for name, parent, h, t in BONES:
        bones.append(
            dict(name=name, parent=parent, head=[round(v, 6) for v in h], tail=[round(v, 6) for v in t], roll=0.0)
        )
    return dict(name="Walker", forward_axis="-Y", contacts=CONTACTS, bones=bones)


def dump_walks(data):
    """JSON with one channel per line."""
    lines = ["{", f'  "fps": {data["fps"]},', '  "walks": {']
    roles = list(data["walks"])
    for ri, role in enumerate(roles):
        w = data["walks"][role]
        lines.append(f'    "{role}": {{')
        for key in ("name", "frame_start", "frame_end", "stride"):
            lines.append(f'      "{key}": {json.dumps(w[key])},')
        lines.append('      "channels": [')
        for ci, ch in enumerate(w["channels"]):
            sep = "," if ci < len(w["channels"]) - 1 else ""
            lines.append("        " + json.dumps(ch) + sep)
        lines.append("      ]")
        lines.append("    }" + ("," if ri < len(roles) - 1 else ""))
    lines += ["  }", "}"]
    return "\n".join(lines) + "\n"


def main():
    walks = {}
    for role in PLANES:
        walks[role], coef = make_walk(role)
        print(f"{role:18s} stride {STYLE[role]['stride']:.2f}  mean pelvis height {coef[0].real:.3f}")
    with open(os.path.join(PRESETS, "demo_rig.json"), "w") as fh:
        json.dump(rig_data(), fh, indent=2)
        fh.write("\n")
    with open(os.path.join(PRESETS, "demo_walks.json"), "w") as fh:
        fh.write(dump_walks(dict(fps=FPS, walks=walks)))
    print("wrote demo_rig.json, demo_walks.json")


if __name__ == "__main__":
    main()
