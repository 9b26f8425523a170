"""The layering contracts of pyproject.toml (import-linter) hold, and they catch a planted import."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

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


PLANTED = {
    "the grader from the student library": (
        "plots.py", "from autograder.course.thresholds import FM_HARD_MIN_MEAN",
        ("the student library imports nothing of the instructor's kit or of nbgrader BROKEN",
         "flappy.plots -> autograder.course.thresholds")),
    "training from the environment, against the data flow": (
        "env.py", "from flappy.training import train", ("inside flappy, data flows one way BROKEN",)),
}


@pytest.mark.parametrize("planted", sorted(PLANTED))
def test_a_planted_import_breaks_its_contract(planted, tmp_path):
    module, line, broken = PLANTED[planted]
    kit = _copy_of_the_kit(tmp_path)
    path = kit / "flappy" / module
    path.write_text(path.read_text() + f"\n{line}  # planted\n")
    done = lint_imports(kit)
    assert done.returncode == 1, done.stdout[-3000:]
    for text in broken:
        assert text in done.stdout, done.stdout[-3000:]
