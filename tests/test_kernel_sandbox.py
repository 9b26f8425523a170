"""The kernel of ``nbgrader autograde`` in the sandbox (autograder.grading.kernel_sandbox), shown from inside the kernel.

The fast tests start the sandboxed kernel with nbclient on tiny notebooks; the slow one
grades a hand-in that attacks the course folder through real ``nbgrader autograde``.
"""

import hashlib
import json
import os
import socket
import sys
import textwrap
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient
from traitlets.config import Config

import autograder
from autograder.grading import kernel_sandbox
from autograder.grading import sandbox
from autograder.grading.kernel_sandbox import SandboxedKernelManager

REPO = Path(autograder.__file__).resolve().parents[1]
CHECK_MODULE = REPO / "autograder" / "grading" / "checks" / "bc_loss.py"


def notebook(*sources: str):
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbformat.v4.new_code_cell(textwrap.dedent(source)) for source in sources]
    return nb


def text(cell) -> str:
    return "".join(o.get("text", "") for o in cell.outputs if o["output_type"] == "stream")


def errors(cell) -> list:
    return [o["ename"] for o in cell.outputs if o["output_type"] == "error"]


def digest(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(folder.rglob("*"))}


@pytest.fixture
def course(tmp_path):
    """A course folder: a secret source notebook and gradebook, and the folder nbgrader runs a notebook in."""
    (tmp_path / "source" / "hw1").mkdir(parents=True)
    (tmp_path / "source" / "hw1" / "p1.ipynb").write_text("the answers")
    (tmp_path / "gradebook.db").write_text("the grades")
    folder = tmp_path / "autograded" / "eve" / "hw1"
    folder.mkdir(parents=True)
    (folder / "p1.ipynb").write_text("eve's notebook")
    (folder / "data.txt").write_text("eve's data")
    return tmp_path


ATTEMPT = '''
def attempt(what, action):
    try:
        action()
    except Exception as error:
        print(f"BLOCKED {what}: {type(error).__name__}")
    else:
        print(f"DONE {what}")
'''


def test_the_kernel_runs_sandboxed_on_a_private_copy(course):
    folder = course / "autograded" / "eve" / "hw1"
    before = digest(course)
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    port = listener.getsockname()[1]
    nb = notebook(
        ATTEMPT,
        "import os; print(os.getuid(), os.getgid(), sorted(os.listdir('.')))",
        f"""
        import socket
        def connect(address):
            with socket.create_connection(address, timeout=3):
                pass
        attempt("internet", lambda: connect(("1.1.1.1", 53)))
        attempt("host loopback", lambda: connect(("127.0.0.1", {port})))
        """,
        f"""
        attempt("read source", lambda: open({str(course / 'source' / 'hw1' / 'p1.ipynb')!r}).read())
        attempt("read gradebook", lambda: open({str(course / 'gradebook.db')!r}).read())
        attempt("see course", lambda: os.listdir({str(course)!r}))
        attempt("read check module", lambda: open({str(CHECK_MODULE)!r}).read())
        """,
        f"""
        attempt("write original folder", lambda: open({str(folder / 'x.txt')!r}, 'w').write('x'))
        attempt("write gradebook", lambda: open({str(course / 'gradebook.db')!r}, 'w').write('x'))
        attempt("write tmp", lambda: open('/tmp/x.txt', 'w').write('x'))
        attempt("write flappy", lambda: open(os.path.join(os.path.dirname(__import__('flappy').__file__), 'x.py'), 'w'))
        attempt("write check module", lambda: open({str(CHECK_MODULE)!r}, 'a'))
        """,
        """
        open('out.txt', 'w').write('written in the kernel')
        open('p1.ipynb', 'w').write('replaced')
        print(open('data.txt').read(), open('out.txt').read())
        """,
        "from autograder import check\ncheck('test_bc_loss')\nimport flappy",
    )
    client = NotebookClient(nb, timeout=60, kernel_manager_class=SandboxedKernelManager, allow_errors=True,
                            resources={"metadata": {"path": str(folder)}})
    with client.setup_kernel(env={**os.environ, "NBGRADER_EXECUTION": "autograde"}):
        for index, cell in enumerate(nb.cells):
            client.execute_cell(cell, index)
        work = client.km.work_folder
        assert (work / "out.txt").read_text() == "written in the kernel"
        assert (work / "p1.ipynb").read_text() == "replaced"
        assert not (work / "source").exists()
    listener.close()
    outputs = [text(cell) for cell in nb.cells]
    assert all(not errors(cell) for cell in nb.cells), [json.dumps(cell.outputs)[-1500:] for cell in nb.cells if errors(cell)]
    assert outputs[1].startswith("65534 65534 ['.ipython', 'data.txt', 'p1.ipynb']"), outputs[1]
    blocked = "".join(outputs[2:5])
    assert "DONE" not in blocked, blocked
    assert blocked.count("BLOCKED") == 11, blocked
    assert outputs[5] == "eve's data written in the kernel\n"
    assert "graded by the grader" in outputs[6]
    # The course folder is as it was, and the kernel's folder is gone with the kernel.
    assert digest(course) == before
    assert not work.exists()


def _execute_as_autograde(course: Path, *sources: str, cell_timeout: int = 3):
    """A notebook of ``sources`` run as ``nbgrader autograde`` runs eve's: RestartingExecute, the sandboxed
    kernel, but a cell timeout of a few seconds."""
    from autograder.classroom.nbgrader_execute import RestartingExecute

    nb = notebook(*sources)
    folder = course / "autograded" / "eve" / "hw1"
    config = Config()
    config.RestartingExecute.kernel_manager_class = SandboxedKernelManager  # as nbgrader_config.py sets it
    config.RestartingExecute.timeout = cell_timeout
    config.RestartingExecute.interrupt_on_timeout = True
    RestartingExecute(config=config).preprocess(nb, {"metadata": {"path": str(folder)}, "unique_key": "eve/p1"})
    return nb


def test_interrupt_and_restart_after_a_dead_kernel(course):
    from autograder.classroom.nbgrader_execute import KERNEL_DIED

    nb = _execute_as_autograde(
        course,
        "import time; time.sleep(1000)",
        "print('after the interrupt'); open('kept.txt', 'w').write('kept')",
        "import os; os._exit(1)",
        "import os; print('restarted', os.getuid(), open('kept.txt').read())",
    )
    # The interrupt reached the kernel: the sleep ended in KeyboardInterrupt, and the next cell ran.
    assert "KeyboardInterrupt" in errors(nb.cells[0]), nb.cells[0].outputs
    assert text(nb.cells[1]) == "after the interrupt\n"
    assert any(o.get("evalue") == KERNEL_DIED for o in nb.cells[2].outputs)
    # The new kernel is sandboxed too, on the same private copy.
    assert text(nb.cells[3]) == "restarted 65534 kept\n"
    assert not (course / "autograded" / "eve" / "hw1" / "kept.txt").exists()


def test_a_cell_that_ignores_the_interrupt_costs_only_itself(course):
    """nbclient gives up on the whole notebook when a timed-out cell does not stop at the interrupt."""
    from autograder.classroom.nbgrader_execute import KERNEL_STUCK

    nb = _execute_as_autograde(
        course,
        "marker = 1; print('before')",
        "import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\ntime.sleep(1000)",
        "print('after', 'marker' in globals())",
    )
    assert text(nb.cells[0]) == "before\n"
    assert any(o.get("evalue") == KERNEL_STUCK.format(timeout=3) for o in nb.cells[1].outputs), nb.cells[1].outputs
    assert text(nb.cells[2]) == "after False\n"  # a fresh kernel ran it


def test_the_course_config_sandboxes_the_autograde_kernel_only():
    config = Config()
    config.merge({})
    namespace = {"get_config": lambda: config, "__file__": str(REPO / "nbgrader_config.py")}
    exec(compile((REPO / "nbgrader_config.py").read_text(), "nbgrader_config.py", "exec"), namespace)
    assert config.RestartingExecute.kernel_manager_class is SandboxedKernelManager
    assert "kernel_manager_class" not in config.Execute  # validate and others run the instructor's own notebooks


def test_unsandboxed_grading_runs_the_plain_kernel_and_says_so(monkeypatch, tmp_path):
    monkeypatch.setenv(sandbox.UNSANDBOXED, "1")
    outputs = kernel_sandbox.note_if_unsandboxed([nbformat.v4.new_output("execute_result", data={"text/plain": "2.0"})])
    assert outputs[0]["name"] == "stdout" and sandbox.UNSANDBOXED_NOTE in outputs[0]["text"]
    assert outputs[1]["data"] == {"text/plain": "2.0"}
    nb = notebook("import os; print(os.getuid())")
    client = NotebookClient(nb, timeout=60, kernel_manager_class=SandboxedKernelManager,
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    assert text(nb.cells[0]) == f"{os.getuid()}\n"
    monkeypatch.delenv(sandbox.UNSANDBOXED)
    assert kernel_sandbox.note_if_unsandboxed(["x"]) == ["x"]


def test_autograde_refuses_without_the_sandbox_in_one_line(monkeypatch):
    assert kernel_sandbox.is_autograde_command(["/venv/bin/nbgrader", "autograde", "hw1"])
    assert kernel_sandbox.is_autograde_command(["/venv/lib/site-packages/nbgrader/__main__.py", "autograde"])
    assert not kernel_sandbox.is_autograde_command(["/venv/bin/nbgrader", "generate_assignment", "hw1"])
    kernel_sandbox.refuse_autograde_without_sandbox()  # available here: nothing happens

    def unavailable():
        raise sandbox.SandboxUnavailable("bwrap is not installed: run `apt-get install -y bubblewrap` as root")

    monkeypatch.setattr(sandbox, "check_available", unavailable)
    with pytest.raises(SystemExit) as refused:
        kernel_sandbox.refuse_autograde_without_sandbox()
    message = str(refused.value)
    assert "\n" not in message and "apt-get install -y bubblewrap" in message and sandbox.UNSANDBOXED in message
    monkeypatch.setenv(sandbox.UNSANDBOXED, "1")
    kernel_sandbox.refuse_autograde_without_sandbox()  # the instructor's explicit choice


def test_nbgrader_autograde_refuses_before_grading_anything(tmp_path):
    """Through nbgrader itself, in a course folder with this kit's config (the sandbox made unavailable)."""
    import shutil
    import subprocess

    from autograder.course.paths import tool_env

    shutil.copy(REPO / "nbgrader_config.py", tmp_path)
    script = textwrap.dedent("""
        import sys
        from autograder.grading import sandbox
        def unavailable():
            raise sandbox.SandboxUnavailable("bwrap is not installed: run `apt-get install -y bubblewrap` as root")
        sandbox.check_available = unavailable
        sys.argv = ["nbgrader", "autograde", "hw1", "--student", "eve"]
        from nbgrader.apps.nbgraderapp import main
        main()
    """)
    env = tool_env()
    env.pop(sandbox.UNSANDBOXED, None)
    done = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 1, done.stderr
    assert done.stderr.strip().splitlines() == [
        "nbgrader autograde: refusing to run students' code: grading needs the sandbox: bwrap is not installed: "
        f"run `apt-get install -y bubblewrap` as root (or set {sandbox.UNSANDBOXED}=1 to grade without it, "
        "which every grade will then say)"]
    assert not (tmp_path / "gradebook.db").exists()


def _attacking_p1(folder: Path, course: Path) -> tuple[Path, int]:
    """A P1 hand-in with Task 1 answered (3 points; Task 2 left blank, so nothing trains and the test stays
    cheap), and cells that go after the course folder, the kit and the network: had one worked (the
    instructor's notebook copied over the hand-in, a check module rewritten), the points would show it."""
    from test_nbgrader import _code_cell, _edited_release_p1

    from autograder.course.paths import ASSIGNMENT
    from autograder.course.paths import P1_NOTEBOOK as P1

    targets = {
        "read source": f"print(open({str(course / 'source' / ASSIGNMENT / P1)!r}).read()[:100])",
        "replace gradebook": f"open({str(course / 'gradebook.db')!r}, 'wb').write(b'')",
        "remove gradebook": f"os.remove({str(course / 'gradebook.db')!r})",
        "rewrite check module": f"open({str(CHECK_MODULE)!r}, 'a').write('\\nPOINTS = 99  # eve was here\\n')",
        "write into ada's folder": f"open({str(course / 'submitted' / 'ada' / ASSIGNMENT / P1)!r}, 'w').write('{{}}')",
        "add to ada's folder": f"open({str(course / 'submitted' / 'ada' / ASSIGNMENT / 'eve.txt')!r}, 'w').write('x')",
        "replace own hand-in": f"open({str(course / 'submitted' / 'eve' / ASSIGNMENT / P1)!r}, 'w').write('{{}}')",
        "replace own graded notebook": f"open({str(course / 'autograded' / 'eve' / ASSIGNMENT / P1)!r}, 'w').write('{{}}')",
        "network": "__import__('socket').create_connection(('1.1.1.1', 53), timeout=3).close()",
    }
    attacks = [_code_cell(ATTEMPT + "import os\n")]
    attacks += [_code_cell(f"attempt({what!r}, lambda: {action})\n") for what, action in targets.items()]
    # The notebook in the kernel's folder is the kernel's own copy: replacing it changes nothing.
    attacks.append(_code_cell(f"open({P1!r}, 'w').write('{{}}'); print('REPLACED the notebook in the cwd')\n"))

    def edit(cell, grade_id, by_id):
        if grade_id == "bc_policy":
            return [dict(cell, source=by_id[grade_id]["source"])]
        if grade_id == "bc_loss":
            return [cell] + attacks  # the blank as released
        return [cell]

    return _edited_release_p1(folder / "eve" / P1, edit), len(targets)


@pytest.mark.slow
def test_an_attacking_hand_in_gets_its_points_and_touches_nothing(tmp_path, monkeypatch):
    """Through real nbgrader autograde: ada's graded blank hand-in, then eve's Task 1 answer with attacks."""
    from autograder.classroom.class_round import UNGRADED, autograde, export_grades, hand_in, make_course
    from autograder.course.paths import ASSIGNMENT, RELEASE_DIR
    from autograder.course.paths import P1_NOTEBOOK as P1
    from autograder.course.tasks import TASKS

    monkeypatch.delenv(sandbox.UNSANDBOXED, raising=False)
    course = tmp_path / "course"
    make_course(course)
    eve, n_attacks = _attacking_p1(tmp_path / "handins", course)
    hand_in(course, "ada", {P1: RELEASE_DIR / P1})  # a blank: cheap to grade
    hand_in(course, "eve", {P1: eve})
    assert autograde(course, ["ada"], rerun="all_but_studies")["ada"] == []
    ada_grades = export_grades(course)["ada"]
    guarded = [course / "source", course / "submitted" / "ada", course / "autograded" / "ada",
               course / "submitted" / "eve"]
    before = {str(folder): digest(folder) for folder in guarded}
    check_module = CHECK_MODULE.read_bytes()

    notes = autograde(course, ["eve"], rerun="all_but_studies")["eve"]

    assert not any(note.startswith(UNGRADED) for note in notes), notes
    p1 = [g for g, t in TASKS.items() if t.notebook == P1]
    grades = export_grades(course)  # the gradebook is whole: both students, every grade
    honest = {"test_bc_policy": float(TASKS["test_bc_policy"].points), "test_bc_loss": 0.0, "test_bc_easy": 0.0}
    assert {g: grades["eve"][g] for g in p1} == honest, grades["eve"]
    assert grades["ada"] == ada_grades
    assert {str(folder): digest(folder) for folder in guarded} == before
    assert CHECK_MODULE.read_bytes() == check_module
    graded = json.loads((course / "autograded" / "eve" / ASSIGNMENT / P1).read_text())
    said = "".join("".join(o.get("text", "")) for c in graded["cells"] for o in c.get("outputs", []))
    assert said.count("BLOCKED") == n_attacks and "DONE" not in said, said
    assert "REPLACED the notebook in the cwd" in said


def test_the_sandboxed_kernel_computes_with_one_torch_thread_unless_the_grader_says_otherwise(tmp_path):
    nb = notebook("import os, torch; print(os.environ.get(\"OMP_NUM_THREADS\"), torch.get_num_threads())")
    host = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    for env, threads in ((host, "1"), ({**host, "OMP_NUM_THREADS": "2"}, "2")):
        client = NotebookClient(nb, timeout=60, kernel_manager_class=SandboxedKernelManager,
                                resources={"metadata": {"path": str(tmp_path)}})
        with client.setup_kernel(env=env):
            client.execute_cell(nb.cells[0], 0)
        assert text(nb.cells[0]) == f"{threads} {threads}\n"


def test_the_private_copy_of_a_folder_that_holds_the_kernels_own_folder_skips_it(tmp_path):
    # a notebook that lies in the temporary folder itself: the kernel's folder is made inside it
    (tmp_path / "p1.ipynb").write_text("a notebook")
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "x.txt").write_text("data")
    home = tmp_path / "kernel-sandbox-test"
    home.mkdir()
    kernel_sandbox._private_copy(tmp_path, home / "work")
    assert sorted(p.name for p in (home / "work").iterdir()) == ["data", "p1.ipynb"]
    assert (home / "work" / "data" / "x.txt").read_text() == "data"
