"""Batch baking: a TOML job file of bakes and crowds, run on local worker processes or a Dask cluster.

    python scripts/bake_cli.py batch JOBS.toml [--workers N] [--scheduler ADDRESS] [--skip-existing]
                                              [--flamenco-job FILE.json]

Every bake runs `scripts/bake_cli.py` in a fresh process, so one bad file (even one that crashes Blender)
fails only its own job, no bpy state passes from one bake to the next, and the command a job runs is
the same here, on a Dask worker and in a Flamenco task. The whole job file is checked before any work.

Exit codes: 0 every job baked (or skipped), 2 a bad job file or option (every error listed), 3 some
jobs failed (named on stderr), 130 interrupted.

Standard library only: dask.distributed is imported for --scheduler alone, and never by the add-on.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import tomllib
import uuid
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass

from walker_addon.core.pose import ROLES

# The options a crowd's walkers may each give for themselves; the rest are the crowd's.
WALKER_OPTIONS = {"armature", "terrain", "path", *ROLES, "contacts", "frame_start", "frame_end", "speed",
                  "forward_axis", "action_name"}
PATHS = ("blend", "out", "report", "preview", "plot")  # relative to the job file; all but blend are written
NOT_IN_A_JOB_FILE = {
    "help": "is not a bake option",
    "demo": "is not a bake of a file",
    "trust_scripts": "is refused: batch mode never runs the Python a .blend carries",
    "walkers": "belongs to a [[crowd]] entry, as its walkers = [...]",
}


class BatchError(Exception):
    """A bad job file or option: every line is one error."""


class Parser(argparse.ArgumentParser):
    def error(self, message):
        raise BatchError(message)


@dataclass
class Job:
    label: str          # "job 2", "crowd 1": the entry's kind and place in the job file
    out: str            # absolute
    report: str | None  # absolute, when the entry asks for one
    argv: list          # bake_cli.py's arguments, without --report


def options(cli_parser):
    """{dest: argparse action} of the CLI's long options a job file may give."""
    return {a.dest: a for a in cli_parser._actions
            if a.dest not in NOT_IN_A_JOB_FILE and any(o.startswith("--") for o in a.option_strings)}


def check_value(action, value):
    """Why `value` does not suit a CLI option, or None."""
    if action.nargs == 0:  # a flag
        return None if isinstance(value, bool) else f"must be true or false, not {value!r}"
    kind = {int: (int,), float: (int, float)}.get(action.type, (str,))
    if isinstance(value, bool) or not isinstance(value, kind):
        return f"must be {'a number' if action.type is float else 'an integer' if action.type is int else 'a string'}" \
               f", not {value!r}"
    if action.choices and value not in action.choices:
        return f"must be one of {', '.join(action.choices)}, not {value!r}"
    return None


def check_fields(where, table, opts, allowed, errors):
    """Collect an entry's field errors; return its fields that are known options."""
    if not isinstance(table, dict):
        errors.append(f"{where}: must be a table, not {table!r}")
        return {}
    good = {}
    for key, value in table.items():
        if key in NOT_IN_A_JOB_FILE:
            errors.append(f"{where}: field '{key}' {NOT_IN_A_JOB_FILE[key]}")
        elif key not in allowed:
            errors.append(f"{where}: field '{key}' is the crowd's, not one walker's" if key in opts
                          else f"{where}: unknown field '{key}'")
        elif (why := check_value(opts[key], value)) is not None:
            errors.append(f"{where}: field '{key}' {why}")
        else:
            good[key] = value
    return good


def load(path, cli_parser):
    """The jobs of a job file, in file order ([[job]] entries, then [[crowd]] entries), all checked.

    Raises BatchError listing every error, each with its entry and field."""
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise BatchError(f"{path}: cannot read the job file: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise BatchError(f"{path}: not a TOML file: {exc}") from None
    opts, errors = options(cli_parser), []
    for key in data.keys() - {"defaults", "job", "crowd"}:
        errors.append(f"'{key}': unknown; a job file holds [defaults], [[job]] and [[crowd]] entries")
    raw_defaults = data.get("defaults", {})
    defaults = check_fields("[defaults]", raw_defaults, opts, opts, errors)
    base = os.path.dirname(os.path.abspath(path))
    entries = []
    for kind in ("job", "crowd"):
        listed = data.get(kind, [])
        if not isinstance(listed, list):
            errors.append(f"'{kind}': must be [[{kind}]] entries")
            continue
        for k, table in enumerate(listed, 1):
            where = f"{kind} {k}"
            given = table if isinstance(table, dict) else {}
            own = {key: v for key, v in given.items() if key != "walkers"} if kind == "crowd" else table
            fields = {**defaults, **check_fields(where, own, opts, opts, errors)}
            for key in ("blend", "out"):
                if key not in given and not (isinstance(raw_defaults, dict) and key in raw_defaults):
                    errors.append(f"{where}: field '{key}' is missing")
            walkers = check_walkers(where, given.get("walkers"), opts, errors) if kind == "crowd" else None
            for key in PATHS:
                if key in fields:
                    fields[key] = os.path.normpath(os.path.join(base, fields[key]))
            entries.append((where, fields, walkers))
    if not entries and not errors:
        errors.append(f"{path}: no [[job]] or [[crowd]] entries")
    errors += check_outputs(entries)
    if errors:
        raise BatchError("\n".join(errors))
    return [job(where, fields, walkers, opts) for where, fields, walkers in entries]


def check_walkers(where, walkers, opts, errors):
    if not isinstance(walkers, list) or not walkers:
        errors.append(f"{where}: field 'walkers' must be a list of {{ armature = ..., path = ... }}, "
                      f"one per walker")
        return None
    good, seen = [], {}
    for k, walker in enumerate(walkers, 1):
        at = f"{where} walker {k}"
        fields = check_fields(at, walker, opts, WALKER_OPTIONS, errors)
        if isinstance(walker, dict) and "armature" not in walker:
            errors.append(f"{at}: field 'armature' is missing")
        elif fields.get("armature") in seen:
            errors.append(f"{at}: field 'armature' '{fields['armature']}' is walker {seen[fields['armature']]}'s "
                          f"too; each armature walks once per crowd")
        seen.setdefault(fields.get("armature"), k)
        good.append(fields)
    return good


def check_outputs(entries):
    """No two entries write one file, and none writes any entry's input."""
    errors, writers = [], {}
    inputs = {fields.get("blend") for _, fields, _ in entries}
    for where, fields, _ in entries:
        for key in PATHS[1:]:
            target = fields.get(key)
            if target is None:
                continue
            if target in inputs:
                errors.append(f"{where}: field '{key}' '{target}' is an input .blend of this job file; "
                              f"inputs are never written")
            elif target in writers:
                errors.append(f"{where}: field '{key}' '{target}' is written by {writers[target]} too")
            writers.setdefault(target, f"{where} ({key})")
    return errors


def job(where, fields, walkers, opts):
    argv = []
    for key, value in fields.items():
        flag = next(o for o in opts[key].option_strings if o.startswith("--"))
        if key != "report" and value is not False:
            argv.append(flag if value is True else f"{flag}={value}")
    if walkers is not None:
        argv.append("--walkers=" + json.dumps(walkers, ensure_ascii=False))
    return Job(where, fields["out"], fields.get("report"), argv)


def run_job(argv, report, cli):
    """Bake one job in a fresh process running `cli`: {ok, frames, seconds, error}. Never raises, so it
    is the one task function for the local workers and for Dask."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="walker-") as tmp:
        report = report or os.path.join(tmp, "report.json")
        try:
            p = subprocess.run([sys.executable, "-u", cli, *argv, f"--report={report}"], capture_output=True,
                               text=True, stdin=subprocess.DEVNULL)
        except OSError as exc:
            return dict(ok=False, frames=None, seconds=time.perf_counter() - t0, error=f"cannot start: {exc}")
        seconds = time.perf_counter() - t0
        if p.returncode != 0:
            return dict(ok=False, frames=None, seconds=seconds, error=failure(p.returncode, p.stderr))
        with open(report, encoding="utf-8") as f:
            data = json.load(f)
    return dict(ok=True, frames=sum(r["summary"]["frames"] for r in data.get("walkers", [data])),
                seconds=seconds, error="")


def failure(code, stderr):
    """One line for a failed bake: the CLI's own error line, else the last thing it said."""
    lines = [line.strip() for line in stderr.splitlines() if line.strip()]
    said = [line.removeprefix("walker: error: ") for line in lines if line.startswith("walker: error: ")]
    if code < 0:
        return f"killed by signal {-code}" + (f" ({lines[-1]})" if lines else "")
    return f"exit {code}: " + (said[-1] if said else lines[-1] if lines else "no message")


def run_local(jobs, cli, workers, done):
    """Each job in its own process, at most `workers` at a time."""
    pool = ThreadPoolExecutor(workers)
    try:
        futures = {pool.submit(run_job, j.argv, j.report, cli): j for j in jobs}
        for fut in as_completed(futures):
            done(futures[fut], fut.result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def run_dask(jobs, cli, address, done):
    """Each job a task on a Dask cluster; the task runs the bake in its own process."""
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise BatchError("--scheduler needs dask.distributed: pip install 'dask[distributed]'") from None
    try:
        client = Client(address)  # waits distributed.comm.timeouts.connect (default 30 s) for the scheduler
    except (OSError, TimeoutError) as exc:
        raise BatchError(f"--scheduler {address}: cannot reach the scheduler: {exc}") from None
    batch = uuid.uuid4().hex[:8]
    with client:
        futures = {client.submit(run_job, j.argv, j.report, cli, key=f"walker-{batch}-{k}", pure=False): j
                   for k, j in enumerate(jobs)}
        for fut in dask_completed(futures):
            try:
                result = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker fails its job, not the batch
                result = dict(ok=False, frames=None, seconds=0.0, error=f"dask: {type(exc).__name__}: {exc}")
            done(futures[fut], result)


def flamenco_job(jobs, cli, name):
    """The Flamenco Manager job submission for scripts/flamenco/walker-bake.js: one task per job."""
    bakes = [{"name": j.label, "args": j.argv + ([f"--report={j.report}"] if j.report else [])} for j in jobs]
    return {"name": name, "type": "walker-bake", "priority": 50, "submitter_platform": sys.platform,
            "settings": {"bakes": json.dumps(bakes, ensure_ascii=False), "cli": cli}}


class Progress:
    """One line per finished job, then the overall count with elapsed time and ETA."""

    def __init__(self, total, results):
        self.total, self.done, self.failed, self.t0, self.results = total, 0, 0, time.perf_counter(), results

    def __call__(self, job, result):
        self.results[job.label] = result
        self.done += 1
        self.failed += not result["ok"]
        said = f"{result['frames']} frames" if result["ok"] else f"FAILED: {result['error']}"
        print(f"walker: [{self.done}/{self.total}] {job.label}: {said} ({result['seconds']:.2f} s) -> {job.out}",
              flush=True)
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        print(f"walker: progress {self.done}/{self.total} jobs, {self.failed} failed, "
              f"elapsed {elapsed:.1f} s, ETA {eta:.1f} s", flush=True)


def table(jobs, results, base):
    rows = [("job", "output", "frames", "time", "result", "error")]
    for j in jobs:
        r = results[j.label]
        state = "skipped" if r.get("skipped") else "ok" if r["ok"] else "FAILED"
        rows.append((j.label, os.path.relpath(j.out, base), "" if r["frames"] is None else str(r["frames"]),
                     "" if r.get("skipped") else f"{r['seconds']:.2f} s", state, r["error"]))
    widths = [max(len(row[c]) for row in rows) for c in range(5)]
    return "\n".join("  ".join([*(cell.ljust(w) for cell, w in zip(row, widths)), row[5]]).rstrip() for row in rows)


def arguments(argv):
    p = Parser(prog="bake_cli.py batch", description="Bake every job of a TOML job file.")
    p.add_argument("jobs", metavar="JOBS.toml")
    p.add_argument("--workers", type=int, help="bakes at once on this machine (default: the number of CPUs)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster, e.g. tcp://HOST:8786")
    p.add_argument("--skip-existing", action="store_true", help="skip jobs whose output exists: resume a batch")
    p.add_argument("--flamenco-job", metavar="FILE.json",
                   help="write the Flamenco Manager job submission (type walker-bake) instead of baking")
    args = p.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        raise BatchError(f"--workers {args.workers}: give 1 or more")
    if args.workers is not None and args.scheduler:
        raise BatchError("--workers is for this machine; with --scheduler the cluster's workers run the jobs")
    return args


def main(argv, cli_parser, cli):
    """`bake_cli.py batch ...`; `cli_parser` is the single CLI's parser, `cli` its path."""
    try:
        args = arguments(argv)
        jobs = load(args.jobs, cli_parser)
        if args.flamenco_job:
            submission = flamenco_job(jobs, cli, os.path.basename(args.jobs))
            with open(args.flamenco_job, "w", encoding="utf-8") as f:
                json.dump(submission, f, indent=1, ensure_ascii=False)
            print(f"walker: {len(jobs)} Flamenco tasks -> {args.flamenco_job}")
            return 0
        results = {}
        todo = []
        for j in jobs:
            if args.skip_existing and os.path.exists(j.out):
                results[j.label] = dict(ok=True, skipped=True, frames=None, seconds=0.0, error="")
                print(f"walker: {j.label}: skipped, {j.out} exists", flush=True)
            else:
                todo.append(j)
        progress = Progress(len(todo), results)
        if args.scheduler:
            run_dask(todo, cli, args.scheduler, progress)
        elif todo:
            run_local(todo, cli, min(args.workers or os.cpu_count() or 1, len(todo)), progress)
    except BatchError as exc:
        for line in str(exc).splitlines():
            print(f"walker: error: {line}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("walker: interrupted; finished outputs are complete, rerun with --skip-existing", file=sys.stderr)
        return 130
    print(table(jobs, results, os.path.dirname(os.path.abspath(args.jobs))))
    failed = [j.label for j in jobs if not results[j.label]["ok"]]
    if failed:
        print(f"walker: {len(failed)} of {len(jobs)} jobs failed: {', '.join(failed)}", file=sys.stderr)
        return 3
    print(f"walker: all {len(jobs)} jobs done in {time.perf_counter() - progress.t0:.1f} s")
    return 0
