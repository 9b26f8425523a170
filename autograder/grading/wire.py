"""The grader's messages between its processes, in one place: the formats, a JSON-lines helper, the ``--json`` report.

Four formats cross a process boundary while a hand-in is graded:

1. **Harness <-> worker** (:mod:`autograder.grading.protocol`): frames of a JSON header and
   raw numeric buffers over the worker's pipes (or a socket pair, for a forked worker);
   the only format student code ever writes to, and so the only one built to be read
   from a hostile side (sizes capped, nothing unpickled).
2. **Grader <-> harness server** (:mod:`autograder.grading.harness_forkserver`): JSON lines on
   the server's stdin and stdout. The grader sends ``{"args", "env", "cwd", "output",
   "warm"}`` for a task; the server answers ``{"ready": true}`` once, then per task
   ``{"pid"}`` when the harness is forked, waits for the line ``go``, and ``{"status"}``
   (as ``subprocess`` says an exit status) when it ended. Both ends are the grader's.
3. **Harness <-> worker zygote** (:mod:`autograder.grading.zygote`): per task, one JSON line
   ``{"cpu_seconds", "memory_bytes"}`` on a connection to the zygote's listening socket,
   the worker's end of a socket pair attached (SCM_RIGHTS); the zygote answers ``{"pid"}``
   and ``{"status"}`` the same way, and takes a line ``kill``. The zygote runs in the
   sandbox and imports only the standard library, so it writes these lines itself.
4. **``python -m autograder --json`` -> its reader** (:class:`GradingReport`): the last
   line of its output, read back by nbgrader's preprocessor
   (:mod:`autograder.classroom.nbgrader_points`) and the tests.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field


def json_line(message) -> str:
    """``message`` as one line of JSON, its newline included."""
    return json.dumps(message) + "\n"


def parsed_line(line: str | bytes):
    """The value of one line of JSON; None for an empty line (the other end closed)."""
    return json.loads(line) if line and line.strip() else None


class ReportMissing(ValueError):
    """The output holds no ``--json`` report (the grader failed before writing one)."""


@dataclass
class NotebookReport:
    """One notebook's grades, what it was graded as, the totals.

    Per task ``{"points", "max_points", "messages", "figures"}``; ``figures`` holds the data of
    the grader's figures of what it measured (:func:`autograder.grading.measurements.flight_figure`).
    """

    tasks: dict[str, dict]
    total: float
    max_total: float
    graded_as: str
    repairs: list[str] = field(default_factory=list)


@dataclass
class GradingReport:
    """What ``python -m autograder NOTEBOOK... --json`` ends with: each notebook's report, and the sandbox."""

    notebooks: dict[str, NotebookReport]
    sandboxed: bool

    def line(self) -> str:
        return json.dumps({"notebooks": {k: asdict(v) for k, v in self.notebooks.items()},
                           "sandboxed": self.sandboxed})

    @classmethod
    def from_output(cls, output: str) -> "GradingReport":
        """The report on the last line of ``output``; :class:`ReportMissing` where there is none."""
        try:
            data = json.loads(output.strip().splitlines()[-1])
            return cls({name: NotebookReport(**entry) for name, entry in data["notebooks"].items()},
                       bool(data["sandboxed"]))
        except (IndexError, KeyError, TypeError, ValueError, AttributeError) as error:
            raise ReportMissing(f"no grading report in the output ({type(error).__name__})") from None
