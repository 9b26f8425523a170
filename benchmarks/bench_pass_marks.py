"""The measurements behind the end-to-end pass marks of ``autograder/thresholds.py``.

    python -m benchmarks.bench_pass_marks [--seeds 0 1 2]

Trains with the reference blanks exactly as the graded tasks do (flow matching for
``FM_HARD_TRAIN`` steps, BC with the notebook's budget, ``GRADER_THREADS`` torch threads), evaluates on the grading
courses (``EVAL_SEED``), and writes the "Pass marks" section of benchmarks/RESULTS.md:
the reference, and the failing alternatives a pass mark has to stay above (one Euler
step, which collapses to the mean, and BC on the hard course).
"""

from __future__ import annotations

import argparse
import statistics

import torch

from autograder import thresholds
from benchmarks.results import machine_line, reference_blanks, write_section
from flappy import evaluate, recipes


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    torch.set_num_threads(thresholds.GRADER_THREADS)  # as the grader computes
    p1, p2 = reference_blanks()
    seed = thresholds.EVAL_SEED
    rows = {"fm": [], "fm1": [], "bc_hard": [], "bc_easy": []}
    for train_seed in args.seeds:
        policy, _ = recipes.train_flow(p2, "hard", train_seed, config=thresholds.FM_HARD_TRAIN, progress=False)
        rows["fm"].append(evaluate(policy, "hard", 50, seed=seed, progress=False).mean)
        policy.schedule.num_steps = 1
        rows["fm1"].append(evaluate(policy, "hard", 50, seed=seed, progress=False).mean)
        for mode in ("hard", "easy"):
            bc, _ = recipes.train_bc(p1, mode, train_seed, progress=False)
            rows[f"bc_{mode}"].append(evaluate(bc, mode, 50, seed=seed, progress=False).mean)
        print({k: v[-1] for k, v in rows.items()}, flush=True)

    def line(label, key, mark):
        values = " | ".join(f"{v:.0f}" for v in rows[key])
        return f"| {label} | {values} | {statistics.median(rows[key]):.0f} | {mark} |"

    body = "\n".join([
        machine_line(),
        "",
        f"Command: `make bench-marks` (`python -m benchmarks.bench_pass_marks --seeds {' '.join(map(str, args.seeds))}`). "
        f"Mean episode length over the 50 grading courses (evaluation seed {seed}); grading itself trains with "
        f"seed {thresholds.TRAIN_SEED}.",
        "",
        "| policy | " + " | ".join(f"training seed {s}" for s in args.seeds) + " | median | pass mark |",
        "|---|" + "---|" * (len(args.seeds) + 2),
        line(f"flow matching, hard, {thresholds.FM_HARD_TRAIN.steps} training steps, 20 Euler steps", "fm",
             f"test_fm_hard: ≥ {thresholds.FM_HARD_MIN_MEAN:g}"),
        line("the same networks, 1 Euler step", "fm1", "must fail"),
        line("BC, hard", "bc_hard", "must fail"),
        line("BC, easy", "bc_easy", f"test_bc_easy: ≥ {thresholds.BC_EASY_MIN_MEAN:g}"),
    ])
    write_section("Pass marks", body)
    print(body)


if __name__ == "__main__":
    main()
