"""How many threads torch computes with in the course: one, chosen here for every notebook and the CLI.

The course's networks are small (a 3-layer MLP, a U-Net of about 230 000 weights at
batch 256). On a 2-core machine left alone a second thread speeds their training up by little;
beside one busy process (a browser, a second notebook) torch's default of one thread per
core oversubscribes the cores and training slows down several times over
(``benchmarks/RESULTS.md``, "Threads"). One thread is also the grader's count, so a
notebook's float sums come out in the order of the grader's.
"""

from __future__ import annotations

from contextlib import contextmanager

COURSE_THREADS = 1


def use_course_threads() -> int:
    """Make torch compute with ``COURSE_THREADS`` threads from now on; returns that count."""
    import torch

    torch.set_num_threads(COURSE_THREADS)
    return COURSE_THREADS


@contextmanager
def course_threads():
    """Compute with ``COURSE_THREADS`` threads inside the block; the caller's count is restored after it."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(COURSE_THREADS)
    try:
        yield
    finally:
        torch.set_num_threads(before)
