"""How long each answer key takes top to bottom, as a student's Run All: one torch thread, a fresh cache.

    python -m benchmarks.bench_notebooks [--only p2_flow_matching.ipynb ...]

Executes the instructor notebooks of ``source/`` with nbclient (as ``make solutions`` does, but
keeps nothing: ``solutions/`` is not touched), with no demonstrations cached, so that the figure
is a first Run All's. The notebooks compute with ``flappy.threads.COURSE_THREADS``. Writes the
"Notebooks" section of benchmarks/RESULTS.md with ``make bench``'s training step measured right
before, to set the figures beside another machine's.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from autograder.course.paths import ASSIGNMENT, NOTEBOOKS, ROOT, tool_env
from benchmarks.bench_demo import training_step
from benchmarks.results import machine_line, write_section


def run_all(name: str, cache: str) -> float:
    """Wall seconds of one notebook of ``source/`` executed top to bottom; raises if a cell fails."""
    import nbformat
    from nbclient import NotebookClient

    source = ROOT / "source" / ASSIGNMENT
    notebook = nbformat.read(source / name, as_version=4)
    client = NotebookClient(notebook, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(source)}})
    started = time.perf_counter()
    client.execute(env=tool_env(FLAPPY_CACHE_DIR=cache))
    seconds = time.perf_counter() - started
    failed = [cell.get("id") for cell in notebook.cells for output in cell.get("outputs", [])
              if output.get("output_type") == "error"]
    if failed:
        raise SystemExit(f"{name} raised in cells {', '.join(map(str, failed))}")
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--only", nargs="+", choices=NOTEBOOKS, default=list(NOTEBOOKS))
    args = parser.parse_args()
    step = training_step()
    rows = []
    for name in args.only:
        cache = tempfile.mkdtemp(prefix="bench-notebooks-cache-")
        seconds = run_all(name, cache)
        rows.append(f"| `{name}` | {seconds:.0f} s | {seconds / 60:.1f} min |")
        print(rows[-1], flush=True)
    body = "\n".join([
        machine_line(),
        f"`make bench`'s training step right before: {step}.",
        "",
        "Command: `python -m benchmarks.bench_notebooks` (each answer key of `source/` top to bottom with nbclient, "
        f"one torch thread, no demonstrations cached; {os.cpu_count()} cores, nothing else running).",
        "",
        "| notebook | wall | |",
        "|---|---|---|",
        *rows,
    ])
    write_section("Notebooks", body)


if __name__ == "__main__":
    main()
