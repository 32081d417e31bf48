"""Bake speed: Walker (paper and full mode) against Blender's own NLA bake of the same five walks.

    .venv/bpy-5.0.1/bin/python -u benchmarks/bench_bake.py

A 60-bone rig (the demo rig's legs, spine and arms, plus hands, fingers, extra spine segments, jaw,
eyes, all quaternion bones, every one keyed in all five walks), a terrain of 500 x 500 quads
(500,000 triangles) of smooth hills, and a spiral path long enough for the longest bake. Each size
is baked by Walker in paper mode and in full mode (whole `bake()` calls: reading the rig, walks,
terrain and path included), and by `bpy.ops.nla.bake` of the five walks stacked as Replace strips
whose influences are keyed, frame by frame, from Walker's own weights and sides. Each bake is timed
three times (--repeat) and the fastest kept, Walker's and Blender's alike. Then a 100k-frame paper
bake and a 100k-frame full bake measure peak memory above the loaded scene. Then the cold rows: over
terrains of 50,000, 500,000 and 4,000,000 triangles (--cold-tris) at 4,000 frames, each bake the first in
a fresh process (Walker paper and full as their reports' bake_seconds, and nla.bake), the fastest of
five rounds (--cold-repeat), with the rise of the peak resident size over it. --triangles splits every
quad of the terrain in two: a terrain of triangles alone, as a scan is, with the same triangles' count.

Memory: `tracemalloc` for Python allocations (numpy's included: Walker's own working memory) and the
rise of the process's peak resident size over the bake (on Linux the peak is reset to the loaded scene
first, through /proc/self/clear_refs; elsewhere `ru_maxrss`, a peak since the process began), which
also counts what Blender allocates: the keys of the new Action, and the copy of them Blender evaluates.
"""

import argparse
import gc
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _path in (ROOT, os.path.join(ROOT, "tests")):  # the add-on, and the tests' NLA stack builders
    if _path not in sys.path:
        sys.path.insert(0, _path)

import bpy  # noqa: E402
import builders  # noqa: E402
import numpy as np  # noqa: E402

from walker_addon.blender import actions, demo  # noqa: E402
from walker_addon.core.pose import ROLES  # noqa: E402
from walker_addon.pipeline import Settings, bake, checks  # noqa: E402

CONTACTS = {
    "left_heel": "heel.L:head",
    "left_toe": "toe.L:tail",
    "right_heel": "heel.R:head",
    "right_toe": "toe.R:tail",
}
FPS = 25
SPEED = 1.4  # m/s, about the flat walk's: the path length needed for a number of frames
TRIANGLES = "WALKER_BENCH_TRIANGLES"  # set: the terrain is of triangles alone (--triangles), in every process


# ------------------------------------------------------------------------------------------ scene


def extra_bones(count):
    """(name, parent, head, tail) of `count` bones beyond the demo rig's 19: hands and fingers first,
    then spine segments, jaw, eyes, tail."""
    out = []
    for side, x in (("L", 1.0), ("R", -1.0)):
        out.append((f"hand.{side}", f"forearm.{side}", (0.45 * x, 0.0, 1.0), (0.52 * x, 0.0, 0.95)))
        for k, finger in enumerate(("thumb", "index", "middle", "ring", "pinky")):
            parent = f"hand.{side}"
            for j in range(3):
                name = f"{finger}.{j + 1:02d}.{side}"
                y = -0.04 + 0.02 * k
                head = (0.52 * x + 0.025 * j * x, y, 0.95 - 0.02 * j)
                out.append((name, parent, head, (head[0] + 0.025 * x, y, head[2] - 0.02)))
                parent = name
    out += [
        ("spine.001", "spine", (0.0, 0.0, 1.15), (0.0, 0.0, 1.2)),
        ("spine.002", "spine.001", (0.0, 0.0, 1.2), (0.0, 0.0, 1.25)),
        ("jaw", "head", (0.0, -0.05, 1.6), (0.0, -0.1, 1.55)),
        ("eye.L", "head", (0.03, -0.08, 1.65), (0.03, -0.1, 1.65)),
        ("eye.R", "head", (-0.03, -0.08, 1.65), (-0.03, -0.1, 1.65)),
        ("tail", "hips", (0.0, 0.1, 0.95), (0.0, 0.3, 0.9)),
    ]
    for k in range(max(0, count - len(out))):
        out.append((f"extra.{k:03d}", "chest", (0.0, 0.05, 1.3 + 0.01 * k), (0.0, 0.1, 1.3 + 0.01 * k)))
    return out[:count]


def build_rig(scene, bones):
    """The demo rig and its five walks, grown to `bones` bones, each extra one keyed in every walk."""
    rig = demo.build_rig(scene)
    walks = demo.build_walks(rig)
    extra = extra_bones(bones - len(rig.data.bones))
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    eb = rig.data.edit_bones
    for name, parent, head, tail in extra:
        b = eb.new(name)
        b.head, b.tail, b.parent = head, tail, eb[parent]
    bpy.ops.object.mode_set(mode="OBJECT")
    for pb in rig.pose.bones:
        pb.rotation_mode = "QUATERNION"
    for k, role in enumerate(ROLES):
        action = walks[role]
        fs, fe = (int(round(x)) for x in action.frame_range)
        frames = np.arange(fs, fe + 1, dtype=float)
        phase = (frames - fs) / (fe - fs)
        bag = actions.channelbag(action, action.slots[0])
        for i, (name, *_rest) in enumerate(extra):
            rng = np.random.default_rng(i)
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            angle = 0.15 + 0.1 * k + 0.2 * np.sin(2 * math.pi * phase + rng.uniform(0, 6))
            q = np.column_stack([np.cos(angle / 2), np.sin(angle / 2)[:, None] * axis])
            for c in range(4):
                actions.write_fcurve(bag, f'pose.bones["{name}"].rotation_quaternion', c, frames, q[:, c], name)
    return rig, walks


def build_terrain(scene, quads, size):
    """A `quads` x `quads` grid of `size` metres, smooth hills up to about 20 degrees; each quad two
    triangles where the TRIANGLES variable is set (--triangles)."""
    c = np.linspace(-size / 2, size / 2, quads + 1)
    x, y = np.meshgrid(c, c)
    k = 2 * math.pi / 60.0
    z = 3.0 * np.sin(k * x) * np.cos(0.8 * k * y) + 1.5 * np.sin(0.45 * k * (x + y) + 1.0)
    return demo.height_field(scene, "Terrain", c, z, triangles=bool(os.environ.get(TRIANGLES)))


def build_path(scene, length, size):
    """An Archimedean spiral of at least `length` metres inside the terrain, as a Bezier curve."""
    r0, r1 = 0.05 * size, 0.42 * size
    turns = max(length * 1.1 / (math.pi * (r0 + r1)), 0.25)
    t = np.linspace(0.0, 1.0, max(int(turns * 36), 8) + 1)  # a point every 10 degrees
    r, a = r0 + (r1 - r0) * t, 2 * math.pi * turns * t
    cu = bpy.data.curves.new("Path", "CURVE")
    cu.dimensions = "3D"
    sp = cu.splines.new("BEZIER")
    sp.bezier_points.add(len(t) - 1)
    for bp, x, y in zip(sp.bezier_points, r * np.cos(a), r * np.sin(a)):
        bp.co = (x, y, 0.0)
        bp.handle_left_type = bp.handle_right_type = "AUTO"
    ob = bpy.data.objects.new("Path", cu)
    scene.collection.objects.link(ob)
    return ob


def build_scene(bones=60, tris=500_000, frames=16_000):
    """Reset bpy and build the rig, its walks, the terrain and a path for `frames` frames."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base, scene.frame_start = FPS, 1.0, 1
    quads = max(int(round(math.sqrt(tris / 2))), 2)
    length = frames / FPS * SPEED
    size = max(100.0, 1.1 * math.sqrt(length / 0.0546))  # spiral rings about 10 m apart at most
    rig, walks = build_rig(scene, bones)
    terrain = build_terrain(scene, quads, size)
    path = build_path(scene, length, size)
    return dict(armature=rig, walks=walks, terrain=terrain, path=path, triangles=2 * quads * quads, size=size)


# ------------------------------------------------------------------------------------------- NLA


def nla_rig(rig, walks, rows, f0):
    """A copy of the rig playing the five walks as Replace strips, influences keyed on every frame from
    Walker's own report rows: flat 1, the side walk w_lr (left_high where φ >= 0, else right_high),
    the along walk w_fb (uphill where θ >= 0, else downhill), the others 0 — eq. 2-3 as an NLA stack."""
    ob = builders.nla_twin(rig)
    frames = np.array([r["frame"] for r in rows], dtype=float)
    w_fb, w_lr = np.array([r["w_fb"] for r in rows]), np.array([r["w_lr"] for r in rows])
    up, left = np.array([r["theta"] >= 0 for r in rows]), np.array([r["phi"] >= 0 for r in rows])
    influence = {
        "flat": np.ones(len(rows)),
        "cross_left_high": np.where(left, w_lr, 0.0),
        "cross_right_high": np.where(left, 0.0, w_lr),
        "uphill": np.where(up, w_fb, 0.0),
        "downhill": np.where(up, 0.0, w_fb),
    }
    cycle = walks["flat"].frame_range[1] - walks["flat"].frame_range[0]
    for role in ("flat", "cross_left_high", "cross_right_high", "uphill", "downhill"):  # bottom to top
        strip = builders.replace_strip(ob, walks[role], role, f0, cycle, len(rows), role == "flat")
        strip.keyframe_insert("influence", frame=f0)
        fc = strip.fcurves.find("influence")
        fc.keyframe_points.clear()
        fc.keyframe_points.add(len(rows))
        fc.keyframe_points.foreach_set("co", np.column_stack([frames, influence[role]]).astype(np.float32).ravel())
        fc.keyframe_points.foreach_set("interpolation", np.full(len(rows), 1, dtype=np.int32))  # LINEAR
        fc.update()
    return ob


def nla_bake(ob, f0, f1):
    """bpy.ops.nla.bake of the pose over frames f0..f1, the object selected and active."""
    view_layer = bpy.context.view_layer
    for other in view_layer.objects:
        other.select_set(False)
    ob.select_set(True)
    view_layer.objects.active = ob
    with bpy.context.temp_override(active_object=ob, object=ob, selected_objects=[ob], selected_editable_objects=[ob]):
        bpy.ops.nla.bake(
            frame_start=f0,
            frame_end=f1,
            step=1,
            only_selected=False,
            visual_keying=False,
            use_current_action=False,
            bake_types={"POSE"},
        )
    return ob.animation_data.action


# ------------------------------------------------------------------------------------------- runs


def walker_bake(scene, frames, paper, **extra):
    s = Settings(
        contacts=CONTACTS,
        frame_end=frames,
        paper=paper,
        replace=True,
        action_name=f"bench_{'paper' if paper else 'full'}",
        **extra,
    )
    t0 = time.perf_counter()
    result = bake(scene["armature"], scene["terrain"], scene["path"], scene["walks"], s)
    return time.perf_counter() - t0, result


def check_share(scene, frames, verify):
    """(seconds of the whole full-mode bake, seconds of its playback check, frames checked) of one bake
    of `frames` frames with Settings.verify `verify`; the check is timed by wrapping checks.grounding."""
    timed, real = [], checks.grounding

    def grounding(job, course, placed):
        t0 = time.perf_counter()
        played = real(job, course, placed)
        timed.append(time.perf_counter() - t0)
        return played

    checks.grounding = grounding
    try:
        seconds, result = walker_bake(scene, frames, False, verify=verify)
    finally:
        checks.grounding = real
    return seconds, timed[0], result.report["summary"]["playback"]["frames_checked"]


def rss_mb():
    """The process's peak resident size so far, MB (ru_maxrss is in kB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1 << 20) if sys.platform == "darwin" else peak / 1024


def _status_mb(field):
    """A /proc/self/status figure (VmRSS, VmHWM) in MB; None where there is none (not Linux)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def rss_start():
    """The resident size now, with the peak reset to it where Linux allows (writing 5 to clear_refs),
    so the rise is measured from the loaded scene and not from an earlier, larger bake's peak."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return rss_mb()
    now = _status_mb("VmRSS")
    return rss_mb() if now is None else now


def rss_peak():
    hwm = _status_mb("VmHWM")
    return rss_mb() if hwm is None else hwm


def memory_run(scene, frames, paper):
    """Peak memory of one bake of `frames` frames above the loaded scene: (mode, frames, seconds,
    tracemalloc MB, RSS MB, keys)."""
    gc.collect()
    before = rss_start()
    tracemalloc.start()
    try:
        seconds, result = walker_bake(scene, frames, paper)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    n = result.report["summary"]["frames"]
    rise = rss_peak() - before
    bag = actions.channelbag(result.action, result.action.slots[0])
    keys = sum(len(fc.keyframe_points) for fc in bag.fcurves)
    bpy.data.actions.remove(result.action)
    return "paper" if paper else "full", n, seconds, peak / 2**20, rise, keys


def _memory_process(mode, frames, bones, tris):
    """memory_run in a process of its own: pages an earlier bake freed but kept would hide the rise."""
    done = subprocess.run(
        [
            sys.executable,
            "-u",
            os.path.abspath(__file__),
            "--memory-run",
            mode,
            "--memory-frames",
            str(frames),
            "--bones",
            str(bones),
            "--tris",
            str(tris),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    return tuple(json.loads(done.stdout.strip().splitlines()[-1]))


def cold_run(mode, frames, bones, tris, rows_file):
    """One bake, the first of this fresh process, over a scene it builds first: Walker's `bake()` in
    paper or full mode (timed as its report's `bake_seconds`: reading, checks, playback verification and
    writing), the paper bake writing its report's rows to `rows_file`; or `nla.bake` of the rows that
    file holds. (mode, triangles, frames, seconds, MB rise of the peak resident size over the bake)."""
    scene = build_scene(bones, tris, frames + 200)
    if mode == "nla":
        with open(rows_file) as f:
            rows = json.load(f)
        ob = nla_rig(scene["armature"], scene["walks"], rows, rows[0]["frame"])
        gc.collect()
        before = rss_start()
        t0 = time.perf_counter()
        nla_bake(ob, rows[0]["frame"], rows[-1]["frame"])
        seconds, n = time.perf_counter() - t0, len(rows)
    else:
        gc.collect()
        before = rss_start()
        _, result = walker_bake(scene, frames, mode == "paper")
        seconds, n = result.report["summary"]["bake_seconds"], result.report["summary"]["frames"]
        if mode == "paper":
            with open(rows_file, "w") as f:
                json.dump(
                    [{k: r[k] for k in ("frame", "w_fb", "w_lr", "theta", "phi")} for r in result.report["frames"]], f
                )
    return mode, scene["triangles"], n, seconds, rss_peak() - before


def _cold_process(mode, frames, bones, tris, rows_file):
    """cold_run in a process of its own."""
    done = subprocess.run(
        [sys.executable, "-u", os.path.abspath(__file__), "--cold-run", mode, "--frames", str(frames)]
        + ["--bones", str(bones), "--tris", str(tris), "--rows-file", rows_file],
        capture_output=True,
        text=True,
        check=True,
        timeout=1800,
    )
    return tuple(json.loads(done.stdout.strip().splitlines()[-1]))


def cold_rows(frames, bones, sizes, repeat, rows_dir):
    """Per terrain size, the fastest of `repeat` fresh processes for each of Walker paper, Walker full and
    nla.bake (the paper bake's rows first, in a file of `rows_dir`'s: nla.bake keys them): {triangles,
    frames, paper, full, nla seconds, paper_mb, full_mb, nla_mb}. Each round bakes every size in every
    mode once, so the sizes compared meet the shared machine alike, whatever its load does meanwhile."""
    rows = {tris: {} for tris in sizes}
    for _ in range(repeat):
        for tris, row in rows.items():
            rows_file = os.path.join(rows_dir, f"rows_{tris}.json")
            for mode in ("paper", "full", "nla"):
                _, row["triangles"], row["frames"], seconds, rise = _cold_process(mode, frames, bones, tris, rows_file)
                if seconds < row.get(mode, math.inf):
                    row[mode], row[mode + "_mb"] = seconds, rise
    return list(rows.values())


def main(
    frames=(1000, 4000, 16000),
    bones=60,
    tris=500_000,
    memory_frames=100_000,
    quick=False,
    out=print,
    repeat=3,
    check_frames=4000,
    cold_frames=4000,
    cold_tris=(50_000, 500_000, 4_000_000),
    cold_repeat=5,
):
    """Run the benchmark; returns its warm rows, its memory runs and its cold rows. `quick` leaves out
    the memory run and the cold rows. Every bake, Walker's and Blender's alike, is timed `repeat` times
    (the cold ones in `cold_repeat` fresh processes: each meets the shared machine's load alone) and the
    fastest kept (on a shared machine the slower runs measure the other work)."""
    longest = max(list(frames) + ([] if quick or not memory_frames else [memory_frames]))
    t0 = time.perf_counter()
    scene = build_scene(bones, tris, longest + 200)
    out(
        f"scene: {len(scene['armature'].data.bones)} bones, {scene['triangles']} triangles, "
        f"terrain {scene['size']:.0f} m square, built in {time.perf_counter() - t0:.1f} s"
    )
    walker_bake(scene, 50, True)  # warm-up: first-call costs (imports, Python caches) out of the figures
    rows = []
    for n in frames:
        row = {"frames": n}
        for paper in (True, False):
            mode = "paper" if paper else "full"
            for _ in range(repeat):
                seconds, result = walker_bake(scene, n, paper)
                summary = result.report["summary"]
                assert summary["frames"] == n, f"the path is too short: {summary['frames']} frames of {n}"
                row[mode] = min(row.get(mode, math.inf), seconds)
            row[mode + "_casts"] = summary["ray_casts_per_frame"]
            if paper:
                rows_ = result.report["frames"]
        for _ in range(repeat):
            ob = nla_rig(scene["armature"], scene["walks"], rows_, rows_[0]["frame"])
            t0 = time.perf_counter()
            action = nla_bake(ob, rows_[0]["frame"], rows_[-1]["frame"])
            row["nla"] = min(row.get("nla", math.inf), time.perf_counter() - t0)
            bpy.data.actions.remove(action)
            bpy.data.objects.remove(ob)
        rows.append(row)
        out(
            f"{n} frames: paper {n / row['paper']:.0f} frames/s, full {n / row['full']:.0f} frames/s, "
            f"nla.bake {n / row['nla']:.0f} frames/s (the fastest of {repeat})"
        )
    for verify in ("risky", "all") if check_frames else ():
        seconds, check, n = min(check_share(scene, check_frames, verify) for _ in range(repeat))
        out(
            f"playback check, --verify {verify}: {n} of {check_frames} frames in {check:.3f} s, "
            f"{check / seconds:.1%} of the {seconds:.3f} s full-mode bake ({check / n * 1000:.2f} ms a frame)"
        )
    memory = (
        None
        if quick or not memory_frames
        else [_memory_process(m, memory_frames, bones, tris) for m in ("paper", "full")]
    )
    cold = None
    if not quick and cold_tris:
        with tempfile.TemporaryDirectory() as tmp:
            cold = cold_rows(cold_frames, bones, cold_tris, cold_repeat, tmp)
    out("")
    out(table(rows, memory))
    if cold:
        out("")
        out(cold_table(cold, cold_repeat))
    return rows, memory, cold


def table(rows, memory):
    lines = [
        "| frames | Walker paper (frames/s) | Walker full (frames/s) | nla.bake (frames/s) | paper / nla "
        "| full / nla | ray casts per frame (paper, full) |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        n = r["frames"]
        lines.append(
            f"| {n} | {n / r['paper']:,.0f} | {n / r['full']:,.0f} | {n / r['nla']:,.0f} | "
            f"{r['nla'] / r['paper']:.1f}× | {r['nla'] / r['full']:.1f}× | "
            f"{r['paper_casts']:.2f}, {r['full_casts']:.2f} |"
        )
    if len(rows) > 1:
        a, b = rows[0], rows[-1]
        lines.append("")
        lines.append(
            f"{b['frames']} frames take {b['paper'] / a['paper']:.1f}× (paper) and "
            f"{b['full'] / a['full']:.1f}× (full) the time of {a['frames']} frames."
        )
    for mode, n, seconds, traced, rss, keys in memory or []:
        lines.append("")
        lines.append(
            f"{n:,} frames, {mode} mode: {seconds:.1f} s (under tracemalloc), peak {traced:.0f} MB of "
            f"Python allocations (tracemalloc) and {rss:.0f} MB rise of the peak resident size above the "
            f"loaded scene, which holds Blender's {keys:,} keys and its evaluated copy of them."
        )
    return "\n".join(lines)


def cold_table(rows, repeat):
    """The cold rows as a table, and how the largest terrain's times and memory compare."""
    lines = [
        "| triangles | frames | Walker paper (s) | Walker full (s) | nla.bake (s) | paper / nla | full / nla "
        "| peak memory rise, paper / full (MB) |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        lines.append(
            f"| {r['triangles']:,} | {r['frames']:,} | {r['paper']:.3f} | {r['full']:.3f} | {r['nla']:.3f} | "
            f"{r['nla'] / r['paper']:.1f}× | {r['nla'] / r['full']:.1f}× | {r['paper_mb']:.0f} / {r['full_mb']:.0f} |"
        )
    lines += ["", f"Each bake the first in a fresh process, the fastest of {repeat}."]
    if len(rows) > 1:
        a, b = rows[-2], rows[-1]
        lines[-1] += (
            f" {b['triangles']:,} triangles take {b['paper'] / a['paper']:.2f}× (paper) and "
            f"{b['full'] / a['full']:.2f}× (full) the time of {a['triangles']:,}."
        )
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[1000, 4000, 16000])
    ap.add_argument("--bones", type=int, default=60)
    ap.add_argument("--tris", type=int, default=500_000)
    ap.add_argument("--memory-frames", type=int, default=100_000, help="0: no memory run")
    ap.add_argument("--check-frames", type=int, default=4000, help="frames of the playback check's bakes; 0: none")
    ap.add_argument("--repeat", type=int, default=3, help="times each bake is timed; the fastest is kept")
    ap.add_argument("--cold-frames", type=int, default=4000, help="frames of the cold bakes")
    ap.add_argument("--cold-repeat", type=int, default=5, help="fresh processes each cold bake is timed in")
    ap.add_argument("--cold-tris", type=int, nargs="*", default=[50_000, 500_000, 4_000_000], help="none: no cold rows")
    ap.add_argument("--triangles", action="store_true", help="a terrain of triangles alone, as a scan's")
    ap.add_argument("--memory-run", choices=("paper", "full"), help=argparse.SUPPRESS)  # one memory run, as JSON
    ap.add_argument("--cold-run", choices=("paper", "full", "nla"), help=argparse.SUPPRESS)  # one cold run, as JSON
    ap.add_argument("--rows-file", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.triangles:
        os.environ[TRIANGLES] = "1"  # the fresh processes of the memory and cold rows build the same terrain
    if a.cold_run:
        print(json.dumps(cold_run(a.cold_run, a.frames[0], a.bones, a.tris, a.rows_file)))
    elif a.memory_run:
        built = build_scene(a.bones, a.tris, a.memory_frames + 200)
        print(json.dumps(memory_run(built, a.memory_frames, a.memory_run == "paper")))
    else:
        main(
            a.frames,
            a.bones,
            a.tris,
            a.memory_frames,
            repeat=max(1, a.repeat),
            check_frames=a.check_frames,
            cold_frames=a.cold_frames,
            cold_tris=a.cold_tris,
            cold_repeat=max(1, a.cold_repeat),
        )
