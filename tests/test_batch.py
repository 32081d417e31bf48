"""`bake_cli.py batch`: job files, parallel workers, failures, safe loading, resuming, crowds, Dask, Flamenco."""

import contextlib
import hashlib
import importlib.util
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import bpy
import builders as B
import numpy as np
import pytest
from evaluate import keys as baked_keys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(ROOT, "scripts", "bake_cli.py")
JS = os.path.join(ROOT, "scripts", "flamenco", "walker-bake.js")
CONTACTS = ",".join(f"{k}={v}" for k, v in B.CONTACTS.items())
DEFAULTS = f'[defaults]\ncontacts = "{CONTACTS}"\nterrain = "Ground"\n'


def batch(*args, env=None):
    return subprocess.run(
        [sys.executable, "-u", CLI, "batch", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
        env=env and {**os.environ, **env},
    )


def md5(path):
    with open(path, "rb") as f:
        return hashlib.md5(f.read()).hexdigest()


def job(blend, out, **options):
    return "[[job]]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in dict(blend=blend, out=out, **options).items())


def keys(path):
    """{action: {(data_path, index): keyframe co}} of the bakes in a saved file."""
    bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)
    return {action.name: baked_keys(action) for action in bpy.data.actions if action.name.endswith("_walk")}


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    """shots/hero.blend (one rig, two paths), shots/crowd.blend (20 rigs and paths), a corrupt and a
    booby-trapped .blend whose registered text block writes a marker file when it runs."""
    folder = tmp_path_factory.mktemp("batch") / "shots"
    folder.mkdir()
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    B.five_walks(B.rig("Hero"))
    B.bumpy("Ground")
    B.curve("Route", [(-6, -3, 0), (-1, 2, 0), (4, -2, 0)], "BEZIER")
    B.line("Short", (-4, 5, 0), 20.0, 5.0)
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "hero.blend"))
    marker = folder.parent / "marker.txt"
    text = bpy.data.texts.new("boom.py")
    text.write(f"open({str(marker)!r}, 'w').write('the file ran its own Python')\n")
    text.use_module = True
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "trap.blend"))
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    rigs = [B.rig(f"A{i}") for i in range(20)]
    B.five_walks(rigs[0])  # one set of walks for the whole crowd: the rigs share their bone names
    B.bumpy("Ground")
    for i in range(20):
        B.line(f"P{i}", (-8 + (i % 5) * 3, -8 + (i // 5) * 4, 0), 30.0 + 5 * i, 3.0)
    bpy.ops.wm.save_as_mainfile(filepath=str(folder / "crowd.blend"))
    (folder / "corrupt.blend").write_bytes(b"BLENDER-v500 this is not a blend file" * 10)
    return folder


def write_jobs(folder, text):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "baked").mkdir(exist_ok=True)
    path = folder / "jobs.toml"
    path.write_text(DEFAULTS + text)
    return path


MIXED = (
    job("../shots/hero.blend", "baked/route.blend", armature="Hero", path="Route")
    + job("../shots/corrupt.blend", "baked/corrupt.blend", armature="Hero")
    + job("../shots/hero.blend", "baked/short.blend", armature="Hero", path="Short", speed=1.1)
    + job("../shots/missing.blend", "baked/missing.blend", armature="Hero")
)


def test_bad_job_file_exits_2_listing_every_error(tmp_path):
    jobs = write_jobs(
        tmp_path,
        '[[job]]\nout = "baked/a.blend"\nspeed = "fast"\ntrust_scripts = true\n'
        '[[job]]\nblend = "a.blend"\nout = "baked/a.blend"\nforward_axis = "Q"\n'
        '[[crowd]]\nblend = "a.blend"\nout = "baked/c.blend"\n'
        'walkers = [{ path = "P" }, { armature = "A", out = "x" }]\n[oops]\n',
    )
    p = batch(jobs)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert all(line.startswith("walker: error: ") for line in lines), p.stderr
    expected = [
        "'oops': unknown",
        "job 1: field 'speed' must be a number",
        "job 1: field 'trust_scripts' is refused",
        "job 1: field 'blend' is missing",
        "job 2: field 'forward_axis' must be one of",
        "job 2: field 'out'",
        "written by job 1",
        "crowd 1 walker 1: field 'armature' is missing",
        "crowd 1 walker 2: field 'out' is the crowd's",
    ]
    for said in expected:
        assert said in p.stderr, said
    assert len(lines) == 8 and "Traceback" not in p.stderr
    assert os.listdir(tmp_path / "baked") == []
    assert batch(tmp_path / "none.toml").returncode == 2
    (tmp_path / "broken.toml").write_text("[[job]\n")
    p = batch(tmp_path / "broken.toml")
    assert p.returncode == 2 and "not a TOML file" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_feature_switches_in_a_job_file_mean_what_they_say(tmp_path):
    """`foot_ik = false` switches leg IK off (--no-foot-ik); `true` leaves the armature's setting, as an
    unset field does; `paper = true` passes --paper and `replace = false` passes nothing."""
    from walker_cli import jobfile
    from walker_cli.options import bake_parser

    jobs = write_jobs(
        tmp_path, job("a.blend", "baked/a.blend", foot_ik=False, smoothing=True, paper=True, replace=False, speed=1.2)
    )
    (task,) = jobfile.load(jobs)
    parsed = bake_parser().parse_args(task.argv)
    assert "--no-foot-ik" in task.argv and "--no-smoothing" not in task.argv
    assert (parsed.foot_ik, parsed.smoothing, parsed.foot_lock, parsed.paper, parsed.replace, parsed.speed) == (
        False,
        None,
        None,
        True,
        False,
        1.2,
    )


def test_failures_do_not_stop_the_others_and_workers_do_not_change_results(shots):
    inputs = {n: md5(shots / n) for n in os.listdir(shots)}
    baked = {}
    for workers in (1, 2):
        folder = shots.parent / f"mixed{workers}"
        p = batch(write_jobs(folder, MIXED), "--workers", workers)
        assert p.returncode == 3, p.stdout + p.stderr
        assert "2 of 4 jobs failed: job 2, job 4" in p.stderr
        assert "corrupt.blend' cannot be read" in p.stdout and "missing.blend' does not exist" in p.stdout
        assert sorted(os.listdir(folder / "baked")) == ["route.blend", "short.blend"]  # nothing partial
        assert p.stdout.count("walker: progress ") == 4 and "ETA" in p.stdout
        table = [row for row in p.stdout.splitlines() if not row.startswith("walker: ")]
        assert table[0].split() == ["job", "output", "frames", "time", "result", "error"]
        assert [row.split()[:2] for row in table[1:]] == [["job", "1"], ["job", "2"], ["job", "3"], ["job", "4"]]
        assert "ok" in table[1] and "FAILED" in table[2]
        baked[workers] = {n: keys(folder / "baked" / n) for n in ("route.blend", "short.blend")}
    assert {n: md5(shots / n) for n in os.listdir(shots)} == inputs, "an input was modified"
    for name, one in baked[1].items():
        two = baked[2][name]
        assert one.keys() == two.keys() == {"Hero_walk"}
        assert one["Hero_walk"].keys() == two["Hero_walk"].keys()
        for channel, co in one["Hero_walk"].items():
            assert np.array_equal(co, two["Hero_walk"][channel]), (name, channel)


def test_scripts_in_a_blend_never_run(shots):
    marker = shots.parent / "marker.txt"
    folder = shots.parent / "trap"
    p = batch(write_jobs(folder, job("../shots/trap.blend", "baked/trap.blend", armature="Hero", path="Short")))
    assert p.returncode == 0, p.stdout + p.stderr
    assert os.path.exists(folder / "baked" / "trap.blend") and not marker.exists()
    # The trap is real: the single CLI trusting the file's scripts sets it off.
    p = subprocess.run(
        [
            sys.executable,
            CLI,
            "--blend",
            shots / "trap.blend",
            "--out",
            folder / "trusted.blend",
            "--armature",
            "Hero",
            "--path",
            "Short",
            "--contacts",
            CONTACTS,
            "--trust-scripts",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    assert marker.exists()
    marker.unlink()


def test_killed_batch_resumes_with_skip_existing(shots):
    folder = shots.parent / "resume"
    jobs = write_jobs(
        folder,
        "".join(
            job("../shots/hero.blend", f"baked/{k}.blend", armature="Hero", path="Short", action_name=f"walk_{k}")
            for k in range(4)
        ),
    )
    proc = subprocess.Popen(
        [sys.executable, CLI, "batch", str(jobs), "--workers", "1"],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while not os.path.exists(folder / "baked" / "0.blend") and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    done = {n: os.stat(folder / "baked" / n).st_mtime_ns for n in os.listdir(folder / "baked") if not n.startswith(".")}
    assert "0.blend" in done and len(done) < 4
    for n in os.listdir(folder / "baked"):  # a temporary file of the bake killed midway, if any
        if n.startswith("."):
            os.remove(folder / "baked" / n)
    p = batch(jobs, "--skip-existing", "--workers", 2)
    assert p.returncode == 0, p.stdout + p.stderr
    assert p.stdout.count("skipped, ") == len(done)
    assert sorted(os.listdir(folder / "baked")) == [f"{k}.blend" for k in range(4)]
    assert all(os.stat(folder / "baked" / n).st_mtime_ns == t for n, t in done.items()), "a finished job was redone"


def test_crowd_of_20_walkers_in_one_pass(shots):
    folder = shots.parent / "crowd"
    walkers = ", ".join(f'{{ armature = "A{i}", path = "P{i}" }}' for i in range(20))
    jobs = write_jobs(
        folder, f'[[crowd]]\nblend = "../shots/crowd.blend"\nout = "baked/crowd.blend"\nwalkers = [{walkers}]\n'
    )
    p = batch(jobs)
    assert p.returncode == 0, p.stdout + p.stderr
    baked = keys(folder / "baked" / "crowd.blend")
    assert sorted(baked) == sorted(f"A{i}_walk" for i in range(20))
    for i in range(20):
        assert bpy.data.objects[f"A{i}"].animation_data.action.name == f"A{i}_walk"
    frames = sum(len(next(iter(k.values()))) // 2 for k in baked.values())
    assert f"crowd 1  baked/crowd.blend  {frames} " in p.stdout


def test_missing_output_folders_are_made_and_one_that_cannot_be_fails_its_job(shots, tmp_path):
    """The batch makes the folders of out, report and plot (the single CLI refuses a missing folder);
    where a folder cannot be made (a file is in the way), that job fails and the others run."""
    (tmp_path / "blocked").write_text("a file, not a folder")
    jobs = tmp_path / "jobs.toml"
    jobs.write_text(
        DEFAULTS
        + job(
            str(shots / "hero.blend"),
            "new/deep/a.blend",
            armature="Hero",
            path="Short",
            report="reports/a.json",
            plot="plots/a.png",
        )
        + job(str(shots / "hero.blend"), "blocked/b.blend", armature="Hero", path="Short")
    )
    p = batch(jobs)
    assert p.returncode == 3, p.stdout + p.stderr
    assert "1 of 2 jobs failed: job 2" in p.stderr
    assert f"job 2: FAILED: cannot create the output folder '{tmp_path / 'blocked'}': " in p.stdout
    for made in ("new/deep/a.blend", "reports/a.json", "plots/a.png"):
        assert os.path.getsize(tmp_path / made) > 100, made
    assert os.listdir(tmp_path / "new" / "deep") == ["a.blend"]


def test_flamenco_job_makes_the_output_folders_for_the_farm(tmp_path):
    """The farm's bake_cli.py refuses a missing folder, so writing the submission makes them (empty)."""
    jobs = tmp_path / "jobs.toml"
    jobs.write_text(job("shots/a.blend", "farm/out/a.blend", report="farm/reports/a.json"))
    p = batch(jobs, "--flamenco-job", tmp_path / "job.json")
    assert p.returncode == 0, p.stderr
    assert os.listdir(tmp_path / "farm" / "out") == [] and os.listdir(tmp_path / "farm" / "reports") == []
    (tmp_path / "blocked").write_text("a file, not a folder")
    jobs.write_text(job("shots/a.blend", "blocked/a.blend"))
    p = batch(jobs, "--flamenco-job", tmp_path / "job2.json")
    assert p.returncode == 2 and not os.path.exists(tmp_path / "job2.json")
    assert p.stderr == (
        f"walker: error: job 1: cannot create the output folder '{tmp_path / 'blocked'}': File exists\n"
    ), p.stderr


def readme_job_file():
    """The job file the README shows under Batch baking, verbatim."""
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        text = f.read()
    section = text[text.index("## Batch baking") :]
    return section[section.index("```toml\n") + len("```toml\n") : section.index("```\n", section.index("```toml"))]


def test_readme_job_file_example_runs_as_given(clean_bpy, tmp_path):
    """The README's example job file, as it stands there, over the two shots it names: shots/a.blend
    (Hero, Ground, Route, the walks by name) and shots/c.blend (A1 and A2 on P1 and P2); baked/ does not
    exist beforehand."""
    shots = tmp_path / "shots"
    shots.mkdir()
    B.five_walks(B.rig("Hero"))
    B.bumpy("Ground")
    B.curve("Route", [(-6, -3, 0), (-1, 2, 0), (4, -2, 0)], "BEZIER")
    bpy.ops.wm.save_as_mainfile(filepath=str(shots / "a.blend"))
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    crowd = [B.rig("A1"), B.rig("A2")]
    B.five_walks(crowd[0])
    B.bumpy("Ground")
    B.line("P1", (-8, -4, 0), 20.0, 4.0)
    B.line("P2", (-8, 4, 0), -20.0, 4.0)
    bpy.ops.wm.save_as_mainfile(filepath=str(shots / "c.blend"))
    jobs = tmp_path / "jobs.toml"
    jobs.write_text(readme_job_file())
    assert "[[crowd]]" in jobs.read_text() and 'blend = "shots/a.blend"' in jobs.read_text()
    p = batch(jobs)
    assert p.returncode == 0, p.stdout + p.stderr
    assert sorted(os.listdir(tmp_path / "baked")) == ["a.blend", "c.blend"]
    assert sorted(keys(tmp_path / "baked" / "a.blend")) == ["Hero_walk"]
    assert sorted(keys(tmp_path / "baked" / "c.blend")) == ["A1_walk", "A2_walk"]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def started(cmd, log, **kw):
    """A process of our own in its own session (a dask worker's nanny starts the worker as its child),
    killed with its whole group at the end, whatever happened."""
    with open(log, "w") as out:
        proc = subprocess.Popen(
            cmd, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True, **kw
        )
    try:
        yield proc
    finally:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=20)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            pass
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the group's stragglers, if any
        except ProcessLookupError:
            pass
        proc.wait(timeout=20)


def wait_for_port(port, proc, log, seconds=60):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        assert proc.poll() is None, open(log).read()
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise AssertionError(f"nothing listens on 127.0.0.1:{port}:\n" + open(log).read())


def test_dask_cluster_started_as_the_readme_says(shots, tmp_path):
    """`dask scheduler` and `dask worker` as separate processes, as the README starts them (loopback
    only): neither has Walker on its path, and the batch's jobs run, each failing or baking on its own."""
    distributed = pytest.importorskip("distributed")
    dask = os.path.join(os.path.dirname(sys.executable), "dask")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # no Walker on either's path
    folder = shots.parent / "dask"
    jobs = write_jobs(
        folder,
        job("../shots/hero.blend", "baked/route.blend", armature="Hero", path="Route")
        + job("../shots/missing.blend", "baked/missing.blend", armature="Hero"),
    )
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    scheduler_log, worker_log = tmp_path / "scheduler.log", tmp_path / "worker.log"
    loopback = ["--host", "127.0.0.1", "--dashboard-address", "127.0.0.1:0"]  # --no-dashboard still binds 0.0.0.0
    scheduler = [dask, "scheduler", "--port", str(port), *loopback]
    worker = [dask, "worker", address, "--nworkers", "1", "--nthreads", "1", *loopback]
    with started(scheduler, scheduler_log, cwd=tmp_path, env=env) as sp:
        wait_for_port(port, sp, scheduler_log)
        with started(worker, worker_log, cwd=ROOT, env=env):
            with distributed.Client(address, timeout=60) as client:
                client.wait_for_workers(1, timeout=60)
                assert client.run_on_scheduler(importlib.util.find_spec, "walker_cli") is None
                assert list(client.run(importlib.util.find_spec, "walker_cli").values()) == [None]
            p = batch(jobs, "--scheduler", address)
    said = p.stdout + p.stderr + scheduler_log.read_text() + worker_log.read_text()
    assert p.returncode == 3, said
    assert "1 of 2 jobs failed: job 2" in p.stderr, said
    assert "missing.blend' does not exist" in p.stdout, said
    assert "ModuleNotFoundError" not in said and "deserialization" not in said, said
    assert os.listdir(folder / "baked") == ["route.blend"]
    assert "Hero_walk" in keys(folder / "baked" / "route.blend")
    p = batch(jobs, "--scheduler", "tcp://127.0.0.1:9", env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "1s"})
    assert p.returncode == 2 and "cannot reach the scheduler" in p.stderr


NODE_STUB = """
const fs = require("fs");
const vm = require("vm");
const authored = [];
const author = {
  Task: (name, type) => { const t = {name, type, commands: []}; t.addCommand = (c) => t.commands.push(c); return t; },
  Command: (name, parameters) => ({name, parameters}),
};
const context = vm.createContext({author, JSON});
vm.runInContext(fs.readFileSync(process.argv[2], "utf8"), context);
const submission = JSON.parse(fs.readFileSync(process.argv[3], "utf8"));
const job = {settings: submission.settings, addTask: (t) => authored.push(t)};
vm.runInContext("compileJob", context)(job);
console.log(JSON.stringify({label: vm.runInContext("JOB_TYPE.label", context), tasks: authored}));
"""


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
def test_flamenco_job_type_compiles_to_the_cli_contract(shots, tmp_path):
    """Flamenco's `author` API is a stand-in here: Task(name, type).addCommand(Command(name, parameters))."""
    assert subprocess.run(["node", "--check", JS], capture_output=True).returncode == 0
    folder = shots.parent / "flamenco"
    jobs = write_jobs(
        folder,
        job("../shots/hero.blend", "baked/route.blend", armature="Hero", path="Route", report="baked/route.json")
        + '[[crowd]]\nblend = "../shots/crowd.blend"\nout = "baked/crowd.blend"\nreplace = true\n'
        'walkers = [{ armature = "A0", path = "P0" }, { armature = "A1", path = "P1" }]\n',
    )
    submission = tmp_path / "job.json"
    p = batch(jobs, "--flamenco-job", submission)
    assert p.returncode == 0, p.stderr
    assert os.listdir(folder / "baked") == []  # only the submission was written
    stub = tmp_path / "stub.js"
    stub.write_text(NODE_STUB)
    p = subprocess.run(["node", str(stub), JS, str(submission)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert [t["name"] for t in out["tasks"]] == ["job 1", "crowd 1"]
    for task in out["tasks"]:
        (command,) = task["commands"]
        assert task["type"] == "blender" and command["name"] == "blender-render"
        params = command["parameters"]
        assert params["exe"] == "{blender}" and params["exeArgs"] == "-b" and params["blendfile"] == ""
        assert params["args"][:4] == ["--disable-autoexec", "--python", CLI, "--"]
    args = out["tasks"][0]["commands"][0]["parameters"]["args"]
    assert f"--blend={shots / 'hero.blend'}" in args and f"--out={folder / 'baked' / 'route.blend'}" in args
    crowd = out["tasks"][1]["commands"][0]["parameters"]["args"]
    assert "--replace" in crowd and json.loads(crowd[-1].removeprefix("--walkers="))[1] == {
        "armature": "A1",
        "path": "P1",
    }
    # The arguments are the CLI's: run the first task's command line as Blender would pass it to the script.
    p = subprocess.run([sys.executable, CLI, "-b", *args], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert sorted(os.listdir(folder / "baked")) == ["route.blend", "route.json"]


def test_crowd_clashes_in_a_job_file_are_refused_before_any_job_runs(shots):
    """A [[crowd]] whose walkers would lose a bake is refused up front, by the command line's own crowd
    check, on what the job file says: one line per crowd naming the entry, its walkers, the armature or
    Action, and where the name comes from; exit 2, no job run, no file written."""
    folder = shots.parent / "clashes"
    crowd = '[[crowd]]\nblend = "../shots/crowd.blend"\nout = "baked/c{}.blend"\n{}walkers = [{}]\n'
    a0, a1 = '{ armature = "A0", path = "P0" }', '{ armature = "A1", path = "P1"'
    jobs = write_jobs(
        folder,
        job("../shots/hero.blend", "baked/fine.blend", armature="Hero", path="Route")
        + crowd.format(1, "", f'{a0}, {a1}, action_name = "A0_walk" }}')
        + crowd.format(2, 'action_name = "crowd_walk"\nreplace = true\n', f"{a0}, {a1} }}")
        + crowd.format(3, "", f'{a0}, {a1} }}, {{ armature = "A0", path = "P2" }}')
        + crowd.format(
            4, 'flat = "walk_flat"\n', f'{{ armature = "A0", path = "P0", action_name = "walk_flat" }}, {a1} }}'
        ),
    )
    p = batch(jobs)
    assert p.returncode == 2, p.stdout + p.stderr
    assert p.stderr.splitlines() == [
        "walker: error: crowd 1: walkers 1 and 2 both write Action 'A0_walk' (walker 1: the default, "
        "<armature>_walk; walker 2: action_name), so one bake would replace the other; give each walker its "
        "own action_name",
        "walker: error: crowd 2: walkers 1 and 2 both write Action 'crowd_walk' (walker 1: action_name; "
        "walker 2: action_name), so one bake would replace the other; give each walker its own action_name",
        "walker: error: crowd 3: walkers 1 and 3 both walk armature 'A0'; each armature walks once per crowd",
        "walker: error: crowd 4: walker 1 writes Action 'walk_flat' (action_name), walker 2's flat walk; "
        "give walker 1 another action_name",
    ]
    assert p.stdout == "" and os.listdir(folder / "baked") == []
