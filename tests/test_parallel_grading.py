"""Grading a class in parallel (autograder.classroom.engines) into a PostgreSQL gradebook, and its faults.

The server is real: a private PostgreSQL started by autograder.classroom.gradebook_db from the
Debian package's programs (installed by `make test` where it runs as root).
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import pytest

from autograder.classroom import class_round as classroom
from autograder.classroom.class_round import GradebookUnreachable, export_grades, run_class
from autograder.classroom.engines import DaskWorkers
from autograder.classroom.gradebook_db import PostgresServer
from autograder.course.paths import ASSIGNMENT, RELEASE_DIR
from autograder.course.paths import P1_NOTEBOOK as P1
from autograder.course.tasks import TASKS

P1_ZEROS = {g: 0.0 for g, t in TASKS.items() if t.notebook == P1}


def p1(scores: dict) -> dict:
    return {g: scores.get(g) for g in P1_ZEROS}


def test_a_private_postgres_server_keeps_a_gradebook_across_a_restart(tmp_path):
    from nbgrader.api import Gradebook

    server = PostgresServer().start()
    try:
        with Gradebook(server.url) as gradebook:
            gradebook.add_student("ada")
        server.stop()
        assert not server.running()
        server.start()
        with Gradebook(server.url) as gradebook:
            assert [s.id for s in gradebook.students] == ["ada"]
    finally:
        server.remove()
    assert not server.folder.exists()


def test_parallel_grading_refuses_a_gradebook_that_one_writer_at_a_time_may_use(tmp_path):
    with pytest.raises(ValueError, match="PostgreSQL"):
        DaskWorkers(client=None).grade(tmp_path, ["ada"], f"sqlite:///{tmp_path / 'gradebook.db'}")
    with pytest.raises(ValueError, match="PostgreSQL"):
        DaskWorkers(client=None).grade(tmp_path, ["ada"])  # the course's own SQLite file


def test_the_command_line_asks_for_a_shared_gradebook(capsys):
    with pytest.raises(SystemExit):
        classroom.main(["--workers", "2"])
    assert "--db-url postgresql://... or --postgres" in capsys.readouterr().err


def _hanging_release_p1(folder):
    notebook = json.loads((RELEASE_DIR / P1).read_text())
    notebook["cells"].append({"cell_type": "code", "metadata": {}, "execution_count": None, "outputs": [],
                              "source": "while True:\n    pass\n"})
    path = folder / "hang" / P1
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(notebook))
    return path


def _patched_demo_notebooks(monkeypatch, extra: dict):
    original = classroom.demo_notebook
    monkeypatch.setattr(classroom, "demo_notebook",
                        lambda kind, name, scratch: extra[kind] if kind in extra else original(kind, name, scratch))


@pytest.mark.slow
def test_a_killed_worker_is_regraded_once_and_a_hanging_submission_only_times_out(tmp_path, monkeypatch):
    from distributed import Client

    from autograder.classroom.engines import start_local_cluster

    _patched_demo_notebooks(monkeypatch, {"hang": _hanging_release_p1(tmp_path / "handins")})
    students = {"cy": {P1: "release"}, "hang": {P1: "hang"}}
    course = tmp_path / "course"
    with PostgresServer() as server, start_local_cluster(2) as cluster, Client(cluster) as client:
        killed = []

        def kill_cys_worker():
            # once cy's task is running, SIGKILL the worker process that runs it
            while not killed:
                processing = client.processing()
                for address, keys in processing.items():
                    if "grade-cy" in keys:
                        time.sleep(3)  # well into its nbgrader run
                        pid = client.run(os.getpid, workers=[address])[address]
                        os.kill(pid, signal.SIGKILL)
                        killed.append(address)
                        return
                time.sleep(0.2)

        killer = threading.Thread(target=kill_cys_worker, daemon=True)
        killer.start()
        # A kernel runs the hand-ins, so that the hanging one hangs.
        reports = {r.name: r for r in run_class(course, students, DaskWorkers(client), server.url, cell_timeout=20,
                                                         rerun="all_but_studies")}
        killer.join(5)
        grades = export_grades(None, server.url)
    assert killed, "cy's worker was never seen running its task"
    assert p1(reports["cy"].scores) == P1_ZEROS and p1(grades["cy"]) == P1_ZEROS, reports["cy"]
    assert not any(n.startswith(classroom.UNGRADED) for n in reports["cy"].attention), reports["cy"].attention
    assert p1(reports["hang"].scores) == P1_ZEROS and p1(grades["hang"]) == P1_ZEROS, reports["hang"]
    assert any("timeout" in n.lower() for n in reports["hang"].attention), reports["hang"].attention
    for name in students:
        assert (course / "autograded" / name / ASSIGNMENT / P1).exists()
        assert (course / "feedback" / name / ASSIGNMENT / P1.replace(".ipynb", ".html")).exists()


@pytest.mark.slow
def test_a_gradebook_server_stopped_mid_run_loses_nothing_and_the_rerun_completes(tmp_path):
    from distributed import Client

    from autograder.classroom.engines import start_local_cluster

    students = {"cy": {P1: "release"}, "ed": {P1: "release"}}
    course = tmp_path / "course"
    server = PostgresServer().start()
    try:
        with start_local_cluster(1) as cluster, Client(cluster) as client:
            def stop_after_the_first():
                # the first student's files land in the course folder when its task is done
                while not any((course / "autograded").glob(f"*/{ASSIGNMENT}/{P1}")):
                    time.sleep(0.2)
                server.stop(mode="immediate")

            stopper = threading.Thread(target=stop_after_the_first, daemon=True)
            stopper.start()
            with pytest.raises(GradebookUnreachable, match="start its server and run the same command again"):
                run_class(course, students, DaskWorkers(client), server.url)
            stopper.join(5)
            done = [p.parts[-3] for p in (course / "autograded").glob(f"*/{ASSIGNMENT}/{P1}")]
            assert len(done) == 1, done  # the other student's grading failed, and left no file behind
            left = next(s for s in students if s not in done)
            assert not (course / "autograded" / left).exists() and not (course / "feedback" / left).exists()
            server.start()
            reports = {r.name: r for r in run_class(course, students, DaskWorkers(client), server.url)}
        grades = export_grades(None, server.url)
    finally:
        server.remove()
    for name in students:
        assert p1(reports[name].scores) == P1_ZEROS and p1(grades[name]) == P1_ZEROS
        assert (course / "feedback" / name / ASSIGNMENT / P1.replace(".ipynb", ".html")).exists()
