"""Points from the grader, never from the kernel: two preprocessors around nbgrader's execution.

nbgrader scores an autograded cell by what the kernel left in its outputs: an error
is 0, a number is partial credit, anything else is full marks. A kernel runs the
student's code, and that code can blank the cells after it (an input transformer),
rewrite them, hide their errors or die before them. So here the kernel's run only
makes the outputs a student reads, and the points come from the hidden checks:

* :class:`StartHiddenChecks` runs first, on the notebook as it was handed in (after
  nbgrader restored the test cells, before the kernel starts). It writes that copy to
  a folder of its own and starts ``python -m autograder`` on it in the background, so
  the checks (the grader's own training among them) run while the kernel runs the
  notebook, and their time never counts against the kernel's cell timeout.
* :class:`ScoreFromHiddenChecks` runs after the execution: it waits for the checks and
  replaces the outputs of every autograded cell with their result, the messages and
  the points, whatever the kernel did to that cell. ``SaveAutoGrades`` then reads the
  points from there.

Both are set in ``nbgrader_config.py``; a graded cell's own ``check(...)`` call does
nothing under ``nbgrader autograde``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import nbformat
from nbconvert.preprocessors import Preprocessor
from nbformat import NotebookNode
from traitlets import Bool

from autograder.kernel_sandbox import note_if_unsandboxed
from autograder.repo import tool_env
from autograder.tasks import TASKS, tasks_of

_KEY = "autograder_hidden_checks"


def _grade_id(cell) -> str | None:
    meta = cell.get("metadata", {}).get("nbgrader", {})
    return meta.get("grade_id") if meta.get("grade") and cell.get("cell_type") == "code" else None


class StartHiddenChecks(Preprocessor):
    """Start the hidden checks on a private copy of the notebook as handed in."""

    enabled = Bool(True).tag(config=True)  # nbconvert skips a preprocessor that is not enabled

    def preprocess(self, nb, resources):
        name = f"{resources['nbgrader']['notebook']}.ipynb"
        if not tasks_of(name):
            return nb, resources
        folder = Path(tempfile.mkdtemp(prefix="hidden-checks-"))
        copy = folder / name
        nbformat.write(nb, str(copy))
        copy.chmod(0o444)
        process = subprocess.Popen(
            [sys.executable, "-m", "autograder", str(copy), "--json"], cwd=folder, env=tool_env(),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True)
        resources[_KEY] = {"process": process, "folder": str(folder), "notebook": str(copy)}
        return nb, resources


class ScoreFromHiddenChecks(Preprocessor):
    """Wait for the hidden checks and write their messages and points into the autograded cells."""

    enabled = Bool(True).tag(config=True)

    def preprocess(self, nb, resources):
        started = resources.pop(_KEY, None)
        if started is None:
            return nb, resources
        try:
            results, problem = self._results(started)
        finally:
            shutil.rmtree(started["folder"], ignore_errors=True)
        for cell in nb.cells:
            grade_id = _grade_id(cell)
            if grade_id in TASKS:
                cell.outputs = note_if_unsandboxed(_outputs(grade_id, results.get(grade_id), problem))
        return nb, resources

    def _results(self, started) -> tuple[dict, str | None]:
        process = started["process"]
        limit = sum(task.timeout for task in TASKS.values()) + 120
        try:
            out, err = process.communicate(timeout=limit)
        except subprocess.TimeoutExpired:
            process.kill()
            process.communicate()
            self.log.error("The hidden checks did not finish within %d s", limit)
            return {}, f"the grader's checks did not finish within {limit} s"
        try:
            report = json.loads(out.strip().splitlines()[-1])
            tasks = report["notebooks"][started["notebook"]]["tasks"]
        except (IndexError, KeyError, ValueError):
            self.log.error("The hidden checks gave no report (exit %s): %s", process.returncode, err[-2000:])
            return {}, "the grader could not run its checks on this notebook"
        return tasks, None


def _outputs(grade_id: str, result: dict | None, problem: str | None) -> list:
    """A graded cell's outputs: what was lost and why, then the points as the cell's value (partial credit)."""
    task = TASKS[grade_id]
    if result is None:
        lines = [f"- {problem or 'this task was not graded'}", f"{grade_id}: 0 / {task.points:g} points"]
        points = 0.0
    else:
        points = float(result["points"])
        lines = [f"- {message}" for message in result["messages"]]
        lines.append(f"{grade_id}: {points:g} / {task.points:g} points")
    text = "\n".join(lines) + "\n"
    return [NotebookNode(output_type="stream", name="stdout", text=text),
            NotebookNode(output_type="execute_result", execution_count=None, metadata={},
                         data={"text/plain": repr(points)})]
