"""Batch throughput: 16 bakes of a small scene with 1 and with 2 workers.

    .venv/bpy-5.0.1/bin/python -u benchmarks/bench_batch.py

Each job is one `bake_cli.py` process (bpy start-up, open, bake, save), so the figure is whole jobs per
second, start-up included.
"""

import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]

import bpy  # noqa: E402
import builders as B  # noqa: E402

JOBS = 16
CONTACTS = ",".join(f"{k}={v}" for k, v in B.CONTACTS.items())


def main():
    with tempfile.TemporaryDirectory(prefix="walker-bench-") as tmp:
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        B.five_walks(B.rig("Hero"))
        B.bumpy("Ground")
        B.curve("Route", [(-6, -3, 0), (-1, 2, 0), (4, -2, 0)], "BEZIER")
        bpy.ops.wm.save_as_mainfile(filepath=os.path.join(tmp, "shot.blend"))
        seconds = {}
        for workers in (1, 2):
            folder = os.path.join(tmp, f"w{workers}")
            os.makedirs(os.path.join(folder, "baked"))
            jobs = os.path.join(folder, "jobs.toml")
            with open(jobs, "w") as f:
                f.write(f'[defaults]\nblend = "../shot.blend"\narmature = "Hero"\ncontacts = "{CONTACTS}"\n')
                f.writelines(f'[[job]]\nout = "baked/{k}.blend"\n' for k in range(JOBS))
            t0 = time.perf_counter()
            p = subprocess.run(
                [
                    sys.executable,
                    os.path.join(ROOT, "scripts", "bake_cli.py"),
                    "batch",
                    jobs,
                    "--workers",
                    str(workers),
                ],
                capture_output=True,
                text=True,
            )
            seconds[workers] = time.perf_counter() - t0
            if p.returncode != 0:
                sys.exit(p.stdout + p.stderr)
            print(
                f"{JOBS} jobs, {workers} worker{'s' * (workers > 1)}: {seconds[workers]:.2f} s, "
                f"{JOBS / seconds[workers]:.2f} jobs/s"
            )
        print(f"speed-up with 2 workers: {seconds[1] / seconds[2]:.2f}x (on {os.cpu_count()} CPUs)")


if __name__ == "__main__":
    main()
