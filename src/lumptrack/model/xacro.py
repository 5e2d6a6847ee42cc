"""xacro descriptions expanded without ROS: ``$(find pkg)`` resolved by lumptrack.

``load_robot("robot.urdf.xacro", xacro_args={...}, package_dirs=[...])`` runs the
``xacro`` package (the ``xacro`` extra) on the file with the given arguments. A
``$(find pkg)`` is the package folder found as a ``package://pkg`` mesh root is
(:func:`lumptrack.model._packages.find_package`: the given folders,
``ROS_PACKAGE_PATH``/``AMENT_PREFIX_PATH``, the folders above the file); the URDF it
writes is then read like any other, its ``package://`` meshes found the same way.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Mapping
from pathlib import Path

from lumptrack.errors import MissingDependencyError, RobotModelError
from lumptrack.model._packages import find_package

XACRO_SUFFIX = ".xacro"

_LOCK = threading.Lock()  # xacro keeps its state in module globals


def is_xacro(path: Path) -> bool:
    """True for a ``.xacro`` file (``robot.urdf.xacro``, ``robot.xacro``)."""
    return path.name.lower().endswith(XACRO_SUFFIX)


class _NotFound(Exception):
    def __init__(self, name: str):
        super().__init__(name)
        self.name = name


@contextlib.contextmanager
def _lumptrack_find(substitution_args, resolve):
    """``$(find ...)`` answered by ``resolve`` while the context is open."""

    def find(name: str) -> str:
        folder = resolve(name)
        if folder is None:
            raise _NotFound(name)
        return str(folder)

    saved = substitution_args._eval_find
    table = getattr(substitution_args, "_eval_dict", None)
    saved_entry = table.get("find") if isinstance(table, dict) else None
    substitution_args._eval_find = find
    if isinstance(table, dict):
        table["find"] = find
    try:
        yield
    finally:
        substitution_args._eval_find = saved
        if isinstance(table, dict):
            table["find"] = saved_entry


def expand_xacro(
    path: Path,
    args: Mapping[str, str] | None = None,
    *,
    package_dirs: tuple[str, ...] = (),
    extra_roots: tuple[str, ...] = (),
) -> str:
    """The URDF text xacro writes for ``path`` with ``args``.

    Args:
        path: The ``.xacro`` file.
        args: xacro arguments (``name:=value`` on xacro's command line).
        package_dirs: Folders holding (or being) the packages ``$(find ...)`` names.
        extra_roots: Folders searched last.

    Raises:
        MissingDependencyError: The ``xacro`` extra is not installed.
        RobotModelError: xacro fails (its reason quoted), or a ``$(find pkg)`` names a
            package found nowhere (with the folders to pass).
    """
    try:
        import xacro
        from xacro import substitution_args
    except ImportError as exc:
        raise MissingDependencyError(
            "expanding a .xacro description needs the xacro package: install the extra "
            "with 'pip install lumptrack[xacro]' (or run xacro yourself and load the URDF)"
        ) from exc

    not_found: list[str] = []  # xacro wraps what $(find) raises: remembered here

    def resolve(name: str) -> Path | None:
        folder = find_package(
            name, description_dir=path.parent, package_dirs=package_dirs, extra_roots=extra_roots
        )
        if folder is None:
            not_found.append(name)
        return folder

    mappings = {str(k): str(v) for k, v in (args or {}).items()}
    with _LOCK, _lumptrack_find(substitution_args, resolve):
        try:
            document = xacro.process_file(str(path), mappings=mappings)
        except Exception as exc:  # noqa: BLE001 - xacro raises many kinds: quote its reason
            if not_found:
                name = not_found[0]
                raise RobotModelError(
                    f"xacro '{path}': $(find {name}) names a package found in none of the "
                    f"folders given ({list(package_dirs) or 'none'}), ROS_PACKAGE_PATH, "
                    "AMENT_PREFIX_PATH or the folders above the file: pass package_dirs=[the "
                    f"folder holding '{name}'] (or --package-dir)"
                ) from exc
            reason = " ".join(str(exc).split()) or type(exc).__name__
            raise RobotModelError(f"xacro cannot expand '{path}': {reason}") from exc
    return document.toprettyxml(indent="  ")
