"""Time to start the autograde kernel: sandboxed (autograder.grading.kernel_sandbox) against the plain one.

    python -m benchmarks.bench_kernel [--repeats 5]

One start = the kernel manager's ``start_kernel`` until the kernel answers ``kernel_info``
(what nbclient waits for before the first cell), in a folder holding the release
notebooks (the sandboxed kernel copies it). The two kinds alternate; the shutdown is not
timed. Writes the "Autograde kernel start" section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from jupyter_client.manager import AsyncKernelManager
from jupyter_core.utils import run_sync

from autograder.grading.kernel_sandbox import SandboxedKernelManager
from autograder.course.paths import RELEASE_DIR
from benchmarks.results import machine_line, median_row, write_section


async def _start_once(manager_class, folder: Path) -> float:
    km = manager_class(kernel_name="python3")
    started = time.perf_counter()
    await km.start_kernel(cwd=str(folder), extra_arguments=["--HistoryManager.hist_file=:memory:"])
    kc = km.client()
    kc.start_channels()
    await kc.wait_for_ready(timeout=60)
    seconds = time.perf_counter() - started
    kc.stop_channels()
    await km.shutdown_kernel(now=True)
    return seconds


def start_seconds(manager_class, folder: Path) -> float:
    return run_sync(_start_once)(manager_class, folder)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    times = {"plain": [], "sandboxed": []}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "hw1"
        shutil.copytree(RELEASE_DIR, folder)
        start_seconds(AsyncKernelManager, folder)  # warm the file cache for both
        for _ in range(args.repeats):
            times["plain"].append(start_seconds(AsyncKernelManager, folder))
            times["sandboxed"].append(start_seconds(SandboxedKernelManager, folder))
    body = "\n".join([
        machine_line(),
        "",
        "Command: `python -m benchmarks.bench_kernel` (kernel manager start until the kernel answers `kernel_info`).",
        "",
        "| kernel | median | runs |",
        "|---|---|---|",
        median_row("plain `AsyncKernelManager`", times["plain"], "{:.2f}", " s"),
        median_row("`SandboxedKernelManager` (bubblewrap, private copy, ipc sockets)", times["sandboxed"],
                   "{:.2f}", " s"),
    ])
    write_section("Autograde kernel start", body)
    print(body)


if __name__ == "__main__":
    main()
