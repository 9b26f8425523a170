"""The instructor's half in a real browser: Formgrader on a graded class, and the class report opened from disk.

One class round (ada hands in the answer key, bo a catalogue entry's P1 and the blank P2,
cy the same P1 as bo) is graded once for the module. A TA then grades the three written
answers of ada in Formgrader, in the instructor's JupyterLab of the kit's own environment
and headless Chromium, as a TA does (points and a comment typed into the page); the
class report is opened from disk with every request of the page watched.

With ``KIT_SCREENSHOTS=docs/screenshots`` the tests leave their screenshots there (the
ones in docs/).
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import subprocess
import sys
import uuid
from contextlib import contextmanager
from html import unescape
from pathlib import Path

import pytest

from autograder.course.paths import ASSIGNMENT, NOTEBOOKS, P1_NOTEBOOK, P2_NOTEBOOK, ROOT
from autograder.course.tasks import TASKS
from conftest import shared_tmp
from test_browser import STARTUP, _chromium, _free_port, _sync_playwright, stop_jupyter, wait_for_jupyter

pytestmark = pytest.mark.slow

ANSWER_KEY = ROOT / "solutions" / "hw1"
CLASS = {"ada": {name: "answer key" for name in NOTEBOOKS},
         "bo": {P1_NOTEBOOK: "no_sigmoid", P2_NOTEBOOK: "release"},
         "cy": {P1_NOTEBOOK: "no_sigmoid"}}
# What the TA gives ada for each notebook's written answer: (points, comment).
WRITTEN = {"written_bc_failure": (2.5, "Right about the average of the two gaps; say why MSE picks it."),
           "written_fm": (3.0, "Clear: the noise picks the gap, the flow carries it there."),
           "written_dagger": (1.5, "The labels are right, but where does the learner's own state matter?")}


def _written_answer_of(name: str) -> str:
    """The grade id of notebook ``name``'s written answer, as the class report knows it."""
    from autograder.classroom.class_report import written_answers

    (grade_id,) = [g for g, (notebook, _) in written_answers().items() if notebook == name]
    return grade_id


def _screenshot(page, name: str, tmp: Path, full_page: bool = True) -> None:
    folder = Path(os.environ.get("KIT_SCREENSHOTS") or tmp)
    folder.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(folder / f"{name}.png"), full_page=full_page)


@pytest.fixture(scope="session")
def graded_class(tmp_path_factory):
    """The class above, autograded with feedback, once a run for every worker: ``(course, reports)``.

    Nobody changes it: a test that grades by hand works on a copy (:func:`own_copy`).
    """
    import autograder.classroom.class_round as classroom
    from filelock import FileLock

    shared = shared_tmp(tmp_path_factory)
    folder = shared / "graded-class"
    folder.mkdir(exist_ok=True)
    course, done = folder / "course", folder / "reports.json"
    with FileLock(str(folder / "graded-class.lock")):
        if done.exists():
            return course, {name: classroom.StudentReport(**report) for name, report in
                            json.loads(done.read_text()).items()}
        with pytest.MonkeyPatch.context() as patch:
            # The caches of the run (tests/conftest.py), so the answer key's checks run once in the whole run.
            for variable, name in (("FLAPPY_CACHE_DIR", "flappy-cache"), ("AUTOGRADER_TRAIN_CACHE", "grader-training"),
                                   ("AUTOGRADER_COURSE_CACHE", "courses"),
                                   ("AUTOGRADER_REPORT_CACHE", "grader-reports")):
                patch.setenv(variable, str(shared / name))
            original = classroom.demo_notebook
            patch.setattr(classroom, "demo_notebook", lambda kind, name, scratch:
                          ANSWER_KEY / name if kind == "answer key" else original(kind, name, scratch))
            reports = {r.name: r for r in classroom.run_class(course, CLASS, progress=False)}
        done.write_text(json.dumps({name: vars(report) for name, report in reports.items()}))
        return course, reports


def own_copy(course: Path, tmp_path: Path) -> Path:
    """A copy of the graded course folder (its gradebook included) for a test to change."""
    import shutil

    copy = tmp_path / "course"
    shutil.copytree(course, copy, symlinks=True)
    return copy


def _watched_page(browser, requests: list):
    page = browser.new_page(viewport={"width": 1300, "height": 900})
    page.on("request", lambda request: requests.append(request.url))
    return page


def test_class_report_opens_offline_every_link_resolves_and_groups_the_graders_messages(graded_class, tmp_path):
    course, reports = graded_class
    page_path = course / "reports" / f"{ASSIGNMENT}.html"
    assert page_path.is_file()
    assert reports["ada"].scores == {g: float(t.points) for g, t in TASKS.items()}
    requests: list[str] = []
    with _sync_playwright()() as playwright:
        browser = playwright.chromium.launch(executable_path=_chromium(), headless=True)
        page = _watched_page(browser, requests)
        page.goto(page_path.as_uri())
        page.wait_for_load_state("networkidle")
        text = page.locator("body").inner_text()
        links = page.locator("a").evaluate_all("(links) => links.map(a => a.getAttribute('href'))")
        anchors = set(page.locator("[id]").evaluate_all("(nodes) => nodes.map(n => n.id)"))
        _screenshot(page, "class_report", tmp_path)
        assert requests == [page_path.as_uri()], requests  # the page alone: nothing else, from disk or the network
        for href in links:
            if href.startswith("#"):
                assert href[1:] in anchors, href
                continue
            target = (page_path.parent / href).resolve()
            assert target.is_file(), href
            # Each student's feedback opens from disk too (nbgrader's page asks a CDN for MathJax: without the
            # network its text and figures show all the same).
            feedback_page = browser.new_page(viewport={"width": 1100, "height": 900})
            feedback_page.goto(target.as_uri())
            assert target.stem in feedback_page.locator("body").inner_text()
            if href.endswith(f"ada/{ASSIGNMENT}/{Path(P2_NOTEBOOK).stem}.html"):  # the grader's figure, as ada sees it
                graded = feedback_page.locator(".jp-Cell, .cell", has_text="test_fm_hard: 4 / 4 points").last
                assert graded.locator("img").count() == 1
                graded.scroll_into_view_if_needed()
                graded.screenshot(path=str(Path(os.environ.get("KIT_SCREENSHOTS") or tmp_path)
                                           / "feedback_figure.png"))
            feedback_page.close()
        browser.close()
    feedback = sorted(h for h in links if not h.startswith("#"))
    assert feedback == sorted(f"../feedback/{s}/{ASSIGNMENT}/{Path(n).stem}.html"
                              for s, kinds in CLASS.items() for n in kinds), feedback
    # bo and cy handed in the same catalogue entry: its message is one cause of two hand-ins.
    from autograder.classroom.class_report import causes, read_class

    data = read_class(course)
    grouped = {g: [(example, who) for example, who in rows] for g, rows in causes(data).items()}
    shared_causes = [(g, example) for g, rows in grouped.items() for example, who in rows if who == ["bo", "cy"]]
    assert shared_causes, grouped
    for grade_id, example in shared_causes:
        assert unescape(example) in text
    assert "p3_dagger.ipynb was not handed in" in text and "bo" in data.attention and "cy" in data.attention
    assert "ada" not in data.attention
    assert "bo ~ cy" in text  # the same hand-in twice is the similarity report's pair


@contextmanager
def instructor_lab(course: Path, folder: Path):
    """The instructor's JupyterLab (the kit's environment) on the course folder, and a Chromium page logged in."""
    port, token = _free_port(), uuid.uuid4().hex
    url = f"http://127.0.0.1:{port}"
    log = (folder / "instructor-lab.log").open("w")
    # The instructor's own settings: JupyterLab's news prompt off (it would sit over the screenshots).
    config = folder / "jupyter-config"
    (config / "labconfig").mkdir(parents=True)
    (config / "labconfig" / "page_config.json").write_text(json.dumps(
        {"disabledExtensions": {"@jupyterlab/apputils-extension:announcements": True}}))
    server = subprocess.Popen(
        [sys.executable, "-m", "jupyter", "lab", "--no-browser", "--ServerApp.ip=127.0.0.1",
         f"--ServerApp.port={port}", "--ServerApp.port_retries=0", f"--IdentityProvider.token={token}",
         *(["--allow-root"] if os.geteuid() == 0 else [])],
        cwd=course, env={**os.environ, "HOME": str(folder), "JUPYTER_CONFIG_DIR": str(config)}, stdout=log,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL)
    try:
        wait_for_jupyter(server, url, token, folder / "instructor-lab.log")
        with _sync_playwright()() as playwright:
            browser = playwright.chromium.launch(executable_path=_chromium(), headless=True)
            page = browser.new_page(viewport={"width": 1300, "height": 900})
            page.goto(f"{url}/formgrader?token={token}")  # logs the browser in (a cookie) for every page after
            yield page, url
            browser.close()
    finally:
        stop_jupyter(server)
        log.close()


def _manual_grades(course: Path, student: str) -> dict[str, tuple]:
    from nbgrader.api import Gradebook

    found = {}
    with Gradebook(f"sqlite:///{course / 'gradebook.db'}") as gradebook:
        for name in NOTEBOOKS:
            notebook = gradebook.find_submission_notebook(Path(name).stem, ASSIGNMENT, student)
            comments = {c.name: c.manual_comment for c in notebook.comments}
            for grade in notebook.grades:
                if grade.name in WRITTEN:
                    found[grade.name] = (grade.manual_score, comments.get(grade.name))
    return found


def _grade_in_formgrader(page, url: str, tmp: Path) -> None:
    """As a TA: ada's submissions, each notebook's written answer given points and a comment, saved by the page."""
    page.goto(f"{url}/formgrader/manage_students/ada/{ASSIGNMENT}")
    page.locator("table a", has_text=Path(NOTEBOOKS[0]).stem).first.wait_for(timeout=STARTUP * 1000)
    _screenshot(page, "formgrader_student", tmp)
    for name in NOTEBOOKS:
        page.goto(f"{url}/formgrader/manage_students/ada/{ASSIGNMENT}")
        page.locator("table a", has_text=Path(name).stem).first.click()
        grade_id = _written_answer_of(name)
        points, comment = WRITTEN[grade_id]
        score = page.locator(f"input.score#{grade_id}")
        score.wait_for(timeout=STARTUP * 1000)
        score.fill(f"{points:g}")
        score.dispatch_event("change")
        box = page.locator(f"textarea.comment#{grade_id}-comment")
        box.fill(comment)
        box.dispatch_event("change")
        page.wait_for_load_state("networkidle")
        if name == NOTEBOOKS[0]:
            score.scroll_into_view_if_needed()
            _screenshot(page, "formgrader_written_answer", tmp, full_page=False)


def test_formgrader_grades_the_written_answers_and_feedback_export_and_regrade_keep_them(graded_class, tmp_path,
                                                                                         capsys):
    from autograder.classroom.class_report import read_class
    from autograder.classroom.class_round import nbgrader

    course = own_copy(graded_class[0], tmp_path)
    with instructor_lab(course, tmp_path) as (page, url):
        _grade_in_formgrader(page, url, tmp_path)
        page.goto(f"{url}/formgrader/gradebook/{ASSIGNMENT}")
        page.locator("table").first.wait_for(timeout=STARTUP * 1000)
        _screenshot(page, "formgrader_gradebook", tmp_path)
    assert _manual_grades(course, "ada") == {g: (p, c) for g, (p, c) in WRITTEN.items()}
    done = nbgrader(course, "generate_feedback", ASSIGNMENT, "--student", "ada", "--force")
    assert done.returncode == 0, done.stderr[-2000:]
    for name in NOTEBOOKS:
        html = unescape(re.sub(r"<[^>]+>", " ", (course / "feedback" / "ada" / ASSIGNMENT /
                                                 f"{Path(name).stem}.html").read_text()))
        points, comment = WRITTEN[_written_answer_of(name)]
        html = " ".join(html.split())
        assert comment in html, (name, comment)
        assert f"Written response (Score: {float(points)} / 3.0)" in html, name
    autograded = sum(t.points for t in TASKS.values())
    written = sum(p for p, _ in WRITTEN.values())
    graded = read_class(course).grades["ada"]
    assert sum(graded[g] for g in TASKS) == autograded
    assert {g: graded[g] for g in WRITTEN} == {g: p for g, (p, _) in WRITTEN.items()}
    # The class round's table carries them into its total.
    from autograder.classroom.class_report import read_grades
    from autograder.classroom.class_round import StudentReport, print_table

    grades = read_grades(course, written=True)
    print_table([StudentReport(s, {g: v for g, v in mine.items() if g in TASKS}, [],
                               {g: v for g, v in mine.items() if g not in TASKS}) for s, mine in sorted(grades.items())])
    total = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("total (autograded + written)"))
    assert total.split()[4:5] == [f"{autograded + written:g}"], total  # ada's column, the first
    _export_totals_carry_the_written_points(course, tmp_path, autograded + written)
    # A regrade of ada (a new hand-in, as a late re-upload would be) keeps what the TA gave.
    again = nbgrader(course, "autograde", ASSIGNMENT, "--student", "ada", "--force")
    assert again.returncode == 0, again.stderr[-2000:]
    assert _manual_grades(course, "ada") == {g: (p, c) for g, (p, c) in WRITTEN.items()}
    _export_totals_carry_the_written_points(course, tmp_path / "after", autograded + written)


def _export_totals_carry_the_written_points(course: Path, folder: Path, expected: float) -> None:
    from autograder.classroom.lms import cli as lms
    from test_lms import canvas_roster, course_points, moodle_worksheet

    folder.mkdir(exist_ok=True)
    out = folder / "canvas.csv"
    assert lms.main(["export", "--lms", "canvas", "--out", str(out), "--folder", str(course),
                     "--roster", str(canvas_roster(folder, points=course_points()))]) == 0
    rows = {r["ID"]: r for r in csv.DictReader(io.StringIO(out.read_text()))}
    assert float(rows["101"][f"{ASSIGNMENT} (4242)"]) == expected
    worksheet = moodle_worksheet(folder, [
        ["Participant 5501", "Ada Lovelace", "ada@uni.example", "Submitted for grading", "-"],
        ["Participant 5502", "Bo Bo", "bo@uni.example", "Submitted for grading", "-"]], maximum=course_points())
    out = folder / "moodle.csv"
    assert lms.main(["export", "--lms", "moodle", "--out", str(out), "--folder", str(course),
                     "--roster", str(worksheet)]) == 0
    rows = {r["Email address"]: r for r in csv.DictReader(io.StringIO(out.read_text()))}
    assert float(rows["ada@uni.example"]["Grade"].replace(",", ".")) == expected
