"""Position measurement models: what the controller sees of the true configuration.

The controller of the paper measures joint positions only. A :class:`Sensor` turns the
true configuration at a sample instant into that measurement; models of quantization,
noise and delay build on it (:class:`QuantizedSensor`, :class:`NoisySensor`,
:class:`DelayedSensor`), and :class:`SensorChain` composes them. A non-finite
measurement is a dropout: the simulator holds the last good sample and counts it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque
from typing import NamedTuple

import numpy as np

from lumptrack import _kernels as kernels
from lumptrack.errors import SettingsError
from lumptrack.model.configuration import ConfigurationSpace
from lumptrack.model.robots import Robot


class Sensor(ABC):
    """Measures the configuration once per control period.

    Attributes:
        exact: The measurement is the true configuration itself, so the simulator may
            skip calling :meth:`measure` (only :class:`IdealSensor`; a subclass that
            overrides :meth:`measure` loses it unless it sets it again).
        faults_only: The measurement is the true configuration moved by faults known in
            advance (a ``faults(times)`` method gives them), so the compiled loop can
            take them (:class:`GlitchSensor`; lost like ``exact``).
    """

    exact: bool = False
    faults_only: bool = False

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "measure" in cls.__dict__ and "exact" not in cls.__dict__:
            cls.exact = False
        if "measure" in cls.__dict__ and "faults_only" not in cls.__dict__:
            cls.faults_only = False

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Restart (noise generators from their seed, delay lines emptied)."""

    @abstractmethod
    def measure(self, t: float, q: np.ndarray) -> np.ndarray:
        """Measured configuration ``(nq,)`` at time ``t`` [s] from the true ``q``."""


class IdealSensor(Sensor):
    """The true configuration, exactly."""

    exact = True

    def measure(self, t: float, q: np.ndarray) -> np.ndarray:
        """A copy of ``q``."""
        return q.copy()


def _per_joint(value, nv: int, name: str, *, allow_zero: bool) -> np.ndarray:
    array = np.atleast_1d(np.asarray(value, dtype=float))
    if array.size == 1:
        array = np.full(nv, array[0])
    if array.shape != (nv,):
        raise SettingsError(f"{name} must be one value or {nv} (one per joint), got {array}")
    low = np.any(array < 0) if allow_zero else np.any(array <= 0)
    if not np.all(np.isfinite(array)) or low:
        bound = "≥ 0" if allow_zero else "> 0"
        raise SettingsError(f"{name} must be finite and {bound}, got {array.tolist()}")
    return array


class QuantizedSensor(Sensor):
    """An incremental encoder per joint: the joint coordinate rounded to whole counts.

    The resolution is Δ = 2π / counts_per_revolution [rad] for revolute and continuous
    joints (a continuous joint's angle is quantized, then mapped back to cos, sin) and
    Δ = 1 / counts_per_meter [m] for prismatic ones. The quantizer rounds to the nearest
    count (mid-tread: zero-mean error within ±Δ/2), i.e. an encoder zeroed half a count
    off, which keeps the reading unbiased.

    Args:
        robot: The robot (joint kinds and configuration space).
        counts_per_revolution: Counts per revolution, one value or ``(nv,)``, > 0.
        counts_per_meter: Counts per meter of prismatic joints, one value or ``(nv,)``;
            required when the robot has prismatic joints.
    """

    def __init__(
        self,
        robot: Robot,
        counts_per_revolution: float | np.ndarray,
        *,
        counts_per_meter: float | np.ndarray | None = None,
    ):
        nv = robot.nv
        counts = _per_joint(counts_per_revolution, nv, "counts_per_revolution", allow_zero=False)
        resolution = 2.0 * np.pi / counts
        prismatic = np.array([j.kind == "prismatic" for j in robot.joints], dtype=bool)
        if np.any(prismatic):
            if counts_per_meter is None:
                raise SettingsError(
                    f"robot '{robot.name}' has prismatic joints: give counts_per_meter"
                )
            per_m = _per_joint(counts_per_meter, nv, "counts_per_meter", allow_zero=False)
            resolution = np.where(prismatic, 1.0 / per_m, resolution)
        self.robot = robot
        self.resolution = resolution
        self._vector = not robot.has_continuous_joints

    @classmethod
    def from_bits(cls, robot: Robot, bits: int) -> QuantizedSensor:
        """An absolute encoder of ``bits`` bits per revolution on every joint."""
        if int(bits) != bits or not 1 <= bits <= 52:
            raise SettingsError(f"encoder bits must be a whole number in 1 … 52, got {bits}")
        return cls(robot, 2.0 ** int(bits))

    def measure(self, t: float, q: np.ndarray) -> np.ndarray:
        """``q`` with every joint coordinate rounded to a whole count, ``(nq,)``."""
        if self._vector:
            return self.resolution * np.round(q / self.resolution)
        theta = self.robot.joint_coordinates(q)
        return self.robot.configuration(self.resolution * np.round(theta / self.resolution))


class NoisySensor(Sensor):
    """Additive white Gaussian noise on every joint coordinate, reproducible from a seed.

    Continuous joints get the noise along their tangent (``pin.integrate``).

    Args:
        robot: The robot (configuration space).
        std: Standard deviation per joint [rad or m], one value or ``(nv,)``, ≥ 0.
        seed: Seed of the generator; :meth:`reset` restarts it, so every run that
            resets the sensor (``simulate`` does) sees the same noise.
    """

    def __init__(self, robot: Robot, std: float | np.ndarray, *, seed: int = 0):
        self.std = _per_joint(std, robot.nv, "noise std", allow_zero=True)
        if int(seed) != seed or seed < 0:
            raise SettingsError(f"seed must be a whole number ≥ 0, got {seed}")
        self.seed = int(seed)
        self.space = ConfigurationSpace(robot.model)
        self._rng = np.random.default_rng(self.seed)

    def reset(self) -> None:
        """Restart the generator from the seed."""
        self._rng = np.random.default_rng(self.seed)

    def measure(self, t: float, q: np.ndarray) -> np.ndarray:
        """``q`` moved by a Gaussian draw of standard deviation ``std``, ``(nq,)``."""
        return self.space.integrate(q, self.std * self._rng.standard_normal(self.std.size))


class DelayedSensor(Sensor):
    """A delay of whole control periods: at sample k the measurement of sample k − d.

    Before d samples have been taken it repeats the first one (the controller starts
    from a still robot it saw once).

    Args:
        delay: d [samples], a whole number ≥ 0.
    """

    def __init__(self, delay: int):
        if isinstance(delay, bool) or int(delay) != delay or delay < 0:
            raise SettingsError(f"delay must be a whole number of samples ≥ 0, got {delay}")
        self.delay = int(delay)
        self._line: deque[np.ndarray] = deque(maxlen=self.delay + 1)

    def reset(self) -> None:
        """Empty the delay line."""
        self._line.clear()

    def measure(self, t: float, q: np.ndarray) -> np.ndarray:
        """The input of ``delay`` samples ago, ``(nq,)``."""
        if not self._line:
            self._line.extend(np.array(q, dtype=float) for _ in range(self.delay))
        self._line.append(np.array(q, dtype=float))
        return self._line[0].copy()


class SensorChain(Sensor):
    """Several measurement models applied in the order given.

    ``SensorChain(QuantizedSensor(...), NoisySensor(...), DelayedSensor(2))`` quantizes
    the true position, adds noise to the count and delivers it two samples late.

    Args:
        *stages: Sensors, each fed the output of the previous one; at least one.
    """

    def __init__(self, *stages: Sensor):
        if not stages or not all(isinstance(s, Sensor) for s in stages):
            raise SettingsError(f"SensorChain needs one or more Sensor stages, got {stages!r}")
        self.stages = tuple(stages)

    def reset(self) -> None:
        """Reset every stage."""
        for stage in self.stages:
            stage.reset()

    def measure(self, t: float, q: np.ndarray) -> np.ndarray:
        """The output of the last stage, ``(nq,)``."""
        for stage in self.stages:
            q = stage.measure(t, q)
        return q


class Glitch(NamedTuple):
    """A fault of one joint's position samples.

    Attributes:
        joint: The joint (its name, or its index among the velocity joints).
        start: First sample time it affects [s].
        end: Samples before this time are affected [s] (a single sample at ``t_k``:
            ``start = t_k``, ``end = t_k + Ts / 2``).
        offset: Added along the joint [rad or m], finite and non-zero; NaN for a dropout
            (the sample of that joint is missing: the simulator holds its last one).
    """

    joint: str | int
    start: float
    end: float
    offset: float


class GlitchSensor(Sensor):
    """Exact positions but for glitches: single bad samples, steps or dropouts.

    What a flaky encoder or link does to a real controller, on chosen joints and
    samples. Its samples are the true positions moved by the glitches (a glitch on a
    continuous joint turns its angle), so every loop (the general one, the compiled
    one, the batch) takes them, and the robust controller's sample guard sees exactly
    the same samples on each.

    Args:
        robot: The robot (joint names and kinds).
        glitches: The faults (:class:`Glitch`); several on one joint and sample add.
    """

    faults_only = True

    def __init__(self, robot: Robot, glitches):
        self.robot = robot
        self._layout = kernels.joint_layout(robot.model)
        names = list(robot.joint_names)
        rows = []
        for g in glitches:
            g = Glitch(*g)
            if isinstance(g.joint, str):
                if g.joint not in names:
                    raise SettingsError(f"glitch on unknown joint {g.joint!r}; joints: {names}")
                k = names.index(g.joint)
            elif isinstance(g.joint, (int, np.integer)) and 0 <= g.joint < robot.nv:
                k = int(g.joint)
            else:
                raise SettingsError(
                    f"glitch joint must be a name or an index < {robot.nv}, got {g.joint!r}"
                )
            offset = float(g.offset)
            if not (np.isnan(offset) or (np.isfinite(offset) and offset != 0.0)):
                raise SettingsError(
                    f"glitch offset must be finite and non-zero, or NaN, got {offset}"
                )
            start, end = float(g.start), float(g.end)
            if not (np.isfinite(start) and np.isfinite(end) and end > start):
                raise SettingsError(
                    f"glitch times must be finite with end > start, got {start}, {end}"
                )
            rows.append((k, start, end, offset))
        self.glitches = tuple(rows)

    def faults(self, times: np.ndarray) -> np.ndarray:
        """The offsets at the sample ``times`` [s], ``(N, nv)`` [rad or m]; NaN: a dropout."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        out = np.zeros((times.size, self.robot.nv))
        for k, start, end, offset in self.glitches:
            hit = (times >= start) & (times < end)
            out[hit, k] = out[hit, k] + offset
        return out

    def measure(self, t: float, q: np.ndarray) -> np.ndarray:
        """``q`` moved by the glitches at ``t``, ``(nq,)`` (NaN on a dropped-out joint)."""
        offsets = self.faults(np.array([t]))[0]
        if not np.any(offsets != 0.0):
            return q.copy()
        q = np.ascontiguousarray(q, dtype=float)
        out = q.copy()
        kernels.faulty_sample(q, offsets, out, self._layout, False)
        return out
