"""nbgrader's Execute preprocessor, made to outlive a kernel that dies or sticks, and to skip the studies.

Stock nbgrader gives up on the whole submission when a cell kills its kernel
(``os._exit``, ``exit()``, a segfault, running out of memory), or runs past the cell
timeout and does not stop within seconds of the interrupt (a cell that catches
``KeyboardInterrupt``, or a grading machine so busy that the interrupt arrives late):
nothing of it is graded. The hidden checks of this course read the notebook file in
processes of their own, not the kernel's variables, so the kernel can simply be
restarted and the remaining cells run; every task is then graded on what the student
wrote. The cell gets an error output that says what happened, and the log gets a
warning, which ``autograder.classroom`` lists as needing attention.

The kernel's run under autograde grades nothing (the points come from the hidden
checks, :mod:`autograder.nbgrader_points`): it makes the feedback. Its longest part
is the studies at the end of each notebook (more demonstrations, other experts,
other step counts), close to half the kernel's time, which feed no graded or
checked cell. ``RestartingExecute.not_rerun`` names them; they are not run again,
and the feedback shows the outputs they had in the notebook as handed in, under a
line that says so (which is also what the student saw when writing the answers
that a TA grades by hand). An instructor who wants them re-run sets it to ``{}`` in
``nbgrader_config.py``.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbclient.exceptions import CellTimeoutError, DeadKernelError
from nbclient.util import run_sync
from nbformat import NotebookNode
from nbgrader.coursedir import CourseDirectory
from nbgrader.preprocessors import Execute
from traitlets import Dict, Int, List, Unicode

KERNEL_DIED = ("the kernel died while running this cell (os._exit, exit(), a crash or too much memory); "
               "it was restarted without this cell's effects, and the remaining cells were run")

KERNEL_STUCK = ("this cell ran past the per-cell time limit of {timeout} s and did not stop when interrupted; "
                "the kernel was restarted without this cell's effects, and the remaining cells were run")

NOT_RERUN = ("[not run again by the grader: this study grades nothing. Below are its outputs in the notebook "
             "as you handed it in.]\n")
NOT_RERUN_NO_OUTPUTS = ("[not run again by the grader: this study grades nothing, and it had no outputs in the "
                        "notebook as you handed it in.]\n")
OUTPUTS_TOO_LARGE = "[its outputs as handed in were larger than {limit} MB and are left out]\n"

# The studies of each notebook, by the nbgrader ids of their cells (the notebook's last cells: no
# cell run after them reads what they define; tests/test_autograder.py holds them to that).
STUDIES = {
    "p1_behaviour_cloning": ["code-17b", "code-17c"],
    "p2_flow_matching": ["code-15", "code-15b", "code-17", "code-17b"],
}


class RestartingExecute(Execute):
    """``Execute`` that restarts a dead kernel and carries on, and leaves the studies as handed in."""

    not_rerun = Dict(value_trait=List(Unicode()), default_value=STUDIES,
                     help="notebook name -> ids of ungraded, locked cells not run again under autograde").tag(config=True)
    handed_in_output_mb = Int(8, help="largest outputs of one such cell kept from the hand-in").tag(config=True)

    def preprocess(self, nb, resources=None, km=None):
        self._handed_in = self._handed_in_outputs(resources or {})
        return super().preprocess(nb, resources, km)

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
        course = CourseDirectory(config=self.config)
        path = Path(course.format_path(course.submitted_directory, info["student"], info["assignment"]))
        try:
            handed_in = nbformat.read(str(path / f"{info['notebook']}.ipynb"), as_version=4)
        except Exception as error:  # not there or not readable: the cells keep the note alone
            self.log.info("No outputs as handed in for the studies of %s: %s", info.get("notebook"), error)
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
        if len(nbformat.writes(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(outputs=kept)]))) > \
                self.handed_in_output_mb * 2**20:
            return note + [NotebookNode(output_type="stream", name="stdout",
                                        text=OUTPUTS_TOO_LARGE.format(limit=self.handed_in_output_mb))]
        for output in kept:
            if output.get("output_type") == "execute_result":
                output["execution_count"] = None
        return note + kept
