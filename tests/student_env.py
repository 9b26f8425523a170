"""The student bundle installed in a fresh virtual environment, as a student installs it: built once a test run.

Installing the bundle takes minutes (pip downloads or unpacks torch, JupyterLab and nbgrader),
so the tests that need a student's environment share one: the first test to ask builds the
bundle, unzips it and installs its ``requirements.txt`` into ``<bundle>/.venv``, under a file
lock that every pytest-xdist worker of the run sees; the others wait for it and reuse it.
Each test works in a folder of its own (a copy of the notebooks, its own home and cache), so
what one test writes there is never what another reads.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

from filelock import FileLock

from autograder.course import student_bundle
from autograder.course.paths import ASSIGNMENT

READY = "installed.json"  # written last: the environment is complete
FAILED = "install-failed.txt"  # written when the install failed, so a second worker does not try again


@dataclass(frozen=True)
class StudentEnvironment:
    wheel: Path  # the flappy wheel the bundle holds
    archive: Path  # the zip students download
    home: Path  # the unzipped bundle, its .venv inside
    seconds: float  # how long building and installing took (0 for a test that found it done)

    @property
    def python(self) -> Path:
        return self.home / ".venv" / "bin" / "python"

    @property
    def bin(self) -> Path:
        return self.home / ".venv" / "bin"

    def notebooks(self, into: Path) -> Path:
        """A copy of the bundle's notebook folder under ``into``, for one test to work in; its path."""
        target = into / ASSIGNMENT
        shutil.copytree(self.home / ASSIGNMENT, target)
        return target


def student_shell(tmp_path: Path) -> dict[str, str]:
    """The variables of a student's shell: nothing of the kit, a home and a demonstration cache under ``tmp_path``.

    No PYTHONPATH and no working folder inside the kit. The machine's own package sources (a
    wheel folder, a mirror) are kept where it names them: torch's CPU build comes from PyTorch's
    index or from there.
    """
    return {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path / "home"), "MPLBACKEND": "Agg",
            "FLAPPY_CACHE_DIR": str(tmp_path / "cache"), "OMP_NUM_THREADS": "1",
            "PIP_DISABLE_PIP_VERSION_CHECK": "1",
            # Where PyTorch's index cannot be reached (as in CI), one try per package, not five.
            "PIP_RETRIES": os.environ.get("PIP_RETRIES", "0"),
            **{name: os.environ[name] for name in ("PIP_FIND_LINKS", "PIP_INDEX_URL", "PIP_EXTRA_INDEX_URL",
                                                   "PIP_CERT") if name in os.environ}}


def student_environment(folder: Path) -> StudentEnvironment:
    """The bundle built and installed under ``folder`` (shared by the run's workers), building it if none is there.

    Raises ``AssertionError`` with pip's output when the install fails (and every later
    caller of the run gets the same error without a second install).
    """
    import time

    folder.mkdir(parents=True, exist_ok=True)
    with FileLock(str(folder / "student-env.lock")):
        if (folder / FAILED).exists():
            raise AssertionError((folder / FAILED).read_text())
        ready = folder / READY
        if ready.exists():
            found = json.loads(ready.read_text())
            return StudentEnvironment(Path(found["wheel"]), Path(found["archive"]), Path(found["home"]), 0.0)
        start = time.monotonic()
        wheel, archive = student_bundle.build(folder / "dist")
        with zipfile.ZipFile(archive) as zf:
            zf.extractall(folder)
        home = folder / student_bundle.BUNDLE_NAME
        env = student_shell(folder / "install")
        base_python = getattr(sys, "_base_executable", sys.executable)
        subprocess.run([base_python, "-m", "venv", ".venv"], cwd=home, env=env, check=True)
        # --no-compile: half of pip's time here is writing bytecode for every module of every package (all
        # of torch's); the tests import a few of them, whose bytecode Python writes on first import. What is
        # installed is the same (make bench-bundle times the students' own command).
        done = subprocess.run([str(home / ".venv" / "bin" / "python"), "-m", "pip", "install", "-q", "--no-compile",
                               "-r", "requirements.txt"], cwd=home, env=env, capture_output=True, text=True)
        if done.returncode != 0:
            message = "installing the bundle failed:\n" + done.stdout[-2000:] + done.stderr[-3000:]
            (folder / FAILED).write_text(message)
            raise AssertionError(message)
        seconds = time.monotonic() - start
        ready.write_text(json.dumps({"wheel": str(wheel), "archive": str(archive), "home": str(home),
                                     "seconds": round(seconds)}))
        return StudentEnvironment(wheel, archive, home, seconds)


