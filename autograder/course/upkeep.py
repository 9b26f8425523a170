"""Course upkeep: regenerate ``release/`` with nbgrader, execute ``solutions/``, check freshness.

    python -m autograder.course release     # nbgrader generate_assignment into release/
    python -m autograder.course solutions [--only NAME]   # execute source/ notebooks into solutions/ (the answer key)
    python -m autograder.course check       # fail if release/ is not what source/ generates

Generation runs in a temporary copy of the course, so a failed run never leaves a
half-written ``release/`` behind, and no gradebook is touched.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from autograder.course.paths import ASSIGNMENT, NOTEBOOKS, ROOT, tool_env
from flappy.files import atomic_open, files_digest


def copy_course_files(folder: Path, root: Path = ROOT) -> None:
    """Copy ``nbgrader_config.py`` and ``source/`` into ``folder``: what nbgrader needs to grade there."""
    (folder / "source").mkdir(parents=True, exist_ok=True)
    shutil.copy(root / "nbgrader_config.py", folder)
    shutil.copytree(root / "source" / ASSIGNMENT, folder / "source" / ASSIGNMENT, dirs_exist_ok=True,
                    ignore=shutil.ignore_patterns(".ipynb_checkpoints", "__pycache__"))


# A run that makes many course folders of one kit (the kit's tests) may name a folder here: each distinct
# course (its files, the kit's code, nbgrader's version) is generated once, and copied after that.
COURSE_CACHE_VARIABLE = "AUTOGRADER_COURSE_CACHE"


def make_course_folder(folder: Path, root: Path = ROOT, db_url: str | None = None) -> None:
    """Copy the course files into ``folder`` and run ``nbgrader generate_assignment`` (into ``db_url`` if given)."""
    copy_course_files(folder, root)
    # Only a course with its own SQLite gradebook is a folder alone; a database server's rows are elsewhere.
    kept = _kept_course(folder) if db_url is None else None
    if kept is not None and kept.is_dir():
        shutil.copytree(kept, folder, dirs_exist_ok=True)
        return
    database = ["--db", db_url] if db_url else []
    done = subprocess.run(
        [sys.executable, "-m", "nbgrader", "generate_assignment", ASSIGNMENT, "--force", *database],
        cwd=folder, env=tool_env(), capture_output=True, text=True, stdin=subprocess.DEVNULL,
    )
    if done.returncode != 0:
        raise RuntimeError(f"nbgrader generate_assignment failed (exit {done.returncode}):\n"
                           f"{done.stdout[-2000:]}\n{done.stderr[-3000:]}")
    if kept is not None:
        _keep_course(folder, kept)


def _kept_course(folder: Path) -> Path | None:
    """Where the generated course of ``folder``'s files is kept (``None`` unless the run asks for it)."""
    import hashlib
    import os
    from importlib.metadata import version

    cache = os.environ.get(COURSE_CACHE_VARIABLE)
    if not cache:
        return None
    # The course's own files, and the kit's code that nbgrader_config.py loads into nbgrader.
    salt = json.dumps([version("nbgrader"), files_digest(folder, ["**/*"]),
                       files_digest(ROOT, ["autograder/**/*.py", "flappy/**/*.py"])])
    return Path(cache) / f"course-{hashlib.sha256(salt.encode()).hexdigest()[:24]}"


def _keep_course(folder: Path, kept: Path) -> None:
    """Copy the generated ``folder`` to ``kept`` whole or not at all (two makers of one course both may)."""
    kept.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=kept.name + ".", dir=kept.parent))
    try:
        shutil.copytree(folder, staging, dirs_exist_ok=True,
                        ignore=shutil.ignore_patterns(".ipynb_checkpoints", "__pycache__"))
        staging.rename(kept)
    except OSError:  # the other one was first: its copy is the same
        shutil.rmtree(staging, ignore_errors=True)


def generate_release(root: Path = ROOT) -> dict[str, dict]:
    """Run ``nbgrader generate_assignment`` on a copy of the course; ``{name: notebook json}``."""
    with tempfile.TemporaryDirectory() as tmp:
        course = Path(tmp)
        make_course_folder(course, root)
        out = course / "release" / ASSIGNMENT
        return {name: json.loads((out / name).read_text()) for name in NOTEBOOKS}


def write_release(root: Path = ROOT) -> None:
    """Replace ``release/hw1`` with freshly generated student notebooks."""
    notebooks = generate_release(root)
    target = root / "release" / ASSIGNMENT
    target.mkdir(parents=True, exist_ok=True)
    for name, notebook in notebooks.items():
        _write_json_atomically(target / name, notebook)
        print(f"wrote {target.relative_to(root) / name}")


def stale_release(root: Path = ROOT) -> list[str]:
    """Names of the release notebooks that differ from what ``source/`` generates now."""
    fresh = generate_release(root)
    stale = []
    for name, notebook in fresh.items():
        path = root / "release" / ASSIGNMENT / name
        if not path.exists() or json.loads(path.read_text()) != notebook:
            stale.append(name)
    return stale


def run_top_to_bottom(path: Path, timeout: int, env: dict):
    """Execute the notebook at ``path`` in its own folder, as Run All does: ``(notebook, wall seconds, errors)``,
    the errors as ``"cell id: name: value"`` lines (the cells tagged raises-exception let it go on past them)."""
    import nbformat
    from nbclient import NotebookClient

    notebook = nbformat.read(path, as_version=4)
    client = NotebookClient(notebook, timeout=timeout, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    start = time.perf_counter()
    client.execute(env=env)
    seconds = time.perf_counter() - start
    failed = [f"{cell.get('id')}: {output.ename}: {output.evalue}" for cell in notebook.cells
              for output in cell.get("outputs", []) if output.get("output_type") == "error"]
    return notebook, seconds, failed


def execute_solutions(root: Path = ROOT, timeout: int = 600, only: list[str] | None = None) -> None:
    """Execute each source notebook (those of ``only``, if given) top to bottom and save it, outputs included,
    in ``solutions/``. The hidden-test cells import this kit's grader: ``tool_env`` puts it on the path."""
    import nbformat

    source = root / "source" / ASSIGNMENT
    target = root / "solutions" / ASSIGNMENT
    target.mkdir(parents=True, exist_ok=True)
    unknown = sorted(set(only or ()) - set(NOTEBOOKS))
    if unknown:
        raise SystemExit(f"error: {', '.join(unknown)} is not a notebook of {ASSIGNMENT}: use one of {', '.join(NOTEBOOKS)}")
    for name in [n for n in NOTEBOOKS if not only or n in only]:
        notebook, seconds, failed = run_top_to_bottom(source / name, timeout, tool_env())
        # The cells tagged raises-exception let nbclient go on past an error, as Run All does for a student;
        # an answer key has none to show, so one here is a broken reference answer, not an output to keep.
        if failed:
            raise SystemExit(f"error: {name} raised in {len(failed)} cell(s), so solutions/ keeps its old copy:\n"
                             + "\n".join(failed))
        _write_json_atomically(target / name, json.loads(nbformat.writes(notebook)))
        print(f"executed {name} in {seconds:.0f} s -> {target.relative_to(root) / name}")


def fill_reference_answers(release: Path, written: bool = True, root: Path = ROOT) -> None:
    """Put the reference answers of ``source/`` into the answer cells of a release notebook, in place.

    ``written=False`` fills only the code tasks' cells and leaves the written answers as released.
    """
    source = json.loads((root / "source" / ASSIGNMENT / release.name).read_text())
    answers = {c["metadata"]["nbgrader"]["grade_id"]: c["source"] for c in source["cells"]
               if c["metadata"].get("nbgrader", {}).get("solution") and (written or c["cell_type"] == "code")}
    notebook = json.loads(release.read_text())
    for cell in notebook["cells"]:
        grade_id = cell["metadata"].get("nbgrader", {}).get("grade_id")
        if grade_id in answers:
            text = "".join(answers[grade_id])
            cell["source"] = "".join(line for line in text.splitlines(keepends=True)
                                     if line.strip() not in ("### BEGIN SOLUTION", "### END SOLUTION"))
    release.write_text(json.dumps(notebook, indent=1))


def _write_json_atomically(path: Path, notebook: dict) -> None:
    with atomic_open(path) as handle:
        json.dump(notebook, handle, indent=1, ensure_ascii=False)
        handle.write("\n")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m autograder.course", description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("release", "solutions", "check"))
    parser.add_argument("--only", action="append", metavar="NAME", help="solutions: only this notebook (repeatable)")
    args = parser.parse_args(argv)
    if args.action == "release":
        write_release()
    elif args.action == "solutions":
        execute_solutions(only=args.only)
    else:
        stale = stale_release()
        if stale:
            print(f"release/ is stale for {', '.join(stale)}: run `make release` and commit it", file=sys.stderr)
            return 1
        print("release/ matches source/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
