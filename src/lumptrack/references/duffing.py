r"""The Duffing chaotic signal that drives the paper's references.

The reading of the damaged printed equation is in ``docs/theory/paper-readings.md``.

.. math::

    \dot y_1 = y_2, \qquad
    \dot y_2 = -\alpha\, y_1 - \delta\, y_2 - \beta\, y_1^3 + \gamma \cos(\omega t)

with the classic chaotic values α = −1, β = 1, δ = 0.25, γ = 0.3, ω = 1 rad/s (the
printed equation lost its terms; 0.25 is the printed damping). The ODE is integrated
once, accurately (DOP853, tolerances 1e-12), and sampled through its dense output; the
derivatives come from the ODE itself, never from numerical differentiation:
``ẏ = f(y, t)`` and ``ÿ = (∂f/∂y) f + ∂f/∂t``.
"""

from __future__ import annotations

from dataclasses import InitVar, dataclass, field

import numpy as np
import scipy.integrate

from lumptrack._compat import deprecated
from lumptrack.errors import ReferenceTrackingError, SettingsError


@dataclass(frozen=True, eq=False)
class DuffingSignal:
    """The Duffing state y(t) = (y1, y2) and its first two derivatives, on [0, duration].

    Attributes:
        duration: Last time the signal is integrated to [s].
        y0: Initial state (y1, y2) at t = 0.
        alpha: Linear stiffness (−1: the double-well oscillator).
        beta: Cubic stiffness.
        delta: Damping [1/s].
        gamma: Forcing amplitude.
        omega: Forcing frequency [rad/s].
    """

    duration: float = 60.0
    y0: tuple[float, float] = (0.0, 0.0)
    alpha: float = -1.0
    beta: float = 1.0
    delta: float = 0.25
    gamma: float = 0.3
    omega: float = 1.0
    horizon: InitVar[float | None] = None  # the old name of duration
    _solution: object = field(init=False, repr=False)

    def __post_init__(self, horizon):
        if horizon is not None:
            deprecated("DuffingSignal(horizon=...) is now DuffingSignal(duration=...)")
            object.__setattr__(self, "duration", horizon)
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise SettingsError(f"Duffing duration must be finite and > 0 [s], got {self.duration}")
        values = (*self.y0, self.alpha, self.beta, self.delta, self.gamma, self.omega)
        if not np.all(np.isfinite(values)):
            raise SettingsError(f"Duffing parameters must be finite, got {values}")
        solution = scipy.integrate.solve_ivp(
            lambda t, y: self.rate(t, y),
            (0.0, float(self.duration)),
            np.asarray(self.y0, dtype=float),
            method="DOP853",
            rtol=1e-12,
            atol=1e-12,
            dense_output=True,
        )
        if not solution.success:  # pragma: no cover - smooth ODE
            raise ReferenceTrackingError(f"Duffing integration failed: {solution.message}")
        object.__setattr__(self, "_solution", solution.sol)

    def rate(self, t: float | np.ndarray, y: np.ndarray) -> np.ndarray:
        """ẏ = f(y, t); ``y`` of shape ``(2,)`` or ``(2, N)``."""
        y1, y2 = y[0], y[1]
        return np.array(
            [
                y2,
                -self.alpha * y1
                - self.delta * y2
                - self.beta * y1**3
                + self.gamma * np.cos(self.omega * t),
            ]
        )

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The signal on a time grid.

        Args:
            t: Times [s] in ``[0, duration]``, shape ``(N,)``.

        Returns:
            ``(y, ẏ, ÿ)``, each of shape ``(N, 2)`` [units of y, per s, per s²].

        Raises:
            ReferenceTrackingError: A time lies outside ``[0, duration]``.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if t.size and (t.min() < 0 or t.max() > self.duration + 1e-9):
            raise ReferenceTrackingError(
                f"Duffing signal asked at t in [{t.min():g}, {t.max():g}] s but integrated on "
                f"[0, {self.duration:g}] s; build DuffingSignal(duration=...) long enough"
            )
        y = self._solution(t)  # (2, N)
        dy = self.rate(t, y)
        y1, y2 = y
        ddy1 = dy[1]
        ddy2 = (
            -self.alpha * y2
            - self.delta * ddy1
            - 3 * self.beta * y1**2 * y2
            - self.gamma * self.omega * np.sin(self.omega * t)
        )
        return y.T, dy.T, np.stack([ddy1, ddy2], axis=-1)


def _horizon(self) -> float:
    deprecated("DuffingSignal.horizon is now DuffingSignal.duration")
    return self.duration


DuffingSignal.horizon = property(_horizon, doc="Deprecated name of ``duration`` [s].")
