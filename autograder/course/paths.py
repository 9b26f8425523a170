"""Where the instructor's kit keeps the course: its folders, the assignment, and the subprocess environment.

These are instructor-side facts and live here once; the student library (``flappy``)
knows none of them. The notebooks' file names are the one fact both sides share, and
they come from :mod:`flappy.homework`.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from flappy.homework import NOTEBOOKS, P1_NOTEBOOK, P2_NOTEBOOK, P3_NOTEBOOK

__all__ = ["ASSIGNMENT", "NOTEBOOKS", "P1_NOTEBOOK", "P2_NOTEBOOK", "P3_NOTEBOOK", "RELEASE_DIR", "ROOT", "SOLUTIONS_DIR",
           "SOURCE_DIR", "source_notebook", "tool_env"]

ROOT = Path(__file__).resolve().parents[2]
ASSIGNMENT = "hw1"
SOURCE_DIR = ROOT / "source" / ASSIGNMENT  # instructor notebooks: the reference solutions and hidden-test markers
RELEASE_DIR = ROOT / "release" / ASSIGNMENT  # what nbgrader generates from them for students
SOLUTIONS_DIR = ROOT / "solutions" / ASSIGNMENT  # the executed answer key


def source_notebook(name: str) -> Path:
    """Path of an instructor notebook in ``source/hw1``, the home of the reference blanks."""
    if name not in NOTEBOOKS:
        raise ValueError(f"{name!r} is not a notebook of {ASSIGNMENT}: expected one of {', '.join(NOTEBOOKS)}")
    return SOURCE_DIR / name


# Torch looks through every installed package's entry points for device back-ends at each import: a
# quarter of its import time (0.5 s of about 2 s), in every kernel, grader and worker process. The kit
# runs on the CPU and ships no such back-end.
TORCH_QUICK_IMPORT = {"TORCH_DEVICE_BACKEND_AUTOLOAD": "0"}


def tool_env(**extra: str) -> dict:
    """Environment for the kit's subprocesses (nbgrader, kernels, grader processes).

    The running interpreter's bin folder goes first on PATH, because nbgrader creates
    its gradebook through ``alembic`` found there; the kit's root goes on PYTHONPATH, so
    a kernel started in a course folder imports ``autograder`` (``flappy`` is installed).
    """
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("MPLBACKEND", "Agg")
    for name, value in TORCH_QUICK_IMPORT.items():
        env.setdefault(name, value)
    env.update(extra)
    return env
