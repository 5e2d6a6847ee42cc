"""lumptrack's file format: JSON and result files with a version, read back with a clear error.

Every file is written whole or not at all (:mod:`lumptrack.files`); this module adds the
``format_version`` key and the checks a file must pass before its contents are used: its
version, its nesting, its robot source and its time axis, so that a corrupt or foreign file
gives a :class:`~lumptrack.errors.ResultFileError` naming the file and the field.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from lumptrack.errors import ResultFileError
from lumptrack.files import atomic_write

FORMAT_VERSION = 1
"""Version of every file lumptrack writes (``format_version`` key)."""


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


# -- a received result file is untrusted input -----------------------------------------------

MAX_DEPTH = 32
"""Deepest nesting of lists and dictionaries a result's ``info`` may hold."""

MAX_ITEMS = 100_000
"""Most entries of one list or dictionary of a result's ``info``."""

SOURCE_KINDS = ("registry", "urdf", "mjcf", "model")
"""What a stored robot description (``info["robot_source"]``) may be."""

_TEXT = 4096  # longest name or path of a stored option [characters]


def _strings(value) -> bool:
    return isinstance(value, list) and all(isinstance(v, str) and len(v) <= _TEXT for v in value)


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _mapping_of(check):
    return lambda value: (
        isinstance(value, dict)
        and all(isinstance(k, str) and len(k) <= _TEXT and check(v) for k, v in value.items())
    )


def _text(value) -> bool:
    return isinstance(value, str) and len(value) <= _TEXT


LOADING_OPTIONS = {
    "locked_joints": ("a list of joint names", _strings),
    "free_joints": ("a list of joint names", _strings),
    "locked_positions": ("a mapping joint name -> number", _mapping_of(_number)),
    "lock_grippers": ("true or false", lambda v: isinstance(v, bool)),
    "mimic": ("a string", _text),
    "end_effector": ("a frame name", _text),
    "inertia": ("a string", _text),
    "density": ("a number", _number),
    "total_mass": ("a number", _number),
    "name": ("a string", _text),
    "package_dirs": ("a list of folders", _strings),
    "xacro_args": ("a mapping name -> string", _mapping_of(_text)),
}
"""The loading options a stored robot description may hold: name -> (what it must be,
its check). Each may also be ``null`` (the default)."""


def check_nesting(value, path: str | os.PathLike[str], what: str = "info") -> None:
    """Refuse lists and dictionaries nested too deep or too long.

    The bounds are :data:`MAX_DEPTH` and :data:`MAX_ITEMS`; the walk does not recurse.

    Raises:
        ResultFileError: Naming the bound.
    """
    stack = [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict | list):
            if depth >= MAX_DEPTH:
                raise ResultFileError(
                    f"result file '{path}': {what} is nested deeper than {MAX_DEPTH} levels; "
                    "the file is tampered with or foreign"
                )
            if len(item) > MAX_ITEMS:
                raise ResultFileError(
                    f"result file '{path}': {what} holds a collection of {len(item)} entries "
                    f"(at most {MAX_ITEMS}); the file is tampered with or foreign"
                )
            stack.extend(
                (v, depth + 1) for v in (item.values() if isinstance(item, dict) else item)
            )


def check_robot_source(record, path: str | os.PathLike[str]) -> None:
    """Refuse a stored robot description (``info["robot_source"]``) of the wrong form.

    It must be a mapping of ``kind`` (one of :data:`SOURCE_KINDS`), ``location`` and
    ``text`` (strings) and ``options`` (a mapping of :data:`LOADING_OPTIONS`, each of its
    type or ``null``); no other key.

    Raises:
        ResultFileError: The first field that is wrong, named with what it must be.
    """

    def refuse(field: str, value, must: str):
        raise ResultFileError(
            f"result file '{path}': robot_source {field} is {value!r:.80} "
            f"({type(value).__name__}), it must be {must}; the file is tampered with or "
            "foreign (give --robot to draw it on a robot of yours)"
        )

    if not isinstance(record, dict):
        refuse("record", record, "a mapping")
    fields = {
        "kind": "one of " + ", ".join(SOURCE_KINDS),
        "location": "a path or name",
        "text": "the description's text",
        "options": "a mapping of loading options",
    }
    for key in record:
        if key not in fields:
            refuse(f"key {key!r}", record[key], f"absent (the keys are {', '.join(fields)})")
    if record.get("kind") not in SOURCE_KINDS:
        refuse("kind", record.get("kind"), fields["kind"])
    if not _text(record.get("location", "")):
        refuse("location", record.get("location"), "a string of at most 4096 characters")
    if not isinstance(record.get("text", ""), str):
        refuse("text", record.get("text"), "a string")
    options = record.get("options", {})
    if not isinstance(options, dict):
        refuse("options", options, fields["options"])
    for key, value in options.items():
        if key not in LOADING_OPTIONS:
            refuse(
                f"option {key!r}", value, f"absent (the options are {', '.join(LOADING_OPTIONS)})"
            )
        must, check = LOADING_OPTIONS[key]
        if value is not None and not check(value):
            refuse(f"option {key!r}", value, must)


def check_time_axis(t, path: str | os.PathLike[str]) -> None:
    """Refuse a result with no sample, or whose time is not finite and increasing.

    Raises:
        ResultFileError: Saying which.
    """
    import numpy as np

    t = np.asarray(t)
    if t.size == 0:
        raise ResultFileError(f"result file '{path}' holds no samples: nothing to draw")
    if not np.all(np.isfinite(t)):
        raise ResultFileError(f"result file '{path}': its time holds non-finite values")
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        raise ResultFileError(
            f"result file '{path}': its time does not increase at sample {k} "
            f"(t = {t[k - 1]!r} then {t[k]!r} s); the file is tampered with or foreign"
        )
