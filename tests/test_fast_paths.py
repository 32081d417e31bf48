"""The fast paths give the plain paths' results: the chunked blend and FK, reused and batched ray casts,
--simplify within its tolerance, the bulk F-curve writer and sampler, the cached terrain tree and route,
and the report's rounding."""

import builders
import numpy as np
import pytest

from walker_addon.blender import actions
from walker_addon.core import simplify
from walker_addon.core.errors import WalkerError
from walker_addon.core.pose import Layout, blend_pose, blend_pose_at
from walker_addon.core.terrain import Ground
from walker_addon.pipeline import Settings, bake


def test_chunked_blend_is_the_blend():
    """blend_pose_at (phases indexed lazily, CHUNK frames at a time) gives blend_pose's very numbers,
    kept in float32 (the precision Blender keys them in)."""
    layout = Layout(
        [
            ("a", "location"),
            ("b", "rotation_quaternion"),
            ("c", "rotation_axis_angle"),
            ("d", "rotation_euler"),
            ("e", "scale"),
        ]
    )
    rng = np.random.default_rng(1)
    phases, frames = 25, 1000
    samples = rng.normal(size=(5, phases, layout.width))
    has = rng.uniform(size=(5, layout.width)) > 0.3
    index = rng.integers(0, phases, frames)
    w_fb, w_lr = rng.uniform(size=frames), rng.uniform(size=frames)
    up, left = rng.uniform(size=frames) > 0.5, rng.uniform(size=frames) > 0.5
    want = blend_pose(samples[:, index], has, layout, w_fb, w_lr, up, left)
    got = blend_pose_at(samples, index, has, layout, w_fb, w_lr, up, left, chunk=77)
    assert got.dtype == np.float32
    assert np.array_equal(want.astype(np.float32), got)


def test_reused_casts_answer_as_rays_do(clean_bpy):
    """Points answered from a remembered triangle equal a fresh ray cast there, and cost no ray."""
    from walker_addon.blender import read

    ground = read.ground(builders.bumpy(), clean_bpy.context.evaluated_depsgraph_get())
    rng = np.random.default_rng(3)
    xy = rng.uniform(-20, 20, (500, 2))
    first = ground.cast(xy)
    assert ground.casts == 500 and ground.reused == 0
    near = xy + rng.uniform(-0.003, 0.003, xy.shape)  # mostly in the same 1 cm cells and triangles
    again = ground.cast(near)
    assert ground.reused > 300 and ground.casts + ground.reused == 1000
    plain = Ground(ground.verts, ground.tris, corner_normals=ground.corner_normals).cast(near)
    for a, b in zip(again, plain):
        np.testing.assert_allclose(a, b, atol=2e-5)  # the tree stores float32
    np.testing.assert_allclose(ground.cast(xy)[0], first[0], atol=2e-5)


@pytest.mark.parametrize("tol", [1e-4, 1e-3, 1e-2])
def test_simplify_stays_within_the_tolerance(tol):
    frames = np.arange(1, 2001, dtype=float)
    rng = np.random.default_rng(0)
    values = np.column_stack(
        [
            np.sin(frames / 25 * 2 * np.pi),
            0.3 * np.cos(frames / 12.5 * np.pi) ** 3,
            150 + 0.056 * frames,
            np.zeros_like(frames),
            0.01 * rng.normal(size=len(frames)),
            np.where(frames > 1000, 1.0, 0.0),
        ]
    )
    keys = simplify.reduce(frames, values, tol)
    assert (simplify.max_error(frames, values, keys) <= tol).all()
    for kf, _ in keys:
        assert kf[0] == frames[0] and kf[-1] == frames[-1] and (np.diff(kf) > 0).all()
    assert len(keys[3][0]) == 2  # a constant channel: its two ends
    assert sum(len(kf) for kf, _ in keys) < values.size


def evaluate(action, frames):
    bag = actions.channelbag(action, action.slots[0])
    return {(fc.data_path, fc.array_index): np.array([fc.evaluate(f) for f in frames]) for fc in bag.fcurves}


def test_simplified_bake_agrees_with_the_dense_one(clean_bpy):
    """Every F-curve of a --simplify bake, evaluated by Blender on every frame, within TOL of the dense bake."""
    ob = builders.rig()
    walks = builders.five_walks(ob)
    terrain, path = builders.bumpy(), builders.line(length=8.0)
    dense = bake(ob, terrain, path, walks, Settings(contacts=builders.CONTACTS, action_name="dense"))
    tol = 1e-3
    lean = bake(ob, terrain, path, walks, Settings(contacts=builders.CONTACTS, action_name="lean", simplify=tol))
    frames = [r["frame"] for r in dense.report["frames"]]
    a, b = evaluate(dense.action, frames), evaluate(lean.action, frames)
    assert a.keys() == b.keys()
    worst = max(np.abs(a[k] - b[k]).max() for k in a)
    assert worst <= tol
    s = lean.report["summary"]["simplify"]
    assert s["keys"] < s["dense_keys"] == len(frames) * len(a) and s["max_error"] <= tol
    bag = actions.channelbag(lean.action, lean.action.slots[0])
    assert all(k.interpolation == "LINEAR" for fc in bag.fcurves for k in fc.keyframe_points)
    with pytest.raises(WalkerError, match="simplify"):
        bake(ob, terrain, path, walks, Settings(contacts=builders.CONTACTS, action_name="x", simplify=0.0))


def _keys(fc):
    kp = fc.keyframe_points
    co, ipo = np.empty(2 * len(kp), dtype=np.float32), np.empty(len(kp), dtype=np.int32)
    kp.foreach_get("co", co)
    kp.foreach_get("interpolation", ipo)
    return co, ipo


def test_curve_writer_keys_as_update_does_and_plays_the_same(clean_bpy):
    """CurveWriter (templates copied, no fc.update() for increasing frames) against the plain way (add,
    co, LINEAR, fc.update()): the same keys, groups and order, and Blender evaluates them the same,
    between frames and past both ends; frames out of order or repeated still get fc.update()."""
    import bpy

    ob = bpy.data.objects.new("Empty", None)
    bpy.context.scene.collection.objects.link(ob)
    rng = np.random.default_rng(4)
    frames = np.arange(-3, 57, dtype=float)
    curves = [
        (
            f'pose.bones["b{k // 4}"].rotation_quaternion',
            k % 4,
            f"b{k // 4}",
            frames,
            rng.normal(size=len(frames)).cumsum(),
        )
        for k in range(12)
    ]
    curves += [
        ("location", 0, "", frames[::3], rng.normal(size=20)),
        ("location", 1, "", frames[::3], rng.normal(size=20)),  # as many keys, another index
        ("location", 2, "", np.array([5.0, 1.0, 3.0, 3.0, 9.0]), np.arange(5.0)),
    ]  # unsorted, a repeat
    plain, slot_a = actions.new_action("plain", ob)
    bag_a = actions.channelbag(plain, slot_a, create=True)
    for path, index, group, f, v in curves:
        fc = actions._new_fcurve(bag_a, path, index, group)
        fc.keyframe_points.add(len(f))
        fc.keyframe_points.foreach_set("co", np.column_stack([f, v]).astype(np.float32).ravel())
        fc.keyframe_points.foreach_set("interpolation", np.full(len(f), 1, dtype=np.int32))
        fc.update()
    bulk, slot_b = actions.new_action("bulk", ob)
    bag_b = actions.channelbag(bulk, slot_b, create=True)
    writer = actions.CurveWriter(bag_b)
    for path, index, group, f, v in curves:
        writer.write(path, index, f, v, group)
    assert [(fc.data_path, fc.array_index, fc.group and fc.group.name) for fc in bag_a.fcurves] == [
        (fc.data_path, fc.array_index, fc.group and fc.group.name) for fc in bag_b.fcurves
    ]
    times = np.arange(-6, 60, 0.125).tolist()
    for a, b in zip(bag_a.fcurves, bag_b.fcurves):
        (co_a, ipo_a), (co_b, ipo_b) = _keys(a), _keys(b)
        assert np.array_equal(co_a, co_b) and np.array_equal(ipo_a, ipo_b) and (ipo_b == 1).all()
        assert [a.evaluate(t) for t in times] == [b.evaluate(t) for t in times]
        assert tuple(a.range()) == tuple(b.range())
    assert len(bag_b.fcurves[-1].keyframe_points) == 4  # sorted and the repeat merged, as fc.update() does
    assert tuple(plain.frame_range) == tuple(bulk.frame_range)


def test_curve_writer_shows_in_an_action_already_playing(clean_bpy):
    """Keys written into an Action that Blender has already evaluated play at once (the Action is tagged)."""
    import bpy

    ob = bpy.data.objects.new("Empty", None)
    bpy.context.scene.collection.objects.link(ob)
    action, slot = actions.new_action("playing", ob)
    writer = actions.CurveWriter(actions.channelbag(action, slot, create=True))
    writer.write("location", 0, np.arange(1, 11, dtype=float), np.zeros(10))
    actions.assign(ob, action, slot)
    bpy.context.scene.frame_set(5)
    assert ob.location.x == 0.0
    writer.write("location", 1, np.arange(1, 11, dtype=float), np.arange(10, dtype=float))
    bpy.context.scene.frame_set(5)
    assert ob.location.y == pytest.approx(4.0)


def test_terrain_tree_is_reused_only_for_the_same_triangles(clean_bpy):
    """The cached BVH tree answers again for the same mesh, and not once a vertex moves or a quad is split
    the other way (the same vertices, other triangles)."""
    import bmesh
    import bpy

    from walker_addon.blender import read

    ob = builders.bumpy(n=20)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    first = read.ground(ob, depsgraph)
    assert read.ground(ob, depsgraph).trees is first.trees
    me = ob.data
    pos = np.empty(3 * len(me.vertices), dtype=np.float32)
    me.vertices.foreach_get("co", pos)
    pos[3 * 200 + 2] += 0.5
    me.vertices.foreach_set("co", pos)
    me.update()
    moved = read.ground(ob, bpy.context.evaluated_depsgraph_get())
    assert moved.trees is not first.trees
    x, y = me.vertices[200].co.x, me.vertices[200].co.y
    assert moved.cast(np.array([[x, y]]))[0][0, 2] == pytest.approx(me.vertices[200].co.z, abs=1e-5)
    # Triangulate every quad along one diagonal, then along the other: only the triangles differ.
    bm = bmesh.new()
    bm.from_mesh(me)
    bmesh.ops.triangulate(bm, faces=bm.faces[:], quad_method="FIXED")
    bm.to_mesh(me)
    bm.free()
    me.update()
    one = read.ground(ob, bpy.context.evaluated_depsgraph_get())
    bm = bmesh.new()
    bm.from_mesh(me)
    bmesh.ops.join_triangles(bm, faces=bm.faces[:], angle_face_threshold=3.2, angle_shape_threshold=3.2)
    bmesh.ops.triangulate(bm, faces=bm.faces[:], quad_method="ALTERNATE")
    bm.to_mesh(me)
    bm.free()
    me.update()
    other = read.ground(ob, bpy.context.evaluated_depsgraph_get())
    assert len(other.verts) == len(one.verts) and np.array_equal(other.verts, one.verts)
    assert not np.array_equal(np.sort(np.sort(other.tris, axis=1), axis=0), np.sort(np.sort(one.tris, axis=1), axis=0))
    assert other.trees is not one.trees


def test_route_follows_an_edited_bezier(clean_bpy):
    """The kept tessellation of the last Bezier path is not used once a control point moves."""
    import bpy

    from walker_addon.blender import read

    ob = builders.curve("Bez", [(0, 0, 0), (5, 2, 0), (10, 0, 0)], kind="BEZIER")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    a = read.route(ob, depsgraph, [])
    assert np.array_equal(read.route(ob, depsgraph, []).length, a.length)
    ob.data.splines[0].bezier_points[1].co.y = 4.0
    b = read.route(ob, bpy.context.evaluated_depsgraph_get(), [])
    assert b.length > a.length + 0.5


def test_report_rounding_is_pythons():
    """report.rounded gives round(float(v), digits) for every value, halves and near-halves included."""
    from walker_addon.core.report import rounded

    rng = np.random.default_rng(5)
    values = np.concatenate(
        [
            rng.normal(size=5000) * 10.0 ** rng.integers(-6, 4, 5000),
            (np.arange(-2000, 2000) + 0.5) / 1e4,
            (np.arange(-2000, 2000) + 0.5) / 1e3,
            [0.0, -0.0, 2.675, 0.285, 1.0005, -1e-7, np.inf, -np.inf],
        ]
    )
    for digits in (3, 4, 5):
        got, want = rounded(values, digits), [round(float(v), digits) for v in values]
        assert got == want and [np.signbit(v) for v in got] == [np.signbit(v) for v in want]
    assert rounded(np.array([[1.23456, 2.0]]), 3) == [[1.235, 2.0]]


def test_chunked_fk_is_the_fk(clean_bpy):
    """armature_matrices worked out a few frames at a time gives the very numbers of one pass."""
    from walker_addon.blender import read
    from walker_addon.core import fk
    from walker_addon.core.pose import Layout

    ob = builders.rig()
    rig = read.rig(ob)
    layout = Layout(
        [
            ("hips", "location"),
            ("hips", "rotation_quaternion"),
            ("chest", "scale"),
            ("foot.L", "location"),
            ("foot.R", "rotation_quaternion"),
        ]
    )
    rng = np.random.default_rng(2)
    pose = layout.defaults() + 0.2 * rng.normal(size=(1000, layout.width))
    bones = list(range(len(rig.names)))
    whole = fk.armature_matrices(rig, layout, pose, bones, chunk=10**6)
    parts = fk.armature_matrices(rig, layout, pose, bones, chunk=77)
    assert whole.keys() == parts.keys() and all(np.array_equal(whole[b], parts[b]) for b in whole)


def test_batched_casts_answer_as_one_batch(clean_bpy, monkeypatch):
    """Ground.cast a few points and rays at a time gives the numbers of one batch, reuse included."""
    from walker_addon.blender import read
    from walker_addon.core import terrain

    ground = read.ground(builders.bumpy(), clean_bpy.context.evaluated_depsgraph_get())
    rng = np.random.default_rng(6)
    xy = rng.uniform(-20, 20, (3000, 2))
    near = np.concatenate([xy + rng.uniform(-0.003, 0.003, xy.shape), rng.uniform(-20, 20, (500, 2))])
    one, many = ground.fresh(), ground.fresh()
    one.cast(xy)
    want = one.cast(near)
    monkeypatch.setattr(terrain, "POINTS", 97)
    monkeypatch.setattr(terrain, "RAYS", 13)
    many.cast(xy)
    got = many.cast(near)
    assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(want, got))
    assert (one.casts, one.reused) == (many.casts, many.reused) and many.reused > 1000


def test_curve_sampler_is_fcurve_evaluate(clean_bpy):
    """read.CurveSampler (key values read in bulk at key frames) gives fc.evaluate's very numbers on real
    F-curves: every interpolation and extrapolation, fractional and close keys, duplicate key frames,
    a single key, modifiers, muted curves, frames on, near, between and outside the keys."""
    from walker_addon.blender import read

    bpy = clean_bpy
    action = bpy.data.actions.new("Curves")
    slot = action.slots.new(id_type="OBJECT", name="Rig")
    bag = actions.channelbag(action, slot, create=True)
    rng = np.random.default_rng(11)
    kinds = [
        "CONSTANT",
        "LINEAR",
        "BEZIER",
        "SINE",
        "QUAD",
        "CUBIC",
        "QUART",
        "QUINT",
        "EXPO",
        "CIRC",
        "BACK",
        "BOUNCE",
        "ELASTIC",
    ]
    frame_sets = {
        "whole": np.arange(1.0, 26.0),
        "fractional": np.array([1.0, 2.5, 3.25, 7.0, 9.75, 12.0]),
        "close": np.array([1.0, 2.0, 2.00005, 3.0, 3.0005, 5.0]),
        "twice": np.array([1.0, 2.0, 2.0, 4.0]),
        "one": np.array([4.0]),
        "wide": np.arange(-10.0, 40.0, 3.0),
    }
    curves, k = {}, 0
    for name, frames in frame_sets.items():
        for variant in range(6):
            fc = bag.fcurves.new(f'pose.bones["b{k}"].location', index=0)
            fc.keyframe_points.add(len(frames))  # as they are: insert() would merge close keys
            fc.keyframe_points.foreach_set("co", np.column_stack([frames, rng.normal(size=len(frames))]).ravel())
            for kp in fc.keyframe_points:
                kp.interpolation = kinds[int(rng.integers(len(kinds)))]
                kp.handle_left_type = kp.handle_right_type = ("AUTO_CLAMPED", "VECTOR", "FREE")[variant % 3]
            fc.extrapolation = "LINEAR" if variant % 2 else "CONSTANT"
            if variant == 4:
                fc.modifiers.new("CYCLES")
            elif variant == 5:
                fc.modifiers.new("NOISE")
            fc.mute = variant == 3
            if name not in ("close", "twice"):  # update() would merge keys that close
                fc.update()
            curves[(f"b{k}", "location", 0)] = fc
            k += 1
    keyed = np.unique(np.concatenate(list(frame_sets.values())))
    times = np.concatenate(
        [
            keyed,
            keyed + 1e-12,
            keyed - 1e-9,
            keyed + 0.3,
            keyed - 0.00005,
            [-50.0, 0.0, 100.0],
            1 + np.round(np.arange(25) / 25, 9) * 25,
            1 + np.linspace(0.0, 1.0, 49) * 24,
        ]
    )
    sampler = read.CurveSampler(curves)
    assert sampler.groups  # most curves are answered from their keys
    for t in (times, times[::-1], keyed, np.array([2.0])):
        got = sampler(t)
        assert list(got) == list(curves)
        for key, fc in curves.items():
            want = np.array([fc.evaluate(x) for x in t.tolist()])
            assert np.array_equal(got[key], want), (key, fc.keyframe_points[0].interpolation)
