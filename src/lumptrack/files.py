"""Files written atomically, and read back with a clear error when corrupt or foreign.

One rule for every output lumptrack writes:

- it is checked before any work (:func:`check_output_file`, :func:`check_output_folder`):
  never the input, never anything but a regular file (a device node, a folder, a pipe),
  never under a file, and its folder must be writable;
- a file is written to a temporary sibling and moved into place with :func:`os.replace`
  (:func:`atomic_write`), so an interruption never leaves a half-written result under
  the final name and the temporary file is removed;
- a folder of results is built as a temporary sibling folder and swapped into place as a
  whole (:func:`atomic_folder`), under a lock that refuses a second run into the same
  folder, so the folder holds one complete run or the previous one;
- an :class:`OSError` always carries the path it is about.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import os
import shutil
import stat
import sys
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

from lumptrack.errors import OutputPathError

FOLDER_MARKER = ".lumptrack-results"
"""File that marks a folder written by :func:`atomic_folder` (so it may be replaced)."""


def _with_path(exc: OSError, path: Path) -> OSError:
    """The same error, naming ``path`` if it named no file."""
    if exc.filename is None:
        new = type(exc)(exc.errno, exc.strerror or str(exc), str(path))
        new.__cause__ = exc
        return new
    return exc


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest existing ancestor; refuses an ancestor that is not a folder."""
    probe = path
    while True:
        try:
            mode = probe.stat().st_mode
        except FileNotFoundError:
            if probe.parent == probe:  # pragma: no cover - the root always exists
                return probe
            probe = probe.parent
            continue
        except NotADirectoryError:
            probe = probe.parent
            continue
        except OSError as exc:
            raise OutputPathError(
                f"output '{path}': cannot inspect '{probe}': {exc.strerror or exc}"
            ) from None
        if probe != path and not stat.S_ISDIR(mode):
            raise OutputPathError(
                f"output '{path}' is under '{probe}', which is a file, not a folder: "
                "choose another path"
            )
        return probe


def _check_writable(folder: Path, path: Path) -> None:
    """Create and remove a probe file in ``folder``: the honest test (root, read-only mounts)."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".lumptrack-probe.")
    except OSError as exc:
        raise OutputPathError(
            f"output '{path}': cannot write in '{folder}': {exc.strerror or exc}"
        ) from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_output_file(
    path: str | os.PathLike[str], *, inputs: Iterable[str | os.PathLike[str]] = ()
) -> Path:
    """Refuse an output file before any work is done.

    Args:
        path: The file to be written (it may exist: it is then replaced).
        inputs: Files the command reads: the output must be none of them.

    Returns:
        The path.

    Raises:
        OutputPathError: The output is an input, exists and is not a regular file, is
            under a file, or its folder is not writable.
    """
    path = Path(path)
    for source in inputs:
        if _same_file(path, Path(source)) or Path(os.path.abspath(path)) == Path(
            os.path.abspath(source)
        ):
            raise OutputPathError(
                f"output '{path}' is the input file '{source}': writing it would destroy the "
                "input; give another --out"
            )
    existing = _nearest_existing(path)
    if existing == path:
        mode = path.stat().st_mode
        if not stat.S_ISREG(mode):
            what = "a folder" if stat.S_ISDIR(mode) else "not a regular file"
            raise OutputPathError(
                f"output '{path}' exists and is {what}: lumptrack only replaces regular "
                "files; give a file path"
            )
        existing = path.parent
    _check_writable(existing, path)
    return path


def check_output_folder(path: str | os.PathLike[str], *, replace: bool = True) -> Path:
    """Refuse an output folder before any work is done.

    With ``replace`` (a folder :func:`atomic_folder` swaps in whole) it may be absent,
    empty, or a folder written before by :func:`atomic_folder`; anything else is refused,
    so that a run never replaces a folder of the user's. Without, any existing folder
    will do (files are added to it one by one, each atomically).

    Raises:
        OutputPathError: It is a file, a folder of something else, under a file, or its
            parent folder is not writable.
    """
    path = Path(path)
    existing = _nearest_existing(path)
    if existing == path:
        if not path.is_dir():
            raise OutputPathError(f"output folder '{path}' exists and is not a folder")
        try:
            entries = os.listdir(path)
        except OSError as exc:
            raise OutputPathError(f"output folder '{path}': {exc.strerror or exc}") from None
        if replace and entries and FOLDER_MARKER not in entries:
            raise OutputPathError(
                f"output folder '{path}' exists and holds files lumptrack did not write "
                f"({len(entries)} entries, no {FOLDER_MARKER}); give a new or empty folder"
            )
        existing = path.parent
    _check_writable(existing, path)
    return path


def _refuse_non_regular(path: Path) -> None:
    try:
        mode = path.stat().st_mode
    except (FileNotFoundError, NotADirectoryError):
        return
    if not stat.S_ISREG(mode):
        raise OutputPathError(
            f"output '{path}' exists and is not a regular file: lumptrack only replaces "
            "regular files"
        )


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success it replaces ``path`` atomically.

    Raises:
        OutputPathError: ``path`` exists and is not a regular file (a device, a folder).
        OSError: Writing failed (disk full, permission); it names the path. The
            temporary file is removed.
    """
    path = Path(path)
    if path.is_symlink():  # write through to the file it names, keep the link
        path = path.resolve()
    _refuse_non_regular(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise _with_path(exc, path) from exc
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a result is an ordinary file
        with os.fdopen(fd, mode) as file:
            yield file
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise _with_path(exc, path) from exc
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False if unsupported."""
    if not sys.platform.startswith("linux"):  # pragma: no cover
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    renameat2 = getattr(libc, "renameat2", None)
    if renameat2 is None:  # pragma: no cover - glibc < 2.28
        return False
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):  # pragma: no cover
        return False
    raise OSError(code, os.strerror(code), str(b))


@contextlib.contextmanager
def atomic_folder(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Build a folder of results in a temporary sibling and swap it into place whole.

    The block writes into the yielded temporary folder. On success it replaces ``path``
    at once (an atomic exchange on Linux) and the previous run is removed; on any error
    or interruption the temporary folder is removed and ``path`` is left as it was. A
    lock file beside the folder (``.NAME.lock``) refuses a second run into the same
    folder while one is writing; the ``.partial`` folders a killed run left (SIGKILL
    gives no chance to clean) are removed by the next run, under that lock.

    Raises:
        OutputPathError: See :func:`check_output_folder`; or another run holds the lock.
    """
    path = Path(path)
    if path.is_symlink():  # swap the folder it names, keep the link
        path = path.resolve()
    check_output_folder(path)
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _with_path(exc, path) from exc
    lock = _lock(parent / f".{path.name}.lock", path)
    try:
        _remove_stale(parent, path.name)
        try:
            tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{path.name}.", suffix=".partial"))
        except OSError as exc:
            raise _with_path(exc, path) from exc
        try:
            (tmp / FOLDER_MARKER).write_text("a folder of results written by lumptrack\n")
            yield tmp
            check_output_folder(path)  # still ours: nobody put files there meanwhile
            if path.exists():
                if not _exchange(tmp, path):  # pragma: no cover - no renameat2
                    old = Path(tempfile.mkdtemp(dir=parent, prefix=f".{path.name}.old"))
                    os.replace(path, old / path.name)
                    os.replace(tmp, path)
                    tmp = old
            else:
                os.replace(tmp, path)
        except OSError as exc:
            raise _with_path(exc, path) from exc
        finally:
            shutil.rmtree(tmp, ignore_errors=True)  # the partial run, or the previous one
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock.name)  # still held: a waiting run sees a stale inode and retries
        lock.close()


def _remove_stale(parent: Path, name: str) -> None:
    """Remove what a run killed outright (SIGKILL, a crash) left beside ``name``.

    Called under the folder's lock, so no other run is writing them: the ``.partial``
    folders of unfinished runs and the ``.old`` folders of an unfinished swap.
    """
    for pattern in (f".{name}.*.partial", f".{name}.old*"):
        for stale in parent.glob(pattern):
            if stale.is_dir() and not stale.is_symlink():
                shutil.rmtree(stale, ignore_errors=True)


def _lock(name: Path, path: Path) -> IO:
    """An exclusive lock file, refused at once if another run holds it."""
    import fcntl

    for _ in range(10):
        try:
            lock = open(name, "a+")  # noqa: SIM115 - held until the folder is in place
        except OSError as exc:
            raise _with_path(exc, path) from exc
        try:
            fcntl.flock(lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            raise OutputPathError(
                f"output folder '{path}' is being written by another lumptrack run (lock "
                f"{name}); wait for it or give another --out"
            ) from None
        try:
            if os.stat(name).st_ino == os.fstat(lock.fileno()).st_ino:
                return lock
        except FileNotFoundError:
            pass
        lock.close()  # the holder removed it as we locked it: take the new one
    raise OutputPathError(f"output folder '{path}': cannot take the lock {name}")
