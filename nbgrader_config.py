"""nbgrader configuration: the repository root is the course root.

Run nbgrader from this folder (nbgrader reads the config of the working directory):

    nbgrader generate_assignment hw1 --force
    nbgrader autograde hw1
"""

import os

c = get_config()  # noqa: F821 (provided by nbgrader)

ROOT = os.path.dirname(os.path.abspath(__file__))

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
c.ClearSolutions.text_stub = "YOUR ANSWER HERE"
c.ClearSolutions.enforce_metadata = True

# Training cells take one to two minutes on a laptop CPU; the default of 30 s would kill them.
c.Execute.timeout = 300
c.Execute.interrupt_on_timeout = True
c.Execute.allow_errors = True

# A deleted or edited test cell is restored from the source before grading.
c.OverwriteCells.add_missing_cells = True
c.OverwriteCells.enforce_metadata = True

# nbgrader scores a test cell 0 when it writes anything to stderr; library warnings
# (not the student's errors, which arrive as error outputs) are dropped first.
c.IgnorePattern.enabled = True
c.IgnorePattern.pattern = r"(?i)warning"
