"""nbgrader's Execute preprocessor, made to outlive a kernel that dies.

Stock nbgrader gives up on the whole submission when a cell kills its kernel
(``os._exit``, ``exit()``, a segfault, running out of memory): nothing of it is
graded. The hidden checks of this course read the notebook file in processes of
their own, not the kernel's variables, so after a death the kernel can simply be
restarted and the remaining cells run; every task is then graded on what the
student wrote. The dead cell gets an error output that says what happened, and the
log gets a warning, which ``autograder.classroom`` lists as needing attention.
"""

from __future__ import annotations

from nbclient.exceptions import DeadKernelError
from nbclient.util import run_sync
from nbformat import NotebookNode
from nbgrader.preprocessors import Execute

KERNEL_DIED = ("the kernel died while running this cell (os._exit, exit(), a crash or too much memory); "
               "it was restarted without this cell's effects, and the remaining cells were run")


class RestartingExecute(Execute):
    """``Execute`` that restarts a dead kernel and carries on with the next cell."""

    def preprocess_cell(self, cell, resources, index):
        try:
            return super().preprocess_cell(cell, resources, index)
        except DeadKernelError:
            self.log.warning("Kernel died in cell %d of %s; restarting the kernel and going on", index,
                             (resources or {}).get("unique_key", "the notebook"))
            cell.outputs.append(NotebookNode(output_type="error", ename="DeadKernelError", evalue=KERNEL_DIED,
                                             traceback=[f"DeadKernelError: {KERNEL_DIED}"]))
            run_sync(self.km.restart_kernel)(now=True)
            run_sync(self.kc.wait_for_ready)(timeout=self.startup_timeout)
            return cell, self.resources
