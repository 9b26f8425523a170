"""The kernel of ``nbgrader autograde`` in the sandbox (autograder.kernel_sandbox), shown from inside the kernel.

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
from autograder import kernel_sandbox, sandbox
from autograder.kernel_sandbox import SandboxedKernelManager

REPO = Path(autograder.__file__).resolve().parents[1]
CHECK_MODULE = REPO / "autograder" / "checks" / "test_bc_loss.py"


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


def test_interrupt_and_restart_after_a_dead_kernel(course):
    from autograder.nbgrader_execute import KERNEL_DIED, RestartingExecute

    folder = course / "autograded" / "eve" / "hw1"
    nb = notebook(
        "import time; time.sleep(1000)",
        "print('after the interrupt'); open('kept.txt', 'w').write('kept')",
        "import os; os._exit(1)",
        "import os; print('restarted', os.getuid(), open('kept.txt').read())",
    )
    config = Config()
    config.RestartingExecute.kernel_manager_class = SandboxedKernelManager  # as nbgrader_config.py sets it
    config.RestartingExecute.timeout = 3
    config.RestartingExecute.interrupt_on_timeout = True
    execute = RestartingExecute(config=config)
    execute.preprocess(nb, {"metadata": {"path": str(folder)}, "unique_key": "eve/p1"})
    # The interrupt reached the kernel: the sleep ended in KeyboardInterrupt, and the next cell ran.
    assert "KeyboardInterrupt" in errors(nb.cells[0]), nb.cells[0].outputs
    assert text(nb.cells[1]) == "after the interrupt\n"
    assert any(o.get("evalue") == KERNEL_DIED for o in nb.cells[2].outputs)
    # The new kernel is sandboxed too, on the same private copy.
    assert text(nb.cells[3]) == "restarted 65534 kept\n"
    assert not (folder / "kept.txt").exists()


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
