"""scripts/test.sh: a version that cannot be set up is skipped and named, the others run; the exit status
is 1 only when a run failed, when no version ran, or on CI (CI=true) when any was skipped.

Nothing is installed: the scripts run from copies in a temporary root whose .venv/bpy-VERSION links to
the venv running these tests, with a PATH holding the few tools they use and no Python, so the fake
version 9.9.9 finds no Python 3.13 to set up (and pytest is only asked for --version)."""

import os
import shutil
import subprocess
import sys

import bpy
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VERSION = bpy.app.version_string.split()[0]
TOOLS = ("bash", "dirname", "cmp", "cp", "rm", "cat", "grep", "tail", "mktemp")
MISSING = "skipped: Blender 9.9.9's bpy needs Python 3.13: no python3.13 on PATH or in pyenv"


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    venv = sys.prefix
    if os.path.basename(venv) != f"bpy-{VERSION}" or not os.path.isfile(os.path.join(venv, ".requirements")):
        pytest.skip("not run from a venv that scripts/setup_env.sh made")
    with (
        open(os.path.join(ROOT, "requirements-dev.txt"), "rb") as a,
        open(os.path.join(venv, ".requirements"), "rb") as b,
    ):
        if a.read() != b.read():
            pytest.skip("this venv's requirements are not requirements-dev.txt's: setup_env.sh would pip install")
    top = tmp_path_factory.mktemp("root")
    (top / "scripts").mkdir()
    for name in ("test.sh", "setup_env.sh"):
        shutil.copy2(os.path.join(ROOT, "scripts", name), top / "scripts" / name)
    shutil.copy2(os.path.join(ROOT, "requirements-dev.txt"), top / "requirements-dev.txt")
    (top / ".venv").mkdir()
    (top / ".venv" / f"bpy-{VERSION}").symlink_to(venv)
    (top / "bin").mkdir()
    for tool in TOOLS:
        (top / "bin" / tool).symlink_to(shutil.which(tool))
    return top


def run_test_sh(root, *args, ci=None):
    env = {"PATH": str(root / "bin"), "HOME": str(root)}
    if ci is not None:
        env["CI"] = ci
    return subprocess.run(
        [str(root / "bin" / "bash"), str(root / "scripts" / "test.sh"), *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )


def test_a_version_without_its_python_is_skipped_and_the_others_run(root):
    p = run_test_sh(root, "9.9.9", VERSION, "--", "--version")
    assert p.returncode == 0, p.stdout + p.stderr
    assert f"== Blender 9.9.9: {MISSING} (see the README's Two commands)" in p.stderr
    assert f"== Blender {VERSION} (Python 3." in p.stdout
    assert f"== passed: {VERSION}; failed: none; skipped: 1" in p.stdout
    assert "== skipped Blender 9.9.9: Blender 9.9.9's bpy needs Python 3.13" in p.stderr
    assert not (root / ".venv" / "bpy-9.9.9").exists()


def test_on_ci_a_skipped_version_fails(root):
    p = run_test_sh(root, "9.9.9", VERSION, "--", "--version", ci="true")
    assert p.returncode == 1, p.stdout + p.stderr
    assert f"== passed: {VERSION}; failed: none; skipped: 1" in p.stdout
    assert "test.sh: on CI (CI=true) every version must run; 1 could not be set up" in p.stderr


def test_no_version_set_up_fails(root):
    p = run_test_sh(root, "9.9.9", "--", "--version", ci="false")
    assert p.returncode == 1, p.stdout + p.stderr
    assert MISSING in p.stderr
    assert "== passed: none; failed: none; skipped: 1" in p.stdout
    assert "test.sh: no version could be set up, so no tests ran" in p.stderr


def test_a_failed_run_fails(root):
    p = run_test_sh(root, VERSION, "9.9.9", "--", "--no-such-pytest-option")
    assert p.returncode == 1, p.stdout + p.stderr
    assert f"== passed: none; failed: {VERSION}; skipped: 1" in p.stdout


def test_tests_run_in_a_checkout_whose_folder_name_is_no_python_name(tmp_path):
    """A clone into `walker-main` runs the tests: pytest imports the package root there without a package."""
    top = tmp_path / "walker-main"
    shutil.copytree(ROOT, top, ignore=shutil.ignore_patterns(".venv", ".git", "__pycache__", ".pytest_cache"))
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/test_manifest.py"],
        cwd=top,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
