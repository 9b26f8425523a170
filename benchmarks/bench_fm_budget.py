"""How much training flow matching needs on the hard course: quality against compute, config by config.

    python -m benchmarks.bench_fm_budget --config '{"steps": 600, "batch_size": 256, "lr": 3e-3}' [--seeds 0 1 2]
        [--threads 1] [--down-dims 16 32 64] [--double-copies K --near D] [--label NAME]

Trains P2's policy with the reference blanks and ``FM_TRAIN`` changed by ``--config`` (any
:class:`flappy.training.TrainConfig` field) and, optionally, another width of the U-Net;
evaluates it on the notebook's 50 courses (seed 0) and the grader's (seed 1), with 20 Euler
steps and with 1. ``--double-copies K`` trains on the demonstrations with K extra copies of
each pair whose next pipe is a double one at most ``--near`` away (the first observation),
where the policy must pick a gap; it adds one row per config to the "Flow matching's training budget"
section of benchmarks/RESULTS.md, beside this machine's training step (``make bench``'s
figure is the one to compare machines by). The row ends in one JSON line on stdout.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import time
from dataclasses import replace

SECTION = "Flow matching's training budget"
HEAD = ("| config | threads | train CPU s (median) | notebook courses, 20 steps | grader's courses, 20 steps | "
        "1 Euler step | label |\n|---|---|---|---|---|---|---|")


def emphasised(states, actions, copies: int, near: float):
    """The pairs ``(N, 4), (N, 20)`` with ``copies`` more of each one approaching a double pipe within ``near``."""
    import numpy as np

    chosen = (np.abs(states[:, 1] - states[:, 2]) > 1e-6) & (states[:, 0] < near)
    return (np.concatenate([states] + [states[chosen]] * copies),
            np.concatenate([actions] + [actions[chosen]] * copies))


def run(config: dict, seeds: list[int], threads: int, down_dims: tuple[int, ...] | None,
        copies: int = 0, near: float = 0.4) -> list[dict]:
    import torch

    from benchmarks.results import reference_blanks
    from flappy import evaluate, recipes
    from flappy.demos import collect_demos
    from flappy.training import train

    torch.set_num_threads(threads)
    _, p2, _ = reference_blanks()
    demos = collect_demos("hard", recipes.DEMO_EPISODES, recipes.DEMO_SEED, progress=False)
    train_config = replace(recipes.FM_TRAIN, **config)
    states, actions = emphasised(demos.states, demos.actions, copies, near)
    rows = []
    for seed in seeds:
        policy = recipes.make_flow_policy(p2, seed)
        if down_dims:
            from flappy.physics import ACTION_CHUNK
            from flappy.policies import DEFAULT_BLOCKS_PER_STAGE
            from flappy.unet import TemporalNoisePredictor

            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                policy.model = TemporalNoisePredictor(ACTION_CHUNK, 4, down_dims,
                                                      blocks_per_stage=DEFAULT_BLOCKS_PER_STAGE)
        cpu = time.process_time()
        train(policy, p2.flow_matching_loss, states, actions, replace(train_config, seed=seed), progress=False)
        cpu = time.process_time() - cpu
        notebook = evaluate(policy, "hard", 50, seed=0, progress=False).mean
        grader = evaluate(policy, "hard", 50, seed=1, progress=False).mean
        policy.schedule.num_steps = 1
        one = evaluate(policy, "hard", 50, seed=0, progress=False).mean
        rows.append({"seed": seed, "train_cpu": cpu, "notebook": notebook, "grader": grader, "one_step": one})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> None:
    from benchmarks.results import RESULTS, machine_line, write_section

    parser = argparse.ArgumentParser()
    parser.add_argument("--config", default="{}", help="TrainConfig fields that differ from FM_TRAIN, as JSON")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--down-dims", type=int, nargs="+", default=None)
    parser.add_argument("--double-copies", type=int, default=0)
    parser.add_argument("--near", type=float, default=0.4)
    parser.add_argument("--label", default="")
    args = parser.parse_args()
    config = json.loads(args.config)
    rows = run(config, args.seeds, args.threads, tuple(args.down_dims) if args.down_dims else None,
               args.double_copies, args.near)

    def each(key, fmt="{:.0f}"):
        values = [r[key] for r in rows]
        return f"{fmt.format(statistics.median(values))} ({', '.join(fmt.format(v) for v in values)})"

    shown = json.dumps({**config, **({"down_dims": args.down_dims} if args.down_dims else {}),
                        **({"double_copies": args.double_copies, "near": args.near} if args.double_copies else {})})
    row = (f"| `{shown}` | {args.threads} | {each('train_cpu')} | {each('notebook')} | {each('grader')} | "
           f"{each('one_step')} | {args.label} |")
    old = RESULTS.read_text() if RESULTS.exists() else ""
    found = re.search(rf"^## {re.escape(SECTION)}\n(.*?)(?=^## |\Z)", old, re.S | re.M)
    kept = [line for line in (found.group(1).splitlines() if found else []) if line.startswith("| `")]
    intro = (f"{machine_line()}\n\nCommand: `python -m benchmarks.bench_fm_budget --config JSON` (one row per "
             "run, appended; `FM_TRAIN` with the fields shown changed). Mean episode length over 50 hard courses, "
             "median over the training seeds and each seed in brackets; train CPU is the training's own process "
             "time. For scale: today's `FM_TRAIN` (2000 steps of 256) flies a median of 968 on the notebook's "
             "courses (\"Policies\") and 995 on the grader's (\"Pass marks\"); the machine's training step is "
             "`make bench`'s (\"Environment\").")
    write_section(SECTION, intro + "\n\n" + HEAD + "\n" + "\n".join(kept + [row]))
    print(json.dumps({"config": shown, "threads": args.threads, "rows": rows}))


if __name__ == "__main__":
    main()
