"""Real Blender data for tests: a small walking rig, its five walks, planes, bumpy meshes, paths."""

import math

import bpy
import numpy as np
from mathutils import Euler, Matrix, Quaternion

from walker_addon.blender import actions, demo
from walker_addon.core.pose import ROLES

CONTACTS = {
    "left_heel": "foot.L:head",
    "left_toe": "foot.L:tail",
    "right_heel": "foot.R:head",
    "right_toe": "foot.R:tail",
}


def written():
    """What a bake may write: every Action's name, and the number of its F-curves' keys."""
    return sorted(
        (a.name, sum(len(fc.keyframe_points) for fc in actions.channelbag(a, s).fcurves))
        for a in bpy.data.actions
        for s in a.slots
        if actions.channelbag(a, s)
    )


def link(ob):
    bpy.context.scene.collection.objects.link(ob)
    return ob


def rig(name="Rig", rotation_mode="QUATERNION"):
    """hips at 1 m with two feet lying on the ground (heel = head, toe = tail), facing -Y."""
    ob = link(bpy.data.objects.new(name, bpy.data.armatures.new(name)))
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    eb = ob.data.edit_bones
    hips = eb.new("hips")
    hips.head, hips.tail = (0, 0, 1.0), (0, 0, 1.2)
    chest = eb.new("chest")
    chest.head, chest.tail, chest.parent = (0, 0, 1.2), (0, 0, 1.5), hips
    for side, x in (("L", 0.1), ("R", -0.1)):
        foot = eb.new(f"foot.{side}")
        foot.head, foot.tail = (x, 0.05, 0.0), (x, -0.15, 0.0)
    bpy.ops.object.mode_set(mode="OBJECT")
    for pb in ob.pose.bones:
        pb.rotation_mode = rotation_mode
    return ob


def foot_track(phase, stride, lift=0.08):
    """In-place foot (y, z) over a cycle: stance for the first half moving back (+Y) at stride/cycle."""
    p = np.mod(phase, 1.0)
    stance = p < 0.5
    y = np.where(stance, -stride / 4 + stride * p, stride / 4 - stride * (p - 0.5))
    z = np.where(stance, 0.0, lift * np.sin((p - 0.5) * 2 * math.pi))
    return y, z


def walk(ob, name, stride=1.2, length=24, lean=0.0, bob=0.0, start=1, chest_euler=None, cycles=1):
    """A keyed in-place cycle: feet by location, hips leaning `lean` rad about X, frames start..start+length
    (`cycles` of them keyed one after another: a take)."""
    action, slot = actions.new_action(name, ob)
    bag = actions.channelbag(action, slot, create=True)
    frames = start + np.arange(cycles * length + 1, dtype=float)
    phase = (frames - start) / length
    for side, shift in (("L", 0.0), ("R", 0.5)):
        y, z = foot_track(phase + shift, stride)
        # foot bones lie along -Y: their local Y is world -Y, local Z is world Z... use the rest basis.
        rest = np.array(ob.data.bones[f"foot.{side}"].matrix_local)[:3, :3]
        local = np.stack([np.zeros_like(y), y, z], 1) @ rest  # world delta -> bone-local
        for i in range(3):
            actions.write_fcurve(bag, f'pose.bones["foot.{side}"].location', i, frames, local[:, i], f"foot.{side}")
    q = np.array(Euler((lean, 0, 0)).to_quaternion())
    for i in range(4):
        actions.write_fcurve(
            bag, 'pose.bones["hips"].rotation_quaternion', i, frames, np.full(len(frames), q[i]), "hips"
        )
    actions.write_fcurve(bag, 'pose.bones["hips"].location', 1, frames, bob * np.sin(2 * math.pi * phase), "hips")
    if chest_euler is not None:
        for i in range(3):
            actions.write_fcurve(
                bag, 'pose.bones["chest"].rotation_euler', i, frames, np.full(len(frames), chest_euler[i]), "chest"
            )
    action.use_fake_user = True
    return action


def five_walks(ob, lengths=(24,) * 5, strides=(1.2, 0.8, 0.9, 1.0, 1.0)):
    leans = (0.0, 0.3, -0.2, 0.1, -0.1)
    return {
        role: walk(ob, f"walk_{role}", stride=s, length=n, lean=lean)
        for role, s, n, lean in zip(ROLES, strides, lengths, leans)
    }


def grid_mesh(name, z, smooth=True):
    """A quad grid over the square z is sampled on, z[i, j] at x = xs[j], y = xs[i]; shaded smooth, as
    the demo's terrain is (Walker takes its slopes as the mesh shades), unless `smooth` is False."""
    xs, heights = z
    x, y = np.meshgrid(xs, xs)
    n = len(xs)
    verts = np.column_stack([x.ravel(), y.ravel(), heights.ravel()])
    idx = np.arange(n * n).reshape(n, n)
    quads = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts.tolist(), [], quads.tolist())
    if smooth:
        me.shade_smooth()
    return link(bpy.data.objects.new(name, me))


def plane(name="Ground", size=200.0, matrix=None):
    xs = np.linspace(-size / 2, size / 2, 5)
    ob = grid_mesh(name, (xs, np.zeros((5, 5))))
    ob.matrix_world = matrix or Matrix()
    return ob


def tilted_plane(slope_deg, downhill_dir_deg=0.0, name="Ground"):
    """A plane whose steepest descent points at azimuth `downhill_dir_deg` with slope `slope_deg`."""
    tilt = Matrix.Rotation(math.radians(slope_deg), 4, "Y")  # rotating about +Y tips +X down
    turn = Matrix.Rotation(math.radians(downhill_dir_deg), 4, "Z")
    return plane(name, matrix=turn @ tilt)


def bumpy(name="Bumps", size=60.0, n=120, amp=0.3, seed=1):
    rng = np.random.default_rng(seed)
    xs = np.linspace(-size / 2, size / 2, n + 1)
    x, y = np.meshgrid(xs, xs)
    z = amp * (np.sin(0.9 * x + rng.uniform(0, 6)) * np.cos(0.7 * y) + 0.4 * np.sin(2.3 * x + 1.7 * y))
    return grid_mesh(name, (xs, z))


def curve(name, points, kind="POLY", handles=None):
    """A curve object with one spline through `points` (3D); Bezier handles AUTO unless given."""
    cu = bpy.data.curves.new(name, "CURVE")
    cu.dimensions = "3D"
    sp = cu.splines.new(kind)
    if kind == "BEZIER":
        sp.bezier_points.add(len(points) - 1)
        for bp, p in zip(sp.bezier_points, points):
            bp.co = p
            bp.handle_left_type = bp.handle_right_type = "AUTO"
    else:
        sp.points.add(len(points) - 1)
        for pt, p in zip(sp.points, points):
            pt.co = (*p, 1.0)
        if kind == "NURBS":
            sp.use_endpoint_u = True
            sp.order_u = 4
    return link(bpy.data.objects.new(name, cu))


def line(name="Path", start=(0, 0, 0), heading_deg=0.0, length=10.0):
    h = math.radians(heading_deg)
    end = (start[0] + length * math.cos(h), start[1] + length * math.sin(h), start[2])
    return curve(name, [start, end])


def nla_twin(ob):
    """A copy of the armature with no Action and every pose channel at rest, to play an NLA stack."""
    twin = link(ob.copy())
    twin.data = ob.data.copy()
    twin.animation_data.action = None
    for pb in twin.pose.bones:
        pb.location, pb.scale = (0, 0, 0), (1, 1, 1)
        pb.rotation_quaternion, pb.rotation_euler, pb.rotation_axis_angle = (1, 0, 0, 0), (0, 0, 0), (0, 0, 1, 0)
    return twin


def replace_strip(ob, action, name, start, cycle, frames, bottom):
    """A Replace strip on a track of its own playing `action` from frame `start`, one of its cycles
    every `cycle` frames, for `frames` frames (and two cycles to spare), its influence animated: a
    level of docs/method.md's blend as an NLA stack. The bottom strip (the flat walk) holds before and after."""
    track = ob.animation_data.nla_tracks.new()
    track.name = name
    strip = track.strips.new(name, start, action)
    if strip.action_slot is None or strip.action_slot.handle != action.slots[0].handle:
        strip.action_slot = action.slots[0]
    strip.blend_type = "REPLACE"
    strip.extrapolation = "HOLD" if bottom else "HOLD_FORWARD"
    strip.scale = cycle / (action.frame_range[1] - action.frame_range[0])
    strip.repeat = math.ceil(frames / cycle) + 2
    strip.use_animated_influence = True
    return strip


def _quaternion_keys_as(mode, q):
    """(n, 3) Euler angles in order `mode`, or (n, 4) axis-angle (angle, x, y, z), of (n, 4) quaternion
    keys, as an animator's keys would be: continuous from key to key (the Euler compatible with the key
    before it, the axis kept on the side of the one before)."""
    out, before, axis_before, q_before = [], None, None, None
    for wxyz in q:
        quat = Quaternion(wxyz).normalized()
        if q_before is not None and quat.dot(q_before) < 0:
            quat.negate()
        q_before = quat.copy()
        if mode == "AXIS_ANGLE":  # in double precision: mathutils' acos of w loses the small angles
            w, v = quat[0], np.array(quat[1:])
            norm = np.linalg.norm(v)
            axis = v / norm if norm > 0 else (np.array([0.0, 0.0, 1.0]) if axis_before is None else axis_before)
            angle = 2.0 * math.atan2(norm, w)
            if axis_before is not None and axis @ axis_before < 0:
                axis, angle = -axis, -angle
            axis_before = axis
            out.append((angle, *axis))
        else:
            before = quat.to_euler(mode) if before is None else quat.to_euler(mode, before)
            out.append(tuple(before))
    return np.array(out)


def demo_course(modes=None):
    """The demo's rig, five walks, terrain and path (demo.build_demo's scene), with the pose bones named
    in `modes` {bone: rotation mode} in those modes and every walk keying them in that mode: the preset's
    quaternion keys turned into Euler angles or axis-angle values."""
    modes = modes or {}
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base, scene.frame_start, scene.frame_end = 25, 1.0, 1, 250
    ob = demo.build_rig(scene, demo.load_rig_preset())
    for bone, mode in modes.items():
        ob.pose.bones[bone].rotation_mode = mode
    data = demo.load_walks_preset()
    for walk in data["walks"].values():
        kept, quats = [], {}
        for ch in walk["channels"]:
            if ch["bone"] in modes and ch["path"] == "rotation_quaternion":
                quats.setdefault(ch["bone"], {})[ch["index"]] = np.asarray(ch["values"], float)
            else:
                kept.append(ch)
        for bone, by_index in quats.items():
            n = len(next(iter(by_index.values())))
            q = np.column_stack([by_index.get(i, np.full(n, 1.0 if i == 0 else 0.0)) for i in range(4)])
            values = _quaternion_keys_as(modes[bone], q)
            prop = "rotation_axis_angle" if modes[bone] == "AXIS_ANGLE" else "rotation_euler"
            kept += [
                {"bone": bone, "path": prop, "index": i, "values": values[:, i].tolist()}
                for i in range(values.shape[1])
            ]
        walk["channels"] = kept
    walks = demo.build_walks(ob, data)
    return dict(armature=ob, walks=walks, terrain=demo.build_terrain(scene), path=demo.build_path(scene))


def ramp(slope_deg, rise=6.0, name="Ramp"):
    """Flat ground, a ramp of `slope_deg` rising `rise` from x = 0 along +X, and a plateau: three
    flat-shaded quads 10 m wide, so the edges between them are as sharp as they look."""
    run = rise / math.tan(math.radians(slope_deg))
    profile = [(-10.0, 0.0), (0.0, 0.0), (run, rise), (10.0, rise)]
    verts = [(x, y, z) for y in (-5.0, 5.0) for x, z in profile]
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], [(i, i + 1, i + 5, i + 4) for i in range(3)])
    return link(bpy.data.objects.new(name, me))
