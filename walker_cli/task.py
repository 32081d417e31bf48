"""One bake of a batch: its bake_cli.py command line, and running it in a fresh process.

Standard library only, and a script too: `python task.py JSON` runs one task and prints its result as
JSON, which is how a Dask worker runs it (walker_cli/farm.py), so no Walker module is ever unpickled or
imported by the Dask scheduler or worker processes.
"""

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

# The command line each task runs, here, on a Dask worker (the same path) and in a Flamenco task.
CLI = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scripts", "bake_cli.py")
SCRIPT = os.path.abspath(__file__)  # this file, which a Dask worker runs as a script (main below)


@dataclass
class Task:
    label: str  # "job 2", "crowd 1": the entry's kind and place in the job file
    out: str  # absolute
    report: str | None  # absolute, when the entry asks for one
    argv: list  # bake_cli.py's arguments, without --report
    outputs: tuple = ()  # absolute: every file the bake writes (out, report, preview, plot)


def run_task(argv, report, cli):
    """Bake one task in a fresh process running `cli`: {ok, frames, seconds, error}. Never raises, so it
    is the one task function for the local workers and for Dask."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="walker-") as tmp:
        report = report or os.path.join(tmp, "report.json")
        try:
            p = subprocess.run(
                [sys.executable, "-u", cli, *argv, f"--report={report}"],
                capture_output=True,
                text=True,
                stdin=subprocess.DEVNULL,
            )
        except OSError as exc:
            return dict(ok=False, frames=None, seconds=time.perf_counter() - t0, error=f"cannot start: {exc}")
        seconds = time.perf_counter() - t0
        if p.returncode != 0:
            return dict(ok=False, frames=None, seconds=seconds, error=failure(p.returncode, p.stderr))
        with open(report, encoding="utf-8") as f:
            data = json.load(f)
    return dict(
        ok=True, frames=sum(r["summary"]["frames"] for r in data.get("walkers", [data])), seconds=seconds, error=""
    )


def make_folders(outputs):
    """Create the folders `outputs` go in, where missing: None, or why one could not be made."""
    for path in outputs:
        folder = os.path.dirname(path)
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as exc:
            return f"cannot create the output folder '{folder}': {exc.strerror or exc}"
    return None


def failure(code, stderr):
    """One line for a failed bake: the CLI's own error line, else the last thing it said."""
    lines = [line.strip() for line in stderr.splitlines() if line.strip()]
    said = [line.removeprefix("walker: error: ") for line in lines if line.startswith("walker: error: ")]
    if code < 0:
        return f"killed by signal {-code}" + (f" ({lines[-1]})" if lines else "")
    return f"exit {code}: " + (said[-1] if said else lines[-1] if lines else "no message")


def command(argv, report, cli, python=sys.executable):
    """The command line that runs one task through main() below and prints its result as JSON."""
    return [python, "-u", SCRIPT, json.dumps(dict(argv=argv, report=report, cli=cli), ensure_ascii=False)]


def result_of(code, stdout, stderr):
    """The result of a task run by command(): {ok, frames, seconds, error}."""
    lines = stdout.strip().splitlines()
    if code == 0 and lines:
        try:
            result = json.loads(lines[-1])
        except ValueError:
            pass
        else:
            if isinstance(result, dict) and {"ok", "frames", "seconds", "error"} <= result.keys():
                return result
    return dict(ok=False, frames=None, seconds=0.0, error="the task runner failed: " + failure(code, stderr))


def main(args):
    """`python task.py JSON`, JSON giving argv, report and cli: the task run, its result printed as JSON."""
    task = json.loads(args[0])
    print(json.dumps(run_task(task["argv"], task["report"], task["cli"]), ensure_ascii=False))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
