"""Signals end every command cleanly, and no meshcat server outlives its parent.

``lumptrack snapshot`` is stalled while its server is up (its scene builder replaced by a
sleep), then signalled: SIGTERM, SIGHUP and SIGINT must end it with one line and the
documented exit code, SIGKILL with nothing to say; in every case the server process must
be gone and its listening sockets closed. Each of the two ties of a server to its parent
(the parent-death signal and the watchdog pipe) is then tested alone.
"""

import contextlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from lumptrack.model.robots import load_robot
from lumptrack.sim.simulate import SimulationResult
from lumptrack.viz._processes import processes_with_env
from lumptrack.viz.meshcat import OWNER_ENV

STALLED_SNAPSHOT = textwrap.dedent(
    """
    import signal, sys, time
    signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal
    import lumptrack.viz.meshcat as m
    def stalled(*args, **kwargs):
        print("server up", flush=True)
        for _ in range(1200):  # short sleeps: a signal taken by another thread (OpenBLAS's
            time.sleep(0.1)    # workers) does not wake a long sleep; its handler runs next
    m.build_scene = stalled
    from lumptrack.cli import main
    sys.exit(main(["snapshot", sys.argv[1], "--out", sys.argv[2]]))
    """
)

LONE_SERVER = textwrap.dedent(
    """
    import sys, time
    from lumptrack.viz.meshcat import MeshcatServer
    server = MeshcatServer(lifetime=tuple(sys.argv[1].split(","))).start()
    print(server.pid, flush=True)
    time.sleep(120)
    """
)


@pytest.fixture(scope="module")
def result_file(tmp_path_factory):
    robot = load_robot("rr")
    n, nv = 10, robot.nv
    q = np.tile(robot.home(), (n, 1))
    z = np.zeros((n, nv))
    result = SimulationResult(
        t=np.arange(n) * 1e-3, q=q, v=z, q_ref=q, v_ref=z, a_ref=z, tau=z, tau_command=z,
        v_hat=z, eta_hat=z, eta=z, qdd=z, friction=z, disturbance=z, y=q, Ts=1e-3,
        robot="rr", controller="none", joint_names=robot.joint_names,
    )  # fmt: skip
    return result.save(tmp_path_factory.mktemp("signals") / "r.npz")


def _listening_inodes(pid: int) -> set[str]:
    """Socket inodes of ``pid`` that are listening TCP sockets."""
    try:
        links = [os.readlink(f"/proc/{pid}/fd/{fd}") for fd in os.listdir(f"/proc/{pid}/fd")]
    except OSError:
        return set()
    sockets = {link[8:-1] for link in links if link.startswith("socket:[")}
    return sockets & _listening()


def _listening() -> set[str]:
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A":  # LISTEN
                found.add(fields[9])
    return found


def _server_of(owner: int, timeout: float = 30.0) -> tuple[int, set[str]]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pids = processes_with_env(OWNER_ENV, str(owner))
        if pids:
            inodes = _listening_inodes(pids[0])
            if len(inodes) >= 2:
                return pids[0], inodes
        time.sleep(0.05)
    raise AssertionError("no meshcat server came up")


def _gone(pid: int, inodes: set[str], timeout: float = 15.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        alive = Path(f"/proc/{pid}").exists() and _state(pid) != "Z"
        if not alive and not (inodes & _listening()):
            return True
        time.sleep(0.05)
    return False


def _state(pid: int) -> str:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return "gone"
    return stat[stat.rindex(")") + 2 :].split()[0]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(10)
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()


@pytest.mark.parametrize(
    ("sig", "code"),
    [(signal.SIGTERM, 143), (signal.SIGHUP, 129), (signal.SIGINT, 130), (signal.SIGKILL, None)],
)
def test_signalled_snapshot_leaves_no_server_and_no_port(result_file, tmp_path, sig, code):
    out = tmp_path / "r.html"
    proc = subprocess.Popen(
        [sys.executable, "-c", STALLED_SNAPSHOT, str(result_file), str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        assert proc.stdout.readline().strip() == "server up"
        server, inodes = _server_of(proc.pid)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=30)
        assert _gone(server, inodes), f"server {server} or its ports survived {sig.name}"
    finally:
        _stop(proc)
    if code is None:
        assert proc.returncode == -signal.SIGKILL
    else:
        assert proc.returncode == code
        assert "Traceback" not in err
        assert err.strip().splitlines()[-1] == (
            f"lumptrack: stopped by {sig.name}; partial outputs were removed"
        )
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == []


@pytest.mark.parametrize("tie", ["pdeathsig", "pipe"])
def test_each_tie_alone_ends_the_server_when_its_parent_is_killed(tie):
    proc = subprocess.Popen(
        [sys.executable, "-c", LONE_SERVER, tie],
        stdout=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        pid = int(proc.stdout.readline())
        server, inodes = _server_of(proc.pid)
        assert server == pid
        proc.kill()
        proc.wait(10)
        assert _gone(server, inodes), f"server {server} survived its parent's SIGKILL ({tie})"
    finally:
        _stop(proc)


def test_server_listens_on_loopback_only():
    from lumptrack.viz.meshcat import MeshcatServer

    with MeshcatServer() as server:
        inodes = _listening_inodes(server.pid)
        addresses = set()
        for table in ("/proc/net/tcp", "/proc/net/tcp6"):
            for line in Path(table).read_text().splitlines()[1:]:
                fields = line.split()
                if fields[9] in inodes:
                    addresses.add(fields[1].split(":")[0])
        assert len(inodes) == 2
        assert addresses == {"0100007F"}, addresses  # 127.0.0.1, nothing on 0.0.0.0 or ::
        assert server.zmq_url.startswith("tcp://127.0.0.1:")
        assert server.web_url.startswith("http://127.0.0.1:")


UNTIED_SERVER = textwrap.dedent(
    """
    import os, subprocess, sys, time
    server = subprocess.Popen(
        [sys.executable, "-m", "lumptrack.viz._meshcat_server"], stdout=subprocess.PIPE,
        env=dict(os.environ, LUMPTRACK_MESHCAT_OWNER=str(os.getpid())), start_new_session=True,
    )
    print(server.pid, flush=True)
    time.sleep(120)
    """
)


def test_control_an_untied_server_does_survive_so_the_checks_above_can_fail():
    proc = subprocess.Popen(
        [sys.executable, "-c", UNTIED_SERVER], stdout=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    server = None
    try:
        server = int(proc.stdout.readline())
        _, inodes = _server_of(proc.pid)
        proc.kill()
        proc.wait(10)
        assert not _gone(server, inodes, timeout=1.0)
    finally:
        _stop(proc)
        if server is not None:
            os.killpg(server, signal.SIGKILL)  # its own group: the orphan we made
            assert _gone(server, set())


STALLED_PAPER = textwrap.dedent(
    """
    import signal, sys, time
    signal.signal(signal.SIGINT, signal.default_int_handler)
    import lumptrack.plot.paper as plots
    def stalled(results, points, folder):  # metrics.json and the npz files are written
        print("writing", sorted(p.name for p in folder.iterdir()), flush=True)
        for _ in range(1200):  # short sleeps, as in STALLED_SNAPSHOT
            time.sleep(0.1)
    plots.save_paper_figures = stalled
    from lumptrack.cli import main
    sys.exit(main(["paper", "--duration", "0.05", "--no-lambda-study", "--payload", "0",
                   "--out", sys.argv[1]]))
    """
)


@pytest.mark.parametrize("previous", [False, True])
def test_sigterm_while_paper_writes_leaves_the_previous_folder_or_none(tmp_path, previous):
    from lumptrack.files import FOLDER_MARKER

    out = tmp_path / "results"
    if previous:  # a complete earlier run
        out.mkdir()
        (out / FOLDER_MARKER).write_text("")
        (out / "metrics.json").write_text("the previous run")
    proc = subprocess.Popen(
        [sys.executable, "-c", STALLED_PAPER, str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )  # fmt: skip
    try:
        line = proc.stdout.readline()
        assert line.startswith("writing") and "metrics.json" in line and ".npz" in line, line
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        _stop(proc)
    assert proc.returncode == 143 and "Traceback" not in err
    left = sorted(p.name for p in tmp_path.iterdir())
    if previous:
        assert left == ["results"]
        assert (out / "metrics.json").read_text() == "the previous run"
        assert sorted(p.name for p in out.iterdir()) == [FOLDER_MARKER, "metrics.json"]
    else:
        assert left == []  # no metrics.json without its npz files, no hidden partial folder


KILLED_IN_START_UP = textwrap.dedent(
    """
    import os, signal, subprocess, sys
    from lumptrack.viz import meshcat
    from lumptrack.viz._meshcat_server import BOOTSTRAP
    IMPORTS = "import importlib.util"  # the first import after the ties: the server file
    assert IMPORTS in BOOTSTRAP, "the bootstrap no longer imports the server this way"
    NEVER = "import time; time.sleep(600)"
    real = subprocess.Popen
    def popen(command, *args, **kwargs):  # the server is starting: the parent dies now
        assert BOOTSTRAP in command, command
        # the server's imports never end: only a tie set before them can end it
        command = [NEVER.join(c.split(IMPORTS)) if c == BOOTSTRAP else c for c in command]
        server = real(command, *args, **kwargs)
        print(server.pid, flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    meshcat.subprocess.Popen = popen
    meshcat.MeshcatServer(lifetime=tuple(sys.argv[1].split(","))).start()
    """
)


@pytest.mark.parametrize("tie", ["pdeathsig", "pipe", "pdeathsig,pipe"])
def test_a_server_whose_parent_dies_during_its_start_up_ends_before_its_imports(tie):
    """The ties are set before the server imports anything (which takes seconds).

    The server's imports are made to never end (the bootstrap's import of the server becomes
    a long sleep): it ends only if a tie was set before them, whatever the machine's load.
    """
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED_IN_START_UP, tie], stdout=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    server = None
    try:
        server = int(proc.stdout.readline())
        proc.wait(30)
        died = time.monotonic()
        assert _gone(server, set(), timeout=30.0), f"server {server} outlived its parent"
        outlived = time.monotonic() - died
        print(f"the server outlived its parent by {outlived:.2f} s ({tie})")
    finally:
        _stop(proc)
        if server is not None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(server, signal.SIGKILL)
