"""The smaller holes: the address-space limit, paths that are not files, leftovers of
killed runs."""

import os
import subprocess
import sys
import textwrap

import pytest

from lumptrack.cli import main as cli_main
from lumptrack.errors import UnknownRobotError
from lumptrack.files import atomic_folder
from lumptrack.model.robots import load_robot
from lumptrack.sim import _memory
from lumptrack.sim.io import write_json


def test_the_memory_check_reads_the_address_space_limit():
    """Under ``ulimit -v`` the room is the limit less what the process maps already."""
    code = textwrap.dedent(
        """
        import resource
        from lumptrack.sim import _memory
        free = _memory.available_memory()
        mapped = int(open("/proc/self/statm").read().split()[0]) * resource.getpagesize()
        limit = mapped + 300 * 2**20
        resource.setrlimit(resource.RLIMIT_AS, (limit, resource.RLIM_INFINITY))
        room = _memory.available_memory()
        print(free, room, limit - mapped)
        try:
            _memory.check_fits(600 * 2**20, "the run", "try a shorter run")
        except Exception as exc:
            print(type(exc).__name__, exc)
        """
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)  # fmt: skip
    assert run.returncode == 0, run.stderr
    first, second = run.stdout.splitlines()[:2]
    free, room, allowed = (int(x) for x in first.split())
    assert room <= allowed < free  # the limit, not the machine's free memory
    assert room > allowed - 50 * 2**20  # less only what was mapped meanwhile
    assert second.startswith("SettingsError") and "is available" in second


def test_no_limit_changes_nothing():
    import resource

    if resource.getrlimit(resource.RLIMIT_AS)[0] == resource.RLIM_INFINITY:
        assert _memory._address_space_room() is None


@pytest.mark.parametrize("path", ["/dev/zero", "folder", "fifo"])
def test_a_robot_path_that_is_not_a_file_gets_its_own_message(path, tmp_path, capsys):
    if path == "folder":
        path = str(tmp_path)
    elif path == "fifo":
        os.mkfifo(tmp_path / "robot.urdf")
        path = str(tmp_path / "robot.urdf")
    with pytest.raises(UnknownRobotError, match="exists but is (a folder|not a regular file)"):
        load_robot(path)
    assert cli_main(["export-c", "--robot", path, "--out", str(tmp_path / "c")]) == 2
    assert "exists but is" in capsys.readouterr().err


def test_a_partial_folder_of_a_killed_run_is_removed_by_the_next(tmp_path):
    out = tmp_path / "paper"
    code = textwrap.dedent(
        f"""
        import os, signal
        from lumptrack.files import atomic_folder
        with atomic_folder({str(out)!r}) as folder:
            (folder / "half.npz").write_bytes(b"half")
            os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    subprocess.run([sys.executable, "-c", code], timeout=300)
    [left] = tmp_path.glob(".paper.*.partial")
    assert (left / "half.npz").exists()
    with atomic_folder(out) as folder:
        write_json(folder / "metrics.json", {"run": 2})
    assert not list(tmp_path.glob(".paper.*.partial"))
    assert (out / "metrics.json").exists()
