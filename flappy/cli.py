"""Command line: run a method on a mode, print mean ± std, write ``results/<method>_<env>.txt``.

    python -m flappy --method expert --env hard --episodes 50
    python -m flappy --method expert --env easy --json

With ``--json`` the last line printed is one JSON object with the keys
``method, env, episodes, seed, mean, std, lengths``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from flappy.layout import MODES

METHODS = ("expert",)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m flappy", description=__doc__.splitlines()[0])
    parser.add_argument("--method", choices=METHODS, default="expert", help="which policy to run")
    parser.add_argument("--env", choices=MODES, default="hard", help="course mode")
    parser.add_argument("--episodes", type=_positive, default=50, help="evaluation episodes (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the evaluation courses and of the policy")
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
    from flappy.expert import Expert

    return Expert(seed=args.seed)


def write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file, so no reader sees half of it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from flappy.rollout import evaluate

    policy = make_policy(args)
    result = evaluate(policy, args.env, n_episodes=args.episodes, seed=args.seed, progress=not args.quiet)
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
    write_atomically(out, f"{line}\nmean {result.mean:.2f}\nstd {result.std:.2f}\n" + json.dumps(record) + "\n")
    print(f"wrote {out}", file=sys.stderr if args.json else sys.stdout)
    if args.json:
        print(json.dumps(record))
    return 0
