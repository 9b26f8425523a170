"""Wall time of grading one submission (both notebooks, hidden checks included).

    python -m benchmarks.bench_grading [--repeats 1]

Measures nbgrader autograde of the reference submission in a fresh demo course, and
the standalone grader (``python -m autograder``) on the same notebooks; writes the
"Grading" section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from autograder.classroom import autograde, hand_in, make_course
from autograder.repo import P1_NOTEBOOK as P1
from autograder.repo import P2_NOTEBOOK as P2
from autograder.repo import SOURCE_DIR as SOURCE
from benchmarks.results import machine_line, median_row, write_section


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    nbgrader_times, standalone_times = [], []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            course = Path(tmp) / "course"
            make_course(course)
            hand_in(course, "ada", {P1: SOURCE / P1, P2: SOURCE / P2})
            start = time.perf_counter()
            attention = autograde(course, ["ada"])
            nbgrader_times.append(time.perf_counter() - start)
            if attention["ada"]:
                raise SystemExit(f"autograde of the reference needed attention: {attention['ada']}")
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "autograder", str(SOURCE / P1), str(SOURCE / P2)], check=True,
                       capture_output=True)
        standalone_times.append(time.perf_counter() - start)
    body = "\n".join([
        machine_line(),
        "",
        f"Command: `make bench-grade` (`python -m benchmarks.bench_grading --repeats {args.repeats}`).",
        "",
        "| one submission, both notebooks | median | runs | target |",
        "|---|---|---|---|",
        median_row("`nbgrader autograde` (executes the notebooks, the hidden checks beside them)", nbgrader_times,
                   "{:.0f}", " s", "≤ 300 s (aim 180)"),
        median_row("`python -m autograder` (hidden checks only)", standalone_times, "{:.0f}", " s", "—"),
    ])
    write_section("Grading", body)
    print(body)


if __name__ == "__main__":
    main()
