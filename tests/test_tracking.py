"""The robust controller on every core robot, knowing only a positive diagonal A_e.

Plant: 20 % heavier than the URDF, friction and a sinusoidal disturbance scaled to each
joint (see :mod:`lumptrack.studies.scenarios`). Bound: RMS joint error after 1 s below 40 mrad at
λ = 400 rad/s; doubling λ to 800 rad/s must cut it by at least 1.3× (Proposition 2).
"""

from functools import cache

import numpy as np
import pytest

from lumptrack.control.controllers import RobustTrackingController
from lumptrack.sim.metrics import tracking_metrics
from lumptrack.sim.simulate import simulate
from lumptrack.studies.scenarios import arm_tracking_scenario

from conftest import CORE_ROBOTS, robot

BOUND = 40e-3  # [rad]


@cache
def _rms_error(name: str, lam: float) -> float:
    r = robot(name)
    sc = arm_tracking_scenario(r, lam=lam)
    assert np.all(np.diag(sc.A_e) > 0)
    ctrl = RobustTrackingController(
        r,
        A_e=sc.A_e,
        estimator_gains=sc.estimator_gains,
        tracking_gains=sc.tracking_gains,
        Ts=sc.Ts,
    )
    res = simulate(sc.plant, ctrl, sc.reference, duration=3.0)
    return float(tracking_metrics(res, r, transient=1.0).rms_joint_error.max())


@pytest.mark.parametrize("name", CORE_ROBOTS)
def test_tracks_with_bounded_error(name):
    assert _rms_error(name, 400.0) < BOUND


@pytest.mark.parametrize("name", CORE_ROBOTS)
def test_doubling_lambda_reduces_the_error(name):
    assert _rms_error(name, 800.0) < _rms_error(name, 400.0) / 1.3
