"""Renamed keywords kept working for one release, each with a :class:`DeprecationWarning`.

Old call forms that are more than a rename (settings by position, the law's settings
unpacked, a redundant ``Ts``) are in the deprecation table, ``lumptrack._deprecations``.
"""

from __future__ import annotations

import warnings

from lumptrack.errors import SettingsError


def deprecated(message: str, *, stacklevel: int = 3) -> None:
    """Warn that an old call form is deprecated."""
    warnings.warn(message + "; it will stop working in the next release", DeprecationWarning,
                  stacklevel=stacklevel)  # fmt: skip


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
