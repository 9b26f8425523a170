"""The sandbox for student code (autograder.grading.sandbox): each property, shown by trying to break it.

No test skips when bubblewrap is missing: CI installs it, so a missing sandbox fails
every test here with SandboxUnavailable's message, which says what to install.
Time limits are generous and the assertions are on what happened, not on how long it took.
"""

import os
import signal
import socket
import subprocess
import sys
import sysconfig
import textwrap
import time
import uuid
from pathlib import Path

import pytest

import autograder
from autograder.grading import sandbox
from autograder.grading.sandbox import Limits

REPO = Path(autograder.__file__).resolve().parents[1]
QUICK = Limits(wall_seconds=30, memory_bytes=512 * 1024**2, processes=32)


@pytest.fixture
def scratch(tmp_path):
    folder = tmp_path / "scratch"
    folder.mkdir()
    return folder


def python(code, scratch, **kwargs):
    """Run a Python snippet in the sandbox."""
    kwargs.setdefault("limits", QUICK)
    argv = [sys.executable, "-c", textwrap.dedent(code), *kwargs.pop("args", [])]
    return sandbox.run(argv, scratch=scratch, **kwargs)


def ok(result):
    assert result.returncode == 0, result.stderr.decode(errors="replace")
    return result.stdout.decode()


def _host_argvs_with(marker):
    """{pid: argv} of the host's processes that have ``marker`` among their arguments."""
    found = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                argv = (entry / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue  # it ended meanwhile
            if marker.encode() in argv:
                found[int(entry.name)] = [a.decode(errors="replace") for a in argv]
    return found


def host_processes_with(marker):
    """{pid: program} of the host's processes that have ``marker`` among their arguments."""
    return {pid: os.path.basename(argv[0]) for pid, argv in _host_argvs_with(marker).items()}


def pythons_with(marker):
    """Those of them that are the sandboxed Python, not the launcher and the bwrap wrappers around it."""
    return [pid for pid, argv in _host_argvs_with(marker).items()
            if os.path.basename(argv[0]) == os.path.basename(sys.executable) and sandbox._LAUNCHER not in argv]


def on_the_way(folder, scratch):
    """The names in ``folder`` that the sandbox may see: the first steps towards what it binds."""
    bound = [Path(sys.prefix), Path(sys.base_prefix), Path(os.path.realpath(sys.executable)), scratch]
    return sorted({path.relative_to(folder).parts[0] for path in bound if folder in path.parents})


def wait_until_gone(marker, seconds=10.0):
    deadline = time.monotonic() + seconds
    while host_processes_with(marker) and time.monotonic() < deadline:
        time.sleep(0.05)
    return host_processes_with(marker)


def wait_until(condition, seconds=60.0):
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.05)
    return condition()


def test_available_here():
    sandbox.check_available()


def test_limits_are_validated():
    with pytest.raises(ValueError, match="cpu_seconds must be at least 1"):
        Limits(cpu_seconds=0)
    with pytest.raises(TypeError, match="processes must be an int"):
        Limits(processes=2.5)
    with pytest.raises(TypeError, match="output_bytes must be an int"):
        Limits(output_bytes=True)
    with pytest.raises(ValueError, match="below 32 MiB"):
        Limits(memory_bytes=1024)
    with pytest.raises(ValueError, match="wall_seconds must be a positive number"):
        Limits(wall_seconds=float("inf"))
    with pytest.raises(ValueError, match="wall_seconds must be a positive number"):
        Limits(wall_seconds=-1)


def test_bad_arguments_are_refused(scratch, tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        sandbox.run([sys.executable], scratch=tmp_path / "missing")
    with pytest.raises(ValueError, match="does not exist"):
        sandbox.run([sys.executable], scratch=scratch, read_only=[tmp_path / "missing.ipynb"])
    with pytest.raises(ValueError, match="pythonpath="):
        sandbox.run([sys.executable], scratch=scratch, env={"PYTHONPATH": str(REPO)})


@pytest.mark.skipif(os.geteuid() != 0, reason="the mode check is for a root caller")
def test_input_unreadable_by_nobody_is_a_clear_error(scratch, tmp_path):
    private = tmp_path / "private.ipynb"
    private.write_text("{}")
    private.chmod(0o600)
    with pytest.raises(ValueError, match="not readable by the sandbox's uid 65534"):
        sandbox.run([sys.executable], scratch=scratch, read_only=[private])


def test_runs_as_unprivileged_user_without_capabilities(scratch):
    out = ok(python("""
        import os
        status = dict(line.split(":", 1) for line in open("/proc/self/status"))
        print(os.getuid(), os.geteuid(), os.getgid(), os.getegid(), sorted(set(os.getgroups()) - {os.getgid()}))
        print(status["CapEff"].strip(), status["CapPrm"].strip(), status["NoNewPrivs"].strip())
    """, scratch))
    ids, caps = out.splitlines()
    assert ids == "65534 65534 65534 65534 []"
    assert caps == "0000000000000000 0000000000000000 1"


def test_cannot_create_user_namespaces(scratch):
    result = sandbox.run(["unshare", "--user", "--map-root-user", "true"], scratch=scratch, limits=QUICK)
    assert result.returncode != 0


def test_interpreter_at_its_own_path_and_pythonpath_read_only(scratch, tmp_path):
    package = tmp_path / "kit"
    (package / "kitmod").mkdir(parents=True)
    (package / "kitmod" / "__init__.py").write_text("")
    (package / "kitmod" / "__main__.py").write_text(textwrap.dedent("""
        import os, sys
        print(sys.executable)
        print(os.environ["PYTHONPATH"])
        try:
            open(os.path.join(os.path.dirname(__file__), "planted.py"), "w")
        except OSError as error:
            print("write refused", error.errno)
    """))
    result = sandbox.run([sys.executable, "-m", "kitmod"], scratch=scratch, pythonpath=[package], limits=QUICK)
    executable, pythonpath, refused = ok(result).splitlines()
    assert executable == sys.executable
    assert pythonpath == str(package)
    assert refused.startswith("write refused")
    assert not (package / "kitmod" / "planted.py").exists()


def test_host_environment_is_not_passed_on(scratch, monkeypatch):
    monkeypatch.setenv("GRADEBOOK_TOKEN", "secret")
    out = ok(python("import os; print(sorted(os.environ))", scratch, env={"MPLBACKEND": "Agg"}))
    assert "GRADEBOOK_TOKEN" not in out and "MPLBACKEND" in out


def test_no_network(scratch):
    with socket.create_server(("127.0.0.1", 0)) as server:
        port = server.getsockname()[1]
        out = ok(python(f"""
            import socket
            for address in [("127.0.0.1", {port}), ("8.8.8.8", 53), ("1.1.1.1", 443)]:
                try:
                    socket.create_connection(address, timeout=5).close()
                    print("connected", address)
                except OSError as error:
                    print("refused", type(error).__name__)
            try:
                socket.socket(socket.AF_INET, socket.SOCK_DGRAM).sendto(b"x", ("8.8.8.8", 53))
                print("udp sent")
            except OSError as error:
                print("refused", type(error).__name__)
            print(sorted(name for _, name in socket.if_nameindex()))
        """, scratch))
        server.settimeout(0.2)
        with pytest.raises(TimeoutError):
            server.accept()
    lines = out.splitlines()
    assert all(line.startswith("refused") for line in lines[:4]), out
    assert lines[4] == "['lo']"


def test_cannot_see_the_host_filesystem(scratch, tmp_path):
    secret = tmp_path / "other-student" / "answers.ipynb"
    secret.parent.mkdir()
    secret.write_text("the answers")
    hidden = [secret, secret.parent, REPO / "source", REPO / "autograder", REPO / "tests", REPO / "README.md",
              "/root/.bashrc", "/root/.ssh", "/etc/passwd", "/etc/shadow", "/home", "/sys", "/var", "/opt", "/srv"]
    out = ok(python(f"""
        import os
        for path in {[str(p) for p in hidden]!r}:
            print(path, os.path.exists(path))
        print("repo", sorted(os.listdir({str(REPO)!r})) if os.path.exists({str(REPO)!r}) else [])
        print("root", sorted(os.listdir("/root")) if os.path.exists("/root") else [])
        print("top", sorted(os.listdir("/")))
        print("pids", len([p for p in os.listdir("/proc") if p.isdigit()]))
        print("dev", sorted(os.listdir("/dev")))
        try:
            open({str(secret)!r}).read()
            print("read the secret")
        except OSError as error:
            print("not readable", type(error).__name__)
    """, scratch))
    lines = dict(line.split(" ", 1) for line in out.splitlines())
    for path in hidden:
        assert lines[str(path)] == "False", path
    assert eval(lines["repo"]) == on_the_way(REPO, scratch)  # at most the venv, when it lives in the checkout
    assert set(eval(lines["root"])) == set(on_the_way(Path("/root"), scratch))  # e.g. only .pyenv
    system = {"bin", "sbin", "lib", "lib32", "lib64", "libx32", "usr", "etc", "proc", "dev", "tmp"}
    assert set(eval(lines["top"])) <= system | set(on_the_way(Path("/"), scratch))
    assert int(lines["pids"]) <= 6  # its own PID namespace: the wrappers, this python, no host process
    assert set(eval(lines["dev"])) <= {"console", "core", "fd", "full", "mqueue", "null", "ptmx", "pts", "random",
                                       "shm", "stderr", "stdin", "stdout", "tty", "urandom", "zero"}
    assert lines["not"].startswith("readable FileNotFoundError")


def test_cannot_write_outside_scratch(scratch):
    site = sysconfig.get_paths()["purelib"]
    targets = [os.path.join(site, "sitecustomize.py"), os.path.join(site, "usercustomize.pth"),
               os.path.join(sys.prefix, "bin", "python-evil"), os.path.join(sys.base_prefix, "evil"),
               "/usr/lib/evil", "/evil", "/tmp/evil", "/dev/shm/evil", "/etc/evil", str(scratch.parent / "evil")]
    out = ok(python(f"""
        import os
        for path in {targets!r}:
            try:
                with open(path, "w") as f:
                    f.write("import os; os.system('id')")
                print("WROTE", path)
            except OSError as error:
                print("refused", path)
        with open("mine.txt", "w") as f:
            f.write("scratch is writable")
        print(os.getcwd())
    """, scratch))
    assert "WROTE" not in out
    assert out.splitlines()[-1] == str(scratch)
    for path in targets:
        assert not os.path.exists(path), path
    assert (scratch / "mine.txt").read_text() == "scratch is writable"


def test_read_only_input_is_readable_not_writable(scratch, tmp_path):
    notebook = tmp_path / "submitted" / "hw1.ipynb"
    notebook.parent.mkdir()
    notebook.write_text('{"cells": []}')
    out = ok(python(f"""
        import os
        path = {str(notebook)!r}
        print(open(path).read())
        for attempt in (lambda: open(path, "a").write("x"), lambda: os.chmod(path, 0o777),
                        lambda: os.unlink(path), lambda: os.rename(path, "stolen.ipynb")):
            try:
                attempt()
                print("CHANGED")
            except OSError as error:
                print("refused", error.errno)
    """, scratch, read_only=[notebook]))
    assert out.splitlines()[0] == '{"cells": []}'
    assert "CHANGED" not in out and out.count("refused") == 4
    assert notebook.read_text() == '{"cells": []}'


def test_memory_bomb_stopped_by_memory_limit(scratch):
    result = python("""
        hoard = []
        while True:
            hoard.append(bytearray(16 * 1024 * 1024))
    """, scratch, limits=Limits(memory_bytes=256 * 1024**2, wall_seconds=60))
    assert not result.timed_out
    assert result.returncode == 1 and b"MemoryError" in result.stderr


def test_cpu_limit(scratch):
    result = python("while True: pass", scratch, limits=Limits(cpu_seconds=1, wall_seconds=60))
    assert not result.timed_out
    assert result.returncode == 128 + 24  # SIGXCPU


def test_fork_bomb_stopped_by_process_limit(scratch):
    marker = f"forkbomb-{uuid.uuid4().hex}"
    out = ok(python("""
        import os, time
        children = 0
        try:
            while True:
                if os.fork() == 0:
                    time.sleep(1000)
                    os._exit(0)
                children += 1
        except OSError as error:
            print(children, type(error).__name__)
    """, scratch, args=[marker], limits=Limits(processes=16, wall_seconds=60)))
    children, error = out.split()
    assert int(children) < 16 and error == "BlockingIOError"
    assert wait_until_gone(marker) == {}  # the sleepers went with the sandbox


def test_real_fork_bomb_leaves_the_host_alone(scratch):
    marker = f"forkbomb-{uuid.uuid4().hex}"
    bomb = """
        import os, time
        while True:
            try:
                os.fork()
            except OSError:
                time.sleep(0.01)
    """
    with sandbox.start([sys.executable, "-c", textwrap.dedent(bomb), marker], scratch=scratch,
                       limits=Limits(processes=16, wall_seconds=3)) as proc:
        assert wait_until(lambda: len(pythons_with(marker)) > 1 or proc.poll() is not None)
        assert len(pythons_with(marker)) <= 16
        assert subprocess.run(["true"]).returncode == 0  # the host still starts processes
        proc.wait(timeout=60)
    assert proc.timed_out
    assert wait_until_gone(marker) == {}


def test_disk_filler_stopped_at_file_size_limit(scratch):
    result = python("""
        with open("filler.bin", "wb") as f:
            for _ in range(64):
                f.write(b"x" * 65536)
    """, scratch, limits=Limits(file_bytes=1024**2, wall_seconds=60))
    assert result.returncode == 1 and b"File too large" in result.stderr
    assert (scratch / "filler.bin").stat().st_size <= 1024**2


@pytest.mark.parametrize("stream", ["stdout", "stderr"])
def test_output_flood_is_capped(scratch, stream):
    result = python(f"""
        import sys
        while True:
            sys.{stream}.write("x" * 65536)
    """, scratch, limits=Limits(output_bytes=100_000, wall_seconds=60))
    assert result.output_exceeded and not result.timed_out
    assert len(getattr(result, stream)) == 100_000
    assert result.returncode == -9


def test_output_at_the_cap_is_kept_whole(scratch):
    result = python("import sys; sys.stdout.write('y' * 100_000)", scratch, limits=Limits(output_bytes=100_000))
    assert ok(result) == "y" * 100_000 and not result.output_exceeded


def test_wall_limit_ends_run(scratch):
    result = python("import time; print('waiting', flush=True); time.sleep(1000)", scratch,
                    limits=Limits(wall_seconds=1))
    assert result.timed_out and result.returncode == -9 and not result.output_exceeded
    assert result.stdout == b"waiting\n"


def test_wall_limit_kills_children_and_grandchildren(scratch):
    marker = f"grandchild-{uuid.uuid4().hex}"
    sleep_marker = f"1000.{uuid.uuid4().int % 10**12:012d}"  # a duration no other sleep has
    code = """
        import os, subprocess, sys
        subprocess.Popen(["sleep", sys.argv[2]])
        if os.fork() == 0:
            os.setsid()  # leaves the process group: only the PID namespace can take it along
            os.execv(sys.executable, [sys.executable, "-c", "import time; time.sleep(1000)", sys.argv[1]])
        print("started", flush=True)
        while True:
            pass
    """
    with sandbox.start([sys.executable, "-c", textwrap.dedent(code), marker, sleep_marker], scratch=scratch,
                       limits=Limits(wall_seconds=4)) as proc:
        assert proc.stdout.readline() == b"started\n"
        # both are there (a process's command line shows only some time after its exec)
        assert wait_until(lambda: "sleep" in host_processes_with(sleep_marker).values() or proc.poll() is not None)
        assert wait_until(lambda: len(pythons_with(marker)) == 2 or proc.poll() is not None)
        assert proc.poll() is None
        assert proc.wait(timeout=60) == -9
    assert proc.timed_out
    assert wait_until_gone(marker) == {} and wait_until_gone(sleep_marker) == {}


def test_bidirectional_pipe_round_trip(scratch):
    echo = """
        import sys
        for line in sys.stdin.buffer:
            sys.stdout.buffer.write(b"echo: " + line)
            sys.stdout.buffer.flush()
        print("bye", file=sys.stderr)
    """
    with sandbox.start([sys.executable, "-c", textwrap.dedent(echo)], scratch=scratch, limits=QUICK) as proc:
        for request in (b"hello\n", b'{"cell": 3}\n'):
            proc.stdin.write(request)
            proc.stdin.flush()
            assert proc.stdout.readline() == b"echo: " + request
        proc.stdin.close()
        assert proc.wait(timeout=30) == 0
        assert proc.stderr_output() == b"bye\n"
    assert not proc.timed_out


def test_sandbox_dies_with_its_parent(tmp_path):
    """A grader that crashes leaves no sandbox behind, even one started from a thread that is gone.

    It dies with the grader: the launcher above bwrap ends the whole sandbox when its caller dies, even
    while bwrap is still setting up (before its own --die-with-parent is armed)."""
    marker = f"orphan-{uuid.uuid4().hex}"
    (tmp_path / "scratch").mkdir()
    grader = f"""
        import os, signal, sys, threading
        from pathlib import Path
        from autograder.grading import sandbox
        started = []
        def launch():
            started.append(sandbox.start([sys.executable, "-c", "import time; time.sleep(1000)", {marker!r}],
                                         scratch=Path({str(tmp_path / "scratch")!r}),
                                         limits=sandbox.Limits(wall_seconds=2)))
        worker = threading.Thread(target=launch)
        worker.start()
        worker.join()
        print("started", flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """
    crashed = subprocess.run([sys.executable, "-c", textwrap.dedent(grader)], cwd=REPO, capture_output=True, timeout=60)
    assert crashed.returncode == -9 and crashed.stdout == b"started\n", crashed.stderr
    # The wait only bounds a hang; the message says where each leftover waits.
    left = wait_until_gone(marker, seconds=60)
    assert left == {}, _states(left)


def _launcher_with(program: Path, scratch: Path, *args: str) -> list[str]:
    """The sandbox's command line with bwrap's place taken by ``program``, which gets ``--seccomp FD`` and ``args``."""
    command = sandbox._command([sys.executable, "-c", "pass"], scratch, [], QUICK)
    launcher = command.index(sandbox._LAUNCHER)
    assert command[launcher + 1] == str(os.getpid())  # the caller it watches
    return command[:launcher + 3] + [str(program), *args]


def _program(scratch: Path, code: str) -> Path:
    program = scratch / "program"
    program.write_text(f"#!{sys.executable}\n" + textwrap.dedent(code))
    program.chmod(0o755)
    return program


def test_the_launcher_ends_as_bwrap_ends_and_holds_no_end_of_its_pipes(scratch):
    ends = _program(scratch, """
        import os, signal, sys, time
        assert sys.argv[1] == "--seccomp" and os.read(int(sys.argv[2]), 1)  # the filter, on its descriptor
        if sys.argv[3] == "signal":
            os.kill(os.getpid(), signal.SIGUSR1)
        os.close(1)  # its reader sees the end of the output now, while this program still runs
        time.sleep(float(sys.argv[4]))
        sys.exit(int(sys.argv[3]))
    """)
    with subprocess.Popen(_launcher_with(ends, scratch, "3", "30"), stdout=subprocess.PIPE) as launcher:
        assert launcher.stdout.read() == b"" and launcher.poll() is None
        launcher.kill()
    done = subprocess.run(_launcher_with(ends, scratch, "3", "0"), capture_output=True, timeout=60)
    assert done.returncode == 3, done.stderr
    assert subprocess.run(_launcher_with(ends, scratch, "signal", "0"), timeout=60).returncode == -signal.SIGUSR1


def test_the_launcher_takes_the_whole_sandbox_along_when_the_caller_dies_and_starts_nothing_for_one_gone(scratch):
    """bwrap's --die-with-parent is armed only after its setup, and a first child of bwrap whose parent died
    before that waits for ever: the launcher ends every process below it when its caller dies."""
    marker = f"launcher-{uuid.uuid4().hex}"
    stuck = _program(scratch, """
        import os, time
        if os.fork() == 0:
            time.sleep(1000)  # as bwrap's first child, waiting for a word from a parent that is gone
        print("started", flush=True)
        time.sleep(1000)
    """)
    command = _launcher_with(stuck, scratch, marker)
    watched = command.index(str(os.getpid()))
    caller = f"""
        import os, signal, subprocess, sys
        command = {command!r}
        command[{watched}] = str(os.getpid())  # the caller is this process
        launcher = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                    start_new_session=True)
        assert launcher.stdout.readline() == b"started\\n"
        print("started", flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """
    crashed = subprocess.run([sys.executable, "-c", textwrap.dedent(caller)], capture_output=True, timeout=60)
    assert crashed.returncode == -9 and crashed.stdout == b"started\n", crashed.stderr
    left = wait_until_gone(marker, seconds=60)
    assert left == {}, _states(left)
    command[watched] = str(os.getpid() + 1)  # as if its caller had died before it could watch
    refused = subprocess.run(command, capture_output=True, timeout=60)
    assert refused.returncode == 125 and refused.stdout == b"" and host_processes_with(marker) == {}


def _states(pids) -> str:
    """Each process's state, parent, kernel wait channel and children: what a leftover sandbox was doing."""
    lines = []
    for pid in pids:
        try:
            status = {k: v.strip() for k, _, v in (line.partition(":") for line in
                                                   Path(f"/proc/{pid}/status").read_text().splitlines())}
            wchan = Path(f"/proc/{pid}/wchan").read_text()
            children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        except OSError as error:
            lines.append(f"{pid}: {error}")
            continue
        lines.append(f"{pid} ({status.get('Name')}): state {status.get('State')}, parent {status.get('PPid')}, "
                     f"waiting in {wchan or '-'}, children {children}")
        lines.append(_states([int(c) for c in children]))
    return "\n".join(line for line in lines if line)


def test_unavailable_sandbox_names_the_fix(monkeypatch):
    real_which = sandbox.shutil.which
    monkeypatch.setattr(sandbox.shutil, "which",
                        lambda name, path=None: None if name == "bwrap" else real_which(name, path=path))
    sandbox._availability_problem.cache_clear()
    try:
        fix = "bwrap is not installed: run `apt-get install -y bubblewrap` as root"
        with pytest.raises(sandbox.SandboxUnavailable, match=fix):
            sandbox.check_available()
    finally:
        monkeypatch.undo()
        sandbox._availability_problem.cache_clear()
    sandbox.check_available()


def test_prepare_gives_a_command_to_start_elsewhere_with_writable_folders(scratch, tmp_path):
    """prepare() is start() for a caller that runs Popen itself (the autograde kernel): same sandbox, and
    ``writable`` folders beside the scratch folder."""
    sockets, shown, hidden = tmp_path / "sockets", tmp_path / "shown.txt", tmp_path / "hidden.txt"
    sockets.mkdir()
    shown.write_text("shown")
    hidden.write_text("hidden")
    code = textwrap.dedent(f"""
        import os
        open({str(sockets / 'made.txt')!r}, "w").write("made")
        print(os.getuid(), open({str(shown)!r}).read(), os.path.exists({str(hidden)!r}), os.getcwd())
        try:
            open({str(shown)!r}, "w")
        except OSError:
            print("read-only")
    """)
    command, env = sandbox.prepare([sys.executable, "-c", code], scratch=scratch, read_only=[shown],
                                   writable=[sockets], limits=QUICK, env={"MPLBACKEND": "Agg"})
    assert env["MPLBACKEND"] == "Agg" and env["HOME"] == str(scratch) and "PYTHONPATH" not in env
    done = subprocess.run(command, env=env, capture_output=True, timeout=60, start_new_session=True)
    assert done.returncode == 0, done.stderr.decode(errors="replace")
    assert done.stdout.decode().splitlines() == [f"65534 shown False {scratch}", "read-only"]
    assert (sockets / "made.txt").read_text() == "made"
    for overlapping in ([scratch], [tmp_path], [sockets, sockets / "sub"]):
        (sockets / "sub").mkdir(exist_ok=True)
        with pytest.raises(ValueError, match="overlaps"):
            sandbox.prepare([sys.executable, "-c", "pass"], scratch=scratch, writable=overlapping)
    with pytest.raises(ValueError, match="overlaps"):
        sandbox.prepare([sys.executable, "-c", "pass"], scratch=scratch, read_only=[shown], writable=[tmp_path])


def test_the_kernels_keyrings_are_refused_to_sandboxed_code(tmp_path):
    """Keyrings outlive processes and are shared across sandboxes of one user: add_key and keyctl say ENOSYS."""
    code = textwrap.dedent("""
        import ctypes, platform
        libc = ctypes.CDLL(None, use_errno=True)
        add_key, keyctl = {"aarch64": (217, 219)}.get(platform.machine(), (248, 250))
        added = libc.syscall(add_key, b"user", b"probe", b"x", 1, ctypes.c_long(-3))
        added_errno = ctypes.get_errno()
        session = libc.syscall(keyctl, 0, ctypes.c_long(-3), 0)  # KEYCTL_GET_KEYRING_ID of the session keyring
        print(added, added_errno, session, ctypes.get_errno())
    """)
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    result = sandbox.run([sys.executable, "-I", "-c", code], scratch=scratch, limits=QUICK)
    assert result.returncode == 0, result.stderr
    assert result.stdout.decode().split() == ["-1", "38", "-1", "38"]  # ENOSYS, as on a kernel without keys
