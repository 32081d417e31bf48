"""Issue 15's cost: a bake of a rig Rigify generated against the same bake on its metarig (at most 3x).

    .venv/bpy-5.0.1/bin/python -u benchmarks/bench_rigify.py [--frames 4000] [--repeat 3]

The metarig demo (`retarget.build_demo(scene, "rigify-metarig")` and its five walks) over
bench_bake's terrain (--tris triangles of smooth hills; 50,000 by default, about the demo terrain's
51,200) and its spiral path, long enough for --frames frames; the rig Rigify generates from the
metarig (`rigify.generate`, 706 bones), and the metarig's walks moved onto its controls twice
(`rigify.walks_on_controls`): legs in IK, and legs in FK. Each bake is a whole full-mode `bake()` of
frames 1 to --frames (reading, posing the walks, checks, the playback check and writing), with the
rig's IK_FK set to the walks' mode first.

- cold: the scene saved to a temporary .blend; each bake the first in a fresh process that opens it
  (its Python off, as the command line opens a file), timed as its report's bake_seconds, the fastest
  of --repeat processes.
- warm: in the process that built the scene (which played every walk on both rigs), the fastest of
  --repeat bakes.

Each row sets a generated rig's bake (IK legs, FK legs) against the metarig's, cold and warm, and the
ratio. Then where each bake's time goes, measured by wrapping the stages (the same run's bakes): the
walks posed by Blender (`blender/driven.posed`, a frame_set per sample), the controls' channels
(`drive.control_channels`: the control-space blend and the placing controls solved), the playback
check (`checks.grounding`, frame_set on the frames it checks) and the rest; and cProfile's top 15 by
cumulative time of one more warm bake of the generated rig, IK legs. Prints the figures as JSON last;
exits 1 when a ratio is over 3x.
"""

import argparse
import cProfile
import io
import json
import math
import os
import pstats
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCHMARKS = os.path.join(ROOT, "benchmarks")
for _path in (ROOT, BENCHMARKS):  # the add-on, and bench_bake's terrain and path
    if _path not in sys.path:
        sys.path.insert(0, _path)

import bench_bake  # noqa: E402
import bpy  # noqa: E402

from walker_addon.blender import driven, retarget, rigify  # noqa: E402
from walker_addon.core.pose import ROLES  # noqa: E402
from walker_addon.pipeline import Settings, bake, checks, drive  # noqa: E402

LIMIT = 3.0  # issue 15: a generated rig's bake at most this many times its metarig's
RIGS = ("metarig", "IK", "FK")  # the metarig, and the generated rig with its walks keyed in each leg mode
LEGS = ("IK", "FK")
STAGES = {  # what the time of a bake is split into: (module, function) wrapped while it bakes
    "posed": (driven, "posed"),
    "controls": (drive, "control_channels"),
    "check": (checks, "grounding"),
}
PROFILED = 15  # rows of the profile, by cumulative time


# ------------------------------------------------------------------------------------------ scene


def build_scene(frames, tris, roles=ROLES):
    """The metarig demo over bench_bake's terrain and a path for `frames` frames, the rig generated from
    the metarig, and the `roles` walks on each: {"metarig": ob, "rig": ob, "terrain", "path", "walks":
    {"metarig" | "IK" | "FK": {role: Action}}}."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    built = retarget.build_demo(scene, "rigify-metarig")
    for ob in (built["terrain"], built["path"]):  # the demo's ground and path, too short for the bake
        bpy.data.objects.remove(ob)
    bpy.context.view_layer.update()
    length = (frames + 200) / bench_bake.FPS * bench_bake.SPEED
    size = max(100.0, 1.1 * math.sqrt(length / 0.0546))  # as bench_bake.build_scene: rings 10 m apart at most
    quads = max(int(round(math.sqrt(tris / 2))), 2)
    terrain = bench_bake.build_terrain(scene, quads, size)
    path = bench_bake.build_path(scene, length, size)
    metarig = built["armature"]
    meta_walks = {role: built["walks"][role] for role in roles}
    rig = rigify.generate(metarig)
    walks = {"metarig": meta_walks}
    for legs in LEGS:
        walks[legs] = rigify.walks_on_controls(metarig, rig, meta_walks, {"L": legs, "R": legs}, f"_{legs}")
    return dict(metarig=metarig, rig=rig, terrain=terrain, path=path, walks=walks, triangles=2 * quads * quads)


def save_scene(built, path):
    """The scene saved to `path`, with the names of its objects and walks in the scene, for a fresh
    process to find (scene_in)."""
    names = {k: built[k].name for k in ("metarig", "rig", "terrain", "path")}
    names["walks"] = {which: {r: a.name for r, a in w.items()} for which, w in built["walks"].items()}
    names["triangles"] = built["triangles"]
    bpy.context.scene["bench_rigify"] = json.dumps(names)
    bpy.ops.wm.save_as_mainfile(filepath=path, copy=True)


def scene_in(path):
    """The scene save_scene saved, opened as the command line opens a file (its Python off)."""
    bpy.ops.wm.open_mainfile(filepath=path, load_ui=False, use_scripts=False)
    names = json.loads(bpy.context.scene["bench_rigify"])
    built = {k: bpy.data.objects[names[k]] for k in ("metarig", "rig", "terrain", "path")}
    built["walks"] = {which: {r: bpy.data.actions[a] for r, a in w.items()} for which, w in names["walks"].items()}
    built["triangles"] = names["triangles"]
    return built


# ------------------------------------------------------------------------------------------- runs


def staged(call):
    """(what `call()` gave, {stage: seconds spent in it}), each of STAGES wrapped while it runs."""
    spent = {stage: 0.0 for stage in STAGES}
    real = {stage: getattr(module, name) for stage, (module, name) in STAGES.items()}

    def wrapped(stage):
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return real[stage](*args, **kwargs)
            finally:
                spent[stage] += time.perf_counter() - t0

        return timed

    for stage, (module, name) in STAGES.items():
        setattr(module, name, wrapped(stage))
    try:
        return call(), spent
    finally:
        for stage, (module, name) in STAGES.items():
            setattr(module, name, real[stage])


def rig_bake(built, which, frames):
    """One full-mode bake of frames 1..`frames` of the metarig or of the generated rig with its walks
    keyed in `which` legs, that rig's IK_FK set to them first and the other rig playing nothing (an
    armature playing an Action is evaluated on every frame_set, the generated rig's at 3 times the cost
    of the rest of the scene): (seconds as its report says, {stage: seconds}, its report's summary)."""
    ob, other = (built[k] for k in (("metarig", "rig") if which == "metarig" else ("rig", "metarig")))
    other.animation_data.action = None
    if which in LEGS:
        rigify.set_modes(ob, "thigh_parent", {"L": which, "R": which})
    s = Settings(frame_start=1, frame_end=frames, replace=True, action_name=f"bench_{which}")
    result, spent = staged(lambda: bake(ob, built["terrain"], built["path"], built["walks"][which], s))
    summary = result.report["summary"]
    if summary["mode"] != "full" or summary["frames"] != frames:
        raise RuntimeError(f"the {which} bake baked {summary['frames']} frames in {summary['mode']} mode")
    return summary["bake_seconds"], spent, summary


def cold_run(blend, which, frames):
    """The first bake of this fresh process, of the scene in `blend`: (which, frames, seconds, {stage:
    seconds}, this process's id)."""
    built = scene_in(blend)
    seconds, spent, summary = rig_bake(built, which, frames)
    return which, summary["frames"], seconds, spent, os.getpid()


def _cold_process(blend, which, frames):
    """cold_run in a process of its own."""
    done = subprocess.run(
        [sys.executable, "-u", os.path.abspath(__file__), "--cold-run", which, "--blend", blend]
        + ["--frames", str(frames)],
        capture_output=True,
        text=True,
        check=True,
        timeout=1200,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def fastest(runs):
    """The run (seconds, {stage: seconds}, ...) of least seconds."""
    return min(runs, key=lambda run: run[0])


def profile(built, which, frames):
    """cProfile's top PROFILED functions by cumulative time over one bake, as pstats prints them (the
    benchmark's own wrappers left out)."""
    profiler = cProfile.Profile()
    profiler.enable()
    try:
        rig_bake(built, which, frames)
    finally:
        profiler.disable()
    text = io.StringIO()
    stats = pstats.Stats(profiler, stream=text).strip_dirs().sort_stats("cumulative")
    stats.print_stats(r"^(?!bench_rigify\.py)", PROFILED)
    return text.getvalue().strip()


def measure(frames, tris, repeat, roles=ROLES, out=print):
    """The figures: {"cold" | "warm": {rig: {"seconds", "stages"}}, "ratios": {"cold" | "warm": {legs:
    ratio}}, "cold_pids", "profile", ...}."""
    t0 = time.perf_counter()
    built = build_scene(frames, tris, roles)
    rig = built["rig"]
    out(
        f"scene: the metarig ({len(built['metarig'].pose.bones)} bones) and the rig generated from it "
        f"({len(rig.pose.bones)} bones), {len(roles)} walks on each, legs in IK and in FK, "
        f"{built['triangles']} triangles, built in {time.perf_counter() - t0:.1f} s"
    )
    figures = {"frames": frames, "triangles": built["triangles"], "bones": len(rig.pose.bones), "repeat": repeat}
    figures["warm"] = {}
    for which in RIGS:
        seconds, spent, _ = fastest([rig_bake(built, which, frames) for _ in range(repeat)])
        figures["warm"][which] = {"seconds": seconds, "stages": spent}
        out(f"warm {which}: {seconds:.3f} s (the fastest of {repeat})")
    figures["profile"] = profile(built, "IK", frames)
    with tempfile.TemporaryDirectory() as tmp:
        blend = os.path.join(tmp, "rigify_bench.blend")
        save_scene(built, blend)
        figures["cold"], figures["cold_pids"] = {}, []
        for which in RIGS:
            runs = [_cold_process(blend, which, frames) for _ in range(repeat)]
            _, n, seconds, spent, _ = min(runs, key=lambda run: run[2])
            assert n == frames
            figures["cold"][which] = {"seconds": seconds, "stages": spent}
            figures["cold_pids"] += [run[4] for run in runs]
            out(f"cold {which}: {seconds:.3f} s (the fastest of {repeat} fresh processes)")
    figures["ratios"] = {
        when: {legs: figures[when][legs]["seconds"] / figures[when]["metarig"]["seconds"] for legs in LEGS}
        for when in ("cold", "warm")
    }
    figures["holds"] = all(r <= LIMIT for when in figures["ratios"].values() for r in when.values())
    return figures


# ----------------------------------------------------------------------------------------- tables


def table(figures):
    """The generated rig's bakes against the metarig's, cold and warm."""
    c, w, r = figures["cold"], figures["warm"], figures["ratios"]
    lines = [
        "| legs | frames | metarig cold (s) | generated cold (s) | cold ratio | metarig warm (s) "
        "| generated warm (s) | warm ratio | limit |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for legs in LEGS:
        lines.append(
            f"| {legs} | {figures['frames']:,} | {c['metarig']['seconds']:.3f} | {c[legs]['seconds']:.3f} "
            f"| {r['cold'][legs]:.2f}× | {w['metarig']['seconds']:.3f} | {w[legs]['seconds']:.3f} "
            f"| {r['warm'][legs]:.2f}× | ≤ {LIMIT:g}× |"
        )
    return "\n".join(lines)


def stages_table(figures):
    """Where each bake's time goes: its stages' seconds and the rest."""
    lines = [
        "| bake | total (s) | walks posed by Blender (s) | controls' channels (s) | playback check (s) "
        "| the rest (s) |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for when in ("cold", "warm"):
        for which in RIGS:
            run = figures[when][which]
            st = run["stages"]
            rest = run["seconds"] - sum(st.values())
            lines.append(
                f"| {which} {when} | {run['seconds']:.3f} | {st['posed']:.3f} | {st['controls']:.3f} "
                f"| {st['check']:.3f} | {rest:.3f} |"
            )
    return "\n".join(lines)


def main(argv=None, out=print):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=4000)
    parser.add_argument("--tris", type=int, default=50_000)
    parser.add_argument("--repeat", type=int, default=3, help="bakes (and fresh processes) timed; the fastest kept")
    parser.add_argument("--roles", nargs="+", default=list(ROLES), choices=ROLES, help="the walks baked")
    parser.add_argument("--cold-run", choices=RIGS, help=argparse.SUPPRESS)  # one cold bake, as JSON
    parser.add_argument("--blend", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.cold_run:
        out(json.dumps(cold_run(args.blend, args.cold_run, args.frames)))
        return 0
    figures = measure(args.frames, args.tris, max(1, args.repeat), args.roles, out)
    out("")
    out(table(figures))
    out("")
    out(stages_table(figures))
    out("")
    out(f"cProfile, the generated rig's warm bake (IK legs), top {PROFILED} by cumulative time:")
    out(figures["profile"])
    out(json.dumps(figures))
    return 0 if figures["holds"] else 1


if __name__ == "__main__":
    sys.exit(main())
