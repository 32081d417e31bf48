"""The command line's progress line: one updating line on a terminal, nothing on a pipe unless asked."""

import os
import pty
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
FIRST = "walker:   0% Reading the rig, walks, terrain and path ("


def _bake(tmp_path, *extra, stderr=subprocess.PIPE):
    """The demo baked by the command line, its stderr on `stderr`: the completed process."""
    cmd = [sys.executable, CLI, "--demo", "--out", str(tmp_path / "demo.blend"), *extra]
    return subprocess.run(cmd, stdout=subprocess.PIPE, stderr=stderr, text=True, cwd=ROOT, timeout=300)


def _read_all(fd):
    out = b""
    while True:
        try:
            chunk = os.read(fd, 65536)
        except OSError:  # the terminal's other end is closed: all is read
            return out
        if not chunk:
            return out
        out += chunk


def test_a_terminal_shows_one_updating_line(tmp_path):
    """On a terminal: each stage rewrites the one line in place (a carriage return, no new line), with
    the share done, the time so far and the time left; the line is cleared before the bake's result is
    printed, and stdout has none of it."""
    master, slave = pty.openpty()
    try:
        done = _bake(tmp_path, stderr=slave)
        os.close(slave)
        text = _read_all(master).decode()
    finally:
        os.close(master)
    assert done.returncode == 0, text
    start = text.index(FIRST)
    updates = text[start:].split("\r")
    blank = next(i for i, u in enumerate(updates) if u.strip() == "")  # the line cleared
    shown = updates[:blank]
    assert len(shown) >= 5 and all(u.startswith("walker: ") and "\n" not in u for u in shown), shown
    assert any(" Blending " in u and u.rstrip().endswith(" s left)") for u in shown), shown
    assert any("% Checking the grounding as Blender plays the bake (" in u for u in shown), shown
    assert len(updates[blank]) >= len(max(shown, key=len).rstrip())  # wide enough to clear the longest
    assert "walker: " in done.stdout and "%" not in done.stdout


def test_a_pipe_shows_nothing_unless_asked(tmp_path):
    """On a pipe, no progress; with --progress, a line each stage."""
    quiet = _bake(tmp_path)
    assert quiet.returncode == 0 and "Blending" not in quiet.stderr and "\r" not in quiet.stderr, quiet.stderr
    asked = _bake(tmp_path, "--progress")
    lines = [ln for ln in asked.stderr.splitlines() if ln.startswith("walker: ") and "% " in ln]
    assert asked.returncode == 0 and "\r" not in asked.stderr
    assert len(lines) >= 5 and lines[0].startswith(FIRST), asked.stderr
    assert any(ln.startswith("walker:  40% Blending ") and ln.endswith(" s left)") for ln in lines), lines
