"""`bake_cli.py batch`: every bake of a job file, on local worker processes, a Dask cluster or Flamenco.

Every bake runs `scripts/bake_cli.py` in a fresh process, so one bad file (even one that crashes Blender)
fails only its own job, no bpy state passes from one bake to the next, and the command a job runs is
the same here, on a Dask worker and in a Flamenco task. The whole job file is checked before any work.

Exit codes: 0 every job baked (or skipped), 2 a bad job file or option (every error listed), 3 some
jobs failed (named on stderr), 130 interrupted.

dask.distributed is imported for --scheduler alone (walker_cli/farm.py), and never by the add-on.
"""

import importlib.util
import json
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed

from walker_cli import farm, interpreter, jobfile
from walker_cli.options import InputError, Parser
from walker_cli.task import CLI, make_folders, run_task


def run_local(tasks, cli, workers, done):
    """Each task in its own process, at most `workers` at a time."""
    pool = ThreadPoolExecutor(workers)
    try:
        futures = {pool.submit(run_task, t.argv, t.report, cli): t for t in tasks}
        for fut in as_completed(futures):
            done(futures[fut], fut.result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


class Progress:
    """One line per finished job, then the overall count with elapsed time and ETA."""

    def __init__(self, total, results):
        self.total, self.done, self.failed, self.t0, self.results = total, 0, 0, time.perf_counter(), results

    def __call__(self, task, result):
        self.results[task.label] = result
        self.done += 1
        self.failed += not result["ok"]
        said = f"{result['frames']} frames" if result["ok"] else f"FAILED: {result['error']}"
        print(
            f"walker: [{self.done}/{self.total}] {task.label}: {said} ({result['seconds']:.2f} s) -> {task.out}",
            flush=True,
        )
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        print(
            f"walker: progress {self.done}/{self.total} jobs, {self.failed} failed, "
            f"elapsed {elapsed:.1f} s, ETA {eta:.1f} s",
            flush=True,
        )


def table(tasks, results, base):
    rows = [("job", "output", "frames", "time", "result", "error")]
    for t in tasks:
        r = results[t.label]
        state = "skipped" if r.get("skipped") else "ok" if r["ok"] else "FAILED"
        rows.append(
            (
                t.label,
                os.path.relpath(t.out, base),
                "" if r["frames"] is None else str(r["frames"]),
                "" if r.get("skipped") else f"{r['seconds']:.2f} s",
                state,
                r["error"],
            )
        )
    widths = [max(len(row[c]) for row in rows) for c in range(5)]
    return "\n".join("  ".join([*(cell.ljust(w) for cell, w in zip(row, widths)), row[5]]).rstrip() for row in rows)


def arguments(argv):
    p = Parser(prog="bake_cli.py batch", description="Bake every job of a TOML job file.")
    p.add_argument("jobs", metavar="JOBS.toml")
    p.add_argument("--workers", type=int, help="bakes at once on this machine (default: the number of CPUs)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster, e.g. tcp://HOST:8786")
    p.add_argument("--skip-existing", action="store_true", help="skip jobs whose output exists: resume a batch")
    p.add_argument(
        "--flamenco-job",
        metavar="FILE.json",
        help="write the Flamenco Manager job submission (type walker-bake) instead of baking",
    )
    args = p.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers {args.workers}: give 1 or more")
    if args.workers is not None and args.scheduler:
        raise InputError("--workers is for this machine; with --scheduler the cluster's workers run the jobs")
    return args


def write_flamenco_job(args, tasks):
    for t in tasks:  # the farm's bake_cli.py refuses a missing folder; the farm sees these paths too
        if (why := make_folders(t.outputs)) is not None:
            raise InputError(f"{t.label}: {why}")
    submission = farm.flamenco_job(tasks, CLI, os.path.basename(args.jobs))
    with open(args.flamenco_job, "w", encoding="utf-8") as f:
        json.dump(submission, f, indent=1, ensure_ascii=False)
    print(f"walker: {len(tasks)} Flamenco tasks -> {args.flamenco_job}")


def run_tasks(args, tasks, results):
    """Bake the tasks (but those --skip-existing skips), filling `results`; return the Progress.

    Each task's output folders are made first (bake_cli.py itself refuses a missing one); a folder that
    cannot be made fails its job only."""
    todo, unmade = [], []
    for t in tasks:
        if args.skip_existing and os.path.exists(t.out):
            results[t.label] = dict(ok=True, skipped=True, frames=None, seconds=0.0, error="")
            print(f"walker: {t.label}: skipped, {t.out} exists", flush=True)
        elif (why := make_folders(t.outputs)) is not None:
            unmade.append((t, dict(ok=False, frames=None, seconds=0.0, error=why)))
        else:
            todo.append(t)
    progress = Progress(len(todo) + len(unmade), results)
    for t, result in unmade:
        progress(t, result)
    if args.scheduler:
        farm.run_dask(todo, CLI, args.scheduler, progress)
    elif todo:
        run_local(todo, CLI, min(args.workers or os.cpu_count() or 1, len(todo)), progress)
    return progress


def main(argv):
    """`bake_cli.py batch ...`, `argv` following the word batch."""
    try:
        args = arguments(argv)
        tasks = jobfile.load(args.jobs)
        if args.flamenco_job:  # the farm's Blender bakes: this Python needs no bpy
            write_flamenco_job(args, tasks)
            return 0
        if importlib.util.find_spec("bpy") is None:  # every job's bake_cli.py runs under this Python
            raise InputError(interpreter.wrong_python("has no bpy"))
        results = {}
        progress = run_tasks(args, tasks, results)
    except InputError as exc:
        for line in str(exc).splitlines():
            print(f"walker: error: {line}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("walker: interrupted; finished outputs are complete, rerun with --skip-existing", file=sys.stderr)
        return 130
    print(table(tasks, results, os.path.dirname(os.path.abspath(args.jobs))))
    failed = [t.label for t in tasks if not results[t.label]["ok"]]
    if failed:
        print(f"walker: {len(failed)} of {len(tasks)} jobs failed: {', '.join(failed)}", file=sys.stderr)
        return 3
    print(f"walker: all {len(tasks)} jobs done in {time.perf_counter() - progress.t0:.1f} s")
    return 0
