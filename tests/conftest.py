import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


@pytest.fixture
def clean_bpy():
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    return bpy


_EXIT = {}


def pytest_sessionfinish(session, exitstatus):
    _EXIT["status"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """pip bpy 4.5 can deadlock in its own teardown when the interpreter exits after a full session
    (a futex wait after "Not freed memory blocks"; each test file alone exits cleanly). Everything is
    reported by now, so on 4.5 the process leaves at once with pytest's exit status."""
    import bpy

    if bpy.app.version < (5, 0, 0) and "status" in _EXIT:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT["status"])
