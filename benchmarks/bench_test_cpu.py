"""Where `make test`'s CPU time goes: its pytest session, with every process of the machine sampled.

    python -m benchmarks.bench_test_cpu [-m "not catalogue"] [--interval 0.2]

Runs the pytest session of `make test` (two workers, worksteal) while a thread reads each
process's CPU time from /proc every ``--interval`` seconds, and writes the CPU seconds of
each kind of process (nbgrader's commands, kernels, the grader's harnesses and workers,
zygotes, the browser, installs, the kernel's own threads) into the "Tests, CPU by process
kind" section of benchmarks/RESULTS.md, beside the machine's busy CPU time over the run.
A process that lives less than one interval is missed, which the two totals show. Run it
alone: every process of the machine counts, from the moment it starts.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

from autograder.grading.sandbox import _LAUNCHER
from benchmarks.results import machine_line, write_section

ROOT = Path(__file__).resolve().parents[1]
TICK = os.sysconf("SC_CLK_TCK")
WRAPPERS = ("bwrap", "timeout", "prlimit", "setpriv")


def _busy_ticks() -> tuple[int, int]:
    """(busy, all) clock ticks of the whole machine since boot, from /proc/stat."""
    fields = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    idle = fields[3] + fields[4]  # idle and iowait
    return sum(fields) - idle, sum(fields)


class Sampler(threading.Thread):
    """Every process's own CPU seconds, its command line and its parent, read from /proc until :meth:`stop`."""

    def __init__(self, interval: float):
        super().__init__(daemon=True)
        self.interval = interval
        self.processes: dict[tuple[int, int], dict] = {}  # (pid, start time) -> what was last read
        self._stopped = threading.Event()
        self._read_all()
        for process in self.processes.values():  # already running: only what they use from now on counts
            process["before"] = process["cpu"]

    def run(self) -> None:
        while not self._stopped.is_set():
            self._read_all()
            self._stopped.wait(self.interval)

    def _read_all(self) -> None:
        for entry in os.scandir("/proc"):
            if entry.name.isdigit():
                self._read(int(entry.name))

    def _read(self, pid: int) -> None:
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            comm, rest = stat[stat.index("(") + 1:stat.rindex(")")], stat[stat.rindex(")") + 2:].split()
            key = (pid, int(rest[19]))
            seen = self.processes.get(key)
            if seen is None or seen["comm"] != comm:  # new, or it has exec'd another program
                argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                seen = self.processes.setdefault(key, {})
                seen.update(comm=comm, argv=[a.decode(errors="replace") for a in argv if a], ppid=int(rest[1]))
            seen["cpu"] = (int(rest[11]) + int(rest[12])) / TICK
        except (OSError, ValueError, IndexError):
            pass  # it ended meanwhile

    def stop(self) -> None:
        self._stopped.set()
        self.join()


def _is(argv: list[str], *words: str) -> bool:
    return any(word in part for part in argv for word in words)


def kind(process: dict, parent: dict | None) -> str:
    """What a sampled process is, in the words of the table."""
    argv = process["argv"]
    if not argv:
        return "the Linux kernel's own threads (of them kdamond, its memory monitor)"
    program = os.path.basename(argv[0])
    if program in WRAPPERS or _LAUNCHER in argv:
        return "sandbox wrappers (launcher, bwrap, timeout, prlimit)"
    if _is(argv, "worker.py"):
        if "--zygote" not in argv:
            return "workers started afresh (the answers' code, where no zygote serves)"
        forked = parent is not None and _is(parent["argv"], "worker.py") and \
            os.path.basename(parent["argv"][0]) not in WRAPPERS
        if forked:
            return "workers forked by a zygote (the answers' code, one per task: trainings and flights too)"
        return "zygotes (one per graded notebook)"
    if _is(argv, "harness_forkserver"):
        if parent is not None and _is(parent["argv"], "harness_forkserver"):
            return "harnesses (the hidden checks, one per task)"
        return "harness forkservers (one per grader process)"
    if _is(argv, "ipykernel"):
        return "Jupyter kernels"
    if "nbgrader" in argv:
        after = argv[argv.index("nbgrader") + 1:]
        return f"nbgrader {after[0] if after else ''}".strip()
    if "-m" in argv and argv[argv.index("-m") + 1:][:1] in (["autograder"], ["autograder.classroom.gradescope"]):
        return "python -m autograder (grader processes)"
    if "-m" in argv and argv[argv.index("-m") + 1:][:1] in (["flappy"], ["flappy.compare"]):
        return "python -m flappy (the command line)"
    if program.startswith("pip") or _is(argv[:3], "pip"):
        return "pip (installs)"
    if _is(argv[:2], "chrom", "headless_shell", "playwright"):
        return "Chromium and playwright"
    if _is(argv, "jupyter-lab", "jupyter_lab", "jupyterlab"):
        return "JupyterLab"
    if _is(argv[:1], "postgres") or program in ("postgres", "initdb", "pg_ctl"):
        return "PostgreSQL"
    if _is(argv, "distributed", "dask", "multiprocessing.spawn"):
        return "Dask (its scheduler and worker processes)"
    if _is(argv, "exec(eval(sys.stdin.readline()))"):
        return "pytest workers (the tests that run in process)"
    if _is(argv, "pytest", "bench_test_cpu"):
        return "pytest's main process and this benchmark"
    return "other"


def by_kind(processes: dict) -> dict[str, list]:
    """kind -> [processes, CPU seconds]."""
    by_pid = {pid: process for (pid, _), process in processes.items()}
    totals = defaultdict(lambda: [0, 0.0])
    for (pid, _), process in processes.items():
        if "argv" not in process:
            continue
        total = totals[kind(process, by_pid.get(process["ppid"]))]
        total[0] += 1
        total[1] += process.get("cpu", 0.0) - process.get("before", 0.0)
    return dict(totals)


# make test's pytest session as the Makefile's `test` target runs it (its PYTEST line; tests/test_bench_test_cpu.py
# holds the two together), reporting quietly and keeping no cache of its own.
MAKE_TEST_OPTIONS = ("-n", "2", "--dist", "worksteal")
MAKE_TEST_THREADS = "1"


def pytest_command(markers: str, more: list[str]) -> tuple[list[str], dict]:
    """The command and environment of make test's pytest session, with pytest's ``-m markers`` and ``more``."""
    command = [sys.executable, "-m", "pytest", *MAKE_TEST_OPTIONS, "-m", markers, "-q", "-p", "no:cacheprovider",
               *more]
    env = {**os.environ, "OMP_NUM_THREADS": MAKE_TEST_THREADS,
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    return command, env


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-m", dest="markers", default="not catalogue", help="pytest's -m (make test's by default)")
    parser.add_argument("--interval", type=float, default=0.2, help="seconds between two readings of /proc")
    parser.add_argument("pytest_args", nargs="*", help="more of pytest's arguments, after --")
    args = parser.parse_args(argv)
    command, env = pytest_command(args.markers, args.pytest_args)
    sampler = Sampler(args.interval)  # reads what already runs, first
    busy_before, all_before = _busy_ticks()
    started = time.monotonic()
    sampler.start()
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
    sampler.stop()
    wall = time.monotonic() - started
    busy_after, all_after = _busy_ticks()
    busy = (busy_after - busy_before) / TICK
    share = (busy_after - busy_before) / max(1, all_after - all_before)
    summary = (done.stdout.strip().splitlines() or ["(no output)"])[-1]
    totals = by_kind(sampler.processes)
    sampled = sum(cpu for _, cpu in totals.values())
    rows = [f"| {name} | {count} | {cpu:.0f} s | {cpu / sampled:.0%} |"
            for name, (count, cpu) in sorted(totals.items(), key=lambda item: -item[1][1]) if cpu >= 0.5]
    body = "\n".join([
        machine_line(),
        "",
        f"`pytest -m \"{args.markers}\"` as `make test` runs it (2 workers, one torch thread each): {summary}; "
        f"exit status {done.returncode}, {wall:.0f} s wall. The machine's CPUs were busy {share:.0%} of that time, "
        f"{busy:.0f} CPU seconds; the processes sampled every {args.interval:g} s account for {sampled:.0f} "
        "(a process shorter than that is missed).",
        "",
        "| kind of process | processes | CPU time | share |",
        "|---|---|---|---|",
        *rows,
    ])
    write_section("Tests, CPU by process kind", body)
    print(body)
    return done.returncode


if __name__ == "__main__":
    sys.exit(main())
