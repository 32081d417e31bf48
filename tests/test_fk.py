"""Walker's numpy forward kinematics against Blender's own pose evaluation."""

import bpy
import builders as B
import numpy as np

from walker_addon.blender import read
from walker_addon.core.fk import armature_matrices, bone_point
from walker_addon.core.pose import DEFAULTS, PROPS, Layout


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
