#!/usr/bin/env python3
"""Procedural generator of Walker's embedded demo content (numpy only).

Writes ``demo_rig.json`` (the armature) and ``demo_walks.json`` (the five base walk cycles) next to
this file.  Run with plain ``python3 presets/make_demo_walks.py``.

How the walks are built
-----------------------
Every walk is an in-place cycle of L = 25 frames (keys at frames 1..26, frame 26 == frame 1).
Per frame (phase s = (f - 1) / 25) we choose, in armature space (Z up, forward -Y, left +X):

* the pelvis position (bob / sway) and orientation (yaw, roll, pitch),
* the world orientation of the trunk, neck, head and arms,
* for each foot a rigid placement on the walk's ground plane: in stance it lies flat on the plane
  and slides backward (+Y) at exactly stride / 25 m per frame; in swing it is lifted along the plane
  normal and pitched (heel-up after toe-off, toe-up before heel strike).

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

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
FPS = 25
L = 25  # cycle length in frames
FRAMES = np.arange(1, L + 2)  # 1..26
STANCE = 0.6  # stance fraction of the cycle
REACH = 0.965  # max hip-ankle distance / (thigh + shin)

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

# Ground planes through the origin, by upward unit normal.
PLANES = {
    "flat": (0.0, 0.0, 1.0),  # z = 0
    "uphill": (0.0, 1.0, 1.0),  # z = -y
    "downhill": (0.0, -1.0, 1.0),  # z = +y
    "cross_left_high": (-1.0, 0.0, 1.0),  # z = x
    "cross_right_high": (1.0, 0.0, 1.0),  # z = -x
}

STYLE = {
    # stride m/cycle, trunk lean (deg, + forward), pelvis pitch, pelvis roll (deg, + = left up),
    # foot lift (m), arm swing (deg), ankle-span centre y (m, relative to the hips), foot half-width,
    # pelvis bob (m)
    "flat": dict(stride=1.4, lean=4.0, pitch=2.0, roll=0.0, lift=0.07, arm=22.0, yc=0.0,
                 width=0.1, bob=0.035),
    "uphill": dict(stride=0.9, lean=20.0, pitch=8.0, roll=0.0, lift=0.09, arm=16.0, yc=-0.10,
                   width=0.1, bob=0.03),
    "downhill": dict(stride=1.0, lean=-12.0, pitch=-4.0, roll=0.0, lift=0.07, arm=14.0, yc=0.08,
                     width=0.1, bob=0.03),
    "cross_left_high": dict(stride=1.2, lean=2.0, pitch=1.0, roll=15.0, lift=0.08, arm=18.0,
                            yc=0.0, width=0.12, bob=0.03),
    "cross_right_high": dict(stride=1.2, lean=2.0, pitch=1.0, roll=-15.0, lift=0.08, arm=18.0,
                             yc=0.0, width=0.12, bob=0.03),
}

LEG_L1 = float(np.linalg.norm(tail("thigh.L") - head("thigh.L")))
LEG_L2 = float(np.linalg.norm(tail("shin.L") - head("shin.L")))


def plane_frame(role):
    """(n, f, l): plane normal (up), forward-in-plane (-Y side), left-in-plane (+X side)."""
    n = unit(np.array(PLANES[role], float))
    fwd = np.array([0.0, -1.0, 0.0])
    f = unit(fwd - n * (fwd @ n))
    left = np.cross(n, f)
    return n, f, left


def plane_rotation(n, f):
    """Rotation taking rest axes to the plane: Z -> n, -Y -> f."""
    yv = -f
    xv = np.cross(yv, n)
    return np.column_stack([xv, yv, n])


def foot_placement(role, side, s, st):
    """Rigid placement of a foot at phase s: (R, c) mapping rest point q to R (q - c_rest) + c."""
    n, f, left = plane_frame(role)
    rp = plane_rotation(n, f)
    sx = 1.0 if side == "L" else -1.0
    heel_r = head(f"heel.{side}")
    toe_r = tail(f"toe.{side}")
    c_rest = 0.5 * (heel_r + toe_r)
    ankle_off = rp @ (head(f"foot.{side}") - c_rest)  # ankle relative to c in stance
    stride = st["stride"]
    span = stride * STANCE
    # phase within this foot's own cycle (heel strike at 0)
    p = (s - (0.0 if side == "L" else 0.5)) % 1.0
    # where c is in stance, by its Y coordinate (ankle span centred at yc)
    y0 = st["yc"] - ankle_off[1] - 0.5 * span  # at heel strike (forward, -Y)
    y1 = y0 + span  # at toe off
    if p <= STANCE:
        y = y0 + stride * p  # exactly stride per cycle, i.e. stride/25 per frame, backward
        lift = 0.0
        pitch = 0.0
    else:
        u = (p - STANCE) / (1.0 - STANCE)
        m = stride * (1.0 - STANCE)  # dy/du at both ends (continuity with stance speed)
        h00, h10 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u
        h01, h11 = -2 * u**3 + 3 * u**2, u**3 - u**2
        y = h00 * y1 + h10 * m + h01 * y0 + h11 * m
        lift = st["lift"] * math.sin(math.pi * u) ** 2
        pitch = 30.0 * D2R * math.sin(2 * math.pi * u) * math.sin(math.pi * u)  # + = toe down
    # lateral position: the ankle at x = +-width in stance
    b_x = sx * st["width"] - ankle_off[0]  # desired c_x
    a = y / f[1]  # along-plane coordinate giving that Y (f[1] < 0)
    b = (b_x - a * f[0]) / left[0]
    c = a * f + b * left + lift * n
    r = rp
    if pitch != 0.0:
        axis = rp @ np.array([1.0, 0.0, 0.0])
        rot = axis_angle(axis, pitch)
        pivot_rest = toe_r if pitch > 0 else heel_r
        pivot = rp @ (pivot_rest - c_rest) + c
        r = rot @ rp
        c = rot @ (c - pivot) + pivot
    return r, c, c_rest


def pelvis(role, s, st, hc):
    """Pelvis world position and rotation delta at phase s, for mean height hc."""
    two_pi = 2 * math.pi
    yaw = -5.0 * D2R * math.cos(two_pi * s)  # left hip forward at left heel strike
    roll = st["roll"] * D2R - 3.0 * D2R * math.cos(two_pi * (s - 0.3))  # + = left side up
    pitch = st["pitch"] * D2R + 1.0 * D2R * math.cos(4 * math.pi * (s - 0.3))
    # rotation about +Y by +a lowers +X, so "left side up" is a negative Y rotation
    rot = rz(yaw) @ ry(-roll) @ rx(pitch)
    pos = np.array([
        0.03 * math.sin(two_pi * (s - 0.05)),  # sway over the stance foot
        0.0,
        hc + st["bob"] * math.cos(4 * math.pi * (s - 0.3)),  # high at mid-stance
    ])
    return pos, rot, yaw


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


def world_pose(role, s, st, hc):
    """Armature-space 4x4 pose matrices of all bones at phase s, plus the worst leg reach."""
    pos, prot, yaw = pelvis(role, s, st, hc)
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

    def place(name, rot_delta):
        parent = BONE[name][1]
        if parent is None:
            h = pos
        else:
            h = (poses[parent] @ REST_INV[parent] @ np.append(REST[name][:3, 3], 1.0))[:3]
        m = np.eye(4)
        m[:3, :3] = rot_delta @ REST[name][:3, :3]
        m[:3, 3] = h
        poses[name] = m

    for name in ("hips", "spine", "chest", "neck", "head"):
        place(name, delta[name])
    for side in ("L", "R"):
        place(f"upper_arm.{side}", delta[f"upper_arm.{side}"])
        place(f"forearm.{side}", delta[f"forearm.{side}"])
    worst = 0.0
    pole = prot @ np.array([0.0, -1.0, 0.0])
    for side in ("L", "R"):
        rf, c, c_rest = foot_placement(role, side, s, st)
        ankle = rf @ (head(f"foot.{side}") - c_rest) + c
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
        fm = np.eye(4)
        fm[:3, :3] = rf @ REST[f"foot.{side}"][:3, :3]
        fm[:3, 3] = (poses[f"shin.{side}"] @ REST_INV[f"shin.{side}"]
                     @ np.append(head(f"foot.{side}"), 1.0))[:3]
        poses[f"foot.{side}"] = fm
        place(f"toe.{side}", rf)
        place(f"heel.{side}", rf)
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


def solve_height(role, st):
    """Highest mean pelvis height keeping every leg within REACH over a fine phase sampling."""
    samples = np.linspace(0.0, 1.0, 200, endpoint=False)

    def worst(hc):
        return max(world_pose(role, s, st, hc)[1] for s in samples)

    lo, hi = 0.3, 1.2
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if worst(mid) > REACH:
            hi = mid
        else:
            lo = mid
    return lo


def make_walk(role):
    st = STYLE[role]
    hc = solve_height(role, st)
    n = L + 1
    loc = np.zeros((n, 3))
    quats = {name: np.zeros((n, 4)) for name in ORDER}
    for i in range(L):
        s = i / L
        poses, _ = world_pose(role, s, st, hc)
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
            channels.append(dict(bone=name, path="rotation_quaternion", index=k,
                                 values=[round(float(v), 6) for v in quats[name][:, k]]))
    for k in range(3):
        channels.insert(4 + k, dict(bone="hips", path="location", index=k,
                                    values=[round(float(v), 6) for v in loc[:, k]]))
    walk = dict(name=f"walk_{role}", frame_start=1, frame_end=L + 1, stride=st["stride"],
                channels=channels)
    return walk, hc


def rig_data():
    bones = []
    for name, parent, h, t in BONES:
        bones.append(dict(name=name, parent=parent, head=[round(v, 6) for v in h],
                          tail=[round(v, 6) for v in t], roll=0.0))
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
        walks[role], hc = make_walk(role)
        print(f"{role:18s} stride {STYLE[role]['stride']:.2f}  mean pelvis height {hc:.3f}")
    with open(os.path.join(HERE, "demo_rig.json"), "w") as fh:
        json.dump(rig_data(), fh, indent=2)
        fh.write("\n")
    with open(os.path.join(HERE, "demo_walks.json"), "w") as fh:
        fh.write(dump_walks(dict(fps=FPS, walks=walks)))
    print("wrote demo_rig.json, demo_walks.json")


if __name__ == "__main__":
    main()
