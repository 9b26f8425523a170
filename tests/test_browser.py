"""A student's evening in a real browser: JupyterLab from the installed student bundle, driven by Chromium.

The student opens a notebook of the bundle, runs *Kernel > Restart Kernel and Run All
Cells...*, accepts the dialog, waits for the kernel, and presses the notebook toolbar's
*Validate* button, as the bundle's README says. What the tests read is what the student
gets: the notebook JupyterLab saved, the cells' outputs on the page and Validate's dialog.

Run All goes on past a failing graded cell because the graded cells and the cells that
need a task carry the ``raises-exception`` cell tag: JupyterLab asks the kernel not to
stop on that cell's error (``stop_on_error: false``), so the cells queued after it still
run. The first test shows that the tag, and nothing else, is what does it.

The answers of the tests "with the answers filled in" come from ``source/`` and are
written into the test's own copy of the release notebook (the bundle has no answer).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import time
import urllib.request
import uuid
from contextlib import contextmanager
from pathlib import Path

import pytest

from autograder.course.upkeep import fill_reference_answers
from flappy.demos import cache_path, prepare_demos
from flappy.recipes import BEFORE_THE_STUDIES_DEMOS, LESSON_DEMOS
from student_env import student_shell

pytestmark = pytest.mark.slow

P1 = "p1_behaviour_cloning.ipynb"
P2 = "p2_flow_matching.ipynb"
# Backstops, not speed limits: a run that hangs fails here with what the page shows, instead of
# running into the suite's hang guard. Run All of P1 with its answers takes minutes on a slow machine.
STARTUP = 180  # s: JupyterLab answers and its page is ready
RUN_ALL = 1500  # s: a Restart and Run All, or a Validate, of a whole notebook
POLL = 0.5  # s
SETTLED = 6  # s of an idle kernel, with no new activity, before a run counts as finished
SECONDS: dict[str, float] = {}  # what each part took, printed at the end of each test (pytest -s shows it)


def _chromium() -> str:
    found = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if not found:
        pytest.fail("the browser tests need Chromium: install the package 'chromium' (e.g. apt-get install "
                    "chromium), or name its executable in CHROMIUM")
    return found


def _sync_playwright():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.fail("the browser tests need playwright in the kit's environment (environment.txt)")
    return sync_playwright


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def _timed(name: str):
    start = time.monotonic()
    yield
    SECONDS[name] = round(time.monotonic() - start, 1)


class Lab:
    """A JupyterLab server of the student's environment and one Chromium page on it."""

    def __init__(self, page, url: str, token: str, root: Path):
        self.page, self.url, self.token, self.root = page, url, token, root

    # -- the server's view ----------------------------------------------------

    def api(self, path: str):
        request = urllib.request.Request(f"{self.url}/api/{path}", headers={"Authorization": f"token {self.token}"})
        with urllib.request.urlopen(request, timeout=30) as response:
            return json.loads(response.read())

    def kernel(self, name: str) -> dict:
        """The server's record of the kernel of notebook ``name`` (``execution_state``, ``last_activity``)."""
        sessions = [s for s in self.api("sessions") if s["path"] == name]
        assert len(sessions) == 1, f"one session for {name}, found {sessions}"
        return self.api(f"kernels/{sessions[0]['kernel']['id']}")

    def wait_until_settled(self, name: str, since: str | None = None, timeout: float = RUN_ALL,
                           also=lambda: True) -> dict:
        """Wait until the kernel of ``name`` is idle and stays so, after activity later than ``since``, and ``also()``."""
        deadline = time.monotonic() + timeout
        quiet_since, last, kernel = None, None, None
        while time.monotonic() < deadline:
            try:
                kernel = self.kernel(name)
            except AssertionError:  # the session is not there yet
                kernel = None
            moved = kernel is not None and (since is None or kernel["last_activity"] > since)
            if moved and kernel["execution_state"] == "idle":
                if last != kernel["last_activity"]:
                    quiet_since, last = time.monotonic(), kernel["last_activity"]
                elif time.monotonic() - quiet_since >= SETTLED and also():
                    return kernel
            else:
                quiet_since, last = None, None
            time.sleep(POLL)
        self.page.screenshot(path=str(self.root.parent / f"timeout-{name}.png"))
        raise AssertionError(f"the kernel of {name} did not settle within {timeout} s: {kernel}")

    def prompts(self) -> list[str]:
        """The input prompts of the open notebook's code cells, as shown: ``[ ]:``, ``[*]:`` (queued, running), ``[3]:``."""
        return self.page.locator(".jp-NotebookPanel:not(.lm-mod-hidden) .jp-CodeCell .jp-InputPrompt").evaluate_all(
            "(prompts) => prompts.map(prompt => prompt.textContent.trim())")

    def _ran_all(self) -> bool:
        """Run All began (the notebook, opened fresh, shows a count on its first code cell) and nothing is queued."""
        prompts = self.prompts()
        return bool(prompts) and any(c.isdigit() for c in prompts[0]) and not any("*" in p for p in prompts)

    # -- what the student does ------------------------------------------------

    def open(self, name: str):
        """Double-click ``name`` in the file browser and wait for its kernel."""
        self.page.locator(".jp-DirListing-item", has_text=name).dblclick()
        self.page.locator(".jp-NotebookPanel-notebook").first.wait_for(timeout=STARTUP * 1000)
        self.wait_until_settled(name, timeout=STARTUP)

    def menu(self, top: str, item: str):
        self.page.locator(".lm-MenuBar-itemLabel", has_text=top).click()
        self.page.locator(".lm-Menu-itemLabel", has_text=item).first.click()

    def restart_and_run_all(self, name: str):
        """Kernel > Restart Kernel and Run All Cells..., accept the dialog, wait until every queued cell has run."""
        before = self.kernel(name)["last_activity"]
        self.menu("Kernel", "Restart Kernel and Run All Cells")
        self.page.get_by_role("button", name="Confirm Kernel Restart").click()
        kernel = self.wait_until_settled(name, since=before, also=self._ran_all)
        # What the student waits for: the status bar says the kernel is idle.
        self.page.locator(".jp-StatusBar-Widget", has_text="| Idle").wait_for(timeout=STARTUP * 1000)
        return kernel

    def save(self, name: str) -> dict:
        """File > Save Notebook, as the student would before handing in; the notebook as saved."""
        path = self.root / name
        before = path.stat().st_mtime_ns
        self.menu("File", "Save Notebook")
        deadline = time.monotonic() + STARTUP
        while path.stat().st_mtime_ns == before:
            assert time.monotonic() < deadline, f"{name} was not saved"
            time.sleep(POLL)
        self.page.locator(".jp-mod-current.jp-mod-dirty").wait_for(state="detached", timeout=STARTUP * 1000)
        return json.loads(path.read_text())

    def validate(self) -> tuple[str, list[str]]:
        """Press the notebook toolbar's Validate: the text of the dialog it shows, and its lines cut off at its edge.

        The dialog's boxes neither wrap nor widen: a line longer than a box is read by
        scrolling that box sideways.
        """
        self.page.locator(".jp-NotebookPanel:not(.lm-mod-hidden) .validate-button").click()
        dialog = self.page.locator(".jp-Dialog", has_text="Validation Results")
        dialog.wait_for(timeout=RUN_ALL * 1000)
        body = dialog.locator(".jp-Dialog-body")
        text = body.inner_text()
        cut = body.evaluate("""(body) => [...body.querySelectorAll('pre')]
            .filter(pre => pre.scrollWidth > pre.clientWidth + 1).map(pre => pre.innerText)""")
        dialog.get_by_role("button", name="Ok").click()
        dialog.wait_for(state="detached")
        return text, cut

    def outputs_on_the_page(self, contains: str) -> list[dict]:
        """Every output on the page whose text has ``contains``, scrolled into view: its text and whether it fits."""
        found = []
        outputs = self.page.locator(".jp-NotebookPanel:not(.lm-mod-hidden) .jp-OutputArea-output")
        for index in range(outputs.count()):
            output = outputs.nth(index)
            if contains not in (output.text_content() or ""):
                continue
            output.scroll_into_view_if_needed()
            found.append(output.evaluate("""(output) => {
                const pre = output.querySelector('pre') || output;
                return {text: output.innerText, fits: pre.scrollWidth <= pre.clientWidth + 1,
                        width: pre.scrollWidth, shown: pre.clientWidth};
            }"""))
        return found


def wait_for_jupyter(server: subprocess.Popen, url: str, token: str, log: Path) -> None:
    """Wait until the JupyterLab server ``server`` answers at ``url``; fail with its log if it ends first."""
    deadline = time.monotonic() + STARTUP
    while True:
        try:
            urllib.request.urlopen(f"{url}/api/status?token={token}", timeout=5).close()
            return
        except OSError:
            assert server.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() < deadline, "JupyterLab did not answer"
            time.sleep(POLL)


def stop_jupyter(server: subprocess.Popen) -> None:
    server.terminate()
    try:
        server.wait(timeout=60)
    except subprocess.TimeoutExpired:
        server.kill()


@contextmanager
def running_lab(student_env, folder: Path):
    """A JupyterLab of the student's environment on a copy of the bundle's notebooks under ``folder``, with Chromium.

    Started as the bundle's README says (``.venv/bin/jupyter lab hw1``, from the bundle's
    folder), headless, on a free port with a token; its settings are the bundle's own (the
    news prompt is off there). The student's shell: nothing of the kit, a home and a
    demonstration cache under ``folder``.
    """
    chromium, sync_playwright = _chromium(), _sync_playwright()
    root = student_env.notebooks(folder)
    env = student_shell(folder)
    port, token = _free_port(), uuid.uuid4().hex
    url = f"http://127.0.0.1:{port}"
    log = (folder / "jupyterlab.log").open("w")
    start = time.monotonic()
    server = subprocess.Popen(
        [str(student_env.bin / "jupyter"), "lab", root.name, "--no-browser", "--ServerApp.ip=127.0.0.1",
         f"--ServerApp.port={port}", "--ServerApp.port_retries=0", f"--IdentityProvider.token={token}",
         # The tests may run as root (CI does); a student does not, and JupyterLab refuses root without this.
         *(["--allow-root"] if os.geteuid() == 0 else [])],
        cwd=root.parent, env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=chromium, headless=True)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            wait_for_jupyter(server, url, token, folder / "jupyterlab.log")
            page.goto(f"{url}/lab?token={token}")
            page.locator(".jp-DirListing-item").first.wait_for(timeout=STARTUP * 1000)
            SECONDS["JupyterLab start, page ready"] = round(time.monotonic() - start, 1)
            try:
                yield Lab(page, url, token, root)
            finally:
                page.screenshot(path=str(folder / "last.png"), full_page=True)
                browser.close()
    finally:
        stop_jupyter(server)
        log.close()
        print("\n" + "\n".join(f"  {part}: {seconds} s" for part, seconds in SECONDS.items()))
        SECONDS.clear()


@pytest.fixture
def lab(student_env, tmp_path):
    """JupyterLab and Chromium on a copy of the bundle's notebooks (:func:`running_lab`)."""
    if student_env.seconds:  # this test built the run's student environment
        SECONDS["the run's student bundle, built and installed"] = round(student_env.seconds, 1)
    with running_lab(student_env, tmp_path) as running:
        yield running


def _student_cache(lab) -> Path:
    """The demonstration cache of the student's shell that runs ``lab``."""
    return Path(student_shell(lab.root.parent)["FLAPPY_CACHE_DIR"])


def _demonstrations(lab, specs, left: tuple = ()) -> None:
    """The notebook's demonstrations, copied from the test run's cache into the student's.

    The same code collects them there for the other tests (the data study's 1300 episodes
    take minutes); what these tests watch is the notebook, not the collection.
    """
    cache = _student_cache(lab)
    cache.mkdir(parents=True, exist_ok=True)
    for spec, path in zip(specs, prepare_demos(specs, progress=False)):
        if spec not in left:  # a set left for the notebook's run to collect into the student's own cache
            shutil.copyfile(path, cache / path.name)


def _code(notebook: dict) -> list[dict]:
    return [c for c in notebook["cells"] if c["cell_type"] == "code"]


def _grade(cell: dict) -> dict:
    return cell["metadata"].get("nbgrader", {})


def _text(cell: dict) -> str:
    """What a cell shows: its streams, its results' text and its errors' one line each."""
    parts = []
    for output in cell.get("outputs", []):
        if output["output_type"] == "stream":
            parts.append("".join(output["text"]))
        elif output["output_type"] == "error":
            parts.append(f"{output['ename']}: {output['evalue']}\n")
        else:
            parts.append("".join(output.get("data", {}).get("text/plain", "")))
    return "".join(parts)


def _errors(cell: dict) -> list[dict]:
    return [o for o in cell.get("outputs", []) if o["output_type"] == "error"]


def _code_tasks(notebook: dict) -> list[str]:
    """The grade ids of the graded cells that run a task's public checks."""
    return [_grade(c)["grade_id"] for c in _code(notebook) if _grade(c).get("grade") and "run_checks(" in
            "".join(c["source"])]


TAG_NOTEBOOK = {
    "cells": [
        {"cell_type": "code", "metadata": {"tags": ["raises-exception"]}, "source": "raise ValueError('tagged')",
         "outputs": [], "execution_count": None, "id": "tagged"},
        {"cell_type": "code", "metadata": {}, "source": "print('after the tagged cell')", "outputs": [],
         "execution_count": None, "id": "after-tagged"},
        {"cell_type": "code", "metadata": {}, "source": "raise ValueError('untagged')", "outputs": [],
         "execution_count": None, "id": "untagged"},
        {"cell_type": "code", "metadata": {}, "source": "print('after the untagged cell')", "outputs": [],
         "execution_count": None, "id": "after-untagged"},
    ],
    "metadata": {"kernelspec": {"display_name": "Python 3 (ipykernel)", "language": "python", "name": "python3"}},
    "nbformat": 4, "nbformat_minor": 5,
}


def test_run_all_goes_past_a_failing_cell_only_where_it_is_tagged_raises_exception(lab):
    # What lets the release's graded cells fail without stopping Run All: the tag, and only the tag.
    (lab.root / "tags.ipynb").write_text(json.dumps(TAG_NOTEBOOK))
    lab.page.reload()
    lab.open("tags.ipynb")
    lab.restart_and_run_all("tags.ipynb")
    cells = {c["id"]: c for c in lab.save("tags.ipynb")["cells"]}
    assert [e["evalue"] for e in _errors(cells["tagged"])] == ["tagged"]
    assert _text(cells["after-tagged"]) == "after the tagged cell\n", "Run All went on past the tagged cell"
    assert [e["evalue"] for e in _errors(cells["untagged"])] == ["untagged"]
    assert cells["after-untagged"]["execution_count"] is None and not cells["after-untagged"]["outputs"], (
        "Run All stops at a failing cell without the tag")


def _no_news_prompt(lab):
    assert not lab.page.get_by_text("official Jupyter news").count(), "JupyterLab asks about news"


@pytest.mark.parametrize("name", [P1, P2])
def test_the_untouched_release_runs_all_to_the_end_and_validate_lists_every_task(lab, name):
    _demonstrations(lab, BEFORE_THE_STUDIES_DEMOS)
    lab.open(name)
    _no_news_prompt(lab)
    with _timed(f"{name} untouched: Restart and Run All"):
        lab.restart_and_run_all(name)
    notebook = lab.save(name)
    code = _code(notebook)
    missing = [_grade(c).get("grade_id", c.get("id")) for c in code if not c.get("execution_count")]
    assert not missing, f"Run All stopped: these code cells never ran: {missing}"
    tasks = _code_tasks(notebook)
    assert tasks, "the notebook has code tasks"
    graded_text = {_grade(c)["grade_id"]: _text(c) for c in code if _grade(c).get("grade")}
    for cell in code:
        grade, errors, text = _grade(cell), _errors(cell), _text(cell)
        where = grade.get("grade_id", cell.get("id"))
        if where in tasks:
            # The stub fails its public checks in its graded cell, which names the task once.
            assert [e["ename"] for e in errors] == ["ChecksFailed"], (where, text)
            assert "is not filled in yet (it raises NotImplementedError)" in errors[0]["evalue"], errors[0]
            assert "  FAILED  " in text, (where, text)
            assert sum(t.count(f"public checks of {where} failed") for t in graded_text.values()) == 1, graded_text
        elif grade.get("grade"):
            # An end-to-end task: its one line on what the grader does.
            assert not errors and text.strip().startswith(f"{where}: graded by the grader") and \
                text.strip().count("\n") == 0, (where, text)
        elif "with requires(" in "".join(cell["source"]):
            # A later cell says in one line what it needs, and Run All went on.
            assert [e["ename"] for e in errors] == ["UnfilledBlank"], (where, text)
            assert len(errors[0]["traceback"]) == 1 and errors[0]["evalue"].startswith("this cell needs "), errors
        else:
            assert not errors, (where, text)
    # The student sees each failure on the page, whole, without scrolling sideways.
    shown = lab.outputs_on_the_page("ChecksFailed:")
    assert len(shown) == len(tasks), shown
    assert all(output["fits"] for output in shown), [o["text"] for o in shown if not o["fits"]]

    with _timed(f"{name} untouched: Validate"):
        message, cut = lab.validate()
    assert not cut, f"Validate shows lines cut off at its box's edge: {cut}"
    for task in tasks:
        assert message.count(f'run_checks("{task}"') == 1, message
    assert "YOUR ANSWER HERE" in message, "the written answer is listed until it is written"
    assert "Success!" not in message


# What each notebook's own checks print once the policy it trained flies its course.
FLIES = {P1: "BC flies the easy course.", P2: "Flow matching flies the hard course."}


def _answered_runs_all_and_validate_passes_the_code(lab, name, validate=True):
    left = (LESSON_DEMOS[0],) if name == P1 else ()
    _demonstrations(lab, LESSON_DEMOS, left)
    fill_reference_answers(lab.root / name, written=False)
    lab.open(name)
    with _timed(f"{name} with the answers: Restart and Run All"):
        lab.restart_and_run_all(name)
    notebook = lab.save(name)
    code = _code(notebook)
    assert all(c.get("execution_count") for c in code), "every code cell ran"
    errors = {_grade(c).get("grade_id", c.get("id")): _text(c) for c in code if _errors(c)}
    assert not errors, errors
    for task in _code_tasks(notebook):
        text = _text(next(c for c in code if _grade(c).get("grade_id") == task))
        assert f"{task}: all " in text and "public checks passed" in text and "FAILED" not in text, text
    said = "".join(_text(c) for c in code)
    assert FLIES[name] in said
    if name == P1:  # the lesson, in the student's installed environment: BC flies easy and fails hard
        easy = float(said.split("BC on easy: ")[1].split()[0])
        hard = float(said.split("BC on hard:")[1].split()[0])
        assert easy >= 900 and hard < 600, (easy, hard)
        figures = sum("image/png" in o.get("data", {}) for c in code for o in c.get("outputs", []))
        assert figures >= 4, "the figures render"
        assert (_student_cache(lab) / cache_path(*LESSON_DEMOS[0]).name).is_file(), (
            "demonstrations go to the student's cache")

    if not validate:
        return
    with _timed(f"{name} with the answers: Validate"):
        message, cut = lab.validate()
    assert not cut, f"Validate shows lines cut off at its box's edge: {cut}"
    # Only the written answer is listed, and it says that every code task not listed has passed.
    assert "run_checks(" not in message, message
    assert message.count("The following cell failed:") == 1 and "YOUR ANSWER HERE" in message, message
    assert "a code task that Validate does not list has passed its public checks" in " ".join(message.split())


def test_p1_with_the_answers_runs_all_with_every_check_passing(lab):
    _answered_runs_all_and_validate_passes_the_code(lab, P1, validate=False)


# Validate runs the whole lesson again (its trainings too: as long as the Run All before it). make test has the
# rest of what it shows: the Validate dialog of the release in this browser (above), and what Validate lists for
# a notebook whose checks all passed, read from the answer key's outputs (tests/test_notebooks.py); its own run
# of the answered lesson in the student's environment is make test-catalogue's, as P2's is.
@pytest.mark.catalogue
def test_p1_with_the_answers_runs_all_with_every_check_passing_and_validate_passes_the_code(lab):
    _answered_runs_all_and_validate_passes_the_code(lab, P1)


# About 15 minutes on a busy 2-core machine (its Run All trains the flow-matching policy, and so does its
# Validate): make test leaves it out, as it leaves out the catalogue's long tail; make test-catalogue runs it.
@pytest.mark.catalogue
def test_p2_with_the_answers_runs_all_with_every_check_passing_and_validate_passes_the_code(lab):
    _answered_runs_all_and_validate_passes_the_code(lab, P2)
