"""The largest stable λ of the full nonlinear closed loop, found by simulation.

The linear analysis of :mod:`lumptrack.control.tuning` predicts this limit from the frozen
sampled loop; :func:`simulated_lambda_limit` checks the prediction by bisection on
complete nonlinear runs, and :func:`run_growth` is its stability test.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from lumptrack import _deprecations
from lumptrack.control.controllers import RobustLawSettings, RobustTrackingController
from lumptrack.control.estimator import DEFAULT_KAPPA, EstimatorGains
from lumptrack.control.old_forms import settings_from
from lumptrack.control.tuning import geometric_bisection
from lumptrack.errors import SettingsError, SimulationDivergedError
from lumptrack.sim.simulate import simulate


@dataclass(frozen=True)
class SimulatedLambdaLimit:
    """The largest stable λ of the full nonlinear closed loop, bracketed by bisection.

    Attributes:
        lam_stable: Largest λ whose run was stable [rad/s].
        lam_unstable: Smallest λ whose run was not [rad/s].
        runs: ``(λ [rad/s], stable, growth)`` of every run, in the order made.
    """

    lam_stable: float
    lam_unstable: float
    runs: tuple[tuple[float, bool, float], ...]

    @property
    def lam_limit(self) -> float:
        """Geometric mean of the bracket [rad/s]."""
        return float(np.sqrt(self.lam_stable * self.lam_unstable))


def run_growth(result) -> float:
    r"""How fast a run's torque chatter grows: a growth above 1 means unstable.

    The fast modes that sampling destabilizes show in the second difference of the
    applied torque, :math:`\Delta^2\tau`, which a smooth reference and disturbance keep
    small. The growth is its RMS over the last quarter of the run divided by that over
    the second quarter (the first holds the start transient).

    Args:
        result: A :class:`~lumptrack.sim.simulate.SimulationResult` of at least 8 samples.
    """
    tau = result.tau
    n = tau.shape[0]
    if n < 8:
        raise SettingsError(f"a run needs at least 8 samples to measure growth, got {n}")
    d2 = np.diff(tau, 2, axis=0)
    m = d2.shape[0] // 4
    floor = 1e-9 * max(1.0, float(np.sqrt(np.mean(tau**2))))
    early = np.sqrt(np.mean(d2[m : 2 * m] ** 2))
    late = np.sqrt(np.mean(d2[-m:] ** 2))
    return float((late + floor) / (early + floor))


def _old_unpacked_form(func):
    """The old form, ``A_e=..., tracking_gains=..., Ts=..., kappa=..., hold=...``, warns."""
    old_names = ("A_e", "tracking_gains", "Ts", "kappa", "hold")

    @functools.wraps(func)
    def call(plant, reference, settings=None, **kwargs):
        given = [name for name in old_names if name in kwargs]
        if given:
            if settings is not None:
                raise SettingsError(
                    "simulated_lambda_limit: give settings=RobustLawSettings(...) or the old "
                    f"unpacked settings ({', '.join(given)}), not both"
                )
            values = {name: kwargs.pop(name) for name in given}
            kappa = values.pop("kappa", DEFAULT_KAPPA)
            if "lam_low" not in kwargs:
                raise SettingsError("simulated_lambda_limit needs lam_low=... [rad/s]")
            values["estimator_gains"] = EstimatorGains(kwargs["lam_low"], kappa)  # λ is searched
            settings = settings_from("simulated_lambda_limit", values)
            _deprecations.warn(
                "unpacked-law", where="simulated_lambda_limit",
                old=f"plant, reference, {', '.join(f'{n}=...' for n in given)}",
                new="plant, reference, settings",
            )  # fmt: skip
        return func(plant, reference, settings, **kwargs)

    return call


@_old_unpacked_form
def simulated_lambda_limit(
    plant,
    reference,
    settings: RobustLawSettings,
    *,
    lam_low: float,
    lam_high: float,
    duration: float = 3.0,
    q0: np.ndarray | None = None,
    sensor=None,
    rel_tol: float = 0.02,
) -> SimulatedLambdaLimit:
    """Bisect the largest λ for which the full nonlinear simulation stays stable.

    A run is stable when it does not diverge and its :func:`run_growth` is below 1.
    Each run builds a fresh :class:`~lumptrack.control.controllers.RobustTrackingController`
    from ``settings`` with only λ changed, so any scenario (plant, reference, settings) can
    be re-run. The old form, the settings unpacked (``A_e=..., tracking_gains=...,
    Ts=..., kappa=..., hold=...``), still works with a :class:`DeprecationWarning`.

    Args:
        plant: The true :class:`~lumptrack.sim.plant.Plant`.
        reference: The :class:`~lumptrack.references.trajectories.Reference`.
        settings: The law's settings (:class:`RobustLawSettings`, e.g. a scenario's);
            their λ is the one searched, κ is kept.
        lam_low: A λ [rad/s] expected stable (checked).
        lam_high: A λ [rad/s] expected unstable (checked).
        duration: Length of each run [s].
        q0: Initial configuration; default the reference's.
        sensor: Measurement model; default exact.
        rel_tol: Stop when the bracket is narrower than this fraction.

    Raises:
        SettingsError: ``lam_low`` is unstable or ``lam_high`` stable (the bracket is wrong).
    """
    if not isinstance(settings, RobustLawSettings):
        raise SettingsError(f"settings must be RobustLawSettings, got {settings!r}")
    robot = plant.robot
    runs: list[tuple[float, bool, float]] = []
    kappa = settings.estimator_gains.kappa

    def stable(lam: float) -> bool:
        trial = settings.replace(estimator_gains=EstimatorGains(lam, kappa))
        controller = RobustTrackingController(robot, settings=trial)
        try:
            result = simulate(plant, controller, reference, duration=duration, q0=q0, sensor=sensor)
            growth = run_growth(result)
        except SimulationDivergedError:
            growth = np.inf
        ok = bool(growth < 1.0)
        runs.append((float(lam), ok, growth))
        return ok

    if not stable(lam_low):
        raise SettingsError(f"lam_low = {lam_low:g} rad/s is already unstable: lower it")
    if stable(lam_high):
        raise SettingsError(f"lam_high = {lam_high:g} rad/s is still stable: raise it")
    lo, hi = geometric_bisection(stable, float(lam_low), float(lam_high), rel_tol=rel_tol)
    return SimulatedLambdaLimit(lo, hi, tuple(runs))
