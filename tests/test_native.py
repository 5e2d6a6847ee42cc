"""The native dynamics: Pinocchio's ABA called from the compiled loop.

It must give ``pin.aba``'s bits on every model, make the compiled loop give the bits of
the numba loop that calls ``pin.aba`` from Python (and so of the general loop), and step
aside cleanly wherever it cannot be built.
"""

from __future__ import annotations

import dataclasses
import os
import re
import time

import numpy as np
import pinocchio as pin
import pytest

from lumptrack import _kernels as kernels
from lumptrack.errors import NativeBuildError, SettingsError, SimulationDivergedError
from lumptrack.sim import _native, batch
from lumptrack.sim.batch import BatchCase, simulate_batch
from lumptrack.sim.plant import ABA_CONVENTION, ModelChange, perturbed_model
from lumptrack.sim.simulate import simulate
from lumptrack.studies.paper import paper_scenario
from lumptrack.studies.scenarios import arm_tracking_scenario

from conftest import CORE_ROBOTS, robot

# Every test here runs with the library built (or its build failed), as the suite was set: the
# fallback tests below play their own cache folders and settings against that.
pytestmark = pytest.mark.usefixtures("native_library")

FIELDS = ("q", "v", "q_ref", "v_ref", "a_ref", "tau", "tau_command", "v_hat", "eta_hat", "eta",
          "qdd", "friction", "disturbance", "y")  # fmt: skip


@pytest.fixture(scope="module")
def library(native_library):
    """The library of this environment (built into the user's cache on first use)."""
    lib = native_library
    if lib is None and os.environ.get("LUMPTRACK_REQUIRE_NATIVE") != "1":
        # Where no toolchain is installed the fallback is what runs; its tests below
        # still run. CI installs the toolchain and requires the library.
        pytest.skip(f"native dynamics {_native.status()}")
    assert lib is not None, _native.status()
    return lib


def test_the_library_builds_where_ci_requires_it():
    """CI installs a compiler and Eigen (the `native` extra) and sets this variable."""
    if os.environ.get("LUMPTRACK_REQUIRE_NATIVE") == "1":
        assert _native.library(wait=True) is not None, _native.status()
    else:  # a developer's machine: the outcome is either a library or a stated reason
        status = _native.status()
        assert status.startswith(("in use:", "unavailable:", "off")), status


@pytest.mark.parametrize("name", CORE_ROBOTS)
def test_native_aba_gives_pin_aba_bits(library, name):
    model = robot(name).model
    native = _native.native_model(model)
    assert native is not None, f"{name}: the native aba differs from pin.aba"
    data = model.createData()
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = pin.integrate(model, pin.neutral(model), rng.uniform(-3.0, 3.0, model.nv))
        v, tau = rng.normal(0.0, 3.0, model.nv), rng.normal(0.0, 20.0, model.nv)
        status, ddq = library.aba(native, q, v, tau)
        assert status == 0
        assert np.array_equal(ddq, pin.aba(model, data, q, v, tau, ABA_CONVENTION))


def _run(mode, monkeypatch, fn):
    """``fn()`` with ``LUMPTRACK_NATIVE=mode``; also how many times :func:`loop_run` ran."""
    calls = []
    run = kernels.loop_run

    def counted(*args):
        calls.append(args[1:3])
        return run(*args)

    with monkeypatch.context() as patch:
        patch.setenv("LUMPTRACK_NATIVE", mode)
        patch.setattr(kernels, "loop_run", counted)
        return fn(), len(calls)


def _same(a, b):
    for name in FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


@pytest.mark.filterwarnings("ignore::lumptrack.errors.SaturationWarning")
@pytest.mark.parametrize("name", ["rr", "ur5", "kinova"])
def test_the_native_loop_gives_the_bits_of_the_python_one(library, monkeypatch, name):
    if name == "rr":
        s = paper_scenario()
        plant, ctrl, ref, duration = s.plant, s.robust(), s.reference, 1.5
    else:
        s = arm_tracking_scenario(robot(name), substeps=2, tuned=False)
        plant, ctrl, ref, duration = s.plant, s.robust(), s.reference, 1.2
    payload = ModelChange(0.7, perturbed_model(plant.robot, mass_scale=1.3))
    plant = dataclasses.replace(plant, changes=(payload,))  # a switch of the true model
    off, used_off = _run("off", monkeypatch, lambda: simulate(plant, ctrl, ref, duration=duration))
    on, used_on = _run("auto", monkeypatch, lambda: simulate(plant, ctrl, ref, duration=duration))
    assert used_off == 0 and used_on >= 2  # chunks of 1000 periods, and the switch
    _same(off, on)


def test_a_batch_over_several_forests_runs_native(library, monkeypatch):
    monkeypatch.setattr(batch, "FOREST_JOINTS", 12)  # the UR5 has 6 joints: 2 per forest
    s = arm_tracking_scenario(robot("ur5"), tuned=False)
    cases = [
        BatchCase(dataclasses.replace(s.plant, model=perturbed_model(s.robot, mass_scale=m)),
                  s.robust(), s.reference)
        for m in (0.8, 1.0, 1.1, 1.3, 1.5)
    ]  # fmt: skip
    off, used_off = _run("off", monkeypatch, lambda: simulate_batch(cases, duration=0.3))
    on, used_on = _run("auto", monkeypatch, lambda: simulate_batch(cases, duration=0.3))
    assert used_off == 0 and used_on == 1
    for a, b in zip(off, on, strict=True):
        _same(a, b)
    for case, result in zip(cases, on, strict=True):  # and each case as if run alone
        alone = simulate(case.plant, case.controller, case.reference, duration=0.3)
        _same(alone, result)


def test_the_native_loop_reports_a_divergence_as_the_python_one(library, monkeypatch):
    from lumptrack.control.controllers import RobustTrackingController
    from lumptrack.control.estimator import EstimatorGains
    from lumptrack.control.tuning import TrackingGains

    s = paper_scenario()
    wild = RobustTrackingController(
        s.robot, A_e=0.02 * s.A_e, estimator_gains=EstimatorGains(400.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3,
    )  # fmt: skip
    messages = []
    for mode in ("off", "auto"):
        with pytest.raises(SimulationDivergedError) as caught:
            _run(mode, monkeypatch, lambda: simulate(s.plant, wild, s.reference, duration=2.0))
        messages.append((str(caught.value), caught.value.time))
    assert messages[0] == messages[1]


def test_without_a_compiler_the_loop_falls_back(monkeypatch, tmp_path):
    monkeypatch.setattr(_native, "_loaded", {})
    monkeypatch.setenv("LUMPTRACK_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CXX", str(tmp_path / "no-such-compiler"))
    assert _native.library() is None
    assert "no C++ compiler" in _native.status() and "CXX" in _native.status()
    s = paper_scenario()
    result, used = _run("auto", monkeypatch, lambda: simulate(s.plant, s.robust(), s.reference,
                                                               duration=0.3))  # fmt: skip
    assert used == 0 and np.all(np.isfinite(result.q))
    monkeypatch.setenv("LUMPTRACK_NATIVE", "require")
    with pytest.raises(NativeBuildError, match="LUMPTRACK_NATIVE=require: no C\\+\\+ compiler"):
        simulate(s.plant, s.robust(), s.reference, duration=0.3)
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").iterdir())


def _until(done, timeout: float = 60.0) -> bool:
    """Whether ``done()`` came true within ``timeout`` [s]: a bound against a hang, far above
    what the step takes even on a loaded machine; no speed is checked."""
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _fake_compiler(monkeypatch, tmp_path, script: str) -> None:
    """Builds in a fresh cache use ``CXX``: a shell ``script`` (``--version`` answered)."""
    fake = tmp_path / "fake-c++"
    fake.write_text(f'#!/bin/sh\nif [ "$1" = --version ]; then echo fake 1.0; exit 0; fi\n{script}')
    fake.chmod(0o755)
    monkeypatch.setattr(_native, "_loaded", {})
    monkeypatch.setenv("LUMPTRACK_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("CXX", str(fake))


def test_a_failing_compiler_is_reported_with_its_output_once(monkeypatch, tmp_path):
    runs = tmp_path / "runs"
    script = f"echo run >> {runs}\necho 'fake-c++: error: out of ideas' >&2\nexit 1\n"
    _fake_compiler(monkeypatch, tmp_path, script)
    with pytest.raises(NativeBuildError, match="out of ideas"):
        _native.build(quiet=True)
    assert [p.suffix for p in (tmp_path / "cache").glob("native-aba-*")] == [".failed"]
    # the next process does not compile again: it falls back at once, saying why
    with pytest.raises(NativeBuildError, match="(?s)out of ideas.*delete .*failed to try"):
        _native.build(quiet=True)
    assert runs.read_text().count("run") == 1
    assert _native.library() is None and "failed" in _native.status()


def test_a_model_whose_native_bits_differ_is_left_to_pin_aba(library, monkeypatch):
    monkeypatch.setattr(_native, "_same_bits", lambda *args: False)
    s = paper_scenario()
    plant = dataclasses.replace(s.plant, model=perturbed_model(s.robot, mass_scale=1.1))
    _, used = _run("auto", monkeypatch, lambda: simulate(plant, s.robust(), s.reference,
                                                          duration=0.2))  # fmt: skip
    assert used == 0
    monkeypatch.setenv("LUMPTRACK_NATIVE", "require")
    fresh = dataclasses.replace(s.plant, model=perturbed_model(s.robot, mass_scale=1.2))
    with pytest.raises(NativeBuildError, match="bits"):
        simulate(fresh, s.robust(), s.reference, duration=0.2)


def test_a_bad_setting_is_refused(monkeypatch):
    monkeypatch.setenv("LUMPTRACK_NATIVE", "sometimes")
    with pytest.raises(SettingsError, match="LUMPTRACK_NATIVE must be one of auto, off, require"):
        _native.mode()


def test_the_build_command_uses_pinocchio_s_own_definitions():
    try:
        tools = _native.find_toolchain()
    except NativeBuildError as exc:  # no toolchain here: the reason names what is missing
        assert any(w in str(exc) for w in ("compiler", "Eigen", "Pinocchio", "Linux"))
        return
    command = tools.command(_native.cache_dir() / "x.so")
    assert "-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION" in command
    assert "-DBOOST_MPL_LIMIT_LIST_SIZE=30" in command
    assert str(_native.SOURCE) in command and _native.SOURCE.exists()
    assert any(a.startswith("-Wl,-rpath,") for a in command)  # loads without LD_LIBRARY_PATH


def test_a_stopped_build_leaves_no_compiler_behind(monkeypatch, tmp_path):
    """The compiler driver's children run in its process group, killed with it."""
    pid_file = tmp_path / "child.pid"
    _fake_compiler(monkeypatch, tmp_path, f"sleep 60 &\necho $! > {pid_file}\nwait\n")
    # the time-out must fall after the driver started its child: on a loaded machine that can
    # take longer than 1 s, so a stop that came first is tried again with a longer time-out
    for timeout in (1.0, 4.0, 16.0):
        monkeypatch.setattr(_native, "BUILD_TIMEOUT", timeout)
        for stale in (tmp_path / "cache").glob("native-aba-*.failed"):
            stale.unlink()
        with pytest.raises(NativeBuildError, match=f"took over {timeout:g} s"):
            _native.build(quiet=True)
        if pid_file.exists() and pid_file.read_text().strip():
            break
    else:
        pytest.fail("the fake compiler never started its child")
    child = int(pid_file.read_text())
    assert _until(lambda: not _running(child)), f"the compiler's child {child} still runs"
    assert [p.suffix for p in (tmp_path / "cache").glob("native-aba-*")] == [".failed"]


def test_a_plant_that_ran_native_still_pickles_and_copies(library, monkeypatch):
    """Sweeps send plants to other processes: the handle stays behind, the copy opens
    its own and gives the same bits."""
    import copy
    import pickle

    s = paper_scenario()
    first, used = _run("auto", monkeypatch, lambda: simulate(s.plant, s.robust(), s.reference,
                                                              duration=0.3))  # fmt: skip
    assert used >= 1
    for twin in (pickle.loads(pickle.dumps(s.plant)), copy.deepcopy(s.plant)):
        again, used = _run("auto", monkeypatch, lambda twin=twin: simulate(
            twin, s.robust(), s.reference, duration=0.3))  # fmt: skip
        assert used >= 1
        _same(first, again)


# -- the cache: nothing in it is loaded unless it is the library this user built ---------------


def _copying_compiler(monkeypatch, tmp_path, library_file) -> None:
    """A fake compiler that "builds" by copying ``library_file`` to its ``-o`` output."""
    script = f'while [ "$1" != -o ]; do shift; done\ncp "{library_file}" "$2"\n'
    _fake_compiler(monkeypatch, tmp_path, script)


def _fresh(monkeypatch):
    """The library as a fresh process would build it in the foreground."""
    monkeypatch.setattr(_native, "_loaded", {})
    return _native.library(wait=True)


def _other_library(tmp_path):
    """A shared library that is not lumptrack's."""
    import shutil
    import subprocess

    source = tmp_path / "other.c"
    source.write_text("int lt_other(void) { return 1; }\n")
    out = tmp_path / "other.so"
    compiler = shutil.which("cc") or shutil.which("gcc")
    assert compiler, "the cache tests need a C compiler (CI installs gcc)"
    subprocess.run([compiler, "-shared", "-fPIC", str(source), "-o", str(out)], check=True)
    return out


def _rewrite(target, data: bytes) -> None:
    """Put ``data`` under the library's name as a new file: the loaded one is still mapped
    in this process, and shrinking a mapped file in place is a bus error of its own."""
    fresh = target.with_name(target.name + ".new")
    fresh.write_bytes(data)
    fresh.chmod(target.stat().st_mode)
    os.replace(fresh, target)


def _cached(tmp_path):
    [target] = (tmp_path / "cache").glob("native-aba-*.so")
    return target


def test_a_corrupt_or_foreign_cached_library_is_rebuilt_never_loaded(
    library, monkeypatch, tmp_path, capsys
):
    _copying_compiler(monkeypatch, tmp_path, library.path)
    assert _fresh(monkeypatch) is not None
    target = _cached(tmp_path)
    assert _native._verify(target) is None
    assert (tmp_path / "cache" / (target.name + ".sha256")).read_text().split()[1] == str(
        target.stat().st_size
    )
    other = _other_library(tmp_path)
    damages = {
        "truncated": lambda: _rewrite(target, target.read_bytes()[: target.stat().st_size // 2]),
        "another library": lambda: _rewrite(target, other.read_bytes()),
        "one flipped byte": lambda: _rewrite(
            target, target.read_bytes()[:-1] + bytes([target.read_bytes()[-1] ^ 1])
        ),
        "no digest": lambda: (tmp_path / "cache" / (target.name + ".sha256")).unlink(),
        "writable by others": lambda: target.chmod(0o757),
        "a link elsewhere": lambda: (target.unlink(), target.symlink_to(library.path)),
    }
    for what, damage in damages.items():
        capsys.readouterr()
        damage()
        assert _native._verify(target) is not None, what
        lib = _fresh(monkeypatch)
        err = capsys.readouterr().err
        assert lib is not None, (what, _native.status())
        # one line says what was wrong; the rebuild then announces itself (start and end)
        said = err.strip().splitlines()
        assert "removing and rebuilding it" in said[0] and len(said) <= 3, err
        assert _native._verify(target) is None and not target.is_symlink(), what


def test_a_library_with_a_forged_digest_is_refused_by_its_symbols(library, monkeypatch, tmp_path):
    _copying_compiler(monkeypatch, tmp_path, _other_library(tmp_path))
    assert _fresh(monkeypatch) is None
    assert "not lumptrack's native dynamics (no lt_open)" in _native.status()


def test_a_truncated_library_never_gives_a_bus_error(library, monkeypatch, tmp_path):
    """Mapped by the loader, a truncated library is a SIGBUS: it must be found before."""
    import subprocess
    import sys

    _copying_compiler(monkeypatch, tmp_path, library.path)
    assert _fresh(monkeypatch) is not None
    target = _cached(tmp_path)
    _rewrite(target, target.read_bytes()[: target.stat().st_size // 3])
    code = "from lumptrack.sim import _native; _native.library(wait=True); print(_native.status())"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("in use:")
    assert "does not match the digest recorded when it was built" in run.stderr


def _simulates_without_native(monkeypatch):
    s = paper_scenario()
    result, used = _run("auto", monkeypatch, lambda: simulate(s.plant, s.robust(), s.reference,
                                                               duration=0.2))  # fmt: skip
    assert used == 0 and np.all(np.isfinite(result.q))


def test_a_cache_folder_of_another_user_is_refused(library, monkeypatch, tmp_path, capsys):
    _copying_compiler(monkeypatch, tmp_path, library.path)
    assert _fresh(monkeypatch) is not None
    monkeypatch.setattr(_native, "_user_id", lambda: os.getuid() + 4242)  # play another user
    assert _fresh(monkeypatch) is None
    assert "is owned by user" in _native.status() and "LUMPTRACK_CACHE_DIR" in _native.status()
    assert "native dynamics off" in capsys.readouterr().err
    _simulates_without_native(monkeypatch)


def test_a_world_writable_cache_folder_is_refused(library, monkeypatch, tmp_path, capsys):
    _copying_compiler(monkeypatch, tmp_path, library.path)
    assert _fresh(monkeypatch) is not None
    (tmp_path / "cache").chmod(0o777)
    assert _fresh(monkeypatch) is None
    assert "writable by every user" in _native.status() and "chmod o-w" in _native.status()
    _simulates_without_native(monkeypatch)
    monkeypatch.setenv("LUMPTRACK_NATIVE", "require")
    with pytest.raises(NativeBuildError, match="writable by every user"):
        _fresh(monkeypatch)


def test_a_cached_library_of_another_user_is_rebuilt(library, monkeypatch, tmp_path, capsys):
    _copying_compiler(monkeypatch, tmp_path, library.path)
    assert _fresh(monkeypatch) is not None
    target = _cached(tmp_path)
    if os.geteuid() == 0:  # root can give the file away for real
        os.chown(target, 4242, -1)
    else:  # another user's file, as the check sees it
        real = _native._unsafe
        monkeypatch.setattr(_native, "_unsafe", lambda st, what: real(st, what) or (
            "is owned by user 4242" if st.st_ino == target.stat().st_ino else None))  # fmt: skip
    assert "owned by user 4242" in _native._verify(target)
    capsys.readouterr()
    monkeypatch.setattr(_native, "_unsafe", _native._unsafe)
    assert _fresh(monkeypatch) is not None
    assert "owned by user 4242" in capsys.readouterr().err
    assert target.stat().st_uid == os.geteuid()


def test_a_sigkilled_build_leaves_no_compiler_and_no_scratch_folder(monkeypatch, tmp_path):
    import signal
    import subprocess
    import sys

    pid_file = tmp_path / "child.pid"
    _fake_compiler(monkeypatch, tmp_path, f"sleep 60 &\necho $! > {pid_file}\nwait\n")
    code = "from lumptrack.sim import _native; _native.build(quiet=True)"
    builder = subprocess.Popen([sys.executable, "-c", code])
    try:
        for _ in range(1200):
            if pid_file.exists() and pid_file.read_text().strip():
                break
            assert builder.poll() is None, "the build ended early"
            time.sleep(0.05)
        child = int(pid_file.read_text())
        assert list((tmp_path / "cache").glob(".native-build-*"))  # the build's scratch
        builder.send_signal(signal.SIGKILL)
        builder.wait()
    finally:
        builder.kill()
    assert _until(lambda: not _running(child)), f"the compiler's child {child} outlived the builder"
    # the guard removes the scratch folder as it goes
    assert _until(lambda: not list((tmp_path / "cache").glob(".native-build-*")))


def test_the_next_build_removes_a_scratch_folder_left_behind(monkeypatch, tmp_path):
    _fake_compiler(monkeypatch, tmp_path, "exit 1\n")
    left = tmp_path / "cache" / ".native-build-left"
    left.mkdir(parents=True)
    (left / "native-aba.so").write_bytes(b"half")
    with pytest.raises(NativeBuildError):
        _native.build(quiet=True)
    assert not left.exists() and not list((tmp_path / "cache").glob(".native-build-*"))


_WRITES_OUTPUT = (
    'out=""; prev=""; for a in "$@"; do [ "$prev" = -o ] && out="$a"; prev="$a"; done\n'
    'echo built > "$out"\n'
)


def test_a_build_says_what_it_does_and_how_long_it_took(monkeypatch, tmp_path, capsys):
    _fake_compiler(monkeypatch, tmp_path, _WRITES_OUTPUT)
    target = _native.build()
    assert target.read_text().strip() == "built"
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("lumptrack: building the native dynamics against pin ")
    assert "1-10 min on 2 cores" in err[0]
    assert re.fullmatch(r"lumptrack: native dynamics built in \d+ s", err[1]), err


def test_a_build_waiting_on_another_process_says_so(monkeypatch, tmp_path, capsys):
    import fcntl
    import threading

    _fake_compiler(monkeypatch, tmp_path, _WRITES_OUTPUT)
    (tmp_path / "cache").mkdir()
    with open(tmp_path / "cache" / "native-aba.lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # another open file: as another process would
        done = []
        worker = threading.Thread(target=lambda: done.append(_native.build()))
        worker.start()
        worker.join(timeout=1.0)
        assert not done  # it waits for the lock
        fcntl.flock(held, fcntl.LOCK_UN)
    worker.join(timeout=60)
    assert done and done[0].exists()
    err = capsys.readouterr().err
    assert "lumptrack: waiting for another process building the native dynamics" in err


def test_a_first_run_builds_in_the_background_and_does_not_wait(monkeypatch, tmp_path, capsys):
    """auto: a missing library is built by a process of its own; the run goes on at once."""
    gate = tmp_path / "go"  # the fake build waits for it (at most 2 minutes): had the call
    # waited for the build, the library would be there when it returned
    wait = f"i=0; while [ ! -e {gate} ] && [ $i -lt 1200 ]; do sleep 0.1; i=$((i+1)); done\n"
    _fake_compiler(monkeypatch, tmp_path, wait + _WRITES_OUTPUT)
    monkeypatch.setenv("LUMPTRACK_NATIVE", "auto")
    assert _native.library() is None  # not built yet: pin.aba meanwhile
    target, built = _native.cached()
    assert not built  # the call returned while the build waits: it did not wait for it
    err = capsys.readouterr().err
    assert "building it once, in the background" in err and "pin.aba" in err
    assert "being built in the background" in _native.status()
    gate.touch()
    # the background process writes the library and its digest
    if not _until(lambda: _native.cached()[1], timeout=120.0):
        pytest.fail((tmp_path / "cache" / _native.BUILD_LOG).read_text())
    assert target.read_text().strip() == "built"
    log_file = tmp_path / "cache" / _native.BUILD_LOG
    # the process says so once the library is in place, and ends
    assert _until(lambda: "\nbuilt " in log_file.read_text()), log_file.read_text()
    log = log_file.read_text()
    assert "Warning" not in log, log
    # the same process takes it up on its next call (here: a fake file that does not load)
    assert _native.library() is None and "does not load" in _native.status()


def test_a_build_under_way_elsewhere_is_not_started_twice(monkeypatch, tmp_path, capsys):
    import fcntl

    runs = tmp_path / "runs"
    _fake_compiler(monkeypatch, tmp_path, f"echo run >> {runs}\n" + _WRITES_OUTPUT)
    (tmp_path / "cache").mkdir()
    with open(tmp_path / "cache" / "native-aba.lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # as the background build of another run would
        assert _native.library() is None
        time.sleep(0.5)
    assert "being built by another process" in capsys.readouterr().err
    assert not runs.exists()  # nothing was started here
