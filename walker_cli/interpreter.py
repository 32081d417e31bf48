"""The Python the command line needs, and what to say when it runs under another one.

Standard library only, and no syntax newer than Python 3.6, so scripts/bake_cli.py can say it under
whatever `python` a user runs it with, before importing the rest of Walker (which needs Python 3.11+,
numpy and, to bake, bpy).
"""

import os
import sys

VENV_PYTHON = os.path.join(".venv", "bpy-5.0.1", "bin", "python")  # what ./scripts/demo.sh sets up


def wrong_python(problem="has no bpy"):
    """The error for a Python that cannot run the command line: `problem` is what it lacks, as 'has no
    bpy' or 'is Python 3.9, older than 3.11'."""
    return (
        "this Python ({}) {}: run bake_cli.py with {} (./scripts/demo.sh or scripts/setup_env.sh 5.0.1 "
        "sets it up), or under Blender: blender -b IN.blend --python scripts/bake_cli.py -- ..."
    ).format(sys.executable or "python", problem, VENV_PYTHON)


def refuse(problem):
    """The error as the command line's one line, and its exit code (2, bad input)."""
    print("walker: error: " + wrong_python(problem), file=sys.stderr)
    return 2
