r"""The paper's Cartesian Duffing reference for the RR arm (``docs/theory/paper-readings.md``).

The chaotic Duffing state :math:`y(t) = (y_1, y_2)` is mapped into the arm's vertical
x–z plane,

.. math::

    Y_R = c + S\,y, \qquad \dot Y_R = S\,\dot y, \qquad \ddot Y_R = S\,\ddot y,

then the closed-form inverse kinematics of the RR arm (one elbow branch, kept for the
whole path) gives :math:`q_r`, and the joint rates follow *exactly* from the ODE and the
Jacobian, never from numerical differentiation:

.. math::

    \dot q_r = J^{-1}(q_r)\,\dot Y_R, \qquad
    \ddot q_r = J^{-1}(q_r)\bigl(\ddot Y_R - \dot J(q_r, \dot q_r)\,\dot q_r\bigr).

Defaults: ``c = (0.30, 0.25) m`` and ``S = 0.08 m`` keep the
chaotic path (|y| < 2) between 0.26 m and 0.52 m from the shoulder, well inside the
reachable annulus 0.05 m < |Y| < 0.65 m and away from both its singular boundaries.
The elbow-up branch (``elbow=-1``, q2 < 0: the elbow above the line shoulder–tip) is the
default, as for an arm working over a table.
"""

from __future__ import annotations

import numpy as np

from lumptrack._compat import _UNSET, renamed
from lumptrack.errors import ReferenceTrackingError, SettingsError
from lumptrack.model.rr_arm import (
    PAPER_RR,
    RRArmParameters,
    inverse_kinematics,
    jacobian,
    jacobian_derivative,
)
from lumptrack.references.duffing import DuffingSignal
from lumptrack.references.trajectories import Reference

DEFAULT_CENTER = (0.30, 0.25)
"""Centre c of the Cartesian path in the arm's (x, z) plane [m]."""

DEFAULT_SCALE = 0.08
"""Scale S from the Duffing state to metres [m]."""


class RRDuffingReference(Reference):
    r"""Joint reference of the RR arm whose tip follows :math:`Y_R = c + S\,y(t)`.

    Args:
        signal: The Duffing signal; default ``DuffingSignal(duration=duration)``.
        duration: Length of the default signal [s] (ignored when ``signal`` is given).
        horizon: Deprecated name of ``duration``.
        center: c, the path's centre in the (x, z) plane [m], shape ``(2,)``.
        scale: S [m]: a scalar, per-axis ``(2,)`` or a full ``(2, 2)`` matrix.
        elbow: ``-1`` (q2 < 0, elbow up, default) or ``+1`` (q2 > 0), kept throughout.
        params: The arm's geometry (lengths) used by the kinematics.

    Raises:
        SettingsError: Non-finite ``center`` or ``scale``, wrong shapes, a bad elbow.
    """

    nq = 2
    nv = 2

    def __init__(
        self,
        signal: DuffingSignal | None = None,
        *,
        duration: float = 60.0,
        center: tuple[float, float] | np.ndarray = DEFAULT_CENTER,
        scale: float | np.ndarray = DEFAULT_SCALE,
        elbow: int = -1,
        params: RRArmParameters = PAPER_RR,
        horizon=_UNSET,
    ):
        duration = renamed("RRDuffingReference", "horizon", "duration", horizon, duration, 60.0)
        self.signal = DuffingSignal(duration=duration) if signal is None else signal
        center = np.asarray(center, dtype=float)
        if center.shape != (2,) or not np.all(np.isfinite(center)):
            raise SettingsError(f"center must be two finite numbers (x, z) [m], got {center}")
        S = np.asarray(scale, dtype=float)
        if S.ndim == 0:
            S = S * np.eye(2)
        elif S.shape == (2,):
            S = np.diag(S)
        if S.shape != (2, 2) or not np.all(np.isfinite(S)):
            raise SettingsError(
                f"scale must be a finite scalar, (2,) or (2, 2) array [m], got {np.asarray(scale)}"
            )
        if elbow not in (-1, 1):
            raise SettingsError(f"elbow must be -1 (q2 < 0) or +1 (q2 > 0), got {elbow!r}")
        self.center, self.S, self.elbow, self.params = center, S, int(elbow), params

    def cartesian(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Y_R [m], Ẏ_R [m/s] and Ÿ_R [m/s²] on the grid ``t`` [s], each ``(N, 2)``."""
        y, dy, ddy = self.signal.evaluate(t)
        return self.center + y @ self.S.T, dy @ self.S.T, ddy @ self.S.T

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q_r [rad], q̇_r [rad/s], q̈_r [rad/s²] on the grid ``t`` [s], each ``(N, 2)``.

        Raises:
            ReferenceTrackingError: The path leaves the reachable annulus (the message
                names the first time), or ``t`` lies outside the signal's duration.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        Y, dY, ddY = self.cartesian(t)
        q = inverse_kinematics(Y, self.params, elbow=self.elbow, times=t)
        J = jacobian(q, self.params)
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        if np.any(np.abs(det) < 1e-9):  # pragma: no cover - IK refuses the boundary first
            index = int(np.flatnonzero(np.abs(det) < 1e-9)[0])
            raise ReferenceTrackingError(
                f"the RR Jacobian is singular at t = {t[index]:.4f} s; keep the path off the "
                "annulus' boundaries"
            )
        v = np.linalg.solve(J, dY[..., None])[..., 0]
        Jdot = jacobian_derivative(q, v, self.params)
        a = np.linalg.solve(J, (ddY - np.einsum("nij,nj->ni", Jdot, v))[..., None])[..., 0]
        return q, v, a
