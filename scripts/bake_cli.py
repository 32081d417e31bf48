"""Walker's command line: bake a walk over a terrain into a new Action, or bake the embedded demo.

    python scripts/bake_cli.py --blend IN.blend --out OUT.blend [options]      (pip bpy)
    python scripts/bake_cli.py --demo --out demo.blend
    blender -b IN.blend --python scripts/bake_cli.py -- --out OUT.blend [options]
    python scripts/bake_cli.py batch JOBS.toml [--workers N] [--scheduler ADDRESS] [--skip-existing]
                                              [--flamenco-job FILE.json]
    python scripts/bake_cli.py cycle --blend IN.blend [--armature A] [--action TAKE] --out OUT.blend [options]

Exit codes: 0 baked, 2 bad input (one line on stderr), 1 unexpected failure, 130 interrupted (Ctrl-C),
143 terminated (SIGTERM);
batch: walker_cli/batch.py; cycle (a walk cycle cut from a take): walker_cli/cycle.py.
The command line itself is the walker_cli package beside the add-on (not shipped with it).
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from walker_cli import interpreter  # noqa: E402 - found through the repository root put on sys.path above

if sys.version_info < (3, 11):  # noqa: UP036 - under an older Python, Walker's own modules would not import
    sys.exit(interpreter.refuse("is Python {}.{}, older than 3.11".format(*sys.version_info[:2])))
try:
    from walker_cli.bake import main
except ModuleNotFoundError as exc:  # a Python without numpy (and, most likely, without bpy)
    if (exc.name or "").partition(".")[0] in ("walker_cli", "walker_addon"):
        raise  # Walker itself is broken: the traceback says where
    import importlib.util

    sys.exit(interpreter.refuse("has no " + ("bpy" if importlib.util.find_spec("bpy") is None else exc.name)))

if __name__ == "__main__":
    sys.exit(main())
