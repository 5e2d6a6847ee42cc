"""Shared fixtures: the registry of robot models every core test runs on."""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import threading
from functools import cache
from pathlib import Path

import pytest

# Two workers share two cores (`pytest -n 2`): BLAS threads on the suite's small matrices only
# contend with the other worker (set before numpy loads; subprocesses inherit it).
for _threads in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_threads, "1")

from lumptrack.model.robots import Robot, load_robot  # noqa: E402

# The generated RR arm, arms from example-robot-data (one with continuous joints, one
# with locked fingers) and a degenerate 2-link pendulum without limits.
CORE_ROBOTS = ("rr", "double_pendulum", "ur5", "panda", "kinova", "z1", "xarm7", "so101")


@cache
def robot(name: str) -> Robot:
    """Load each robot once per test session (``panda_with_finger``: one prismatic joint)."""
    if name == "panda_with_finger":
        return load_robot(
            "panda", locked_joints=["panda_finger_joint2"], lock_grippers=False, mimic="independent"
        )
    return load_robot(name)


def law(A_e, lam, K1, K2, Ts, *, kappa=(3.0, 3.0, 1.0), hold="linear"):
    """The robust law's settings from the numbers unpacked (the linear analysis' tests)."""
    from lumptrack.control.controllers import RobustLawSettings, TrackingGains
    from lumptrack.control.estimator import EstimatorGains

    return RobustLawSettings(
        A_e=A_e, estimator_gains=EstimatorGains(lam, kappa),
        tracking_gains=TrackingGains(K1=K1, K2=K2), Ts=Ts, hold=hold,
    )  # fmt: skip


@pytest.fixture(params=CORE_ROBOTS)
def any_robot(request) -> Robot:
    return robot(request.param)


# -- the native dynamics: built once, in the background, while the tests run --------------------
#
# A fresh environment builds the native dynamics (Pinocchio's ABA in C++) once, which takes
# minutes on 2 cores, with one core: the main process of the run (xdist's controller, which runs
# no test; or the only process) builds it in a thread of its own. Meanwhile the tests run with
# LUMPTRACK_NATIVE=off, on pin.aba from Python, which gives the same bits (tests/test_native.py
# checks that), and their command-line subprocesses inherit the setting (they would otherwise
# announce the build under way on their stderr). A test that needs the library asks for the
# ``native_library`` fixture, which waits for the build; such tests run last. The setting the
# suite was started with comes back for every test that starts after the build has ended.

_NATIVE_BUILT = "_LUMPTRACK_SUITE_NATIVE_BUILT"
"""Environment: the file the main process writes when its build has ended."""

_NATIVE_MODE = "_LUMPTRACK_SUITE_NATIVE_MODE"
"""Environment: ``LUMPTRACK_NATIVE`` as the suite was started with (empty: unset)."""

_native_build: threading.Thread | None = None
_native_folder: Path | None = None


def pytest_configure(config):
    if hasattr(config, "workerinput") or _NATIVE_BUILT in os.environ:
        return  # an xdist worker: the controller builds and compiles
    workers = bool(config.getoption("numprocesses", None))
    _start_native_build(workers)
    if workers:
        _compile_kernels_once()


def _compile_kernels_once() -> None:
    """Compile the loop's numba kernels into their cache before xdist starts its workers.

    In a fresh clone each worker, and each notebook kernel or command-line subprocess that
    starts before a cache is written, would otherwise compile the same kernels (over a
    minute of CPU each, on 2 cores); here one process compiles them while the native build
    takes the other core, and the workers load them. Kernels of a kind this leaves out are
    compiled where first used, as before. With a warm cache this takes seconds.
    """
    print("lumptrack suite: loading (or compiling, once) the numba kernels", file=sys.stderr)
    _run_each_loop(general=True, batch=True)


def _run_each_loop(*, general: bool = False, batch: bool = False) -> None:
    """A short run of the compiled loop (native where in use), and of the others asked for."""
    import warnings

    from lumptrack.sim.batch import BatchCase, simulate_batch
    from lumptrack.sim.sensors import IdealSensor
    from lumptrack.sim.simulate import simulate
    from lumptrack.studies.paper import paper_scenario
    from lumptrack.studies.scenarios import arm_tracking_scenario

    class GeneralSensor(IdealSensor):
        """The ideal sensor under another type: simulate takes its general loop."""

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            paper = paper_scenario()  # the RR arm, one RK4 substep
            arm = arm_tracking_scenario(robot("ur5"), tuned=False)  # six joints, two substeps
            for s in (paper, arm):
                simulate(s.plant, s.robust(), s.reference, duration=0.02)
            if general:  # controller.update, called from Python
                simulate(paper.plant, paper.robust(), paper.reference, duration=0.02,
                         sensor=GeneralSensor())  # fmt: skip
            if batch:
                case = BatchCase(paper.plant, paper.robust(), paper.reference)
                simulate_batch([case, case], duration=0.02)
    except Exception as exc:  # noqa: BLE001 - the tests that simulate say what is wrong
        print(f"lumptrack suite: the kernels did not compile here: {exc}", file=sys.stderr)


def _start_native_build(workers: bool) -> None:
    """Start the native build in a thread of this process, if the library is not built.

    Args:
        workers: Whether xdist's workers run the tests (this process runs none).
    """
    global _native_build, _native_folder
    from lumptrack.errors import LumptrackError
    from lumptrack.sim import _native

    try:
        if _native.mode() != "auto" or _native.cached()[1]:
            return  # off: nothing to build; require: each process waits; auto: built
    except LumptrackError:
        return  # a bad setting or no toolchain: the tests that need the library say why
    _native_folder = Path(tempfile.mkdtemp(prefix="lumptrack-suite-"))
    built = _native_folder / "native-built"
    os.environ[_NATIVE_MODE] = os.environ.get("LUMPTRACK_NATIVE", "")
    os.environ[_NATIVE_BUILT] = str(built)
    os.environ["LUMPTRACK_NATIVE"] = "off"  # inherited by the workers and their subprocesses

    def build():
        try:
            outcome = f"built {_native.build(quiet=True)}"
        except Exception as exc:  # noqa: BLE001 - the tests that need it report it
            outcome = f"not built: {exc}"
        else:
            if workers:  # xdist's controller runs no test: it compiles the native loop once
                _restore_native_setting()
                _run_each_loop()
        built.write_text(outcome)

    print(
        "lumptrack suite: building the native dynamics in the background (once, minutes); "
        "the tests run on pin.aba meanwhile, those that need the library wait for it",
        file=sys.stderr, flush=True,
    )  # fmt: skip
    _native_build = threading.Thread(target=build, name="native-build", daemon=True)
    _native_build.start()


def pytest_unconfigure(config):
    if _native_build is not None:  # a short run still leaves the library built, once
        _native_build.join()
        shutil.rmtree(_native_folder, ignore_errors=True)


def _restore_native_setting() -> None:
    """``LUMPTRACK_NATIVE`` as the suite was started with, from now on in this process."""
    mode = os.environ.pop(_NATIVE_MODE, "")
    os.environ.pop(_NATIVE_BUILT, None)
    if mode:
        os.environ["LUMPTRACK_NATIVE"] = mode
    else:
        os.environ.pop("LUMPTRACK_NATIVE", None)


@pytest.fixture(autouse=True)
def _native_setting_once_built():
    """Each test that starts after the background build has ended runs as the suite was set."""
    built = os.environ.get(_NATIVE_BUILT)
    if built is not None and os.path.exists(built):
        _restore_native_setting()


@pytest.fixture(scope="session")
def native_library():
    """The native library of this environment, waiting for its build; ``None`` if unavailable.

    Tests that ask for it run last (see :func:`pytest_collection_modifyitems`), when the
    background build has long ended.
    """
    from lumptrack.sim import _native

    if _NATIVE_BUILT in os.environ:
        _restore_native_setting()
    return _native.library(wait=True)  # waits on the build's lock, if it is still under way


def pytest_collection_modifyitems(config, items):
    """The tests that need the native library last (the same order on every worker)."""
    items.sort(key=lambda item: "native_library" in item.fixturenames)
