"""Command line: run a method on a mode, print mean ± std, write ``results/<method>_<env>.txt``.

    python -m flappy --method expert --env hard --episodes 50
    python -m flappy --method bc --env easy
    python -m flappy --method bc_flow --env hard --notebook hw1/p2_flow_matching.ipynb --json
    python -m flappy --method dagger --env hard --notebook hw1/p3_dagger.ipynb
    python -m flappy --method dagger --env tilt --notebook hw1/p3_dagger.ipynb

``bc``, ``bc_flow`` and ``dagger`` collect demonstrations, train and evaluate with the
blanks of *your* notebook: Problem 1's for ``bc``, Problem 2's for ``bc_flow``, Problem
3's for ``dagger`` (whose learner is Problem 1's ``BCPolicy`` and ``bc_loss``, from the
P1 notebook beside it). ``--notebook``
names it; without it the notebook is looked for by its name in the working folder and
the folders just below it. ``--env tilt`` is Problem 3's tilting bird (its expert is the
balancing one; ``bc`` and ``dagger`` fly it with a ``BCPolicy`` of six inputs; ``bc_flow`` does not).

With ``--json`` the last line printed is one JSON object with the keys
``method, env, episodes, seed, mean, std, lengths``. torch computes with the notebooks'
thread count (:mod:`flappy.threads`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flappy.files import atomic_open
from flappy.settings import SETTINGS

METHODS = ("expert", "bc", "bc_flow", "dagger")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m flappy", description=__doc__.splitlines()[0])
    parser.add_argument("--method", choices=METHODS, default="expert", help="which policy to run")
    parser.add_argument("--env", choices=SETTINGS, default="hard", help="course mode, or Problem 3's tilt setting")
    parser.add_argument("--episodes", type=_positive, default=50, help="evaluation episodes (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="seed of training (and of the expert's choices)")
    parser.add_argument("--eval-seed", type=int, default=0, help="seed of the evaluation courses")
    parser.add_argument("--notebook", type=Path,
                        help="the notebook whose blanks bc / bc_flow / dagger use (default: found by name in the working "
                        "folder)")
    parser.add_argument("--num-steps", type=_positive, default=20, help="Euler steps of bc_flow sampling")
    parser.add_argument("--results-dir", type=Path, default=Path("results"), help="where the results file goes")
    parser.add_argument("--json", action="store_true", help="end with one line of JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    return parser


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def make_policy(args):
    """The policy the method names, trained where it needs training."""
    from flappy import recipes
    from flappy.homework import P1_NOTEBOOK, P2_NOTEBOOK, P3_NOTEBOOK, find_notebook
    from flappy.notebook_loader import NotebookError, load_notebook
    from flappy.settings import make_expert

    if args.method == "expert":
        return make_expert(args.env, seed=args.seed)
    if args.method == "bc_flow" and args.env == "tilt":
        raise NotebookError("bc_flow flies the easy and hard courses; the tilt setting is Problem 3's: use bc or dagger")
    if args.notebook is None:
        args.notebook = find_notebook({"bc": P1_NOTEBOOK, "bc_flow": P2_NOTEBOOK, "dagger": P3_NOTEBOOK}[args.method])
        print(f"using the blanks of {args.notebook}")
    defs = load_notebook(args.notebook)
    progress = not args.quiet
    if args.method == "dagger":
        return _dagger(defs, args, progress)
    if args.method == "bc":
        policy, result = recipes.train_bc(defs, args.env, args.seed, progress=progress)
    else:
        policy, result = recipes.train_flow(defs, args.env, args.seed, progress=progress)
        policy.schedule.num_steps = args.num_steps
    print(f"trained {args.method} on {args.env} in {result.seconds:.0f} s, final loss "
          f"{sum(result.losses[-50:]) / len(result.losses[-50:]):.3g}")
    return policy


def _dagger(defs, args, progress: bool):
    """DAgger with the notebook's blanks, from the course's start (flappy.recipes.DAGGER, or TILT_DAGGER in the
    tilt setting); the last learner."""
    from dataclasses import replace

    from flappy import recipes
    from flappy.dagger import run_dagger
    from flappy.settings import make_expert

    learner, loss = recipes.problem1_learner(Path(args.notebook).parent, missing_ok=False)
    base = recipes.TILT_DAGGER if args.env == "tilt" else recipes.DAGGER
    config = replace(base, mode=args.env, seed=args.seed, train=replace(base.train, seed=args.seed))
    setting = "tilt" if args.env == "tilt" else "hard"  # the easy course starts from the hard course's data
    states, actions = recipes.start_of_dagger(progress=progress, setting=setting)
    policy, history = run_dagger(defs.dagger_iteration, recipes.dagger_learner(learner, args.env), loss, states,
                                 actions, make_expert(args.env, seed=0, rule=recipes.DAGGER_RULE), config,
                                 evaluate_episodes=10, eval_seed=args.eval_seed + 1000, progress=progress)
    for step in history:
        print(f"DAgger iteration {step.iteration}: {step.labels} labels, {step.result.summary()}")
    return policy


def main(argv=None) -> int:
    from flappy.threads import use_course_threads

    args = build_parser().parse_args(argv)
    use_course_threads()  # the notebooks' thread count, for the same speed and the same weights
    if args.notebook and args.method == "expert":
        print("error: --notebook applies to bc, bc_flow and dagger, not to the expert", file=sys.stderr)
        return 2
    from contextlib import nullcontext

    from flappy.progress import silenced

    try:
        with silenced() if args.quiet else nullcontext():
            return run(args)
    except Exception as error:
        message = explain(error, args)
        if message is None:
            raise
        print(f"error: {message}", file=sys.stderr)
        return 1


def explain(error: BaseException, args) -> str | None:
    """A one-line account of an error caused by the notebook or the input, or None for a bug in the kit."""
    from flappy.notebook_loader import NotebookError, unfilled_blank

    blank = unfilled_blank(error)
    where = args.notebook or "your notebook"
    if blank:
        return f"{blank} is not filled in yet (it raises NotImplementedError) in {where}: complete it and rerun"
    if isinstance(error, (NotebookError, FileNotFoundError)):
        return str(error)
    if isinstance(error, (ValueError, TypeError, AttributeError, NameError, FloatingPointError)) and args.notebook:
        return f"{type(error).__name__} from the code of {where}: {error}"
    return None


def run(args) -> int:
    from flappy.rollout import evaluate

    policy = make_policy(args)
    result = evaluate(policy, args.env, n_episodes=args.episodes, seed=args.eval_seed, progress=not args.quiet)
    line = f"{args.method} on {args.env}: {result.summary()}"
    print(line)
    record = {
        "method": args.method,
        "env": args.env,
        "episodes": args.episodes,
        "seed": args.seed,
        "mean": result.mean,
        "std": result.std,
        "lengths": [int(n) for n in result.lengths],
    }
    out = args.results_dir / f"{args.method}_{args.env}.txt"
    with atomic_open(out) as handle:
        handle.write(f"{line}\nmean {result.mean:.2f}\nstd {result.std:.2f}\n" + json.dumps(record) + "\n")
    print(f"wrote {out}", file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(record))
    return 0
