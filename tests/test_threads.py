"""One thread count for the course, chosen in flappy.threads and used by every notebook and the CLI."""

import json

import pytest
import torch

from autograder.course.paths import NOTEBOOKS, SOURCE_DIR
from flappy import cli, threads


@pytest.fixture
def restored_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def test_use_course_threads_sets_torch_to_the_course_count(restored_threads):
    torch.set_num_threads(2)
    assert threads.use_course_threads() == threads.COURSE_THREADS == torch.get_num_threads() == 1


def test_course_threads_restore_the_callers_count(restored_threads):
    torch.set_num_threads(2)
    with threads.course_threads():
        assert torch.get_num_threads() == threads.COURSE_THREADS
    assert torch.get_num_threads() == 2


def test_the_command_line_computes_with_the_course_threads(restored_threads, tmp_path, capsys):
    torch.set_num_threads(2)
    assert cli.main(["--method", "expert", "--episodes", "1", "--quiet", "--results-dir", str(tmp_path)]) == 0
    assert torch.get_num_threads() == threads.COURSE_THREADS


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_every_notebook_sets_the_course_threads_before_any_work(name):
    cells = json.loads((SOURCE_DIR / name).read_text())["cells"]
    code = ["".join(c["source"]) for c in cells if c["cell_type"] == "code"]
    setup = code[0]
    assert "use_course_threads()" in setup and "collect_demos(" not in setup.split("use_course_threads()")[0]
    assert not any("set_num_threads" in source for source in code), "the count is chosen in flappy.threads only"
