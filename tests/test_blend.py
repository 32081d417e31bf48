"""The five-walk blend of docs/method.md, checked on real baked Actions.

Three oracles:
  * the formulas of docs/method.md (eq. 2-3, quaternion and axis-angle rules, phase rule), computed here
    independently from the base walks' own F-curves;
  * the documented rule for channels a walk does not key (walker_addon.core.pose.blend);
  * Blender's own NLA: flat, cross-slope and uphill/downhill strips in Replace mode, influence w_lr
    and w_fb, evaluated by the depsgraph on a second armature.
"""

import math

import bpy
import builders
import numpy as np
import pytest
from mathutils import Matrix, Vector

from walker_addon.blender import actions
from walker_addon.core.pose import ROLES
from walker_addon.pipeline import Settings, bake

FLAT, UPHILL, DOWNHILL, LEFT_HIGH, RIGHT_HIGH = ROLES
ALL = set(ROLES)
TOL = 1e-6  # baked value vs formula (the Action stores float32)
NLA_TOL = 1e-4  # matrix_basis vs Blender's NLA
WIDTH = {"location": 3, "scale": 3, "rotation_euler": 3, "rotation_quaternion": 4, "rotation_axis_angle": 4}
DEFAULT = {
    "location": (0, 0, 0),
    "scale": (1, 1, 1),
    "rotation_euler": (0, 0, 0),
    "rotation_quaternion": (1, 0, 0, 0),
    "rotation_axis_angle": (0, 0, 1, 0),
}

# Extra bones: (name, rotation mode, {prop: roles that key it}, variant). "neg" keys the same rotations
# as its twin but with every non-flat walk's quaternion in the opposite hemisphere.
FULL = [
    ("e_xyz", "XYZ", {"rotation_euler": ALL}, ""),
    ("e_zxy", "ZXY", {"rotation_euler": ALL}, ""),
    ("quat", "QUATERNION", {"rotation_quaternion": ALL}, ""),
    ("quat_neg", "QUATERNION", {"rotation_quaternion": ALL}, "neg"),
    ("aa", "AXIS_ANGLE", {"rotation_axis_angle": ALL}, ""),
    ("aa_neg", "AXIS_ANGLE", {"rotation_axis_angle": ALL}, "neg"),
    ("loc_scale", "YXZ", {"location": ALL, "scale": ALL}, ""),
]
# Channels some walks do not key (for a terrain with θ > 0, φ < 0: uphill and right_high are used).
PARTIAL = [
    ("no_uphill", "XYZ", {"rotation_euler": ALL - {UPHILL}, "location": ALL - {UPHILL}}, ""),
    ("no_cross", "XYZ", {"rotation_euler": ALL - {LEFT_HIGH, RIGHT_HIGH}, "scale": ALL - {RIGHT_HIGH}}, ""),
    ("no_flat", "XYZ", {"location": {UPHILL, RIGHT_HIGH}, "scale": {UPHILL}, "rotation_euler": {RIGHT_HIGH}}, ""),
    ("no_flat_q", "QUATERNION", {"rotation_quaternion": {UPHILL, RIGHT_HIGH}}, ""),
    ("only_flat_q", "QUATERNION", {"rotation_quaternion": {FLAT}}, ""),
]
EXTRA = FULL + PARTIAL
NEG = {"quat_neg": "quat", "aa_neg": "aa"}


# ---------------------------------------------------------------------------------------------- scene


def slope_plane(theta_deg, phi_deg, name="Slope"):
    """A plane on which a walker heading +X sees slope θ along and φ across (docs/method.md eq. 4-6).

    Its basis is (v̂, l̂, n): v̂ the uphill-positive tangent over +X, l̂ the left tangent, n = v̂ × l̂.
    """
    th, ph = math.radians(theta_deg), math.radians(phi_deg)
    v = Vector((math.cos(th), 0.0, math.sin(th)))
    lx = -math.sin(ph) * math.tan(th)  # l̂ ⊥ v̂ with l̂_z = sin φ
    left = Vector((lx, math.sqrt(1 - lx * lx - math.sin(ph) ** 2), math.sin(ph)))
    n = v.cross(left)
    m = Matrix((v, left, n)).transposed().to_4x4()
    return builders.plane(name, matrix=m)


def keyed_value(role_index, kind, phase, rng_vals, variant):
    """(len(phase), width) values of one channel of one walk: smooth, periodic in the cycle."""
    k = role_index
    wave = np.sin(2 * math.pi * phase + 0.7 * k)[:, None]
    if kind in ("rotation_euler", "location"):
        amp = 0.25 if kind == "rotation_euler" else 0.1
        return rng_vals["base"][k] + amp * wave * rng_vals["amp"][k]
    if kind == "scale":
        return 1 + 0.3 * rng_vals["base"][k] + 0.1 * wave * rng_vals["amp"][k]
    # rotations: angle 0.3..1.0 rad about a per-walk axis, all within one hemisphere of each other
    axis = rng_vals["axis"][k]
    angle = rng_vals["angle"][k] + 0.2 * wave[:, 0]
    q = np.column_stack([np.cos(angle / 2), np.sin(angle / 2)[:, None] * axis])
    flip = variant == "neg" and k != 0
    if kind == "rotation_quaternion":
        return -q if flip else q
    if flip:  # the same rotation as (angle, axis), but its quaternion is -q
        return np.column_stack([2 * math.pi - angle, np.tile(-axis, (len(phase), 1))])
    return np.column_stack([angle, np.tile(axis, (len(phase), 1))])


def add_bones(ob):
    """The EXTRA bones, children of the chest, in their rotation modes."""
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    chest = ob.data.edit_bones["chest"]
    for i, (name, *_rest) in enumerate(EXTRA):
        eb = ob.data.edit_bones.new(name)
        eb.head, eb.tail = (0.05 * i, 0.0, 1.5), (0.05 * i, 0.0, 1.6)
        eb.parent = chest
    bpy.ops.object.mode_set(mode="OBJECT")
    for name, mode, _props, _variant in EXTRA:
        ob.pose.bones[name].rotation_mode = mode


def key_extra(walks):
    """Key the EXTRA bones' channels into the five walks (each over its own frame range)."""
    for name, _mode, props, variant in EXTRA:
        for prop, roles in props.items():
            seed_name = NEG.get(name, name)  # a "neg" bone keys its twin's rotations
            rng = np.random.default_rng([ord(c) for c in seed_name + prop])
            axis = rng.normal(size=(5, 3))
            vals = {
                "base": rng.uniform(-0.6, 0.6, (5, 3)),
                "amp": rng.uniform(0.5, 1.0, (5, 3)),
                "axis": axis / np.linalg.norm(axis, axis=1, keepdims=True),
                "angle": rng.uniform(0.3, 0.8, 5),
            }
            for k, role in enumerate(ROLES):
                if role not in roles:
                    continue
                action = walks[role]
                fs, fe = (int(round(x)) for x in action.frame_range)
                frames = np.arange(fs, fe + 1, dtype=float)
                values = keyed_value(k, prop, (frames - fs) / (fe - fs), vals, variant)
                bag = actions.channelbag(action, action.slots[0])
                for i in range(WIDTH[prop]):
                    actions.write_fcurve(bag, f'pose.bones["{name}"].{prop}', i, frames, values[:, i], name)


def scene_bake(theta_deg, phi_deg, lengths=(24,) * 5, frame_start=None, length=4.0, edit=None):
    """Rig with the EXTRA bones, five keyed walks, a constant-slope plane, a path along +X; baked.

    `edit(walks)` may change the walks before the bake.
    """
    ob = builders.rig()
    add_bones(ob)
    walks = builders.five_walks(ob, lengths=lengths)
    key_extra(walks)
    if edit:
        edit(walks)
    terrain = slope_plane(theta_deg, phi_deg)
    path = builders.line(length=length)
    result = bake(ob, terrain, path, walks, Settings(contacts=builders.CONTACTS, frame_start=frame_start))
    return ob, walks, result


# ---------------------------------------------------------------------------------------------- oracle


def curve(action, bone, prop, index):
    bag = actions.channelbag(action, action.slots[0])
    return bag.fcurves.find(f'pose.bones["{bone}"].{prop}', index=index)


def walk_value(action, bone, prop, phase):
    """A walk's channel at `phase` of its own cycle (docs/method.md's phase rule), or None if not keyed."""
    fs, fe = action.frame_range
    t = fs + phase * (fe - fs)
    fcs = [curve(action, bone, prop, i) for i in range(WIDTH[prop])]
    if all(fc is None for fc in fcs):
        return None
    # a group keyed in part takes the default for its missing components (pose.Layout.assemble)
    return np.array([fc.evaluate(t) if fc else DEFAULT[prop][i] for i, fc in enumerate(fcs)])


def aa_to_quat(aa):
    angle, axis = aa[0], np.asarray(aa[1:]) / np.linalg.norm(aa[1:])
    return np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis]


def expected(walks, bone, prop, phase, theta, phi):
    """docs/method.md eq. 2-3 for one channel at one frame; quaternions hemisphere-aligned to the flat walk."""
    w_fb, w_lr = min(abs(math.tan(theta)), 1.0), min(abs(math.tan(phi)), 1.0)
    side = LEFT_HIGH if phi >= 0 else RIGHT_HIGH
    along = UPHILL if theta >= 0 else DOWNHILL
    vals = {r: walk_value(walks[r], bone, prop, phase) for r in (FLAT, side, along)}
    if vals[FLAT] is None:  # a channel the flat walk lacks starts from the default value
        vals[FLAT] = np.array(DEFAULT[prop], dtype=float)
    rot = prop in ("rotation_quaternion", "rotation_axis_angle")
    if prop == "rotation_axis_angle":
        vals = {r: None if v is None else aa_to_quat(v) for r, v in vals.items()}
    if rot:
        vals = {r: None if v is None else (v if v @ vals[FLAT] >= 0 else -v) for r, v in vals.items()}
    # a walk that does not key the channel leaves it to the walks below (weight 0)
    wl = w_lr if vals[side] is not None else 0.0
    wf = w_fb if vals[along] is not None else 0.0
    a_lr = (vals[side] if wl else 0) * wl + vals[FLAT] * (1 - wl)
    a = (vals[along] if wf else 0) * wf + a_lr * (1 - wf)
    return a / np.linalg.norm(a) if rot else a


def baked(result, bone, prop, frame):
    action = result.action
    bag = actions.channelbag(action, action.slots[0])
    fcs = [bag.fcurves.find(f'pose.bones["{bone}"].{prop}', index=i) for i in range(WIDTH[prop])]
    assert all(fcs), f"bake wrote no {prop} for {bone}"
    return np.array([fc.evaluate(frame) for fc in fcs])


def check_against_formula(walks, result, bones, theta_deg, phi_deg, frame_start=1):
    rows = result.report["frames"]
    L = walks[FLAT].frame_range[1] - walks[FLAT].frame_range[0]
    theta, phi = math.radians(theta_deg), math.radians(phi_deg)
    checked = 0
    for row in rows:
        f = row["frame"]
        phase = ((f - frame_start) % L) / L
        for name, _mode, props, _variant in EXTRA:
            if name not in bones:
                continue
            for prop in props:
                got = baked(result, name, prop, f)
                want = expected(walks, name, prop, phase, theta, phi)
                if prop == "rotation_axis_angle":  # compare the quaternion it encodes, sign included
                    got = aa_to_quat(got)
                elif prop == "rotation_quaternion":
                    assert np.linalg.norm(got) == pytest.approx(1.0, abs=TOL)
                np.testing.assert_allclose(got, want, atol=TOL, err_msg=f"{name}.{prop} at frame {f}")
                checked += 1
    return checked


def check_report_slopes(result, theta_deg, phi_deg):
    rows = result.report["frames"]
    assert len(rows) > 48, "the bake should run at least two cycles"
    for row in rows:
        assert row["theta"] == pytest.approx(theta_deg, abs=2e-4)
        assert row["phi"] == pytest.approx(phi_deg, abs=2e-4)
        assert row["w_fb"] == pytest.approx(min(abs(math.tan(math.radians(row["theta"]))), 1), abs=2e-5)
        assert row["w_lr"] == pytest.approx(min(abs(math.tan(math.radians(row["phi"]))), 1), abs=2e-5)


SLOPES = [(20.0, -15.0), (-25.0, 10.0), (0.0, 0.0), (50.0, -30.0)]


# ---------------------------------------------------------------------------------------------- a. formulas


@pytest.mark.parametrize("theta_deg, phi_deg", SLOPES)
def test_every_channel_kind_follows_the_formulas(clean_bpy, theta_deg, phi_deg):
    ob, walks, result = scene_bake(theta_deg, phi_deg)
    check_report_slopes(result, theta_deg, phi_deg)
    n = check_against_formula(walks, result, {b[0] for b in FULL}, theta_deg, phi_deg)
    assert n == len(result.report["frames"]) * sum(len(b[2]) for b in FULL)


@pytest.mark.parametrize("theta_deg, phi_deg", [(20.0, -15.0), (-25.0, 10.0)])
def test_opposite_hemisphere_inputs_blend_as_aligned_ones(clean_bpy, theta_deg, phi_deg):
    """quat_neg / aa_neg key -q in every non-flat walk: the bake must equal the aligned twin's."""
    ob, walks, result = scene_bake(theta_deg, phi_deg)
    # the inputs really are in opposite hemispheres
    q_flat = walk_value(walks[FLAT], "quat_neg", "rotation_quaternion", 0.25)
    q_up = walk_value(walks[UPHILL if theta_deg >= 0 else DOWNHILL], "quat_neg", "rotation_quaternion", 0.25)
    assert q_flat @ q_up < -0.3
    for row in result.report["frames"]:
        f = row["frame"]
        np.testing.assert_allclose(
            baked(result, "quat_neg", "rotation_quaternion", f),
            baked(result, "quat", "rotation_quaternion", f),
            atol=TOL,
        )
        np.testing.assert_allclose(
            aa_to_quat(baked(result, "aa_neg", "rotation_axis_angle", f)),
            aa_to_quat(baked(result, "aa", "rotation_axis_angle", f)),
            atol=TOL,
        )


def test_phase_rule_with_different_cycle_lengths(clean_bpy):
    """Flat 24 frames, the others 30, 20, 28, 18: each sampled at the same phase fraction of its range."""
    lengths = (24, 30, 20, 28, 18)
    ob, walks, result = scene_bake(20.0, -15.0, lengths=lengths, frame_start=7)
    assert result.report["frames"][0]["frame"] == 7
    check_against_formula(walks, result, {b[0] for b in FULL}, 20.0, -15.0, frame_start=7)
    # spelled out for one channel: frame f plays frame fs + ((f - f0) mod L) / L * (fe - fs) of a walk
    fc = curve(walks[UPHILL], "e_xyz", "rotation_euler", 0)
    flat = curve(walks[FLAT], "e_xyz", "rotation_euler", 0)
    side = curve(walks[RIGHT_HIGH], "e_xyz", "rotation_euler", 0)
    w_fb, w_lr = math.tan(math.radians(20)), math.tan(math.radians(15))
    for f in (7, 19, 30, 31, 43, 55, 60):
        p = ((f - 7) % 24) / 24
        a_lr = side.evaluate(1 + p * 18) * w_lr + flat.evaluate(1 + p * 24) * (1 - w_lr)
        want = fc.evaluate(1 + p * 30) * w_fb + a_lr * (1 - w_fb)
        assert baked(result, "e_xyz", "rotation_euler", f)[0] == pytest.approx(want, abs=TOL)


# ---------------------------------------------------------------------------------------------- b. missing channels


@pytest.mark.parametrize("theta_deg, phi_deg", [(20.0, -15.0), (-25.0, 10.0)])
def test_missing_channels(clean_bpy, theta_deg, phi_deg):
    """A walk that does not key a channel leaves it to the walks below; the flat walk's gap is the default."""
    ob, walks, result = scene_bake(theta_deg, phi_deg)
    check_against_formula(walks, result, {b[0] for b in PARTIAL}, theta_deg, phi_deg)
    if theta_deg < 0:
        return
    # Spelled out on the first frame (phase 0) for θ > 0, φ < 0 (uphill and right_high in play):
    w_fb, w_lr = math.tan(math.radians(theta_deg)), math.tan(math.radians(-phi_deg))

    def v(role, bone, prop):
        return walk_value(walks[role], bone, prop, 0.0)

    f = result.report["frames"][0]["frame"]
    # uphill lacks it: A = A_lr, not A_lr (1 - w_fb) + default · w_fb
    a_lr = v(RIGHT_HIGH, "no_uphill", "location") * w_lr + v(FLAT, "no_uphill", "location") * (1 - w_lr)
    np.testing.assert_allclose(baked(result, "no_uphill", "location", f), a_lr, atol=TOL)
    # the cross walks lack it: A_lr = flat
    want = v(UPHILL, "no_cross", "rotation_euler") * w_fb + v(FLAT, "no_cross", "rotation_euler") * (1 - w_fb)
    np.testing.assert_allclose(baked(result, "no_cross", "rotation_euler", f), want, atol=TOL)
    # the flat walk lacks it: it starts from the default (scale 1, location 0, identity rotation)
    want = v(UPHILL, "no_flat", "scale") * w_fb + np.ones(3) * (1 - w_fb)
    np.testing.assert_allclose(baked(result, "no_flat", "scale", f), want, atol=TOL)
    want = v(UPHILL, "no_flat", "location") * w_fb + v(RIGHT_HIGH, "no_flat", "location") * w_lr * (1 - w_fb)
    np.testing.assert_allclose(baked(result, "no_flat", "location", f), want, atol=TOL)
    want = v(RIGHT_HIGH, "no_flat", "rotation_euler") * w_lr  # and uphill does not key it either
    np.testing.assert_allclose(baked(result, "no_flat", "rotation_euler", f), want, atol=TOL)
    # only the flat walk keys it: it plays as it is
    np.testing.assert_allclose(
        baked(result, "only_flat_q", "rotation_quaternion", f), v(FLAT, "only_flat_q", "rotation_quaternion"), atol=TOL
    )


def test_partly_keyed_group_leaves_missing_components_to_the_walks_below(clean_bpy):
    """Uphill keys only location[2] of loc_scale: its x and y should come from A_lr, as in NLA."""

    def drop_xy(walks):
        bag = actions.channelbag(walks[UPHILL], walks[UPHILL].slots[0])
        for i in (0, 1):
            bag.fcurves.remove(bag.fcurves.find('pose.bones["loc_scale"].location', index=i))

    ob, walks, result = scene_bake(20.0, -15.0, edit=drop_xy)
    w_lr = math.tan(math.radians(15))
    f = result.report["frames"][0]["frame"]
    a_lr = walk_value(walks[RIGHT_HIGH], "loc_scale", "location", 0.0) * w_lr + walk_value(
        walks[FLAT], "loc_scale", "location", 0.0
    ) * (1 - w_lr)
    np.testing.assert_allclose(baked(result, "loc_scale", "location", f)[:2], a_lr[:2], atol=TOL)


# ---------------------------------------------------------------------------------------------- c. NLA oracle


def nla_twin(ob, walks, result, theta_deg, phi_deg, frame_start, along_factor=1.0):
    """A copy of the rig playing flat / cross / along strips in Replace mode, per docs/method.md."""
    ob2 = builders.nla_twin(ob)
    row = result.report["frames"][0]
    side = LEFT_HIGH if phi_deg >= 0 else RIGHT_HIGH
    along = UPHILL if theta_deg >= 0 else DOWNHILL
    theta, phi = math.radians(theta_deg), math.radians(phi_deg)
    stack = [(FLAT, 1.0), (side, min(abs(math.tan(phi)), 1)), (along, min(abs(math.tan(theta)), 1))]
    assert stack[1][1] == pytest.approx(row["w_lr"], abs=1e-5) and stack[2][1] == pytest.approx(row["w_fb"], abs=1e-5)
    stack[2] = (along, stack[2][1] * along_factor)
    L = walks[FLAT].frame_range[1] - walks[FLAT].frame_range[0]
    n_frames = len(result.report["frames"])
    for role, influence in stack:
        strip = builders.replace_strip(ob2, walks[role], role, frame_start, L, n_frames, role == FLAT)
        strip.influence = influence
        strip.keyframe_insert("influence", frame=frame_start)
    return ob2


def compare_with_nla(ob, ob2, result, skip):
    scene = bpy.context.scene
    rows = result.report["frames"]
    frames = [r["frame"] for r in rows][::3] + [rows[-1]["frame"]]
    bones = [b.name for b in ob.pose.bones if b.name not in skip]
    worst = 0.0
    for f in frames:
        scene.frame_set(f)
        for b in bones:
            m1, m2 = np.array(ob.pose.bones[b].matrix_basis), np.array(ob2.pose.bones[b].matrix_basis)
            err = np.abs(m1 - m2).max()
            worst = max(worst, err)
            assert err < NLA_TOL, f"{b} at frame {f}: baked\n{m1}\nNLA\n{m2}"
    return worst


# NLA blends axis-angle components linearly and does not align quaternion hemispheres: leave those out.
NLA_SKIP = {"quat_neg", "aa", "aa_neg"}


@pytest.mark.parametrize("theta_deg, phi_deg", [(20.0, -15.0), (-25.0, 10.0), (30.0, 40.0)])
def test_bake_equals_blenders_nla(clean_bpy, theta_deg, phi_deg):
    ob, walks, result = scene_bake(theta_deg, phi_deg)
    ob2 = nla_twin(ob, walks, result, theta_deg, phi_deg, frame_start=1)
    compare_with_nla(ob, ob2, result, NLA_SKIP)


def test_bake_equals_blenders_nla_with_different_cycle_lengths(clean_bpy):
    """Flat 24 frames, uphill 30, downhill 20, cross 28 / 18: strips scaled so each cycle spans 24 frames."""
    ob, walks, result = scene_bake(20.0, -15.0, lengths=(24, 30, 20, 28, 18), frame_start=7)
    ob2 = nla_twin(ob, walks, result, 20.0, -15.0, frame_start=7)
    compare_with_nla(ob, ob2, result, NLA_SKIP)


def test_nla_oracle_is_not_vacuous(clean_bpy):
    """The NLA twin really moves, and a wrong influence is caught."""
    ob, walks, result = scene_bake(20.0, -15.0)
    ob2 = nla_twin(ob, walks, result, 20.0, -15.0, frame_start=1, along_factor=0.9)
    bpy.context.scene.frame_set(5)
    moved = max(np.abs(np.array(ob2.pose.bones[b].matrix_basis) - np.eye(4)).max() for b in ("e_xyz", "quat"))
    assert moved > 0.05
    with pytest.raises(AssertionError):
        compare_with_nla(ob, ob2, result, NLA_SKIP)
