import json
import subprocess
import sys

import pytest


def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "flappy", *args], cwd=cwd, capture_output=True, text=True)


def test_json_line_and_results_file(tmp_path):
    out = run_cli("--method", "expert", "--env", "hard", "--episodes", "5", "--json", "--quiet",
                  "--results-dir", str(tmp_path / "results"), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    record = json.loads(out.stdout.strip().splitlines()[-1])
    assert set(record) == {"method", "env", "episodes", "seed", "mean", "std", "lengths"}
    assert record["mean"] == 1000 and len(record["lengths"]) == 5
    text = (tmp_path / "results" / "expert_hard.txt").read_text()
    assert "1000.0 ± 0.0" in text


def test_unknown_env_is_refused_with_the_choices(tmp_path):
    out = run_cli("--env", "medium", cwd=tmp_path)
    assert out.returncode == 2 and "invalid choice: 'medium'" in out.stderr


def test_compare_table(tmp_path):
    results = tmp_path / "results"
    for env in ("easy", "hard"):
        run_cli("--method", "expert", "--env", env, "--episodes", "2", "--quiet", "--results-dir", str(results),
                cwd=tmp_path)
    out = subprocess.run([sys.executable, "-m", "flappy.compare", *sorted(map(str, results.glob("*.txt")))],
                         capture_output=True, text=True)
    assert out.returncode == 0 and "expert     easy" in out.stdout and "1000.0" in out.stdout
    bad = tmp_path / "bad.txt"
    bad.write_text("nothing here")
    out = subprocess.run([sys.executable, "-m", "flappy.compare", str(bad)], capture_output=True, text=True)
    assert out.returncode == 1 and "not a results file" in out.stderr


def test_notebook_option_is_refused_for_the_expert(tmp_path):
    out = run_cli("--method", "expert", "--notebook", "x.ipynb", cwd=tmp_path)
    assert out.returncode == 2 and "--notebook applies to bc, bc_flow and dagger" in out.stderr


def test_without_notebook_it_says_in_one_line_what_to_pass(tmp_path):
    out = run_cli("--method", "bc_flow", "--quiet", cwd=tmp_path)
    assert out.returncode == 1, out.stderr
    assert out.stderr.strip().splitlines() == [
        f"error: no p2_flow_matching.ipynb in {tmp_path} or a folder below it: run from your homework folder "
        "or pass --notebook PATH"]


def test_the_notebook_is_found_in_the_homework_folder(tmp_path):
    from flappy.homework import P1_NOTEBOOK, find_notebook

    (tmp_path / "hw1").mkdir()
    (tmp_path / "hw1" / P1_NOTEBOOK).write_text("{}")
    assert find_notebook(P1_NOTEBOOK, tmp_path) == tmp_path / "hw1" / P1_NOTEBOOK
    (tmp_path / P1_NOTEBOOK).write_text("{}")
    assert find_notebook(P1_NOTEBOOK, tmp_path) == tmp_path / P1_NOTEBOOK


@pytest.mark.slow
def test_bc_from_the_reference_notebook_fails_on_hard_as_the_lesson_says(tmp_path):
    from autograder.course.paths import P1_NOTEBOOK, source_notebook

    out = run_cli("--method", "bc", "--env", "hard", "--notebook", str(source_notebook(P1_NOTEBOOK)), "--json",
                  "--quiet", "--results-dir", str(tmp_path), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    record = json.loads(out.stdout.strip().splitlines()[-1])
    assert 150 <= record["mean"] <= 550, record["mean"]


@pytest.mark.slow
def test_dagger_from_the_reference_notebooks_flies_hard_and_says_so_quietly(tmp_path):
    from autograder.course.paths import P3_NOTEBOOK, source_notebook

    out = run_cli("--method", "dagger", "--env", "hard", "--notebook", str(source_notebook(P3_NOTEBOOK)), "--json",
                  "--quiet", "--results-dir", str(tmp_path), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    record = json.loads(out.stdout.strip().splitlines()[-1])
    assert record["method"] == "dagger" and record["mean"] >= 950, record["mean"]
    assert "DAgger iteration 3: 5485 labels" in out.stdout
    assert "flying the learner" not in out.stderr  # --quiet silences the bars of the notebook's own code too


def test_dagger_without_problem_1_beside_it_says_so_in_one_line(tmp_path):
    import shutil

    from autograder.course.paths import P3_NOTEBOOK, source_notebook

    shutil.copy(source_notebook(P3_NOTEBOOK), tmp_path / P3_NOTEBOOK)
    out = run_cli("--method", "dagger", "--quiet", cwd=tmp_path)
    assert out.returncode == 1
    assert out.stderr.strip().splitlines() == [
        f"error: Problem 1's BCPolicy and bc_loss could not be loaded (no p1_behaviour_cloning.ipynb in {tmp_path} or "
        "a folder below it: run from your homework folder or pass --notebook PATH): Problem 3's learner is Problem "
        "1's; put your P1 notebook beside it"]


def test_the_tilt_setting_has_its_expert_and_refuses_flow_matching_in_one_line(tmp_path):
    out = run_cli("--method", "expert", "--env", "tilt", "--episodes", "3", "--json", "--quiet",
                  "--results-dir", str(tmp_path), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1])["mean"] == 1000
    out = run_cli("--method", "bc_flow", "--env", "tilt", "--notebook", "x.ipynb", "--quiet", cwd=tmp_path)
    assert out.returncode == 1
    assert out.stderr.strip().splitlines() == [
        "error: bc_flow flies the easy and hard courses; the tilt setting is Problem 3's: use bc or dagger"]


@pytest.mark.slow
def test_in_the_tilt_setting_bc_tips_over_and_dagger_flies(tmp_path):
    from autograder.course.paths import P1_NOTEBOOK, P3_NOTEBOOK, source_notebook

    means = {}
    for method, notebook in (("bc", P1_NOTEBOOK), ("dagger", P3_NOTEBOOK)):
        out = run_cli("--method", method, "--env", "tilt", "--notebook", str(source_notebook(notebook)), "--json",
                      "--quiet", "--results-dir", str(tmp_path), cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        means[method] = json.loads(out.stdout.strip().splitlines()[-1])["mean"]
    assert means["bc"] <= 300 and means["dagger"] >= 950, means
