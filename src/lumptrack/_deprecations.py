"""The deprecation table: every old call form kept working for one release, in one place.

Each entry of :data:`OLD_FORMS` names an old way to call something and what to write
instead; :func:`warn` emits the :class:`DeprecationWarning` with both. The helpers below
translate the two kinds of old call that are not mere renames:

- :func:`positional_kept`: settings once passed by position, now keyword-only. The
  decorated function's own signature is the real, keyword-only one; the decorator maps
  the old extra positional arguments onto their names (``"positional"``).
- :func:`law_settings_kept` (in :mod:`lumptrack.control.old_forms`, which needs the
  settings class): the robust law's settings passed unpacked (``A_e, lam, K1, K2, Ts,
  kappa=, hold=``) where one :class:`~lumptrack.control.controllers.RobustLawSettings`
  is now the input (``"unpacked-law"``).

A new old form is one row here and, when it needs translating, one helper; its test is
in ``tests/test_deprecations.py``, which walks the table.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass

from lumptrack.errors import SettingsError


@dataclass(frozen=True)
class OldForm:
    """One deprecated call form.

    Attributes:
        old: What the caller wrote (a template with ``{...}`` fields).
        new: What to write instead (same fields).
    """

    old: str
    new: str


OLD_FORMS: dict[str, OldForm] = {
    "positional": OldForm(
        old="{where}(...) with {given} by position",
        new="{where}(..., {keywords}), passing them by name",
    ),
    "unpacked-law": OldForm(
        old="{where}({old}) with the law's settings unpacked",
        new="{where}({new}) with settings = RobustLawSettings(A_e=..., "
        "estimator_gains=EstimatorGains(lam, kappa), tracking_gains=TrackingGains(K1, K2), "
        "Ts=..., hold=...) (or tune(...).settings, controller.settings)",
    ),
    "simulate-Ts": OldForm(
        old="{where}(..., Ts=...) with a controller that has its own period",
        new="{where}(...) without Ts: the run uses the controller's Ts",
    ),
    "scenario-type": OldForm(
        old="{old}",
        new="lumptrack.studies.scenarios.Scenario (one scenario type for every experiment)",
    ),
    "scenario-fields": OldForm(
        old="{where}(A_e=..., estimator_gains=..., tracking_gains=..., Ts=...)",
        new="{where}(settings=RobustLawSettings(...))",
    ),
}
"""Every deprecated call form: its key, the old form and what to write instead."""


def message(key: str, **fields) -> str:
    """The warning text of the table's entry ``key``, filled in with ``fields``."""
    entry = OLD_FORMS[key]
    return (
        f"{entry.old.format(**fields)} is deprecated: write {entry.new.format(**fields)}; "
        "the old form stops working in the next release"
    )


def warn(key: str, *, stacklevel: int = 3, **fields) -> None:
    """Emit the table's :class:`DeprecationWarning` for ``key``."""
    warnings.warn(message(key, **fields), DeprecationWarning, stacklevel=stacklevel)


def old_attribute(module: str, old: str, new: object, *, key: str):
    """A module's ``__getattr__`` that still gives ``new`` under its old name, with a warning.

    Args:
        module: The module's ``__name__``.
        old: The old attribute name (``"ArmScenario"``).
        new: What it now is.
        key: The table's entry for the warning.
    """

    def __getattr__(name: str):
        if name == old:
            warn(key, old=f"{module}.{old}", stacklevel=3)
            return new
        raise AttributeError(f"module {module!r} has no attribute {name!r}")

    return __getattr__


def positional_kept(where: str, names: tuple[str, ...], *, after: int):
    """Decorator: keyword-only ``names`` still accepted by position, with a warning.

    Args:
        where: The callable, for messages (``"RobustTrackingController"``).
        names: The keyword-only parameters in their old positional order.
        after: How many positional arguments the new signature takes (``self`` counts).
    """

    def wrap(func):
        @functools.wraps(func)
        def call(*args, **kwargs):
            if len(args) > after:
                extra = args[after:]
                if len(extra) > len(names):
                    raise SettingsError(
                        f"{where} takes at most {len(names)} settings positionally "
                        f"({', '.join(names)}), got {len(extra)}: pass them by name"
                    )
                given = names[: len(extra)]
                for name, value in zip(given, extra, strict=False):
                    if name in kwargs:
                        raise SettingsError(f"{where}: {name} given both by position and by name")
                    kwargs[name] = value
                warn(
                    "positional", where=where, given=", ".join(given),
                    keywords=", ".join(f"{n}=..." for n in given),
                )  # fmt: skip
                args = args[:after]
            return func(*args, **kwargs)

        return call

    return wrap
