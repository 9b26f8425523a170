"""Build the Gradescope autograder zip, and check that it carries no answer.

    python -m autograder.classroom.gradescope build [--out dist]      # what `make gradescope` runs

writes ``dist/flappy-hw1-gradescope.zip``, whose root Gradescope unpacks into
``/autograder/source``::

    setup.sh                   bubblewrap, Python, the pinned packages (once per image)
    run_autograder             grades one submission (python -m autograder.classroom.gradescope run)
    requirements.txt           the pins of environment.txt that grading needs
    gradescope_settings.json   who sees what, and when (autograder.classroom.gradescope.grader)
    autograder/                the grader: the modules grading imports, the checks, answer_cells.json
    flappy/                    the course library
    release/hw1/*.ipynb        the release notebooks that hand-ins are repaired to

The grader's modules are those that grading imports, followed from its entry points
(:data:`ENTRY_POINTS`, every check module), so a module a new task's checks need comes
along and the instructor's tools (nbgrader's plug-ins, the class round, the bundles,
the bug catalogue) stay behind. The checks, the pass marks and the grader's code are in
the zip by design: Gradescope's staff-only source holds them. What must not be there is
an answer: :func:`find_leaks` reads every file for a line of a solution region or a model
answer of the instructor notebooks, or of the bug catalogue, and a zip with one is not
written. The instructor notebooks stay behind too: the names their answer cells define
travel as ``autograder/grading/answer_cells.json`` (:data:`autograder.grading.course_cells.ANSWER_CELLS`).
"""

from __future__ import annotations

import ast
import io
import json
import sys
import zipfile
from pathlib import Path

from autograder.course.paths import ASSIGNMENT, NOTEBOOKS, RELEASE_DIR, ROOT
from autograder.course.student_bundle import (
    CPU_TORCH_INDEX,
    BundleError,
    scan,
    secret_lines,
    student_requirements,
    with_cpu_torch,
)
from flappy.files import atomic_open

FILES = Path(__file__).resolve().parent / "files"
ARCHIVE_NAME = f"flappy-{ASSIGNMENT}-gradescope.zip"
GRADER_TOOLS = ("pytest", "nbformat")  # beside the flappy library's own dependencies
ENTRY_POINTS = ("autograder/__init__.py", "autograder/classroom/gradescope/__main__.py", "autograder/grading/pytest_plugin.py",
                "autograder/grading/worker.py")
CHECKS = "autograder/grading/checks"
BUILD_SIDE = ("autograder.classroom.gradescope.bundle",)  # imported by `build` only
CATALOGUE = ("autograder/course/bugs.py", "autograder/course/broken_handins.py")  # known bugs and broken hand-ins, with their points
EXECUTABLE = ("setup.sh", "run_autograder")


# -- what goes in ---------------------------------------------------------------


def _imported_modules(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names |= {node.module} | {f"{node.module}.{alias.name}" for alias in node.names}
    return names


def grader_modules(root: Path = ROOT) -> list[str]:
    """Paths (relative to ``root``) of the grader's files that grading imports, and every check module."""
    todo = [root / p for p in ENTRY_POINTS] + sorted((root / CHECKS).glob("*.py"))
    seen: set[Path] = set()
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        for name in _imported_modules(path):
            if name.split(".")[0] != "autograder" or name in BUILD_SIDE:
                continue
            module = root.joinpath(*name.split("."))
            for candidate in (module.with_suffix(".py"), module / "__init__.py"):
                if candidate.exists():
                    todo.append(candidate)
        # A module's packages run their __init__ first: each goes in beside it.
        todo += [folder / "__init__.py" for folder in path.parents
                 if root in folder.parents and (folder / "__init__.py").exists()]
    return sorted(str(p.relative_to(root)) for p in seen)


def requirements() -> str:
    """``requirements.txt``: the CPU build's index, then every pin grading needs, torch as its exact CPU build.

    Gradescope's image is Linux x86-64, where PyPI's torch is the CUDA build: ``+cpu`` pins
    the CPU build of PyTorch's index, so that an index out of reach fails the image's build
    instead of quietly installing several GB of CUDA packages.
    """
    pins = [f"{pin.split('+')[0]}+cpu" if pin.lower().startswith("torch==") else pin
            for pin in with_cpu_torch(student_requirements(GRADER_TOOLS))]
    lines = ["# What the grader needs, pinned from the kit's environment.txt; setup.sh installs it.",
             f"--extra-index-url {CPU_TORCH_INDEX}", *pins]
    return "\n".join(lines) + "\n"


def answer_cells_manifest() -> bytes:
    """Each notebook's answer cells and the names they define, read from the instructor notebooks."""
    from autograder.grading.course_cells import course_answer_cells

    return (json.dumps({name: course_answer_cells(name) for name in NOTEBOOKS}, indent=1) + "\n").encode()


def assemble(root: Path = ROOT) -> dict[str, bytes]:
    """The zip's files, ``{path inside it: bytes}``."""
    missing = [name for name in NOTEBOOKS if not (RELEASE_DIR / name).exists()]
    if missing:
        raise BundleError(f"no release of {', '.join(missing)} in {RELEASE_DIR.relative_to(ROOT)}: run `make release`")
    files = {name: (FILES / name).read_bytes() for name in EXECUTABLE}
    files["gradescope_settings.json"] = (FILES / "settings.json").read_bytes()
    files["requirements.txt"] = requirements().encode()
    for path in grader_modules(root):
        files[path] = (root / path).read_bytes()
    for path in sorted((root / CHECKS).iterdir()):
        if path.is_file() and path.suffix in (".py", ".ini"):
            files[str(path.relative_to(root))] = path.read_bytes()
    files["autograder/grading/answer_cells.json"] = answer_cells_manifest()
    for path in sorted((root / "flappy").rglob("*")):
        if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc":
            files[str(path.relative_to(root))] = path.read_bytes()
    for name in NOTEBOOKS:
        files[f"release/{ASSIGNMENT}/{name}"] = (RELEASE_DIR / name).read_bytes()
    return files


def archive(files: dict[str, bytes]) -> bytes:
    """A zip of ``files`` at its root, fixed timestamps, the two scripts executable."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(files):
            info = zipfile.ZipInfo(path, date_time=(2026, 1, 1, 0, 0, 0))
            info.external_attr = (0o755 if path in EXECUTABLE else 0o644) << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, files[path])
    return buffer.getvalue()


# -- the leak check -------------------------------------------------------------


def answer_lines(root: Path = ROOT) -> dict[str, str]:
    """``{squeezed line: where it comes from}``: the solutions, the model answers and the bug catalogue.

    The student bundle's secret lines without the hidden tests and checks, which this zip carries.
    """
    return secret_lines(root, hidden_tests=False, files=list(CATALOGUE))


def find_leaks(files: dict[str, bytes], root: Path = ROOT) -> list[str]:
    """One line per answer found in ``files`` (``{name: bytes}``; archives are opened), or ``[]``."""
    catalogue = tuple(Path(p).name for p in CATALOGUE)
    return scan(files, answer_lines(root), r"(^|/)(source|solutions)/", catalogue)


# -- building -------------------------------------------------------------------------


def build(out: Path) -> Path:
    """Write the zip into ``out``; refuses, writing nothing, when it would carry an answer."""
    data = archive(assemble())
    leaks = find_leaks({ARCHIVE_NAME: data})
    if leaks:
        raise BundleError("the Gradescope autograder would give away answers:\n  " + "\n  ".join(leaks[:20]))
    target = out / ARCHIVE_NAME
    with atomic_open(target, "wb") as handle:
        handle.write(data)
    return target


def build_and_report(out: Path) -> int:
    try:
        target = build(out)
    except BundleError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(f"wrote {target} ({target.stat().st_size / 1e3:.0f} kB): upload it as the assignment's autograder")
    return 0
