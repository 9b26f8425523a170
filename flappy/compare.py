"""Print a comparison table of CLI results files: ``python -m flappy.compare results/*.txt``."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def read_result(path: Path) -> dict:
    """The JSON record on the last line of a ``results/<method>_<env>.txt`` file."""
    try:
        return json.loads(Path(path).read_text().strip().splitlines()[-1])
    except (OSError, IndexError, json.JSONDecodeError) as error:
        raise SystemExit(f"error: {path} is not a results file of `python -m flappy` ({error})")


def main(argv=None) -> int:
    paths = argv if argv is not None else sys.argv[1:]
    if not paths:
        print("usage: python -m flappy.compare RESULTS_FILE...", file=sys.stderr)
        return 2
    rows = [read_result(Path(p)) for p in paths]
    print(f"{'method':10s} {'env':6s} {'episodes':>8s} {'mean':>8s} {'std':>8s}")
    for row in rows:
        print(f"{row['method']:10s} {row['env']:6s} {row['episodes']:8d} {row['mean']:8.1f} {row['std']:8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
