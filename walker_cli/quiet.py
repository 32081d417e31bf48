"""Blender's known noise kept out of the command line's output, everything else passed on.

Blender prints from C straight to the process's file descriptors 1 and 2, where redirecting Python's
sys.stdout catches nothing: opening a file prints `Read blend: "IN.blend"` (and, from a later Blender's
file, a line for each editor region it drops, which the command line never shows), saving prints `Info:
Saved copy as ".OUT.blend.k3j9x2.blend"` (the temporary file's name, on every save), and a headless
Workbench render prints `EGL Error (0x3009): EGL_BAD_MATCH: ...` lines (and, on Blender 5.1+,
`gpu.vulkan | WARNING Unable to initialize a Vulkan 1.1 instance.`) that look like failures but are not
(the render comes out right); each --export exporter prints its progress, naming the temporary file;
enabling Rigify and generating a rig (--demo --rig rigify) print Rigify's progress.
`filtered` points both descriptors (and sys.stdout and sys.stderr, through
which bpy writes an operator's reports) at temporary files for the duration of such a call, then writes
back, each to its own stream, every line that is not one of those (an error of Blender's included).
"""

import contextlib
import ctypes
import io
import os
import re
import sys
import tempfile

NOISE = (
    re.compile(rb'^([\d:.]+\s+blend\s+\| )?Read blend: "[^"]*"\s*$'),  # wm.open_mainfile, naming the input
    # ... and opening a file of a later Blender, whose editors' regions the command line never shows
    re.compile(rb'^Warning: region type \d+ missing in space type "[^"]*" \(id: \d+\) - removing region\s*$'),
    re.compile(rb'^Info: Saved (copy )?as "[^"]*"\s*$'),  # wm.save_as_mainfile, naming the temporary file
    re.compile(rb"^EGL Error \(0x[0-9A-Fa-f]+\): "),  # a Workbench render without a display
    # ... and Blender 5.1+ trying Vulkan first, before it falls back to OpenGL
    re.compile(rb"^[\d:.]+\s+gpu\.vulkan\s+\| WARNING Unable to initialize a Vulkan [\d.]+ instance\.\s*$"),
    # --export: each exporter's progress, naming the temporary file, and the blank lines around it
    re.compile(rb"^INFO Draco mesh compression is available, use library at "),
    re.compile(rb"^ERROR (Draco|MeshOptimizer) is not available because library could not be found at "),  # 5.3's
    # glTF exporter, which compresses nothing unless asked
    re.compile(rb"^[\d:.]+ \| INFO: (Starting|Finished) glTF 2\.0 export"),
    re.compile(rb"^FBX export starting\.\.\. '[^']*'\s*$"),
    re.compile(rb"^export finished in [\d.]+ sec\.\s*$"),
    re.compile(rb"^USD export of '[^']*' took [\d.]+ ms\s*$"),
    # --demo on Rigify's rigs: Rigify enabled, and Generate Rig's steps, each with its time in seconds
    re.compile(rb"^Reloading external (rigs|metarigs)\.\.\.\s*$"),
    re.compile(rb"^(Fetch rig|Clear rig animation data)\.\s*$"),
    re.compile(rb"^[A-Z][a-z]+( [a-z]+)*: \d+\.\d{3}\s*$"),
    re.compile(rb'^Info: Successfully generated: "[^"]*"\s*$'),
    re.compile(rb"^\s*$"),
)


def is_noise(line):
    return any(p.match(line) for p in NOISE)


def _flush_all():
    """Python's buffers and C's stdio buffers (where Blender's printf output waits when fd 1 is a pipe)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # no C library to ask (Windows): Python's flush is all
        pass


@contextlib.contextmanager
def filtered():
    """Run the block with file descriptors 1 and 2, and sys.stdout and sys.stderr (where bpy writes an
    operator's reports), going to temporary files; afterwards write back to the stream it was meant for
    every line but Blender's known noise (NOISE). An exception in the block still passes its output on."""
    streams = {1: sys.stdout, 2: sys.stderr}
    saved, spools = {}, {}
    _flush_all()
    try:
        for fd in streams:
            saved[fd] = os.dup(fd)
            spools[fd] = tempfile.TemporaryFile()
            os.dup2(spools[fd].fileno(), fd)
    except OSError:  # a descriptor closed (a daemon, an odd host): nothing to filter, run as is
        _restore(saved, spools, {})
        yield
        return
    sys.stdout, sys.stderr = (
        io.TextIOWrapper(open(fd, "wb", closefd=False), "utf-8", "backslashreplace", line_buffering=True)
        for fd in streams
    )
    try:
        yield
    finally:
        _flush_all()
        sys.stdout, sys.stderr = streams[1], streams[2]
        _restore(saved, spools, streams)


def _restore(saved, spools, streams):
    """The descriptors put back, and each spool's lines but the noise written to its stream."""
    for fd, copy in saved.items():
        os.dup2(copy, fd)
        os.close(copy)
    for fd, spool in spools.items():
        if fd in streams:
            spool.seek(0)
            kept = b"".join(line for line in spool.read().splitlines(keepends=True) if not is_noise(line))
            if kept and streams[fd] is not None:
                streams[fd].write(kept.decode("utf-8", errors="replace"))
                streams[fd].flush()
        spool.close()
