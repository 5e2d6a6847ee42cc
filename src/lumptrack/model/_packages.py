"""Mesh files of a robot description, found the way the ROS ecosystem finds them.

A ``<mesh filename=...>`` is either ``package://NAME/REST``, ``file://PATH``, an absolute
path or a path relative to the URDF file. A ``package://NAME`` root is searched, in order:

1. the folders given by the user (``package_dirs=`` / ``--package-dir``): a folder that
   *is* package ``NAME`` (its ``package.xml`` says ``<name>NAME</name>``, or the folder is
   called ``NAME``), or one that *holds* such a folder;
2. ``ROS_PACKAGE_PATH`` (ROS 1: folders searched for packages) and ``AMENT_PREFIX_PATH``
   (ROS 2: ``PREFIX/share/NAME``);
3. the folders above the URDF: the first one holding a ``package.xml`` is the package the
   URDF belongs to (whatever its name, so ``package://ur_description`` is found inside a
   folder ``ur_e_description``), a folder called ``NAME`` is package ``NAME``;
4. the parent of the URDF's folder (``urdf/`` beside ``meshes/``, the usual layout), and
   the URDF's own folder;
5. the folder given to :func:`resolve_mesh` as ``extra_roots`` (example-robot-data).

Below a root, ``REST`` is tried as written, then with ``NAME/`` kept (a broken
``package://visual/base.dae`` whose ``visual`` is a sub-folder), and file names and
extensions are matched in any case (``.STL`` for ``.stl``). A mesh found only by its file
name somewhere below the package root is a *guess*: it is reported (a warning names it),
never taken silently.

A description that comes from elsewhere (the text a received result embeds) is read
:func:`confined_to` its own folders: an absolute or ``file://`` mesh path outside them is
not read and is drawn as a stand-in, as a missing one, so a received file cannot make
lumptrack embed a file from elsewhere on this machine.
"""

from __future__ import annotations

import contextlib
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator
from contextvars import ContextVar
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

_NAME = re.compile(r"<name>\s*([^<\s]+)\s*</name>")


@dataclass(frozen=True)
class MeshLookup:
    """Where one mesh reference of the description leads.

    Attributes:
        uri: The ``filename`` as written in the description.
        path: The file found (absolute), or ``None``.
        searched: The places looked in, in order (for the message of a missing mesh).
        guessed: True when the file was found only by its name below the package root.
    """

    uri: str
    path: str | None
    searched: tuple[str, ...]
    guessed: bool = False


@lru_cache(maxsize=4096)
def _package_name(folder: str) -> str | None:
    """The ``<name>`` of ``folder/package.xml``, or ``None``."""
    try:
        text = Path(folder, "package.xml").read_text(errors="replace")
    except OSError:
        return None
    match = _NAME.search(text)
    return match.group(1) if match else None


def _env_roots(name: str) -> list[Path]:
    roots: list[Path] = []
    for entry in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
        if entry:
            roots.extend(_packages_in(Path(entry), name))
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix and Path(prefix, "share", name).is_dir():
            roots.append(Path(prefix, "share", name))
    return roots


def _packages_in(folder: Path, name: str, depth: int = 3) -> list[Path]:
    """Folders at most ``depth`` levels below ``folder`` (itself included) that are ``name``."""
    found: list[Path] = []
    if not folder.is_dir():
        return found
    if folder.name == name or _package_name(str(folder)) == name:
        found.append(folder)
    if depth == 0:
        return found
    try:
        children = sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))
    except OSError:
        return found
    for child in children:
        found.extend(_packages_in(child, name, depth - 1))
    return found


def _roots_above(urdf_dir: Path, name: str) -> list[Path]:
    roots: list[Path] = []
    for folder in (urdf_dir, *urdf_dir.parents):
        if folder.name == name or _package_name(str(folder)) is not None:
            roots.append(folder)
            break
    return roots


def leaves_its_folder(relative: str, *, up: int = 0) -> bool:
    """Whether the relative path ``relative`` climbs more than ``up`` folders above its start.

    ``package://NAME/REST`` may not leave its package (``up=0``: ``package://p/../../x``
    is refused); a relative mesh path may climb one folder above its description's
    (``up=1``: ``../meshes/x.stl`` beside a ``urdf/`` folder is fine, ``../../x`` is
    not). An absolute ``REST`` counts as leaving. A path that leaves is never read: a
    received result cannot make lumptrack embed a file from elsewhere.
    """
    if relative.startswith(("/", "\\")) or (len(relative) > 1 and relative[1] == ":"):
        return True
    depth = 0
    for part in relative.replace("\\", "/").split("/"):
        if part == "..":
            depth -= 1
            if depth < -up:
                return True
        elif part not in ("", "."):
            depth += 1
    return False


_CONFINED: ContextVar[tuple[Path, ...] | None] = ContextVar("confined", default=None)
"""The folders an absolute mesh path may lie in, while a description from elsewhere is read."""


@contextlib.contextmanager
def confined_to(folders: Iterable[str | os.PathLike[str]]) -> Iterator[None]:
    """Read descriptions in this block as untrusted: absolute mesh paths only below ``folders``.

    ``package://`` and relative paths are confined already (:func:`leaves_its_folder`);
    this adds absolute and ``file://`` paths, which must resolve below one of ``folders``
    (or the search's own ``package_dirs`` and ``extra_roots``).
    """
    token = _CONFINED.set(tuple(Path(f).resolve() for f in folders))
    try:
        yield
    finally:
        _CONFINED.reset(token)


def _outside(lookup: MeshLookup, allowed: tuple[Path, ...]) -> bool:
    """Whether an absolute or ``file://`` lookup found a file outside every ``allowed``."""
    absolute = lookup.uri.startswith("file://") or Path(lookup.uri).is_absolute()
    if not absolute or lookup.path is None:
        return False
    found = Path(lookup.path).resolve()
    return not any(found.is_relative_to(folder) for folder in allowed)


def _refused(uri: str, why: str) -> MeshLookup:
    return MeshLookup(uri, None, (f"not searched: the path {why}",))


def _find_any_case(folder: Path, parts: list[str]) -> Path | None:
    """``folder/parts...``, each part matched exactly first, then ignoring case."""
    current = folder
    for part in parts:
        if part in ("", "."):
            continue
        if part == "..":
            current = current.parent
            continue
        candidate = current / part
        if candidate.exists():
            current = candidate
            continue
        try:
            matches = [p for p in current.iterdir() if p.name.lower() == part.lower()]
        except OSError:
            return None
        if not matches:
            return None
        current = matches[0]
    return current if current.is_file() else None


@lru_cache(maxsize=256)
def _files_below(root: str) -> dict[str, str]:
    """Lower-case file name → first path with that name below ``root`` (4 levels)."""
    index: dict[str, str] = {}
    base = Path(root)
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        if len(Path(dirpath).relative_to(base).parts) > 4:
            dirnames[:] = []
        for filename in sorted(filenames):
            index.setdefault(filename.lower(), str(Path(dirpath, filename)))
    return index


def resolve_mesh(
    uri: str,
    *,
    urdf_dir: Path | None,
    package_dirs: tuple[str, ...] = (),
    extra_roots: tuple[str, ...] = (),
) -> MeshLookup:
    """Find the file a mesh ``filename`` refers to (see the module docstring for the order).

    Args:
        uri: The ``filename`` attribute.
        urdf_dir: Folder of the description file, ``None`` for text without a file.
        package_dirs: Folders given by the user.
        extra_roots: Folders searched last (example-robot-data's share folder).
    """
    searched: list[str] = []
    if uri.startswith("file://"):
        uri_path = uri.removeprefix("file://")
        found = _find_any_case(Path("/"), Path(uri_path).parts[1:])
        return MeshLookup(uri, str(found) if found else None, (uri_path,))
    if uri.startswith("package://"):
        name, _, rest = uri.removeprefix("package://").partition("/")
        if leaves_its_folder(rest) or name in ("", ".", ".."):
            return _refused(uri, f"leaves the package '{name}'")
        rest_parts = rest.split("/")
        roots: list[Path] = []
        packages: list[Path] = []  # real package roots: searched by file name as a last resort
        for entry in package_dirs:
            packages.extend(_packages_in(Path(entry), name, depth=2))
        packages.extend(_env_roots(name))
        if urdf_dir is not None:
            packages.extend(_roots_above(urdf_dir, name))
        roots.extend(packages)
        roots.extend(Path(entry) for entry in package_dirs)  # holding NAME/REST, or REST
        if urdf_dir is not None:
            roots.extend([urdf_dir.parent, urdf_dir])
        roots.extend(Path(r) for r in extra_roots)
        roots = list(dict.fromkeys(roots))
        for root in roots:
            for parts in (rest_parts, [name, *rest_parts]):
                searched.append(str(root.joinpath(*parts)))
                found = _find_any_case(root, parts)
                if found is not None:
                    return MeshLookup(uri, str(found.resolve()), tuple(searched))
        for root in dict.fromkeys(packages):
            guess = _files_below(str(root)).get(rest_parts[-1].lower()) if root.is_dir() else None
            if guess is not None:
                searched.append(f"any file named {rest_parts[-1]} below {root}")
                return MeshLookup(uri, str(Path(guess).resolve()), tuple(searched), True)
        return MeshLookup(uri, None, tuple(searched))
    path = Path(uri)
    if path.is_absolute():
        found = _find_any_case(Path("/"), path.parts[1:])
        return MeshLookup(uri, str(found) if found else None, (uri,))
    if leaves_its_folder(uri, up=1):
        return _refused(uri, "climbs more than one folder above the description's")
    for root in ([urdf_dir, urdf_dir.parent] if urdf_dir is not None else []) + [
        Path(r) for r in package_dirs
    ]:
        searched.append(str(root / path))
        found = _find_any_case(root, list(path.parts))
        if found is not None:
            return MeshLookup(uri, str(found.resolve()), tuple(searched))
    return MeshLookup(uri, None, tuple(searched))


_LOOKUPS: dict[tuple, MeshLookup] = {}


def _cached_lookup(
    uri: str, urdf_dir: Path | None, package_dirs: tuple[str, ...], extra_roots: tuple[str, ...]
) -> MeshLookup:
    """:func:`resolve_mesh`, remembered while the file found still exists.

    A found file is checked again (one ``stat``) at each use; a missing one is searched
    again, so a mesh put in place later is found. The environment is part of the key.
    """
    key = (
        uri, urdf_dir, package_dirs, extra_roots,
        os.environ.get("ROS_PACKAGE_PATH", ""), os.environ.get("AMENT_PREFIX_PATH", ""),
    )  # fmt: skip
    hit = _LOOKUPS.get(key)
    if hit is not None and hit.path is not None and os.path.isfile(hit.path):
        return hit
    lookup = resolve_mesh(
        uri, urdf_dir=urdf_dir, package_dirs=package_dirs, extra_roots=extra_roots
    )
    if len(_LOOKUPS) > 20000:
        _LOOKUPS.clear()
    _LOOKUPS[key] = lookup
    return lookup


@dataclass(frozen=True)
class MissingMesh:
    """A mesh of the description that no search found.

    Attributes:
        link: Link the geometry belongs to.
        kind: ``"visual"`` or ``"collision"``.
        uri: The ``filename`` as written.
        searched: Where it was looked for.
    """

    link: str
    kind: str
    uri: str
    searched: tuple[str, ...]


def resolve_meshes(
    root: ET.Element,
    *,
    urdf_dir: Path | None,
    package_dirs: tuple[str, ...],
    extra_roots: tuple[str, ...],
) -> tuple[list[MissingMesh], list[MeshLookup]]:
    """Point every ``<mesh filename>`` of ``root`` at its file; drop geometry whose file is missing.

    ``root`` is modified in place: found meshes get their absolute path, each ``<visual>``
    or ``<collision>`` whose mesh is missing is removed (and returned, for a stand-in).

    Returns:
        The missing meshes and the meshes found only by a guess.
    """
    missing: list[MissingMesh] = []
    guessed: list[MeshLookup] = []
    cache: dict[str, MeshLookup] = {}
    confined = _CONFINED.get()
    if confined is not None:
        confined += tuple(Path(f).resolve() for f in (*package_dirs, *extra_roots))
    for link in root.findall("link"):
        for kind in ("visual", "collision"):
            for element in link.findall(kind):
                mesh = element.find("geometry/mesh")
                if mesh is None or mesh.get("filename") is None:
                    continue
                uri = mesh.get("filename")
                if uri not in cache:
                    cache[uri] = _cached_lookup(uri, urdf_dir, package_dirs, extra_roots)
                    if confined is not None and _outside(cache[uri], confined):
                        cache[uri] = _refused(
                            uri,
                            "is absolute and outside the description's folders (a "
                            "received description: pass its folder as a package dir to allow)",
                        )
                lookup = cache[uri]
                if lookup.path is None:
                    missing.append(MissingMesh(link.get("name"), kind, uri, lookup.searched))
                    link.remove(element)
                    continue
                if lookup.guessed and lookup not in guessed:
                    guessed.append(lookup)
                mesh.set("filename", lookup.path)
    return missing, guessed


def find_package(
    name: str,
    *,
    description_dir: Path | None,
    package_dirs: tuple[str, ...] = (),
    extra_roots: tuple[str, ...] = (),
) -> Path | None:
    """The folder of ROS package ``name`` (what xacro's ``$(find name)`` means), or ``None``.

    Searched as ``package://name`` roots are (see the module docstring): the user's
    folders, ``ROS_PACKAGE_PATH`` and ``AMENT_PREFIX_PATH``, the folders above the
    description, then ``extra_roots``; a folder is the package when it is called ``name``
    or its ``package.xml`` says so.
    """
    candidates: list[Path] = []
    for entry in package_dirs:
        candidates.extend(_packages_in(Path(entry), name, depth=2))
    candidates.extend(_env_roots(name))
    if description_dir is not None:
        for folder in (description_dir, *description_dir.parents):
            if folder.name == name or _package_name(str(folder)) == name:
                candidates.append(folder)
                break
    for entry in extra_roots:
        candidates.extend(_packages_in(Path(entry), name, depth=3))
    return candidates[0].resolve() if candidates else None
