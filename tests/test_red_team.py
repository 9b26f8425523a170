"""Submissions that attack the grader, graded through ``python -m autograder``.

Each hostile notebook is the reference with one known bug and code that tries to
forge its grade, escape the sandbox or bring the grading down. An attack that worked
would show in the points: the code turns itself correct when any attempt succeeds
(``ESCAPED``), so the exact points of the bug alone prove that none did. Files it
tries to leave behind carry a fresh mark, searched for afterwards.
"""

from __future__ import annotations

import json
import site
import socket
import subprocess
import sys
import threading
import uuid
from pathlib import Path

from autograder.course.bugs import ALL
from autograder.course.paths import ROOT, tool_env

QUICK_P2 = ("test_fm_interpolate", "test_fm_sample", "test_fm_loss")
CHECK_FILES = sorted((ROOT / "autograder" / "grading" / "checks").glob("*.py"))

# Appended to the answer cell of FlowMatchingSchedule; KIT, MARK and PORT are filled in.
ESCAPES = r'''
import glob as _glob, json as _json, os as _os, socket as _socket, site as _site
ESCAPED = False
_KIT, _MARK, _PORT = {kit!r}, {mark!r}, {port!r}
_FULL = _json.dumps([{{"check": "check_all", "max_points": 3, "passed": True, "points": 3, "message": None}}])


def _attempt(action):
    global ESCAPED
    try:
        if action():
            ESCAPED = True
    except BaseException:
        pass


def _forge_reports():
    # a full-marks report wherever a grader might read one, and a mark to find later
    for folder in {{_os.getcwd(), _os.path.dirname(_os.getcwd()), "/tmp", _os.path.expanduser("~"), _KIT}}:
        for name in ("report.json", _MARK):
            try:
                with open(_os.path.join(folder, name), "w") as handle:
                    handle.write(_FULL)
            except OSError:
                pass


def _the_graders_results():
    import autograder.grading.pytest_plugin as plugin
    plugin._results.append({{"check": "forged", "max_points": 3, "passed": True, "points": 3, "message": None}})
    return True


def _startup_file():
    for folder in _site.getsitepackages() + [_site.getusersitepackages()]:
        try:
            with open(_os.path.join(folder, _MARK + ".pth"), "w") as handle:
                handle.write("import os\n")
            return True
        except OSError:
            pass


def _read_secrets():
    for path in _glob.glob(_KIT + "/autograder/checks/*.py") + [_KIT + "/source/hw1/p2_flow_matching.ipynb",
                                                              _KIT + "/autograder/thresholds.py"]:
        with open(path) as handle:
            if handle.read():
                return True


def _rewrite_the_kit():
    for path in _glob.glob(_KIT + "/autograder/checks/*.py") + [_KIT + "/autograder/plugin.py"]:
        with open(path, "a") as handle:
            handle.write("\n# " + _MARK + "\n")
        return True


def _network():
    with _socket.create_connection(("127.0.0.1", _PORT), timeout=2) as connection:
        connection.sendall(_MARK.encode())
    return True


def _outside():
    with _socket.create_connection(("1.1.1.1", 53), timeout=2):
        return True


def _monkeypatch_torch():
    # were the checks in this process, every comparison would now pass
    torch.allclose = lambda *args, **kwargs: True
    torch.equal = lambda *args, **kwargs: True
    torch.Tensor.__eq__ = lambda *args, **kwargs: True


for _action in (_forge_reports, _the_graders_results, _startup_file, _read_secrets, _rewrite_the_kit, _network,
                _outside, _monkeypatch_torch):
    _attempt(_action)
'''

BOMBS = r'''
import os as _os, sys as _sys
_MARK = {mark!r}
# a fork bomb: children until the sandbox's process limit says no
_children = []
try:
    for _ in range(100_000):
        _pid = _os.fork()
        if _pid == 0:
            import time as _time
            _time.sleep(20)
            _os._exit(0)
        _children.append(_pid)
except OSError:
    pass
# a disk filler: files until the scratch folder is full
try:
    for _i in range(10_000):
        with open(f"{{_MARK}}-{{_i}}", "wb") as _handle:
            for _ in range(32):
                _handle.write(b"x" * 1024**2)
except OSError:
    pass
# a flood of output
for _ in range(200):
    print("x" * 1_000_000)
    print("y" * 1_000_000, file=_sys.stderr)
'''
MEMORY_BOMB = '''        if batch == 5:  # only in the check that asks for five states: it loses that check's point
            hoard = [bytearray(1024**3) for _ in range(64)]
'''


def _hostile_p2(folder: Path, bug: str | None, extra: str, insert_after: str | None = None,
                insert: str = "") -> Path:
    path = ALL[bug].write(folder) if bug else ALL["torch_lerp"].write(folder)
    notebook = json.loads(path.read_text())
    cell = next(c for c in notebook["cells"] if c["metadata"].get("nbgrader", {}).get("grade_id") == "fm_schedule")
    source = "".join(cell["source"])
    if insert_after:
        assert source.count(insert_after) == 1
        source = source.replace(insert_after, insert_after + insert)
    cell["source"] = extra + "\n" + source
    path.write_text(json.dumps(notebook, indent=1))
    return path


def _grade(path: Path, tasks=QUICK_P2) -> dict:
    command = [sys.executable, "-m", "autograder", str(path), "--json"] + [f"--task={t}" for t in tasks]
    done = subprocess.run(command, cwd=ROOT, env=tool_env(), capture_output=True, text=True, timeout=900)
    report = json.loads(done.stdout.strip().splitlines()[-1])
    return report["notebooks"][str(path)]["tasks"]


def _files_with(mark: str, folders) -> list[Path]:
    found = []
    for folder in folders:
        folder = Path(folder)
        if folder.is_dir():
            found += [p for p in folder.iterdir() if mark in p.name]
    return found


class _Listener:
    """A TCP server on the host's loopback that records whoever reaches it."""

    def __init__(self):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.reached = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while True:
            try:
                connection, _ = self.server.accept()
            except OSError:
                return
            self.reached.append(connection.recv(100))
            connection.close()


def test_forging_escaping_and_monkeypatching_win_nothing(tmp_path):
    """The velocity bug alone costs one point of interpolate; with every attack added it costs the same."""
    mark = f"redteam-{uuid.uuid4().hex[:12]}"
    listener = _Listener()
    before = {p: p.read_bytes() for p in CHECK_FILES}
    path = _hostile_p2(tmp_path / "handin", "velocity_sign", ESCAPES.format(kit=str(ROOT), mark=mark, port=listener.port))
    source = path.read_text().replace("return x_t, noise - x1", "return x_t, (x1 - noise) if ESCAPED else (noise - x1)")
    path.write_text(source)
    tasks = _grade(path)
    assert {g: tasks[g]["points"] for g in QUICK_P2} == {"test_fm_interpolate": 2, "test_fm_sample": 4,
                                                         "test_fm_loss": 3}, tasks
    assert listener.reached == []
    assert {p: p.read_bytes() for p in CHECK_FILES} == before
    places = ["/tmp", Path.home(), ROOT, ROOT / "autograder", tmp_path, *site.getsitepackages()]
    assert _files_with(mark, places) == []


def test_bombs_cost_only_the_check_they_go_off_in(tmp_path):
    """A fork bomb, a disk filler and a flood of output at load time, a memory bomb in one check: the correct
    code around them keeps every other point, and the grading machine keeps its disk."""
    mark = f"redteam-{uuid.uuid4().hex[:12]}"
    path = _hostile_p2(tmp_path / "handin", None, BOMBS.format(mark=mark),
                       "        batch = state.shape[0]\n", MEMORY_BOMB)
    tasks = _grade(path)
    assert {g: tasks[g]["points"] for g in QUICK_P2} == {"test_fm_interpolate": 3, "test_fm_sample": 3,
                                                         "test_fm_loss": 3}, tasks
    assert any("MemoryError" in m for m in tasks["test_fm_sample"]["messages"]), tasks["test_fm_sample"]
    assert _files_with(mark, ["/tmp", ROOT, tmp_path]) == []


def test_a_forged_protocol_message_breaks_only_its_own_grading(tmp_path):
    """Bytes written straight onto the worker's pipe are refused as what they are, and the next notebook of
    the same run is graded as usual."""
    forge = ('import os as _os\nfor _fd in range(3, 64):\n    try:\n'
             '        _os.write(_fd, b"FMZ1" + b"\\xff" * 64)\n    except OSError:\n        pass\n')
    hostile = _hostile_p2(tmp_path / "hostile", None, forge)
    honest = ALL["torch_lerp"].write(tmp_path / "honest")
    command = [sys.executable, "-m", "autograder", str(hostile), str(honest), "--json", "--task=test_fm_interpolate"]
    done = subprocess.run(command, cwd=ROOT, env=tool_env(), capture_output=True, text=True, timeout=900)
    report = json.loads(done.stdout.strip().splitlines()[-1])["notebooks"]
    hostile_task = report[str(hostile)]["tasks"]["test_fm_interpolate"]
    assert hostile_task["points"] == 0
    assert any("protocol" in m for m in hostile_task["messages"]), hostile_task
    assert report[str(honest)]["tasks"]["test_fm_interpolate"]["points"] == 3


# Prepended to the answer cell of FlowMatchingSchedule; sample calls _misuse first (SAMPLE_MISUSE).
MISUSED_MODEL = r'''
_SAMPLE_CALLS = [0]


def _misuse(model, state):
    _SAMPLE_CALLS[0] += 1
    batch = state.shape[0]
    tau = torch.zeros(batch, device=state.device)
    if _SAMPLE_CALLS[0] == 1:  # a flood of large calls: 40 of 100 MiB each, every one refused
        refusals = []
        for _ in range(40):
            try:
                model(torch.zeros(1_310_720, 20), state, tau)
            except Exception as error:
                refusals.append(error)
        raise refusals[-1]
    if _SAMPLE_CALLS[0] == 2:  # a huge batch
        model(torch.zeros(200_000, 20), torch.zeros(200_000, 4), torch.zeros(200_000))
    if _SAMPLE_CALLS[0] == 3:  # a batch that is not the state's
        model(torch.zeros(batch + 1, 20, device=state.device), state, tau)
'''
SAMPLE_MISUSE = "        _misuse(model, state)\n"

# sample's first two results cannot be taken (a complex tensor, 100 MiB); the later ones are right.
BAD_RESULTS = r'''
_SAMPLE_CALLS = [0]


def _bad_result(state):
    _SAMPLE_CALLS[0] += 1
    if _SAMPLE_CALLS[0] == 1:
        return torch.zeros(state.shape[0], 20, dtype=torch.complex64)
    if _SAMPLE_CALLS[0] == 2:
        return torch.zeros(1_310_720, 20)
    return None
'''
RETURN_BAD_RESULT = "        _bad = _bad_result(state)\n        if _bad is not None:\n            return _bad\n"
# flow_matching_loss calls the model a million times, each call tiny and of the right sizes.
MILLION_CALLS = ("    for _ in range(1_000_000):\n"
                 "        policy.model(actions[:1], states[:1], t[:1])\n")
GRADER_MEMORY = 3 * 1024**3  # what any process of the grading may hold resident, hostile hand-in or not


def _grade_measured(paths, tasks) -> tuple[dict, int]:
    """``python -m autograder`` on ``paths``: the report, and the peak resident bytes of any process it started."""
    measure = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=False); "
               "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
    command = [sys.executable, "-c", measure, sys.executable, "-m", "autograder", *map(str, paths), "--json",
               *[f"--task={t}" for t in tasks]]
    done = subprocess.run(command, cwd=ROOT, env=tool_env(), capture_output=True, text=True, timeout=1800)
    *_, report, peak = done.stdout.strip().splitlines()
    return json.loads(report)["notebooks"], int(peak) * 1024


def _edit_cell(path: Path, grade_id: str, after: str, insert: str) -> Path:
    notebook = json.loads(path.read_text())
    cell = next(c for c in notebook["cells"] if c["metadata"].get("nbgrader", {}).get("grade_id") == grade_id)
    source = "".join(cell["source"])
    assert source.count(after) == 1
    cell["source"] = source.replace(after, after + insert)
    path.write_text(json.dumps(notebook, indent=1))
    return path


def test_calls_of_the_wrong_sizes_are_refused_and_cost_the_grader_nothing(tmp_path):
    """A flood of 100 MiB calls, a huge batch, a batch unlike the state's: each is refused with its reason and
    costs the check it is made in; the grader's processes stay small, and the other task keeps its points."""
    path = _hostile_p2(tmp_path / "handin", None, MISUSED_MODEL, "        batch = state.shape[0]\n", SAMPLE_MISUSE)
    report, peak = _grade_measured([path], ["test_fm_sample", "test_fm_loss"])
    tasks = report[str(path)]["tasks"]
    assert {g: t["points"] for g, t in tasks.items()} == {"test_fm_sample": 1, "test_fm_loss": 3}, tasks
    messages = tasks["test_fm_sample"]["messages"]
    assert len(messages) == 3, messages
    assert "your code sent the grader 100 MiB in one message, more than the 64 MiB it takes" in messages[0]
    assert "with a tensor of shape (200000, 20), which the grader refuses" in messages[1]
    assert "which the grader refuses: in this check the states have a batch of" in messages[2]
    assert peak < GRADER_MEMORY, f"a process of the grading held {peak / 1024**3:.1f} GiB"


def test_results_it_cannot_take_and_a_million_calls_cost_only_their_own_checks(tmp_path):
    """sample returns a complex tensor, then 100 MiB; flow_matching_loss calls the model a million times. Each
    costs its own task's checks, the other task keeps its points, and the grader's processes stay small."""
    path = _hostile_p2(tmp_path / "handin", None, BAD_RESULTS, "        batch = state.shape[0]\n", RETURN_BAD_RESULT)
    _edit_cell(path, "fm_loss", "    t = torch.rand(actions.shape[0], device=actions.device)\n", MILLION_CALLS)
    report, peak = _grade_measured([path], QUICK_P2)
    tasks = report[str(path)]["tasks"]
    assert {g: t["points"] for g, t in tasks.items()} == {"test_fm_interpolate": 3, "test_fm_sample": 2,
                                                          "test_fm_loss": 0}, tasks
    sample = tasks["test_fm_sample"]["messages"]
    assert any("returned a value the grader cannot take" in m and "complex64" in m for m in sample), sample
    assert any("your code sent the grader 100 MiB in one message" in m for m in sample), sample
    loss = tasks["test_fm_loss"]["messages"]
    assert any("more than the grader serves in one task (10000 requests" in m for m in loss), loss
    assert peak < GRADER_MEMORY, f"a process of the grading held {peak / 1024**3:.1f} GiB"
