"""Build a term's student bundle, and check that it gives nothing away.

    python -m autograder.course.student_bundle [--out dist]      # what `make student` runs

writes, into ``dist/``::

    flappy-0.1.0-py3-none-any.whl      the student library, built with standard packaging
    flappy-hw1-student.zip             what students download:
        flappy-hw1/README.md           install, open, work, submit
        flappy-hw1/requirements.txt    every package pinned (torch's CPU build), the two wheels below by path
        flappy-hw1/wheels/             flappy and flappy-hw1-lab (JupyterLab / nbgrader settings)
        flappy-hw1/hw1/*.ipynb         the release notebooks

The pins are those of the instructor's environment (``environment.txt``), restricted to
what the student's side needs: the flappy wheel's dependencies, JupyterLab, nbgrader
(for Validate) and ipywidgets (for progress bars), with everything they require.

Before the archive is written, :func:`find_leaks` reads every file of it, the wheels'
contents included, for anything of the instructor's side: a line of a solution region
or of a model answer, a hidden-test line, a line of a hidden check module, of the bug
catalogue or of the pass-mark table. A bundle with a leak is not written.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from importlib import metadata
from pathlib import Path

from autograder.course.paths import ASSIGNMENT, NOTEBOOKS, RELEASE_DIR, ROOT
from flappy.files import atomic_open

STUDENT_FILES = Path(__file__).resolve().parent / "student_files"
BUNDLE_NAME = f"flappy-{ASSIGNMENT}"
ARCHIVE_NAME = f"{BUNDLE_NAME}-student.zip"
STUDENT_TOOLS = ("jupyterlab", "nbgrader", "ipywidgets")  # beside the flappy wheel's own dependencies
# Pinned and installed by pip, then removed from the kit's own environment by `make venv` (its import costs
# each process that reads a notebook about 2 s of CPU): a student's environment keeps it, with its dependencies.
REMOVED_FROM_THE_KITS_VENV = {"rfc3987-syntax": ("lark",)}
# PyPI's torch for Linux on x86-64 is the CUDA build, whose NVIDIA libraries add several GB that a
# course on the CPU never uses; PyTorch's own index serves the CPU build (about 190 MB) as
# "<version>+cpu". The pin "torch==<version>" admits that build (PEP 440 ignores a local label the pin
# does not name) and pip prefers it to PyPI's where both are offered (a local label sorts higher), so
# the index is named once for the whole file: where it can be reached the student gets the CPU build,
# and where it cannot, pip says so and takes PyPI's torch of the same version.
CPU_TORCH_INDEX = "https://download.pytorch.org/whl/cpu"

# The instructor's side: every line of these is a secret, unless it is too generic to tell anything.
SECRET_MODULES = ("autograder/course/bugs.py", "autograder/course/thresholds.py", "autograder/grading/training_cache.py")
SECRET_FOLDERS = ("autograder/grading/checks",)
MIN_SECRET_LINE = 20  # characters, spaces removed: shorter lines (imports, "return x") say nothing
# Lines of the instructor's files that the student side rightly shares: idioms that tell nothing.
SHARED_LINES = (
    "torch.manual_seed(0)",
    "torch.manual_seed(seed)",
    "@dataclass(frozen=True)",
    'with atomic_open(path, "wb") as handle:',
    "with torch.random.fork_rng(devices=[]):",
    "path.parent.mkdir(parents=True, exist_ok=True)",
    "raise AssertionError(problem)",
)


class BundleError(RuntimeError):
    """The bundle could not be built, or would give something away; the message says what."""


# -- building -----------------------------------------------------------------


def _normalized(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _installed(name: str) -> bool:
    try:
        metadata.version(name)
    except metadata.PackageNotFoundError:
        return False
    return True


def student_requirements(tools: tuple[str, ...] = STUDENT_TOOLS) -> list[str]:
    """``name==version`` of every package the flappy wheel and ``tools`` need, from the installed pins."""
    from packaging.requirements import Requirement
    from packaging.specifiers import SpecifierSet

    pinned = {}
    for line in (ROOT / "environment.txt").read_text().splitlines():
        if "==" in line and not line.startswith("#"):
            name, version = line.split("==", 1)
            pinned[_normalized(name)] = version.strip()
    todo = [Requirement(r) for r in metadata.requires("flappy") or []] + [Requirement(t) for t in tools]
    needed: dict[str, str] = {}  # normalized name -> the name as its distribution spells it
    extras_seen: dict[str, set] = {}
    while todo:
        requirement = todo.pop()
        name = _normalized(requirement.name)
        extras = {""} | set(requirement.extras)
        if extras <= extras_seen.get(name, set()):
            continue
        extras_seen.setdefault(name, set()).update(extras)
        if name not in pinned:
            raise BundleError(f"{requirement.name} is needed by the student's side but not pinned in environment.txt: "
                              "pin it there")
        if name in REMOVED_FROM_THE_KITS_VENV and not _installed(requirement.name):
            needed[name] = requirement.name
            todo += [Requirement(d) for d in REMOVED_FROM_THE_KITS_VENV[name]]
            continue
        installed = metadata.version(requirement.name)
        if not SpecifierSet(f"=={pinned[name]}").contains(installed):
            raise BundleError(f"{requirement.name} {installed} is installed but environment.txt pins {pinned[name]}: "
                              "run `make venv`")
        needed[name] = metadata.distribution(requirement.name).metadata["Name"]
        for text in metadata.requires(requirement.name) or []:
            dependency = Requirement(text)
            if dependency.marker is None or any(dependency.marker.evaluate({"extra": e}) for e in extras):
                todo.append(dependency)
    return sorted((f"{needed[name]}=={pinned[name]}" for name in needed), key=str.lower)


def with_cpu_torch(pins: list[str]) -> list[str]:
    """``pins`` with torch pinned by its public version alone, so that the CPU build's ``+cpu`` satisfies it."""
    lines = []
    for pin in pins:
        name, _, version = pin.partition("==")
        lines.append(f"{name}=={version.split('+')[0]}" if _normalized(name) == "torch" else pin)
    return lines


def requirements_text(pins: list[str], wheel_names: list[str]) -> str:
    """The bundle's ``requirements.txt``: the CPU build's index, every pin, the wheels by relative path."""
    lines = [
        "# Everything a student needs, pinned. Install from this folder:",
        "#   python3 -m venv .venv && .venv/bin/python -m pip install -r requirements.txt",
        "# torch comes as its CPU build: on Linux x86-64 from PyTorch's index below (PyPI's is the CUDA",
        "# build, several GB more; pip prefers the index's +cpu build of the pinned version and falls back",
        "# to PyPI's where the index cannot be reached); elsewhere PyPI's torch is the CPU build already.",
        f"--extra-index-url {CPU_TORCH_INDEX}",
        *with_cpu_torch(pins),
        *(f"./wheels/{name}" for name in wheel_names),
    ]
    return "\n".join(lines) + "\n"


def build_wheel(project: Path, parts: tuple[str, ...], out: Path) -> Path:
    """Build the wheel of ``project`` (only its ``parts`` are copied) into ``out``; the wheel's path."""
    with tempfile.TemporaryDirectory(prefix="wheel-") as tmp:
        tree = Path(tmp) / project.name
        tree.mkdir()
        for part in parts:
            source = project / part
            if source.is_dir():
                shutil.copytree(source, tree / part, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            else:
                shutil.copy(source, tree / part)
        # A fixed SOURCE_DATE_EPOCH stamps the wheel's files alike, so the same sources give the same wheel.
        env = {**os.environ, "SOURCE_DATE_EPOCH": "1767225600"}
        done = subprocess.run([sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(out), "."],
                              cwd=tree, env=env, capture_output=True, text=True, stdin=subprocess.DEVNULL)
        if done.returncode != 0:
            raise BundleError(f"building the wheel of {project.name} failed:\n"
                              f"{done.stdout[-2000:]}{done.stderr[-2000:]}")
    wheels = sorted(out.glob("*.whl"), key=lambda p: p.stat().st_mtime)
    return wheels[-1]


def assemble(folder: Path) -> dict[str, bytes]:
    """Build both wheels and return the bundle's files as ``{path inside the archive: bytes}``."""
    wheels = folder / "wheels"
    flappy_wheel = build_wheel(ROOT, ("pyproject.toml", "flappy"), wheels)
    lab_wheel = build_wheel(STUDENT_FILES / "lab", ("pyproject.toml", "jupyter"), wheels)
    requirements = requirements_text(student_requirements(), [flappy_wheel.name, lab_wheel.name])
    files = {
        "README.md": (STUDENT_FILES / "README.md").read_bytes(),
        "requirements.txt": requirements.encode(),
        f"wheels/{flappy_wheel.name}": flappy_wheel.read_bytes(),
        f"wheels/{lab_wheel.name}": lab_wheel.read_bytes(),
    }
    for name in NOTEBOOKS:
        files[f"{ASSIGNMENT}/{name}"] = (RELEASE_DIR / name).read_bytes()
    return {f"{BUNDLE_NAME}/{path}": data for path, data in files.items()}


def archive(files: dict[str, bytes]) -> bytes:
    """A zip of ``files``, with fixed timestamps so the same files give the same archive."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(files):
            info = zipfile.ZipInfo(path, date_time=(2026, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, files[path])
    return buffer.getvalue()


def build(out: Path) -> tuple[Path, Path]:
    """Build the bundle into ``out``: ``(wheel, archive)``. Refuses, writing nothing, when it would leak."""
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="bundle-") as tmp:
        files = assemble(Path(tmp))
        data = archive(files)
        leaks = find_leaks({ARCHIVE_NAME: data})
        if leaks:
            raise BundleError("the bundle would give away the instructor's side:\n  " + "\n  ".join(leaks[:20]))
        wheel_path = next(p for p in files if p.startswith(f"{BUNDLE_NAME}/wheels/flappy-"))
        wheel = out / Path(wheel_path).name
        with atomic_open(wheel, "wb") as handle:
            handle.write(files[wheel_path])
    target = out / ARCHIVE_NAME
    with atomic_open(target, "wb") as handle:
        handle.write(data)
    return wheel, target


# -- the leak check ---------------------------------------------------------


def _squeeze(line: str) -> str:
    return re.sub(r"\s+", "", line)


def _regions(text: str, begin: str, end: str) -> list[str]:
    return re.findall(rf"{re.escape(begin)}\n(.*?)\n[ \t]*{re.escape(end)}", text, re.S)


def secret_lines(root: Path = ROOT, hidden_tests: bool = True, files: list[str] | None = None) -> dict[str, str]:
    """``{squeezed line: where it comes from}`` for every telling line of the instructor's side.

    The solution regions and model answers of ``source/``, their hidden-test regions where
    ``hidden_tests``, and every line of ``files`` (paths under ``root``; default: the hidden
    checks, the catalogue and the pass marks) that is not an import.
    """
    found: dict[str, str] = {}
    shared = {_squeeze(line) for line in SHARED_LINES}

    def add(text: str, where: str) -> None:
        for line in text.splitlines():
            key = _squeeze(line)
            if len(key) >= MIN_SECRET_LINE and key not in shared:
                found.setdefault(key, where)

    for name in NOTEBOOKS:
        notebook = json.loads((root / "source" / ASSIGNMENT / name).read_text(encoding="utf-8"))
        for cell in notebook["cells"]:
            source = "".join(cell["source"])
            for region in _regions(source, "### BEGIN SOLUTION", "### END SOLUTION"):
                kind = "model answer" if cell["cell_type"] == "markdown" else "solution"
                add(region, f"a {kind} line of {name}")
            if hidden_tests:
                for region in _regions(source, "### BEGIN HIDDEN TESTS", "### END HIDDEN TESTS"):
                    add(region, f"a hidden-test line of {name}")
    if files is None:
        files = list(SECRET_MODULES) + [str(p.relative_to(root)) for folder in SECRET_FOLDERS
                                         for p in sorted((root / folder).glob("*.py"))]
    for relative in files:
        path = root / relative
        if not path.exists():
            continue
        text = path.read_text(encoding="utf-8")
        # Import lines of a hidden check name the public checks it reuses: those are shared.
        text = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith(("from ", "import ")))
        add(text, f"a line of {Path(relative).as_posix()}")
    return found


def _texts(name: str, data: bytes):
    """``(path, text)`` of every readable file in ``data``, opening archives (zip, wheel) recursively."""
    if name.endswith((".zip", ".whl")):
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            for member in zf.namelist():
                yield from _texts(f"{name}/{member}", zf.read(member))
        return
    try:
        yield name, data.decode("utf-8")
    except UnicodeDecodeError:
        return


def find_leaks(files: dict[str, bytes], root: Path = ROOT) -> list[str]:
    """One line per leak found in ``files`` (``{name: bytes}``; archives are opened), or ``[]``."""
    return scan(files, secret_lines(root), r"(^|/)(autograder|source|solutions)/", ("bugs.py", "thresholds.py"))


def scan(files: dict[str, bytes], secrets: dict[str, str], instructor_path: str, instructor_names: tuple) -> list[str]:
    """One line per leak in ``files``: a file of the instructor's side (its path matches the pattern
    ``instructor_path``, or its name ends with one of ``instructor_names``), or a line of ``secrets``
    (``{squeezed line: where it comes from}``) in any file or notebook cell."""
    leaks = []
    for path, text in ((p, t) for name, data in files.items() for p, t in _texts(name, data)):
        if re.search(instructor_path, path) or path.endswith(instructor_names):
            leaks.append(f"{path}: a file of the instructor's side")
            continue
        if path.endswith(".ipynb"):  # a notebook's JSON escapes its lines: read its cells' sources
            try:
                text = "\n".join("".join(c.get("source", "")) for c in json.loads(text).get("cells", []))
            except (json.JSONDecodeError, AttributeError):
                pass
        for number, line in enumerate(text.splitlines(), 1):
            where = secrets.get(_squeeze(line))
            if where:
                leaks.append(f"{path}:{number}: {where}: {line.strip()[:80]}")
    return leaks


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m autograder.course.student_bundle", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "dist", help="where the wheel and the archive go")
    args = parser.parse_args(argv)
    try:
        wheel, target = build(args.out)
    except BundleError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    for path in (wheel, target):
        print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
