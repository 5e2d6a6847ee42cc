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
_FIELDS = ("viscous", "coulomb", "coulomb_sharpness", "stribeck", "stribeck_sharpness")


@dataclass(frozen=True, eq=False)
class JointFriction:
    """Viscous plus two smoothed Coulomb terms per joint.

    Attributes:
        viscous: Bν [N·m·s/rad], shape ``(nv,)``.
        coulomb: Bf1 [N·m], shape ``(nv,)``.
        coulomb_sharpness: s1 [s/rad], shape ``(nv,)``.
        stribeck: Bf2 [N·m], shape ``(nv,)``.
        stribeck_sharpness: s2 [s/rad], shape ``(nv,)``.
    """

    viscous: np.ndarray
    coulomb: np.ndarray
    coulomb_sharpness: np.ndarray
    stribeck: np.ndarray
    stribeck_sharpness: np.ndarray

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
