"""Where covariate shift shows in this environment, and what DAgger does about it (Problem 3's setting).

    python -m benchmarks.bench_dagger [--seeds 0 1] [--setting hard|tilt|both] [--json]

With the reference blanks (Problem 1's BCPolicy and bc_loss, Problem 3's iteration) and
the course's settings (``flappy.recipes.DAGGER``), on the notebook's evaluation courses
(seed 0, 50 episodes): BC on the upper-gap expert's 100 demonstrations; BC on the first n
(state, chunk) pairs of that expert, for growing n, to find the smallest data that still
fly; DAgger from ``DAGGER_START_PAIRS`` pairs, each iteration's learner; and BC on as many
of the expert's own pairs as each DAgger learner had labels. Writes the "Problem 3"
section of benchmarks/RESULTS.md.

In the tilt setting (``--setting tilt``; ``flappy.env_tilt``), where errors compound: the
balancing expert; DAgger from as many of its pairs, each learner; BC on as many of the
expert's own pairs at each; BC on ``BC_MANY`` of them. Writes "Problem 3: the tilt setting";
``--json`` ends the output with one line of those figures (medians over the seeds).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace

import torch

from benchmarks.results import machine_line, reference_blanks, write_section
from flappy import BalancingExpert, Expert, evaluate, recipes
from flappy.dagger import as_many_pairs, first_steps, run_dagger
from flappy.demos import collect_demos
from flappy.progress import silenced
from flappy.training import train

SMALL_DATA = (150, 250, 350, 500, 1000)
BC_MANY = 10_000  # the tilt setting's "plenty of demonstrations": ten of the expert's episodes


def bc_on(p1, states, actions, config, seed: int, setting: str = "hard") -> float:
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        learner = recipes.dagger_learner(p1.BCPolicy, setting)()
    train(learner, p1.bc_loss, states, actions, replace(config, seed=seed), progress=False)
    return evaluate(learner, setting, n_episodes=50, seed=0, progress=False).mean


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--setting", choices=("hard", "tilt", "both"), default="both")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of the tilt setting's figures")
    args = parser.parse_args()
    torch.set_num_threads(1)
    p1, _, p3 = reference_blanks()
    if args.setting in ("hard", "both"):
        hard_setting(p1, p3, args.seeds)
    if args.setting in ("tilt", "both"):
        figures = tilt_setting(p1, p3, args.seeds)
        if args.json:
            print(json.dumps(figures), flush=True)


def hard_setting(p1, p3, seeds) -> None:
    args = argparse.Namespace(seeds=seeds)
    upper = collect_demos("hard", recipes.DEMO_EPISODES, recipes.DEMO_SEED, rule=recipes.DAGGER_RULE, progress=False)
    full, small, dagger, as_many, seconds = [], {n: [] for n in SMALL_DATA}, [], [], []
    with silenced():
        for seed in args.seeds:
            full.append(bc_on(p1, upper.states, upper.actions, recipes.BC_TRAIN, seed))
            for n in SMALL_DATA:
                small[n].append(bc_on(p1, *first_steps(upper, n), recipes.DAGGER.train, seed))
            config = replace(recipes.DAGGER, seed=seed, train=replace(recipes.DAGGER.train, seed=seed))
            start = time.perf_counter()
            _, history = run_dagger(p3.dagger_iteration, p1.BCPolicy, p1.bc_loss, *recipes.start_of_dagger(False),
                                    Expert(0, recipes.DAGGER_RULE), config, progress=False)
            seconds.append(time.perf_counter() - start)
            dagger.append([(h.labels, h.result.mean) for h in history])
            as_many.append([bc_on(p1, *first_steps(upper, h.labels), recipes.DAGGER.train, seed) for h in history])
            print(seed, full[-1], {n: v[-1] for n, v in small.items()}, dagger[-1], as_many[-1], flush=True)

    def cells(values):
        return " | ".join(f"{v:.0f}" for v in values) + f" | {statistics.median(values):.0f}"

    seeds = " | ".join(f"seed {s}" for s in args.seeds)
    lines = [machine_line(), "",
             f"Command: `make bench-dagger` (`python -m benchmarks.bench_dagger --seeds "
             f"{' '.join(map(str, args.seeds))}`). Mean episode length on the notebook's 50 evaluation courses (seed 0), "
             f"per training seed; BC's small-data rows and DAgger train for {recipes.DAGGER.train.steps} steps, BC on "
             f"100 episodes for {recipes.BC_TRAIN.steps}.", "",
             f"| BC on the upper-gap expert's | {seeds} | median |", "|---|" + "---|" * (len(args.seeds) + 1),
             f"| 100 episodes ({len(upper):,} pairs) | {cells(full)} |"]
    lines += [f"| first {n:,} pairs | {cells(small[n])} |" for n in SMALL_DATA]
    lines += ["", f"| DAgger from {recipes.DAGGER_START_PAIRS} pairs ({recipes.DAGGER.iterations} iterations of "
              f"{recipes.DAGGER.episodes_per_iteration} episodes) | " + " | ".join(
                  f"seed {s}: labels, DAgger, BC on as many" for s in args.seeds) + " |",
              "|---|" + "---|" * len(args.seeds)]
    for i in range(len(dagger[0])):
        row = " | ".join(f"{d[i][0]:,}, {d[i][1]:.0f}, {b[i]:.0f}" for d, b in zip(dagger, as_many))
        lines.append(f"| {'the start' if i == 0 else f'iteration {i}'} | {row} |")
    lines += ["", f"- One DAgger run (its {recipes.DAGGER.iterations + 1} trainings, rollouts and evaluations): median "
              f"{statistics.median(seconds):.0f} s ({', '.join(f'{s:.0f}' for s in seconds)})."]
    body = "\n".join(lines)
    write_section("Problem 3", body)
    print(body)


def tilt_setting(p1, p3, seeds) -> dict:
    """DAgger and BC in the tilt setting over ``seeds``; writes its section and returns the JSON line's figures."""
    config0 = recipes.TILT_DAGGER
    demos = recipes.dagger_demos("tilt", progress=False)
    expert = BalancingExpert(0)
    expert_mean = evaluate(expert, "tilt", n_episodes=50, seed=0, progress=False).mean
    learner = recipes.dagger_learner(p1.BCPolicy, "tilt")
    runs, as_many, many, seconds = [], [], [], []
    with silenced():
        for seed in seeds:
            config = config0.with_seed(seed)
            start = time.perf_counter()
            _, history = run_dagger(p3.dagger_iteration, learner, p1.bc_loss,
                                    *recipes.start_of_dagger(False, "tilt"), expert, config, progress=False)
            seconds.append(time.perf_counter() - start)
            runs.append([(h.labels, h.result.mean) for h in history])
            bc = as_many_pairs(history, demos, learner, p1.bc_loss, config, progress=False)
            as_many.append([bc[h.labels].mean for h in history])
            many.append(bc_on(p1, *first_steps(demos, BC_MANY), config.train, seed, "tilt"))
            print(seed, runs[-1], as_many[-1], many[-1], flush=True)
    labels = [statistics.median(r[i][0] for r in runs) for i in range(len(runs[0]))]
    figures = {
        "setting": "tilt",
        "expert": expert_mean,
        "labels": [int(v) for v in labels],
        "dagger": [statistics.median(r[i][1] for r in runs) for i in range(len(labels))],
        "bc_as_many": [statistics.median(b[i] for b in as_many) for i in range(len(labels))],
        "bc_10000": statistics.median(many),
    }
    seed_cells = " | ".join(f"seed {s}: labels, DAgger, BC on as many" for s in seeds)
    lines = [machine_line(), "",
             f"Command: `python -m benchmarks.bench_dagger --setting tilt --seeds {' '.join(map(str, seeds))} --json`. "
             f"Mean episode length on the tilt setting's 50 evaluation courses (seed 0), per training seed; every "
             f"learner trains for {config0.train.steps} steps. The balancing expert flies {expert_mean:.0f}.", "",
             f"| DAgger from {recipes.DAGGER_START_PAIRS} pairs ({config0.iterations} iterations of "
             f"{config0.episodes_per_iteration} episodes) | {seed_cells} | median: labels, DAgger, BC on as many |",
             "|---|" + "---|" * (len(seeds) + 1)]
    for i in range(len(labels)):
        row = " | ".join(f"{r[i][0]:,}, {r[i][1]:.0f}, {b[i]:.0f}" for r, b in zip(runs, as_many))
        median = f"{figures['labels'][i]:,}, {figures['dagger'][i]:.0f}, {figures['bc_as_many'][i]:.0f}"
        lines.append(f"| {'the start' if i == 0 else f'iteration {i}'} | {row} | {median} |")
    after = range(1, len(labels))
    targets = [("the expert ≥ 990", figures["expert"] >= 990), ("DAgger's last ≥ 950", figures["dagger"][-1] >= 950),
               ("BC on as many ≤ 300 after the start", all(figures["bc_as_many"][i] <= 300 for i in after)),
               (f"BC on {BC_MANY:,} ≤ 500", figures["bc_10000"] <= 500),
               ("DAgger above BC on as many after the start",
                all(figures["dagger"][i] > figures["bc_as_many"][i] for i in after))]
    lines += ["", "- The setting's targets (medians): " + "; ".join(
        f"{what}: {'met' if met else 'MISSED'}" for what, met in targets) + "."]
    lines += [f"- BC on {BC_MANY:,} of the balancing expert's pairs: median {figures['bc_10000']:.0f} "
              f"({', '.join(f'{v:.0f}' for v in many)}).",
              f"- One DAgger run: median {statistics.median(seconds):.0f} s ({', '.join(f'{s:.0f}' for s in seconds)}).",
              "", "```json", json.dumps(figures), "```"]
    body = "\n".join(lines)
    write_section("Problem 3: the tilt setting", body)
    print(body)
    return figures


if __name__ == "__main__":
    main()
