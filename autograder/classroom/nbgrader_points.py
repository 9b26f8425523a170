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
  At a student's first notebook it also starts the checks of the student's later
  notebooks, from the files handed in: Problem 2's training then runs while the kernel
  still works through Problem 1. Those checks depend on nothing but the notebook's
  answer cells (:func:`flappy.notebook_loader.answer_cells`);
  when nbgrader reaches that notebook, its early checks are kept if the answer cells
  nbgrader prepared are the same, and started again on nbgrader's copy if not.
  Before any of this, the demonstrations the notebooks collect are put into the
  grader's cache (once per machine), which the sandboxed kernel reads.
* :class:`ScoreFromHiddenChecks` runs after the execution: it waits for the checks and
  replaces the outputs of every autograded cell with their result, the messages and
  the points, whatever the kernel did to that cell. ``SaveAutoGrades`` then reads the
  points from there. It also records what the grade was made with (the hand-in's
  SHA-256, the kit's commit, the sandbox, the seeds: :mod:`autograder.grading.provenance`) in
  the notebook's ``metadata.autograder.provenance``.

Both are set in ``nbgrader_config.py``; a graded cell's own ``check(...)`` call does
nothing under ``nbgrader autograde``.
"""

from __future__ import annotations

import atexit
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import nbformat
from nbconvert.preprocessors import Preprocessor
from nbformat import NotebookNode
from nbgrader.coursedir import CourseDirectory
from traitlets import Bool

from autograder.grading import provenance
from autograder.grading.kernel_sandbox import note_if_unsandboxed
from autograder.classroom.nbgrader_execute import kernel_rerun
from autograder.grading.repair import release_notebook, repair
from autograder.grading.wire import GradingReport, ReportMissing
from autograder.course.paths import tool_env
from autograder.course.tasks import TASKS, tasks_of
from flappy.demos import cache_path, prepare_demos
from flappy.notebook_loader import answer_cells

# The backstop of one notebook's hidden checks, past the sum of its tasks' own: the grader's start and report.
CHECKS_MARGIN_SECONDS = 120

_KEY = "autograder_hidden_checks"


def _grade_id(cell) -> str | None:
    meta = cell.get("metadata", {}).get("nbgrader", {})
    return meta.get("grade_id") if meta.get("grade") and cell.get("cell_type") == "code" else None


# Checks started early for a later notebook of the student being graded: (student, notebook) -> started.
_EARLY: dict[tuple[str, str], dict] = {}


def _start(nb, name: str) -> dict:
    """Start ``python -m autograder`` on a private, read-only copy of ``nb`` (its file name: ``name``).

    The checks run at the kernel's CPU priority, early or not. Their limits are CPU time
    (:mod:`autograder.course.tasks`), so sharing the cores with a kernel slows them and costs no
    points; the wall-clock backstops leave room for that.
    """
    folder = Path(tempfile.mkdtemp(prefix="hidden-checks-"))
    copy = folder / name
    nbformat.write(nb, str(copy))
    copy.chmod(0o444)
    # Files, not pipes: checks started early may run long before anyone reads what they print.
    # They die with this nbgrader process (killed, say, with its Dask worker), not run on unread.
    guard = ["setpriv", "--pdeathsig", "KILL", "--"] if shutil.which("setpriv") else []
    with open(folder / "out.txt", "w") as out, open(folder / "err.txt", "w") as err:
        process = subprocess.Popen(
            [*guard, sys.executable, "-m", "autograder", str(copy), "--json"], cwd=folder, env=tool_env(),
            stdout=out, stderr=err, stdin=subprocess.DEVNULL)
    return {"process": process, "folder": str(folder), "notebook": str(copy), "answers": answer_cells(nb)}


def _discard(started: dict) -> None:
    started["process"].kill()
    started["process"].wait()
    shutil.rmtree(started["folder"], ignore_errors=True)


@atexit.register
def _discard_early_checks() -> None:
    """Checks started for a notebook that nbgrader then never reached (it stopped, or was told to skip it)."""
    while _EARLY:
        _discard(_EARLY.popitem()[1])


def _graded_notebooks_after(name: str) -> list[str]:
    """The graded notebooks that nbgrader reaches after ``name`` (it goes through a submission's files sorted)."""
    return sorted(notebook for notebook in {task.notebook for task in TASKS.values()} if notebook > name)


def _demos_the_kernel_reads(rerun: str) -> tuple:
    """The demonstration sets a kernel that runs ``rerun`` collects: none without a kernel."""
    if rerun == "none":
        return ()
    from flappy.recipes import BEFORE_THE_STUDIES_DEMOS, LESSON_DEMOS  # imports torch: only for a kernel's run

    return BEFORE_THE_STUDIES_DEMOS if rerun == "all_but_studies" else LESSON_DEMOS


class StartHiddenChecks(Preprocessor):
    """Start the hidden checks on a private copy of the notebook as handed in (and, early, of the others)."""

    enabled = Bool(True).tag(config=True)  # nbconvert skips a preprocessor that is not enabled

    def preprocess(self, nb, resources):
        name = f"{resources['nbgrader']['notebook']}.ipynb"
        if not tasks_of(name):
            return nb, resources
        student = resources["nbgrader"]["student"]
        for key in [key for key in _EARLY if key[0] != student]:
            _discard(_EARLY.pop(key))
        try:
            # Only a kernel reads them, and only one that runs the studies reads them all; without a kernel
            # the checks collect (and cache) the few they use.
            rerun = kernel_rerun(self.config)
            needed = _demos_the_kernel_reads(rerun)
            if not all(cache_path(*spec).exists() for spec in needed):
                self.log.info("Collecting the notebooks' demonstrations into the grader's cache (once per machine)")
            prepare_demos(needed, progress=False)
        except OSError as error:  # the kernel then collects what it needs itself: slower, not wrong
            self.log.warning("Could not put the notebooks' demonstrations in the grader's cache: %s", error)
        early = _EARLY.pop((student, name), None)
        if early is not None and early["answers"] != answer_cells(nb):
            self.log.info("Answer cells of %s differ from the file handed in; starting its checks again", name)
            _discard(early)
            early = None
        resources[_KEY] = early or _start(nb, name)
        self._start_the_others_early(student, resources["nbgrader"]["assignment"], name)
        return nb, resources

    def _start_the_others_early(self, student: str, assignment: str, name: str) -> None:
        """Start the checks of the student's graded notebooks after this one, from the files handed in."""
        course = CourseDirectory(config=self.config)
        handed_in = Path(course.format_path(course.submitted_directory, student, assignment))
        for other in _graded_notebooks_after(name):
            if (student, other) in _EARLY or not (handed_in / other).is_file():
                continue
            try:  # repaired as nbgrader's first step will repair it (autograder.classroom.nbgrader_repair)
                nb = repair(nbformat.read(str(handed_in / other), as_version=4), release_notebook(other)).notebook
            except Exception as error:  # nbgrader reports an unreadable notebook when it gets there
                self.log.info("Not starting the checks of %s early: %s", other, error)
                continue
            _EARLY[(student, other)] = _start(nb, other)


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
        if "nbgrader" in resources:  # a preprocessor run outside nbgrader's autograde has no hand-in to name
            nb.metadata.setdefault(provenance.KEY, {})["provenance"] = provenance.record(self._handed_in(resources))
        return nb, resources

    def _handed_in(self, resources) -> Path:
        """The submitted file nbgrader graded (the one the LMS's download put there, byte for byte)."""
        info = resources["nbgrader"]
        course = CourseDirectory(config=self.config)
        folder = course.format_path(course.submitted_directory, info["student"], info["assignment"])
        return Path(folder) / f"{info['notebook']}.ipynb"

    def _results(self, started) -> tuple[dict, str | None]:
        process = started["process"]
        limit = sum(task.harness_seconds for task in TASKS.values()) + CHECKS_MARGIN_SECONDS  # each task has its own
        try:
            process.wait(timeout=limit)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
            self.log.error("The hidden checks did not finish within %d s", limit)
            return {}, f"the grader's checks did not finish within {limit} s"
        folder = Path(started["folder"])
        out = (folder / "out.txt").read_text(errors="replace")
        err = (folder / "err.txt").read_text(errors="replace")
        try:
            tasks = GradingReport.from_output(out).notebooks[started["notebook"]].tasks
        except (ReportMissing, KeyError):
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
    outputs = [NotebookNode(output_type="stream", name="stdout", text=text)]
    if task.flights:  # the grader's figure of the episodes, drawn here from what its checks measured
        outputs.append(_figure_output((result or {}).get("figures") or [], lines[0][2:]))
    return outputs + [NotebookNode(output_type="execute_result", execution_count=None, metadata={},
                                   data={"text/plain": repr(points)})]


def _figure_output(figures: list, why: str) -> NotebookNode:
    from autograder.grading.measurements import figure_base64

    return NotebookNode(output_type="display_data", metadata={},
                        data={"image/png": figure_base64(figures, why),
                              "text/plain": "<the grader's figure of the episodes>"})
