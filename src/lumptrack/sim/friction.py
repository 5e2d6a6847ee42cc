r"""Joint friction, paper eq. (2), per joint and vectorized.

.. math::

    B_i(\dot q_i) = B_{\nu,i}\,\dot q_i + B_{f1,i}\tanh(s_{1,i}\,\dot q_i)
                  + B_{f2,i}\tanh(s_{2,i}\,\dot q_i)

The paper prints the sharpness as ω1 = 0.005 and ω2 = 0.0025. Read literally
(``s = ω`` [s/rad]) the tanh terms are nearly linear; read as velocity widths
(``s = 1/ω``: 200 and 400 s/rad) they are sharp Coulomb-like steps, which make the plant
stiff. Both readings are available through :meth:`JointFriction.paper`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lumptrack._numbers import real_array
from lumptrack.errors import SettingsError

PAPER_VISCOUS = (0.45, 0.45)  # [N·m·s/rad]
PAPER_COULOMB = (0.1, 1.0)  # Bf1 [N·m]
PAPER_STRIBECK = (0.27, 2.7)  # Bf2 [N·m]
PAPER_OMEGA1 = 0.005
PAPER_OMEGA2 = 0.0025
DEFAULT_SHARPNESS = 10.0
"""Default sharpness of the smoothed Coulomb and Stribeck steps [s/rad]."""
_FIELDS = ("viscous", "coulomb", "coulomb_sharpness", "stribeck", "stribeck_sharpness")


@dataclass(frozen=True, eq=False)
class JointFriction:
    """Viscous plus two smoothed Coulomb terms per joint.

    Every coefficient defaults to no friction, so plain viscous or Coulomb friction is
    one argument; a number applies to every joint (:meth:`for_joints`). The sharpness
    defaults to :data:`DEFAULT_SHARPNESS` (10 s/rad: the smoothed step reaches 76 % of
    its height at 0.1 rad/s), which one RK4 step per millisecond resolves on the
    registry's arms; a sharper step makes the plant stiff (see
    :meth:`slope` and the ``substeps`` of :func:`lumptrack.simulate`).

    Attributes:
        viscous: Bν [N·m·s/rad], shape ``(nv,)``.
        coulomb: Bf1 [N·m], shape ``(nv,)``.
        coulomb_sharpness: s1 [s/rad], shape ``(nv,)``.
        stribeck: Bf2 [N·m], shape ``(nv,)``.
        stribeck_sharpness: s2 [s/rad], shape ``(nv,)``.

    Examples:
        >>> import numpy as np
        >>> from lumptrack import JointFriction
        >>> friction = JointFriction(viscous=0.5, coulomb=1.0)  # [N·m·s/rad], [N·m]
        >>> friction.torque(np.array([0.0, 1.0])).round(3)  # at 0 and 1 rad/s [N·m]
        array([0. , 1.5])
    """

    viscous: np.ndarray = 0.0
    coulomb: np.ndarray = 0.0
    coulomb_sharpness: np.ndarray = DEFAULT_SHARPNESS
    stribeck: np.ndarray = 0.0
    stribeck_sharpness: np.ndarray = DEFAULT_SHARPNESS

    def __post_init__(self):
        arrays = {}
        for name in _FIELDS:
            value = np.atleast_1d(real_array(getattr(self, name), f"friction {name}"))
            if not np.all(np.isfinite(value)) or np.any(value < 0):
                raise SettingsError(f"friction {name} must be finite and ≥ 0, got {value}")
            arrays[name] = value
        n = max(a.size for a in arrays.values())
        for name, value in arrays.items():
            if value.size not in (1, n):
                raise SettingsError(
                    f"friction {name} has {value.size} entries where the others have {n}"
                )
            object.__setattr__(self, name, np.broadcast_to(value, (n,)).copy())

    @property
    def nv(self) -> int:
        """Number of joints."""
        return self.viscous.size

    @classmethod
    def zero(cls, nv: int) -> JointFriction:
        """No friction on ``nv`` joints."""
        z = np.zeros(nv)
        return cls(z, z, z, z, z)

    @classmethod
    def paper(cls, reading: str = "literal") -> JointFriction:
        """The paper's RR friction.

        Args:
            reading: ``"literal"`` (``s = ω``: 0.005 and 0.0025 s/rad) or ``"sharp"``
                (``s = 1/ω``: 200 and 400 s/rad).
        """
        if reading == "literal":
            s1, s2 = PAPER_OMEGA1, PAPER_OMEGA2
        elif reading == "sharp":
            s1, s2 = 1.0 / PAPER_OMEGA1, 1.0 / PAPER_OMEGA2
        else:
            raise SettingsError(f"friction reading must be 'literal' or 'sharp', got {reading!r}")
        return cls(PAPER_VISCOUS, PAPER_COULOMB, s1, PAPER_STRIBECK, s2)

    def for_joints(self, nv: int) -> JointFriction:
        """The same friction for ``nv`` joints (a one-joint model is repeated)."""
        if self.nv == nv:
            return self
        if self.nv != 1:
            raise SettingsError(f"friction is given for {self.nv} joints, the robot has {nv}")
        return JointFriction(*(np.full(nv, getattr(self, name)[0]) for name in _FIELDS))

    def scaled(self, factor: float | np.ndarray) -> JointFriction:
        """Same friction with every coefficient multiplied by ``factor`` (per joint)."""
        f = np.asarray(factor, dtype=float)
        return JointFriction(
            self.viscous * f,
            self.coulomb * f,
            self.coulomb_sharpness,
            self.stribeck * f,
            self.stribeck_sharpness,
        )

    def torque(self, v: np.ndarray) -> np.ndarray:
        """Friction torque B(q̇) [N·m], same shape as ``v`` (``(nv,)`` or ``(N, nv)``)."""
        return (
            self.viscous * v
            + self.coulomb * np.tanh(self.coulomb_sharpness * v)
            + self.stribeck * np.tanh(self.stribeck_sharpness * v)
        )

    def slope(self, v: np.ndarray) -> np.ndarray:
        """∂B/∂q̇ per joint [N·m·s/rad]: the stiffness the integrator must resolve."""
        c1 = np.cosh(self.coulomb_sharpness * v)
        c2 = np.cosh(self.stribeck_sharpness * v)
        return (
            self.viscous
            + self.coulomb * self.coulomb_sharpness / c1**2
            + self.stribeck * self.stribeck_sharpness / c2**2
        )
