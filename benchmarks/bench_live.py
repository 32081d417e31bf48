"""Live preview's cost (issue 17), as ratios measured in one run on the demo rig (or the Rigify metarig,
or the rig Rigify generates from it):

    .venv/bpy-5.0.1/bin/python -u benchmarks/bench_live.py [--rig rigify-metarig | rigify] [--repeat 5]

- frame: a frame change (`scene.frame_set`) with live on, the rig given its own Action (the demo's
  flat walk; live holds its slot, so the preview poses the rig before the frame is evaluated), against
  one playing the baked Action of the same rig: at most 3x. Also measured, not judged (`figures`): the
  same with no Action of its own assigned; and a frame change that only has Blender evaluate the rig
  again (a handler tags it before each frame, nothing written, no Walker code), Blender's own share.
- path re-plan: the first frame change after a path point moves (the re-plan), against one bake of the
  same course (`Bake Walk`, written and checked): at most 1x.
- settings re-plan: the first frame change after a setting that keeps the course (Lock Stance) changes,
  against the path re-plan: below 1x.

Each figure is the median of --repeat runs (the frames: --frames consecutive ones from the first
baked frame, each run); a frame ratio is the median of the runs' ratios, each run timing the live
frames and the baked ones one after the other. Prints a table and the figures as JSON; exits 1 when a
ratio does not hold.
"""

import argparse
import json
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import bpy  # noqa: E402

import walker_addon  # noqa: E402
from walker_addon.blender import actions  # noqa: E402
from walker_addon.pipeline import live  # noqa: E402

LIMITS = {"frame": 3.0, "path_replan": 1.0, "settings_replan": 1.0}  # each ratio at most (the last: below)


def timed(call):
    t0 = time.perf_counter()
    call()
    return time.perf_counter() - t0


def frame_changes(scene, frames):
    """Seconds a frame change, the median over `frames`, after an untimed one to the frame before them
    (where a plan made stale, by an Action assigned or not, is made again)."""
    scene.frame_set(frames[0] - 1)
    return statistics.median(timed(lambda f=f: scene.frame_set(int(f))) for f in frames)


def move_path_point(path, dy):
    point = path.data.splines[0].bezier_points[1]
    for attr in ("co", "handle_left", "handle_right"):
        getattr(point, attr).y += dy
    bpy.context.view_layer.update()


def measure(rig, n_frames, repeat):
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    bpy.ops.walker.add_demo(rig=rig)
    ob = bpy.context.active_object
    st = ob.walker
    first = scene.frame_start
    frames = range(first + 1, first + 1 + n_frames)
    own = assigned(ob)
    assert bpy.ops.walker.bake() == {"FINISHED"}
    baked = assigned(ob)
    live_frame, live_still, baked_frame, retagged = [], [], [], []
    for _ in range(repeat):  # side by side: each run times the live frames, then the baked ones
        play(ob, own)
        st.live = True
        live_frame.append(frame_changes(scene, frames))
        play(ob, (None, None))
        live_still.append(frame_changes(scene, frames))
        st.live = False
        play(ob, baked)
        baked_frame.append(frame_changes(scene, frames))
        play(ob, (own[0], None))
        retagged.append(retagged_frames(ob, scene, frames))
    play(ob, own)
    st.live = True
    scene.frame_set(first)
    path_replan, settings_replan = [], []
    for k in range(repeat):
        move_path_point(st.path, 0.05 if k % 2 == 0 else -0.05)
        path_replan.append(timed(lambda f=first + k % 2: scene.frame_set(f)))
        st.foot_lock = not st.foot_lock
        settings_replan.append(timed(lambda f=first + 1 - k % 2: scene.frame_set(f)))
    st.live, st.foot_lock = False, True
    bake_seconds = statistics.median(timed(bpy.ops.walker.bake) for _ in range(repeat))
    seconds = {
        "live_frame": statistics.median(live_frame),
        "baked_frame": statistics.median(baked_frame),
        "path_replan": statistics.median(path_replan),
        "bake": bake_seconds,
        "settings_replan": statistics.median(settings_replan),
    }
    ratios = {
        "frame": statistics.median(a / b for a, b in zip(live_frame, baked_frame)),
        "path_replan": seconds["path_replan"] / bake_seconds,
        "settings_replan": seconds["settings_replan"] / seconds["path_replan"],
    }
    figures = {
        "frame_no_own_action": statistics.median(a / b for a, b in zip(live_still, baked_frame)),
        "blender_reevaluation": statistics.median(a / b for a, b in zip(retagged, baked_frame)),
    }
    return {
        "rig": rig,
        "bones": len(ob.pose.bones),
        "frames": n_frames,
        "seconds": seconds
        | {"live_frame_no_own_action": statistics.median(live_still), "retagged_frame": statistics.median(retagged)},
        "ratios": ratios,
        "figures": figures,
    }


def retagged_frames(ob, scene, frames):
    """frame_changes with the rig playing nothing and only tagged for update before each frame, nothing
    written: what Blender's own evaluation of a rig edited on every frame costs, with no Walker code."""

    def tag(scene, depsgraph):
        ob.update_tag(refresh=live.REFRESH)

    bpy.app.handlers.frame_change_pre.append(tag)
    try:
        return frame_changes(scene, frames)
    finally:
        bpy.app.handlers.frame_change_pre.remove(tag)


def assigned(ob):
    ad = ob.animation_data
    return ad.action, ad.action_slot


def play(ob, action_slot):
    """Assign the rig an Action and slot (or none: an Action assigned picks one itself, unassigned here),
    the view layer updated after, as the panel would."""
    actions.assign(ob, *action_slot)
    bpy.context.view_layer.update()


def holds(ratios):
    return {
        "frame": ratios["frame"] <= LIMITS["frame"],
        "path_replan": ratios["path_replan"] <= LIMITS["path_replan"],
        "settings_replan": ratios["settings_replan"] < LIMITS["settings_replan"],
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rig", default="walker", choices=["walker", "rigify-metarig", "rigify"])
    parser.add_argument("--frames", type=int, default=100, help="frame changes timed each run")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)
    walker_addon.register()
    try:
        out = measure(args.rig, args.frames, args.repeat)
    finally:
        walker_addon.unregister()
    out["holds"] = holds(out["ratios"])
    s, r = out["seconds"], out["ratios"]
    print(f"{out['rig']} ({out['bones']} bones), median of {args.repeat} runs")
    print("| figure | seconds | against | ratio | limit |\n| --- | --- | --- | --- | --- |")
    print(
        f"| live frame change | {s['live_frame']:.5f} | baked frame change {s['baked_frame']:.5f} "
        f"| {r['frame']:.2f} | ≤ 3 |"
    )
    print(
        f"| live frame change, no Action of its own | {s['live_frame_no_own_action']:.5f} | baked frame change "
        f"{s['baked_frame']:.5f} | {out['figures']['frame_no_own_action']:.2f} | (not judged) |"
    )
    print(
        f"| Blender re-evaluating the rig on every frame, no Walker code | {s['retagged_frame']:.5f} | baked frame "
        f"change {s['baked_frame']:.5f} | {out['figures']['blender_reevaluation']:.2f} | (not judged) |"
    )
    print(f"| path re-plan | {s['path_replan']:.3f} | one bake {s['bake']:.3f} | {r['path_replan']:.2f} | ≤ 1 |")
    print(
        f"| settings re-plan | {s['settings_replan']:.3f} | path re-plan {s['path_replan']:.3f} "
        f"| {r['settings_replan']:.2f} | < 1 |"
    )
    print(json.dumps(out))
    return 0 if all(out["holds"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
