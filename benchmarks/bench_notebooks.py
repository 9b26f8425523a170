"""How long each notebook takes top to bottom: the answer key, and a student's Run All of the right answers.

    python -m benchmarks.bench_notebooks [--only p2_flow_matching.ipynb ...]

Executes the instructor notebooks of ``source/`` with nbclient (as ``make solutions`` does, but
keeps nothing: ``solutions/`` is not touched; their hidden checks train the grader's policies
too), then the release notebooks with the reference answers filled in (what a student who got
every task right runs), each with no demonstrations cached, so that the figure is a first Run All's. The notebooks compute with ``flappy.threads.COURSE_THREADS``. Writes the
"Notebooks" section of benchmarks/RESULTS.md with ``make bench``'s training step measured right
before, to set the figures beside another machine's.
"""

from __future__ import annotations

import argparse
import os
from datetime import date
import shutil
import tempfile
from pathlib import Path

from autograder.course.paths import ASSIGNMENT, NOTEBOOKS, ROOT, tool_env
from autograder.course.upkeep import fill_reference_answers, run_top_to_bottom
from benchmarks.bench_demo import training_step
from benchmarks.results import machine_line, section_lines, write_section


def run_all(folder: Path, name: str, cache: str) -> float:
    """Wall seconds of notebook ``name`` of ``folder`` executed top to bottom; raises if a cell fails."""
    _, seconds, failed = run_top_to_bottom(folder / name, 900, tool_env(FLAPPY_CACHE_DIR=cache))
    if failed:
        raise SystemExit(f"{name} raised:\n" + "\n".join(failed))
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--only", nargs="+", choices=NOTEBOOKS, default=list(NOTEBOOKS))
    args = parser.parse_args()
    step = training_step()
    answered = Path(tempfile.mkdtemp(prefix="bench-notebooks-release-"))
    for name in NOTEBOOKS:  # all three: P2 and P3 read Problem 1's answers from the notebook beside them
        shutil.copy(ROOT / "release" / ASSIGNMENT / name, answered / name)
        fill_reference_answers(answered / name)
    # A notebook not measured this time keeps its row of an earlier run, which says when and at which step.
    rows = {line.split("`")[1]: line for line in section_lines("Notebooks")
            if line.startswith("| `") and line.count("|") == 5}
    for name in args.only:
        key = run_all(ROOT / "source" / ASSIGNMENT, name, tempfile.mkdtemp(prefix="bench-notebooks-cache-"))
        student = run_all(answered, name, tempfile.mkdtemp(prefix="bench-notebooks-cache-"))
        rows[name] = (f"| `{name}` | {key:.0f} s ({key / 60:.1f} min) | {student:.0f} s ({student / 60:.1f} min) | "
                      f"{date.today().isoformat()}, {step} |")
        print(rows[name], flush=True)
    body = "\n".join([
        machine_line(),
        "",
        "Command: `python -m benchmarks.bench_notebooks [--only NOTEBOOK...]` (top to bottom with nbclient: "
        "the answer key of `source/`, then the release notebook with the reference answers filled in; one torch "
        f"thread, no demonstrations cached; {os.cpu_count()} cores, nothing else running). Each row says when it "
        "was measured and `make bench`'s training step right before.",
        "",
        "| notebook | the answer key (its hidden checks run too) | the release with the reference answers (a student's "
        "Run All) | measured, `make bench` step |",
        "|---|---|---|---|",
        *(rows[name] for name in NOTEBOOKS if name in rows),
    ])
    write_section("Notebooks", body)


if __name__ == "__main__":
    main()
