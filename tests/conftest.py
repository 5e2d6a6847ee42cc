"""Shared fixtures: the registry of robot models every core test runs on."""

from __future__ import annotations

import os
from functools import cache

import pytest

# Two workers share two cores (`pytest -n 2`): BLAS threads on the suite's small matrices only
# contend with the other worker (set before numpy loads; subprocesses inherit it).
for _threads in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_threads, "1")

from lumptrack.model.robots import Robot, load_robot  # noqa: E402

# The generated RR arm, arms from example-robot-data (one with continuous joints, one
# with locked fingers) and a degenerate 2-link pendulum without limits.
CORE_ROBOTS = ("rr", "double_pendulum", "ur5", "panda", "kinova", "z1", "xarm7", "so101")


@cache
def robot(name: str) -> Robot:
    """Load each robot once per test session (``panda_with_finger``: one prismatic joint)."""
    if name == "panda_with_finger":
        return load_robot(
            "panda", locked_joints=["panda_finger_joint2"], lock_grippers=False, mimic="independent"
        )
    return load_robot(name)


def law(A_e, lam, K1, K2, Ts, *, kappa=(3.0, 3.0, 1.0), hold="linear"):
    """The robust law's settings from the numbers unpacked (the linear analysis' tests)."""
    from lumptrack.control.controllers import RobustLawSettings, TrackingGains
    from lumptrack.control.estimator import EstimatorGains

    return RobustLawSettings(
        A_e=A_e, estimator_gains=EstimatorGains(lam, kappa),
        tracking_gains=TrackingGains(K1=K1, K2=K2), Ts=Ts, hold=hold,
    )  # fmt: skip


@pytest.fixture(params=CORE_ROBOTS)
def any_robot(request) -> Robot:
    return robot(request.param)


@pytest.fixture(scope="session", autouse=True)
def native_dynamics():
    """Build the native dynamics (if this machine can) before any test runs a loop.

    A first build takes 1–10 minutes on 2 cores; done here, it is not charged to whichever test
    (or command-line subprocess) happens to simulate first.
    """
    from lumptrack.sim import _native

    return _native.library(wait=True)
