"""`bake_cli.py cycle`: a walk cycle cut from a take (walker_addon/pipeline/cycle.py), saved with the file.

bake_cli.py cycle --blend IN.blend [--armature A] [--action TAKE] --out OUT.blend [--name walk_flat]
                  [--frame-start F --frame-end F] [--forward-axis AXIS] [--contacts ...] [--replace]
                  [--report FILE.json]
"""

from walker_addon.choices import AXES
from walker_cli.options import InputError, Parser
from walker_cli.outputs import Outputs

OUTPUTS = ("out", "report")  # the options that name an output file


def parser():
    p = Parser(prog="bake_cli.py cycle", description="Cut a cyclic base walk out of a take.")
    p.add_argument("--blend", required=True, help="input .blend with the armature and its take; never modified")
    p.add_argument("--armature", help="armature object (default: the only armature)")
    p.add_argument("--action", metavar="TAKE", help="the take: an Action (default: the armature's own, as imported)")
    p.add_argument("--out", required=True, help="output .blend, written atomically")
    p.add_argument("--name", help="name of the new walk cycle Action (default: <TAKE>_cycle)")
    p.add_argument("--frame-start", type=int, help="the cycle's first frame (with --frame-end; default: found)")
    p.add_argument("--frame-end", type=int, help="the cycle's last frame, the first again")
    p.add_argument(
        "--forward-axis",
        choices=tuple(AXES),
        help="the armature's local axis its character faces (default: its Walker setting, else -Y)",
    )
    p.add_argument("--contacts", help="left_heel=BONE:head|tail,left_toe=...,right_heel=...,right_toe=...")
    p.add_argument("--replace", action="store_true", help="replace an existing Action of that name")
    p.add_argument("--report", metavar="FILE.json", help="write the cycle's frames and figures as JSON")
    return p


def run(args):
    """The take cut and the file saved to --out (with --report), or nothing written at all."""
    from walker_cli import bake

    if (args.frame_start is None) != (args.frame_end is None):
        raise InputError("give --frame-start and --frame-end together, or neither to find the cycle")
    bake.check_outputs(args, OUTPUTS, [("--blend", args.blend)])
    bpy = bake.import_bpy()
    bake.register_settings(bpy)
    bake.open_blend(bpy, args.blend)
    ob = bake.pick_object(args.armature, "ARMATURE", "armature")
    take = _take(bpy, ob, args.action)
    cycle = make(ob, take, args)
    figures = {
        "action": cycle.action.name,
        "take": take.name,
        "frames": list(cycle.frames),
        "length": cycle.length,
        "speed_m_s": round(cycle.speed, 4),
        "seam_jump_mm": round(cycle.seam_jump * 1000, 2),
    }
    with Outputs(last=args.out) as outputs:
        outputs.write(args.out, lambda tmp: bake.save_blend(bpy, tmp))
        if args.report:
            outputs.write(args.report, lambda tmp: bake.write_json(tmp, figures))
    print(
        f"walker: cycle '{cycle.action.name}': frames {cycle.frames[0]}-{cycle.frames[1]} ({cycle.length} frames), "
        f"{cycle.speed:.2f} m/s, seam's largest jump {cycle.seam_jump * 1000:.1f} mm -> {args.out}"
    )
    return 0


def _take(bpy, ob, name):
    """The Action named, else the armature's own (an importer assigns the take it makes)."""
    from walker_addon.blender import read

    if name is None:
        read.check_object(ob, "ARMATURE", "armature")
        take = ob.animation_data.action if ob.animation_data else None
        if take is None:
            raise InputError(f"give --action: armature '{ob.name}' has no Action of its own to take the cycle from")
        print(f"walker: action: '{take.name}' (the armature's own)")
        return take
    take = bpy.data.actions.get(name)
    if take is None:
        raise InputError(f"--action '{name}': no Action of that name in the file")
    return take


def make(ob, take, args):
    """The cycle made with the options given, else the armature's saved Walker settings."""
    from walker_addon.pipeline.cycle import make_cycle
    from walker_cli.bake import parse_contacts

    st = ob.walker if ob.type == "ARMATURE" else None
    contacts = parse_contacts(args.contacts) or (st.contacts() if st is not None else None)
    frames = None if args.frame_start is None else (args.frame_start, args.frame_end)
    axis = args.forward_axis or (st.forward_axis if st is not None else "-Y")
    return make_cycle(ob, take, args.name, frames, axis, contacts, args.replace)
