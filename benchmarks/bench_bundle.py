"""Size of the student bundle, and the time to install it into a fresh virtual environment.

    python -m benchmarks.bench_bundle [--repeats 2]

Builds the bundle as ``make student`` does, unpacks it in a temporary folder, and times
``python -m venv .venv && .venv/bin/python -m pip install -r requirements.txt`` there, as
the student README says (pip's own cache is warm after the first run, as on a machine
that has installed the course once). Writes the "Student bundle" section of
benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

from autograder.course.student_bundle import BUNDLE_NAME, build
from benchmarks.results import machine_line, median_row, write_section


def _folder_size(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file() and not p.is_symlink())


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    installs, venv_sizes = [], []
    with tempfile.TemporaryDirectory() as tmp:
        wheel, archive = build(Path(tmp) / "dist")
        for run in range(args.repeats):
            folder = Path(tmp) / f"student-{run}"
            with zipfile.ZipFile(archive) as zf:
                zf.extractall(folder)
            home = folder / BUNDLE_NAME
            base_python = getattr(sys, "_base_executable", sys.executable)
            start = time.perf_counter()
            subprocess.run([base_python, "-m", "venv", ".venv"], cwd=home, check=True)
            subprocess.run([str(home / ".venv/bin/python"), "-m", "pip", "install", "-q", "-r", "requirements.txt"],
                           cwd=home, check=True, capture_output=True)
            installs.append(time.perf_counter() - start)
            venv_sizes.append(_folder_size(home / ".venv") / 1e6)
        body = "\n".join([
            machine_line(),
            "",
            "| what | median | runs |",
            "|---|---|---|",
            f"| flappy wheel | {wheel.stat().st_size / 1e3:.0f} kB | — |",
            f"| student archive (wheels, notebooks, README, requirements) | {archive.stat().st_size / 1e3:.0f} kB "
            "| — |",
            median_row("fresh venv + `pip install -r requirements.txt`", installs, "{:.0f}", " s"),
            median_row("installed environment on disk", venv_sizes, "{:.0f}", " MB"),
            "",
            "Command: `make bench-bundle`. The install takes torch 2.13.0 (CPU build) from this machine's disk; "
            "on a student's laptop the download of torch dominates.",
        ])
    write_section("Student bundle", body)
    print(body)


if __name__ == "__main__":
    main()
