"""The lean closed loop against a plain, straightforward reference implementation.

The reference below is the loop as first written (RK4 with one ``pin.aba`` per stage and
friction and disturbance evaluated per stage, the estimator as one dense matrix product,
the law with ``@``). The optimized plant step must give the same bits; the whole loop
may differ only by rounding (the estimator sums in another order than BLAS).
"""

import dataclasses
import time

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.control.controllers import RobustTrackingController, TrackingGains
from lumptrack.control.estimator import discretize
from lumptrack.references.trajectories import SinusoidalJointReference
from lumptrack.sim.disturbances import SinusoidalDisturbance
from lumptrack.sim.friction import JointFriction
from lumptrack.sim.plant import ABA_CONVENTION, Plant
from lumptrack.sim.simulate import simulate
from lumptrack.studies.scenarios import arm_tracking_scenario

from conftest import robot


def reference_step(plant, t, q, v, tau, dt):
    model = plant.model_at(t)
    data = model.createData()

    def aba(q, v, tau):
        return pin.aba(model, data, q, v, tau, ABA_CONVENTION)

    space, friction, disturbance = plant.space, plant.friction.torque, plant.disturbance.torque
    h = dt / plant.substeps
    a0 = None
    for i in range(plant.substeps):
        ti = t + i * h
        d0, dm, d1 = disturbance(ti), disturbance(ti + 0.5 * h), disturbance(ti + h)
        k1v = v
        k1a = aba(q, v, tau + d0 - friction(v))
        a0 = k1a.copy() if a0 is None else a0
        k2v = v + 0.5 * h * k1a
        k2a = aba(space.integrate(q, 0.5 * h * k1v), k2v, tau + dm - friction(k2v))
        k3v = v + 0.5 * h * k2a
        k3a = aba(space.integrate(q, 0.5 * h * k2v), k3v, tau + dm - friction(k3v))
        k4v = v + h * k3a
        k4a = aba(space.integrate(q, h * k3v), k4v, tau + d1 - friction(k4v))
        q = space.integrate(q, (h / 6.0) * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))
        v = v + (h / 6.0) * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
    return q, v, a0


def reference_run(plant, ctrl, reference, duration, Ts):
    """Plain closed loop: ideal sensor, the robust law, the estimator as W @ x."""
    nv, space = plant.nv, plant.space
    n = int(round(duration / Ts))
    t = np.arange(n) * Ts
    q_ref, v_ref, a_ref = reference.evaluate(t)
    W = np.zeros((3 * nv, 5 * nv))
    for k in range(nv):
        Phi, Gamma = discretize(ctrl.estimator.lam[k], np.asarray(ctrl.estimator.gains.kappa), Ts)
        for block, col in enumerate((Phi[:, 1], Phi[:, 2], Gamma[:, 0], Gamma[:, 1], Gamma[:, 2])):
            W[k::nv, block * nv + k] = col
    q, v = q_ref[0].copy(), np.zeros(nv)
    z1, z2, eta, y_prev, tau = q.copy(), np.zeros(nv), np.zeros(nv), None, np.zeros(nv)
    out = {name: [] for name in ("q", "v", "tau", "v_hat", "eta_hat", "qdd")}
    for k in range(n):
        y = q.copy()
        if y_prev is not None:
            x = np.concatenate(
                [z2, eta, space.difference(z1, y_prev), space.difference(y_prev, y), ctrl.A_e @ tau]
            )
            w = W @ x
            z1, z2, eta = space.integrate(z1, w[:nv]), w[nv : 2 * nv], w[2 * nv :]
        nu = -ctrl.K1 * space.difference(q_ref[k], y) - ctrl.K2 * (z2 - v_ref[k])
        tau = plant.saturate(ctrl.A_e_inv @ (a_ref[k] + nu - eta))
        y_prev = y
        for name, value in (("q", q), ("v", v), ("tau", tau), ("v_hat", z2), ("eta_hat", eta)):
            out[name].append(value)
        q, v, qdd = reference_step(plant, t[k], q, v, tau, Ts)
        out["qdd"].append(qdd)
    return {name: np.array(value) for name, value in out.items()}


def _paper_rr_plant(substeps=2):
    r = robot("rr")
    sc = arm_tracking_scenario(r, tuned=False)
    plant = Plant(
        r,
        model=sc.plant.model,
        friction=JointFriction.paper("literal"),
        disturbance=SinusoidalDisturbance.paper(),
        substeps=substeps,
    )
    return sc, plant


@pytest.mark.parametrize("name", ["rr", "ur5", "kinova"])  # kinova: continuous joints
def test_plant_step_is_bit_identical_to_plain_rk4(name):
    r = robot(name)
    plant = arm_tracking_scenario(r, substeps=3, tuned=False).plant
    rng = np.random.default_rng(3)
    q, v = r.home(), rng.normal(size=r.nv)
    for k in range(20):
        tau = rng.normal(size=r.nv) * 3.0
        lean = plant.step(0.1 + k * 1e-3, q, v, tau, 1e-3)
        plain = reference_step(plant, 0.1 + k * 1e-3, q, v, tau, 1e-3)
        for a, b in zip(lean, plain, strict=True):
            assert np.array_equal(a, b)
        q, v = lean[0], lean[1]


# The loop amplifies rounding differences slowly (on the kinova's light wrist fastest:
# 1e-12 relative after about 0.2 s), so the horizon is chosen per arm.
@pytest.mark.parametrize(("name", "duration"), [("rr", 1.0), ("ur5", 0.5), ("kinova", 0.15)])
def test_closed_loop_matches_the_plain_loop(name, duration):
    if name == "rr":
        sc, plant = _paper_rr_plant()
    else:
        sc = arm_tracking_scenario(robot(name), tuned=False)
        plant = sc.plant
    ctrl = RobustTrackingController(
        plant.robot,
        A_e=sc.A_e,
        estimator_gains=sc.estimator_gains,
        tracking_gains=sc.tracking_gains,
        Ts=sc.Ts,
    )
    res = simulate(plant, ctrl, sc.reference, duration=duration)
    plain = reference_run(plant, ctrl, sc.reference, duration, sc.Ts)
    for field, value in plain.items():
        got = getattr(res, field)
        scale = max(1.0, float(np.abs(value).max()))
        assert np.abs(got - value).max() <= 1e-12 * scale, field


def _decay_to_rest(v0, progress=None):
    """The RR arm without gravity, friction or disturbance, at rest with a tiny speed."""
    r = robot("rr")
    sc = arm_tracking_scenario(r, tuned=False)
    model = pin.Model(r.model)
    model.gravity.linear[:] = 0.0
    plant = Plant(r, model=model, substeps=2)
    rest = SinusoidalJointReference(r, np.zeros(r.nv), 1.0, center=np.zeros(r.nv))
    ctrl = RobustTrackingController(
        r,
        A_e=sc.A_e,
        estimator_gains=sc.estimator_gains,
        tracking_gains=TrackingGains.from_bandwidth(40.0),
        Ts=sc.Ts,
    )
    return simulate(plant, ctrl, rest, duration=5.0, v0=np.full(r.nv, v0), progress=progress)


@pytest.mark.parametrize("v0", [1e-190, 1e-300])
def test_numbers_decaying_to_zero_never_become_subnormal(v0):
    """A state decaying to rest is flushed to zero before it reaches subnormal numbers.

    Every signal decays towards zero, the worst case. Left alone it enters subnormal
    numbers (below 2.2e-308), where x86 arithmetic is some hundred times slower and
    gradual underflow sustains a limit cycle near 1e-305 (the run then cost twice as much
    per period to its end). The loop flushes states below 1e-200 to zero, so the records
    never hold a subnormal and the decay from 1e-190 is followed down to that level.
    """
    res = _decay_to_rest(v0)
    tiny = np.finfo(float).tiny
    for x in (res.q, res.v, res.v_hat, res.eta_hat, res.tau, res.qdd):
        assert not np.any((x != 0) & (np.abs(x) < tiny))  # no subnormal is ever recorded
        assert np.all(np.abs(x[-1000:]) < 1e-190)  # at rest (the flush's dead zone may leave
        # a limit cycle at its own 1e-200 scale: normal numbers, full speed)
    if v0 == 1e-190:  # the tiny but normal decay is simulated, not cut short
        assert 1e-200 <= np.abs(res.v[100:200]).min() < np.abs(res.v[100:200]).max() < 1e-185


@pytest.mark.benchmark
def test_no_late_slowdown_from_numbers_decaying_to_zero():
    """The last second of a decay to rest costs about what the first did (CPU time)."""
    marks = []
    _decay_to_rest(1e-300, progress=lambda f: marks.append((f, time.process_time())))
    f, w = np.array(marks).T
    rate = np.diff(w) / np.diff(f)  # CPU seconds (not wall: the machine is shared) per fraction
    early, late = np.sort(rate[:10])[:3].mean(), np.sort(rate[-10:])[:3].mean()
    assert late < 1.5 * early


def test_a_plant_is_immutable_and_replace_gives_a_consistent_copy():
    r = robot("rr")
    plant = Plant(r, substeps=2)
    q, v, tau = r.home(), np.array([0.5, -0.3]), np.zeros(2)
    plant.step(0.0, q, v, tau, 1e-3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        plant.friction = JointFriction.paper("sharp")
    plant = dataclasses.replace(plant, friction=JointFriction.paper("sharp"))
    assert np.array_equal(
        plant.step(0.0, q, v, tau, 1e-3)[2], reference_step(plant, 0.0, q, v, tau, 1e-3)[2]
    )
