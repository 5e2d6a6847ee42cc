"""External disturbance torques τ_d(t) acting on the joints."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from lumptrack.errors import SettingsError


class Disturbance(ABC):
    """A joint torque that depends on time only."""

    @abstractmethod
    def torque(self, t: float | np.ndarray) -> np.ndarray:
        """τ_d [N·m]: ``(nv,)`` for a scalar ``t`` [s], ``(N, nv)`` for ``t`` of shape ``(N,)``."""


@dataclass(frozen=True, eq=False)
class SinusoidalDisturbance(Disturbance):
    """τ_d,i(t) = a_i sin(ω_i t + φ_i) + b_i.

    Attributes:
        amplitude: a [N·m], shape ``(nv,)``.
        frequency: ω [rad/s], shape ``(nv,)`` or scalar.
        phase: φ [rad], shape ``(nv,)`` or scalar.
        offset: b [N·m], shape ``(nv,)`` or scalar.
    """

    amplitude: np.ndarray
    frequency: np.ndarray | float = 1.0
    phase: np.ndarray | float = 0.0
    offset: np.ndarray | float = 0.0

    def __post_init__(self):
        amplitude = np.atleast_1d(np.asarray(self.amplitude, dtype=float))
        n = amplitude.size
        for name in ("amplitude", "frequency", "phase", "offset"):
            value = np.atleast_1d(np.asarray(getattr(self, name), dtype=float))
            if value.size not in (1, n) or not np.all(np.isfinite(value)):
                raise SettingsError(
                    f"disturbance {name} must be finite with 1 or {n} entries, got {value}"
                )
            object.__setattr__(self, name, np.broadcast_to(value, (n,)).copy())

    @property
    def nv(self) -> int:
        """Number of joints."""
        return self.amplitude.size

    def torque(self, t: float | np.ndarray) -> np.ndarray:
        """τ_d [N·m] at time ``t`` [s]."""
        t = np.asarray(t, dtype=float)
        return self.amplitude * np.sin(self.frequency * t[..., None] + self.phase) + self.offset

    @classmethod
    def paper(cls) -> SinusoidalDisturbance:
        """The paper's 8 N·m (joint 1) and 7 N·m (joint 2) sinusoids at 1 rad/s (our reading)."""
        return cls(amplitude=(8.0, 7.0), frequency=1.0)


@dataclass(frozen=True, eq=False)
class NoDisturbance(Disturbance):
    """τ_d = 0 on ``nv`` joints."""

    nv: int

    def torque(self, t: float | np.ndarray) -> np.ndarray:
        """Zeros [N·m]."""
        t = np.asarray(t, dtype=float)
        return np.zeros(t.shape + (self.nv,))


def torques_at(disturbances: list[Disturbance], t: np.ndarray) -> list[np.ndarray]:
    """τ_d of many disturbances at the same times [N·m], each as its own ``torque(t)``.

    A batch's cases often share a sinusoid's frequency and phase (only the amplitude
    drawn): the sines are then evaluated once for all of them. Each result equals
    ``d.torque(t)`` to the bit (the same expression on the same numbers).

    Args:
        disturbances: One disturbance per case.
        t: Times [s], any shape.

    Returns:
        ``d.torque(t)`` per disturbance, in order.
    """
    t = np.asarray(t, dtype=float)
    sines: dict[tuple[bytes, bytes], np.ndarray] = {}
    out = []
    for d in disturbances:
        if type(d) is not SinusoidalDisturbance:
            out.append(d.torque(t))
            continue
        key = (d.frequency.tobytes(), d.phase.tobytes())
        sine = sines.get(key)
        if sine is None:
            sine = sines[key] = np.sin(d.frequency * t[..., None] + d.phase)
        out.append(d.amplitude * sine + d.offset)
    return out
