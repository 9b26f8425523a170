"""The notebooks as students and TAs meet them: the release runs unfilled, the answer key is complete."""

import json

import nbformat
import pytest
from nbclient import NotebookClient

from autograder.repo import NOTEBOOKS, RELEASE_DIR, SOLUTIONS_DIR, SOURCE_DIR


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


@pytest.mark.slow
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_unfilled_release_runs_top_to_bottom_with_clear_errors(name, tmp_path):
    notebook = nbformat.read(RELEASE_DIR / name, as_version=4)
    client = NotebookClient(notebook, timeout=300, kernel_name="python3", allow_errors=True,
                            resources={"metadata": {"path": str(RELEASE_DIR)}})
    client.execute()
    errors = _errors(notebook)
    kinds = {ename for _, ename in errors}
    assert kinds <= {"ChecksFailed", "UnfilledBlank"}, errors
    # A stub fails its public checks in the graded cell right after it, naming the blank;
    # later cells say in one line which task they need.
    failed = [(cell_id, ename) for cell_id, ename in errors if ename == "ChecksFailed"]
    code_tasks = [c.metadata.nbgrader["grade_id"] for c in notebook.cells
                  if c.metadata.get("nbgrader", {}).get("grade") and "run_checks(" in c.source]
    assert sorted(cell_id for cell_id, _ in failed) == sorted(code_tasks)
    for cell in notebook.cells:
        if cell.metadata.get("nbgrader", {}).get("grade_id") in code_tasks:
            message = next(o["evalue"] for o in cell.outputs if o["output_type"] == "error")
            assert "is not filled in yet (it raises NotImplementedError)" in message, message
    last = notebook.cells[-1]
    assert last.cell_type == "markdown"  # the written answer is still there to fill in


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
