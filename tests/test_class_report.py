"""The class report's page and the grader's figure of the episodes, from data (the browser tests open them)."""

from __future__ import annotations

import json
import re

import numpy as np

from autograder.classroom.class_report import ClassData, causes, graded_messages, render
from autograder.course.tasks import TASKS


def _graded_cell(grade_id: str, lines: list[str]) -> dict:
    return {"cell_type": "code", "metadata": {"nbgrader": {"grade_id": grade_id, "grade": True}},
            "outputs": [{"output_type": "stream", "name": "stdout",
                         "text": "".join(f"- {line}\n" for line in lines) + f"{grade_id}: 0 / 3 points\n"}]}


def test_the_graders_lines_are_read_from_the_graded_cells_and_grouped_by_cause_numbers_aside():
    notebook = {"cells": [_graded_cell("test_bc_policy", ["returned values in [-16.57, 15.88]",
                                                         "measured by the grader: BC flew 50 episodes"]),
                          {"cell_type": "markdown", "metadata": {}, "source": "- not the grader's"}]}
    assert graded_messages(notebook) == {"test_bc_policy": ["returned values in [-16.57, 15.88]",
                                                            "measured by the grader: BC flew 50 episodes"]}
    data = ClassData(["ada", "bo", "cy"], {}, {
        "bo": {"test_bc_policy": ["returned values in [-16.57, 15.88]"]},
        "cy": {"test_bc_policy": ["returned values in [-2.1, 3.0]", "measured by the grader: x"]},
        "ada": {"test_bc_loss": ["the loss is a sum"]}})
    grouped = causes(data)
    assert grouped["test_bc_policy"] == [("returned values in [-16.57, 15.88]", ["bo", "cy"])]
    assert grouped["test_bc_loss"] == [("the loss is a sum", ["ada"])]


def test_the_page_names_everything_from_the_data_and_asks_for_nothing(tmp_path):
    page = tmp_path / "reports" / "hw1.html"
    feedback = tmp_path / "feedback" / "ada" / "hw1" / "p1_behaviour_cloning.html"
    grades = {"ada": {g: float(t.points) for g, t in TASKS.items()}, "bo": {g: None for g in TASKS}}
    data = ClassData(["ada", "bo"], grades, {"bo": {"test_bc_policy": ["<script>alert(1)</script>"]}},
                     {"bo": ["not graded: autograde exited with status 1"]}, {"ada": [feedback], "bo": []},
                     [("ada", "bo", 0.91)], [("ada", "p1_behaviour_cloning.ipynb")])
    text = render(data, page)
    assert "<script>" not in text and "&lt;script&gt;" in text  # a student's words are shown, never run
    assert 'href="../feedback/ada/hw1/p1_behaviour_cloning.html"' in text
    assert "not graded: autograde exited with status 1" in text and "ada ~ bo" in text and "0.91" in text
    assert f"{sum(t.points for t in TASKS.values()):g} / {sum(t.points for t in TASKS.values()):g}" in text
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", text)  # nothing from the network
    assert "default-src 'none'" in text  # and the browser is told so


def test_the_graders_figure_is_drawn_from_measured_data_and_survives_the_training_cache(midpoint_policy):
    from autograder.grading.measurements import figure_png, flight_figure
    from autograder.grading.training_cache import _read_result, _saved_result
    from flappy import evaluate

    result = evaluate(midpoint_policy, "hard", 8, seed=1, progress=False, record_paths=True)
    data = flight_figure(result, 750.0, "a stand-in")
    worst = int(np.argmin(result.lengths))
    assert data["lengths"] == result.lengths.tolist() and data["pass_mark"] == 750.0
    assert data["worst"]["episode"] == worst and data["worst"]["ending"] == result.episode_endings()[worst]
    assert len(data["worst"]["flown"]) == len(result.paths[worst][::2])
    assert data["worst"]["expert"] and data["worst"]["pipes"]
    again = flight_figure(_read_result(json.loads(json.dumps(_saved_result(result)))), 750.0, "a stand-in")
    assert again == data  # read back from the cache, the same figure
    png = figure_png(data)
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) < 60_000
    card = figure_png(None, "Problem 2 is not finished")
    assert card[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(json.dumps(data)) < 20_000  # small enough for every report and results.json that carries it


def test_a_hand_in_nbgrader_counts_late_is_listed_for_a_person(tmp_path):
    """nbgrader's own lateness (the hand-in's time, from the LMS's record, against the due date) reaches the page."""
    from datetime import datetime, timedelta

    from nbgrader.api import Gradebook

    from autograder.classroom.class_report import _gradebook, _late_in_the_gradebook

    due = datetime(2026, 12, 1, 12, 0)
    with Gradebook(f"sqlite:///{tmp_path / 'gradebook.db'}") as gradebook:
        gradebook.add_assignment("hw1", duedate=due)
        for student, handed in (("ada", due - timedelta(hours=1)), ("bo", due + timedelta(hours=3))):
            gradebook.add_student(student)
            gradebook.add_submission("hw1", student, timestamp=handed)
    with _gradebook(tmp_path, None) as reopened:  # the course's gradebook, as read_class opens it
        assert _late_in_the_gradebook(reopened) == {
            "bo": ["handed in 3.0 h after the due date (nbgrader's late penalty applies, if the course set one)"]}
