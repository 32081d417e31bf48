"""The bake's options, one table: the CLI's argparse parser and the job-file reader are both built from it.

Standard library and numpy only (the walk roles), so `--help` and the batch runner need no bpy.
"""

import argparse
from dataclasses import dataclass

from walker_addon.choices import AXES, DEMO_RIGS, HOLES, ROOT_MOTION, VERIFY
from walker_addon.core.pose import ROLES


class InputError(Exception):
    """Bad command-line or job-file input, reported like any WalkerError: each line one error."""


class Parser(argparse.ArgumentParser):
    """An argparse parser whose errors are InputErrors, printed and exited on by the caller."""

    def error(self, message):
        raise InputError(message)


@dataclass(frozen=True)
class Option:
    """One bake option: its argparse argument and what a job file and a crowd's walker may do with it."""

    name: str  # the long option
    help: str
    type: object = None  # int or float; None: a string
    choices: tuple | None = None
    metavar: str | None = None
    default: object = None
    required: bool = False
    action: str = (
        "store"  # "append" (repeatable), or a flag: "store_true", "store_false" (--no-X: None when not given), "help"
    )
    walker: bool = False  # a crowd's walker may give it for itself; the rest are the crowd's
    file: str | None = None  # "input" or "output": a file, relative to the job file when given there
    refused: str | None = None  # why a job file may not give it

    @property
    def dest(self):
        """The parsed attribute and the job-file field: --frame-start gives frame_start, --no-foot-ik foot_ik."""
        return self.name.removeprefix("--no-" if self.action == "store_false" else "--").replace("-", "_")

    @property
    def flag(self):
        """It takes no value."""
        return self.action not in ("store", "append")

    def add_to(self, parser):
        if self.action == "help":
            parser.add_argument("-h", self.name, action="help", help=self.help)
        elif self.flag:  # a --no-X not given is None, not True, so the armature's saved setting holds
            parser.add_argument(
                self.name,
                dest=self.dest,
                action=self.action,
                help=self.help,
                default=None if self.action == "store_false" else False,
            )
        else:
            parser.add_argument(
                self.name,
                dest=self.dest,
                action=self.action,
                type=self.type,
                choices=self.choices,
                metavar=self.metavar,
                default=self.default,
                required=self.required,
                help=self.help,
            )


def _switch_off(feature, what):
    return Option(f"--no-{feature}", f"switch off {what}", action="store_false")


def _walk(role):
    words = role.replace("_", " ")
    default = "by name pattern" + ("" if role == "flat" else "; left out if no Action's name matches")
    flag = "--" + role.replace("_", "-")
    return Option(flag, f"the {words} walk (default: {default})", metavar="ACTION", walker=True)


OPTIONS = (
    Option("--help", "show this help message and exit", action="help", refused="is not a bake option"),
    Option("--blend", "input .blend (not with Blender's own -b FILE); it is never modified", file="input"),
    Option("--out", "output .blend, written atomically", required=True, file="output"),
    Option(
        "--demo", "build the embedded demo scene and bake it", action="store_true", refused="is not a bake of a file"
    ),
    Option(
        "--rig",
        "with --demo: the demo rig, Rigify's human metarig with the walks retargeted, or the rig Rigify "
        "generates from it with the walks keyed on its controls",
        choices=DEMO_RIGS,
        default="walker",
    ),
    Option("--armature", "armature object (default: the only armature)", walker=True),
    Option("--terrain", "terrain mesh object (default: the only mesh)", walker=True),
    Option("--path", "path curve object (default: the only curve)", walker=True),
    *map(_walk, ROLES),
    Option("--contacts", "left_heel=BONE:head|tail|sole|X/Y/Z,left_toe=...,right_heel=...,right_toe=...", walker=True),
    Option("--frame-start", "first frame (default: the scene's start)", type=int, walker=True),
    Option("--frame-end", "last frame at most (default: the end of the path)", type=int, walker=True),
    Option("--speed", "walking speed (default: stride-matched)", type=float, metavar="M/S", walker=True),
    Option(
        "--forward-axis",
        "the armature's local axis its character faces (default -Y)",
        choices=tuple(AXES),
        walker=True,
    ),
    Option("--action-name", "name of the new Action (default: <armature>_walk)", walker=True),
    Option("--replace", "replace an existing Action of that name", action="store_true"),
    Option(
        "--root-motion",
        "what carries the travel and turning along the path: the armature object (default), or its one "
        "top-level bone, where game engines read root motion",
        choices=ROOT_MOTION,
    ),
    Option("--paper", "the paper's method only: blend and body height", action="store_true"),
    _switch_off("foot-ik", "leg IK (and with it stance locking)"),
    _switch_off("foot-align", "foot alignment"),
    _switch_off("foot-lock", "stance locking"),
    Option(
        "--swing-clearance",
        "how high a swinging foot's sole is kept over the terrain under it, metres, eased in after lift-off and "
        "out before strike (default 0.05; 0 switches it off)",
        type=float,
        metavar="M",
    ),
    _switch_off("smoothing", "footprint slope smoothing"),
    Option(
        "--smoothing-window",
        "length of the footprint slopes are taken over, metres along the path (default: a stride)",
        type=float,
        metavar="M",
    ),
    Option(
        "--holes",
        "no ground under the path: stop with an error (default), or hold the last ground over it",
        choices=HOLES,
    ),
    Option(
        "--allow-ground-error",
        "accept a ground error of up to MM millimetres on purpose (default: refuse a planted foot more than 5 mm "
        "off the ground, or Blender playing a contact point more than 2 mm from where Walker put it)",
        type=float,
        metavar="MM",
    ),
    Option(
        "--verify",
        "the frames Blender plays to check the bake: the risky ones and a spread (default), or all of them",
        choices=VERIFY,
    ),
    Option(
        "--simplify",
        "write fewer keys, every curve within TOL of the dense bake on every frame",
        type=float,
        metavar="TOL",
    ),
    Option(
        "--trust-scripts",
        "let the input .blend run its own Python",
        action="store_true",
        refused="is refused: batch mode never runs the Python a .blend carries",
    ),
    Option(
        "--progress",
        "show the bake's progress on stderr (stage, share done, elapsed and time left) even when it is not a "
        "terminal, a line each stage; on a terminal it is one updating line anyway",
        action="store_true",
    ),
    Option("--report", "write the per-frame report and summary as JSON", metavar="FILE.json", file="output"),
    Option(
        "--export",
        "also write the baked character (the armature, its baked Action and the meshes skinned to it) with "
        "Blender's exporter for the extension: .glb or .gltf (glTF), .fbx (FBX), .usd, .usda or .usdc (USD); "
        "repeatable",
        metavar="FILE",
        file="output",
        action="append",
    ),
    Option("--preview", "render a contact sheet of the bake with Workbench", metavar="OUT.png", file="output"),
    Option("--plot", "plot θ, φ, the weights and the grounding (needs matplotlib)", metavar="OUT.png", file="output"),
    Option(
        "--walkers",
        "a crowd: a JSON list of {armature, path, ...}, each baked with the other options, "
        "the file opened and saved once",
        metavar="JSON",
        refused="belongs to a [[crowd]] entry, as its walkers = [...]",
    ),
)
BY_DEST = {o.dest: o for o in OPTIONS}
WALKER_OPTIONS = {o.dest for o in OPTIONS if o.walker}
OUTPUTS = tuple(o.dest for o in OPTIONS if o.file == "output")


def paths(value):
    """The files an output option's value names: none, one, or a repeatable option's list of them."""
    return [] if value is None else list(value) if isinstance(value, list) else [value]


EPILOG = """\
The other commands. Batch baking, every job of a TOML job file (see bake_cli.py batch --help):
  bake_cli.py batch JOBS.toml [--workers N] [--scheduler ADDRESS] [--skip-existing]
                              [--flamenco-job FILE.json]
A walk cycle cut from a take (see bake_cli.py cycle --help):
  bake_cli.py cycle --blend IN.blend --armature A --action TAKE --out OUT.blend [--name NAME]"""


def bake_parser():
    p = Parser(
        prog="bake_cli.py",
        description="Bake a slope-aware walk with Walker.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,  # the epilog's lines as they are
        add_help=False,
    )  # --help is the table's, so a job file can be told it is no bake option
    for option in OPTIONS:
        option.add_to(p)
    return p
