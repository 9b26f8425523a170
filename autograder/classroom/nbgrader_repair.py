"""nbgrader's first step on a hand-in: its structure repaired to the release's (:mod:`autograder.grading.repair`).

Stock nbgrader refuses a notebook whose nbgrader metadata is duplicated (a copied
cell) and grades a notebook that lost it as if every answer were missing.
``RepairStructure`` runs before nbgrader's own sanitising steps
(``c.Autograde.sanitize_preprocessors`` in ``nbgrader_config.py``): the notebook it
passes on has the release's structure, a first cell that lists what was repaired (the
student's feedback), and the log a warning per notebook (the instructor's attention
notes in :mod:`autograder.classroom.class_round`). The hidden checks then grade those repaired
answers, as ``python -m autograder`` does.
"""

from __future__ import annotations

from nbgrader.preprocessors import NbGraderPreprocessor

from autograder.grading.repair import Unrecognised, note_cell, release_notebook, repair
from autograder.course.paths import NOTEBOOKS

REPAIRED = "Repaired the nbgrader structure of {notebook}: {repairs}"


class NotGradable(ValueError):
    """Nothing of the course's notebook is in the hand-in; the message is the one line an instructor reads."""


class RepairStructure(NbGraderPreprocessor):
    """Give a hand-in the release's nbgrader structure, and say what was repaired."""

    def preprocess(self, nb, resources):
        name = f"{resources['nbgrader']['notebook']}.ipynb"
        if name not in NOTEBOOKS:
            return nb, resources
        try:
            repaired = repair(nb, release_notebook(name))
        except Unrecognised as problem:
            message = (f"{resources['nbgrader']['student']}'s {name} cannot be graded: {problem}; "
                       "it is another notebook saved under this name")
            self.log.error(message)
            raise NotGradable(message) from None
        if repaired.repairs:
            self.log.warning(REPAIRED.format(notebook=name, repairs="; ".join(repaired.repairs)))
            repaired.notebook.cells.insert(0, note_cell(repaired.repairs))
        return repaired.notebook, resources
