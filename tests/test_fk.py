"""Walker's numpy forward kinematics against Blender's own pose evaluation."""

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import gaps, keys

from walker_addon.blender import read
from walker_addon.core.errors import WalkerError
from walker_addon.core.fk import armature_matrices, bone_point
from walker_addon.core.pose import DEFAULTS, PROPS, Layout
from walker_addon.pipeline import Settings, bake


def test_fk_matches_blender_with_connected_bones_and_every_rotation_mode(clean_bpy):
    ob = B.link(bpy.data.objects.new("Chain", bpy.data.armatures.new("Chain")))
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    eb, parent = ob.data.edit_bones, None
    heads = [(0, 0, 0), (0.1, 0.2, 1.0), (0.4, 0.1, 1.6), (0.5, -0.3, 1.9), (0.2, -0.6, 2.0)]
    for i, (h, t) in enumerate(zip(heads[:-1], heads[1:])):
        b = eb.new(f"b{i}")
        b.head, b.tail, b.roll = h, t, 0.3 * i
        if parent is not None:
            b.parent, b.use_connect = parent, i % 2 == 0  # a mix of connected and free bones
        parent = b
    bpy.ops.object.mode_set(mode="OBJECT")
    rng = np.random.default_rng(3)
    modes = ["QUATERNION", "XYZ", "ZXY", "AXIS_ANGLE"]
    for pb, mode in zip(ob.pose.bones, modes):
        pb.rotation_mode = mode
        pb.location = rng.normal(size=3) * 0.2
        pb.scale = 1 + rng.normal(size=3) * 0.1
        pb.rotation_euler = rng.normal(size=3)
        pb.rotation_quaternion = rng.normal(size=4)
        pb.rotation_axis_angle = (1.1, *rng.normal(size=3))
    bpy.context.view_layer.update()
    rig = read.rig(ob)
    layout = Layout([(pb.name, p) for pb in ob.pose.bones for p in PROPS])
    pose = np.concatenate([list(getattr(pb, p)) for pb in ob.pose.bones for p in PROPS])[None]
    assert pose.shape[1] == sum(len(DEFAULTS[p]) for p in PROPS) * 4
    tip = rig.index("b3")
    mats = armature_matrices(rig, layout, pose, [tip])
    for pb in ob.pose.bones:
        np.testing.assert_allclose(mats[rig.index(pb.name)][0], np.array(pb.matrix), atol=1e-5)
    np.testing.assert_allclose(bone_point(rig, mats, tip, "tail")[0], np.array(ob.pose.bones["b3"].tail), atol=1e-5)


def chain_rig(flags):
    """Four bones in a chain, the third with the given Bone settings, the parent posed with scale."""
    ob = B.link(bpy.data.objects.new("Flags", bpy.data.armatures.new("Flags")))
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    heads = [(0, 0, 0), (0.0, 0.1, 1.0), (0.3, 0.1, 1.5), (0.4, -0.2, 1.8), (0.1, -0.4, 2.1)]
    parent = None
    for i, (h, t) in enumerate(zip(heads[:-1], heads[1:])):
        b = ob.data.edit_bones.new(f"b{i}")
        b.head, b.tail, b.roll, b.parent = h, t, 0.2 * i, parent
        parent = b
    bpy.ops.object.mode_set(mode="OBJECT")
    for key, value in flags.items():
        setattr(ob.data.bones["b2"], key, value)
    rng = np.random.default_rng(5)
    for pb in ob.pose.bones:
        pb.rotation_mode = "XYZ"
        pb.rotation_euler = rng.normal(size=3) * 0.5
        pb.location = rng.normal(size=3) * 0.1
    ob.pose.bones["b1"].scale = (1.3, 1.3, 1.3)
    ob.pose.bones["b2"].scale = (0.9, 1.1, 1.0)
    bpy.context.view_layer.update()
    return ob


@pytest.mark.parametrize(
    "flags",
    [
        {"use_inherit_rotation": False},
        {"inherit_scale": "NONE"},
        {"inherit_scale": "NONE_LEGACY"},
        {"inherit_scale": "AVERAGE"},
        {"use_inherit_rotation": False, "inherit_scale": "NONE"},
        {"use_local_location": False},
        {"use_local_location": False, "use_inherit_rotation": False},
    ],
)
def test_fk_matches_blender_for_inheritance_settings(clean_bpy, flags):
    ob = chain_rig(flags)
    rig = read.rig(ob)
    layout = Layout([(pb.name, p) for pb in ob.pose.bones for p in ("location", "rotation_euler", "scale")])
    pose = np.concatenate(
        [list(getattr(pb, p)) for pb in ob.pose.bones for p in ("location", "rotation_euler", "scale")]
    )[None]
    mats = armature_matrices(rig, layout, pose, [rig.index("b3")])
    for pb in ob.pose.bones:
        np.testing.assert_allclose(mats[rig.index(pb.name)][0], np.array(pb.matrix), atol=1e-5, err_msg=pb.name)


def test_unmodelled_rig_features_are_refused(clean_bpy):
    ob = B.rig()
    walks = B.five_walks(ob)
    terrain, path = B.plane(), B.line(length=3.0)
    con = ob.pose.bones["foot.L"].constraints.new("LIMIT_ROTATION")
    with pytest.raises(WalkerError, match="bone 'foot.L' .* has constraints \\(Limit Rotation\\)"):
        bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    con.mute = True  # a muted constraint does nothing and is fine
    bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS))
    ob.data.bones["foot.R"].inherit_scale = "ALIGNED"
    with pytest.raises(WalkerError, match="inherits scale as ALIGNED"):
        bake(ob, terrain, path, walks, Settings(contacts=B.CONTACTS, action_name="again"))


LEGS = ("thigh", "shin", "foot", "toe", "heel")
DEMO_CONTACTS = {
    "left_heel": "heel.L:head",
    "left_toe": "toe.L:tail",
    "right_heel": "heel.R:head",
    "right_toe": "toe.R:tail",
}


@pytest.mark.parametrize(
    "modes",
    [
        {
            **{f"{b}.L": m for b, m in zip(LEGS, ("XYZ", "ZXY", "XYZ", "ZXY", "XYZ"))},
            **{f"{b}.R": m for b, m in zip(LEGS, ("ZXY", "XYZ", "ZXY", "XYZ", "ZXY"))},
        },
        {f"{b}.{side}": "AXIS_ANGLE" for b in LEGS for side in "LR"},
    ],
    ids=["euler_xyz_zxy", "axis_angle"],
)
def test_full_mode_plants_legs_keyed_in_euler_and_axis_angle(clean_bpy, modes):
    """The demo course with every leg bone in an Euler order or in axis-angle, its walks keyed so: the
    default (full) bake keys those bones' rotations in their own channels (rotation_euler or
    rotation_axis_angle, never rotation_quaternion, the modes left as they were), and as Blender plays
    it each planted foot's lowest point is within 5 mm of the terrain and no contact point is more
    than 2 mm under it."""
    built = B.demo_course(modes)
    ob, terrain = built["armature"], built["terrain"]
    result = bake(ob, terrain, built["path"], built["walks"], Settings())
    assert result.report["summary"]["mode"] == "full" and not any("leg IK" in w for w in result.warnings)
    baked = {}
    for path, index in keys(result.action):
        baked.setdefault(path, set()).add(index)
    for bone, mode in modes.items():
        assert ob.pose.bones[bone].rotation_mode == mode
        prop, width = ("rotation_axis_angle", 4) if mode == "AXIS_ANGLE" else ("rotation_euler", 3)
        assert baked.get(f'pose.bones["{bone}"].{prop}') == set(range(width)), bone
        assert f'pose.bones["{bone}"].rotation_quaternion' not in baked, bone
    frames = np.array([r["frame"] for r in result.report["frames"]])
    planted = np.array([r["planted"] for r in result.report["frames"]])
    assert len(frames) > 400 and planted.any(axis=0).all() and planted.any(axis=1).mean() > 0.9
    height = gaps(ob, terrain, DEMO_CONTACTS, frames).reshape(len(frames), 2, 2)  # (frame, foot, heel/toe)
    lowest = height.min(axis=2)
    worst = np.abs(np.where(planted, lowest, 0.0))
    assert worst.max() < 5e-3, f"frame {frames[worst.max(axis=1).argmax()]}: a planted foot {worst.max()} m off"
    assert height.min() > -2e-3, f"frame {frames[height.min(axis=(1, 2)).argmin()]}: {height.min()} m under"
