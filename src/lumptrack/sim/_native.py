"""Pinocchio's ABA called from compiled code, without a return to Python in between.

The compiled closed loop (:mod:`lumptrack.sim._robust_loop`) otherwise leaves its
kernels four times a period to call ``pin.aba`` from Python, and on a six-joint arm that
call's Python binding costs about as much as the loop's own arithmetic. This module
builds a small C++ library (``_native_aba.cpp``, next to this file) against the
Pinocchio the environment has installed, its headers and its ``libpinocchio_default``,
and hands the loop the address of its ``lt_aba`` function.

The library is built once per Pinocchio installation and compiler, on first use, into
the user's cache (``$LUMPTRACK_CACHE_DIR``, else ``$XDG_CACHE_HOME/lumptrack``, else
``~/.cache/lumptrack``); a build takes 1–10 minutes on 2 cores, by the load. It needs a
C++17 compiler
(``$CXX``, else ``c++``, ``g++`` or ``clang++``) and Eigen's headers (the ``native``
extra installs them as the ``cmeel-eigen`` wheel; ``$EIGEN3_INCLUDE_DIR`` or a system
``eigen3`` also do).

Every model the loop hands to the library is checked first: the library's ``aba`` must
give ``pin.aba``'s bits at a few random states, or the loop keeps calling ``pin.aba``.
So the native path changes the speed of a run and nothing else, and wherever it is not
available (no compiler, no Eigen, another platform, ``LUMPTRACK_NATIVE=off``) the loop
runs as before.

The cache is checked before anything in it is loaded (a library runs its code as it
loads): the folder must be the user's own and not writable by others (else the build is
refused, saying what to do, and the loop falls back); each library is loaded only if
its SHA-256, recorded beside it (``.sha256``) when it was built, still matches, and the
file is the user's own, not writable by others; a truncated, corrupt or foreign file is
removed and rebuilt, with a one-line message, never loaded. The compiler runs under a
small guard process that kills the compiler's whole process group and removes the
scratch folder when the caller dies, even by SIGKILL; a scratch folder left by a machine
crash is removed by the next build.

``LUMPTRACK_NATIVE``: ``auto`` (default: use the library when it is built; when it is not,
build it in the background and run on ``pin.aba`` meanwhile), ``off`` (never), ``require``
(build it now if needed; a run that cannot use it is an error, for CI and benchmarks).

First use, in ``auto``: a run does not wait for the build. :func:`library` starts it in a
background process of its own (:func:`background_build`, at a lower priority,
its output in ``native-build.log`` in the cache), says so in one line, and the run goes on
with ``pin.aba`` from Python — the same bits, only slower. A later call in the same
process, or the next run, finds the library and uses it. The background build outlives the
command that started it (it ends by itself when the library is written, after 1–10
minutes), and concurrent runs start one build, not one each (the cache's lock says one is
under way).
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import platform
import re
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from lumptrack.errors import NativeBuildError, SettingsError

SOURCE = Path(__file__).with_name("_native_aba.cpp")
"""The C++ source of the library."""

MODES = ("auto", "off", "require")

CONVENTION = pin.Convention.WORLD
"""The frames the library's ``aba`` works in (fixed in its source)."""

BUILD_TIMEOUT = 1800.0
"""Longest a build may take [s]."""

CHECK_STATES = 3
"""Random states at which a model's native ``aba`` must match ``pin.aba`` bit for bit."""

# Compile definitions Pinocchio's CMake package gives its users (read from it when it
# is installed; these are its values for Pinocchio 3 and 4).
_DEFAULT_DEFINITIONS = (
    "BOOST_MPL_LIMIT_LIST_SIZE=30",
    "BOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "BOOST_FUSION_INVOKE_MAX_ARITY=12",
    "PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION",
)


def mode() -> str:
    """The ``LUMPTRACK_NATIVE`` setting: ``auto``, ``off`` or ``require``."""
    value = os.environ.get("LUMPTRACK_NATIVE", "auto").strip().lower() or "auto"
    if value not in MODES:
        raise SettingsError(f"LUMPTRACK_NATIVE must be one of {', '.join(MODES)}, got {value!r}")
    return value


@dataclass(frozen=True)
class Toolchain:
    """What a build uses, found in this environment.

    Attributes:
        compiler: The C++ compiler.
        prefix: Pinocchio's installation prefix (``include/pinocchio``, ``lib``).
        library: ``libpinocchio_default``.
        includes: Include directories (Pinocchio's prefix, Eigen's).
        definitions: Preprocessor definitions Pinocchio's headers need.
    """

    compiler: str
    prefix: Path
    library: Path
    includes: tuple[Path, ...]
    definitions: tuple[str, ...]

    def command(self, output: Path) -> list[str]:
        """The compiler's command line building the library into ``output``."""
        lib = self.library.parent
        return [
            self.compiler, "-O3", "-std=c++17", "-shared", "-fPIC", "-DNDEBUG",
            *(f"-D{d}" for d in self.definitions),
            *(f"-I{p}" for p in self.includes),
            str(SOURCE), "-o", str(output),
            str(self.library), f"-L{lib}", "-lboost_serialization", f"-Wl,-rpath,{lib}",
        ]  # fmt: skip

    def key(self) -> str:
        """A digest of everything the built library depends on."""
        try:
            version = subprocess.run(
                [self.compiler, "--version"], capture_output=True, text=True, timeout=30
            ).stdout
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise NativeBuildError(
                f"the C++ compiler {self.compiler} does not run: {exc}"
            ) from None
        stat = self.library.stat()
        parts = [
            SOURCE.read_text(),
            pin.__version__,
            str(self.library),
            str(stat.st_size),
            str(stat.st_mtime_ns),
            version,
            " ".join(self.command(Path("out"))),
        ]
        return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]


def find_toolchain() -> Toolchain:
    """The compiler, Pinocchio and Eigen of this environment.

    Raises:
        NativeBuildError: One of them is missing (the message says which and how to get
            it).
    """
    if os.name != "posix":
        raise NativeBuildError(f"the native dynamics builds on Linux and macOS, not {os.name}")
    compiler = os.environ.get("CXX") or next(
        (c for c in ("c++", "g++", "clang++") if shutil.which(c)), None
    )
    if compiler is None or shutil.which(compiler) is None:
        raise NativeBuildError(
            "no C++ compiler found (set CXX, or install one: apt-get install g++)"
        )
    prefix = _pinocchio_prefix()
    names = ("libpinocchio_default.so", "libpinocchio_default.dylib")
    library = next((prefix / "lib" / n for n in names if (prefix / "lib" / n).exists()), None)
    if library is None:
        raise NativeBuildError(f"Pinocchio's libpinocchio_default is not in {prefix / 'lib'}")
    eigen = _eigen_include(prefix)
    includes = tuple(dict.fromkeys((prefix / "include", eigen)))
    return Toolchain(compiler, prefix, library, includes, _definitions(prefix))


def _pinocchio_prefix() -> Path:
    """The prefix above the ``pinocchio`` package holding ``include/pinocchio``."""
    for parent in Path(pin.__file__).resolve().parents:
        if (parent / "include" / "pinocchio" / "config.hpp").exists():
            return parent
    raise NativeBuildError(
        f"Pinocchio's C++ headers are not installed with {pin.__file__} "
        "(the pin wheel ships them; reinstall pin)"
    )


def _eigen_include(prefix: Path) -> Path:
    candidates = [os.environ.get("EIGEN3_INCLUDE_DIR"), prefix / "include" / "eigen3"]
    candidates += [Path(sys.prefix) / "include" / "eigen3", "/usr/include/eigen3"]
    candidates += ["/usr/local/include/eigen3", "/opt/homebrew/include/eigen3"]
    for c in candidates:
        if c and (Path(c) / "Eigen" / "Core").exists():
            return Path(c)
    raise NativeBuildError(
        "Eigen's headers are not installed: pip install 'lumptrack[native]' "
        "(the cmeel-eigen wheel), or set EIGEN3_INCLUDE_DIR"
    )


def _definitions(prefix: Path) -> tuple[str, ...]:
    """Pinocchio's interface compile definitions, from its CMake package if it has one."""
    found = []
    for f in sorted((prefix / "lib" / "cmake" / "pinocchio").glob("*Targets.cmake")):
        for line in re.findall(r'INTERFACE_COMPILE_DEFINITIONS "([^"]*)"', f.read_text()):
            found += [d for d in line.split(";") if d and "$" not in d and "WITH" not in d]
    return tuple(dict.fromkeys(found)) or _DEFAULT_DEFINITIONS


def cache_dir() -> Path:
    """Where built libraries are kept."""
    if os.environ.get("LUMPTRACK_CACHE_DIR"):
        return Path(os.environ["LUMPTRACK_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "lumptrack"


def _user_id() -> int:
    """The user whose cache this is (a function, so that tests can play another user)."""
    return os.getuid()


def _unsafe(st: os.stat_result, what: str) -> str | None:
    """Why a cache entry of status ``st`` cannot be trusted, or ``None``."""
    if st.st_uid != _user_id():
        return f"{what} is owned by user {st.st_uid}, not by you ({_user_id()})"
    if st.st_mode & stat.S_IWOTH:
        return f"{what} is writable by every user"
    return None


def _prepare_folder(folder: Path) -> None:
    """Create the cache folder (private), or refuse one another user could write into.

    Raises:
        NativeBuildError: It cannot be created, or it is not the user's own or is
            writable by others (the message says what to do).
    """
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = os.stat(folder)
    except OSError as exc:
        raise NativeBuildError(
            f"cannot create the cache folder {folder} ({exc}); set LUMPTRACK_CACHE_DIR"
        ) from None
    problem = _unsafe(st, f"the cache folder {folder}")
    if problem is None and not stat.S_ISDIR(st.st_mode):
        problem = f"the cache folder {folder} is not a folder"
    if problem is not None:
        raise NativeBuildError(
            f"{problem}: lumptrack will not load a library from it (another user could "
            f"have put code there); remove it, or `chmod o-w {folder}` if it is yours, or "
            "set LUMPTRACK_CACHE_DIR to a folder of your own"
        )


def _digest_file(target: Path) -> Path:
    return target.with_name(target.name + ".sha256")


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        while chunk := file.read(1 << 20):
            digest.update(chunk)
    return digest.hexdigest()


def _verify(target: Path) -> str | None:
    """Why the cached ``target`` must not be loaded, or ``None`` if it is the one built.

    Reads the whole file (its digest) before anything maps it: a truncated library is
    found here, not by a bus error in the loader.
    """
    record = _digest_file(target)
    try:
        st, st_record = os.lstat(target), os.lstat(record)
    except FileNotFoundError:
        return "has no recorded digest (not built by this lumptrack)"
    for entry, what in ((st, "it"), (st_record, "its digest file")):
        if not stat.S_ISREG(entry.st_mode):
            return f"is not a regular file ({what})"
        problem = _unsafe(entry, what)
        if problem is not None:
            return problem
    try:
        expected = record.read_text().split()
        actual = _sha256(target)
    except (OSError, UnicodeDecodeError) as exc:
        return f"cannot be read ({exc})"
    if expected[:2] != [actual, str(st.st_size)]:
        return (
            "does not match the digest recorded when it was built (truncated, corrupt or foreign)"
        )
    return None


def _scratch_folders(folder: Path) -> list[Path]:
    return sorted(folder.glob(f"{SCRATCH_PREFIX}*"))


SCRATCH_PREFIX = ".native-build-"
"""Start of the name of a build's scratch folder in the cache."""


def build(*, quiet: bool = False) -> Path:
    """The built library for this environment, building it if the cache has none.

    Concurrent builds (several processes, e.g. the workers of a batch) wait for one
    another: one compiles, the others load its result. A cached library is returned only
    if it passes the checks of the module's description; one that fails them is removed
    and rebuilt, with a one-line message on standard error. A failed build is remembered
    (a ``.failed`` file beside the library, holding the compiler's output), so that
    later runs fall back at once instead of compiling again.

    Args:
        quiet: Do not announce a build on standard error.

    Returns:
        The library's path.

    Raises:
        NativeBuildError: No toolchain, a cache folder that is not the user's own or is
            writable by others, or the compiler failed (its output is in the message).
    """
    tools = find_toolchain()
    folder = cache_dir()
    try:
        _prepare_folder(folder)
    except NativeBuildError as exc:
        print(f"lumptrack: native dynamics off: {exc}", file=sys.stderr, flush=True)
        raise
    target = folder / f"native-aba-{tools.key()}{_suffix()}"
    failed = target.with_suffix(".failed")
    if os.path.lexists(target) and _verify(target) is None:
        return target
    import fcntl

    with open(folder / "native-aba.lock", "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:  # another process is building it: say why this one waits
            if not quiet:
                print(
                    f"lumptrack: waiting for another process building the native dynamics "
                    f"into {folder}",
                    file=sys.stderr, flush=True,
                )  # fmt: skip
            fcntl.flock(lock, fcntl.LOCK_EX)
        if os.path.lexists(target):
            problem = _verify(target)
            if problem is None:  # built by another process while this one waited
                return target
            print(
                f"lumptrack: the cached native library {target} {problem}; removing and "
                "rebuilding it",
                file=sys.stderr,
                flush=True,
            )
            for stale in (target, _digest_file(target)):
                with contextlib.suppress(FileNotFoundError):
                    stale.unlink()
        for stale in _scratch_folders(folder):  # left by a build that was killed
            shutil.rmtree(stale, ignore_errors=True)
        if failed.exists():  # this toolchain failed before: do not pay for it each run
            raise NativeBuildError(
                f"{failed.read_text().strip()}\n(an earlier build with this toolchain; "
                f"delete {failed} to try again)"
            )
        if not quiet:
            print(
                f"lumptrack: building the native dynamics against pin {pin.__version__} "
                f"into {folder} (once; 1-10 min on 2 cores, by the load)",
                file=sys.stderr,
                flush=True,
            )
        started = time.monotonic()
        with tempfile.TemporaryDirectory(dir=folder, prefix=SCRATCH_PREFIX) as scratch:
            partial = Path(scratch) / target.name
            command = tools.command(partial)
            try:
                returncode, output = _compile(command, Path(scratch))
            except NativeBuildError as exc:  # the build ran out of time
                failed.write_text(str(exc))
                raise
            if returncode != 0:
                tail = "\n".join(output.strip().splitlines()[-30:])
                message = f"building the native dynamics failed ({' '.join(command)}):\n{tail}"
                failed.write_text(message)
                raise NativeBuildError(message)
            os.chmod(partial, 0o755)
            record = Path(scratch) / _digest_file(target).name
            record.write_text(f"{_sha256(partial)} {partial.stat().st_size}\n")
            os.replace(record, _digest_file(target))
            os.replace(partial, target)
        if not quiet:
            print(
                f"lumptrack: native dynamics built in {time.monotonic() - started:.0f} s",
                file=sys.stderr, flush=True,
            )  # fmt: skip
    return target


_GUARD = """\
import ctypes, os, shutil, signal, sys
parent, scratch, command = int(sys.argv[1]), sys.argv[2], sys.argv[3:]
def stop(*_):
    shutil.rmtree(scratch, ignore_errors=True)
    os.killpg(0, signal.SIGKILL)
signal.signal(signal.SIGTERM, stop)
ctypes.CDLL(None).prctl(1, signal.SIGTERM, 0, 0, 0)
if os.getppid() != parent:
    stop()
pid = os.fork()
if pid == 0:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        os.execvp(command[0], command)
    except OSError as exc:
        print(f"the C++ compiler could not run: {exc}", flush=True)
        os._exit(127)
_, status = os.waitpid(pid, 0)
sys.exit(os.waitstatus_to_exitcode(status) if os.WIFEXITED(status) else 1)
"""
"""The guard the compiler runs under (Linux): the leader of the build's process group, it
gets SIGTERM when the caller dies (``PR_SET_PDEATHSIG``, SIGKILL included), then removes
the scratch folder and kills the whole group (the driver, ``cc1plus``, the linker)."""


def _guarded(command: list[str], scratch: Path) -> list[str]:
    if not sys.platform.startswith("linux"):  # pragma: no cover
        return command
    return [sys.executable, "-I", "-S", "-c", _GUARD, str(os.getpid()), str(scratch), *command]


def _compile(command: list[str], scratch: Path) -> tuple[int, str]:
    """Run the compiler; (return code, its output).

    The compiler runs in a process group of its own, killed whole if this process stops
    waiting (an interrupt, :data:`BUILD_TIMEOUT`), or dies (the guard, see
    :data:`_GUARD`): the driver's own children (``cc1plus``) must not outlive it.
    """
    try:
        process = subprocess.Popen(
            _guarded(command, scratch), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            start_new_session=True,
        )  # fmt: skip
    except OSError as exc:
        raise NativeBuildError(f"the C++ compiler could not run: {exc}") from None
    with process:
        try:
            output, _ = process.communicate(timeout=BUILD_TIMEOUT)
        except BaseException as exc:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            if isinstance(exc, subprocess.TimeoutExpired):
                raise NativeBuildError(
                    f"building the native dynamics took over {BUILD_TIMEOUT:g} s; stopped"
                ) from None
            raise
    return process.returncode, output


def _suffix() -> str:
    return ".dylib" if platform.system() == "Darwin" else ".so"


class NativeLibrary:
    """The loaded library: model handles and the address of its ``aba``.

    Attributes:
        path: The library file.
        aba_address: Address of ``int lt_aba(handle, q, v, tau, ddq)``.
    """

    def __init__(self, path: Path):
        self.path = path
        lib = ctypes.CDLL(str(path))
        missing = [n for n in ("lt_open", "lt_close", "lt_nq", "lt_nv", "lt_aba")
                   if not hasattr(lib, n)]  # fmt: skip
        if missing:
            raise NativeBuildError(
                f"the library {path} is not lumptrack's native dynamics (no {missing[0]}); "
                "delete it"
            )
        lib.lt_open.restype = ctypes.c_void_p
        lib.lt_open.argtypes = [ctypes.c_char_p, ctypes.c_long]
        lib.lt_close.argtypes = [ctypes.c_void_p]
        lib.lt_close.restype = None
        for name in ("lt_nq", "lt_nv"):
            getattr(lib, name).argtypes = [ctypes.c_void_p]
            getattr(lib, name).restype = ctypes.c_long
        lib.lt_aba.restype = ctypes.c_int
        lib.lt_aba.argtypes = [ctypes.c_void_p] * 5
        self._lib = lib
        self.aba_address = ctypes.cast(lib.lt_aba, ctypes.c_void_p).value

    def open(self, model: pin.Model, data: pin.Data | None = None) -> NativeModel | None:
        """``model`` in the library, or ``None`` if its ``aba`` does not give ``pin.aba``'s bits.

        ``data``: a data of ``model`` the check may use (a large model's data is slow to
        create); default a new one.
        """
        text = model.saveToString().encode()
        handle = self._lib.lt_open(text, len(text))
        if not handle:
            return None
        native = NativeModel(self, handle, model.nq, model.nv)
        if (self._lib.lt_nq(handle), self._lib.lt_nv(handle)) != (model.nq, model.nv):
            return None
        data = model.createData() if data is None else data
        return native if _same_bits(self, native, model, data) else None

    def aba(self, native: NativeModel, q, v, tau) -> tuple[int, np.ndarray]:
        """(status, q̈) from the library (for checks; the loop calls it from compiled code)."""
        q, v, tau = (np.ascontiguousarray(x, dtype=float) for x in (q, v, tau))
        out = np.empty(native.nv)
        status = self._lib.lt_aba(
            native.handle, q.ctypes.data, v.ctypes.data, tau.ctypes.data, out.ctypes.data
        )
        return status, out


class NativeModel:
    """A model held by the library; freed when this object is.

    Attributes:
        handle: The library's handle (an address).
        nq: Configuration size.
        nv: Velocity size.
    """

    def __init__(self, library: NativeLibrary, handle: int, nq: int, nv: int):
        self.library, self.handle, self.nq, self.nv = library, handle, nq, nv
        weakref.finalize(self, library._lib.lt_close, ctypes.c_void_p(handle))


def _same_bits(
    library: NativeLibrary, native: NativeModel, model: pin.Model, data: pin.Data
) -> bool:
    """Whether the library's ``aba`` gives ``pin.aba``'s bits at random states."""
    rng = np.random.default_rng(0)
    for _ in range(CHECK_STATES):
        q = pin.integrate(model, pin.neutral(model), rng.uniform(-1.0, 1.0, model.nv))
        v, tau = rng.uniform(-2.0, 2.0, model.nv), rng.uniform(-5.0, 5.0, model.nv)
        expected = pin.aba(model, data, q, v, tau, CONVENTION)
        status, out = library.aba(native, q, v, tau)
        if status != 0 or not np.array_equal(expected, out, equal_nan=True):
            return False
    return True


_loaded: dict[str, NativeLibrary | str | Path] = {}

BUILD_LOG = "native-build.log"
"""File in the cache folder that holds the output of a background build."""

_BACKGROUND = "import sys; from lumptrack.sim import _native; sys.exit(_native.background_build())"


def cached() -> tuple[Path, bool]:
    """Where this environment's library is kept, and whether it is built there.

    Nothing is built; a library is "built" only if it passes the checks of the module's
    description.

    Raises:
        NativeBuildError: No toolchain, an unsafe cache folder, or an earlier build with
            this toolchain failed (its output is in the message).
    """
    tools = find_toolchain()
    folder = cache_dir()
    _prepare_folder(folder)
    target = folder / f"native-aba-{tools.key()}{_suffix()}"
    if os.path.lexists(target) and _verify(target) is None:
        return target, True
    failed = target.with_suffix(".failed")
    if failed.exists():
        raise NativeBuildError(
            f"{failed.read_text().strip()}\n(an earlier build with this toolchain; "
            f"delete {failed} to try again)"
        )
    return target, False


def _building(folder: Path) -> bool:
    """Whether another process holds the build lock of ``folder`` (a build under way)."""
    import fcntl

    with open(folder / "native-aba.lock", "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(lock, fcntl.LOCK_UN)
    return False


def build_in_background(target: Path) -> None:
    """Start a build of ``target`` in a process of its own, unless one is under way.

    The process runs :func:`background_build` with this interpreter and this
    ``lumptrack`` (``PYTHONPATH``), in a session of its own (a Ctrl-C of the run does not
    stop it), at a lower priority, with its output in :data:`BUILD_LOG`; it ends when the
    library is written.
    """
    folder = target.parent
    log = folder / BUILD_LOG
    if _building(folder):
        print(
            f"lumptrack: the native dynamics is being built by another process (log: {log}); "
            "this run uses pin.aba from Python meanwhile (the same results, slower)",
            file=sys.stderr, flush=True,
        )  # fmt: skip
        return
    package_root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH")) if p)
    with open(log, "w") as output:  # a shell starts it and ends at once: no child is left
        subprocess.run(
            ["/bin/sh", "-c", 'exec "$@" &', "sh", sys.executable, "-c", _BACKGROUND],
            stdin=subprocess.DEVNULL, stdout=output, stderr=subprocess.STDOUT, env=env,
            cwd=folder, start_new_session=True, check=False, timeout=30,
        )  # fmt: skip
    print(
        f"lumptrack: the native dynamics (Pinocchio's ABA compiled against pin "
        f"{pin.__version__}) is not built yet: building it once, in the background (1-10 min "
        f"on 2 cores, by the load; log: {log}); this run uses pin.aba from Python meanwhile "
        "(the same results, slower), later runs use the library",
        file=sys.stderr, flush=True,
    )  # fmt: skip


def library(*, wait: bool = False) -> NativeLibrary | None:
    """The native library; ``None`` where it is off, unavailable or not built yet.

    In ``auto`` mode a library that is not built yet is built in the background
    (:func:`build_in_background`) and this call returns ``None`` at once; a later call
    returns the library once it is there. The outcome is otherwise kept for the process
    (see :func:`status` for the reason of a ``None``).

    Args:
        wait: Build it now if needed and wait for it (``LUMPTRACK_NATIVE=require`` always
            does), as the test suite does before its first test.

    Raises:
        NativeBuildError: ``LUMPTRACK_NATIVE=require`` and it is unavailable.
    """
    setting = mode()
    if setting == "off":
        return None
    pending = _loaded.get("result")
    if isinstance(pending, Path):  # building in the background: is it there now?
        if not (wait or setting == "require") and _verify(pending) is not None:
            return None
        del _loaded["result"]
    if "result" not in _loaded and not (wait or setting == "require"):
        try:
            target, built = cached()
        except NativeBuildError as exc:
            _loaded["result"] = str(exc)
        else:
            if not built:  # a missing (or corrupt) library: the background build replaces it
                _loaded["result"] = target
                build_in_background(target)
                return None
    if "result" not in _loaded:
        try:
            _loaded["result"] = NativeLibrary(build())
        except NativeBuildError as exc:
            _loaded["result"] = str(exc)
        except OSError as exc:  # the built file does not load
            _loaded["result"] = f"the native dynamics library does not load: {exc}"
    result = _loaded["result"]
    if isinstance(result, str):
        if setting == "require":
            raise NativeBuildError(f"LUMPTRACK_NATIVE=require: {result}")
        return None
    return result


def status() -> str:
    """Why the native dynamics is or is not in use, in one line."""
    if mode() == "off":
        return "off (LUMPTRACK_NATIVE=off)"
    lib = library()
    if lib is not None:
        return f"in use: {lib.path}"
    if isinstance(_loaded.get("result"), Path):
        return f"being built in the background (log: {cache_dir() / BUILD_LOG})"
    return f"unavailable: {_loaded['result']}"


def native_model(model: pin.Model, data: pin.Data | None = None) -> NativeModel | None:
    """``model`` opened in the library; ``None`` where the library is off or unusable.

    ``data``: as :meth:`NativeLibrary.open`.

    Raises:
        NativeBuildError: ``LUMPTRACK_NATIVE=require`` and the library is unavailable or
            its ``aba`` does not give ``pin.aba``'s bits on ``model``.
    """
    lib = library()
    if lib is None:
        return None
    native = lib.open(model, data)
    if native is None and mode() == "require":
        raise NativeBuildError(
            "LUMPTRACK_NATIVE=require: the native aba does not give pin.aba's bits on "
            f"the model {model.name!r}"
        )
    return native


def background_build() -> int:
    """The background build's process (:func:`build_in_background`): build, say how it went.

    Returns:
        The process's exit code: 0 when the library is built, 1 when it cannot be.
    """
    with contextlib.suppress(OSError):
        os.nice(10)
    try:
        print(f"built {build()}", flush=True)
    except NativeBuildError as exc:
        print(f"lumptrack: the native dynamics could not be built: {exc}", flush=True)
        return 1
    return 0
