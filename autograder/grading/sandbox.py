"""Run untrusted student code in a sandbox (Linux, bubblewrap).

One job: start a command as an unprivileged user, without network, seeing only the
interpreter, the paths the caller names read-only and one scratch folder, under resource
limits and a wall-clock kill, talking to its parent through pipes (:func:`start`,
:func:`run`, :func:`prepare`).

How it is built, what it gives and what it does not: docs/security.md, "The sandbox".
"""

from __future__ import annotations

import functools
import math
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

__all__ = ["Limits", "Result", "SandboxProcess", "SandboxUnavailable", "check_available", "prepare", "run",
           "start", "UNSANDBOXED", "unsandboxed", "UNSANDBOXED_NOTE", "SEPARATE_USER", "SEPARATE_USER_NOTE",
           "separate_user", "unsandboxed_note", "as_user", "under_limits", "fresh_environment"]

UID = GID = 65534  # "nobody" on Debian; the sandboxed code's user and group
BACKSTOP_SECONDS = 2  # after the wall limit, the sandbox kills itself if its parent did not
PROBE_WALL_SECONDS = 60  # for the trivial sandbox that tells whether the sandbox works here at all


# The instructor's explicit choice to grade without the sandbox (a machine without
# bubblewrap): student code then runs as the grading user (``1``), or, as root, as a
# separate unprivileged user (``user``: :mod:`autograder.grading.separate_user`, which the
# Gradescope run chooses where its container refuses namespaces). Every report, feedback
# and graded cell it affects says so (:func:`unsandboxed_note`).
UNSANDBOXED = "AUTOGRADER_UNSANDBOXED"
SEPARATE_USER = "user"
UNSANDBOXED_NOTE = ("graded WITHOUT the sandbox (the instructor set AUTOGRADER_UNSANDBOXED=1): the student's code ran "
                    "as the grading user, so these points are only as safe as that account")
SEPARATE_USER_NOTE = ("graded without the sandbox's namespaces (AUTOGRADER_UNSANDBOXED=user): the student's code ran as "
                      "a separate unprivileged user with the sandbox's limits, on the machine's network")
# A test's stand-in for a machine that refuses namespaces (a Gradescope container): the sandbox reports itself
# unavailable, whatever bubblewrap could do.
NO_NAMESPACES = "AUTOGRADER_NO_NAMESPACES"


def unsandboxed() -> bool:
    """True when the instructor asked to grade without the sandbox (``AUTOGRADER_UNSANDBOXED=1`` or ``=user``)."""
    return os.environ.get(UNSANDBOXED) in ("1", SEPARATE_USER)


def separate_user() -> bool:
    """True when code runs as a separate unprivileged user instead of in the sandbox (``AUTOGRADER_UNSANDBOXED=user``)."""
    return os.environ.get(UNSANDBOXED) == SEPARATE_USER


def unsandboxed_note() -> str:
    """What every grade made without the sandbox says: :data:`SEPARATE_USER_NOTE` or :data:`UNSANDBOXED_NOTE`."""
    return SEPARATE_USER_NOTE if separate_user() else UNSANDBOXED_NOTE


class SandboxUnavailable(RuntimeError):
    """This machine cannot run the sandbox; the message says what to install or change."""


@dataclass(frozen=True)
class Limits:
    """What one sandboxed command may use.

    memory_bytes: address space of each process (RLIMIT_AS).
    cpu_seconds: CPU time of each process; SIGXCPU at that, SIGKILL one second later.
    processes: processes and threads the sandbox may have at once (RLIMIT_NPROC).
    file_bytes: largest file it may write (RLIMIT_FSIZE); writing more fails with EFBIG.
    output_bytes: how much of stdout and of stderr (each) the parent keeps; one more
        byte and the sandbox is killed. :func:`start` applies it to stderr only, as the
        caller reads stdout itself.
    wall_seconds: real time from start to kill.
    scratch_bytes: when set, the scratch folder is a fresh in-memory filesystem of this
        size instead of the caller's folder (which then stays empty and untouched): a
        disk filler fills only that, and nothing the code writes outlives it.
    """

    memory_bytes: int = 2 * 1024**3
    cpu_seconds: int = 60
    processes: int = 64
    file_bytes: int = 64 * 1024**2
    output_bytes: int = 1024**2
    wall_seconds: float = 120.0
    scratch_bytes: int | None = None

    def __post_init__(self):
        for name in ("memory_bytes", "cpu_seconds", "processes", "file_bytes", "output_bytes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise TypeError(f"Limits.{name} must be an int, got {value!r}")
            if value < 1:
                raise ValueError(f"Limits.{name} must be at least 1, got {value}")
        if self.memory_bytes < 32 * 1024**2:
            raise ValueError(f"Limits.memory_bytes={self.memory_bytes} is below 32 MiB: not even Python starts")
        if self.scratch_bytes is not None and (isinstance(self.scratch_bytes, bool)
                                               or not isinstance(self.scratch_bytes, int) or self.scratch_bytes < 1):
            raise ValueError(f"Limits.scratch_bytes must be None or a positive int, got {self.scratch_bytes!r}")
        wall = self.wall_seconds
        if isinstance(wall, bool) or not isinstance(wall, (int, float)) or not math.isfinite(wall) or wall <= 0:
            raise ValueError(f"Limits.wall_seconds must be a positive number of seconds, got {wall!r}")


@dataclass(frozen=True)
class Result:
    """How a :func:`run` ended.

    returncode: the command's exit status; 128 + N when it died of signal N (152 for the
    CPU limit's SIGXCPU, 137 for SIGKILL); -9 when the parent killed the sandbox (wall
    limit, too much output). stdout, stderr: at most ``output_bytes`` each.
    """

    returncode: int
    stdout: bytes
    stderr: bytes
    timed_out: bool
    output_exceeded: bool


def _tool(name: str) -> str:
    path = shutil.which(name, path="/usr/bin:/bin:/usr/sbin:/sbin")
    if path is None:
        package = {"bwrap": "bubblewrap", "timeout": "coreutils"}.get(name, "util-linux")
        raise SandboxUnavailable(f"{name} is not installed: run `apt-get install -y {package}` as root")
    return os.path.realpath(path)


def _under(path: Path, folders) -> bool:
    return any(path == folder or folder in path.parents for folder in folders)


def _interpreter_folders() -> list[Path]:
    """The virtualenv and the interpreter it was made from, as the running Python sees them."""
    folders = {Path(p) for p in (sys.prefix, sys.exec_prefix, sys.base_prefix, sys.base_exec_prefix)}
    folders.add(Path(os.path.realpath(sys.executable)).parent)
    return sorted(folders)


def _readable_by_sandbox(path: Path) -> None:
    """When the caller is root the code runs as UID, so a bound path needs 'other' read access."""
    if os.geteuid() != 0:
        return
    mode = path.stat().st_mode
    need = stat.S_IROTH | (stat.S_IXOTH if stat.S_ISDIR(mode) else 0)
    if mode & need != need:
        raise ValueError(
            f"{path} (mode {stat.S_IMODE(mode):04o}) is not readable by the sandbox's uid {UID}: "
            f"chmod o+r{'x' if stat.S_ISDIR(mode) else ''} it, or copy it into the scratch folder"
        )


def _command(argv, scratch: Path, read_only: Sequence[Path], limits: Limits, writable: Sequence[Path] = (),
             backstop: bool = True) -> list[str]:
    root = os.geteuid() == 0
    bwrap = _tool("bwrap")
    # No --new-session: Popen's start_new_session already leaves the caller's terminal
    # behind, and this way the PID namespace's first process stays in the launcher's process
    # group, so that kill() reaches it even before bwrap has set up --die-with-parent.
    # Through a launcher (trusted, outside the sandbox) that hands bwrap the seccomp filter on a file descriptor.
    cmd = [sys.executable, "-I", "-S", "-c", _LAUNCHER, str(os.getpid()), _seccomp_filter().hex(), bwrap,
           "--die-with-parent", "--unshare-pid", "--unshare-net", "--unshare-ipc", "--unshare-uts",
           "--unshare-cgroup-try", "--hostname", "sandbox"]
    if not root:
        cmd += ["--unshare-user", "--disable-userns", "--uid", str(UID), "--gid", str(GID)]
    cmd += _system_software() + _callers_paths(scratch, read_only, writable, limits, root)
    cmd += ["--chdir", str(scratch)]
    if root:
        cmd += as_user(UID, GID) + [bwrap, "--unshare-user", "--disable-userns", "--uid", str(UID), "--gid", str(GID),
                                    "--dev-bind", "/", "/", "--chdir", str(scratch), "--"]
    # Limits last, inside the innermost user namespace (docs/security.md, "The sandbox"). The
    # parent kills at wall_seconds; `timeout` is the backstop for a parent that died first
    # (when the command ends, the rest of the sandbox goes with it).
    cmd += under_limits(limits)
    if backstop:
        cmd += [_tool("timeout"), "--signal=KILL", f"{limits.wall_seconds + BACKSTOP_SECONDS:.3f}"]
    return cmd + [os.fspath(a) for a in argv]


def as_user(uid: int, gid: int) -> list[str]:
    """A command prefix that runs what follows as ``uid``/``gid``: no groups, no capabilities, none to gain."""
    return [_tool("setpriv"), f"--reuid={uid}", f"--regid={gid}", "--clear-groups", "--inh-caps=-all",
            "--bounding-set=-all", "--no-new-privs", "--"]


def under_limits(limits: Limits) -> list[str]:
    """A command prefix that sets ``limits``' rlimits (address space, CPU, processes, file size, no core) on what follows."""
    return [_tool("prlimit"), f"--as={limits.memory_bytes}", f"--cpu={limits.cpu_seconds}:{limits.cpu_seconds + 1}",
            f"--nproc={limits.processes}", f"--fsize={limits.file_bytes}", "--core=0", "--"]


def _system_software() -> list[str]:
    """bwrap's options for /usr and its links (merged-/usr systems have /bin, /lib... as links), /etc, /proc, /dev."""
    cmd = ["--ro-bind", "/usr", "/usr"]
    for name in ("bin", "sbin", "lib", "lib32", "lib64", "libx32"):
        top = Path("/") / name
        if top.is_symlink():
            cmd += ["--symlink", os.readlink(top), str(top)]
        elif top.is_dir():
            cmd += ["--ro-bind", str(top), str(top)]
    return cmd + ["--perms", "0755", "--dir", "/etc",
                  "--ro-bind-try", "/etc/ld.so.cache", "/etc/ld.so.cache",
                  "--ro-bind-try", "/etc/alternatives", "/etc/alternatives",
                  "--proc", "/proc", "--dev", "/dev"]


def _callers_paths(scratch: Path, read_only: Sequence[Path], writable: Sequence[Path], limits: Limits,
                   root: bool) -> list[str]:
    """bwrap's options for the interpreter and the caller's paths, shallowest first, each at its own path; their
    parents are made as empty folders (mode 0755, so that uid 65534 may pass through them)."""
    binds = {folder: "--ro-bind" for folder in _interpreter_folders()}
    binds.update({path: "--ro-bind" for path in read_only})
    binds.update({path: "--bind" for path in writable})
    binds[scratch] = "--bind" if limits.scratch_bytes is None else "--tmpfs"
    mounted: list[Path] = [Path("/usr")]
    made: set[Path] = {Path("/")}
    if root:
        binds.setdefault(Path("/tmp"), None)  # the inner bwrap needs a /tmp to build on: an empty one
    cmd = []
    for path in sorted(binds, key=lambda p: (len(p.parts), str(p))):
        option = binds[path]
        if option == "--ro-bind" and _under(path, mounted):
            continue  # already visible, read-only, through a folder above it
        for parent in reversed(path.parents if option else (path, *path.parents)):
            if parent not in made and not _under(parent, mounted):
                cmd += ["--perms", "0755", "--dir", str(parent)]
                made.add(parent)
        if option:
            if option == "--ro-bind":
                _readable_by_sandbox(path)
            if option == "--tmpfs":  # world-writable: only the sandbox's own user is there to see it
                cmd += ["--size", str(limits.scratch_bytes), "--perms", "01777", "--tmpfs", str(path)]
            else:
                cmd += [option, str(path), str(path)]
            mounted.append(path)
    return cmd


# The kernel's key management system calls, refused (ENOSYS, as on a kernel without keys) by the seccomp filter
# of every sandbox: keyrings outlive processes and are shared by a user's processes across sandboxes (a
# service's session keyring, the per-user and persistent keyrings of uid 65534, a key quota that one student
# could fill for all), so they would be a channel between students and into the grader. Per audit
# architecture: the numbers of add_key, request_key and keyctl.
_AUDIT_ARCH_X86_64 = 0xC000003E
_AUDIT_KEY_CALLS = {
    _AUDIT_ARCH_X86_64: (248, 249, 250),  # and its x32 ABI: the same numbers with bit 30 set
    0x40000003: (286, 287, 288),  # i386
    0xC00000B7: (217, 218, 219),  # aarch64
    0x40000028: (309, 310, 311),  # arm
}
_X32_BIT = 0x40000000


@functools.lru_cache(maxsize=None)
def _seccomp_filter() -> bytes:
    """A classic BPF program for bwrap's --seccomp: ENOSYS for the key calls of every architecture, else allow."""
    import struct

    load, jump_equal, ret, bit_and = 0x20, 0x15, 0x06, 0x54  # BPF_LD|W|ABS, JMP|JEQ|K, RET|K, ALU|AND|K
    allow, refuse = 0x7FFF0000, 0x00050000 | 38  # SECCOMP_RET_ALLOW, SECCOMP_RET_ERRNO | ENOSYS
    program = []
    for arch, calls in _AUDIT_KEY_CALLS.items():
        block = [(load, 0, 0, 0)]  # the call's number (seccomp_data.nr)
        if arch == _AUDIT_ARCH_X86_64:
            block.append((bit_and, 0, 0, 0xFFFFFFFF ^ _X32_BIT))
        block += [(jump_equal, None, 0, call) for call in calls] + [(ret, 0, 0, allow)]
        program.append((load, 0, 0, 4))  # seccomp_data.arch
        program.append((jump_equal, 0, len(block), arch))  # another architecture: on to its block
        program += block
    program.append((ret, 0, 0, allow))
    program.append((ret, 0, 0, refuse))
    refuse_at = len(program) - 1
    code = b""
    for at, (op, true, false, value) in enumerate(program):
        if true is None:  # a key call: jump to the refusal
            true = refuse_at - at - 1
        code += struct.pack("=HBBI", op, true, false, value)
    return code


# The launcher: run outside the sandbox, as the caller, and the parent of bwrap for the sandbox's lifetime. It
# puts the filter (hex, argv[2]) into a memory file and starts bwrap with --seccomp on it; bwrap installs it in
# the sandbox before the command runs, and the code cannot remove it. It stays, because bwrap's --die-with-parent
# is armed only once bwrap has set up: a caller that died before that left bwrap behind, or bwrap's first child,
# waiting for ever for a parent that had gone (docs/security.md, "The sandbox"). The launcher's own parent-death
# signal (prctl option 1, PR_SET_PDEATHSIG: SIGTERM, which its handler turns into a SIGKILL of the whole process
# group), armed first, takes all of it along; and a caller that died before the signal was
# armed (the launcher's parent is no longer the pid argv[1] names) gets no sandbox. It lets go of the pipes and of
# every descriptor it passed on, so that their ends are the sandbox's alone, and ends as bwrap ended.
_LAUNCHER = (
    "import ctypes, os, signal, sys\n"
    "signal.signal(signal.SIGTERM, lambda *_: os.killpg(0, signal.SIGKILL))\n"
    "if ctypes.CDLL(None).prctl(1, signal.SIGTERM, 0, 0, 0) != 0 or os.getppid() != int(sys.argv[1]):\n"
    "    sys.exit(125)\n"
    "fd = os.memfd_create('seccomp', 0)\n"
    "os.write(fd, bytes.fromhex(sys.argv[2]))\n"
    "os.lseek(fd, 0, 0)\n"
    "os.set_inheritable(fd, True)\n"
    "bwrap = os.fork()\n"
    "if bwrap == 0:\n"
    "    try:\n"
    "        os.execv(sys.argv[3], [sys.argv[3], '--seccomp', str(fd), *sys.argv[4:]])\n"
    "    finally:\n"
    "        os._exit(127)\n"
    "for name in ('SIGINT', 'SIGHUP', 'SIGQUIT'):\n"
    "    signal.signal(getattr(signal, name), signal.SIG_IGN)\n"
    "null = os.open(os.devnull, os.O_RDWR)\n"
    "for std in (0, 1, 2):\n"
    "    os.dup2(null, std)\n"
    "os.closerange(3, os.sysconf('SC_OPEN_MAX'))\n"
    "status = os.waitpid(bwrap, 0)[1]\n"
    "if os.WIFSIGNALED(status):\n"
    "    signal.signal(os.WTERMSIG(status), signal.SIG_DFL)\n"
    "    os.kill(os.getpid(), os.WTERMSIG(status))\n"
    "sys.exit(os.waitstatus_to_exitcode(status))\n")


def fresh_environment(scratch: Path, pythonpath: Sequence[Path], env: Mapping[str, str] | None) -> dict[str, str]:
    """A fresh environment: nothing of the caller's unless passed in ``env``."""
    if env and "PYTHONPATH" in env:
        raise ValueError("pass PYTHONPATH folders as pythonpath=[...], so that they are bound read-only")
    bin_folder = Path(sys.prefix) / "bin"
    child = {
        "PATH": f"{bin_folder}:/usr/local/bin:/usr/bin:/bin",
        "HOME": str(scratch),
        "TMPDIR": str(scratch),
        "USER": "nobody",
        "LOGNAME": "nobody",
        "LANG": "C.UTF-8",
        "PYTHONNOUSERSITE": "1",
        "PYTHONDONTWRITEBYTECODE": "1",
    }
    if pythonpath:
        child["PYTHONPATH"] = os.pathsep.join(str(p) for p in pythonpath)
    child.update(env or {})
    return child


class SandboxProcess(subprocess.Popen):
    """A ``Popen`` of a sandboxed command, with binary pipes on ``stdin`` and ``stdout``.

    ``stderr`` is read by a thread into a buffer of at most ``limits.output_bytes``
    (:meth:`stderr_output`); ``self.stderr`` is None. ``kill()`` kills the whole sandbox,
    which also happens at the wall limit (then ``timed_out`` is True) and on leaving a
    ``with`` block. ``output_exceeded`` is True when it was killed for printing too much.
    """

    def __init__(self, command: list[str], env: dict[str, str], limits: Limits, pass_fds: Sequence[int] = (),
                 cwd: str | os.PathLike = "/"):
        self.limits = limits
        self.timed_out = False
        self.output_exceeded = False
        self._stderr_buffer = bytearray()
        self._started = time.monotonic()
        super().__init__(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         env=env, cwd=cwd, close_fds=True, pass_fds=tuple(pass_fds), start_new_session=True)
        stderr, self.stderr = self.stderr, None
        self._stderr_reader = threading.Thread(target=self._read_stderr, args=(stderr,), daemon=True)
        self._stderr_reader.start()
        threading.Thread(target=self._watch_clock, daemon=True).start()

    def _read_stderr(self, pipe) -> None:
        with pipe:
            while chunk := pipe.read1(65536):
                room = self.limits.output_bytes - len(self._stderr_buffer)
                self._stderr_buffer += chunk[:max(room, 0)]
                if len(chunk) > room and not self.output_exceeded:
                    self.output_exceeded = True
                    self.kill()

    def _watch_clock(self) -> None:
        try:
            self.wait(timeout=self.limits.wall_seconds)
            if time.monotonic() - self._started >= self.limits.wall_seconds:
                self.timed_out = True  # the in-sandbox backstop was quicker than this thread
        except subprocess.TimeoutExpired:
            self.timed_out = True
            self.kill()

    def kill(self) -> None:
        """SIGKILL the sandbox; its PID namespace takes every process in it along."""
        if self.returncode is None and self.poll() is None:
            try:
                os.killpg(self.pid, signal.SIGKILL)  # the launcher leads the sandbox's process group
            except ProcessLookupError:
                pass

    def stderr_output(self, timeout: float | None = 10.0) -> bytes:
        """What the command wrote to stderr (at most ``output_bytes``); waits for its end."""
        self.wait()
        self._stderr_reader.join(timeout)
        return bytes(self._stderr_buffer)

    def __exit__(self, *exc_info):
        self.kill()
        try:
            if self.stdin:
                self.stdin.close()  # may flush into a pipe nobody reads any more
        except (BrokenPipeError, OSError, ValueError):
            pass
        return super().__exit__(*exc_info)


@functools.lru_cache(maxsize=None)
def _availability_problem() -> str | None:
    if os.environ.get(NO_NAMESPACES) == "1":
        return f"this machine refuses namespaces ({NO_NAMESPACES}=1)"
    if not sys.platform.startswith("linux"):
        return f"the sandbox needs Linux (bubblewrap), this is {sys.platform}"
    try:
        for tool in ("bwrap", "setpriv", "prlimit", "timeout"):
            _tool(tool)
    except SandboxUnavailable as missing:
        return str(missing)
    with tempfile.TemporaryDirectory(prefix="sandbox-check-") as folder:
        scratch = Path(folder)
        if os.geteuid() == 0:
            os.chown(scratch, UID, GID)
        probe = "import os, sys; print(os.getuid(), sys.prefix)"
        try:
            limits = Limits(wall_seconds=PROBE_WALL_SECONDS, memory_bytes=512 * 1024**2)
            result = _collect(_launch([sys.executable, "-I", "-c", probe], scratch, [], [], limits, None), b"")
        except (OSError, ValueError) as error:
            return f"cannot start a trivial sandbox: {error}"
    expected = f"{UID} {sys.prefix}"
    if result.returncode == 0 and result.stdout.decode(errors="replace").strip() == expected:
        return None
    said = (result.stderr.decode(errors="replace").strip().splitlines() or ["no message"])[-1]
    if "Unknown option" in said:
        return f"bubblewrap is too old ({said}): 0.8 or later is needed (Debian 12's): `apt-get install -y bubblewrap`"
    if any(sign in said for sign in ("namespace", "uid map", "Operation not permitted", "No space left")):
        return (f"bubblewrap cannot create namespaces here ({said}): allow unprivileged user namespaces, "
                "e.g. `sysctl -w kernel.unprivileged_userns_clone=1 user.max_user_namespaces=10000` as root")
    return f"bubblewrap failed to start a trivial sandbox (exit {result.returncode}: {said})"


def check_available() -> None:
    """Raise :class:`SandboxUnavailable` unless a trivial sandbox really starts (checked once)."""
    problem = _availability_problem()
    if problem:
        raise SandboxUnavailable(problem)


def start(argv: Sequence[str | os.PathLike], *, scratch: Path, read_only: Sequence[Path] = (),
          pythonpath: Sequence[Path] = (), limits: Limits = Limits(),
          env: Mapping[str, str] | None = None, pass_fds: Sequence[int] = (),
          backstop: bool = True) -> SandboxProcess:
    """Start ``argv`` in the sandbox and return it with pipes on its stdin and stdout.

    scratch: an existing folder, the only writable one, also the working directory, HOME
        and TMPDIR. When the caller is root it is handed to uid 65534 (chown, mode 0700).
    read_only: files or folders shown read-only at their own paths (e.g. the notebook).
    pythonpath: folders shown read-only and put on PYTHONPATH.
    env: extra environment variables; the caller's own environment is not passed on.
    pass_fds: further file descriptors of the caller's that the command keeps, at the same
        numbers (a listening socket, say); every other one is closed.
    backstop: False runs the command with no ``timeout`` above it, for a command that
        outlives the code it serves and must have no process of the code's user above it
        (``timeout`` is dumpable, so that code could trace it and take its file descriptors).
        Such a command keeps its own backstop (an ``alarm``): the parent's kill is still the limit.

    The interpreter (``sys.executable``), its virtualenv and ``/usr`` are always visible,
    read-only, at their own paths, so ``[sys.executable, "-m", module]`` works. The caller
    must close or kill the process (a ``with`` block does); the wall limit runs from now.
    Reading stdout is the caller's job: bound each read (``readline(limit)``), and keep the
    pipe drained, or the command blocks on a full pipe until its wall limit. What the code
    leaves in scratch is the student's: expect symlinks, FIFOs and large files there.
    """
    scratch, paths, _ = _checked(argv, scratch, [*read_only, *pythonpath], (), limits)
    check_available()
    return _launch(argv, scratch, paths, [Path(p).absolute() for p in pythonpath], limits, env, pass_fds, backstop)


def _overlap(one: Path, other: Path) -> bool:
    return one == other or one in other.parents or other in one.parents


def _checked(argv, scratch, shown, writable, limits) -> tuple[Path, list[Path], list[Path]]:
    """The arguments of :func:`start` and :func:`prepare`, checked; absolute paths."""
    if not argv:
        raise ValueError("argv is empty")
    if not isinstance(limits, Limits):
        raise TypeError(f"limits must be a sandbox.Limits, got {type(limits).__name__}")
    scratch = Path(scratch).absolute()
    if not scratch.is_dir():
        raise ValueError(f"the scratch folder {scratch} does not exist")
    paths = []
    for path in shown:
        path = Path(path).absolute()
        if not path.exists():
            raise ValueError(f"{path} does not exist, so it cannot be shown to the sandbox")
        if _overlap(path, scratch):
            raise ValueError(f"{path} overlaps the scratch folder {scratch}")
        paths.append(path)
    folders = []
    for folder in writable:
        folder = Path(folder).absolute()
        if not folder.is_dir():
            raise ValueError(f"the writable folder {folder} does not exist")
        for other in [scratch, *paths, *folders]:
            if _overlap(folder, other):
                raise ValueError(f"the writable folder {folder} overlaps {other}")
        folders.append(folder)
    return scratch, paths, folders


def prepare(argv: Sequence[str | os.PathLike], *, scratch: Path, read_only: Sequence[Path] = (),
            pythonpath: Sequence[Path] = (), writable: Sequence[Path] = (), limits: Limits = Limits(),
            env: Mapping[str, str] | None = None) -> tuple[list[str], dict[str, str]]:
    """The command line and environment that run ``argv`` in the sandbox, for a caller that starts it itself.

    For code whose parent is not this module's (a Jupyter kernel, which ``jupyter_client``
    starts and stops). The arguments are those of :func:`start`, plus ``writable``: further
    existing folders shown read-write at their own paths (e.g. the folder of a kernel's
    sockets). When the caller is root, ``scratch`` and each ``writable`` folder are handed
    to uid 65534 (chown, mode 0700) now.

    The caller must start the command with ``subprocess.Popen(command, env=env,
    start_new_session=True)`` (the sandbox is killed with its process group, e.g.
    ``os.killpg(pid, SIGKILL)``), from a thread that lives as long as the sandbox should
    (bwrap's --die-with-parent fires when the starting *thread* ends), and keep the wall
    limit itself: inside, ``timeout`` kills the command BACKSTOP_SECONDS after
    ``limits.wall_seconds``, but the code could kill that ``timeout`` first. Nothing caps
    its output: it goes where the caller sends stdout and stderr.
    """
    scratch, paths, folders = _checked(argv, scratch, [*read_only, *pythonpath], writable, limits)
    check_available()
    command = _command(argv, scratch, paths, limits, folders)
    if os.geteuid() == 0:
        for folder in (scratch, *folders):
            os.chown(folder, UID, GID)
            os.chmod(folder, 0o700)
    return command, fresh_environment(scratch, [Path(p).absolute() for p in pythonpath], env)


# bwrap's --die-with-parent (PR_SET_PDEATHSIG) fires when the *thread* that started it
# ends, so a sandbox started from a short-lived thread would die with that thread. All
# sandboxes are therefore started from one thread that lives as long as the interpreter
# (one per process: a forked child makes its own): they die with the caller's process.
_launcher: ThreadPoolExecutor | None = None
_launcher_lock = threading.Lock()


def _forget_launcher_after_fork() -> None:
    global _launcher, _launcher_lock
    _launcher, _launcher_lock = None, threading.Lock()


os.register_at_fork(after_in_child=_forget_launcher_after_fork)


def _on_launcher(function, *args):
    global _launcher
    with _launcher_lock:
        if _launcher is None:
            _launcher = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sandbox-launcher")
    return _launcher.submit(function, *args).result()


def _launch(argv, scratch: Path, paths: list[Path], pythonpath: list[Path], limits: Limits, env,
            pass_fds: Sequence[int] = (), backstop: bool = True) -> SandboxProcess:
    command = _command(argv, scratch, paths, limits, backstop=backstop)
    if os.geteuid() == 0:
        os.chown(scratch, UID, GID)
        os.chmod(scratch, 0o700)
    return _on_launcher(SandboxProcess, command, fresh_environment(scratch, pythonpath, env), limits, pass_fds)


def run(argv: Sequence[str | os.PathLike], *, scratch: Path, read_only: Sequence[Path] = (),
        pythonpath: Sequence[Path] = (), limits: Limits = Limits(), env: Mapping[str, str] | None = None,
        input: bytes = b"") -> Result:
    """Run ``argv`` in the sandbox to its end (see :func:`start`), feeding it ``input``.

    Keeps at most ``limits.output_bytes`` of stdout and of stderr, and kills the sandbox
    at the first byte beyond either, or at ``limits.wall_seconds``.
    """
    proc = start(argv, scratch=scratch, read_only=read_only, pythonpath=pythonpath, limits=limits, env=env)
    return _collect(proc, input)


def _collect(proc: SandboxProcess, input: bytes) -> Result:
    limits = proc.limits
    with proc:
        def feed():
            try:
                with proc.stdin:
                    proc.stdin.write(input)
            except (BrokenPipeError, ValueError):
                pass  # it stopped reading, or ended

        feeder = threading.Thread(target=feed, daemon=True)
        feeder.start()
        stdout = bytearray()
        while chunk := proc.stdout.read1(65536):
            room = limits.output_bytes - len(stdout)
            stdout += chunk[:max(room, 0)]
            if len(chunk) > room and not proc.output_exceeded:
                proc.output_exceeded = True
                proc.kill()
        returncode = proc.wait()
        stderr = proc.stderr_output()
        feeder.join(10)
    return Result(returncode, bytes(stdout), stderr, proc.timed_out, proc.output_exceeded)
