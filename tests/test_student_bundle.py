"""The student bundle: what it holds, that it gives nothing away, and that it installs and runs on its own."""

import io
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from autograder.course import student_bundle
from autograder.course.paths import P1_NOTEBOOK, ROOT, SOURCE_DIR
from autograder.course.student_bundle import ARCHIVE_NAME, BUNDLE_NAME, BundleError, find_leaks
from student_env import student_shell


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    """``(wheel path, archive path)`` of a bundle built once for this module."""
    return student_bundle.build(tmp_path_factory.mktemp("dist"))


def _members(data: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        return {name: zf.read(name) for name in zf.namelist()}


def _zipped(files: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buffer.getvalue()


def test_the_bundle_holds_the_release_the_wheels_and_the_pins(bundle):
    wheel, archive = bundle
    members = _members(archive.read_bytes())
    assert sorted(members) == sorted(f"{BUNDLE_NAME}/{p}" for p in (
        "README.md", "requirements.txt", "hw1/p1_behaviour_cloning.ipynb", "hw1/p2_flow_matching.ipynb",
        "hw1/p3_dagger.ipynb", f"wheels/{wheel.name}", "wheels/flappy_hw1_lab-0.1.0-py3-none-any.whl"))
    requirements = members[f"{BUNDLE_NAME}/requirements.txt"].decode().splitlines()
    for pin in ("jupyterlab==4.6.7", "nbgrader==0.9.6", "gymnasium==1.4.0", "ipywidgets==8.1.9"):
        assert pin in requirements
    assert "torch==2.13.0" in requirements
    assert f"./wheels/{wheel.name}" in requirements
    names = {line.split("==")[0].lower() for line in requirements if "==" in line}
    assert not names & {"pytest", "pytest-xdist", "import-linter", "build"}, "instructor tools are not the students'"
    library = _members(wheel.read_bytes())
    assert {name.split("/")[0] for name in library} == {"flappy", "flappy-0.1.0.dist-info"}
    assert f"{BUNDLE_NAME}/hw1/{P1_NOTEBOOK}" in members


PLATFORMS = {  # the markers' variables of a student's machine
    "Linux PC": {"sys_platform": "linux", "platform_machine": "x86_64"},
    "Linux on ARM": {"sys_platform": "linux", "platform_machine": "aarch64"},
    "Mac": {"sys_platform": "darwin", "platform_machine": "arm64"},
    "Windows": {"sys_platform": "win32", "platform_machine": "AMD64"},
}


def _requirements_for(text: str, platform: dict) -> dict[str, str]:
    """``{name: specifier}`` of the requirement lines of ``text`` that apply on ``platform``."""
    from packaging.requirements import Requirement

    found = {}
    for line in text.splitlines():
        if not line or line.startswith(("#", "-", "./")):
            continue
        requirement = Requirement(line)
        if requirement.marker is None or requirement.marker.evaluate(platform):
            assert requirement.name not in found, f"{requirement.name} is pinned twice on {platform}"
            found[requirement.name] = str(requirement.specifier)
    return found


def test_the_install_takes_torchs_cpu_build_on_linux_and_one_torch_everywhere():
    text = student_bundle.requirements_text(["numpy==2.4.0", "torch==2.13.0", "tqdm==4.70.1"], ["flappy.whl"])
    lines = text.splitlines()
    index = lines.index(f"--extra-index-url {student_bundle.CPU_TORCH_INDEX}")
    assert student_bundle.CPU_TORCH_INDEX == "https://download.pytorch.org/whl/cpu"
    assert index < min(i for i, line in enumerate(lines) if "==" in line and not line.startswith("#"))
    torch_pins = {name: _requirements_for(text, platform)["torch"] for name, platform in PLATFORMS.items()}
    assert set(torch_pins.values()) == {"==2.13.0"}
    # The pin admits the CPU build PyTorch's index serves (pip prefers it: a local label sorts higher),
    # and PyPI's build of the same version where that index cannot be reached.
    from packaging.specifiers import SpecifierSet
    from packaging.version import Version

    assert all(version in SpecifierSet("==2.13.0") for version in ("2.13.0+cpu", "2.13.0"))
    assert Version("2.13.0+cpu") > Version("2.13.0")
    for platform in PLATFORMS.values():
        assert _requirements_for(text, platform).keys() == {"numpy", "torch", "tqdm"}
    assert "./wheels/flappy.whl" in lines


def test_the_students_jupyterlab_asks_nothing_about_news():
    page_config = json.loads((student_bundle.STUDENT_FILES / "lab" / "jupyter" / "page_config.json").read_text())
    plugin = "@jupyterlab/apputils-extension:announcements"
    assert page_config["disabledExtensions"][plugin] is True
    static = Path(sys.prefix) / "share" / "jupyter" / "lab" / "static"
    assert any(plugin in path.read_text(errors="ignore") for path in static.glob("jlab_core.*.js")), (
        f"this JupyterLab has no plugin {plugin}: the news setting has moved")


def test_validate_with_the_students_settings_warns_of_no_unencrypted_kernel(tmp_path):
    import nbformat

    shutil.copy(student_bundle.STUDENT_FILES / "lab" / "jupyter" / "nbgrader_config.py", tmp_path)
    notebook = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("print(6 * 7)")])
    nbformat.write(notebook, tmp_path / "tiny.ipynb")
    env = {**os.environ, "JUPYTER_CONFIG_DIR": str(tmp_path / "config"), "PYTHONWARNINGS": "ignore"}
    done = subprocess.run([sys.executable, "-m", "nbgrader", "validate", "tiny.ipynb"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)
    output = done.stdout + done.stderr
    assert "Success! Your notebook passes all the tests." in output, output
    assert "WARNING" not in output and "without encryption" not in output, output


def test_the_same_sources_build_the_same_archive(bundle, tmp_path):
    _, archive = bundle
    _, again = student_bundle.build(tmp_path)
    assert _members(again.read_bytes()) .keys() == _members(archive.read_bytes()).keys()
    assert again.read_bytes() == archive.read_bytes()


def test_the_bundle_gives_nothing_away(bundle):
    wheel, archive = bundle
    assert find_leaks({wheel.name: wheel.read_bytes(), archive.name: archive.read_bytes()}) == []


def _solution_line(grade_id: str) -> str:
    notebook = json.loads((SOURCE_DIR / P1_NOTEBOOK).read_text())
    cell = next(c for c in notebook["cells"] if c["metadata"].get("nbgrader", {}).get("grade_id") == grade_id)
    source = "".join(cell["source"])
    region = source.split("### BEGIN SOLUTION\n", 1)[1].split("### END SOLUTION", 1)[0]
    return max(region.splitlines(), key=len)


def _plant_in_notebook(members: dict, line: str) -> None:
    path = f"{BUNDLE_NAME}/hw1/{P1_NOTEBOOK}"
    notebook = json.loads(members[path])
    notebook["cells"][0]["source"] = list(notebook["cells"][0]["source"]) + ["\n", line]
    members[path] = json.dumps(notebook, indent=1).encode()


def _plant_in_wheel(members: dict, line: str) -> None:
    path = next(p for p in members if p.startswith(f"{BUNDLE_NAME}/wheels/flappy-"))
    library = _members(members[path])
    library["flappy/plots.py"] += ("\n" + line + "\n").encode()
    members[path] = _zipped(library)


def _line_of(relative: str, contains: str) -> str:
    return next(line for line in (ROOT / relative).read_text().splitlines() if contains in line)


PLANTS = {
    "solution line in a notebook": (lambda: _solution_line("bc_loss"), _plant_in_notebook, "a solution line"),
    "model answer in a notebook": (lambda: _solution_line("written_bc_failure"), _plant_in_notebook,
                                   "a model answer line"),
    "hidden-test line in the wheel": (lambda: 'check("test_bc_policy")', _plant_in_wheel, "a hidden-test line"),
    "hidden check in the wheel": (lambda: _line_of("autograder/grading/checks/fm_sample.py", "def check_euler"),
                                  _plant_in_wheel, "autograder/grading/checks/fm_sample.py"),
    "pass mark in the wheel": (lambda: _line_of("autograder/course/thresholds.py", "FM_HARD_MIN_MEAN ="), _plant_in_wheel,
                               "autograder/course/thresholds.py"),
    "bug catalogue in a notebook": (lambda: _line_of("autograder/course/bugs.py", "def expected"), _plant_in_notebook,
                                    "autograder/course/bugs.py"),
}


@pytest.mark.parametrize("plant", sorted(PLANTS))
def test_a_planted_leak_is_found(bundle, plant):
    line, place, where = PLANTS[plant]
    _, archive = bundle
    members = _members(archive.read_bytes())
    place(members, line())
    leaks = find_leaks({ARCHIVE_NAME: _zipped(members)})
    assert leaks and all(where in leak for leak in leaks), leaks


def test_a_file_of_the_instructors_side_is_a_leak(bundle):
    _, archive = bundle
    members = _members(archive.read_bytes())
    members[f"{BUNDLE_NAME}/autograder/checks/bc_easy.py"] = b"pass\n"
    leaks = find_leaks({ARCHIVE_NAME: _zipped(members)})
    assert leaks == [f"{ARCHIVE_NAME}/{BUNDLE_NAME}/autograder/checks/bc_easy.py: a file of the instructor's side"]


def test_a_leaking_bundle_is_refused_and_nothing_is_written(monkeypatch, tmp_path):
    real = student_bundle.assemble

    def leaky(folder):
        members = real(folder)
        _plant_in_notebook(members, _solution_line("bc_policy"))
        return members

    monkeypatch.setattr(student_bundle, "assemble", leaky)
    with pytest.raises(BundleError, match="would give away the instructor's side"):
        student_bundle.build(tmp_path / "dist")
    assert list((tmp_path / "dist").iterdir()) == []


@pytest.mark.slow
def test_the_bundle_installs_in_a_fresh_environment_with_jupyter_set_up_for_students(student_env, tmp_path):
    # The bundle, unzipped and installed as its README says (pip's exit status and output checked there):
    # the environment the run's browser tests use too (tests/student_env.py). Nothing of the kit: no
    # PYTHONPATH, no working folder inside it, a home of its own.
    home, python = student_env.home, student_env.python
    env = student_shell(tmp_path)

    def run(*args, cwd=home):
        return subprocess.run([str(python), *args], cwd=cwd, env=env, capture_output=True, text=True)

    probe = run("-c", "import flappy, sys; print(flappy.__file__); import autograder")
    assert str(home / ".venv") in probe.stdout and "No module named 'autograder'" in probe.stderr
    settings = run("-c", "from nbgrader.apps.validateapp import ValidateApp\n"
                         "app = ValidateApp(); app.load_config_file(); print(app.config.Execute.timeout)",
                   cwd=tmp_path)
    assert settings.stdout.strip().splitlines()[-1] == "600", settings.stdout + settings.stderr
    extensions = run("-m", "jupyter", "server", "extension", "list")
    listing = re.sub(r"\x1b\[[0-9;]*m", "", extensions.stdout + extensions.stderr)  # without its colours
    assert "nbgrader.server_extensions.formgrader disabled" in listing, listing
    assert "nbgrader.server_extensions.validate_assignment enabled" in listing, listing
    lab = run("-m", "jupyter", "labextension", "list")
    disabled = re.sub(r"\x1b\[[0-9;]*m", "", lab.stdout + lab.stderr).partition("Disabled extensions:")[2]
    for plugin in ("formgrader", "create-assignment", "assignment-list", "course-list"):
        assert f"@jupyter/nbgrader:{plugin}" in disabled, lab.stdout + lab.stderr
    assert "@jupyterlab/apputils-extension:announcements" in disabled, "JupyterLab asks nothing about news"

    # The notebooks of a copy of the bundle's folder: what this test runs and fills in is its own.
    hw1 = student_env.notebooks(tmp_path)
    untouched = run("-m", "nbgrader", "validate", f"{hw1.name}/{P1_NOTEBOOK}", cwd=hw1.parent)
    assert "VALIDATION FAILED" in untouched.stdout and 'run_checks("test_bc_policy"' in untouched.stdout, (
        untouched.stdout[-3000:])

    # P1 with its answers runs in this environment in tests/test_browser.py, through JupyterLab as a student runs it.
