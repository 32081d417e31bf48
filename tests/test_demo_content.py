"""The embedded demo content, checked by evaluating it with Blender itself."""

import math
import os

import bpy
import numpy as np
import pytest

from walker_addon.blender import actions, demo
from walker_addon.core.gait import DEMO_WALK_NORMALS, WALK_NORMALS
from walker_addon.core.pose import ROLES

NORMALS = dict(zip(ROLES, DEMO_WALK_NORMALS))  # each walk's ground plane, in the demo rig's armature space
STRIDES = {"flat": 1.4, "uphill": 0.7, "downhill": 0.8, "cross_left_high": 1.1, "cross_right_high": 1.1}
ON_PLANE = 0.002
CLEAR = 0.03


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


@pytest.fixture(scope="module")
def walks_data():
    return demo.load_walks_preset()


@pytest.fixture(scope="module")
def sampled():
    """Every walk evaluated by Blender at frames 1..26: contact points, knee angles, chest dir."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    built = demo.build_demo(scene)
    ob = built["armature"]
    out = {}
    for role in ROLES:
        act = built["walks"][role]
        actions.assign(ob, act, actions.object_slot(act, ob))
        rec = {k: [] for k in ("heel_L", "toe_L", "heel_R", "toe_R", "knee_L", "knee_R", "chest", "hips")}
        for f in range(1, 27):
            scene.frame_set(f)
            mw = ob.matrix_world
            pb = ob.pose.bones
            rec["heel_L"].append(np.array(mw @ pb["heel.L"].head))
            rec["toe_L"].append(np.array(mw @ pb["toe.L"].tail))
            rec["heel_R"].append(np.array(mw @ pb["heel.R"].head))
            rec["toe_R"].append(np.array(mw @ pb["toe.R"].tail))
            for s in "LR":
                a = _unit(pb[f"thigh.{s}"].tail - pb[f"thigh.{s}"].head)
                b = _unit(pb[f"shin.{s}"].tail - pb[f"shin.{s}"].head)
                rec[f"knee_{s}"].append(math.degrees(math.acos(np.clip(a @ b, -1, 1))))
            rec["chest"].append(_unit(pb["chest"].tail - pb["chest"].head))
            rec["hips"].append(np.array(mw @ pb["hips"].head))
        out[role] = {k: np.array(v) for k, v in rec.items()}
    out["_built"] = built
    yield out
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)


def _dist(role, pts):
    return pts @ NORMALS[role]


def _stance(role, rec, side, tol=ON_PLANE):
    """Frames (0-based) where the lower contact point of a foot (heel or toe) is on the walk's plane."""
    d = np.minimum(_dist(role, rec[f"heel_{side}"]), _dist(role, rec[f"toe_{side}"]))
    return np.abs(d) <= tol


def _flat(role, rec, side):
    """Frames where both contact points are on the plane (foot flat)."""
    d = np.maximum(np.abs(_dist(role, rec[f"heel_{side}"])), np.abs(_dist(role, rec[f"toe_{side}"])))
    return d <= ON_PLANE


def _strikes(on):
    """0-based frames where contact begins (cyclic over the 25 distinct frames)."""
    on = on[:25]
    return [i for i in range(25) if on[i] and not on[i - 1]]


# ------------------------------------------------------------------------------------ presets
def test_walk_planes_in_the_demo_rigs_frame():
    """The demo rig faces -Y with its left at +X: uphill rises ahead (z = -y), downhill behind (z = y),
    cross_left_high to the left (z = x), cross_right_high to the right (z = -x), all at 45°; the same
    planes as the upright frame's (facing +X, left at +Y), turned by -90° about Z."""
    s = math.sqrt(0.5)
    expected = {
        "flat": (0.0, 0.0, 1.0),
        "uphill": (0.0, s, s),
        "downhill": (0.0, -s, s),
        "cross_left_high": (-s, 0.0, s),
        "cross_right_high": (s, 0.0, s),
    }
    for role in ROLES:
        assert NORMALS[role] == pytest.approx(expected[role], abs=1e-15), role
        assert np.linalg.norm(NORMALS[role]) == pytest.approx(1.0, abs=1e-15)
    x, y, z = WALK_NORMALS.T
    assert np.array_equal(np.column_stack([y, -x, z]), DEMO_WALK_NORMALS)  # to the bit


def test_presets_load_and_format(walks_data):
    rig = demo.load_rig_preset()
    assert rig["forward_axis"] == "-Y"
    assert set(rig["contacts"]) == {"left_heel", "left_toe", "right_heel", "right_toe"}
    bones = {b["name"]: b for b in rig["bones"]}
    for b in rig["bones"]:
        assert b["parent"] is None or b["parent"] in bones
    assert bones["heel.L"]["head"][2] == 0.0 and bones["toe.L"]["tail"][2] == 0.0
    assert bones["heel.R"]["head"][2] == 0.0 and bones["toe.R"]["tail"][2] == 0.0
    assert bones["thigh.L"]["head"][0] > 0 > bones["thigh.R"]["head"][0]
    assert walks_data["fps"] == 25
    assert set(walks_data["walks"]) == set(ROLES)
    for role, w in walks_data["walks"].items():
        assert w["name"] == f"walk_{role}"
        assert (w["frame_start"], w["frame_end"]) == (1, 26)
        assert w["stride"] == pytest.approx(STRIDES[role])
        keys = {(c["bone"], c["path"], c["index"]) for c in w["channels"]}
        assert len(keys) == len(w["channels"])
        assert ("hips", "location", 2) in keys and ("thigh.L", "rotation_quaternion", 0) in keys
    # all walks share one channel set (they are blended channel by channel)
    sets = [{(c["bone"], c["path"], c["index"]) for c in w["channels"]} for w in walks_data["walks"].values()]
    assert all(s == sets[0] for s in sets)


def test_walks_are_cyclic_and_quaternions_continuous(walks_data):
    for role, w in walks_data["walks"].items():
        quats = {}
        for ch in w["channels"]:
            v = ch["values"]
            assert len(v) == 26
            assert v[-1] == v[0], (role, ch["bone"], ch["path"], ch["index"])
            if ch["path"] == "rotation_quaternion":
                quats.setdefault(ch["bone"], [None] * 4)[ch["index"]] = v
        for bone, comps in quats.items():
            q = np.array(comps).T
            assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0), (role, bone)
            assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)


# --------------------------------------------------------------------------------------- rig
def test_rig_built(sampled):
    ob = sampled["_built"]["armature"]
    assert ob.type == "ARMATURE"
    assert all(pb.rotation_mode == "QUATERNION" for pb in ob.pose.bones)
    assert not any(b.use_connect for b in ob.data.bones)
    rig = demo.load_rig_preset()
    assert len(ob.data.bones) == len(rig["bones"])
    for b in rig["bones"]:
        bone = ob.data.bones[b["name"]]
        assert np.allclose(bone.head_local, b["head"], atol=1e-6)
        assert np.allclose(bone.tail_local, b["tail"], atol=1e-6)
        assert (bone.parent.name if bone.parent else None) == b["parent"]
    walks = sampled["_built"]["walks"]
    assert set(walks) == set(ROLES)
    for act in walks.values():
        assert act.use_fake_user and len(act.slots) == 1
        assert act.slots[0].target_id_type == "OBJECT"


# ------------------------------------------------------------------------------------- gait
@pytest.mark.parametrize("role", ROLES)
def test_stance_feet_on_plane_and_sliding(sampled, role):
    """Heel strike -> foot flat -> heel off -> toe off: the lowest contact point stays on the plane
    through stance, both lie on it while the foot is flat, and whatever touches slides back at stride/25."""
    rec = sampled[role]
    speed = STRIDES[role] / 25.0
    for side in "LR":
        on = _stance(role, rec, side)
        n_on = int(on[:25].sum())
        assert 14 <= n_on <= 17, (role, side, n_on)  # stance ~60 % of 25 frames
        flat = _flat(role, rec, side)[:25]
        assert 4 <= int(flat.sum()) <= 8, (role, side, int(flat.sum()))
        assert np.all(on[:25][flat])
        touch = _stance(role, rec, side, 1e-4)
        strike = _strikes(touch)[0]
        n_on = int(touch[:25].sum())
        # at heel strike the heel touches and the toe is up; at the last stance frame the toe touches
        # and the heel is up (the foot rolls about the heel, then about the ball)
        assert abs(_dist(role, rec[f"heel_{side}"][strike])) <= 1e-4
        assert _dist(role, rec[f"toe_{side}"][strike]) >= 0.01, (role, side)
        last = (strike + n_on - 1) % 25
        assert abs(_dist(role, rec[f"toe_{side}"][last])) <= 1e-4
        assert _dist(role, rec[f"heel_{side}"][last]) >= 0.05, (role, side)
        for key in (f"heel_{side}", f"toe_{side}"):
            p = rec[key]
            touch = np.abs(_dist(role, p)) <= 1e-4
            for i in range(25):
                if touch[i] and touch[i + 1]:
                    dy = p[i + 1, 1] - p[i, 1]
                    assert dy == pytest.approx(speed, rel=0.01), (role, key, i + 1)
                    assert abs(p[i + 1, 0] - p[i, 0]) < 1e-4


@pytest.mark.parametrize("role", ROLES)
def test_swing_clears_plane(sampled, role):
    rec = sampled[role]
    for side in "LR":
        on = _stance(role, rec, side)[:25]
        strike = _strikes(on)
        assert len(strike) == 1
        off = [i for i in range(25) if not on[i]]
        # the middle of the swing run (cyclically contiguous frames before the strike)
        swing = [(strike[0] - 1 - k) % 25 for k in range(len(off))]
        mid = swing[len(swing) // 2]
        lowest = min(_dist(role, rec[f"heel_{side}"][mid]), _dist(role, rec[f"toe_{side}"][mid]))
        assert lowest >= CLEAR, (role, side, mid + 1, lowest)
        # and never below the plane
        for key in (f"heel_{side}", f"toe_{side}"):
            assert _dist(role, rec[key]).min() >= -ON_PLANE


@pytest.mark.parametrize("role", ROLES)
def test_swing_foot_high_while_fast(sampled, role):
    """No foot skating in the GMD sense (a foot within 5 cm of the ground moving faster than 0.5 m/s):
    whenever a foot has moved faster than 0.5 m/s relative to the ground since the previous frame, its
    lowest point is more than 5 cm over the walk's plane. The walks are in place, so the ground-relative
    velocity is the foot's own plus the body's (stride / 25 per frame forward, -Y)."""
    rec = sampled[role]
    for side in "LR":
        low = np.minimum(_dist(role, rec[f"heel_{side}"]), _dist(role, rec[f"toe_{side}"]))
        xy = (rec[f"heel_{side}"][:, :2] + rec[f"toe_{side}"][:, :2]) / 2
        rel = np.diff(xy, axis=0) * 25.0 + np.array([0.0, -STRIDES[role]])
        speed = np.linalg.norm(rel, axis=1)  # m/s from frame i to i + 1
        fast = np.flatnonzero(speed > 0.5) + 1
        assert len(fast) >= 5, (role, side)  # the swing itself
        assert low[fast].min() > 0.05, (role, side, [(int(f) + 1, round(float(low[f]), 3)) for f in fast])
        # and the foot is high through the fast part: the highest clearance is 10..14 cm
        assert 0.10 <= low.max() <= 0.14, (role, side, low.max())


def test_contact_frames_agree(sampled):
    strikes = {role: {s: _strikes(_stance(role, sampled[role], s)) for s in "LR"} for role in ROLES}
    for side in "LR":
        frames = [strikes[r][side][0] for r in ROLES]
        assert max(frames) - min(frames) <= 1, (side, strikes)
    left = strikes["flat"]["L"][0]
    right = strikes["flat"]["R"][0]
    assert left == 0  # left heel strike at phase 0 (frame 1)
    assert abs(right - 12.5) <= 1.0  # right heel strike at phase 0.5


def _trunk_pitch(rec):
    d = rec["chest"]
    return float(np.degrees(np.arctan2(-d[:, 1], d[:, 2])).mean())  # + = leaning forward (-Y)


def test_trunk_pitch_order(sampled):
    up, flat, down = (_trunk_pitch(sampled[r]) for r in ("uphill", "flat", "downhill"))
    assert up > flat > down
    assert 15 <= up <= 25 and -16 <= down <= -8
    for r in ("cross_left_high", "cross_right_high"):
        d = sampled[r]["chest"]
        assert np.degrees(np.arcsin(np.abs(d[:, 0]))).max() < 3.0  # trunk upright sideways


def test_flat_walk_is_natural(sampled):
    """Pelvis at a natural height for the 0.86 m leg, the knee nearly straight at heel strike,
    moderately flexed in stance while the heel is down, flexing to about 35-40 degrees by toe off
    (pre-swing) and well flexed in swing."""
    rec = sampled["flat"]
    z = rec["hips"][:25, 2]
    assert 0.89 <= z.mean() <= 0.95 and 0.015 <= np.ptp(z) <= 0.06
    # the left heel strikes on a key (frame 1); the right one at phase 0.5, between keys 13 and 14,
    # where the leg is half a frame from straight: descending (13) or already loading (14)
    assert rec["knee_L"][0] <= 12.0, rec["knee_L"][0]
    assert min(rec["knee_R"][12], rec["knee_R"][13]) <= 25.0, rec["knee_R"][12:14]
    for side in "LR":
        knee = rec[f"knee_{side}"][:25]
        on = _stance("flat", rec, side)[:25]
        heel_down = on & (np.abs(_dist("flat", rec[f"heel_{side}"][:25])) <= ON_PLANE)
        toe_off = [i for i in range(25) if on[i] and not on[(i + 1) % 25]]
        assert len(toe_off) == 1
        assert knee[heel_down].max() <= 35.0
        assert 33.0 <= knee[toe_off[0]] <= 45.0, (side, knee[toe_off[0]])
        assert knee[on].max() <= 45.0
        assert 55.0 <= knee[~on].max() <= 75.0


def test_slope_styles_in_knees(sampled):
    lh, rh = sampled["cross_left_high"], sampled["cross_right_high"]
    assert lh["knee_L"].mean() > lh["knee_R"].mean() + 10
    assert rh["knee_R"].mean() > rh["knee_L"].mean() + 10
    # uphill: the leading (left at its heel strike) leg is more flexed than the trailing one
    up, down = sampled["uphill"], sampled["downhill"]
    assert up["knee_L"][0] > up["knee_R"][0] + 20
    assert down["knee_R"][0] > down["knee_L"][0] + 20  # downhill: the trailing leg


# ----------------------------------------------------------------------------- terrain, path
def _face_slopes(ob):
    me = ob.data
    n = np.empty(3 * len(me.polygons))
    me.polygons.foreach_get("normal", n)
    n = n.reshape(-1, 3)
    return np.degrees(np.arccos(np.clip(np.abs(n[:, 2]), 0, 1))), n


def test_terrain_slopes(sampled):
    ob = sampled["_built"]["terrain"]
    me = ob.data
    co = np.empty(3 * len(me.vertices))
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    assert co[:, 0].min() == pytest.approx(-20) and co[:, 0].max() == pytest.approx(20)
    assert co[:, 1].min() == pytest.approx(-20) and co[:, 1].max() == pytest.approx(20)
    slope, n = _face_slopes(ob)
    assert np.all(n[:, 2] > 0)  # normals up
    assert 35.0 <= slope.max() <= 43.0
    # signed slopes along X and Y both reach about +-35..43
    sx = np.degrees(np.arctan(-n[:, 0] / n[:, 2]))
    sy = np.degrees(np.arctan(-n[:, 1] / n[:, 2]))
    for s in (sx, sy):
        assert s.max() >= 33.0 and s.min() <= -33.0


def test_path_inside_terrain_and_crossing_hills(sampled):
    path = sampled["_built"]["path"]
    assert path.type == "CURVE"
    deps = bpy.context.evaluated_depsgraph_get()
    me = path.evaluated_get(deps).to_mesh()
    pts = np.array([path.matrix_world @ v.co for v in me.vertices])
    path.evaluated_get(deps).to_mesh_clear()
    assert np.abs(pts[:, :2]).max() <= 20.0 - 3.0
    length = np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=1).sum()
    assert 22.0 <= length <= 30.0
    # slopes along and across the path from the analytic terrain
    p2 = demo.path_samples(200)
    _, gx, gy = demo._hill_field(p2[:, 0], p2[:, 1])
    scale = demo.terrain_heights()[2]
    g = np.column_stack([gx, gy]) * scale
    t = np.gradient(p2, axis=0)
    t /= np.linalg.norm(t, axis=1)[:, None]
    left = np.column_stack([-t[:, 1], t[:, 0]])
    along = np.degrees(np.arctan(np.sum(g * t, axis=1)))
    across = np.degrees(np.arctan(np.sum(g * left, axis=1)))
    print(f"path along {along.min():.1f}..{along.max():.1f} across {across.min():.1f}..{across.max():.1f}")
    assert along.max() >= 28 and along.min() <= -28
    assert across.max() >= 28 and across.min() <= -28


def test_demo_survives_save(sampled, tmp_path):
    f = str(tmp_path / "demo.blend")
    bpy.ops.wm.save_as_mainfile(filepath=f, copy=True)
    assert os.path.getsize(f) > 0
    assert bpy.context.scene.render.fps == 25 and bpy.context.scene.frame_start == 1
    assert bpy.context.scene.camera is not None
    assert any(o.type == "LIGHT" for o in bpy.context.scene.objects)
