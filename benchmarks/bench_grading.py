"""One student's nbgrader round against the standalone grader: wall time and the machine's CPU time.

    python -m benchmarks.bench_grading [--repeats 1] [--baseline REV]

Measures, on the reference submission (both notebooks): one student's whole round
(a fresh course, the hand-in, ``nbgrader autograde``, ``generate_feedback`` and
``export``), and the standalone grader (``python -m autograder``) on the same
notebooks; for each its wall time and the CPU time the whole machine spent busy
meanwhile (a sandbox's processes end killed, and a killed process's CPU time reaches
no parent's resource usage). Writes the "Grading" section of benchmarks/RESULTS.md.
With ``--baseline REV`` the kit as it was at git revision REV is measured the same
way, in a temporary worktree, each repeat beside the current kit's, so that the two
are compared on one machine at one time. Run it on an otherwise idle machine: the
CPU time is machine-wide.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.results import machine_line, median_row, write_section

# Run in the kit whose grading is timed (this one, or a baseline's worktree): prints one JSON line.
# The demonstrations the notebooks collect are put in the flappy cache first, timed apart: a grading
# machine collects them once, so the figure of interest is a round with them in place. The caches of the
# kit's tests are off: every grading trains, flies and checks afresh, and every course is generated.
MEASURE = """
import json, os, subprocess, sys, tempfile, time
from pathlib import Path
for variable in ("AUTOGRADER_TRAIN_CACHE", "AUTOGRADER_REPORT_CACHE", "AUTOGRADER_COURSE_CACHE"):
    os.environ.pop(variable, None)
try:
    from autograder.classroom.class_round import autograde, hand_in, make_course, nbgrader
    from autograder.course.paths import P1_NOTEBOOK as P1, P2_NOTEBOOK as P2, SOURCE_DIR as SOURCE
except ModuleNotFoundError:  # a kit from before autograder/ held packages (such as --baseline 5a02950)
    from autograder.classroom import autograde, hand_in, make_course, nbgrader
    from autograder.repo import P1_NOTEBOOK as P1, P2_NOTEBOOK as P2, SOURCE_DIR as SOURCE
from flappy.demos import collect_demos

def busy():
    fields = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    return (sum(fields[:8]) - fields[3] - fields[4]) / os.sysconf("SC_CLK_TCK")

start = time.perf_counter()
for mode, n, seed, rule in [("easy", 100, 0, "random"), ("hard", 100, 0, "random"), ("hard", 300, 0, "random"),
                            ("hard", 1000, 0, "random"), ("hard", 100, 0, "upper")]:
    collect_demos(mode, n, seed, rule, progress=False)
times = {"demos": time.perf_counter() - start}
with tempfile.TemporaryDirectory() as tmp:
    course = Path(tmp) / "course"
    start, cpu = time.perf_counter(), busy()
    make_course(course)
    hand_in(course, "ada", {P1: SOURCE / P1, P2: SOURCE / P2})
    setup = time.perf_counter()
    attention = autograde(course, ["ada"])
    graded = time.perf_counter()
    nbgrader(course, "generate_feedback", "hw1", "--force")
    nbgrader(course, "export", "--to", str(course / "grades.csv"))
    times.update(round_wall=time.perf_counter() - start, round_cpu=busy() - cpu, autograde_wall=graded - setup,
                 overhead_wall=(setup - start) + (time.perf_counter() - graded))
    if attention["ada"]:  # timed all the same, and said: a kit whose cells time out is slow, not unmeasurable
        print("autograde of the reference needed attention:", "; ".join(attention["ada"]), file=sys.stderr)
start, cpu = time.perf_counter(), busy()
subprocess.run([sys.executable, "-m", "autograder", str(SOURCE / P1), str(SOURCE / P2)], check=True,
               capture_output=True)
times.update(standalone_wall=time.perf_counter() - start, standalone_cpu=busy() - cpu)
print(json.dumps(times))
"""


def _measure(kit: Path) -> dict:
    """Seconds for the reference graded by ``kit``: the keys of MEASURE's JSON line."""
    from autograder.course.paths import tool_env

    env = tool_env()
    env["PYTHONPATH"] = f"{kit}:{env['PYTHONPATH']}"
    env.pop("AUTOGRADER_TRAIN_CACHE", None)
    done = subprocess.run([sys.executable, "-c", MEASURE], cwd=kit, env=env, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"grading with the kit at {kit} failed: {done.stderr[-2000:]}")
    if done.stderr.strip():
        print(f"the kit at {kit}: {done.stderr.strip()[-1000:]}", file=sys.stderr)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    import statistics

    from autograder.course.paths import ROOT

    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--baseline", help="a git revision to measure beside this kit")
    args = parser.parse_args()
    runs: dict[str, list[dict]] = {"now": []}
    baseline = None
    if args.baseline:
        baseline = Path(tempfile.mkdtemp(prefix="baseline-"))
        subprocess.run(["git", "worktree", "add", "--detach", str(baseline), args.baseline], cwd=ROOT, check=True,
                       capture_output=True)
        runs["baseline"] = []
    try:
        for _ in range(args.repeats):
            for name in runs:
                runs[name].append(_measure(ROOT if name == "now" else baseline))
                print(name, runs[name][-1], flush=True)
    finally:
        if baseline:
            subprocess.run(["git", "worktree", "remove", "--force", str(baseline)], cwd=ROOT, capture_output=True)

    def median(name, key):
        return statistics.median(run[key] for run in runs[name])

    rows = []
    for name in runs:
        label = "this kit" if name == "now" else f"the kit at {args.baseline}"
        values = {key: [run[key] for run in runs[name]] for key in runs[name][0]}
        rows += [
            median_row(f"{label}: one student's round (course, autograde, feedback, export), wall",
                       values["round_wall"], "{:.0f}", " s"),
            median_row(f"{label}: one student's round, the machine's CPU", values["round_cpu"], "{:.0f}", " s"),
            median_row(f"{label}: `python -m autograder` on the same notebooks, wall", values["standalone_wall"],
                       "{:.0f}", " s"),
            median_row(f"{label}: `python -m autograder`, the machine's CPU", values["standalone_cpu"], "{:.0f}",
                       " s"),
        ]
    ratios = []
    for name in runs:
        label = "this kit" if name == "now" else f"the kit at {args.baseline}"
        cpu = median(name, "round_cpu") / median(name, "standalone_cpu")
        wall = median(name, "round_wall") - median(name, "standalone_wall")
        ratios.append(f"- {label}: the round's CPU is {cpu:.2f}× the standalone grader's (target ≤ 1.25); its wall "
                      f"time is the standalone's {wall:+.0f} s, of which the round's own steps (course, hand-in, "
                      f"feedback, export) took {median(name, 'overhead_wall'):.0f} s")
    if baseline:
        ratios.append(f"- one round's CPU, this kit against the kit at {args.baseline}: "
                      f"{median('now', 'round_cpu') / median('baseline', 'round_cpu'):.2f}×")
    note = (f"Before the first run the notebooks' demonstrations were collected into the cache in "
            f"{runs['now'][0]['demos']:.0f} s (once per machine; 0 s when they were there already); every run "
            "above had them in place. The CPU time is the whole machine's busy time while the step ran.")
    command = f"--repeats {args.repeats}" + (f" --baseline {args.baseline}" if args.baseline else "")
    body = "\n".join([
        machine_line(),
        "",
        f"Command: `make bench-grade` (`python -m benchmarks.bench_grading {command}`), on the reference "
        "submission (both notebooks), with the course's `nbgrader_config.py` as it is in each kit.",
        "",
        "| one submission, both notebooks | median | runs |",
        "|---|---|---|",
        *rows,
        "",
        *ratios,
        "",
        note,
    ])
    write_section("Grading", body)
    print(body)


if __name__ == "__main__":
    main()
