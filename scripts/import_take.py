"""A motion-capture take into a .blend, through Blender's own importers, ready for `bake_cli.py cycle`.

    python scripts/import_take.py TAKE.bvh [--blend SHOT.blend] --out OUT.blend [--scale 0.01]
    python scripts/import_take.py TAKE.fbx [--blend SHOT.blend] --out OUT.blend

A BVH goes through `bpy.ops.import_anim.bvh` (scaled by --scale: 0.01 turns centimetres, as most
captures are, into metres; Y up; keyed from frame 1, the scene set to its frame rate), an FBX through
`bpy.ops.import_scene.fbx` (its own units), into the shot --blend (opened with its Python off, never
written) or an empty file. That is saved to --out, and one line names the armature and its take (the
Action), which `cycle` takes as --armature and --action. Exit 2 on bad input.
"""

import argparse
import contextlib
import os
import sys
import tempfile

IMPORTERS = (".bvh", ".fbx")


def main(argv=None):
    p = argparse.ArgumentParser(prog="import_take.py", description=__doc__.splitlines()[0])
    p.add_argument("take", help="the take: a .bvh or .fbx file")
    p.add_argument("--blend", help="the shot to import the take into (its terrain and path); never modified")
    p.add_argument("--out", required=True, help="the .blend to save")
    p.add_argument("--scale", type=float, default=0.01, help="a BVH's scale to metres (default 0.01: centimetres)")
    args = p.parse_args(argv)
    kind = os.path.splitext(args.take)[1].lower()
    if kind not in IMPORTERS or not os.path.isfile(args.take):
        return fail(f"'{args.take}' is no .bvh or .fbx file; give a take's file")
    if args.blend and not os.path.isfile(args.blend):
        return fail(f"--blend '{args.blend}': no such file; give the shot's .blend, or leave --blend out")
    if args.blend and os.path.realpath(args.blend) == os.path.realpath(args.out):
        return fail(f"--out and --blend are the same file '{args.out}'; give --out a file of its own")
    import bpy

    if args.blend:
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(args.blend), use_scripts=False)
    else:
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    before = set(bpy.data.objects)
    path = os.path.abspath(args.take)  # Blender takes a relative path from $PWD, not the process's folder
    try:
        with held_output():
            if kind == ".bvh":
                bpy.ops.import_anim.bvh(filepath=path, global_scale=args.scale, frame_start=1, update_scene_fps=True)
            else:
                bpy.ops.import_scene.fbx(filepath=path)
    except RuntimeError as exc:  # the importer's own error, or its traceback's last line (a file it cannot parse)
        why = [line for line in str(exc).splitlines() if line.strip() and not line.startswith("Location:")][-1]
        return fail(f"Blender's importer cannot read '{args.take}' ({why.removeprefix('Error: ')}); give a take's file")
    ob = next((o for o in bpy.data.objects if o not in before and o.type == "ARMATURE"), None)
    take = ob.animation_data.action if ob and ob.animation_data else None
    if take is None:
        return fail(f"'{args.take}' holds no animated armature; give a take's file")
    bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(args.out))
    first, last = (int(f) for f in take.frame_range)
    print(f"walker: imported armature '{ob.name}', take '{take.name}' (frames {first}-{last}) -> {args.out}")
    return 0


@contextlib.contextmanager
def held_output():
    """The block's output (Blender's importers print from C and Python alike) held in a temporary file and
    passed on to stdout if the block succeeds; dropped if it fails, as its error says why in one line."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 1)
        os.dup2(held.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            for fd, old in zip((1, 2), saved):
                os.dup2(old, fd)
                os.close(old)
        held.seek(0)
        sys.stdout.write(held.read().decode(errors="replace"))


def fail(message):
    """Bad input: one line on stderr, exit status 2, nothing written."""
    print(f"walker: error: {message}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
