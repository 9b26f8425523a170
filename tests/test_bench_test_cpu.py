"""make bench-test-cpu's sorting of processes: each kind of the kit's processes named as the table names it."""

from autograder.grading.sandbox import _LAUNCHER
from benchmarks.bench_test_cpu import by_kind, kind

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
