"""A bake's output files, all or none: each written to a temporary file beside it, and every one renamed
into place only once all are written, the .blend last. And SIGTERM, raised as Ctrl-C is, so that it
leaves no temporary file either.

Standard library only.
"""

import contextlib
import os
import secrets
import signal
import threading

from walker_cli.options import InputError

WRITTEN = "every output was already in place, complete"


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C raises KeyboardInterrupt, so that the same clean-up runs: the bake's
    Action unmade, the temporary files removed. The CLI exits 143 (128 + 15) on it."""


def _terminate(signum, frame):
    raise Terminated


@contextlib.contextmanager
def sigterm_raises():
    """SIGTERM raises Terminated for the duration (in the main thread; elsewhere signals cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        if previous is not None:  # None: a handler set outside Python, which cannot be put back
            signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def signals_held(deliver=True):
    """Ctrl-C and SIGTERM wait until the block is done. Then, if `deliver`, the first of them raises as it
    would have (KeyboardInterrupt, Terminated), saying every output is in place; else it is dropped.

    Only signals with a Python handler are held (a handler set outside Python, or SIG_IGN, is left as
    it is)."""
    held = []
    swapped = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            if callable(signal.getsignal(sig)):
                swapped[sig] = signal.signal(sig, lambda signum, frame: held.append(signum))
    try:
        yield
    finally:
        for sig, previous in swapped.items():
            signal.signal(sig, previous)
    if held and deliver:
        raise (Terminated if held[0] == signal.SIGTERM else KeyboardInterrupt)(WRITTEN)


class Outputs:
    """A run's output files, all or none. `write(path, write)` has `write(tmp)` write the output `path` to
    a temporary file in its folder; when the block ends without an error, every temporary file is
    renamed into place, `last` (the .blend: `batch --skip-existing` takes an existing .blend for a
    finished job) after the others. An error or an interruption before that (Ctrl-C, SIGTERM under
    sigterm_raises) removes every temporary file and leaves no output, partial or complete, and every
    file as it was. The renames are made with Ctrl-C and SIGTERM held; if one of them fails, the outputs
    already renamed are removed again."""

    def __init__(self, last):
        self.last = last
        self.staged = []  # (temporary, final), in the order written

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        try:
            if kind is None:
                self.commit()
        finally:
            with signals_held(deliver=False):  # the run ends here anyway, with the error or interruption it has
                self.discard()

    def write(self, path, write):
        folder, base = os.path.split(os.path.abspath(path))
        tmp = temporary_name(folder, base)
        self.staged.append((tmp, path))  # before the file exists: discard() finds it, whenever this is interrupted
        try:
            write(tmp)
        except OSError as exc:  # the folder went away, the disk is full, ...
            raise InputError(f"cannot write '{path}': {exc.strerror or exc}") from None

    def commit(self):
        order = sorted(self.staged, key=lambda staged: staged[1] == self.last)  # `last` last, the rest in order
        for _, path in order:  # a folder made there during the bake: refused before any rename
            if os.path.isdir(path):
                raise InputError(f"cannot write '{path}': it is a folder; give a file name")
        with signals_held():
            renamed = []
            try:
                for tmp, path in order:
                    os.replace(tmp, path)
                    renamed.append(path)
            except OSError as exc:
                for done in renamed:
                    with contextlib.suppress(OSError):
                        os.remove(done)
                raise InputError(f"cannot write '{path}': {exc.strerror or exc}") from None
            self.staged.clear()

    def discard(self):
        for tmp, _ in self.staged:
            for name in (tmp, tmp + "@"):  # Blender saves a .blend through FILE@ and renames it to FILE
                with contextlib.suppress(FileNotFoundError):
                    os.remove(name)
        self.staged.clear()


def temporary_name(folder, base):
    """A free name for a temporary file of `base` in `folder`, hidden, with `base`'s extension."""
    while True:
        tmp = os.path.join(folder, f".{base}.{secrets.token_hex(4)}{os.path.splitext(base)[1]}")
        if not os.path.lexists(tmp) and not os.path.lexists(tmp + "@"):
            return tmp
