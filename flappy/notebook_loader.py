"""Load a notebook's answer cells as a module, without running the rest of the notebook.

Only the nbgrader *answer* cells (``metadata.nbgrader.solution`` true and
``grade`` false, i.e. the cells a student fills in) run, each whole and in
notebook order, after a prelude that gives them the setup cell's names (torch,
``nn``, ``F``, numpy, the chunk sizes). What runs from those cells in the kernel
runs here too: a module-level ``DT = 1.0 / 20`` or ``_mix = torch.lerp`` beside a
class works in both. Lines of IPython syntax (magics, shell escapes) are left out.
Training calls, plots and everything else outside the answer cells never run. An
instructor's source notebook (with ``### BEGIN SOLUTION`` markers) therefore loads
as the reference solution, and a student's notebook as their own code.

The command line and any grader load a notebook's blanks through this one
function, so what they run is what the notebook's answer cells say.
"""

from __future__ import annotations

import json
import types
from pathlib import Path

PRELUDE = """\
import math
import numpy as np
import torch
from torch import nn
import torch.nn.functional as F
from flappy import ACTION_CHUNK, EXECUTE_STEPS, MAX_STEPS
"""

class NotebookError(ValueError):
    """A notebook that cannot be loaded: the message says which file and cell, and what to do."""


def answer_cells(notebook: dict) -> list[tuple[str, str]]:
    """``(grade_id, source)`` of every nbgrader answer code cell, in notebook order."""
    cells = []
    for index, cell in enumerate(notebook.get("cells", [])):
        meta = cell.get("metadata", {}).get("nbgrader", {})
        if cell.get("cell_type") == "code" and meta.get("solution") and not meta.get("grade"):
            source = cell.get("source", "")
            cells.append((meta.get("grade_id", f"cell-{index}"), "".join(source) if isinstance(source, list) else source))
    return cells


def _read(path: Path) -> dict:
    if not path.exists():
        raise NotebookError(f"no notebook at {path}: check the path")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise NotebookError(f"{path} is not a readable notebook (invalid JSON: {error}); "
                            "re-download it or restore it from a checkpoint") from None


def without_ipython_syntax(source: str) -> str:
    """``source`` with its lines of IPython syntax (``%magic``, ``!shell``) blanked, line numbers kept."""
    return "\n".join("" if line.lstrip().startswith(("%", "!")) else line for line in source.splitlines())


def _cell_code(source: str, filename: str):
    """One answer cell's source, compiled as it runs in the kernel."""
    try:
        return compile(without_ipython_syntax(source), filename, "exec")
    except SyntaxError as error:
        raise NotebookError(f"{filename}: syntax error on line {error.lineno}: {error.msg}. "
                            "Fix the cell so that it runs in the notebook.") from None


def load_notebook(path, name: str | None = None, strict: bool = True) -> types.ModuleType:
    """A fresh module holding what the answer cells of the notebook at ``path`` define.

    Raises :class:`NotebookError` for a missing or unreadable notebook. An answer cell
    with a syntax error, or one that raises when it runs, raises it too when ``strict``
    (the command line: say so at once). With ``strict=False`` (the grader) the loader
    goes on as a kernel does: the cell's error is kept, the later cells run, and a name
    the failed cell would have defined raises an ``AttributeError`` that tells which
    cell failed and why, so every other task is still graded on what works.
    """
    path = Path(path)
    notebook = _read(path)
    cells = answer_cells(notebook)
    if not cells:
        raise NotebookError(f"{path} has no nbgrader answer cells: is it a notebook of this course?")
    module = types.ModuleType(name or f"notebook_{path.stem}")
    module.__file__ = str(path)
    exec(compile(PRELUDE, f"<prelude of {path.name}>", "exec"), module.__dict__)
    failures = []
    for grade_id, source in cells:
        filename = f"<{path.name} cell {grade_id}>"
        try:
            exec(_cell_code(source, filename), module.__dict__)
        except NotebookError as error:
            if strict:
                raise
            failures.append(str(error))
        except Exception as error:
            failure = f"{filename} raised {type(error).__name__} when it ran{_line_in(error, filename)}: {error}"
            if strict:
                raise NotebookError(failure) from error
            failures.append(failure.strip("<").replace(">", "", 1))
    module.__answer_cells__ = [grade_id for grade_id, _ in cells]
    module.__cell_errors__ = failures
    if failures:
        module.__getattr__ = _missing_because(failures)
    return module


def _missing_because(failures: list[str]):
    """A module ``__getattr__`` for names that answer cells which failed would have defined."""

    def missing(name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        raise AttributeError(f"{name} is not defined, because an answer cell failed: {'; '.join(failures)}")

    return missing


def _line_in(error: BaseException, filename: str) -> str:
    """`` on line N`` for the deepest frame of ``error`` in ``filename``, or ``""``."""
    line = ""
    tb = error.__traceback__
    while tb is not None:
        if tb.tb_frame.f_code.co_filename == filename:
            line = f" on line {tb.tb_lineno}"
        tb = tb.tb_next
    return line


def unfilled_blank(error: BaseException) -> str | None:
    """For a ``NotImplementedError`` raised by a stub, the name of the blank it came from.

    Code loaded by :func:`load_notebook` is named with its notebook and cell; code
    run in a live kernel is named by its function alone.
    """
    if not isinstance(error, NotImplementedError):
        return None
    tb, deepest = error.__traceback__, None
    while tb is not None:
        deepest = tb.tb_frame.f_code
        tb = tb.tb_next
    if deepest is None or deepest.co_name == "<module>":
        return None
    if deepest.co_filename.startswith("<") and " cell " in deepest.co_filename:
        return f"{deepest.co_qualname} ({deepest.co_filename.strip('<>')})"
    return deepest.co_qualname
