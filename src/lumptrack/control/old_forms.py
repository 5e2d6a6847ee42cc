"""The law's settings passed unpacked, the old way, turned into one settings object.

The functions of the linear analysis, the diagnosis and the studies take one
:class:`~lumptrack.control.controllers.RobustLawSettings`. Their old form, the settings
unpacked (``A_e, lam, K1, K2, Ts, kappa=..., hold=...``, or ``A_e=..., estimator_gains=...,
tracking_gains=..., Ts=...``), keeps working for one release through
:func:`law_settings_kept`, which builds the settings object (checked once, there) and
warns with the entry ``"unpacked-law"`` of the deprecation table
(``lumptrack._deprecations.OLD_FORMS``).
"""

from __future__ import annotations

import functools

from lumptrack import _deprecations
from lumptrack.control.controllers import RobustLawSettings, TrackingGains
from lumptrack.control.estimator import DEFAULT_KAPPA, EstimatorGains
from lumptrack.errors import SettingsError

ARRAYS = ("A_e", "lam", "K1", "K2", "Ts")
"""The old unpacked form of the linear analysis, in its positional order."""

OBJECTS = ("A_e", "estimator_gains", "tracking_gains", "Ts")
"""The old unpacked form of the certificate and the studies, in its positional order."""

OPTIONS = ("kappa", "hold")
"""Settings the old forms took by keyword."""


def settings_from(where: str, values: dict) -> RobustLawSettings:
    """The :class:`RobustLawSettings` of an old unpacked call's ``values`` (by name).

    Raises:
        SettingsError: A setting is missing (the message names it) or bad.
    """
    have_objects = "estimator_gains" in values or "tracking_gains" in values
    needed = ("A_e", "estimator_gains", "tracking_gains", "Ts") if have_objects else ARRAYS
    absent = [name for name in needed if values.get(name) is None]
    if absent:
        raise SettingsError(
            f"{where} needs settings=RobustLawSettings(...) (or, the old form, "
            f"{', '.join(f'{n}=...' for n in absent)})"
        )
    if have_objects:
        estimator_gains, tracking_gains = values["estimator_gains"], values["tracking_gains"]
        if "kappa" in values:
            raise SettingsError(f"{where}: κ is part of estimator_gains; do not give kappa=")
    else:
        estimator_gains = EstimatorGains(values["lam"], values.get("kappa", DEFAULT_KAPPA))
        tracking_gains = TrackingGains(K1=values["K1"], K2=values["K2"])
    return RobustLawSettings(
        A_e=values["A_e"], estimator_gains=estimator_gains, tracking_gains=tracking_gains,
        Ts=values["Ts"], hold=values.get("hold", "linear"),
    )  # fmt: skip


def law_settings_kept(where: str, *, at: int, names: tuple[str, ...] = ARRAYS, new: str):
    """Decorator: the function takes ``settings`` at position ``at``; old unpacked calls warn.

    The decorated function's signature is the new one (``settings`` positional at ``at``,
    everything after it keyword-only). A call whose argument at ``at`` is not a
    :class:`RobustLawSettings`, or that names any old setting (``names``, ``kappa``,
    ``hold``), is the old form: its settings are gathered by ``names`` (positional order)
    and by keyword, turned into one settings object and passed on, with the table's
    warning.

    Args:
        where: The callable, for messages.
        at: Index of ``settings`` among the positional arguments.
        names: The old unpacked settings, in their old positional order.
        new: The new call form, for the message (``"B, settings"``).
    """
    old_names = (*names, *OPTIONS)

    def wrap(func):
        @functools.wraps(func)
        def call(*args, **kwargs):
            given = [name for name in old_names if name in kwargs]
            if not given and len(args) == at + 1 and isinstance(args[at], RobustLawSettings):
                return func(*args, **kwargs)
            if not given and "settings" in kwargs and len(args) == at:
                return func(*args, **kwargs)
            if "settings" in kwargs or (len(args) > at and isinstance(args[at], RobustLawSettings)):
                raise SettingsError(
                    f"{where}: give settings=RobustLawSettings(...) or the old unpacked "
                    f"settings ({', '.join(given) or 'by position'}), not both"
                )
            extra = args[at:]
            if len(extra) > len(names):
                raise SettingsError(
                    f"{where} takes at most {at + len(names)} arguments by position, got "
                    f"{len(args)}"
                )
            values = dict(zip(names, extra, strict=False))
            for name in given:
                if name in values:
                    raise SettingsError(f"{where}: {name} given both by position and by name")
                values[name] = kwargs.pop(name)
            settings = settings_from(where, values)
            old = ", ".join(
                [*(["..."] if at else []), *names[: len(extra)],
                 *(f"{n}=..." for n in given)]
            )  # fmt: skip
            _deprecations.warn("unpacked-law", where=where, old=old, new=new)
            return func(*args[:at], settings, **kwargs)

        return call

    return wrap
