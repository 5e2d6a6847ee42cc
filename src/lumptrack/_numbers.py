"""Numbers from the user: real, or refused by name (never a bool, a string or a complex).

``float(True)`` is 1.0, ``float("1e-3")`` is 0.001 and ``np.asarray(1 + 2j, dtype=float)``
drops the imaginary part with only a warning: each would run a simulation on a number
the user did not mean. These helpers refuse them with the setting's name.
"""

from __future__ import annotations

import numbers

import numpy as np

from lumptrack.errors import SettingsError


def _refuse(value, name: str, what: str):
    raise SettingsError(
        f"{name} must be a real number, got {what} {value!r}"
        + ("; True/False are not numbers" if what == "boolean" else "")
    )


def real_number(value, name: str) -> float:
    """``value`` as a float; a bool, string, complex or non-number is refused by ``name``."""
    if isinstance(value, bool | np.bool_):
        _refuse(value, name, "boolean")
    if isinstance(value, str | bytes):
        _refuse(value, name, "string")
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return real_number(value[()], name)
    if isinstance(value, complex | np.complexfloating):
        _refuse(value, name, "complex number")
    if not isinstance(value, numbers.Real):
        try:
            return real_number(value.__float__(), name)  # e.g. a 0-d tensor
        except (AttributeError, TypeError, ValueError):
            _refuse(value, name, type(value).__name__)
    return float(value)


def real_array(value, name: str) -> np.ndarray:
    """``value`` as a float array; booleans, strings and complex entries are refused."""
    if isinstance(value, str | bytes):
        _refuse(value, name, "string")
    try:
        array = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise SettingsError(f"{name} must be real numbers, got {value!r} ({exc})") from None
    kind = array.dtype.kind
    if kind == "b":
        _refuse(value, name, "boolean array")
    if kind in "USa":
        _refuse(value, name, "array of strings")
    if kind == "c":
        _refuse(value, name, "complex array")
    if kind == "O":
        for item in array.reshape(-1):
            real_number(item, name)
    try:
        return np.asarray(array, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SettingsError(f"{name} must be real numbers, got {value!r} ({exc})") from None
