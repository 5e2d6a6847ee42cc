"""Position measurement models: what the controller sees of the true configuration.

The controller of the paper measures joint positions only. A :class:`Sensor` turns the
true configuration at a sample instant into that measurement; models of quantization,
noise and delay build on it. A non-finite measurement is a dropout: the simulator holds
the last good sample and counts it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Sensor(ABC):
    """Measures the configuration once per control period."""

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Restart (noise generators from their seed, delay lines emptied)."""

    @abstractmethod
    def measure(self, t: float, q: np.ndarray) -> np.ndarray:
        """Measured configuration ``(nq,)`` at time ``t`` [s] from the true ``q``."""


class IdealSensor(Sensor):
    """The true configuration, exactly."""

    def measure(self, t: float, q: np.ndarray) -> np.ndarray:
        """A copy of ``q``."""
        return q.copy()
