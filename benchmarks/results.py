"""Shared by the benchmarks: one RESULTS.md, one section per benchmark, rewritten in place."""

from __future__ import annotations

import os
import platform
import re
import statistics
from datetime import date
from pathlib import Path

from flappy.files import atomic_open

RESULTS = Path(__file__).with_name("RESULTS.md")
HEADER = "# Benchmark results\n\nMedians of repeated runs; the machines are shared, so compare ratios more than seconds.\n"


def machine_line() -> str:
    import torch

    threads = torch.get_num_threads()
    return (
        f"Measured {date.today().isoformat()} on {os.cpu_count()} CPU cores, Python {platform.python_version()}, "
        f"torch {torch.__version__} ({threads} thread{'' if threads == 1 else 's'})."
    )


def reference_blanks():
    """``(P1, P2, P3 modules)``: the reference blanks of source/hw1, loaded as the grader loads them."""
    from autograder.course.paths import NOTEBOOKS, source_notebook
    from flappy.notebook_loader import load_notebook

    return tuple(load_notebook(source_notebook(name)) for name in NOTEBOOKS)


def median_row(label: str, values, fmt: str = "{:.2f}", unit: str = "", *extra: str) -> str:
    """One table row ``| label | median | run, run, ... | extra... |`` of repeated measurements."""
    runs = ", ".join(fmt.format(v) for v in values)
    cells = [label, fmt.format(statistics.median(values)) + unit, runs, *extra]
    return "| " + " | ".join(cells) + " |"


def _section(title: str) -> re.Pattern:
    return re.compile(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", re.S | re.M)


def section_lines(title: str) -> list[str]:
    """The lines of the ``## title`` section of RESULTS.md as it is now (none where it has no such section)."""
    found = _section(title).search(RESULTS.read_text()) if RESULTS.exists() else None
    return found.group(1).splitlines() if found else []


def write_section(title: str, body: str) -> None:
    """Replace (or append) the ``## title`` section of RESULTS.md, atomically."""
    text = RESULTS.read_text() if RESULTS.exists() else HEADER
    block = f"## {title}\n\n{body.strip()}\n"
    pattern = _section(title)
    text = pattern.sub(lambda m: block + "\n", text) if pattern.search(text) else text.rstrip() + "\n\n" + block
    with atomic_open(RESULTS) as handle:
        handle.write(text.rstrip() + "\n")
