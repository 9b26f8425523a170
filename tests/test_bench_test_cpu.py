"""make bench-test-cpu's sorting of processes: each kind of the kit's processes named as the table names it."""

import re
import shlex
from pathlib import Path

from autograder.grading.sandbox import _LAUNCHER
from benchmarks.bench_test_cpu import by_kind, kind, pytest_command

PYTHON = "/venv/bin/python"
ZYGOTE = {"argv": [PYTHON, "-I", "/kit/autograder/grading/worker.py", "--threads", "1", "--zygote", "5"], "ppid": 10}
BWRAP = {"argv": ["/usr/bin/bwrap", "--seccomp", "3", "--die-with-parent"], "ppid": 9}
SERVER = {"argv": [PYTHON, "-c", "from autograder.grading.harness_forkserver import serve; serve()"], "ppid": 8}


def test_each_kind_of_process_is_named_by_what_it_is_and_by_its_parent():
    assert kind(ZYGOTE, BWRAP) == "zygotes (one per graded notebook)"
    assert kind(dict(ZYGOTE, ppid=11), ZYGOTE).startswith("workers forked by a zygote")
    fresh = {"argv": [PYTHON, "-I", "/kit/autograder/grading/worker.py", "--threads", "1"], "ppid": 12}
    assert kind(fresh, {"argv": ["/usr/bin/timeout", "--signal=KILL", "60"], "ppid": 13}).startswith(
        "workers started afresh")
    assert kind(SERVER, None) == "harness forkservers (one per grader process)"
    assert kind(dict(SERVER, ppid=14), SERVER) == "harnesses (the hidden checks, one per task)"
    assert kind({"argv": [PYTHON, "-m", "nbgrader", "autograde", "hw1"], "ppid": 1}, None) == "nbgrader autograde"
    cli = {"argv": [PYTHON, "-m", "flappy", "--method", "dagger"], "ppid": 1}
    assert kind(cli, None).startswith("python -m flappy")
    assert kind({"argv": [PYTHON, "-m", "autograder", "x.ipynb"], "ppid": 1}, None).startswith("python -m autograder")
    assert kind({"argv": [PYTHON, "-m", "ipykernel_launcher", "-f", "k.json"], "ppid": 1}, None) == "Jupyter kernels"
    launcher = {"argv": [PYTHON, "-I", "-S", "-c", _LAUNCHER, "7", "00ff", "/usr/bin/bwrap"], "ppid": 1}
    assert kind(launcher, None).startswith("sandbox wrappers")
    assert kind(BWRAP, None).startswith("sandbox wrappers")
    assert kind({"argv": [], "ppid": 2}, None).startswith("the Linux kernel's own threads")


def test_a_process_that_ran_before_the_sampling_counts_only_what_it_used_since():
    processes = {(20, 1): dict(ZYGOTE, cpu=12.0, before=10.0), (21, 5): dict(BWRAP, cpu=0.5),
                 (22, 7): dict(ZYGOTE, ppid=20, cpu=3.0)}
    totals = by_kind(processes)
    assert totals["zygotes (one per graded notebook)"] == [1, 2.0]
    assert [count for name, (count, _) in totals.items() if name.startswith("workers forked")] == [1]


def _make_test_pytest_options() -> tuple[str, list[str]]:
    """OMP_NUM_THREADS and pytest's options of the Makefile's `test` target, its PYTEST variable expanded."""
    makefile = (Path(__file__).resolve().parents[1] / "Makefile").read_text()
    pytest = re.search(r"^PYTEST := OMP_NUM_THREADS=(\S+) \$\(BIN\)/python -m pytest (.*)$", makefile, re.M)
    recipe = re.search(r"^test:.*\n((?:\t.*\n)+)", makefile, re.M).group(1)
    session = re.search(r"\$\(PYTEST\) (.*)", recipe).group(1)
    return pytest.group(1), shlex.split(pytest.group(2)) + shlex.split(session)


def test_the_sampled_session_is_make_tests_own():
    threads, options = _make_test_pytest_options()
    command, env = pytest_command("not catalogue", ["-k", "x"])
    assert env["OMP_NUM_THREADS"] == threads
    assert command[1:3] == ["-m", "pytest"] and command[-2:] == ["-k", "x"]
    # The same session, reported as the benchmark reads it: quietly, without make test's line a test and slowest list.
    reporting = {"-v", "-q"}
    made = [o for o in options if o not in reporting and not o.startswith("--durations")]
    sampled = [o for o in command[3:-2] if o not in reporting and o not in ("-p", "no:cacheprovider")]
    assert _pairs(sampled) == _pairs(made), (sampled, made)


def _pairs(options: list[str]) -> set[tuple[str, ...]]:
    """pytest's options as a set of (option, value) pairs: their order does not matter."""
    pairs, index = set(), 0
    while index < len(options):
        takes_value = index + 1 < len(options) and not options[index + 1].startswith("-")
        pairs.add(tuple(options[index:index + 1 + takes_value]))
        index += 1 + takes_value
    return pairs
