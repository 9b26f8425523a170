"""nbgrader's Execute preprocessor, made to outlive a kernel that dies or sticks, and to run only what the course asks.

Under autograde the kernel's run grades nothing: the points come from the hidden
checks, which read the notebook file in processes of their own
(:mod:`autograder.classroom.nbgrader_points`). The kernel's run only makes the feedback, and
``RestartingExecute.rerun`` (set in ``nbgrader_config.py``) says how much of it the
course pays for:

* ``"none"`` (the course's default, in ``nbgrader_config.py``): no kernel starts. The feedback is the notebook as
  handed in, with its outputs; every autograded cell shows the grader's points and
  messages instead (the end-to-end tasks' messages say what the grader measured
  with the student's code), and a first cell says that every other output is the
  student's own run.
* ``"all_but_studies"`` (the default of the class alone): the kernel runs every cell but the studies at the end of each
  notebook (``STUDIES``: more demonstrations, other experts, other step counts), close
  to half its time; those show the outputs they had as handed in, under a line saying so.
* ``"all"``: the kernel runs every cell again.

When it runs, stock nbgrader gives up on the whole submission when a cell kills its
kernel (``os._exit``, ``exit()``, a segfault, running out of memory), or runs past the
cell timeout and does not stop within seconds of the interrupt. Here the kernel is
restarted and the remaining cells run; the cell gets an error output that says what
happened, and the log gets a warning, which ``autograder.classroom.class_round`` lists as needing
attention.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbclient.exceptions import CellTimeoutError, DeadKernelError
from nbclient.util import run_sync
from nbformat import NotebookNode
from nbgrader.coursedir import CourseDirectory
from nbgrader.preprocessors import Execute
from traitlets import Dict, Enum, Int, List, Unicode

KERNEL_DIED = ("the kernel died while running this cell (os._exit, exit(), a crash or too much memory); "
               "it was restarted without this cell's effects, and the remaining cells were run")

KERNEL_STUCK = ("this cell ran past the per-cell time limit of {timeout} s and did not stop when interrupted; "
                "the kernel was restarted without this cell's effects, and the remaining cells were run")

NOT_RERUN = ("[not run again by the grader: this study grades nothing. Below are its outputs in the notebook "
             "as you handed it in.]\n")
NOT_RERUN_NO_OUTPUTS = ("[not run again by the grader: this study grades nothing, and it had no outputs in the "
                        "notebook as you handed it in.]\n")
OUTPUTS_TOO_LARGE = "[its outputs as handed in were larger than {limit} MB and are left out]\n"

RERUN_SETTINGS = ("none", "all_but_studies", "all")
NOT_RERUN_NOTEBOOK = (
    "**About this feedback.** The grader did not run this notebook again. Each graded cell (\"Graded: N points\") "
    "shows the points and messages of the grader's own checks, run on the code you handed in; every other output "
    "below is from your own run, as you handed it in.")
NOTE_MARK = "autograder_note"  # metadata key of that first cell

# The studies of each notebook, by the nbgrader ids of their cells (the notebook's last cells: no
# cell run after them reads what they define; tests/test_autograder.py holds them to that).
STUDIES = {
    "p1_behaviour_cloning": ["code-17b", "code-17c"],
    "p2_flow_matching": ["code-15", "code-15b", "code-17", "code-17b"],
    "p3_dagger": ["code-09", "code-tilt-3", "code-tilt-4", "code-10"],
}


def kernel_rerun(config) -> str:
    """The ``RestartingExecute.rerun`` setting in an nbgrader ``config`` (its default where unset)."""
    return config.RestartingExecute.get("rerun", RestartingExecute.rerun.default_value)


class RestartingExecute(Execute):
    """``Execute`` that runs what ``rerun`` asks, restarts a dead kernel and carries on."""

    rerun = Enum(RERUN_SETTINGS, default_value="all_but_studies",
                 help="what the kernel runs again under autograde: none (no kernel: the outputs as handed in), "
                      "all_but_studies (the studies keep their outputs as handed in), all").tag(config=True)
    not_rerun = Dict(value_trait=List(Unicode()), default_value=STUDIES,
                     help="notebook name -> ids of ungraded, locked cells not run again under autograde").tag(config=True)
    handed_in_output_mb = Int(8, help="largest outputs of one such cell kept from the hand-in").tag(config=True)

    def preprocess(self, nb, resources=None, km=None):
        if self.rerun == "none":
            return self._as_handed_in(nb, resources or {}), resources
        self._handed_in = self._handed_in_outputs(resources or {}) if self.rerun == "all_but_studies" else {}
        return super().preprocess(nb, resources, km)

    def _as_handed_in(self, nb, resources: dict):
        """``nb`` (outputs cleared by nbgrader) with every code cell's outputs as handed in, under a first note.

        A cell takes the outputs of the handed-in cell with its id and its source, else of the next
        unused one with its source: a cell nbgrader restored or rewrote from the source had no run.
        """
        def text(cell) -> str:
            return "".join(cell.source) if isinstance(cell.source, list) else cell.source

        handed_in = self._read_handed_in(resources)
        by_id, by_source = {}, {}
        for cell in handed_in.cells if handed_in is not None else []:
            if cell.get("cell_type") == "code":
                by_id.setdefault(cell.get("id"), cell)
                by_source.setdefault(text(cell), []).append(cell)
        used = set()
        for cell in nb.cells:
            if cell.get("cell_type") != "code":
                continue
            match = by_id.get(cell.get("id"))
            if match is None or text(match) != text(cell) or id(match) in used:
                match = next((c for c in by_source.get(text(cell), []) if id(c) not in used), None)
            if match is None:
                continue
            used.add(id(match))
            cell.outputs = self._limited([o for o in match.get("outputs", []) if o.get("output_type") in
                                          ("stream", "display_data", "execute_result", "error")])
            cell.execution_count = match.get("execution_count")
        nb.cells.insert(0, nbformat.v4.new_markdown_cell(NOT_RERUN_NOTEBOOK, metadata={NOTE_MARK: "not_rerun"}))
        return nb

    def _limited(self, outputs: list) -> list:
        size = len(nbformat.writes(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(outputs=outputs)])))
        if size > self.handed_in_output_mb * 2**20:
            return [NotebookNode(output_type="stream", name="stdout",
                                 text=OUTPUTS_TOO_LARGE.format(limit=self.handed_in_output_mb))]
        return outputs

    def _read_handed_in(self, resources: dict):
        """The notebook as handed in (the submitted file), or None where it cannot be read."""
        info = resources.get("nbgrader", {})
        course = CourseDirectory(config=self.config)
        path = Path(course.format_path(course.submitted_directory, info.get("student", ""),
                                       info.get("assignment", ""))) / f"{info.get('notebook')}.ipynb"
        try:
            return nbformat.read(str(path), as_version=4)
        except Exception as error:  # not there or not readable: the feedback keeps the grader's cells alone
            self.log.info("No outputs as handed in for %s: %s", info.get("notebook"), error)
            return None

    def preprocess_cell(self, cell, resources, index):
        if self._is_not_rerun(cell):
            cell.outputs = self._kept_outputs(cell.metadata["nbgrader"]["grade_id"])
            cell.execution_count = None
            return cell, self.resources
        try:
            return super().preprocess_cell(cell, resources, index)
        except DeadKernelError:
            self.log.warning("Kernel died in cell %d of %s; restarting the kernel and going on", index,
                             (resources or {}).get("unique_key", "the notebook"))
            return self._restarted(cell, "DeadKernelError", KERNEL_DIED)
        except CellTimeoutError:
            # The interrupt did not end the cell in time (nbclient then gives up on the whole notebook):
            # a cell that ignores KeyboardInterrupt, or a machine too busy to deliver it within
            # iopub_timeout. Under autograde the kernel's run grades nothing, so it must not cost the
            # submission its grade: a fresh kernel runs the remaining cells.
            self.log.warning("Kernel stuck past the %s s timeout in cell %d of %s; restarting the kernel and "
                             "going on", self.timeout, index, (resources or {}).get("unique_key", "the notebook"))
            return self._restarted(cell, "CellTimeoutError", KERNEL_STUCK.format(timeout=self.timeout))

    def _restarted(self, cell, ename: str, evalue: str):
        """``cell`` with an error output saying what happened, after a restart of the kernel."""
        cell.outputs.append(NotebookNode(output_type="error", ename=ename, evalue=evalue,
                                         traceback=[f"{ename}: {evalue}"]))
        run_sync(self.km.restart_kernel)(now=True)
        run_sync(self.kc.wait_for_ready)(timeout=self.startup_timeout)
        return cell, self.resources

    def _is_not_rerun(self, cell) -> bool:
        meta = cell.get("metadata", {}).get("nbgrader", {})
        return (cell.get("cell_type") == "code" and meta.get("locked") and not meta.get("grade")
                and not meta.get("solution") and meta.get("grade_id") in self._handed_in)

    def _handed_in_outputs(self, resources: dict) -> dict:
        """``grade_id -> outputs`` of this notebook's ``not_rerun`` cells in the file as handed in."""
        info = resources.get("nbgrader", {})
        ids = self.not_rerun.get(info.get("notebook"), [])
        if not ids:
            return {}
        outputs = {grade_id: [] for grade_id in ids}
        handed_in = self._read_handed_in(resources)
        if handed_in is None:  # the cells keep the note alone
            return outputs
        for cell in handed_in.cells:
            grade_id = cell.get("metadata", {}).get("nbgrader", {}).get("grade_id")
            if grade_id in outputs and cell.get("cell_type") == "code":
                outputs[grade_id] = [output for output in cell.get("outputs", [])
                                     if output.get("output_type") in ("stream", "display_data", "execute_result",
                                                                      "error")]
        return outputs

    def _kept_outputs(self, grade_id: str) -> list:
        kept = self._handed_in[grade_id]
        if not kept:
            return [NotebookNode(output_type="stream", name="stdout", text=NOT_RERUN_NO_OUTPUTS)]
        note = [NotebookNode(output_type="stream", name="stdout", text=NOT_RERUN)]
        kept = self._limited(kept)
        for output in kept:
            if output.get("output_type") == "execute_result":
                output["execution_count"] = None
        return note + kept
