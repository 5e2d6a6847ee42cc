"""Old call forms kept working for one release, each with a :class:`DeprecationWarning`."""

from __future__ import annotations

import warnings
from typing import Any

from lumptrack.errors import SettingsError


def positional_settings(
    where: str, args: tuple, names: tuple[str, ...], given: dict[str, Any]
) -> dict[str, Any]:
    """Merge settings passed positionally (the old form) into the keyword ones.

    Args:
        where: The callable, for messages (``"RobustTrackingController"``).
        args: The extra positional arguments.
        names: Their names, in the old positional order.
        given: The keyword values (``None`` where not given); updated and returned.
    """
    if not args:
        return given
    if len(args) > len(names):
        raise SettingsError(
            f"{where} takes at most {len(names)} settings positionally "
            f"({', '.join(names)}), got {len(args)}: pass them by name"
        )
    for name, value in zip(names, args, strict=False):
        if given.get(name) is not None:
            raise SettingsError(f"{where}: {name} given both by position and by name")
        given[name] = value
    warnings.warn(
        f"{where}: pass {', '.join(names[: len(args)])} by name "
        f"({', '.join(f'{n}=...' for n in names[: len(args)])}); positional settings "
        "will stop working in the next release",
        DeprecationWarning,
        stacklevel=3,
    )
    return given


def deprecated(message: str, *, stacklevel: int = 3) -> None:
    """Warn that an old call form is deprecated."""
    warnings.warn(message + "; it will stop working in the next release", DeprecationWarning,
                  stacklevel=stacklevel)  # fmt: skip


def missing(where: str, given: dict[str, Any]) -> None:
    """Refuse a call that left required settings out, naming them."""
    absent = [name for name, value in given.items() if value is None]
    if absent:
        raise SettingsError(f"{where} needs {', '.join(f'{n}=...' for n in absent)}")


_UNSET = object()
"""Default of a renamed keyword: tells "not given" from any value."""


def renamed(where: str, old: str, new: str, old_value, new_value, default):
    """The value of a keyword renamed from ``old`` to ``new``; the old name warns.

    Args:
        where: The callable, for messages.
        old: The keyword's old name.
        new: Its new name.
        old_value: What was passed under the old name (``_UNSET`` when nothing).
        new_value: What was passed under the new name (its default, or ``_UNSET``, when
            nothing).
        default: The new name's default.
    """
    if old_value is _UNSET:
        return default if new_value is _UNSET else new_value
    if new_value is not _UNSET and new_value != default:
        raise SettingsError(f"{where}: give {new}=... only ({old}=... is its old name)")
    deprecated(f"{where}({old}=...) is now {where}({new}=...)", stacklevel=4)
    return old_value
