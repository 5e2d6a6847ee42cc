"""Child processes in their own process group, ended as a whole and verified gone."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from pathlib import Path

from lumptrack.errors import VisualizationError


def group_members(pgid: int) -> list[int]:
    """Pids of the live (not zombie) processes of the process group ``pgid``."""
    proc = Path("/proc")
    if not proc.is_dir():  # pragma: no cover - not Linux: zombies count as alive
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return []
        return [pgid]
    members = []
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:  # ended meanwhile
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "
        state, group = fields[0], int(fields[2])
        if group == pgid and state != "Z":
            members.append(int(entry.name))
    return members


def processes_with_env(name: str, value: str) -> list[int]:
    """Pids of this user's live processes whose environment holds ``name=value``."""
    wanted = f"{name}={value}".encode()
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            environ = (entry / "environ").read_bytes().split(b"\0")
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if wanted in environ and state != "Z":
            found.append(int(entry.name))
    return found


def kill_process_group(proc: subprocess.Popen, *, grace: float = 5.0) -> None:
    """End every process of ``proc``'s group and verify that none is left.

    SIGTERM to the leader first (Chromium then ends and reaps its helpers, leaving no
    zombies), then SIGTERM and SIGKILL to the whole group, ``grace`` seconds apart.

    ``proc`` must have been started with ``start_new_session=True`` (its pid is the
    group id).

    Raises:
        VisualizationError: A process of the group survives SIGKILL.
    """
    pgid = proc.pid
    steps = (
        (proc.terminate, grace),  # the leader first: it ends and reaps its own children
        (lambda: os.killpg(pgid, signal.SIGTERM), grace),
        (lambda: os.killpg(pgid, signal.SIGKILL), grace),
    )
    for send, wait in steps:
        with contextlib.suppress(ProcessLookupError):
            send()
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=0.05)  # reap our child; orphans are reaped by init
            if proc.poll() is not None and not group_members(pgid):
                return
    raise VisualizationError(f"processes of group {pgid} survive SIGKILL")
