"""Files written atomically, and read back with a clear error when corrupt or foreign.

A file is written to a temporary sibling and moved into place with :func:`os.replace`,
so an interruption never leaves a half-written result under the final name.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from lumptrack.errors import ResultFileError

FORMAT_VERSION = 1
"""Version of every file lumptrack writes (``format_version`` key)."""


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success it replaces ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a result is an ordinary file
    try:
        with os.fdopen(fd, mode) as file:
            yield file
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: str | os.PathLike[str], payload: dict) -> Path:
    """Write ``payload`` plus ``format_version`` as JSON, atomically."""
    document = {"format_version": FORMAT_VERSION, **payload}
    text = json.dumps(document, indent=2, allow_nan=False)
    with atomic_write(path, "w") as file:
        file.write(text + "\n")
    return Path(path)


def read_json(path: str | os.PathLike[str]) -> dict:
    """Read a JSON file written by :func:`write_json`.

    Raises:
        ResultFileError: Missing, not JSON, or of another format version.
    """
    path = Path(path)
    if not path.is_file():
        raise ResultFileError(f"file '{path}' does not exist")
    try:
        document = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ResultFileError(f"file '{path}' is corrupt or not JSON: {exc}") from exc
    check_version(document, path)
    return document


def check_version(document: dict, path: str | os.PathLike[str]) -> None:
    """Refuse a document whose ``format_version`` is not :data:`FORMAT_VERSION`."""
    version = document.get("format_version") if isinstance(document, dict) else None
    if version != FORMAT_VERSION:
        raise ResultFileError(
            f"file '{path}' has format version {version}; this lumptrack reads version "
            f"{FORMAT_VERSION}: re-run the command that made it"
        )
