import json
import subprocess
import sys

import pytest
import torch

from autograder.course.paths import RELEASE_DIR as RELEASE
from autograder.course.paths import SOURCE_DIR as SOURCE
from flappy.notebook_loader import NotebookError, load_notebook, unfilled_blank


def test_source_notebooks_load_as_the_reference_solution():
    p1 = load_notebook(SOURCE / "p1_behaviour_cloning.ipynb")
    assert p1.BCPolicy()(torch.rand(2, 4)).shape == (2, 20)
    p2 = load_notebook(SOURCE / "p2_flow_matching.ipynb")
    x_t, v = p2.FlowMatchingSchedule().interpolate(torch.rand(3, 20), torch.rand(3))
    assert x_t.shape == v.shape == (3, 20)
    assert p2.__answer_cells__ == ["fm_schedule", "fm_loss"]


def test_release_notebooks_load_but_their_blanks_raise_by_name():
    p2 = load_notebook(RELEASE / "p2_flow_matching.ipynb")
    with pytest.raises(NotImplementedError) as info:
        p2.FlowMatchingSchedule().interpolate(torch.rand(3, 20), torch.rand(3))
    assert unfilled_blank(info.value).startswith("FlowMatchingSchedule.interpolate")


def _notebook(tmp_path, *sources):
    cells = [
        {"cell_type": "code", "source": s, "metadata": {"nbgrader": {"solution": True, "grade": False,
                                                                       "grade_id": f"answer{i}"}}}
        for i, s in enumerate(sources)
    ]
    cells.append({"cell_type": "code", "source": "raise SystemExit('never run')", "metadata": {}})
    path = tmp_path / "nb.ipynb"
    path.write_text(json.dumps({"cells": cells, "metadata": {}, "nbformat": 4, "nbformat_minor": 5}))
    return path


def test_answer_cells_run_whole_as_in_the_kernel_and_nothing_else_runs(tmp_path):
    # Module-level constants and helpers built from expressions work in the kernel, so they work here too;
    # the notebook's last cell (not an answer cell) would raise SystemExit if it ran.
    path = _notebook(tmp_path, "%matplotlib inline\nDT = 1.0 / 20\n_mix = torch.lerp\nSTEPS = int(1 / DT)\n",
                     "def f(x):\n    return _mix(x, x + 1, DT) * STEPS\n")
    module = load_notebook(path)
    assert module.STEPS == 20
    assert float(module.f(torch.tensor(0.0))) == pytest.approx(1.0)


def test_an_answer_cell_that_raises_when_it_runs_names_its_cell_and_line(tmp_path):
    with pytest.raises(NotebookError, match=r"cell answer0> raised NameError when it ran on line 2: name 'DT'"):
        load_notebook(_notebook(tmp_path, "import math\nSTEPS = int(1 / DT)\n"))


@pytest.mark.parametrize(
    "source, message",
    [("def f(:\n", "syntax error on line 1"), ("from no_such_module import x\n", "ModuleNotFoundError")],
)
def test_broken_answer_cells_name_the_cell(tmp_path, source, message):
    with pytest.raises(NotebookError, match=rf"cell answer0.*{message}|{message}.*"):
        load_notebook(_notebook(tmp_path, source))


def test_unreadable_or_foreign_notebooks(tmp_path):
    with pytest.raises(NotebookError, match="no notebook"):
        load_notebook(tmp_path / "missing.ipynb")
    bad = tmp_path / "bad.ipynb"
    bad.write_text("{not json")
    with pytest.raises(NotebookError, match="invalid JSON"):
        load_notebook(bad)
    empty = tmp_path / "empty.ipynb"
    empty.write_text(json.dumps({"cells": []}))
    with pytest.raises(NotebookError, match="no nbgrader answer cells"):
        load_notebook(empty)


def test_cli_on_an_unfilled_release_names_the_blank(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "flappy", "--method", "bc_flow", "--env", "hard", "--quiet",
         "--notebook", str(RELEASE / "p2_flow_matching.ipynb")],
        cwd=tmp_path, capture_output=True, text=True,
    )
    assert out.returncode == 1
    assert "flow_matching_loss (p2_flow_matching.ipynb cell fm_loss) is not filled in yet" in out.stderr
    assert "Traceback" not in out.stderr


def test_the_grader_goes_on_past_a_failing_cell_as_the_kernel_does(tmp_path):
    path = _notebook(tmp_path, "def f(x):\n    return x + 1\n", "import sys\nraise RuntimeError('nope')\ndef g():\n    pass\n")
    with pytest.raises(NotebookError, match="cell answer1> raised RuntimeError when it ran on line 2: nope"):
        load_notebook(path)
    module = load_notebook(path, strict=False)
    assert module.f(1) == 2
    with pytest.raises(AttributeError, match=r"g is not defined, because an answer cell failed: nb.ipynb cell answer1 "
                                             r"raised RuntimeError when it ran on line 2: nope"):
        module.g
    assert not hasattr(module, "h")
