"""The largest stable λ of the full nonlinear closed loop, found by simulation.

The linear analysis of :mod:`lumptrack.control.tuning` predicts this limit from the frozen
sampled loop; :func:`simulated_lambda_limit` checks the prediction by bisection on
complete nonlinear runs, and :func:`run_growth` is its stability test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lumptrack.control.controllers import RobustTrackingController, TrackingGains
from lumptrack.control.estimator import DEFAULT_KAPPA, EstimatorGains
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


def simulated_lambda_limit(
    plant,
    reference,
    *,
    A_e: np.ndarray,
    tracking_gains: TrackingGains,
    Ts: float,
    lam_low: float,
    lam_high: float,
    kappa: tuple[float, float, float] = DEFAULT_KAPPA,
    hold: str = "linear",
    duration: float = 3.0,
    q0: np.ndarray | None = None,
    sensor=None,
    rel_tol: float = 0.02,
) -> SimulatedLambdaLimit:
    """Bisect the largest λ for which the full nonlinear simulation stays stable.

    A run is stable when it does not diverge and its :func:`run_growth` is below 1.
    Each run builds a fresh :class:`~lumptrack.control.controllers.RobustTrackingController`
    with the pieces given, so any scenario (plant, reference, A_e, gains) can be re-run.

    Args:
        plant: The true :class:`~lumptrack.sim.plant.Plant`.
        reference: The :class:`~lumptrack.references.trajectories.Reference`.
        A_e: The controller's A_e.
        tracking_gains: K1, K2.
        Ts: Control period [s].
        lam_low: A λ [rad/s] expected stable (checked).
        lam_high: A λ [rad/s] expected unstable (checked).
        kappa: Estimator polynomial.
        hold: Measurement hold.
        duration: Length of each run [s].
        q0: Initial configuration; default the reference's.
        sensor: Measurement model; default exact.
        rel_tol: Stop when the bracket is narrower than this fraction.

    Raises:
        SettingsError: ``lam_low`` is unstable or ``lam_high`` stable (the bracket is wrong).
    """
    robot = plant.robot
    runs: list[tuple[float, bool, float]] = []

    def stable(lam: float) -> bool:
        controller = RobustTrackingController(
            robot,
            A_e=A_e,
            estimator_gains=EstimatorGains(lam, kappa),
            tracking_gains=tracking_gains,
            Ts=Ts,
            hold=hold,
        )
        try:
            result = simulate(
                plant, controller, reference, duration=duration, Ts=Ts, q0=q0, sensor=sensor
            )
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
