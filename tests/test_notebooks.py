"""The notebooks as students and TAs meet them: the release runs unfilled, the answer key is complete."""

import json

import nbformat
import pytest
from nbclient import NotebookClient

from autograder.course.paths import NOTEBOOKS, RELEASE_DIR, SOLUTIONS_DIR, SOURCE_DIR


def _errors(notebook):
    """``(grade_id or index, ename)`` of every cell that raised."""
    found = []
    for index, cell in enumerate(notebook.cells):
        for output in cell.get("outputs", []):
            if output.get("output_type") == "error":
                found.append((cell.metadata.get("nbgrader", {}).get("grade_id", index), output["ename"]))
    return found


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_answer_key_has_outputs_figures_and_animations_and_no_errors(name):
    notebook = json.loads((SOLUTIONS_DIR / name).read_text())
    code = [c for c in notebook["cells"] if c["cell_type"] == "code"]
    assert all(c.get("execution_count") for c in code), "every code cell of the answer key has run"
    outputs = [o for c in code for o in c.get("outputs", [])]
    assert not [o for o in outputs if o["output_type"] == "error"]
    assert sum("image/png" in o.get("data", {}) for o in outputs) >= 3
    assert any("<script" in "".join(o.get("data", {}).get("text/html", "")) for o in outputs), "an animation"


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_answer_key_is_the_current_source(name):
    solution = json.loads((SOLUTIONS_DIR / name).read_text())
    source = json.loads((SOURCE_DIR / name).read_text())
    assert ["".join(c["source"]) for c in solution["cells"]] == ["".join(c["source"]) for c in source["cells"]], (
        "solutions/ is stale: run `make solutions` and commit it"
    )


RAISES = "raises-exception"


def _needs_a_task(cell) -> bool:
    """A graded code cell, or a cell that needs a task done (``with requires(...)``): what may raise on Run All."""
    return cell["cell_type"] == "code" and bool(
        cell["metadata"].get("nbgrader", {}).get("grade") or "with requires(" in "".join(cell["source"]))


@pytest.mark.parametrize("folder", [SOURCE_DIR, RELEASE_DIR])
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_exactly_the_cells_that_need_a_task_let_run_all_go_on(folder, name):
    # JupyterLab's Run All and nbclient go on past a cell tagged raises-exception that raises. Only
    # these cells get the tag: an error anywhere else (the setup cell, the demonstrations) still stops it.
    cells = json.loads((folder / name).read_text())["cells"]
    tagged = [c["id"] for c in cells if RAISES in c["metadata"].get("tags", [])]
    assert tagged == [c["id"] for c in cells if _needs_a_task(c)]


def _stdout(cell) -> str:
    return "".join(o.get("text", "") for o in cell.outputs if o.get("output_type") == "stream")


# Problem 3's cell after its small-data study reads `small[250]` of a study that stopped at its first
# training, and so fails with a KeyError, not the one line: that study has to make `small` only when done.
def _validate_lists(notebook, tmp_path, monkeypatch) -> list[str]:
    """The grade ids of the cells that nbgrader's Validate lists as failed for ``notebook``, as it has run.

    Validate runs the notebook itself with errors allowed, so every cell runs there, tag or no tag;
    what it lists comes from the outputs, read here without a second run.
    """
    from nbgrader.validator import Validator

    path = tmp_path / "validated.ipynb"
    nbformat.write(notebook, path)
    monkeypatch.setattr(Validator, "_preprocess", lambda self, nb: nb)
    results = Validator().validate(str(path))
    assert set(results) <= {"failed"}, results
    by_source = {c.source.strip(): c.metadata.get("nbgrader", {}).get("grade_id") for c in notebook.cells}
    return [by_source[failed["source"]] for failed in results.get("failed", [])]


def _graded(notebook, code: bool) -> list[str]:
    """The grade ids of the code tasks with public checks (``code``), or of the written answers."""
    return [c.metadata.nbgrader["grade_id"] for c in notebook.cells if c.metadata.get("nbgrader", {}).get("grade")
            and ("run_checks(" in c.source if code else c.cell_type == "markdown")]


@pytest.mark.slow
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_unfilled_release_runs_all_to_the_end_each_cell_saying_what_it_needs(name, tmp_path, monkeypatch):
    notebook = nbformat.read(RELEASE_DIR / name, as_version=4)
    # No allow_errors, as Restart and Run All: an error in a cell without the tag stops the run here.
    client = NotebookClient(notebook, timeout=300, kernel_name="python3",
                            resources={"metadata": {"path": str(RELEASE_DIR)}})
    client.execute()
    code = [c for c in notebook.cells if c.cell_type == "code"]
    assert all(c.execution_count for c in code), "every code cell ran"
    for cell in code:
        grade = cell.metadata.get("nbgrader", {})
        errors = [o for o in cell.outputs if o["output_type"] == "error"]
        where = grade.get("grade_id", cell.get("id"))
        if grade.get("grade") and "run_checks(" in cell.source:
            # A stub fails its public checks in the graded cell right after it, which names the blank.
            assert [e["ename"] for e in errors] == ["ChecksFailed"], where
            assert "is not filled in yet (it raises NotImplementedError)" in errors[0]["evalue"], errors[0]
            assert "  FAILED  " in _stdout(cell), where
        elif grade.get("grade"):
            # An end-to-end task: one line on what the grader does with the code, and where the own check is.
            assert not errors, (where, errors)
            line = _stdout(cell).strip()
            assert line.startswith(f"{grade['grade_id']}: graded by the grader, which ") and "\n" not in line, line
            assert "below" in line, line
        elif "with requires(" in cell.source:
            # A later cell that needs a task says so in one line, not a traceback from inside the library.
            assert [e["ename"] for e in errors] == ["UnfilledBlank"], (where, errors)
            assert len(errors[0]["traceback"]) == 1 and errors[0]["evalue"].startswith("this cell needs "), errors
        else:
            assert not errors, (where, errors)
    last = notebook.cells[-1]
    assert last.cell_type == "markdown" and last.source.startswith("YOUR ANSWER HERE")
    # Validate lists every code task and the written answer.
    assert sorted(_validate_lists(notebook, tmp_path, monkeypatch)) == sorted(_graded(notebook, code=True)
                                                                            + _graded(notebook, code=False))


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_validate_with_every_code_task_done_lists_the_written_answer_saying_the_code_passed(name, tmp_path,
                                                                                           monkeypatch):
    # The release with the outputs of the answer key's run (every check passing), the written answer as released.
    notebook = nbformat.read(RELEASE_DIR / name, as_version=4)
    answered = {c.get("id"): c for c in nbformat.read(SOLUTIONS_DIR / name, as_version=4).cells}
    for cell in notebook.cells:
        if cell.cell_type == "code":
            cell.outputs = answered[cell.get("id")].outputs
    assert _validate_lists(notebook, tmp_path, monkeypatch) == _graded(notebook, code=False)
    written = next(c for c in notebook.cells if c.metadata.nbgrader.get("grade_id") in _graded(notebook, code=False))
    assert "a code task that Validate does not list has passed its public checks" in " ".join(written.source.split())
    assert max(map(len, written.source.splitlines())) <= 80, "Validate shows long lines cut off or scrolled"
    passed = [_stdout(c) for c in notebook.cells if c.metadata.get("nbgrader", {}).get("grade_id")
              in _graded(notebook, code=True)]
    assert all("public checks passed" in text for text in passed), passed


def _code_cell(notebook: str, grade_id: str) -> str:
    cells = json.loads((SOURCE_DIR / notebook).read_text())["cells"]
    return next("".join(c["source"]) for c in cells if c["metadata"].get("nbgrader", {}).get("grade_id") == grade_id)


class _Schedule:
    def __init__(self, action_dim=20, num_steps=20):
        self.num_steps = num_steps


class _Result:
    mean, std, crash_counts = 1000.0, 0.0, {}

    def summary(self):
        return "1000.0 ± 0.0 over 10 episodes"


def _sampling_namespace(evaluate):
    from types import SimpleNamespace

    from flappy.blanks import requires

    class OldSchedule(_Schedule):
        pass

    class FlowMatchingSchedule(_Schedule):  # the schedule cell, run again after training
        pass

    plots = SimpleNamespace(plot_num_steps=lambda study: None)
    return {"requires": requires, "evaluate": evaluate, "plots": plots, "time": __import__("time"),
            "policy": SimpleNamespace(schedule=OldSchedule(num_steps=20)), "FlowMatchingSchedule": FlowMatchingSchedule}


def test_a_redefined_schedule_takes_effect_in_the_evaluation_without_retraining():
    seen = []
    namespace = _sampling_namespace(lambda policy, *a, **k: seen.append(type(policy.schedule).__name__) or _Result())
    exec(_code_cell("p2_flow_matching.ipynb", "code-08"), namespace)
    assert seen == ["FlowMatchingSchedule"], "the evaluation used the schedule the policy was trained with"


def test_the_num_steps_study_restores_twenty_steps_when_a_run_fails():
    def evaluate(policy, *args, **kwargs):
        if policy.schedule.num_steps == 5:
            raise RuntimeError("a sample that fails for five steps")
        return _Result()

    namespace = _sampling_namespace(evaluate)
    with pytest.raises(RuntimeError, match="five steps"):
        exec(_code_cell("p2_flow_matching.ipynb", "code-15"), namespace)
    schedule = namespace["policy"].schedule
    assert type(schedule).__name__ == "FlowMatchingSchedule" and schedule.num_steps == 20
