"""Grade a Gradescope submission with the course's checks, and write Gradescope's ``results.json``.

    python -m autograder.classroom.gradescope run [--task GRADE_ID]...   # what run_autograder runs
    python -m autograder.classroom.gradescope warm                       # what setup.sh runs, once per image
    python -m autograder.classroom.gradescope build [--out dist]         # what `make gradescope` runs

``run`` reads the submission under ``$GRADESCOPE_ROOT/submission`` (default root
``/autograder``, Gradescope's), finds the course's notebooks there by their content
under any name and folder, grades each task through :func:`autograder.grading.grade.grade_hand_in`
(the harness, sandbox and checks of ``python -m autograder``), and writes
``$GRADESCOPE_ROOT/results/results.json`` in Gradescope's format: one scored test per
task, whose output holds the public checks' messages and the hidden checks' points, and,
for a task whose hidden checks found more, an unscored test with their findings, each
with the visibility the settings give (:data:`SETTINGS_FILE`, keys in
:data:`DEFAULT_SETTINGS`). Public and hidden checks are told apart by the harness's
report (:func:`autograder.grading.pytest_plugin.is_public`).

Only this process writes the results, once, after every grader process of every task
has ended, and atomically: a file that the student's code left in ``results/`` is
replaced, and nothing the student's code prints is read (its output goes nowhere).
A submission that cannot be graded, in part or at all, gets zero for what is missing and
an output that says why; the run itself does not fail.

``build`` lives in :mod:`autograder.classroom.gradescope.bundle` (the instructor's side only).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import TimeoutError as FuturesTimeout
from dataclasses import dataclass, field
from pathlib import Path

from autograder.grading import sandbox
from autograder.grading.grade import NotebookZygote, TaskResult, grade_hand_in, prepared_hand_in, require_sandbox
from autograder.course.paths import NOTEBOOKS, ROOT
from autograder.course.tasks import TASKS, Task, tasks_of
from flappy.files import atomic_open

ROOT_VARIABLE = "GRADESCOPE_ROOT"
DEFAULT_ROOT = Path("/autograder")
SETTINGS_FILE = ROOT / "gradescope_settings.json"  # at the top of the autograder zip, beside setup.sh
VISIBILITIES = ("hidden", "after_due_date", "after_published", "visible")  # Gradescope's, most private first
DEFAULT_SETTINGS = {
    "task_visibility": "visible",  # each task's score, the public checks' messages, the task's own messages
    # What the hidden checks found. Gradescope hides a student's total while any test is hidden, so
    # "after_due_date" would hide every score, full marks included, until the due date (docs/gradescope.md).
    "hidden_visibility": "visible",
    "visibility": "visible",  # the whole result (Gradescope's top-level setting)
    "stdout_visibility": "hidden",  # this run's log, for the course staff
    "grade_without_sandbox": True,  # where the container cannot run bubblewrap: grade anyway, and say so
    "time_limit_seconds": 1500,  # for the whole submission: set Gradescope's timeout a few minutes above it
}
WHEN = {"hidden": "to the course staff only", "after_due_date": "after the due date",
        "after_published": "once the grades are published", "visible": "in its own test below"}
# Plain text everywhere: the outputs hold names the student chose (files, folders), which Gradescope's default for
# the top-level output (simple_format) would render as HTML.
OUTPUT_FORMAT = "text"
MAX_NOTEBOOK_BYTES = 64 * 1024**2  # a larger file is no hand-in; reading it would cost the grader, not the student
MAX_FILES = 200  # notebooks looked at in one submission
WRITTEN_ANSWERS = ("The written answers are graded by hand, apart from these points; "
                   "the points above are the autograded tasks' alone.")


def gradescope_root() -> Path:
    return Path(os.environ.get(ROOT_VARIABLE) or DEFAULT_ROOT)


def course_notebooks() -> list[str]:
    """The graded notebooks, in course order: every notebook a task names."""
    named = {t.notebook for t in TASKS.values()}
    return [n for n in NOTEBOOKS if n in named] + sorted(named - set(NOTEBOOKS))


# -- settings -----------------------------------------------------------------


def read_settings(path: Path = SETTINGS_FILE) -> tuple[dict, list[str]]:
    """``(settings, problems)``: the file's values over :data:`DEFAULT_SETTINGS`; a bad value keeps its default."""
    settings, problems = dict(DEFAULT_SETTINGS), []
    if not path.exists():
        return settings, problems
    try:
        given = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(given, dict):
            raise ValueError("it is not a JSON object")
    except (OSError, ValueError) as error:
        return settings, [f"{path.name} could not be read ({error}): the defaults are used"]
    for key, value in given.items():
        if key.startswith("_"):
            continue  # a comment
        if key not in DEFAULT_SETTINGS:
            problems.append(f"{path.name}: unknown setting {key!r} ignored (known: {', '.join(DEFAULT_SETTINGS)})")
        elif isinstance(DEFAULT_SETTINGS[key], bool) and not isinstance(value, bool):
            problems.append(f"{path.name}: {key} must be true or false, not {value!r}; the default is used")
        elif isinstance(DEFAULT_SETTINGS[key], int) and not isinstance(DEFAULT_SETTINGS[key], bool) and (
                isinstance(value, bool) or not isinstance(value, int) or value < 60):
            problems.append(f"{path.name}: {key} must be a whole number of seconds, at least 60, not {value!r}; "
                            "the default is used")
        elif isinstance(DEFAULT_SETTINGS[key], str) and value not in VISIBILITIES:
            problems.append(f"{path.name}: {key} must be one of {', '.join(VISIBILITIES)}, not {value!r}; "
                            "the default is used")
        else:
            settings[key] = value
    return settings, problems


# -- finding the hand-ins -------------------------------------------------------


@dataclass
class Found:
    """The submission's hand-ins: ``{course notebook: file}``, and one line per file or notebook not graded."""

    hand_ins: dict[str, Path] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    problems: dict[str, str] = field(default_factory=dict)  # course notebook -> why its file could not be graded


def _candidates(submission: Path) -> list[Path]:
    """Notebook files under ``submission``, symbolic links neither followed nor taken."""
    found = []
    for folder, folders, files in os.walk(submission):
        folders[:] = sorted(f for f in folders if f != ".ipynb_checkpoints" and not f.startswith("__MACOSX"))
        for name in sorted(files):
            path = Path(folder) / name
            if name.endswith(".ipynb") and not name.startswith("._") and not path.is_symlink():
                found.append(path)
    return found


def find_hand_ins(submission: Path) -> Found:
    """Each course notebook's hand-in under ``submission``, recognised by content as ``python -m autograder`` does."""
    found, by_name = Found(), {}
    candidates = _candidates(submission) if submission.is_dir() else []
    if len(candidates) > MAX_FILES:
        found.notes.append(f"the submission holds {len(candidates)} notebooks; only the first {MAX_FILES} were "
                           "looked at: hand in the course's notebooks only")
    for path in candidates[:MAX_FILES]:
        shown = path.relative_to(submission)
        if path.stat().st_size > MAX_NOTEBOOK_BYTES:
            found.notes.append(f"{shown} was not graded: it is larger than {MAX_NOTEBOOK_BYTES // 1024**2} MB; "
                               "clear its outputs (Edit > Clear Outputs of All Cells) and submit again")
            continue
        try:
            with prepared_hand_in(path) as hand_in:
                by_name.setdefault(hand_in.name, []).append(path)
        except ValueError as error:  # HandInError too: unreadable, or none of the course's notebooks
            line = str(error).replace(str(path), str(shown))
            if path.name in course_notebooks():  # said with the notebook's tasks, unless another file is graded
                found.problems[path.name] = line
            else:
                found.notes.append(f"{shown} was not graded: {line}")
    for name, line in found.problems.items():
        if name in by_name:
            found.notes.append(f"{name} was not graded: {line}")
    for name, paths in by_name.items():
        exact = [p for p in paths if p.name == name]
        found.hand_ins[name] = (exact or paths)[0]
        if len(paths) > 1:
            listed = ", ".join(str(p.relative_to(submission)) for p in paths)
            found.notes.append(f"{len(paths)} files are hand-ins of {name} ({listed}): "
                               f"{found.hand_ins[name].relative_to(submission)} was graded; submit one copy of each "
                               "notebook")
    return found


# -- grading ------------------------------------------------------------------------


@dataclass
class Graded:
    """One task's result, how long it took, and where its notebook came from."""

    task: Task
    result: TaskResult
    seconds: float = 0.0
    hand_in: Path | None = None  # the submission's file it was graded from
    shown: str = ""  # that file's path inside the submission


def _zero(task: Task, why: str) -> TaskResult:
    return TaskResult(task.grade_id, 0.0, task.points, [why])


def _descendants() -> list[int]:
    """Every process below this one (its harnesses, their workers), from ``/proc``."""
    children: dict[int, list[int]] = {}
    for stat_file in Path("/proc").glob("[0-9]*/stat"):
        try:
            pid, ppid = int(stat_file.parent.name), int(stat_file.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue  # it ended while being read
        children.setdefault(ppid, []).append(pid)
    found, todo = [], [os.getpid()]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def _end_the_graders() -> None:
    for pid in _descendants():
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _become_subreaper() -> None:
    """Take in the orphans of this run's processes (a daemon the student's code left), so they end with the graders."""
    import ctypes

    try:
        ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER
    except (OSError, AttributeError):
        pass  # not Linux: only the graders' own processes are ended


def _grade_task(path: Path, shown: Path, task: Task, log, zygote: NotebookZygote) -> tuple[TaskResult, list[str]]:
    """One task of one hand-in, through :func:`grade_hand_in`: ``(result, the hand-in's repairs)``."""
    try:
        hand_in, graded = grade_hand_in(path, [task.grade_id], zygote)
        return graded[task.grade_id], hand_in.repairs
    except ValueError as error:
        return _zero(task, str(error).replace(str(path), str(shown))), []
    except Exception as error:  # the grader's own failure: zero for this task, the others go on
        log(f"the grader failed on {task.grade_id} of {shown}:\n{traceback.format_exc()}")
        return _zero(task, f"the grader itself failed on this task ({type(error).__name__}), not your code: "
                           "tell the course staff, who can see the autograder's log"), []


def grade_submission(submission: Path, only: list[str] | None = None, log=print,
                     time_limit: float = DEFAULT_SETTINGS["time_limit_seconds"]) -> tuple[list[Graded], list[str]]:
    """``(graded tasks, lines for the top-level output)``; never raises for anything the submission holds.

    A task still running ``time_limit`` seconds after the start is stopped (its processes
    killed) and scores zero, as do the tasks after it, so that the results are written
    before Gradescope's own timeout ends the run with none.
    """
    deadline = time.monotonic() + time_limit
    found = find_hand_ins(submission)
    graded, lines = [], []
    out_of_time = (f"not graded: the autograder's {time_limit:g} s for the whole submission ran out before this "
                   "task finished; does your code wait for something, or train far longer than the notebook says?")
    with ThreadPoolExecutor(max_workers=1) as pool:
        for name in course_notebooks():
            tasks = [t for t in tasks_of(name) if not only or t.grade_id in only]
            if not tasks:
                continue
            path = found.hand_ins.get(name)
            if path is None:
                why = found.problems.get(name) or (
                    "no notebook of the submission is a hand-in of it (notebooks are recognised by their content, "
                    "under any name and in any folder)")
                lines.append(f"{name}: not graded, so its tasks score zero: {why}")
                graded += [Graded(t, _zero(t, f"{name} was not graded: {why}")) for t in tasks]
                continue
            shown = path.relative_to(submission)
            lines.append(f"{name}: graded from {shown}" + ("" if path.name == name else " (recognised by its content)"))
            repairs_said = False
            zygote = NotebookZygote(tasks)  # the notebook's task workers are forked from one (a killed one: fresh)
            try:
                for task in tasks:
                    started = time.monotonic()
                    if started >= deadline:
                        graded.append(Graded(task, _zero(task, out_of_time)))
                        continue
                    running = pool.submit(_grade_task, path, shown, task, log, zygote)
                    try:
                        result, repairs = running.result(timeout=deadline - started)
                    except FuturesTimeout:
                        _end_the_graders()
                        running.result()  # the harness is gone, so this returns at once
                        result, repairs = _zero(task, out_of_time), []
                    _end_the_students_processes()  # what this task's code left goes before the next task's starts
                    if repairs and not repairs_said:
                        lines += [f"  repaired: {r}" for r in repairs if "was graded as" not in r]
                        repairs_said = True
                    graded.append(Graded(task, result, time.monotonic() - started, path, str(shown)))
                    log(f"{task.grade_id}: {result.points:g} / {result.max_points:g} ({graded[-1].seconds:.0f} s)")
            finally:
                zygote.close()
    lines += found.notes
    return graded, lines


# -- results.json ----------------------------------------------------------------------


def _check_lines(checks: list[dict]) -> list[str]:
    return [line for c in checks for line in ([c["message"]] if c.get("message") else []) + list(c.get("measured", []))]


def task_tests(graded: Graded, settings: dict) -> list[dict]:
    """The task's scored test (public checks and the task's own messages) and, if any, its hidden checks' findings."""
    task, result = graded.task, graded.result
    public = [c for c in result.checks if c.get("public")]
    hidden = [c for c in result.checks if not c.get("public")]
    from_checks = set(_check_lines(result.checks))
    own = [m for m in result.messages if m not in from_checks
           and m not in (sandbox.UNSANDBOXED_NOTE, sandbox.SEPARATE_USER_NOTE)]
    lines = list(dict.fromkeys(own + _check_lines(public)))
    found = [line for line in dict.fromkeys(_check_lines(hidden)) if line not in lines]  # news only
    if public:
        lines.append(f"public checks (the notebook's own): {sum(c['points'] for c in public):g} of "
                     f"{sum(c['max_points'] for c in public):g} points")
    if hidden:
        line = (f"hidden checks: {sum(c['points'] for c in hidden):g} of {sum(c['max_points'] for c in hidden):g} "
                "points")
        if found:
            line += f"; what they found is shown {WHEN[settings['hidden_visibility']]}"
        lines.append(line)
    output, output_format = "\n".join(lines) or "all checks passed", OUTPUT_FORMAT
    if task.flights:
        output, output_format = _with_the_figure(output, result), "html"
    tests = [{
        "name": f"{task.grade_id} ({task.notebook})",
        "score": float(result.points),
        "max_score": float(result.max_points),
        "status": "passed" if result.points >= result.max_points else "failed",
        "output": output,
        "output_format": output_format,
        "visibility": settings["task_visibility"],
    }]
    if found:  # informational, without a score: a failing status says the hidden checks found something
        tests.append({"name": f"{task.grade_id}: what the hidden checks found", "status": "failed",
                      "output": "\n".join(found), "output_format": OUTPUT_FORMAT,
                      "visibility": settings["hidden_visibility"]})
    return tests


def _with_the_figure(text: str, result) -> str:
    """The test's text and, below it, the grader's figure of the episodes as an embedded PNG.

    Gradescope shows a test's ``output`` as HTML where its ``output_format`` is ``html``, and
    an image only from the output itself (its ``results/`` folder is not served): a base64
    ``data:`` image, as gradescope/autograder_samples discussion #108 found.
    """
    import html

    from autograder.grading.measurements import figure_base64

    png = figure_base64(result.figures, result.messages[0] if result.messages else "")
    return (f"<pre>{html.escape(text, quote=False)}</pre>\n<img alt=\"the grader's figure of the episodes\" "
            f"src=\"data:image/png;base64,{png}\">")


def results(graded: list[Graded], lines: list[str], settings: dict, seconds: float) -> dict:
    """The whole ``results.json``, in Gradescope's format."""
    score = float(round(sum(g.result.points for g in graded), 6))
    max_score = float(sum(g.result.max_points for g in graded))
    output = [f"Autograded tasks: {score:g} of {max_score:g} points.", *lines, WRITTEN_ANSWERS]
    return {
        "score": score,
        "execution_time": round(seconds),
        "output": "\n".join(output),
        "output_format": OUTPUT_FORMAT,
        "test_output_format": OUTPUT_FORMAT,
        "test_name_format": OUTPUT_FORMAT,
        "visibility": settings["visibility"],
        "stdout_visibility": settings["stdout_visibility"],
        "extra_data": provenance_data(graded),  # for the course staff: what the score was made from and with
        "tests": [test for g in graded for test in task_tests(g, settings)],
    }


def provenance_data(graded: list[Graded]) -> dict:
    """What the grades were made with, as an autograded notebook records it: the sandbox (trust the score or
    not), the kit's version, the grader's seeds, and each hand-in's file and SHA-256."""
    from autograder.grading import provenance

    files = {g.task.notebook: (g.shown, g.hand_in) for g in graded if g.hand_in is not None}
    hand_ins = {name: {"file": shown, "sha256": provenance.sha256_of(path)} for name, (shown, path) in files.items()}
    return {**provenance.grader_record(), "hand_ins": hand_ins}


def write_results(root: Path, data: dict) -> Path:
    """Write ``results.json`` under ``root/results``, replacing whatever was there in one step."""
    target = root / "results" / "results.json"
    with atomic_open(target, "w") as handle:
        json.dump(data, handle, indent=1)
    return target


# -- the run --------------------------------------------------------------------------


def _sandbox_line(settings: dict) -> tuple[str, bool]:
    """``(what to tell the student, whether grading may start)``; sets the kit's unsandboxed switch if chosen.

    Where the container refuses the sandbox's namespaces (Gradescope's may), the code runs as
    a separate unprivileged user (:mod:`autograder.grading.separate_user`) where that works,
    and as the grading user only where it does not either.
    """
    if sandbox.unsandboxed():
        return ("Your code ran WITHOUT the grader's sandbox (the course chose so): it ran as the grading user.", True)
    try:
        require_sandbox()
        return ("Your code ran in the grader's sandbox: no network, no files of the grader, its own limits.", True)
    except sandbox.SandboxUnavailable as problem:
        if not settings["grade_without_sandbox"]:
            return (f"Not graded: this grading container cannot run the grader's sandbox ({problem}). "
                    "Tell the course staff.", False)
        from autograder.grading import separate_user

        try:
            separate_user.check_available()
        except sandbox.SandboxUnavailable:
            os.environ[sandbox.UNSANDBOXED] = "1"
            return ("This grading container cannot run the grader's sandbox (bubblewrap needs user namespaces), so "
                    "your code ran without it, in a separate process as the grading user; the points still come "
                    "from the grader's own process, and the results are written only after your code has ended.",
                    True)
        os.environ[sandbox.UNSANDBOXED] = sandbox.SEPARATE_USER
        return ("This grading container cannot run the grader's sandbox (bubblewrap needs user namespaces), so your "
                "code ran as a separate unprivileged user with the sandbox's limits: it could not change the "
                "grader's files or reach its processes, and the points come from the grader's own process.", True)


def _end_the_students_processes() -> None:
    """Where the code ran as a separate user, every process it left (one that left its session too)."""
    if sandbox.separate_user():
        from autograder.grading import separate_user

        separate_user.end_all()


def _hide_the_grader(root: Path) -> None:
    """Where the code runs as a separate user, it may read nothing of the grader's source or results."""
    if sandbox.separate_user():
        from autograder.grading import separate_user

        separate_user.hide_from_others(Path(__file__).resolve().parents[3], root / "results")


def run(root: Path, only: list[str] | None = None, log=print) -> dict:
    """Grade ``root/submission`` and write ``root/results/results.json``; the results written."""
    started = time.monotonic()
    _become_subreaper()
    settings, problems = read_settings()
    for problem in problems:
        log(f"settings: {problem}")
    said, may_grade = _sandbox_line(settings)
    _hide_the_grader(root)
    if may_grade:
        graded, lines = grade_submission(root / "submission", only, log, settings["time_limit_seconds"])
    else:
        graded = [Graded(t, _zero(t, said)) for name in course_notebooks() for t in tasks_of(name)
                  if not only or t.grade_id in only]
        lines = []
    data = results(graded, [*lines, said], settings, time.monotonic() - started)
    # Each task's harness has ended its worker and itself; whatever else is left of this run goes now, before
    # the results exist.
    _end_the_graders()
    _end_the_students_processes()
    write_results(root, data)
    return data


def warm(log=print) -> None:
    """At image build (setup.sh): collect the demonstrations the checks train on, and say whether the sandbox runs."""
    from flappy import recipes
    from flappy.demos import prepare_demos
    from flappy.layout import MODES

    prepare_demos([(mode, recipes.DEMO_EPISODES, recipes.DEMO_SEED, "random") for mode in MODES], progress=False)
    try:
        require_sandbox()
        log("the sandbox runs here")
    except sandbox.SandboxUnavailable as problem:
        log(f"the sandbox does not run here, so submissions will be graded without it: {problem}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m autograder.classroom.gradescope", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    grading = commands.add_parser("run", help=f"grade ${ROOT_VARIABLE}/submission into results/results.json")
    grading.add_argument("--task", action="append", help="grade only this task (repeatable)")
    commands.add_parser("warm", help="collect the demonstrations the checks train on (setup.sh runs it)")
    building = commands.add_parser("build", help="build the autograder zip for Gradescope")
    building.add_argument("--out", type=Path, default=ROOT / "dist", help="where the zip goes")
    args = parser.parse_args(argv)
    if args.command == "build":
        from autograder.classroom.gradescope.bundle import build_and_report  # the instructor's side, not in the zip

        return build_and_report(args.out)
    if args.command == "warm":
        warm()
        return 0
    unknown = sorted(set(args.task or ()) - set(TASKS))
    if unknown:
        print(f"error: no task {', '.join(unknown)}: the tasks are {', '.join(TASKS)}", file=sys.stderr)
        return 2
    root = gradescope_root()
    data = run(root, args.task)
    print(f"wrote {root / 'results' / 'results.json'}: {data['score']:g} points")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
