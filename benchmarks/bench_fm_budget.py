"""How much training flow matching needs on the hard course: quality against compute, config by config.

    python -m benchmarks.bench_fm_budget --config '{"steps": 600, "lr": 3e-3, "choice_weight": 8}' [--seeds 0 1 2]
        [--threads 1] [--down-dims 16 32 64] [--plain] [--label NAME]

Trains P2's policy with the reference blanks and ``FM_TRAIN`` changed by ``--config`` (any
:class:`flappy.training.TrainConfig` field) and, optionally, another width of the U-Net or, with
``--plain``, without the network's preconditioning; evaluates it on the notebook's 50 courses
(seed 0) and the grader's (seed 1), with 20 Euler steps and with 1. It adds one row per config to
the "Flow matching's training budget" section of benchmarks/RESULTS.md, beside this machine's
training step (``make bench``'s figure is the one to compare machines by). The row ends in one
JSON line on stdout.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace

SECTION = "Flow matching's training budget"
HEAD = ("| config | threads | train CPU s (median) | notebook courses, 20 steps | grader's courses, 20 steps | "
        "1 Euler step | label |\n|---|---|---|---|---|---|---|")


def run(config: dict, seeds: list[int], threads: int, down_dims: tuple[int, ...] | None,
        plain: bool = False) -> list[dict]:
    import torch

    from benchmarks.results import reference_blanks
    from flappy import evaluate, recipes
    from flappy.demos import collect_demos
    from flappy.training import train

    torch.set_num_threads(threads)
    _, p2, _ = reference_blanks()
    demos = collect_demos("hard", recipes.DEMO_EPISODES, recipes.DEMO_SEED, progress=False)
    train_config = replace(recipes.FM_TRAIN, **config)
    rows = []
    for seed in seeds:
        policy = recipes.make_flow_policy(p2, seed)
        if down_dims or plain:
            from flappy import policies
            from flappy.physics import ACTION_CHUNK
            from flappy.unet import TemporalNoisePredictor

            statistics_ = {} if plain else {"chunk_mean": policies.CHUNK_MEAN, "chunk_std": policies.CHUNK_STD}
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                policy.model = TemporalNoisePredictor(ACTION_CHUNK, 4, down_dims or policies.DEFAULT_DOWN_DIMS,
                                                      blocks_per_stage=policies.DEFAULT_BLOCKS_PER_STAGE,
                                                      **statistics_)
        cpu = time.process_time()
        train(policy, p2.flow_matching_loss, demos.states, demos.actions, replace(train_config, seed=seed),
              progress=False)
        cpu = time.process_time() - cpu
        notebook = evaluate(policy, "hard", 50, seed=0, progress=False).mean
        grader = evaluate(policy, "hard", 50, seed=1, progress=False).mean
        policy.schedule.num_steps = 1
        one = evaluate(policy, "hard", 50, seed=0, progress=False).mean
        rows.append({"seed": seed, "train_cpu": cpu, "notebook": notebook, "grader": grader, "one_step": one})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> None:
    from benchmarks.results import machine_line, section_lines, write_section

    parser = argparse.ArgumentParser()
    parser.add_argument("--config", default="{}", help="TrainConfig fields that differ from FM_TRAIN, as JSON")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--down-dims", type=int, nargs="+", default=None)
    parser.add_argument("--plain", action="store_true", help="the network without its preconditioning")
    parser.add_argument("--label", default="")
    args = parser.parse_args()
    config = json.loads(args.config)
    rows = run(config, args.seeds, args.threads, tuple(args.down_dims) if args.down_dims else None, args.plain)

    def each(key, fmt="{:.0f}"):
        values = [r[key] for r in rows]
        return f"{fmt.format(statistics.median(values))} ({', '.join(fmt.format(v) for v in values)})"

    shown = json.dumps({**config, **({"down_dims": args.down_dims} if args.down_dims else {}),
                        **({"plain": True} if args.plain else {})})
    row = (f"| `{shown}` | {args.threads} | {each('train_cpu')} | {each('notebook')} | {each('grader')} | "
           f"{each('one_step')} | {args.label} |")
    kept = [line for line in section_lines(SECTION) if line.startswith("| `")]
    intro = (f"{machine_line()}\n\nCommand: `python -m benchmarks.bench_fm_budget --config JSON` (one row per "
             "run, appended). Mean episode length over 50 hard courses, median over the training seeds and each "
             "seed in brackets; train CPU is the training's own process time; the machine's training step is "
             "`make bench`'s (\"Environment\"). A row's config is the fields it changed from the `FM_TRAIN` of "
             "its day. The rows down to the one marked *adopted* changed the earlier recipe (2000 steps of 256 at "
             "lr 2e-3, warm-up 100, a weight average of decay 0.995, the network without its preconditioning, "
             "which flew 968 on the notebook's courses and 995 on the grader's): there `double_copies: K` is "
             "today's `choice_weight: K + 1` and `precondition: [0.5, 0.14]` today's network. The adopted row is "
             "today's `FM_TRAIN`; the rows after it change today's.")
    write_section(SECTION, intro + "\n\n" + HEAD + "\n" + "\n".join(kept + [row]))
    print(json.dumps({"config": shown, "threads": args.threads, "rows": rows}))


if __name__ == "__main__":
    main()
