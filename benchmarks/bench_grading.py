"""Wall time of grading one submission (both notebooks, hidden checks included).

    python -m benchmarks.bench_grading [--repeats 1] [--baseline REV] [--nbgrader-only]

Measures nbgrader autograde of the reference submission in a fresh demo course, and
the standalone grader (``python -m autograder``) on the same notebooks; writes the
"Grading" section of benchmarks/RESULTS.md. With ``--baseline REV`` the kit as it was
at git revision REV is measured the same way, in a temporary worktree, each repeat
beside the current kit's, so that the two are compared on one machine at one time.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.results import machine_line, median_row, write_section

# Run in the kit whose grading is timed (this one, or a baseline's worktree): prints three numbers.
# The demonstrations the notebooks collect are put in the grader's cache first, timed apart: a
# grading machine collects them once (this kit does so at its first autograde), so the figure
# of interest is an autograde with them in place. A kit from before that step gets them too,
# so that the two kits are compared on the same footing.
MEASURE = """
import subprocess, sys, tempfile, time
from pathlib import Path
from autograder.classroom import autograde, hand_in, make_course
from autograder.repo import P1_NOTEBOOK as P1, P2_NOTEBOOK as P2, SOURCE_DIR as SOURCE
from flappy.demos import collect_demos
start = time.perf_counter()
for mode, n, seed, rule in [("easy", 100, 0, "random"), ("hard", 100, 0, "random"), ("hard", 300, 0, "random"),
                            ("hard", 1000, 0, "random"), ("hard", 100, 0, "upper")]:
    collect_demos(mode, n, seed, rule, progress=False)
demos = time.perf_counter() - start
with tempfile.TemporaryDirectory() as tmp:
    course = Path(tmp) / "course"
    make_course(course)
    hand_in(course, "ada", {P1: SOURCE / P1, P2: SOURCE / P2})
    start = time.perf_counter()
    attention = autograde(course, ["ada"])
    nbgrader = time.perf_counter() - start
    if attention["ada"]:  # timed all the same, and said: a kit whose cells time out is slow, not unmeasurable
        print("autograde of the reference needed attention:", "; ".join(attention["ada"]), file=sys.stderr)
start = time.perf_counter()
if "--nbgrader-only" not in sys.argv:
    subprocess.run([sys.executable, "-m", "autograder", str(SOURCE / P1), str(SOURCE / P2)], check=True,
                   capture_output=True)
print(demos, nbgrader, time.perf_counter() - start)
"""


def _measure(kit: Path, nbgrader_only: bool = False) -> tuple[float, float, float]:
    """``(demonstrations, nbgrader autograde, python -m autograder)`` seconds for the reference, graded by ``kit``."""
    from autograder.repo import tool_env

    env = tool_env()
    env["PYTHONPATH"] = f"{kit}:{env['PYTHONPATH']}"
    command = [sys.executable, "-c", MEASURE] + (["--nbgrader-only"] if nbgrader_only else [])
    done = subprocess.run(command, cwd=kit, env=env, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"grading with the kit at {kit} failed: {done.stderr[-2000:]}")
    if done.stderr.strip():
        print(f"the kit at {kit}: {done.stderr.strip()[-1000:]}", file=sys.stderr)
    demos, nbgrader, standalone = map(float, done.stdout.split()[-3:])
    return demos, nbgrader, standalone


def main() -> None:
    from autograder.repo import ROOT

    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--baseline", help="a git revision to measure beside this kit")
    parser.add_argument("--nbgrader-only", action="store_true", help="time nbgrader autograde alone")
    args = parser.parse_args()
    times = {"now": ([], [], [])}
    baseline = None
    if args.baseline:
        baseline = Path(tempfile.mkdtemp(prefix="baseline-"))
        subprocess.run(["git", "worktree", "add", "--detach", str(baseline), args.baseline], cwd=ROOT, check=True,
                       capture_output=True)
        times["baseline"] = ([], [], [])
    try:
        for _ in range(args.repeats):
            for name in times:
                for kept, seconds in zip(times[name], _measure(ROOT if name == "now" else baseline,
                                                               args.nbgrader_only)):
                    kept.append(seconds)
    finally:
        if baseline:
            subprocess.run(["git", "worktree", "remove", "--force", str(baseline)], cwd=ROOT, capture_output=True)
    rows = []
    for name, (demo_times, nbgrader_times, standalone_times) in times.items():
        label = "" if name == "now" else f", the kit at {args.baseline}"
        rows += [median_row(f"`nbgrader autograde` (executes the notebooks, the hidden checks beside them){label}",
                            nbgrader_times, "{:.0f}", " s", "≤ 300 s (aim 180)")]
        if not args.nbgrader_only:
            rows.append(median_row(f"`python -m autograder` (hidden checks only){label}", standalone_times, "{:.0f}",
                                   " s", "—"))
    collected = times["now"][0][0]
    note = (f"Before the first run the notebooks' demonstrations were collected into the grader's cache in "
            f"{collected:.0f} s (once per machine; 0 s when they were there already); every autograde above "
            "ran with them in place.")
    command = (f"--repeats {args.repeats}" + (f" --baseline {args.baseline}" if args.baseline else "")
               + (" --nbgrader-only" if args.nbgrader_only else ""))
    body = "\n".join([
        machine_line(),
        "",
        f"Command: `make bench-grade` (`python -m benchmarks.bench_grading {command}`).",
        "",
        "| one submission, both notebooks | median | runs | target |",
        "|---|---|---|---|",
        *rows,
        "",
        note,
    ])
    write_section("Grading", body)
    print(body)


if __name__ == "__main__":
    main()
