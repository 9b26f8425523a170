"""Load a notebook's graded definitions as a module, without running the notebook.

Only the nbgrader *answer* cells (``metadata.nbgrader.solution`` true and
``grade`` false, i.e. the cells a student fills in) are read, and from those only
the top-level ``import`` / ``from ... import`` statements, ``def`` and ``class``
definitions, and assignments of plain literals. Training calls, plots and
anything else in the notebook never run. An instructor's source notebook (with
``### BEGIN SOLUTION`` markers) therefore loads as the reference solution, and a
student's notebook as their own code.

The CLI, the autograder and the tests all load blanks through this one function,
so the reference code of each blank exists once: in ``source/``.
"""

from __future__ import annotations

import ast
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

_KEPT = (ast.Import, ast.ImportFrom, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)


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


def _definitions(source: str, filename: str) -> ast.Module:
    """The kept top-level statements of one cell's source."""
    # Lines that are IPython syntax (magics, shell escapes) are blanked, not parsed.
    lines = ["" if line.lstrip().startswith(("%", "!")) else line for line in source.splitlines()]
    try:
        tree = ast.parse("\n".join(lines), filename=filename)
    except SyntaxError as error:
        raise NotebookError(f"{filename}: syntax error on line {error.lineno}: {error.msg}. "
                            "Fix the cell so that it runs in the notebook.") from None
    kept = []
    for node in tree.body:
        if isinstance(node, _KEPT):
            kept.append(node)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)) and node.value is not None and _is_literal(node.value):
            kept.append(node)
    tree.body = kept
    return tree


def _is_literal(node: ast.AST) -> bool:
    try:
        ast.literal_eval(node)
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        return False
    return True


def load_notebook(path, name: str | None = None) -> types.ModuleType:
    """A fresh module holding the graded definitions of the notebook at ``path``.

    Raises :class:`NotebookError` for a missing or unreadable notebook, a syntax
    error in an answer cell, or an answer cell that fails while defining things.
    """
    path = Path(path)
    notebook = _read(path)
    cells = answer_cells(notebook)
    if not cells:
        raise NotebookError(f"{path} has no nbgrader answer cells: is it a notebook of this course?")
    module = types.ModuleType(name or f"notebook_{path.stem}")
    module.__file__ = str(path)
    exec(compile(PRELUDE, f"<prelude of {path.name}>", "exec"), module.__dict__)
    for grade_id, source in cells:
        filename = f"<{path.name} cell {grade_id}>"
        code = compile(_definitions(source, filename), filename, "exec")
        try:
            exec(code, module.__dict__)
        except Exception as error:
            raise NotebookError(f"{filename} failed while defining its functions and classes: "
                                f"{type(error).__name__}: {error}") from error
    module.__answer_cells__ = [grade_id for grade_id, _ in cells]
    return module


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
