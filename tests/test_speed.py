"""Speed work that must not change results: the chunked blend, cast reuse, --simplify, the benchmark."""

import os
import sys

import builders
import numpy as np
import pytest

from walker_addon.bake import Settings, bake
from walker_addon.blender import actions
from walker_addon.core import simplify
from walker_addon.core.errors import WalkerError
from walker_addon.core.pose import Layout, blend_pose, blend_pose_at
from walker_addon.core.terrain import Ground

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_chunked_blend_is_the_blend():
    """blend_pose_at (phases indexed lazily, CHUNK frames at a time) gives blend_pose's very numbers."""
    layout = Layout([("a", "location"), ("b", "rotation_quaternion"), ("c", "rotation_axis_angle"),
                     ("d", "rotation_euler"), ("e", "scale")])
    rng = np.random.default_rng(1)
    phases, frames = 25, 1000
    samples = rng.normal(size=(5, phases, layout.width))
    has = rng.uniform(size=(5, layout.width)) > 0.3
    index = rng.integers(0, phases, frames)
    w_fb, w_lr = rng.uniform(size=frames), rng.uniform(size=frames)
    up, left = rng.uniform(size=frames) > 0.5, rng.uniform(size=frames) > 0.5
    want = blend_pose(samples[:, index], has, layout, w_fb, w_lr, up, left)
    got = blend_pose_at(samples, index, has, layout, w_fb, w_lr, up, left, chunk=77)
    assert np.array_equal(want, got)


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
    plain = Ground(ground.verts, ground.tris, vertex_normals=ground.vertex_normals).cast(near)
    for a, b in zip(again, plain):
        np.testing.assert_allclose(a, b, atol=2e-5)  # the tree stores float32
    np.testing.assert_allclose(ground.cast(xy)[0], first[0], atol=2e-5)


@pytest.mark.parametrize("tol", [1e-4, 1e-3, 1e-2])
def test_simplify_stays_within_the_tolerance(tol):
    frames = np.arange(1, 2001, dtype=float)
    rng = np.random.default_rng(0)
    values = np.column_stack([np.sin(frames / 25 * 2 * np.pi), 0.3 * np.cos(frames / 12.5 * np.pi) ** 3,
                              150 + 0.056 * frames, np.zeros_like(frames), 0.01 * rng.normal(size=len(frames)),
                              np.where(frames > 1000, 1.0, 0.0)])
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


def test_benchmark_runs_at_a_small_size(clean_bpy):
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    try:
        import bench_bake
    finally:
        sys.path.pop(0)
    lines = []
    rows, memory = bench_bake.main(frames=[200], bones=60, tris=20000, quick=True, out=lines.append)
    assert rows[0]["frames"] == 200 and memory is None
    assert all(rows[0][k] > 0 for k in ("paper", "full", "nla"))
    assert "| 200 |" in lines[-1] and "60 bones" in lines[0]
