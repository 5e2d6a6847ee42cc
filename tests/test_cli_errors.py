"""The command line under hostile use: outputs checked first, one-line errors, exit codes.

No user error (bad paths, permissions, a full disk, bad options) may print a Python
traceback: every call below goes through ``main`` in this process, so an exception that
escaped would fail the test, and the message must be one line.
"""

import errno
import os
import stat
from pathlib import Path

import numpy as np
import pytest

import lumptrack.files as files_module
from lumptrack.cli import EXIT_FAILURE, EXIT_USAGE, main
from lumptrack.errors import OutputPathError
from lumptrack.files import FOLDER_MARKER, atomic_folder, atomic_write, check_output_file
from lumptrack.model.robots import load_robot
from lumptrack.sim.simulate import SimulationResult


@pytest.fixture(scope="module")
def result_file(tmp_path_factory):
    """A small genuine rr result (20 samples), saved."""
    robot = load_robot("rr")
    n, nv = 20, robot.nv
    t = np.arange(n) * 1e-3
    q = np.tile(robot.home(), (n, 1))
    zeros = np.zeros((n, nv))
    result = SimulationResult(
        t=t, q=q, v=zeros, q_ref=q, v_ref=zeros, a_ref=zeros, tau=zeros, tau_command=zeros,
        v_hat=zeros, eta_hat=zeros, eta=zeros, qdd=zeros, friction=zeros, disturbance=zeros,
        y=q, Ts=1e-3, robot="rr", controller="none", joint_names=robot.joint_names,
    )  # fmt: skip
    return result.save(tmp_path_factory.mktemp("cli") / "r.npz")


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.startswith("lumptrack: error")]
    return code, lines


def test_snapshot_onto_its_own_input_is_refused_and_the_input_kept(capsys, result_file):
    before = result_file.read_bytes()
    code, lines = run_cli(capsys, "snapshot", result_file, "--out", result_file)
    assert code == EXIT_USAGE and "is the input file" in lines[0]
    assert result_file.read_bytes() == before
    alias = result_file.parent / "." / result_file.name  # the same file by another spelling
    code, lines = run_cli(capsys, "snapshot", result_file, "--out", alias)
    assert code == EXIT_USAGE and "is the input file" in lines[0]


def test_snapshot_never_replaces_a_device_node(capsys, result_file):
    code, lines = run_cli(capsys, "snapshot", result_file, "--out", "/dev/full")
    assert code == EXIT_USAGE and "not a regular file" in lines[0]
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)
    with pytest.raises(OutputPathError, match="not a regular file"):
        with atomic_write("/dev/null", "w") as file:  # the library refuses it too
            file.write("x")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


@pytest.mark.parametrize("case", ["folder", "under_a_file"])
def test_bad_output_paths_are_one_line_usage_errors(capsys, result_file, tmp_path, case):
    (tmp_path / "plain").write_text("x")
    out = {"folder": tmp_path, "under_a_file": tmp_path / "plain" / "r.html"}[case]
    code, lines = run_cli(capsys, "snapshot", result_file, "--out", out)
    assert code == EXIT_USAGE and len(lines) == 1
    assert {"folder": "is a folder", "under_a_file": "which is a file"}[case] in lines[0]


def test_permission_denied_is_a_one_line_error_naming_the_path(
    capsys, result_file, tmp_path, monkeypatch
):
    # we run as root, who may write anywhere: deny at the system call the check makes
    def denied(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", str(kwargs.get("dir")))

    monkeypatch.setattr(files_module.tempfile, "mkstemp", denied)
    code, lines = run_cli(capsys, "snapshot", result_file, "--out", tmp_path / "x.html")
    assert code == EXIT_USAGE
    assert "cannot write in" in lines[0] and "Permission denied" in lines[0]
    assert str(tmp_path) in lines[0]


def test_read_only_folder_is_refused_before_any_work(tmp_path):
    if os.geteuid() == 0:  # root ignores mode bits; a read-only mount is needed
        ro = Path("/proc/sys")  # read-only for writes of new files, even for root
        with pytest.raises(OutputPathError, match="cannot write in"):
            check_output_file(ro / "lumptrack-probe.html")
    else:
        folder = tmp_path / "ro"
        folder.mkdir(mode=0o500)
        with pytest.raises(OutputPathError, match="cannot write in"):
            check_output_file(folder / "x.html")


def test_a_full_disk_is_a_one_line_failure_and_leaves_no_temporary_file(
    capsys, result_file, tmp_path, monkeypatch
):
    out = tmp_path / "r.html"
    out.write_text("the previous snapshot")
    import lumptrack.viz.meshcat as meshcat_module

    monkeypatch.setattr(meshcat_module, "snapshot_html", lambda *a, **k: "<html>" * 1000)

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(files_module.os, "fsync", full)
    code, lines = run_cli(capsys, "snapshot", result_file, "--out", out)
    assert code == EXIT_FAILURE and len(lines) == 1
    assert "No space left on device" in lines[0] and str(out) in lines[0]
    assert out.read_text() == "the previous snapshot"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.html"]


def test_paper_checks_its_folder_before_any_simulation(capsys, tmp_path, monkeypatch):
    import lumptrack.studies.paper as paper_module

    def no_work(*args, **kwargs):
        raise AssertionError("the simulations ran before the output was checked")

    monkeypatch.setattr(paper_module, "reproduce", no_work)
    (tmp_path / "file").write_text("x")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    for out, message in [
        (tmp_path / "file", "not a folder"),
        (tmp_path / "file" / "sub", "which is a file"),
        (mine, "holds files lumptrack did not write"),
    ]:
        code, lines = run_cli(capsys, "paper", "--out", out)
        assert code == EXIT_USAGE and message in lines[0], lines
    assert (mine / "thesis.tex").read_text() == "precious"


def test_results_folder_holds_one_complete_run_or_the_previous_one(tmp_path):
    out = tmp_path / "results"
    with atomic_folder(out) as folder:
        (folder / "metrics.json").write_text("run 1")
        (folder / "a.npz").write_text("run 1")
    assert (out / "metrics.json").read_text() == "run 1"

    class Stop(BaseException):
        pass

    with pytest.raises(Stop):  # a run interrupted halfway (SIGTERM, a full disk)
        with atomic_folder(out) as folder:
            (folder / "metrics.json").write_text("run 2")
            raise Stop
    assert sorted(p.name for p in out.iterdir()) == [FOLDER_MARKER, "a.npz", "metrics.json"]
    assert (out / "metrics.json").read_text() == "run 1"
    with atomic_folder(out) as folder:
        (folder / "metrics.json").write_text("run 3")
    assert sorted(p.name for p in out.iterdir()) == [FOLDER_MARKER, "metrics.json"]
    assert [p.name for p in tmp_path.iterdir()] == ["results"]  # no partial, lock, or .tmp


def test_two_runs_into_one_folder_the_second_is_refused(tmp_path):
    out = tmp_path / "results"
    with atomic_folder(out) as folder:
        (folder / "metrics.json").write_text("first")
        with pytest.raises(OutputPathError, match="being written by another lumptrack run"):
            with atomic_folder(out):
                pass
    assert (out / "metrics.json").read_text() == "first"


@pytest.mark.parametrize(
    "argv",
    [
        ["demo", "--duration", "abc"],
        ["demo", "--bogus"],
        ["paper", "--friction", "wet"],
        ["snapshot"],
    ],
)
def test_bad_options_exit_2_with_usage_not_a_traceback(capsys, argv):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == EXIT_USAGE
    err = capsys.readouterr().err
    assert "Traceback" not in err and "error:" in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["demo", "--duration", "nan"], "duration"),
        (["demo", "--robot", "no-such-robot", "--duration", "0.01"], "no-such-robot"),
        (["demo", "--Ts", "-1"], "Ts"),
        (["snapshot", "/nonexistent/r.npz", "--out", "/tmp/never.html"], "does not exist"),
    ],
)
def test_bad_values_are_one_line_usage_errors(capsys, argv, message):
    code, lines = run_cli(capsys, *argv)
    assert code == EXIT_USAGE and len(lines) == 1 and message in lines[0]


def test_corrupt_and_foreign_result_files(capsys, result_file, tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"PK\x03\x04 not a zip at all")
    code, lines = run_cli(capsys, "snapshot", junk, "--out", tmp_path / "j.html")
    assert code == EXIT_USAGE and "corrupt" in lines[0]
    code, lines = run_cli(capsys, "snapshot", result_file, "--robot", "ur5",
                          "--out", tmp_path / "u.html")  # fmt: skip
    # the wrong robot for the result is a misuse, named with both sets of joints
    assert code == EXIT_USAGE and "does not match the result" in lines[0] and "'ur5'" in lines[0]


def test_help_documents_the_exit_codes(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--help"])
    assert stop.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    for text in ("0 success", "1 the work failed", "2 misuse", "143 SIGTERM"):
        assert text in out


def test_write_snapshot_refuses_to_overwrite_its_input_before_rendering(result_file):
    from lumptrack.viz import write_snapshot

    before = result_file.read_bytes()
    with pytest.raises(OutputPathError, match="is the input file"):
        write_snapshot(result_file, result_file)
    assert result_file.read_bytes() == before


def test_demo_and_plot_outputs_are_checked_before_any_work(capsys, result_file, tmp_path):
    (tmp_path / "plain").write_text("x")
    code, lines = run_cli(capsys, "demo", "--duration", "0.01", "--out", "/dev/full")
    assert code == EXIT_USAGE and "not a regular file" in lines[0]
    code, lines = run_cli(capsys, "plot", result_file, "--out", tmp_path / "plain")
    assert code == EXIT_USAGE and "not a folder" in lines[0]
    code, lines = run_cli(capsys, "plot", result_file, "--out", tmp_path / "plain" / "figs")
    assert code == EXIT_USAGE and "which is a file" in lines[0]


def test_symlinked_outputs_are_written_through_and_the_links_kept(tmp_path):
    real = tmp_path / "real.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    with atomic_write(link, "w") as file:
        file.write("new")
    assert link.is_symlink() and real.read_text() == "new"
    folder = tmp_path / "runs"
    with atomic_folder(folder) as tmp:
        (tmp / "a").write_text("1")
    alias = tmp_path / "latest"
    alias.symlink_to(folder)
    with atomic_folder(alias) as tmp:
        (tmp / "a").write_text("2")
    assert alias.is_symlink() and (folder / "a").read_text() == "2"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latest", "link.json", "real.json",
                                                          "runs"]  # fmt: skip
