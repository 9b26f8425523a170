"""The kit's files: writing them so that no reader ever sees half of one, and hashing them (its own source among them)."""

from __future__ import annotations

import hashlib
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_open(path, mode: str = "w"):
    """Open a temporary file beside ``path``; on success it replaces ``path`` (mode 644), on error it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as handle:
            yield handle
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def files_digest(root, patterns) -> str:
    """SHA-256 over the files under ``root`` matching ``patterns`` (glob), names and contents, in a fixed order."""
    digest = hashlib.sha256()
    for pattern in patterns:
        for path in sorted(Path(root).glob(pattern)):
            if path.is_file() and "__pycache__" not in path.parts:
                digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def source_digest(*names: str, salt: str = ""):
    """A sha256 of ``salt`` and the named source files of the ``flappy`` package, to key caches by code."""
    digest = hashlib.sha256(salt.encode())
    here = Path(__file__).parent
    for name in names:
        digest.update((here / name).read_bytes())
    return digest
