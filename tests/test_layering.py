"""The layering contracts of pyproject.toml (import-linter) hold, and they catch a planted import."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def lint_imports(root: Path) -> subprocess.CompletedProcess:
    lint = str(Path(sys.executable).with_name("lint-imports"))
    env = {"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"}
    return subprocess.run([lint, "--config", str(root / "pyproject.toml"), "--no-cache"], cwd=root, env=env,
                          capture_output=True, text=True)


def _copy_of_the_kit(folder: Path) -> Path:
    for package in ("flappy", "autograder", "benchmarks"):
        shutil.copytree(ROOT / package, folder / package, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", folder)
    return folder


def test_the_kit_keeps_its_layers():
    done = lint_imports(ROOT)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "0 broken" in done.stdout


def test_an_import_of_the_grader_from_the_student_library_breaks_the_contract(tmp_path):
    kit = _copy_of_the_kit(tmp_path)
    plots = kit / "flappy" / "plots.py"
    plots.write_text(plots.read_text() + "\nfrom autograder.thresholds import FM_HARD_MIN_MEAN  # planted\n")
    done = lint_imports(kit)
    assert done.returncode == 1, done.stdout[-3000:]
    assert "the student library imports nothing of the instructor's kit or of nbgrader BROKEN" in done.stdout
    assert "flappy.plots -> autograder.thresholds" in done.stdout


def test_an_import_against_the_data_flow_breaks_the_layers(tmp_path):
    kit = _copy_of_the_kit(tmp_path)
    env = kit / "flappy" / "env.py"
    env.write_text(env.read_text() + "\nfrom flappy.training import train  # planted\n")
    done = lint_imports(kit)
    assert done.returncode == 1, done.stdout[-3000:]
    assert "inside flappy, data flows one way BROKEN" in done.stdout
