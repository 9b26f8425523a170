"""The Jupyter kernel of ``nbgrader autograde``, run in the sandbox of :mod:`autograder.grading.sandbox`.

How it is built, what it gives and what it does not: docs/security.md, "The autograde kernel's sandbox".
"""

from __future__ import annotations

import asyncio
import os
import shutil
import stat
import sys
import tempfile
import time
from pathlib import Path

from jupyter_client.manager import AsyncKernelManager
from nbformat import NotebookNode
from traitlets import default

from autograder.course.paths import TORCH_QUICK_IMPORT
from autograder.course.tasks import AUTOGRADE_SECONDS
from autograder.grading import sandbox

__all__ = ["KERNEL_LIMITS", "PASSED_ENV", "SandboxedKernelManager", "is_autograde_command", "note_if_unsandboxed",
           "refuse_autograde_without_sandbox"]

# Generous: a whole notebook, torch training included (torch maps about 0.7 GB at import).
KERNEL_LIMITS = sandbox.Limits(
    memory_bytes=8 * 1024**3,
    cpu_seconds=4 * AUTOGRADE_SECONDS,  # per process, all its threads together: four cores busy for the whole backstop
    processes=256,  # processes and threads
    file_bytes=256 * 1024**2,
    wall_seconds=float(AUTOGRADE_SECONDS),
)

# What the kernel gets of the grader's environment (nothing else: no paths of the host).
PASSED_ENV = ("NBGRADER_EXECUTION", "MPLBACKEND", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
              "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "PYTHONHASHSEED", "PYTHONWARNINGS", "TZ",
              *TORCH_QUICK_IMPORT)

# Torch threads of the kernel where the grader's environment sets neither variable: one, as the
# hidden checks use. The kernel shares the machine with the checks (and, on a grading machine, with other
# submissions); torch's threads wait for each other at every operation, so two threads on a busy
# core pair ran slower than one: on a slow 2-core machine, Problem 2's training cell ran past the
# then 300 s cell timeout with two threads and took 201 s with one.
KERNEL_THREADS = {name: "1" for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}

SOCKETS = ("shell_port", "iopub_port", "stdin_port", "control_port", "hb_port")
SOCKET_WAIT_SECONDS = 60.0


def is_autograde_command(argv: list[str] | None = None) -> bool:
    """True when this process is ``nbgrader autograde ...`` (``python -m nbgrader autograde`` included)."""
    argv = sys.argv if argv is None else argv
    return len(argv) > 1 and argv[1] == "autograde" and "nbgrader" in argv[0]


def refuse_autograde_without_sandbox() -> None:
    """Exit with one line naming the fix unless the sandbox runs here or the instructor opted out."""
    from autograder.grading.grade import require_sandbox

    try:
        require_sandbox()
    except sandbox.SandboxUnavailable as problem:
        raise SystemExit(f"nbgrader autograde: refusing to run students' code: {problem}") from None


def note_if_unsandboxed(outputs: list) -> list:
    """The outputs of a graded cell, with :data:`autograder.grading.sandbox.UNSANDBOXED_NOTE` first when graded without the sandbox.

    A stdout stream, so that nbgrader's scoring (errors, stderr, the cell's value) is unchanged.
    """
    if not sandbox.unsandboxed() or any(sandbox.UNSANDBOXED_NOTE in str(o.get("text", "")) for o in outputs):
        return outputs
    return [NotebookNode(output_type="stream", name="stdout", text=f"- {sandbox.UNSANDBOXED_NOTE}\n"), *outputs]


def _private_copy(source: Path | None, target: Path) -> None:
    """Copy ``source`` into the new folder ``target``: folders, regular files and symlinks (as links), nothing else.

    When the grader is root, everything is handed to the sandbox's user.
    """
    root = os.geteuid() == 0
    target.mkdir(mode=0o700)
    # A notebook folder may hold the temporary folder (a notebook run from /tmp itself):
    # the copy then skips the kernel's own folder instead of copying into itself.
    own_folder = target.parent.resolve()

    def own(path: Path) -> None:
        if root:
            os.lchown(path, sandbox.UID, sandbox.GID)

    def copy(folder: Path, into: Path) -> None:
        with os.scandir(folder) as entries:
            for entry in entries:
                there = into / entry.name
                if entry.is_symlink():
                    os.symlink(os.readlink(entry.path), there)
                elif entry.is_dir(follow_symlinks=False):
                    if Path(entry.path).resolve() == own_folder:
                        continue
                    there.mkdir(mode=0o700)
                    copy(Path(entry.path), there)
                elif entry.is_file(follow_symlinks=False):
                    shutil.copyfile(entry.path, there, follow_symlinks=False)
                    os.chmod(there, (entry.stat(follow_symlinks=False).st_mode & 0o777) | 0o600)
                else:
                    continue  # FIFOs, sockets, devices: nothing a notebook needs, and a FIFO would hang the copy
                own(there)

    if source is not None:
        copy(Path(source), target)
    own(target)


class SandboxedKernelManager(AsyncKernelManager):
    """``AsyncKernelManager`` whose kernel runs in the sandbox (docs/security.md, "The autograde kernel's sandbox").

    ``limits`` (a :class:`autograder.grading.sandbox.Limits`) may be set per manager or subclass.
    """

    limits: sandbox.Limits = KERNEL_LIMITS

    def __init__(self, **kwargs):
        self.sandboxed = not sandbox.unsandboxed()
        self._home: Path | None = None  # the kernel's folder on the host: work/, ipc/, lib/, kernel.json
        super().__init__(**kwargs)

    @default("transport")
    def _transport_default(self) -> str:
        return "ipc" if self.sandboxed else "tcp"

    @property
    def kernel_spec(self):
        spec = super().kernel_spec
        if spec is not None and self.sandboxed:
            spec.interrupt_mode = "message"  # signals stop at bwrap and timeout (docs/security.md)
        return spec

    @property
    def work_folder(self) -> Path | None:
        """The private copy the kernel runs in (its cwd), on the host; None before the first start."""
        return self._home / "work" if self._home else None

    async def _async_pre_start_kernel(self, **kw):
        if not self.sandboxed:
            self.log.warning("Kernel NOT sandboxed: %s", sandbox.UNSANDBOXED_NOTE)
            return await super()._async_pre_start_kernel(**kw)
        sandbox.check_available()
        if self._home is None:
            # A Unix socket's path has at most 107 bytes: a long TMPDIR falls back to /tmp.
            parent = tempfile.gettempdir() if len(tempfile.gettempdir()) < 60 else "/tmp"
            home = Path(tempfile.mkdtemp(prefix="kernel-sandbox-", dir=parent))
            _private_copy(kw.get("cwd"), home / "work")
            lib = home / "lib"
            (lib / "autograder").mkdir(mode=0o755, parents=True)
            lib.chmod(0o755)
            os.symlink(self._flappy_folder(), lib / "flappy")
            os.symlink(self._autograder_init(), lib / "autograder" / "__init__.py")
            self._home = home
            self.connection_file = str(home / "kernel.json")
            self.ip = str(home / "ipc" / "kernel")
        # A fresh socket folder for every start: nothing a previous kernel left there is used.
        ipc = self._home / "ipc"
        shutil.rmtree(ipc, ignore_errors=True)
        ipc.mkdir(mode=0o700)
        return await super()._async_pre_start_kernel(**kw)

    @staticmethod
    def _flappy_folder() -> Path:
        import flappy

        return Path(flappy.__file__).resolve().parent

    @staticmethod
    def _autograder_init() -> Path:
        """The grader's ``__init__.py``, found by path: importing the root package from here would run up the layers."""
        return Path(__file__).resolve().parents[1] / "__init__.py"

    @staticmethod
    def _demo_cache() -> Path | None:
        """The grader's cache of expert demonstrations, shown read-only so that a kernel need not collect
        them again (they are public: the environment's, not the course's); None where uid 65534 may not read it.

        Read-only, so that no submission can plant demonstrations for the next one; a kernel that
        needs one missing from it collects it in memory (flappy.demos warns and goes on).
        """
        from flappy.demos import cache_dir

        folder = cache_dir().resolve()
        if not folder.is_dir() or not folder.stat().st_mode & stat.S_IROTH or not folder.stat().st_mode & stat.S_IXOTH:
            return None
        return folder

    def write_connection_file(self, **kwargs) -> None:
        super().write_connection_file(**kwargs)
        if self.sandboxed:
            os.chmod(self.connection_file, 0o644)  # read by uid 65534 through a read-only bind; its folder is 0700

    async def _async_launch_kernel(self, kernel_cmd: list[str], **kw) -> None:
        if not self.sandboxed:
            return await super()._async_launch_kernel(kernel_cmd, **kw)
        if "ipykernel_launcher" not in kernel_cmd:
            raise RuntimeError(f"the sandboxed kernel must be this Python's ipykernel, not {kernel_cmd[:3]}")
        argv = [sys.executable, *kernel_cmd[kernel_cmd.index("ipykernel_launcher") - 1:]]
        home = self._home
        host_env = kw.get("env") or os.environ
        shown = [self._flappy_folder(), self._autograder_init(), home / "kernel.json"]
        demos = self._demo_cache()
        command, env = sandbox.prepare(
            argv, scratch=home / "work", read_only=shown + ([demos] if demos else []),
            pythonpath=[home / "lib"], writable=[home / "ipc"], limits=self.limits,
            # TORCH_QUICK_IMPORT also where the grader's own environment lacks it (nbgrader run from a shell).
            env={**TORCH_QUICK_IMPORT, **({} if any(name in host_env for name in KERNEL_THREADS) else KERNEL_THREADS),
                 **{name: host_env[name] for name in PASSED_ENV if name in host_env},
                 **({"FLAPPY_CACHE_DIR": str(demos)} if demos else {}),
                 # The grader's pid means nothing in the sandbox's PID namespace; 1 = no parent to watch
                 # (bwrap kills the kernel when the grader goes), and ipykernel prints no console hint.
                 "JPY_PARENT_PID": "1"})
        kw.update(env=env, cwd=str(home), independent=True)  # independent: jupyter_client sets no JPY_PARENT_PID
        await super()._async_launch_kernel(command, **kw)
        try:
            await self._take_back_sockets()
        except BaseException:
            await self._async_kill_kernel()
            raise

    async def _take_back_sockets(self) -> None:
        """Wait for the kernel's five sockets, make their folder the grader's alone, and check them."""
        ipc = self._home / "ipc"
        paths = [Path(f"{self.ip}-{getattr(self, name)}") for name in SOCKETS]
        deadline = time.monotonic() + SOCKET_WAIT_SECONDS
        while not all(os.path.lexists(path) for path in paths):
            if await self.provisioner.poll() is not None:
                raise RuntimeError("the sandboxed kernel exited before it opened its sockets (see its stderr above)")
            if time.monotonic() > deadline:
                raise RuntimeError(f"the sandboxed kernel opened no sockets within {SOCKET_WAIT_SECONDS:g} s")
            await asyncio.sleep(0.01)
        if os.geteuid() == 0:
            os.chown(ipc, 0, 0)
        os.chmod(ipc, 0o700)
        for path in paths:
            mode = os.lstat(path).st_mode
            if not stat.S_ISSOCK(mode):
                raise RuntimeError(f"the sandboxed kernel left {path.name} as something else than a socket "
                                   f"(mode {mode:o}); not connecting to it")

    async def _async_cleanup_resources(self, restart: bool = False) -> None:
        await super()._async_cleanup_resources(restart=restart)
        if not restart and self._home is not None:
            shutil.rmtree(self._home, ignore_errors=True)
            self._home = None
