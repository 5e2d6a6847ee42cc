"""How much memory is there, and refusing work that cannot fit before it starts."""

from __future__ import annotations

import os
from pathlib import Path

from lumptrack.errors import SettingsError

MEMORY_FRACTION = 0.8
"""Share of the available memory one run or one file read may plan to use."""


def available_memory() -> int | None:
    """Memory available to new allocations [bytes] (``MemAvailable``), or ``None`` if unknown.

    A cgroup limit (containers) and the address-space limit of this process
    (``RLIMIT_AS``, ``ulimit -v``, less what the process already maps) count when lower.
    """
    available = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                available = int(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        pass
    if available is None and hasattr(os, "sysconf"):
        try:
            available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (OSError, ValueError):
            available = None
    for limit_file, usage_file in (
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        (
            "/sys/fs/cgroup/memory/memory.limit_in_bytes",
            "/sys/fs/cgroup/memory/memory.usage_in_bytes",
        ),
    ):
        try:
            limit = Path(limit_file).read_text().strip()
            usage = int(Path(usage_file).read_text().strip())
        except (OSError, ValueError):
            continue
        if limit.isdigit() and int(limit) < 2**60:
            room = max(int(limit) - usage, 0)
            available = room if available is None else min(available, room)
        break
    room = _address_space_room()
    if room is not None:
        available = room if available is None else min(available, room)
    return available


def _address_space_room() -> int | None:
    """``RLIMIT_AS`` less this process's virtual size [bytes], or ``None`` if unlimited."""
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, OSError, ValueError):  # pragma: no cover - not POSIX
        return None
    if soft == resource.RLIM_INFINITY or soft < 0:
        return None
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[0])
        used = pages * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        used = 0
    return max(int(soft) - used, 0)


def format_bytes(n: float) -> str:
    """``n`` bytes as ``"1.5 GiB"``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    raise AssertionError  # pragma: no cover


def check_fits(nbytes: float, what: str, how_to_fix: str, error=SettingsError) -> None:
    """Refuse ``nbytes`` if it exceeds :data:`MEMORY_FRACTION` of the available memory.

    Raises:
        error: With the figure needed and the figure available.
    """
    available = available_memory()
    if available is None:
        return
    if nbytes > MEMORY_FRACTION * available:
        raise error(
            f"{what} needs about {format_bytes(nbytes)} of memory; "
            f"{format_bytes(available)} is available: {how_to_fix}"
        )
