"""The compiled loop on MuJoCo gives the general loop's bits, and says when it does not run.

The reference is the general loop of ``simulate`` on the same plant: a subclass whose
step only calls the plant's own (so it runs in Python, one ``controller.update`` and one
plant step per period) must give every recorded array to the bit, with a disturbance,
saturation, two substeps, a switch of the true model, geared motors, and the same error
where the run diverges.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is optional: pip install 'lumptrack[mujoco]'")

from lumptrack import MujocoPlant  # noqa: E402
from lumptrack.control.controllers import ReferenceSample  # noqa: E402
from lumptrack.errors import SimulationDivergedError  # noqa: E402
from lumptrack.sim import _mujoco_loop as mujoco_loop  # noqa: E402
from lumptrack.sim.disturbances import SinusoidalDisturbance  # noqa: E402
from lumptrack.sim.mujoco_plant import robot_from_mjcf  # noqa: E402
from lumptrack.sim.plant import ModelChange, Payload, perturbed_model  # noqa: E402
from lumptrack.sim.sensors import QuantizedSensor  # noqa: E402
from lumptrack.sim.simulate import SimulationResult, simulate  # noqa: E402
from lumptrack.studies.scenarios import arm_tracking_scenario  # noqa: E402

from conftest import robot  # noqa: E402

DATA = Path(__file__).parent / "data"


class SteppedInPython(MujocoPlant):
    """The same plant, its step overridden by itself: ``simulate`` runs the general loop."""

    def _advance(self, *args, **kwargs):
        return super()._advance(*args, **kwargs)


def _both(make_plant, make_controller, reference, duration, **options):
    """(compiled result, general result, compiled controller, general controller)."""
    runs = []
    for kind in (MujocoPlant, SteppedInPython):
        controller = make_controller()
        result = simulate(kind(**make_plant()), controller, reference, duration=duration,
                          **options)  # fmt: skip
        runs.append((result, controller))
    (compiled, c1), (general, c2) = runs
    return compiled, general, c1, c2


def _assert_same_bits(compiled: SimulationResult, general: SimulationResult) -> None:
    assert compiled.info["loop"] == mujoco_loop.COMPILED
    assert general.info["loop"].startswith("general: SteppedInPython overrides _advance")
    for name in SimulationResult._ARRAYS:
        a, b = getattr(compiled, name), getattr(general, name)
        assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), name
        assert np.array_equal(np.signbit(a), np.signbit(b)), name  # even the zeros' signs


@pytest.mark.parametrize("name", ["rr", "ur5"])
def test_the_compiled_mujoco_loop_gives_the_general_loops_bits(name):
    r = robot(name)
    sc = arm_tracking_scenario(r, substeps=2, Ts=1e-3)
    heavier = perturbed_model(r, mass_scale=1.2)
    loaded = perturbed_model(r, payloads=[Payload(r.end_effector, 1.5, (0.0, 0.0, 0.05))])
    free = simulate(sc.plant, sc.robust(), sc.reference, duration=0.3)
    torque = np.full(r.nv, np.inf)
    torque[0] = 0.5 * np.abs(free.tau_command[:, 0]).max()  # joint 0 saturates
    plant = dict(
        robot=r, model=heavier, substeps=2, joint_limits=False, damping=0.05,
        disturbance=SinusoidalDisturbance(np.full(r.nv, 0.7), frequency=3.0),
        torque_limits=torque, changes=[ModelChange(0.13, loaded)],
    )  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # saturation on joint 0 is the point
        compiled, general, c1, c2 = _both(lambda: plant, sc.robust, sc.reference, 0.3)
    _assert_same_bits(compiled, general)
    assert np.any(compiled.tau[:, 0] != compiled.tau_command[:, 0])  # it did saturate
    # the controllers are left in the same state: the next update is the same
    y, sample = compiled.q[-1], _sample(sc.reference, 0.3)
    tau = compiled.tau[-1]
    assert np.array_equal(c1.update(0.3, y, sample, applied_torque=tau),
                          c2.update(0.3, y, sample, applied_torque=tau))  # fmt: skip


def _sample(reference, t):
    q, v, a = reference.evaluate(np.array([t]))
    return ReferenceSample(q[0], v[0], a[0])


@pytest.mark.filterwarnings("ignore::lumptrack.errors.EndEffectorWarning")  # chosen, said
def test_geared_motors_and_the_euler_integrator_give_the_same_bits():
    path = DATA / "geared_arm.xml"
    r = robot_from_mjcf(path)
    sc = arm_tracking_scenario(r, substeps=1, Ts=1e-3)
    for integrator in ("rk4", "euler"):
        plant = dict(robot=r, mjcf_path=path, integrator=integrator, substeps=1,
                     armature=[0.05, 0.08, 0.05], damping=0.2, frictionloss=0.0)  # fmt: skip
        compiled, general, _, _ = _both(lambda p=plant: p, sc.robust, sc.reference, 0.2)
        _assert_same_bits(compiled, general)


def test_a_diverging_run_is_reported_as_by_the_general_loop():
    from lumptrack.control.controllers import (
        RobustTrackingController,
        TrackingGains,
        nominal_diagonal_A_e,
    )
    from lumptrack.control.estimator import EstimatorGains
    from lumptrack.references.trajectories import SinusoidalJointReference

    r = robot("rr")

    def make():
        with warnings.catch_warnings():  # unstable on purpose (A_e 20× too small)
            warnings.simplefilter("ignore")
            return RobustTrackingController(
                r, A_e=0.05 * nominal_diagonal_A_e(r), estimator_gains=EstimatorGains(20000.0),
                tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3,
            )  # fmt: skip

    ref = SinusoidalJointReference(r, [[0.1, 0.1]], [[1.0, 1.0]], center=r.home_theta)
    errors = []
    for kind in (MujocoPlant, SteppedInPython):
        with pytest.raises(SimulationDivergedError) as info:
            simulate(kind(r, torque_limits=np.inf, joint_limits=False), make(), ref, duration=1.0)
        errors.append(info.value)
    assert str(errors[0]) == str(errors[1]).replace("SteppedInPython", "MujocoPlant")
    assert errors[0].time == errors[1].time and 0 < errors[0].time < 1.0


def test_where_the_compiled_loop_cannot_run_the_result_says_why():
    r = robot("rr")
    sc = arm_tracking_scenario(r, substeps=1, Ts=1e-3)
    plant = MujocoPlant(r, joint_limits=False, substeps=1)
    sensor = QuantizedSensor(r, counts_per_revolution=2**20)
    measured = simulate(plant, sc.robust(), sc.reference, duration=0.02, sensor=sensor)
    assert measured.info["loop"].startswith("general: the sensor is not exact")
    kinova = robot("kinova")
    sk = arm_tracking_scenario(kinova, substeps=1, Ts=1e-3)
    turning = MujocoPlant(kinova, joint_limits=False, substeps=1)
    result = simulate(turning, sk.robust(), sk.reference, duration=0.02)
    assert result.info["loop"].startswith("general: continuous joints")
    assert np.all(np.isfinite(result.q))
    assert mujoco_loop.refusal(plant, sc.robust(), None, MujocoPlant) is None
