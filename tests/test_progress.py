"""Progress displays: a tqdm bar on a terminal, a few short lines in a log."""

import io
import os
import pty
import select
import subprocess
import sys

import pytest

from lumptrack import _progress
from lumptrack._progress import LOG_STEPS, Progress, status


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_a_log_gets_a_few_short_lines_and_no_carriage_returns(monkeypatch):
    monkeypatch.setattr(_progress, "LOG_QUIET_SECONDS", 0.0)  # a run long enough to report
    log = io.StringIO()
    with Progress("robust", 100, stream=log, counts=False) as bar:
        for i in range(10_001):
            bar.fraction(i / 10_000)
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue()
    assert len(lines) == LOG_STEPS
    assert [line.split()[1] for line in lines] == ["25%", "50%", "75%", "100%"]
    assert all(line.startswith("robust:") and len(line) < 80 for line in lines)


def test_a_short_run_takes_one_line_in_a_log():
    log = io.StringIO()
    with Progress("robust", 100, stream=log, counts=False) as bar:
        for i in range(1001):
            bar.fraction(i / 1000)
    (line,) = log.getvalue().splitlines()
    assert line.startswith("robust: 100%")


@pytest.mark.parametrize("where", ["log", "terminal"])
@pytest.mark.parametrize("switch", ["env", "quiet"])
def test_tqdm_disable_and_quiet_silence_progress_and_status(monkeypatch, where, switch):
    stream = io.StringIO() if where == "log" else _Terminal()
    if switch == "env":
        monkeypatch.setenv("TQDM_DISABLE", "1")
    with _progress.quiet(switch == "quiet"):
        with Progress("robust", 100, stream=stream, counts=False) as bar:
            for i in range(101):
                bar.fraction(i / 100)
        with status("writing figures", stream=stream):
            pass
        with Progress("λ", 100, stream=stream, counts=False) as bar:
            bar.fraction(0.3)  # stopped: says nothing either
    assert stream.getvalue() == ""
    monkeypatch.setenv("TQDM_DISABLE", "0")  # tqdm's "off" spellings keep it on
    with status("writing figures", stream=stream):
        pass
    assert stream.getvalue().startswith("writing figures ...")


def test_a_stopped_run_says_so_in_a_log():
    log = io.StringIO()
    with Progress("λ = 16000", 100, stream=log, counts=False) as bar:
        bar.fraction(0.3)
    assert log.getvalue().splitlines()[-1].endswith("stopped]")


def test_a_terminal_gets_a_tqdm_bar_redrawn_in_place():
    term = _Terminal()
    with Progress("sweep", 8, stream=term, unit="case") as bar:
        for i in range(1, 9):
            bar.update_to(i, postfix="1 failed" if i > 4 else "")
    text = term.getvalue()
    assert "\r" in text and "|" in text and "8/8" in text and "1 failed" in text
    assert "<00:00" in text  # time remaining


def test_status_says_what_and_how_long():
    log = io.StringIO()
    with status("writing figures", stream=log):
        pass
    first, second = log.getvalue().splitlines()
    assert first == "writing figures ..." and second.startswith("writing figures: done in ")


PAPER = [sys.executable, "-m", "lumptrack", "paper", "--duration", "0.3", "--no-lambda-study"]


@pytest.mark.slow
def test_paper_into_a_log_writes_only_short_lines(tmp_path):
    log = tmp_path / "log"
    with open(log, "w") as stderr:
        subprocess.run(
            [*PAPER, "--out", str(tmp_path / "out")], stdout=subprocess.DEVNULL, stderr=stderr,
            check=True, timeout=300,
        )  # fmt: skip
    text = log.read_text()
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= 200
    assert "\r" not in text
    for step in ("compiled kernels", "robust: 100%", "robust_payload: 100%", "figures", "snapshot"):
        assert any(step in line for line in lines), step
    assert sum("done in" in line for line in lines) == 4
    # a few lines per run: these 0.3 s runs take one each (5 runs, 4 steps of two lines)
    assert len(lines) <= 16, text


@pytest.mark.slow
def test_paper_on_a_terminal_draws_progress_bars(tmp_path):
    primary, secondary = pty.openpty()
    process = subprocess.Popen(
        [*PAPER, "--payload", "0", "--out", str(tmp_path / "out")],
        stdout=subprocess.DEVNULL, stderr=secondary, stdin=subprocess.DEVNULL,
        env={**os.environ, "COLUMNS": "100"},
    )  # fmt: skip
    os.close(secondary)
    chunks = []
    while True:
        ready, _, _ = select.select([primary], [], [], 300)
        if not ready:
            break
        try:
            data = os.read(primary, 65536)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(primary)
    assert process.wait(timeout=60) == 0
    text = b"".join(chunks).decode(errors="replace")
    assert "\r" in text and "%|" in text  # tqdm's bar, redrawn in place
    for name in ("robust", "perfect", "no_eta", "computed_torque"):
        assert f"{name}: 100%|" in text, name
