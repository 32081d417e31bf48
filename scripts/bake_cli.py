"""Walker's command line: bake a walk over a terrain into a new Action, or bake the embedded demo.

    python scripts/bake_cli.py --blend IN.blend --out OUT.blend [options]      (pip bpy)
    python scripts/bake_cli.py --demo --out demo.blend
    blender -b IN.blend --python scripts/bake_cli.py -- --out OUT.blend [options]
    python scripts/bake_cli.py batch JOBS.toml [--workers N] [--scheduler ADDRESS] [--skip-existing]

Exit codes: 0 baked, 2 bad input (one line on stderr), 1 unexpected failure; batch: walker_cli/batch.py.
"""

import argparse
import atexit
import json
import os
import sys
import tempfile
import traceback

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from walker_addon.core.pose import ROLES  # noqa: E402 - numpy only, importable before bpy
from walker_cli.batch import WALKER_OPTIONS  # noqa: E402 - the standard library only


class InputError(Exception):
    """Bad command-line input, reported like any WalkerError."""


class Parser(argparse.ArgumentParser):
    def error(self, message):
        raise InputError(message)


def parser():
    p = Parser(prog="bake_cli.py", description="Bake a slope-aware walk with Walker.")
    p.add_argument("--blend", help="input .blend (not with Blender's own -b FILE); it is never modified")
    p.add_argument("--out", required=True, help="output .blend, written atomically")
    p.add_argument("--demo", action="store_true", help="build the embedded demo scene and bake it")
    p.add_argument("--rig", choices=["walker", "rigify-metarig"], default="walker",
                   help="with --demo: the demo rig, or Rigify's human metarig with the walks retargeted")
    p.add_argument("--armature", help="armature object (default: the only armature)")
    p.add_argument("--terrain", help="terrain mesh object (default: the only mesh)")
    p.add_argument("--path", help="path curve object (default: the only curve)")
    for role in ROLES:
        p.add_argument("--" + role.replace("_", "-"), dest=role, metavar="ACTION",
                       help=f"the {role.replace('_', ' ')} walk (default: by name pattern)")
    p.add_argument("--contacts", help="left_heel=BONE:head|tail,left_toe=...,right_heel=...,right_toe=...")
    p.add_argument("--frame-start", type=int, help="first frame (default: the scene's start)")
    p.add_argument("--frame-end", type=int, help="last frame at most (default: the end of the path)")
    p.add_argument("--speed", type=float, metavar="M/S", help="walking speed (default: stride-matched)")
    p.add_argument("--forward-axis", choices=["-Y", "Y", "-X", "X", "-Z", "Z"],
                   help="the armature's local axis its character faces (default -Y)")
    p.add_argument("--action-name", help="name of the new Action (default: <armature>_walk)")
    p.add_argument("--replace", action="store_true", help="replace an existing Action of that name")
    p.add_argument("--paper", action="store_true", help="the paper's method only: blend and body height")
    for feature, what in (("foot-ik", "leg IK (and with it stance locking)"), ("foot-align", "foot alignment"),
                          ("foot-lock", "stance locking"), ("smoothing", "footprint slope smoothing")):
        p.add_argument(f"--no-{feature}", dest=feature.replace("-", "_"), action="store_false", default=None,
                       help=f"switch off {what}")
    p.add_argument("--smoothing-window", type=float, metavar="M",
                   help="length of the footprint slopes are taken over, metres along the path (default: a stride)")
    p.add_argument("--holes", choices=["error", "hold"],
                   help="no ground under the path: stop with an error (default), or hold the last ground over it")
    p.add_argument("--simplify", type=float, metavar="TOL",
                   help="write fewer keys, every curve within TOL of the dense bake on every frame")
    p.add_argument("--trust-scripts", action="store_true", help="let the input .blend run its own Python")
    p.add_argument("--report", metavar="FILE.json", help="write the per-frame report and summary as JSON")
    p.add_argument("--preview", metavar="OUT.png", help="render a contact sheet of the bake with Workbench")
    p.add_argument("--plot", metavar="OUT.png", help="plot θ, φ, the weights and the grounding (needs matplotlib)")
    p.add_argument("--walkers", metavar="JSON", help="a crowd: a JSON list of {armature, path, ...}, each baked "
                   "with the other options, the file opened and saved once")
    return p



def script_args(argv):
    """Under Blender the script's arguments follow '--'; under pip bpy they are all of them."""
    return argv[argv.index("--") + 1:] if "--" in argv else argv[1:]


def main(argv=None):
    argv = script_args(sys.argv if argv is None else argv)
    if argv[:1] == ["batch"]:
        from walker_cli import batch

        return batch.main(argv[1:], parser(), os.path.abspath(__file__))
    try:
        return run(parser().parse_args(argv))
    except SystemExit:
        raise
    except BaseException as exc:  # noqa: BLE001 - every failure becomes an exit code
        from walker_addon.core.errors import WalkerError

        if isinstance(exc, (WalkerError, InputError)):
            print(f"walker: error: {exc}", file=sys.stderr)
            return 2
        if isinstance(exc, KeyboardInterrupt):
            print("walker: interrupted; nothing was written", file=sys.stderr)
            return 130
        traceback.print_exc()
        return 1


def run(args):
    for path in filter(None, (args.out, args.report, args.preview, args.plot)):
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
            raise InputError(f"cannot write '{path}': folder '{folder}' does not exist or is not writable")
        if os.path.isdir(path):
            raise InputError(f"cannot write '{path}': it is a folder; give a file name")
    try:
        import bpy
    except ImportError:
        raise InputError("bpy is not importable; run under Blender or install it: pip install bpy") from None
    if args.plot:
        from walker_cli import plot

        plot.require()  # before anything is baked or written
    import walker_addon
    from walker_addon.blender import retarget
    from walker_addon.pipeline.history import bake_settings, fill
    from walker_addon.pipeline.settings import Settings

    if not hasattr(bpy.types.Object, "walker"):  # not installed as an extension: read saved settings anyway
        walker_addon.register_settings()
        atexit.register(walker_addon.unregister_settings)  # pip bpy 4.5 hangs on exit with a poll callback registered
    if args.demo:
        if args.walkers:
            raise InputError("--walkers needs a --blend file, not --demo")
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        built = retarget.build_demo(bpy.context.scene, args.rig)
        armature, terrain, path, walks = built["armature"], built["terrain"], built["path"], built["walks"]
        fill(armature, walks, terrain, path)  # so the baked file is ready for the panel
        bakes = [(args, armature, terrain, path, walks, Settings())]
    else:
        if args.blend:
            if not os.path.isfile(args.blend):
                raise InputError(f"--blend '{args.blend}' does not exist")
            if os.path.abspath(args.blend) == os.path.abspath(args.out):
                raise InputError("--out is the input file; write the bake to another file")
            try:
                bpy.ops.wm.open_mainfile(filepath=args.blend, load_ui=False, use_scripts=args.trust_scripts)
            except RuntimeError as exc:
                raise InputError(f"--blend '{args.blend}' cannot be read: {str(exc).strip()}") from None
        elif not bpy.data.filepath:
            raise InputError("no input: give --blend IN.blend, or run under Blender with -b IN.blend")
        bakes = []  # every walker's objects and walks are found before any of them is baked
        for each in crowd(args):
            armature = pick_object(each.armature, "ARMATURE", "armature")
            st = armature.walker if armature.type == "ARMATURE" else None
            terrain = pick_object(each.terrain, "MESH", "terrain", st and st.terrain)
            path = pick_object(each.path, "CURVE", "path", st and st.path)
            bakes.append((each, armature, terrain, path, pick_walks(each, st), bake_settings(st) if st else Settings()))

    results = [bake_one(*b) for b in bakes]
    if args.demo:
        scene = bpy.context.scene
        scene.frame_start, scene.frame_end = results[0].report["summary"]["frame_range"]
    atomic_write(args.out, lambda tmp: bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True))
    if args.report:
        report = {"walkers": [r.report for r in results]} if args.walkers else results[0].report
        atomic_write(args.report, lambda tmp: write_json(tmp, report))
    pictures(args, bakes[0][1], results[0])  # after saving: the pictures cannot touch the saved file
    for result in results:
        s = result.report["summary"]
        print(f"walker: baked '{s['action']}': {s['frames']} frames, θ {s['theta_range_deg']}°, "
              f"φ {s['phi_range_deg']}°, worst ground error {s['worst_ground_error_mm']} mm, "
              f"{s['bake_seconds']} s -> {args.out}")
        if "simplify" in s:
            k = s["simplify"]
            print(f"walker: simplified to {k['keys']} of {k['dense_keys']} keys "
                  f"({k['keys'] / k['dense_keys']:.1%}), at most {k['max_error']:.3g} from the dense bake "
                  f"(tolerance {k['tolerance']:g})")
        print_quality(s["quality"])
    return 0


QUALITY_COLUMNS = (("penetration_max_mm", "penetration max mm"), ("stance_float_max_mm", "float max mm"),
                   ("stance_float_median_mm", "float median mm"), ("stance_drift_max_mm", "drift max mm"),
                   ("stance_drift_median_mm", "drift median mm"), ("skating_ratio", "skating"),
                   ("knee_hyperextension_frames", "knee hyperext."), ("pelvis_jerk_max_m_s3", "pelvis jerk m/s³"))


def print_quality(quality):
    """The quality figures as a small markdown table, paper mode beside full mode."""
    modes = [m for m in ("paper", "full") if m in quality]
    print("| figure | " + " | ".join(modes) + " |\n|---|" + "---|" * len(modes))
    for key, label in QUALITY_COLUMNS:
        print(f"| {label} | " + " | ".join(str(quality[m][key]) for m in modes) + " |")


def bake_one(args, armature, terrain, path, walks, saved):
    """One walker's bake: every option not given comes from the armature's saved Walker settings
    (their defaults if none)."""
    from walker_addon.pipeline.history import bake_recorded
    from walker_addon.pipeline.settings import Settings

    given = dict(frame_start=args.frame_start, frame_end=args.frame_end, speed=args.speed,
                 forward_axis=args.forward_axis, contacts=parse_contacts(args.contacts),
                 action_name=args.action_name, replace=args.replace or None, paper=args.paper or None,
                 foot_ik=args.foot_ik, foot_align=args.foot_align, foot_lock=args.foot_lock,
                 smoothing=args.smoothing, smoothing_window=args.smoothing_window, holes=args.holes)
    settings = Settings(**{k: getattr(saved, k) if v is None else v for k, v in given.items()})
    settings.simplify = args.simplify
    result = bake_recorded(armature, terrain, path, walks, settings)
    if not args.contacts:
        print(f"walker: heel and toe points: the {result.report['summary']['contacts']} bone names")
    for w in result.warnings:
        print(f"walker: warning: {w}", file=sys.stderr)
    return result


def pictures(args, armature, result):
    """--preview and --plot of one bake (a crowd's first walker)."""
    if args.preview:
        import time

        from walker_addon.blender import preview

        t0 = time.perf_counter()
        frames = preview.spread_frames([row["frame"] for row in result.report["frames"]])
        atomic_write(args.preview, lambda tmp: preview.write_preview(tmp, armature, frames))
        print(f"walker: preview of frames {', '.join(map(str, frames))} in {time.perf_counter() - t0:.1f} s "
              f"-> {args.preview}")
    if args.plot:
        from walker_cli import plot

        atomic_write(args.plot, lambda tmp: plot.write_plot(tmp, result.report))
        print(f"walker: plot -> {args.plot}")


def crowd(args):
    """One set of options per walker of --walkers (the walker's own in place of the shared ones), or `args`."""
    if not args.walkers:
        return [args]
    try:
        walkers = json.loads(args.walkers)
    except ValueError as exc:
        raise InputError(f"--walkers is not JSON: {exc}") from None
    if not isinstance(walkers, list) or not walkers or not all(isinstance(w, dict) for w in walkers):
        raise InputError("--walkers must be a JSON list of objects, one per walker")
    out = []
    for k, walker in enumerate(walkers, 1):
        other = sorted(set(walker) - WALKER_OPTIONS)
        if other:
            raise InputError(f"--walkers item {k}: {', '.join(other)} cannot differ between walkers; "
                             f"a walker may give {', '.join(sorted(WALKER_OPTIONS))}")
        own = [f"--{key.replace('_', '-')}={value}" for key, value in walker.items()]
        try:
            parsed = parser().parse_args(["--out", args.out, *own])
        except InputError as exc:
            raise InputError(f"--walkers item {k}: {exc}") from None
        out.append(argparse.Namespace(**{**vars(args), **{key: getattr(parsed, key) for key in walker}}))
    return out


def pick_object(name, kind, role, saved=None):
    """The named object, else the saved one, else the only object of that type, saying which was picked."""
    import bpy

    if name:
        ob = bpy.data.objects.get(name)
        if ob is None:
            raise InputError(f"--{role} '{name}': no object of that name in the file")
        return ob
    if saved is not None:
        print(f"walker: {role}: '{saved.name}' (from the armature's Walker settings)")
        return saved
    found = [ob for ob in bpy.data.objects if ob.type == kind]
    if len(found) != 1:
        listed = ", ".join(sorted(o.name for o in found)) or "none"
        raise InputError(f"give --{role}: the file has {len(found)} {kind.lower()} objects ({listed})")
    print(f"walker: {role}: '{found[0].name}' (the only {kind.lower()} in the file)")
    return found[0]


def pick_walks(args, st=None):
    import bpy

    from walker_addon.core.names import guess_walks

    guessed = guess_walks([a.name for a in bpy.data.actions])
    walks = {}
    for role in ROLES:
        name = getattr(args, role)
        flag = "--" + role.replace("_", "-")
        if name is None and st is not None and getattr(st, role) is not None:
            walks[role] = getattr(st, role)
            print(f"walker: {role} walk: '{walks[role].name}' (from the armature's Walker settings)")
            continue
        if name is None:
            name = guessed.get(role)
            if name is None:
                raise InputError(f"give {flag}: no single Action's name matches the {role.replace('_', ' ')} walk")
            print(f"walker: {role} walk: '{name}' (by name)")
        action = bpy.data.actions.get(name)
        if action is None:
            raise InputError(f"{flag} '{name}': no Action of that name in the file")
        walks[role] = action
    return walks


def parse_contacts(text):
    if not text:
        return None
    out = {}
    for item in text.split(","):
        role, sep, spec = item.partition("=")
        if not sep:
            raise InputError(f"--contacts item '{item}' must be ROLE=BONE:head|tail")
        out[role.strip()] = spec.strip()
    return out


def atomic_write(path, write):
    """Write through a temporary file in the target folder, then rename, so no partial file remains."""
    folder, base = os.path.split(os.path.abspath(path))
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{base}.", suffix=os.path.splitext(base)[1], dir=folder)
        os.close(fd)
        os.remove(tmp)  # only the unique name is wanted: Blender leaves a .blend1 backup of a file it saves over
        write(tmp)  # a new file, with an ordinary file's mode
        os.replace(tmp, path)
    except OSError as exc:  # the folder went away, the disk is full, ...: one line, and nothing left behind
        raise InputError(f"cannot write '{path}': {exc.strerror or exc}") from None
    finally:  # an interruption (Ctrl-C) included
        if tmp is not None and os.path.exists(tmp):
            os.remove(tmp)


def write_json(path, data):
    with open(path, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=1, ensure_ascii=False)


if __name__ == "__main__":
    sys.exit(main())
