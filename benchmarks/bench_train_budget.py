"""How short BC's and DAgger's trainings can be: quality against training steps, over seeds.

    python -m benchmarks.bench_train_budget [--bc-steps 1000 2000 4000] [--dagger-steps 500 1500] [--seeds 0 1 2]

BC (the reference blanks of P1) on the easy course, the hard one and the upper-gap expert's hard
demonstrations, evaluated on the notebook's 50 courses (seed 0) and the grader's (seed 1); DAgger as
the grader runs it (its own learner, the reference ``dagger_iteration``), and the learner of DAgger's
start alone (which must fail), on the grader's courses. Mean episode lengths, median over the seeds and
each seed in brackets, with the training's own CPU seconds. Writes the "BC and DAgger's training
budget" section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace

SECTION = "BC and DAgger's training budget"


def _cell(values, fmt="{:.0f}") -> str:
    return f"{fmt.format(statistics.median(values))} ({', '.join(fmt.format(v) for v in values)})"


def bc_rows(steps_list, seeds, choice_weight: int = 1) -> list[str]:
    from benchmarks.results import reference_blanks
    from flappy import evaluate, recipes
    from flappy.demos import collect_demos

    p1, _, _ = reference_blanks()
    kinds = {"easy": ("easy", "random"), "hard": ("hard", "random"), "hard, upper-gap expert": ("hard", "upper")}
    if choice_weight > 1:  # flow matching's weighting, for BC: does it change BC's answer at a double pipe?
        kinds = {f"hard, the pairs at a double pipe {choice_weight}x as often": ("hard", "random")}
    sets = {name: collect_demos(mode, recipes.DEMO_EPISODES, recipes.DEMO_SEED, rule=rule, progress=False)
            for name, (mode, rule) in kinds.items()}
    rows = []
    for steps in steps_list:
        config = replace(recipes.BC_TRAIN, steps=steps, choice_weight=choice_weight)
        for name, demos in sets.items():
            notebook, grader, cpu = [], [], []
            for seed in seeds:
                started = time.process_time()
                policy, _ = recipes.train_bc(p1, demos.mode, seed, config=config, progress=False, demos=demos)
                cpu.append(time.process_time() - started)
                notebook.append(evaluate(policy, demos.mode, 50, seed=0, progress=False).mean)
                grader.append(evaluate(policy, demos.mode, 50, seed=1, progress=False).mean)
            rows.append(f"| BC, {name} | {steps} | {_cell(cpu, '{:.1f}')} | {_cell(notebook)} | {_cell(grader)} |")
            print(rows[-1], flush=True)
    return rows


def dagger_rows(steps_list, seeds) -> list[str]:
    from autograder.grading.checks.dagger_hard import dagger_with
    from benchmarks.bench_pass_marks import start_alone
    from benchmarks.results import reference_blanks
    from flappy import recipes
    from flappy.progress import silenced

    *_, p3 = reference_blanks()
    rows = []
    for steps in steps_list:
        config = replace(recipes.DAGGER, train=replace(recipes.DAGGER_TRAIN, steps=steps))
        loop, start, cpu = [], [], []
        for seed in seeds:
            started = time.process_time()
            with silenced():
                loop.append(dagger_with(p3, config, seed)[0].mean)
            cpu.append(time.process_time() - started)
            start.append(start_alone(config.train, seed))
        rows.append(f"| DAgger, the grader's loop (every training) | {steps} | {_cell(cpu, '{:.1f}')} (the loop) | — | "
                    f"{_cell(loop)} |")
        rows.append(f"| DAgger's start alone ({recipes.DAGGER_START_PAIRS} pairs): must fail | {steps} | — | — | "
                    f"{_cell(start)} |")
        print(*rows[-2:], sep="\n", flush=True)
    return rows


def _key(row: str) -> tuple[str, str]:
    return tuple(cell.strip() for cell in row.strip("|").split("|")[:2])


def _merged(rows: list[str]) -> list[str]:
    """The section's earlier rows, each replaced by this run's row of the same policy and steps, then the new ones."""
    from benchmarks.results import section_lines

    kept = [line for line in section_lines(SECTION)
            if line.startswith("| ") and not line.startswith("| policy") and not line.startswith("|---")]
    fresh = {_key(row): row for row in rows}
    merged = [fresh.pop(_key(line), line) for line in kept]
    return merged + [row for row in rows if _key(row) in fresh]


def main() -> None:
    import torch

    from autograder.course import thresholds
    from benchmarks.results import machine_line, write_section

    parser = argparse.ArgumentParser()
    parser.add_argument("--bc-steps", type=int, nargs="*", default=[1000, 2000, 4000])
    parser.add_argument("--dagger-steps", type=int, nargs="*", default=[500, 1500])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--bc-choice-weight", type=int, default=1,
                        help="BC on hard only, with flow matching's weighting of the pairs at a double pipe")
    args = parser.parse_args()
    torch.set_num_threads(thresholds.GRADER_THREADS)
    rows = bc_rows(args.bc_steps, args.seeds, args.bc_choice_weight) + dagger_rows(args.dagger_steps, args.seeds)
    rows = _merged(rows)
    body = "\n".join([
        machine_line(),
        "",
        f"Command: `python -m benchmarks.bench_train_budget --seeds {' '.join(map(str, args.seeds))}`. Mean episode "
        "length over 50 courses, median over the training seeds and each seed in brackets; CPU is the training's "
        "own process time (for DAgger, the whole loop: its trainings, rollouts and labels).",
        "",
        "| policy | training steps | CPU s | notebook courses | grader's courses |",
        "|---|---|---|---|---|",
        *rows,
    ])
    write_section(SECTION, body)


if __name__ == "__main__":
    main()
