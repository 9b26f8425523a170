import json
import subprocess
import sys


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
