"""The command line behind scripts/bake_cli.py (its usage and exit codes): `bake_cli.py [options]` bakes
one file or the demo, `bake_cli.py batch ...` hands on to walker_cli/batch.py.

bpy is imported only once the arguments and the output folders are checked, so those errors, and
--help, need no bpy.
"""

import argparse
import atexit
import dataclasses
import json
import os
import re
import sys
import time
import traceback
from typing import NamedTuple

from walker_addon import choices
from walker_addon.core.errors import WalkerError
from walker_addon.core.pose import ROLES
from walker_cli import batch, crowds, export, interpreter, quiet
from walker_cli.options import BY_DEST, OUTPUTS, WALKER_OPTIONS, InputError, bake_parser, paths
from walker_cli.outputs import Outputs, Terminated, sigterm_raises


class Bake(NamedTuple):
    """One walker's bake: its options, the objects and walks found for it, and its saved Walker settings."""

    args: argparse.Namespace
    armature: object
    terrain: object
    path: object
    walks: dict
    saved: object


def script_args(argv):
    """Under Blender the script's arguments follow '--'; under pip bpy they are all of them."""
    return argv[argv.index("--") + 1 :] if "--" in argv else argv[1:]


def main(argv=None):
    """bake_cli.py, given its sys.argv: the exit code."""
    argv = script_args(sys.argv if argv is None else argv)
    if argv[:1] == ["batch"]:
        return batch.main(argv[1:])
    if argv[:1] == ["cycle"]:
        from walker_cli import cycle

        return guarded(cycle.run, cycle.parser(), argv[1:])
    return guarded(run, bake_parser(), argv)


def guarded(run, parser, argv):
    """`run` of the arguments parsed: its exit code, every failure turned into one."""
    with sigterm_raises():  # SIGTERM cleans up as Ctrl-C does
        try:
            return run(parser.parse_args(argv))
        except SystemExit:
            raise
        except BaseException as exc:  # noqa: BLE001 - every failure becomes an exit code
            if isinstance(exc, (WalkerError, InputError)):
                print(f"walker: error: {exc}", file=sys.stderr)
                return 2
            if isinstance(exc, KeyboardInterrupt):  # Ctrl-C, or SIGTERM (Terminated)
                what = "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
                print(f"walker: {what}; {str(exc) or 'nothing was written'}", file=sys.stderr)
                return 143 if isinstance(exc, Terminated) else 130
            traceback.print_exc()
            return 1


def run(args):
    """Every walker's objects and walks found before any is baked, every output written after all are."""
    check_outputs(args, OUTPUTS, [("--blend", args.blend)])
    for path in paths(args.export):
        export.check_format(path)
    bpy = import_bpy()
    check_distinct(args, OUTPUTS, [("the file Blender opened (-b)", bpy.data.filepath)])  # never written either
    if args.plot:
        from walker_cli import plot

        plot.require()  # before anything is baked or written
    register_settings(bpy)
    bakes = demo(args) if args.demo else from_file(args)
    settings = [settings_for(b.args, b.saved) for b in bakes]
    if args.walkers:
        check_crowd(bakes, settings)  # before any is baked
    results = [bake_one(b, s) for b, s in zip(bakes, settings)]
    if args.demo:
        scene = bpy.context.scene
        scene.frame_start, scene.frame_end = results[0].report["summary"]["frame_range"]
    with Outputs(last=args.out) as outputs:  # every output renamed into place once all are written
        outputs.write(args.out, lambda tmp: save_blend(bpy, tmp))
        if args.report:
            report = {"walkers": [r.report for r in results]} if args.walkers else results[0].report
            outputs.write(args.report, lambda tmp: write_json(tmp, report))
        said = exports(args, [b.armature for b in bakes], results, outputs)  # after saving: the .blend is as baked
        said += pictures(args, bakes[0].armature, results[0], outputs)
    for line in said:
        print(line)
    for result in results:
        print_summary(result.report["summary"], args.out)
    return 0


def register_settings(bpy):
    """Object.walker registered, so the armatures' saved Walker settings are read."""
    import walker_addon

    if not hasattr(bpy.types.Object, "walker"):  # not installed as an extension: read saved settings anyway
        walker_addon.register_settings()
        atexit.register(walker_addon.unregister_settings)  # pip bpy 4.5 hangs on exit with a poll callback registered


def check_outputs(args, outputs, inputs):
    """Refuse outputs (the options' dests) that cannot be written, or that are one file or an input."""
    check_writable(args, outputs)
    check_distinct(args, outputs, inputs)


def check_writable(args, outputs):
    for path in filter(None, (path for dest in outputs for path in paths(getattr(args, dest)))):
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
            raise InputError(f"cannot write '{path}': folder '{folder}' does not exist or is not writable")
        if os.path.isdir(path):
            raise InputError(f"cannot write '{path}': it is a folder; give a file name")


def check_distinct(args, outputs, inputs):
    """Refuse outputs (the options' dests) that are one file, or an input: `inputs` are (option, path), a
    path None or "" when not given. Files are compared by their real paths (symlinks and '..' resolved),
    and files that exist by what they are (a hard link, or another spelling on a case-insensitive disk)."""
    given = [("--" + dest.replace("_", "-"), path) for dest in outputs for path in paths(getattr(args, dest))]
    outputs = [(option, path) for option, path in given if path]
    inputs = [(option, path) for option, path in inputs if path]
    for k, (option, path) in enumerate(outputs):
        for other, before in inputs:
            if same_file(path, before):
                raise InputError(
                    f"{option} and {other} are the same file '{os.path.realpath(path)}'; "
                    f"the input is never written: give {option} a file of its own"
                )
        for other, before in outputs[:k]:
            if same_file(path, before):
                raise InputError(
                    f"{option} and {other} are the same file '{os.path.realpath(path)}'; "
                    "give each output a file of its own"
                )


def same_file(a, b):
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet)
        return False


def import_bpy():
    try:
        import bpy
    except ImportError:
        raise InputError(interpreter.wrong_python("has no bpy")) from None
    return bpy


def demo(args):
    """The embedded demo scene, built in an empty file: its one Bake."""
    import bpy

    from walker_addon.blender import retarget
    from walker_addon.pipeline.history import fill
    from walker_addon.pipeline.settings import Settings

    if args.walkers:
        raise InputError("--walkers needs a --blend file, not --demo")
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    built = demo_scene(bpy, retarget, args.rig)
    armature, terrain, path, walks = built["armature"], built["terrain"], built["path"], built["walks"]
    fill(armature, walks, terrain, path)  # so the baked file is ready for the panel
    return [Bake(args, armature, terrain, path, walks, Settings())]


UI_TYPES = ("Panel", "Menu", "UIList", "Operator", "PropertyGroup")  # unregistered in this order


def demo_scene(bpy, retarget, rig):
    """retarget.build_demo with `rig`, Rigify's progress kept out of the output and no class left registered:
    a generated rig's own UI script (Rigify's rig_ui.py) registers its panels and operators, which the
    command line shows nowhere, and pip bpy 4.5 hangs on exit with a panel's poll registered."""
    before = registered_ui(bpy)
    with quiet.filtered():
        built = retarget.build_demo(bpy.context.scene, rig)
    for cls in registered_ui(bpy):
        if cls not in before:
            bpy.utils.unregister_class(cls)
    return built


def registered_ui(bpy):
    """The Python classes registered as panels, menus, lists, operators and property groups, in UI_TYPES' order."""
    return [cls for name in UI_TYPES for cls in getattr(bpy.types, name).__subclasses__() if cls.is_registered]


def from_file(args):
    """--blend opened (else the file Blender opened): a Bake per walker, each found before any is baked."""
    import bpy

    from walker_addon.pipeline.history import bake_settings
    from walker_addon.pipeline.settings import Settings

    if args.blend:
        open_blend(bpy, args.blend, args.trust_scripts)
    elif not bpy.data.filepath:
        raise InputError("no input: give --blend IN.blend, or run under Blender with -b IN.blend")
    bakes = []
    for each in crowd(args):
        armature = pick_object(each.armature, "ARMATURE", "armature")
        st = armature.walker if armature.type == "ARMATURE" else None
        terrain = pick_object(each.terrain, "MESH", "terrain", st and st.terrain)
        path = pick_object(each.path, "CURVE", "path", st and st.path)
        bakes.append(Bake(each, armature, terrain, path, pick_walks(each, st), bake_settings(st) if st else Settings()))
    return bakes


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
            raise InputError(
                f"--walkers item {k}: {', '.join(other)} cannot differ between walkers; "
                f"a walker may give {', '.join(sorted(WALKER_OPTIONS))}"
            )
        own = [f"{BY_DEST[key].name}={value}" for key, value in walker.items()]
        try:
            parsed = bake_parser().parse_args(["--out", args.out, *own])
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
    overridden = {ob.override_library.reference for ob in bpy.data.objects if ob.override_library}
    shapes = {pb.custom_shape for ob in bpy.data.objects if ob.type == "ARMATURE" for pb in ob.pose.bones} - {None}
    # the override stands for what it overrides; a bone's custom shape (a Rigify widget) is never the terrain
    found = [ob for ob in bpy.data.objects if ob.type == kind and ob not in overridden and ob not in shapes]
    if len(found) != 1:
        listed = ", ".join(sorted(o.name_full for o in found)) or "none"
        raise InputError(f"give --{role}: the file has {len(found)} {kind.lower()} objects ({listed})")
    but = " but the bones' custom shapes" if any(ob.type == kind for ob in shapes) else ""
    print(f"walker: {role}: '{found[0].name}' (the only {kind.lower()} in the file{but})")
    return found[0]


def pick_walks(args, st=None):
    """Each role's walk: the named Action, else the saved one, else the one whose name says that role;
    a slope walk none of these gives is left out (the bake's notes say where its weight goes)."""
    import bpy

    from walker_addon.core.names import guess_walks

    action_names = [a.name for a in bpy.data.actions]
    guessed = guess_walks(action_names)
    walks = {}
    for role in ROLES:
        name = getattr(args, role)
        flag = BY_DEST[role].name
        if name is None and st is not None and getattr(st, role) is not None:
            walks[role] = getattr(st, role)
            print(f"walker: {role} walk: '{walks[role].name}' (from the armature's Walker settings)")
            continue
        if name is None:
            name = _by_name(role, guessed, action_names)
            if name is None:
                continue
        action = bpy.data.actions.get(name)
        if action is None:
            raise InputError(f"{flag} '{name}': no Action of that name in the file")
        walks[role] = action
    return walks


def _by_name(role, guessed, action_names):
    """The Action whose name says `role`, or None for a slope walk no Action's name matches (left
    out); refused for the flat walk, and where several names match and none alone."""
    from walker_addon.core.names import walk_matches

    name, matches = guessed.get(role), walk_matches(role, action_names)
    if name is None and (matches or role == "flat"):
        which = f"{len(matches)} Actions' names ({', '.join(matches)}) match" if matches else "no Action's name matches"
        raise InputError(f"give {BY_DEST[role].name}: {which} the {role.replace('_', ' ')} walk")
    if name is not None:
        print(f"walker: {role} walk: '{name}' (by name)")
    return name


def parse_contacts(text):
    if not text:
        return None
    out = {}
    for item in text.split(","):
        role, sep, spec = item.partition("=")
        if not sep:
            raise InputError(f"--contacts item '{item}' must be ROLE=BONE:head|tail|sole|X/Y/Z")
        out[role.strip()] = spec.strip()
    return out


def check_crowd(bakes, settings):
    """Refuse a crowd in which one walker's bake would undo another's (walker_cli/crowds.py)."""
    walkers = [
        crowds.Walker(b.armature.name, action_name(b, st), name_from(b), {r: w.name for r, w in b.walks.items()})
        for b, st in zip(bakes, settings)
    ]
    error = crowds.clash(walkers, "--walkers ", "item")
    if error is not None:
        raise InputError(error)


def action_name(bake, settings):
    """The Action a bake writes: as bake() names it."""
    return choices.action_name(settings.action_name, bake.armature.name)


def name_from(bake):
    """Where a walker's Action name comes from, for an error."""
    if bake.args.action_name:
        return "action_name"
    if bake.saved.action_name:
        return "the armature's Walker settings"
    return crowds.BY_DEFAULT


def settings_for(args, saved):
    """A walker's bake Settings: each option given on the command line, else the armature's saved Walker
    setting in `saved` (the defaults if none). Every field of Settings is an option."""
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(saved)}
    given.update(contacts=parse_contacts(args.contacts), replace=args.replace or None, paper=args.paper or None)
    return dataclasses.replace(saved, **{k: v for k, v in given.items() if v is not None})


def bake_one(bake, settings):
    """One walker's bake, with its Settings."""
    from walker_addon.core.names import source_text
    from walker_addon.pipeline.history import bake_recorded

    args = bake.args
    shown = ProgressLine(sys.stderr) if args.progress or sys.stderr.isatty() else None
    try:
        result = bake_recorded(bake.armature, bake.terrain, bake.path, bake.walks, settings, progress=shown)
    finally:
        if shown:
            shown.close()
    if not args.contacts:
        print(f"walker: heel and toe points: {source_text(result.report['summary']['contacts'])}")
    for w in result.warnings:
        print(f"walker: warning: {w}", file=sys.stderr)
    for note in result.notes + result.ground_notes:
        print(f"walker: note: {note}")
    return result


class ProgressLine:
    """bake()'s progress(fraction, text) on a stream: the stage, the share of the bake done, the time
    elapsed and the time left at that pace. On a terminal one line rewritten in place and cleared at
    the end (the warnings and the summary print where it was); elsewhere (a log, with --progress) a
    line each stage."""

    def __init__(self, stream):
        self.stream, self.t0, self.width = stream, time.perf_counter(), 0
        self.live = stream.isatty()

    def __call__(self, fraction, text):
        elapsed = time.perf_counter() - self.t0
        left = f", about {elapsed * (1 - fraction) / fraction:.1f} s left" if fraction > 0 else ""
        line = f"walker: {fraction:4.0%} {text} ({elapsed:.1f} s{left})"
        if self.live:
            self.stream.write("\r" + line.ljust(self.width))
            self.width = len(line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self):
        if self.live and self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.stream.flush()


def exports(args, armatures, results, outputs):
    """--export: every walker's character in each file, over all their bakes' frames, written through
    `outputs`; the lines that say so, to print once they are in place."""
    ranges = [r.report["summary"]["frame_range"] for r in results]
    frames = (min(f0 for f0, _ in ranges), max(f1 for _, f1 in ranges))
    said = []
    for path in paths(args.export):
        outputs.write(path, lambda tmp: quietly(export.write, tmp, armatures, frames))
        said.append(f"walker: exported frames {frames[0]}-{frames[1]} as {export.format_of(path)} -> {path}")
    return said


def quietly(write, *args):
    with quiet.filtered():
        write(*args)


def pictures(args, armature, result, outputs):
    """--preview and --plot of one bake (a crowd's first walker), written through `outputs`: the lines
    that say so, to print once they are in place."""
    said = []
    if args.preview:
        from walker_addon.blender import preview

        t0 = time.perf_counter()
        frames = preview.spread_frames([row["frame"] for row in result.report["frames"]])
        outputs.write(args.preview, lambda tmp: render_preview(preview, tmp, armature, frames))
        said.append(
            f"walker: preview of frames {', '.join(map(str, frames))} in {time.perf_counter() - t0:.1f} s "
            f"-> {args.preview}"
        )
    if args.plot:
        from walker_cli import plot

        outputs.write(args.plot, lambda tmp: plot.write_plot(tmp, result.report))
        said.append(f"walker: plot -> {args.plot}")
    return said


def print_summary(s, out):
    """A bake's summary line, its key reduction if simplified, and its quality table."""
    print(
        f"walker: baked '{s['action']}': {s['frames']} frames, θ {s['theta_range_deg']}°, "
        f"φ {s['phi_range_deg']}°, worst ground error {s['worst_ground_error_mm']} mm, "
        f"{s['bake_seconds']} s -> {out}"
    )
    if "simplify" in s:
        k = s["simplify"]
        print(
            f"walker: simplified to {k['keys']} of {k['dense_keys']} keys "
            f"({k['keys'] / k['dense_keys']:.1%}), at most {k['max_error']:.3g} from the dense bake "
            f"(tolerance {k['tolerance']:g})"
        )
    print_quality(s["quality"])


QUALITY_COLUMNS = (
    ("penetration_max_mm", "penetration max mm"),
    ("stance_float_max_mm", "float max mm"),
    ("stance_float_median_mm", "float median mm"),
    ("stance_drift_max_mm", "drift max mm"),
    ("stance_drift_median_mm", "drift median mm"),
    ("hover_median_mm", "hover median mm"),
    ("skating_ratio", "skating"),
    ("knee_hyperextension_frames", "knee hyperext."),
    ("pelvis_jerk_max_m_s3", "pelvis jerk m/s³"),
)


def print_quality(quality):
    """The quality figures as a small markdown table, paper mode beside full mode."""
    modes = [m for m in ("paper", "full") if m in quality]
    print("| figure | " + " | ".join(modes) + " |\n|---|" + "---|" * len(modes))
    for key, label in QUALITY_COLUMNS:
        print(f"| {label} | " + " | ".join(str(quality[m][key]) for m in modes) + " |")


def render_preview(preview, path, armature, frames):
    """The contact sheet rendered to `path`, without the EGL errors a headless Workbench render prints,
    which are no failure."""
    with quiet.filtered():
        preview.write_preview(path, armature, frames)


def open_blend(bpy, path, trust_scripts=False):
    """Open `path` as the file to work on, without Blender's line naming it; one that does not exist or
    cannot be read is an InputError."""
    if not os.path.isfile(path):
        raise InputError(f"--blend '{path}' does not exist")
    try:
        with quiet.filtered():
            bpy.ops.wm.open_mainfile(filepath=path, load_ui=False, use_scripts=trust_scripts)
    except RuntimeError as exc:
        raise InputError(f"--blend '{path}' cannot be read: {str(exc).strip()}") from None


def save_blend(bpy, path):
    """The open file saved as a copy to `path` (a new file: Blender leaves a .blend1 backup of one it saves
    over), without Blender's line naming that temporary file; Blender's failure to write it is an
    OSError, as any other output's is."""
    try:
        with quiet.filtered():
            bpy.ops.wm.save_as_mainfile(filepath=path, copy=True)
    except RuntimeError as exc:  # "Error: Cannot open file FILE@ for writing: No such file or directory"
        said = str(exc).strip().removeprefix("Error: ")
        raise OSError(re.sub(r"^Cannot open file .* for writing: ", "", said)) from None


def write_json(path, data):
    with open(path, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=1, ensure_ascii=False)
