"""nbgrader configuration: the repository root is the course root.

Run nbgrader from this folder (nbgrader reads the config of the working directory):

    nbgrader generate_assignment hw1 --force
    nbgrader autograde hw1
"""

import os
import sys

c = get_config()  # noqa: F821 (provided by nbgrader)

ROOT = os.path.dirname(os.path.abspath(__file__))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

c.CourseDirectory.root = ROOT
c.CourseDirectory.course_id = "flow-matching-from-zero"
c.CourseDirectory.source_directory = "source"
c.CourseDirectory.release_directory = "release"
c.CourseDirectory.submitted_directory = "submitted"
c.CourseDirectory.autograded_directory = "autograded"
c.CourseDirectory.feedback_directory = "feedback"
c.CourseDirectory.db_url = "sqlite:///" + os.path.join(ROOT, "gradebook.db")
c.CourseDirectory.ignore = [".ipynb_checkpoints", "*.pyc", "__pycache__", "results", "*.npz"]

c.ClearSolutions.code_stub = {"python": "# YOUR CODE HERE\nraise NotImplementedError()"}
# Validate lists only the graded cells that fail, and a written answer fails until it is written: without
# a word here, a student whose code all passes sees only this cell listed and nothing about the code.
# Short lines: Validate shows the cell as it is, and cuts (or scrolls) a long one.
c.ClearSolutions.text_stub = ("YOUR ANSWER HERE\n\n"
                              "(Write your answer in place of this text. Until you do, Validate lists this\n"
                              "cell; a code task that Validate does not list has passed its public checks.)")
c.ClearSolutions.enforce_metadata = True

# Training cells take one to four minutes on a laptop CPU, more on a busy grading machine; nbgrader's
# default of 30 s would stop them. Under autograde the limit is a backstop that grades nothing: a cell
# past it is interrupted (the kernel restarted if that does not end it) and the points still come from
# the hidden checks, whose own limits are CPU time (autograder/course/tasks.py).
c.Execute.timeout = 600
c.Execute.interrupt_on_timeout = True
c.Execute.allow_errors = True

# A cell that kills its kernel must not cost the whole submission: the kernel is
# restarted and the remaining cells still run (RestartingExecute). The points of every
# autograded cell come from the hidden checks, started on the notebook as handed in
# before the kernel runs it and written into the cells after it (StartHiddenChecks,
# ScoreFromHiddenChecks), never from what the kernel left there.
from autograder.classroom.nbgrader_execute import RestartingExecute  # noqa: E402
from autograder.classroom.nbgrader_points import ScoreFromHiddenChecks, StartHiddenChecks  # noqa: E402
from autograder.classroom.nbgrader_repair import RepairStructure  # noqa: E402
from nbgrader.preprocessors import (  # noqa: E402
    AssignLatePenalties, CheckCellMetadata, ClearOutput, DeduplicateIds, IgnorePattern, LimitOutput, OverwriteCells,
    OverwriteKernelspec, SaveAutoGrades)

# A hand-in's nbgrader structure is first brought back to the release's (a copied cell, metadata an editor
# dropped, a deleted or moved cell): stock nbgrader refuses such a notebook or grades its answers as missing.
c.Autograde.sanitize_preprocessors = [RepairStructure, ClearOutput, DeduplicateIds, OverwriteKernelspec,
                                      OverwriteCells, CheckCellMetadata]

c.Autograde.autograde_preprocessors = [StartHiddenChecks, RestartingExecute, IgnorePattern, ScoreFromHiddenChecks,
                                       LimitOutput, SaveAutoGrades, AssignLatePenalties, CheckCellMetadata]

# The kernel that runs a submission runs in the sandbox (autograder/grading/kernel_sandbox.py): uid 65534, no
# network, a private copy of the notebook's folder, nothing else of the course folder (no source/, no
# gradebook, no check modules, no other student). Only RestartingExecute, i.e. autograde: validate and
# generate_assignment run the instructor's own notebooks. Without a working sandbox, autograde refuses
# to start unless the instructor set AUTOGRADER_UNSANDBOXED=1 (then the plain kernel runs, and every
# grade says so).
from autograder.grading import kernel_sandbox  # noqa: E402

c.RestartingExecute.kernel_manager_class = kernel_sandbox.SandboxedKernelManager

# What the kernel runs again under autograde. Its run grades nothing (the points come from the hidden
# checks) and only makes the feedback, yet it re-runs every training, evaluation and figure: more than
# twice the checks' own CPU time. So by default nothing runs again:
#   "none"             no kernel: the feedback is the notebook as handed in, every graded cell showing the
#                      grader's points and messages (for the end-to-end tasks, what the grader measured with
#                      the student's code), under a first cell saying the other outputs are the student's run
#   "all_but_studies"  every cell but the studies at the end of each notebook (STUDIES in
#                      autograder/classroom/nbgrader_execute.py), which keep their outputs as handed in
#   "all"              every cell
# A course that wants fresh outputs in the feedback, or to see a hand-in's cells run under the grader's
# limits, picks one of the other two; the grades are the same in all three.
c.RestartingExecute.rerun = "none"
if kernel_sandbox.is_autograde_command():
    kernel_sandbox.refuse_autograde_without_sandbox()

# A deleted or edited test cell is restored from the source before grading.
c.OverwriteCells.add_missing_cells = True
c.OverwriteCells.enforce_metadata = True

# nbgrader scores a test cell 0 when it writes anything to stderr; library warnings
# (not the student's errors, which arrive as error outputs) are dropped first.
c.IgnorePattern.enabled = True
c.IgnorePattern.pattern = r"(?i)warning"
