"""A batch on a render farm: its tasks on a Dask cluster, or as a Flamenco Manager job submission.

dask.distributed is imported by run_dask alone, so the rest of the batch runs without it.
"""

import json
import subprocess
import sys
import uuid

from walker_cli.options import InputError
from walker_cli.task import command, result_of


def run_dask(tasks, cli, address, done):
    """Each task submitted to a Dask cluster, whose worker runs the bake in its own process.

    The scheduler unpickles every task it is given, and has no Walker on its path: a task is
    subprocess.run (the standard library's) of plain strings, task.command(): this Python (which must be
    at the same path on the workers) running walker_cli/task.py, which runs the bake as the local
    workers do and prints the result; the CompletedProcess is read here."""
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise InputError("--scheduler needs dask.distributed: pip install 'dask[distributed]'") from None
    try:
        client = Client(address)  # waits distributed.comm.timeouts.connect (default 30 s) for the scheduler
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--scheduler {address}: cannot reach the scheduler: {exc}") from None
    batch = uuid.uuid4().hex[:8]
    with client:
        futures = {
            client.submit(
                subprocess.run,
                command(t.argv, t.report, cli),
                capture_output=True,
                text=True,
                stdin=subprocess.DEVNULL,
                key=f"walker-{batch}-{k}",
                pure=False,
            ): t
            for k, t in enumerate(tasks)
        }
        for fut in dask_completed(futures):
            try:
                p = fut.result()
                result = result_of(p.returncode, p.stdout, p.stderr)
            except Exception as exc:  # noqa: BLE001 - a lost worker fails its job, not the batch
                said = " ".join(str(exc).split())  # one line in the table
                result = dict(ok=False, frames=None, seconds=0.0, error=f"dask: {type(exc).__name__}: {said}")
            done(futures[fut], result)


def flamenco_job(tasks, cli, name):
    """The Flamenco Manager job submission for scripts/flamenco/walker-bake.js: one Flamenco task per task."""
    bakes = [{"name": t.label, "args": t.argv + ([f"--report={t.report}"] if t.report else [])} for t in tasks]
    return {
        "name": name,
        "type": "walker-bake",
        "priority": 50,
        "submitter_platform": sys.platform,
        "settings": {"bakes": json.dumps(bakes, ensure_ascii=False), "cli": cli},
    }
