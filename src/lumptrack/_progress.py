"""Progress displays (tqdm) that suit where the output goes.

- On a terminal: a tqdm bar, redrawn in place, with the time elapsed and remaining.
- In a Jupyter notebook: tqdm's widget when ``ipywidgets`` is installed, otherwise the
  text bar (the notebook renders its carriage returns in place).
- Anywhere else (a file, a pipe, a CI log): no redrawing at all, but plain lines in
  tqdm's format: one when the display ends, and the quarters before it only for a
  display that has lasted :data:`LOG_QUIET_SECONDS` (a long run says it is alive, a
  short one takes one line).
- ``TQDM_DISABLE`` set to anything but ``""``, ``0`` or ``false`` (tqdm's own switch), or
  :func:`quiet` (``lumptrack -q``): nothing at all, on a terminal or not.

:func:`status` does the same for a step that has no fraction (compiling, writing files):
one line saying what is being done, then how long it took.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import time
from collections.abc import Iterator
from typing import IO

from tqdm import tqdm as _std_tqdm

LOG_STEPS = 4
"""Lines a progress display writes when the output is not a terminal (plus the last one)."""

LOG_QUIET_SECONDS = 2.0
"""A display shorter than this [s] writes only its last line when the output is a log."""

_QUIET = [False]


def disabled() -> bool:
    """Whether progress and status lines are switched off (``TQDM_DISABLE`` or :func:`quiet`)."""
    flag = os.environ.get("TQDM_DISABLE", "").strip().lower()
    return _QUIET[0] or flag not in ("", "0", "false")


@contextlib.contextmanager
def quiet(on: bool = True) -> Iterator[None]:
    """Switch every progress display and status line off (or on) within the block."""
    before, _QUIET[0] = _QUIET[0], on
    try:
        yield
    finally:
        _QUIET[0] = before


_BAR = "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}{postfix}]"
_LINE = "{desc}: {percentage:3.0f}% {n_fmt}/{total_fmt} [{elapsed}<{remaining}{postfix}]"
_BAR_FRACTION = "{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}{postfix}]"
_LINE_FRACTION = "{desc}: {percentage:3.0f}% [{elapsed}<{remaining}{postfix}]"


def _in_notebook(stream: IO) -> bool:
    return type(stream).__module__.split(".")[0] == "ipykernel"


def is_terminal(stream: IO) -> bool:
    """Whether ``stream`` redraws in place: a terminal or a notebook."""
    if _in_notebook(stream):
        return True
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def _width(stream: IO) -> dict:
    """Size arguments of tqdm: follow the terminal, or 100 × 24 if it reports no size.

    A fresh pseudo-terminal reports 0 × 0, where tqdm would draw nothing.
    """
    try:
        size = os.get_terminal_size(stream.fileno())
        if size.columns > 0 and size.lines > 0:
            return {"dynamic_ncols": True}
    except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
        pass
    return {"ncols": 100, "nrows": 24}


class Progress:
    """A progress display of ``total`` steps on ``stream`` (default ``sys.stderr``).

    Args:
        label: What is running (shown in front of the bar).
        total: Number of steps (a run's progress given as a fraction uses ``total=100``
            through :meth:`fraction`).
        stream: Where to write; default the current ``sys.stderr``.
        unit: Name of one step.
        counts: Show ``done/total`` (off for a run reported as a fraction).
    """

    def __init__(
        self,
        label: str,
        total: int,
        *,
        stream: IO | None = None,
        unit: str = "it",
        counts: bool = True,
    ):
        self.label, self.total = label, int(total)
        self._line = _LINE if counts else _LINE_FRACTION
        self.stream = sys.stderr if stream is None else stream
        self.n = 0
        self.postfix = ""
        self._start = time.monotonic()
        self._logged = 0  # log lines written so far (not a terminal)
        self._closed = False
        self._bar = None
        self._off = disabled()
        if not self._off and is_terminal(self.stream):
            cls = _std_tqdm
            if _in_notebook(self.stream):
                with contextlib.suppress(ImportError):
                    import ipywidgets  # noqa: F401
                    from tqdm.notebook import tqdm as cls
            self._bar = cls(
                total=self.total, desc=label, file=self.stream, unit=unit, leave=True,
                bar_format=_BAR if counts else _BAR_FRACTION, mininterval=0.1,
                **_width(self.stream),
            )  # fmt: skip

    def update_to(self, n: int, *, postfix: str = "") -> None:
        """Set the steps done to ``n`` (clipped to ``total``) and an optional note."""
        n = max(self.n, min(int(n), self.total))
        note = postfix
        if self._off:
            pass
        elif self._bar is not None:
            if note != self.postfix:
                self._bar.set_postfix_str(note, refresh=False)
            self._bar.update(n - self.n)
        else:
            step = self.total / LOG_STEPS
            due = self.total > 0 and int(n / step) > self._logged
            if due and time.monotonic() - self._start < LOG_QUIET_SECONDS and n < self.total:
                due = False  # a short display: its last line says it all
            if due or (n == self.total and self._logged <= LOG_STEPS):
                self._logged = LOG_STEPS + 1 if n == self.total else int(n / step)
                self._write_line(n, note)
        self.n, self.postfix = n, note

    def fraction(self, fraction: float) -> None:
        """Report progress as a fraction 0–1 of ``total``."""
        self.update_to(round(fraction * self.total))

    def _write_line(self, n: int, note: str) -> None:
        line = _std_tqdm.format_meter(
            n, self.total, time.monotonic() - self._start, prefix=self.label,
            bar_format=self._line, postfix=note or None,
        )  # fmt: skip
        self.stream.write(line + "\n")
        self.stream.flush()

    def close(self, *, stopped: bool = False) -> None:
        """End the display; ``stopped`` marks a run that ended before its total."""
        if self._closed:
            return
        self._closed = True
        if self._off:
            return
        if self._bar is not None:
            if stopped:
                self._bar.set_postfix_str("stopped", refresh=False)
            self._bar.close()
        elif stopped:
            self._write_line(self.n, "stopped")

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(stopped=exc_type is not None or self.n < self.total)


@contextlib.contextmanager
def status(message: str, *, stream: IO | None = None) -> Iterator[None]:
    """Say what a step without a fraction is doing, then how long it took (one line each)."""
    if disabled():
        yield
        return
    stream = sys.stderr if stream is None else stream
    stream.write(f"{message} ...\n")
    stream.flush()
    start = time.monotonic()
    yield
    stream.write(f"{message}: done in {time.monotonic() - start:.1f} s\n")
    stream.flush()
