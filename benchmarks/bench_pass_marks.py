"""The measurements behind the end-to-end pass marks of ``autograder/course/thresholds.py``.

    python -m benchmarks.bench_pass_marks [--seeds 0 1 2] [--problems 1 2 3] [--dagger-settings hard tilt]

Trains with the reference blanks exactly as the graded tasks do (flow matching for
``FM_HARD_TRAIN`` steps, BC with the notebook's budget, ``GRADER_THREADS`` torch threads), evaluates on the grading
courses (``EVAL_SEED``), and writes the "Pass marks" section of benchmarks/RESULTS.md:
the reference, and the failing alternatives a pass mark has to stay above (one Euler
step, which collapses to the mean, and BC on the hard course). For Problem 3 it runs the
grader's own DAgger loop (``autograder/grading/checks/dagger_hard.py``) with the reference and with
catalogue entries that must fail, into the section "Pass marks, Problem 3", and the same
in the tilt setting (``autograder/grading/checks/dagger_tilt.py``) into "Pass marks, Problem 3 (tilt)".
"""

from __future__ import annotations

import argparse
import statistics

import torch

from autograder.course import thresholds
from benchmarks.results import machine_line, reference_blanks, write_section
from flappy import evaluate, recipes


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--problems", type=int, nargs="+", default=[1, 2, 3], choices=[1, 2, 3])
    parser.add_argument("--dagger-settings", nargs="+", default=["hard", "tilt"], choices=["hard", "tilt"],
                        help="Problem 3's settings to measure")
    args = parser.parse_args()
    torch.set_num_threads(thresholds.GRADER_THREADS)  # as the grader computes
    if 3 in args.problems:
        from flappy.progress import silenced

        with silenced():  # the notebooks' own rollouts ask for bars
            if "hard" in args.dagger_settings:
                dagger_marks(args.seeds)
            if "tilt" in args.dagger_settings:
                tilt_marks(args.seeds)
    if not {1, 2} & set(args.problems):
        return
    p1, p2, _ = reference_blanks()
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
        return mark_row(label, rows[key], mark)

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


def mark_row(label: str, means, mark: str) -> str:
    """``| label | mean per seed... | median | pass mark |``."""
    values = " | ".join(f"{v:.0f}" for v in means)
    return f"| {label} | {values} | {statistics.median(means):.0f} | {mark} |"


def start_alone(config, seed: int, setting: str = "hard") -> float:
    """Mean length on the grading courses of the grader's learner trained on DAgger's start alone (``config``)."""
    from autograder.grading.checks.dagger_reference import GradersLearner, squared_error
    from flappy.settings import STATE_DIMS
    from flappy.training import train

    states, actions = recipes.start_of_dagger(progress=False, setting=setting)
    torch.manual_seed(seed)
    learner = GradersLearner(state_dim=STATE_DIMS[setting])
    train(learner, squared_error, states, actions, config, progress=False)
    return evaluate(learner, setting, 50, seed=thresholds.EVAL_SEED, progress=False).mean


def variant_means(names, config, seeds, setting: str = "hard") -> dict:
    """``{name: [mean per seed]}`` of the grader's DAgger loop with each catalogue entry's (or the reference's)
    dagger_iteration, and ``"start"``: the start alone; 0 where the check refused the data or the code raised."""
    import tempfile
    from pathlib import Path

    from autograder.course.bugs import ALL
    from autograder.grading.checks.dagger_hard import dagger_with
    from flappy.notebook_loader import load_notebook

    *_, p3 = reference_blanks()
    rows = {name: [] for name in (*names, "start")}
    with tempfile.TemporaryDirectory() as tmp:
        variants = {name: p3 if name == "reference" else load_notebook(ALL[name].write(Path(tmp) / name))
                    for name in names}
        for train_seed in seeds:
            for name, defs in variants.items():
                try:
                    rows[name].append(dagger_with(defs, config, train_seed)[0].mean)
                except (AssertionError, TypeError, ValueError) as refused:  # the check's refusal, or the code's error
                    print(f"{name}, seed {train_seed}: {refused}", flush=True)
                    rows[name].append(0.0)
            rows["start"].append(start_alone(config.train, train_seed, setting))
            print({k: v[-1] for k, v in rows.items()}, flush=True)
    return rows


def dagger_marks_section(title: str, seeds, described: str, rows: dict, lines) -> None:
    """Write the RESULTS section ``title`` of a DAgger pass mark: ``described`` says what ran, ``lines`` are
    ``(label, key of rows, mark)`` of its table."""
    body = "\n".join([
        machine_line(),
        "",
        f"Command: `make bench-marks` (`python -m benchmarks.bench_pass_marks --seeds {' '.join(map(str, seeds))}`). "
        + described,
        "",
        "| dagger_iteration of | " + " | ".join(f"training seed {s}" for s in seeds) + " | median | pass mark |",
        "|---|" + "---|" * (len(seeds) + 2),
        *(mark_row(label, rows[key], mark) for label, key, mark in lines),
    ])
    write_section(title, body)
    print(body)


def tilt_marks(seeds) -> None:
    """The grader's DAgger in the tilt setting with the reference and the entries that must fail, per seed."""
    config = recipes.TILT_DAGGER
    rows = variant_means(("reference", "labels_from_the_expert_path", "plain_bc", "labels_without_the_states",
                          "labels_from_the_learner", "beta_never_decays"), config, seeds, "tilt")
    dagger_marks_section("Pass marks, Problem 3 (tilt)", seeds, (
        f"The grader's DAgger in the tilt setting (its own learner reading 6 numbers, {config.iterations} iterations of "
        f"{config.episodes_per_iteration} episodes, beta {config.beta0} decaying by {config.beta_decay}, "
        f"{config.train.steps} training steps, from the balancing expert's first {recipes.DAGGER_START_PAIRS} pairs) "
        f"with each notebook's dagger_iteration; the last learner's mean episode length over the 50 grading courses "
        f"(evaluation seed {thresholds.EVAL_SEED}); 0 where the student's code raised."), rows, [
        ("the reference", "reference", f"test_dagger_tilt: ≥ {thresholds.DAGGER_TILT_MIN_MEAN:g}"),
        ("labels_from_the_expert_path (flies the expert, not the learner)", "labels_from_the_expert_path",
         "must fail"),
        ("plain_bc (never asks the expert)", "plain_bc", "must fail"),
        ("labels_without_the_states (the hard course's call alone)", "labels_without_the_states", "must fail"),
        ("labels_from_the_learner (the learner's own chunks)", "labels_from_the_learner", "must fail"),
        ("beta_never_decays (the expert keeps half of the queries)", "beta_never_decays", "either: Task 3 grades it"),
        (f"none: the start, {recipes.DAGGER_START_PAIRS} pairs, no iteration", "start", "must fail"),
    ])


def dagger_marks(seeds) -> None:
    """The grader's DAgger with the reference and with the labelling bugs, per training seed."""
    config = recipes.DAGGER
    rows = variant_means(("reference", "labels_from_the_learner", "random_expert_labels", "only_the_last_iteration"),
                         config, seeds)
    dagger_marks_section("Pass marks, Problem 3", seeds, (
        f"The grader's DAgger (its own learner, {config.iterations} iterations of {config.episodes_per_iteration} "
        f"episodes, beta {config.beta0} decaying by {config.beta_decay}, {config.train.steps} training steps, from the "
        f"upper-gap expert's first {recipes.DAGGER_START_PAIRS} pairs) with each notebook's dagger_iteration; the "
        f"last learner's mean episode length over the 50 grading courses (evaluation seed {thresholds.EVAL_SEED})."),
        rows, [
        ("the reference", "reference", f"test_dagger_hard: ≥ {thresholds.DAGGER_HARD_MIN_MEAN:g}"),
        ("labels_from_the_learner (the learner's own chunks)", "labels_from_the_learner", "must fail"),
        ("random_expert_labels (a random-gap labeller)", "random_expert_labels", "must fail"),
        ("only_the_last_iteration (no aggregation; 0 where the check refused its data, fewer pairs than it was "
         "given)", "only_the_last_iteration", "either: Task 2 grades it"),
        (f"none: the start, {recipes.DAGGER_START_PAIRS} pairs, no iteration", "start", "must fail"),
    ])

if __name__ == "__main__":
    main()
