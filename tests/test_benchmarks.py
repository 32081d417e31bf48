"""benchmarks/bench_bake.py and bench_live.py at a small size: they run, and their figures are what they
baked and timed."""

import json
import math
import os
import re
import sys

import bpy  # noqa: F401  (first: it makes bpy_extras, which the add-on imports, importable)
import numpy as np
import pytest

from walker_addon.blender import actions

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture
def bench_bake(clean_bpy):
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    try:
        import bench_bake
    finally:
        sys.path.pop(0)
    return bench_bake


def _key_counts(action):
    """{(data path, index): number of keys} of an Action's first slot."""
    bag = actions.channelbag(action, action.slots[0])
    return {(fc.data_path, fc.array_index): len(fc.keyframe_points) for fc in bag.fcurves}


def _number(text):
    return float(text.replace(",", "").rstrip("×"))


def test_benchmark_figures_are_its_bakes_and_times(bench_bake, monkeypatch):
    """Both Walker modes and nla.bake run over the same 200 frames, each three times; the row keeps the
    fastest time of each and the ray casts of the bakes it ran, and the table's frames/s and ratio
    columns are those times (and agree with each other). What each bake did is seen by wrapping the
    benchmark's own walker_bake and nla_bake, which still run."""
    walker_runs, nla_runs = [], []
    real_walker, real_nla = bench_bake.walker_bake, bench_bake.nla_bake

    def walker_bake(scene, frames, paper, **extra):
        seconds, result = real_walker(scene, frames, paper, **extra)
        s = result.report["summary"]
        walker_runs.append(
            dict(
                asked=frames,
                paper=paper,
                seconds=seconds,
                frames=s["frames"],
                range=tuple(s["frame_range"]),
                mode=s["mode"],
                casts=s["ray_casts_per_frame"],
                keys=_key_counts(result.action),
            )
        )
        return seconds, result

    def nla_bake(ob, f0, f1):
        action = real_nla(ob, f0, f1)
        nla_runs.append(dict(range=(f0, f1), action_range=tuple(action.frame_range), keys=_key_counts(action)))
        return action

    monkeypatch.setattr(bench_bake, "walker_bake", walker_bake)
    monkeypatch.setattr(bench_bake, "nla_bake", nla_bake)
    lines = []
    rows, memory, cold = bench_bake.main(
        frames=[200], bones=60, tris=20000, quick=True, out=lines.append, check_frames=200
    )
    assert memory is None and cold is None and len(rows) == 1
    row = rows[0]
    assert row["frames"] == 200
    assert lines[0].startswith("scene: 60 bones, 20000 triangles, terrain 100 m square, built in ")

    # What ran: a 50-frame warm-up, then three paper and three full bakes of 200 frames, all over one
    # frame range, each keying every channel on every frame; then nla.bake three times over that range.
    # Then the playback check's full-mode bakes, three with --verify risky and three with all.
    expected = [(50, True)] + [(200, True)] * 3 + [(200, False)] * 3 + [(200, False)] * 6
    assert [(r["asked"], r["paper"]) for r in walker_runs] == expected
    timed = walker_runs[1:7]
    assert [r["mode"] for r in timed] == ["paper"] * 3 + ["full"] * 3  # full mode really planted the feet
    assert {r["frames"] for r in timed} == {200}
    ranges = {r["range"] for r in timed}
    assert len(ranges) == 1
    f0, f1 = ranges.pop()
    assert f1 - f0 + 1 == 200
    for r in timed:
        assert len(r["keys"]) > 60 and set(r["keys"].values()) == {200}, r["keys"]
    assert len(nla_runs) == 3
    for r in nla_runs:
        assert r["range"] == (f0, f1) and r["action_range"] == (f0, f1)
        assert len(r["keys"]) > 60 and set(r["keys"].values()) == {200}
    # nla.bake keys (at least) every pose channel Walker keys: the two bakes are of the same pose.
    pose_channels = {k for k in timed[0]["keys"] if k[0].startswith("pose.bones")}
    assert len(pose_channels) > 60 and pose_channels <= set(nla_runs[0]["keys"])

    # The row: the fastest of each, and the ray casts per frame of the bakes that ran.
    assert row["paper"] == min(r["seconds"] for r in timed[:3])
    assert row["full"] == min(r["seconds"] for r in timed[3:])
    assert math.isfinite(row["nla"]) and row["nla"] > 0
    assert row["paper_casts"] == timed[2]["casts"] and row["full_casts"] == timed[5]["casts"]
    # A few rays a frame (3.8 and 4.6 here: four contact points, some answered from remembered
    # triangles, and the course); full mode casts again under the feet it plants.
    assert 1 < row["paper_casts"] <= row["full_casts"] < 20

    # The progress line and the table row say the same frames/s, and the ratios are the times'.
    m = re.fullmatch(
        r"200 frames: paper (\d+) frames/s, full (\d+) frames/s, nla\.bake (\d+) frames/s "
        r"\(the fastest of 3\)",
        lines[1],
    )
    assert m, lines[1]
    said = [float(v) for v in m.groups()]
    table = lines[-1].splitlines()  # the table comes last, in one piece: a header, a rule and a row
    assert len(table) == 3 and table[0].startswith("| frames | Walker paper (frames/s) |"), lines[-1]
    cells = [c.strip() for c in table[2].strip("|").split("|")]
    assert len(cells) == 7 and cells[0] == "200"
    fps = np.array([_number(c) for c in cells[1:4]])
    want = 200 / np.array([row["paper"], row["full"], row["nla"]])
    np.testing.assert_allclose(fps, want, atol=0.5)  # rounded to whole frames per second
    np.testing.assert_allclose(said, want, atol=0.5)
    assert cells[4].endswith("×") and cells[5].endswith("×")
    ratios = np.array([_number(cells[4]), _number(cells[5])])
    np.testing.assert_allclose(ratios, [row["nla"] / row["paper"], row["nla"] / row["full"]], atol=0.05)
    np.testing.assert_allclose(ratios, fps[:2] / fps[2], rtol=0.02, atol=0.05)  # the columns agree
    # The check's share: the frames the report says it played, at most the default's budget, or all.
    for line, verify in zip(lines[2:4], ("risky", "all")):
        m = re.fullmatch(
            rf"playback check, --verify {verify}: (\d+) of 200 frames in ([\d.]+) s, ([\d.]+)% of the "
            r"([\d.]+) s full-mode bake \(([\d.]+) ms a frame\)",
            line,
        )
        assert m, line
        checked, check, share, bake = int(m[1]), float(m[2]), float(m[3]), float(m[4])
        assert checked == 200 if verify == "all" else 16 < checked <= 64
        assert 0 < check < bake and share == pytest.approx(100 * check / bake, rel=0.05)  # of figures rounded to 1 ms
        casts = [float(v) for v in cells[6].split(",")]
    np.testing.assert_allclose(casts, [row["paper_casts"], row["full_casts"]], atol=0.005)


def test_benchmark_memory_run_counts_the_keys_it_made(bench_bake):
    """The memory run, in a process of its own as the full benchmark makes it for each mode: it baked
    the frames asked, in the mode asked, and keyed every channel of the 60-bone rig on every frame."""
    mode, frames, seconds, traced, rise, keys = bench_bake._memory_process("full", 300, 60, 20000)
    assert (mode, frames) == ("full", 300)
    assert seconds > 0 and traced > 0 and rise >= 0
    assert keys == 300 * 249  # 60 bones' channels and the object's transform, one key a frame


def test_benchmark_cold_rows_are_first_bakes_in_fresh_processes(bench_bake, tmp_path):
    """The cold rows: Walker paper, Walker full and nla.bake, each in a process of its own over the
    frames asked (nla.bake over the paper bake's frames); the table's ratios are their times'."""
    rows = bench_bake.cold_rows(300, 60, [20000, 30000], 1, str(tmp_path))
    assert [r["triangles"] for r in rows] == [20000, 2 * 122 * 122] and {r["frames"] for r in rows} == {300}
    for r in rows:
        assert all(r[m] > 0 and r[m + "_mb"] >= 0 for m in ("paper", "full", "nla")), r
    lines = bench_bake.cold_table(rows, 1).splitlines()
    assert lines[0].startswith("| triangles | frames | Walker paper (s) | Walker full (s) | nla.bake (s) |")
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    assert cells[:2] == ["20,000", "300"] and len(cells) == 8
    np.testing.assert_allclose(
        [_number(c) for c in cells[2:5]], [rows[0][m] for m in ("paper", "full", "nla")], atol=5e-4
    )
    np.testing.assert_allclose(
        [_number(cells[5]), _number(cells[6])],
        [rows[0]["nla"] / rows[0]["paper"], rows[0]["nla"] / rows[0]["full"]],
        atol=0.05,
    )
    b, a = rows[1], rows[0]
    assert lines[-1] == (
        f"Each bake the first in a fresh process, the fastest of 1. 29,768 triangles take "
        f"{b['paper'] / a['paper']:.2f}× (paper) and {b['full'] / a['full']:.2f}× (full) the time of 20,000."
    )


def test_the_benchmark_terrain_of_triangles_is_its_quads_split_in_two(bench_bake, monkeypatch):
    """--triangles (through the variable its fresh processes inherit): the same vertices, each quad two
    triangles along its 0-2 diagonal, the same triangles' count; without it, quads."""
    quads = bench_bake.build_terrain(bpy.context.scene, 20, 100.0).data
    monkeypatch.setenv(bench_bake.TRIANGLES, "1")
    tris = bench_bake.build_terrain(bpy.context.scene, 20, 100.0).data
    sizes = [{p.loop_total for p in me.polygons} for me in (quads, tris)]
    assert sizes == [{4}, {3}] and len(tris.polygons) == 2 * len(quads.polygons) == 800
    assert [v.co[:] for v in tris.vertices] == [v.co[:] for v in quads.vertices]
    q, t = quads.polygons[21].vertices[:], tris.polygons[42].vertices[:] + tris.polygons[43].vertices[:]
    assert t == (q[0], q[1], q[2], q[0], q[2], q[3])


def test_the_live_benchmark_runs_and_its_ratios_are_its_own_times(clean_bpy, capsys):
    """benchmarks/bench_live.py on a few frames, once: it runs, prints its table, and each ratio is
    the two times it names (no timing is judged here)."""
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    try:
        import bench_live
    finally:
        sys.path.pop(0)
    bench_live.main(["--frames", "3", "--repeat", "1"])
    out = capsys.readouterr().out
    figures = json.loads(out.strip().splitlines()[-1])
    s, r = figures["seconds"], figures["ratios"]
    assert r["frame"] == s["live_frame"] / s["baked_frame"]
    assert r["path_replan"] == s["path_replan"] / s["bake"]
    assert r["settings_replan"] == s["settings_replan"] / s["path_replan"]
    assert set(figures["holds"]) == set(r) and "| live frame change |" in out
    assert not hasattr(bpy.types.Object, "walker")  # it unregistered what it registered


def test_the_rigify_benchmark_bakes_each_rig_side_by_side_and_its_ratios_are_its_times(clean_bpy, monkeypatch):
    """benchmarks/bench_rigify.py at a small size (200 frames, the flat walk, once): the metarig and the
    rig generated from it (its walks keyed in IK, and in FK, its IK_FK set to match) each baked warm in
    this process, with the other rig playing nothing, and cold in fresh processes; the table's seconds
    and ratios are the figures', each stage's seconds are within its bake's, only the generated rig's
    walks are posed by Blender, and the profile is of a bake. What each warm bake baked is seen by
    wrapping the benchmark's `bake`, which still runs."""
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    try:
        import bench_rigify
    finally:
        sys.path.pop(0)
    baked, real_bake = [], bench_rigify.bake

    def bake(ob, terrain, path, walks, settings):
        other = bpy.data.objects["metarig" if ob.name != "metarig" else "rig"]
        modes = {s: ob.pose.bones[f"thigh_parent.{s}"]["IK_FK"] for s in "LR"} if ob.name != "metarig" else None
        walk = walks["flat"].name
        result = real_bake(ob, terrain, path, walks, settings)
        s = result.report["summary"]
        baked.append((ob.name, walk, modes, other.animation_data.action, s["mode"], tuple(s["frame_range"])))
        return result

    monkeypatch.setattr(bench_rigify, "bake", bake)
    lines = []
    code = bench_rigify.main(["--frames", "200", "--repeat", "1", "--roles", "flat", "--tris", "20000"], lines.append)
    figures = json.loads(lines[-1])
    assert figures["frames"] == 200 and figures["bones"] == 706

    # The warm bakes, then the profiled one: each rig with its own walks, its legs in their mode.
    ik, fk = {"L": 0.0, "R": 0.0}, {"L": 1.0, "R": 1.0}
    assert baked == [
        ("metarig", "metarig_walk_flat", None, None, "full", (1, 200)),
        ("rig", "rig_walk_flat_IK", ik, None, "full", (1, 200)),
        ("rig", "rig_walk_flat_FK", fk, None, "full", (1, 200)),
        ("rig", "rig_walk_flat_IK", ik, None, "full", (1, 200)),
    ]
    # The cold bakes: each in a process of its own.
    assert len(set(figures["cold_pids"])) == 3 and os.getpid() not in figures["cold_pids"]

    ratios = figures["ratios"]
    for when in ("cold", "warm"):
        runs = figures[when]
        for which, run in runs.items():
            st = run["stages"]
            assert 0 < st["check"] and sum(st.values()) < run["seconds"], (when, which, run)
            assert (st["posed"] > 0) == (which != "metarig") and (st["controls"] > 0) == (which != "metarig")
        for legs in ("IK", "FK"):
            assert ratios[when][legs] == runs[legs]["seconds"] / runs["metarig"]["seconds"]
    assert figures["holds"] == all(r <= 3 for when in ratios.values() for r in when.values())
    assert code == (0 if figures["holds"] else 1)

    # The table says the same seconds and ratios, a row a leg mode.
    table = next(line for line in lines if line.startswith("| legs |")).splitlines()
    assert len(table) == 4
    for row, legs in zip(table[2:], ("IK", "FK")):
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[:2] == [legs, "200"] and cells[-1] == "≤ 3×"
        c, w = figures["cold"], figures["warm"]
        want = [c["metarig"]["seconds"], c[legs]["seconds"], ratios["cold"][legs]]
        want += [w["metarig"]["seconds"], w[legs]["seconds"], ratios["warm"][legs]]
        np.testing.assert_allclose([_number(x) for x in cells[2:8]], want, atol=5e-3)
    stages = next(line for line in lines if line.startswith("| bake |")).splitlines()
    assert [row.split("|")[1].strip() for row in stages[2:]] == [
        f"{which} {when}" for when in ("cold", "warm") for which in ("metarig", "IK", "FK")
    ]
    # The profile: 15 functions of the bake, Blender's posing of the walks among them.
    profile = figures["profile"].splitlines()
    assert "due to restriction <15>" in figures["profile"]
    assert sum(1 for line in profile if re.search(r"\.py:\d+\(", line)) == 15
    assert any("driven.py" in line and "(posed)" in line for line in profile)
