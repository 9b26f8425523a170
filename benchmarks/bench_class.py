"""Throughput of grading a class in parallel: a class of 8 with 1 and with 2 Dask workers.

    python -m benchmarks.bench_class [--workers 1,2]

Each student hands in P1 (the reference twice, four catalogue bugs, a correct variant
and the blank release), graded by ``nbgrader autograde`` and ``generate_feedback`` in
a Dask task into a private PostgreSQL gradebook, as ``python -m autograder.classroom
--workers N --postgres`` does. Writes the "Class grading" section of
benchmarks/RESULTS.md: wall time, students per hour, each student's task time and the
CPU time of the processes it started, and from those a projection for a large class.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from autograder.course.paths import P1_NOTEBOOK as P1
from benchmarks.results import machine_line, write_section

CLASS = {f"s{i}": {P1: kind} for i, kind in enumerate(
    ["reference", "reference", "bc_sum_loss", "bc_l1_loss", "no_sigmoid", "two_layers", "bc_explicit_mean",
     "release"])}
PROJECTED_STUDENTS, PROJECTED_MACHINES, PROJECTED_CORES = 200, 4, 16
# This benchmark's CPU per student on 2026-12-14 (df1c122), when autograde's kernel re-ran every notebook:
# the figure the course's `rerun` setting and the lighter grader processes are measured against.
BEFORE_RERUN_SETTING = {"date": "2026-12-14", "commit": "df1c122", "cpu_per_student": {1: 91, 2: 95}}


def _busy_seconds() -> float:
    """CPU seconds this machine has spent busy (all cores, all processes) since boot, from /proc/stat.

    Measured machine-wide because a sandbox's processes end killed, and a killed
    process's CPU time reaches no parent's resource usage.
    """
    fields = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    idle = fields[3] + fields[4]  # idle, iowait
    return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def grade_with(workers: int) -> tuple[float, float, dict]:
    from distributed import Client

    from autograder.classroom.class_round import run_class
    from autograder.classroom.engines import DaskWorkers, start_local_cluster
    from autograder.classroom.gradebook_db import PostgresServer

    class Recording(DaskWorkers):
        """The Dask engine, keeping what each task brought back (its time, its worker)."""

        def __init__(self, client):
            super().__init__(client)
            self.seen = {}

        def grade(self, *args, **kwargs):
            results = super().grade(*args, **kwargs)
            self.seen.update(results)
            return results

    with tempfile.TemporaryDirectory() as tmp, PostgresServer() as server:
        with start_local_cluster(workers) as cluster, Client(cluster) as client:
            engine = Recording(client)
            start, busy = time.perf_counter(), _busy_seconds()
            reports = run_class(Path(tmp) / "course", CLASS, engine, server.url, progress=False)
            wall, busy = time.perf_counter() - start, _busy_seconds() - busy
    ungraded = [r.name for r in reports if any(n.startswith("not graded") for n in r.attention)]
    if ungraded:
        raise SystemExit(f"some students were not graded: {ungraded}")
    return wall, busy, engine.seen


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--full-seconds", type=float,
                        help="one full hand-in's nbgrader autograde time (the \"Grading\" section), to project it too")
    args = parser.parse_args()
    rows, per_student = [], {}
    for workers in [int(w) for w in args.workers.split(",")]:
        wall, busy, seen = grade_with(workers)
        per_student[workers] = (seen, busy)
        tasks = [g.seconds for g in seen.values()]
        rows.append(f"| {workers} | {wall:.0f} s | {len(CLASS) * 3600 / wall:.0f} | {statistics.median(tasks):.0f} s "
                    f"({min(tasks):.0f}–{max(tasks):.0f}) | {busy / len(CLASS):.0f} s |")
        print(rows[-1], flush=True)
    before = BEFORE_RERUN_SETTING
    against = [f"{round(busy / len(CLASS))} s against {before['cpu_per_student'][w]} s with {w} worker"
               f"{'' if w == 1 else 's'} ({round(busy / len(CLASS)) / before['cpu_per_student'][w]:.2f}×)"
               for w, (_, busy) in per_student.items() if w in before["cpu_per_student"]]
    one, busy = per_student[min(per_student)]
    cpu = busy / len(CLASS)
    task = statistics.mean(g.seconds for g in one.values())
    cores = PROJECTED_MACHINES * PROJECTED_CORES
    # Workers per machine so that each keeps about the cores one task used on average.
    per_task_cores = max(cpu / task, 1.0)
    workers = int(PROJECTED_CORES // per_task_cores) * PROJECTED_MACHINES
    rounds = -(-PROJECTED_STUDENTS // workers)
    projected = rounds * task
    body = "\n".join([
        machine_line(),
        "",
        f"Command: `python -m benchmarks.bench_class --workers {args.workers}`. A class of {len(CLASS)} P1 "
        "hand-ins (the reference twice, four catalogue bugs, a correct variant, the blank release), graded by "
        "Dask tasks (`nbgrader autograde --student` and `generate_feedback` each) into a private PostgreSQL "
        "gradebook.",
        "",
        "| workers | wall time | students per hour | one student's task (median, range) | CPU per student (machine-wide) |",
        "|---|---|---|---|---|",
        *rows,
        "",
        f"Where the time goes: CPU per student is the machine's busy time over the run divided by the class "
        f"(nbgrader, the hidden checks' harnesses and sandboxed workers, the kernel where the course's `rerun` "
        f"setting starts one, the database, Dask); "
        f"with one worker a task averaged {task:.0f} s of wall time and {cpu:.0f} s of CPU, i.e. "
        f"{cpu / task:.2f} cores busy: a harness and its sandboxed worker work side by side at times (and the "
        "kernel beside them where one runs), so two workers on two cores gain less than twice.",
        "",
        *([f"CPU per student against this benchmark on {before['date']} (at {before['commit']}, when autograde's "
           "kernel re-ran every notebook): " + "; ".join(against) + ".", ""] if against else []),
        f"Projection (from these measured means, not measured itself): {PROJECTED_STUDENTS} students on "
        f"{PROJECTED_MACHINES} machines × {PROJECTED_CORES} cores = {cores} cores, {workers} workers "
        f"(≈ {per_task_cores:.2f} cores each), {rounds} rounds of {task:.0f} s ≈ {projected / 60:.0f} minutes for "
        "P1 hand-ins"
        + (f"; with full hand-ins (P1 and P2, {args.full_seconds:.0f} s each, \"Grading\" above) and the same "
           f"cores per task, {rounds} rounds ≈ {rounds * args.full_seconds / 60:.0f} minutes." if args.full_seconds
           else "."),
    ])
    write_section("Class grading", body)
    print(body)


if __name__ == "__main__":
    main()
