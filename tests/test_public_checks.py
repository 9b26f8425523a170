"""The public checks: the same functions in the notebook and in the grader, fair to every correct answer."""

import linecache

import pytest
import torch

from autograder.course.bugs import CORRECT_VARIANTS
from autograder.course.paths import P1_NOTEBOOK, P2_NOTEBOOK, P3_NOTEBOOK, SOURCE_DIR
from flappy.notebook_loader import PRELUDE, answer_cells, load_notebook
from flappy.public_checks import SHOWN_WIDTH, ChecksFailed, public_checks, run_checks, wrapped

CODE_TASKS = {P1_NOTEBOOK: ("test_bc_policy", "test_bc_loss"),
              P2_NOTEBOOK: ("test_fm_interpolate", "test_fm_sample", "test_fm_loss"),
              P3_NOTEBOOK: ("test_dagger_label", "test_dagger_aggregate", "test_dagger_iteration")}
SEEDS = range(200)
# P3's checks draw nothing from torch's global generator (their courses, coin flips and samples are seeded
# inside them, and their stand-in learners are experts), so every seed is the same run: one is enough.
SEEDS_OF = {P3_NOTEBOOK: range(1)}


def _correct_answers(tmp_path):
    yield "reference P1", load_notebook(SOURCE_DIR / P1_NOTEBOOK), P1_NOTEBOOK
    yield "reference P2", load_notebook(SOURCE_DIR / P2_NOTEBOOK), P2_NOTEBOOK
    yield "reference P3", load_notebook(SOURCE_DIR / P3_NOTEBOOK), P3_NOTEBOOK
    for variant in CORRECT_VARIANTS:
        yield variant.name, load_notebook(variant.write(tmp_path / variant.name)), variant.notebook


@pytest.mark.slow
def test_every_correct_answer_passes_the_public_checks_on_200_seeds_of_200(tmp_path):
    failures = []
    for name, defs, notebook in _correct_answers(tmp_path):
        for task in CODE_TASKS[notebook]:
            for check in public_checks(task):
                for seed in SEEDS_OF.get(notebook, SEEDS):
                    torch.manual_seed(seed)
                    try:
                        check(defs)
                    except AssertionError as error:
                        failures.append(f"{name} {check.__name__} seed {seed}: {error}")
    assert not failures, failures[:10]


def test_the_grader_imports_the_very_public_checks():
    import importlib

    for task in (t for tasks in CODE_TASKS.values() for t in tasks):
        module = importlib.import_module(f"autograder.grading.checks.{task.removeprefix('test_')}")
        for check in public_checks(task):
            assert getattr(module, check.__name__) is check, (task, check.__name__)


def _kernel(*cells):
    """A namespace as a kernel has it after running ``cells`` (their sources kept where IPython keeps them)."""
    namespace = {}
    exec(compile(PRELUDE, "<setup>", "exec"), namespace)
    for number, source in enumerate(cells):
        filename = f"/tmp/ipykernel_0/{number}.py"
        linecache.cache[filename] = (len(source), None, source.splitlines(keepends=True), filename)
        exec(compile(source, filename, "exec"), namespace)
    return namespace


def _reference_cell(grade_id):
    cells = dict(answer_cells(__import__("json").loads((SOURCE_DIR / P2_NOTEBOOK).read_text())))
    return cells[grade_id]


SAMPLE_WITH_DT = '''
class FlowMatchingSchedule:
    def __init__(self, action_dim=ACTION_CHUNK, num_steps=20):
        self.action_dim, self.num_steps = action_dim, num_steps

    @torch.no_grad()
    def sample(self, model, state):
        x = torch.randn(state.shape[0], self.action_dim, device=state.device)
        for i in range(self.num_steps):
            x = x + STEP_SIZE(self) * model(x, state, torch.full((state.shape[0],), i / self.num_steps))
        return x.clamp(0, 1)
'''


def test_a_helper_inside_the_answer_cell_is_seen_as_the_grader_sees_it(capsys):
    helper = "STEP_SIZE = lambda schedule: 1.0 / schedule.num_steps\n"
    run_checks("test_fm_sample", _kernel(helper + SAMPLE_WITH_DT))
    assert "all 2 public checks passed" in capsys.readouterr().out


def test_a_helper_outside_the_answer_cells_fails_the_visible_check_with_its_name_and_line():
    namespace = _kernel("STEP_SIZE = lambda schedule: 1.0 / schedule.num_steps\n", SAMPLE_WITH_DT)
    with pytest.raises(ChecksFailed) as info:
        run_checks("test_fm_sample", namespace)
    message = str(info.value)
    assert "`STEP_SIZE` is defined in your kernel but outside the answer cells" in message
    assert "line 10 of the answer cell of FlowMatchingSchedule" in message


def test_a_constant_outside_the_answer_cells_is_named_when_the_cell_runs():
    cell = "STEPS = int(1 / DT)\n" + _reference_cell("fm_schedule")
    with pytest.raises(ChecksFailed, match="`DT` is defined in your kernel but outside the answer cells"):
        run_checks("test_fm_interpolate", _kernel("DT = 0.05\n", cell))


def test_the_reference_answers_pass_in_a_kernel(capsys):
    namespace = _kernel(_reference_cell("fm_schedule"), _reference_cell("fm_loss"))
    for task in CODE_TASKS[P2_NOTEBOOK]:
        run_checks(task, namespace)
    assert capsys.readouterr().out.count("public checks passed") == 3


def test_under_autograde_the_kernel_runs_nothing(monkeypatch, capsys):
    monkeypatch.setenv("NBGRADER_EXECUTION", "autograde")
    run_checks("test_fm_sample", {})
    assert "graded on your notebook file by the grader" in capsys.readouterr().out


def test_a_loss_check_does_not_blame_the_loss_for_a_broken_interpolate(capsys):
    broken = _reference_cell("fm_schedule").replace("        t = t.reshape(-1, 1)\n", "")
    namespace = _kernel(broken, _reference_cell("fm_loss"))
    run_checks("test_fm_loss", namespace)
    with pytest.raises(ChecksFailed, match=r"t has shape \(B,\), one time per row: give it a trailing axis"):
        run_checks("test_fm_interpolate", namespace)


def test_a_failed_graded_cell_says_why_in_lines_that_validate_shows_whole():
    # Validate's dialog shows a failed cell's error in a box that neither wraps nor widens: a longer line is
    # cut off at its edge (tests/test_browser.py sees it there). The notebook shows the same short lines.
    message = ("BCPolicy.__init__ (the answer cell of BCPolicy) is not filled in yet (it raises NotImplementedError) "
               "[3 of 3 public checks of test_bc_policy failed]")
    shown = ChecksFailed(message)._render_traceback_()
    assert len(shown) == 1, "one entry, no traceback"
    assert max(len(line) for line in shown[0].splitlines()) <= SHOWN_WIDTH < 100
    assert " ".join(shown[0].split()) == f"ChecksFailed: {message}", "every word, in order"
    # A message's own lines and their indents stay; a word longer than a line (a path) stays whole.
    path = "/" + "x" * 90 + ".py"
    assert wrapped(f"your code raised ValueError\n    in {path}, line 3").splitlines() == [
        "your code raised ValueError", "    in", f"      {path},", "      line 3"]
