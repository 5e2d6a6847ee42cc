"""Configuration-space arithmetic: ``integrate`` and ``difference`` with a vector-space fast path.

Continuous joints make the configuration space a manifold (``nq = 2``, ``nv = 1`` each),
so positions must move with :func:`pinocchio.integrate` and errors must be
:func:`pinocchio.difference`. When every joint is revolute or prismatic the space is
plain ``R^n`` and both reduce to ``+`` and ``-``, which this class uses to save the
call overhead in the closed loop.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


class ConfigurationSpace:
    """Integrate and difference on a model's configuration space.

    Args:
        model: Pinocchio model whose joints define the space.
    """

    def __init__(self, model: pin.Model):
        self.model = model
        self.nq = model.nq
        self.nv = model.nv
        self.is_vector_space = model.nq == model.nv

    def integrate(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Configuration reached from ``q`` [nq] along tangent ``dq`` [nv]."""
        if self.is_vector_space:
            return q + dq
        return pin.integrate(self.model, q, dq)

    def difference(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """Tangent vector ``q1 ⊖ q0`` [nv] (shortest angle for continuous joints)."""
        if self.is_vector_space:
            return q1 - q0
        return pin.difference(self.model, q0, q1)
