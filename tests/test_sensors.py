"""Measurement models: each does what it says, reproducibly, and refuses bad settings."""

from __future__ import annotations

import numpy as np
import pytest

from lumptrack import EstimatorGains, Plant, RobustTrackingController, TrackingGains, simulate
from lumptrack.control.controllers import nominal_diagonal_A_e
from lumptrack.errors import SettingsError
from lumptrack.references.trajectories import SinusoidalJointReference
from lumptrack.sim.sensors import DelayedSensor, NoisySensor, QuantizedSensor, SensorChain

from conftest import robot


def random_configurations(r, n, seed=0):
    rng = np.random.default_rng(seed)
    return [r.configuration(rng.uniform(-3.0, 3.0, r.nv)) for _ in range(n)]


def test_16_bit_encoder_rounds_to_whole_counts_within_half_a_count():
    rr = robot("rr")
    sensor = QuantizedSensor.from_bits(rr, 16)
    delta = 2 * np.pi / 2**16
    np.testing.assert_allclose(sensor.resolution, [delta, delta])
    for q in random_configurations(rr, 50):
        y = sensor.measure(0.0, q)
        counts = y / delta
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
        assert np.all(np.abs(y - q) <= delta / 2 + 1e-12)
        np.testing.assert_array_equal(sensor.measure(0.0, y), y)  # idempotent


def test_quantizer_per_joint_counts_and_zero_mean_error():
    rr = robot("rr")
    sensor = QuantizedSensor(rr, [1000, 360])
    rng = np.random.default_rng(3)
    q = rng.uniform(-1, 1, (4000, 2))
    errors = np.array([sensor.measure(0.0, qi) - qi for qi in q])
    delta = 2 * np.pi / np.array([1000, 360])
    assert np.all(np.abs(errors) <= delta / 2 + 1e-12)
    # uniform quantization error: mean 0, std Δ/√12
    assert np.all(np.abs(errors.mean(axis=0)) < 0.05 * delta)
    np.testing.assert_allclose(errors.std(axis=0), delta / np.sqrt(12), rtol=0.05)


def test_quantizer_on_continuous_joints_quantizes_the_angle():
    kinova = robot("kinova")
    sensor = QuantizedSensor(kinova, 4096)
    delta = 2 * np.pi / 4096
    for q in random_configurations(kinova, 10):
        y = sensor.measure(0.0, q)
        theta = kinova.joint_coordinates(y)
        np.testing.assert_allclose(theta / delta, np.round(theta / delta), atol=1e-6)
        for j in kinova.joints:
            if j.kind == "continuous":
                assert np.hypot(*y[j.idx_q : j.idx_q + 2]) == pytest.approx(1.0)
        err = np.abs(kinova.joint_coordinates(q) - theta)
        assert np.all(np.minimum(err, 2 * np.pi - err) <= delta / 2 + 1e-9)


def test_prismatic_joints_need_counts_per_meter():
    panda = robot("panda_with_finger")
    with pytest.raises(SettingsError, match="counts_per_meter"):
        QuantizedSensor(panda, 2**16)
    sensor = QuantizedSensor(panda, 2**16, counts_per_meter=1e5)
    assert sensor.resolution[-1] == pytest.approx(1e-5)
    assert sensor.resolution[0] == pytest.approx(2 * np.pi / 2**16)


@pytest.mark.parametrize("counts", [0, -100, np.nan, [100, 200, 300]])
def test_bad_counts_are_refused(counts):
    with pytest.raises(SettingsError, match="counts_per_revolution"):
        QuantizedSensor(robot("rr"), counts)


def test_bad_bits_are_refused():
    with pytest.raises(SettingsError, match="bits"):
        QuantizedSensor.from_bits(robot("rr"), 0)


def test_noise_has_the_stated_std_and_replays_after_reset():
    rr = robot("rr")
    sensor = NoisySensor(rr, [1e-4, 3e-4], seed=7)
    q = np.array([0.3, -0.2])
    first = np.array([sensor.measure(0.0, q) for _ in range(20000)]) - q
    np.testing.assert_allclose(first.std(axis=0), [1e-4, 3e-4], rtol=0.03)
    np.testing.assert_allclose(first.mean(axis=0), 0.0, atol=1e-5)
    assert abs(np.corrcoef(first.T)[0, 1]) < 0.03  # independent joints
    sensor.reset()
    again = np.array([sensor.measure(0.0, q) for _ in range(20000)]) - q
    np.testing.assert_array_equal(first, again)
    other = NoisySensor(rr, [1e-4, 3e-4], seed=8)
    assert not np.allclose(other.measure(0.0, q), q + first[0])


def test_zero_noise_is_exact_and_continuous_joints_stay_on_the_circle():
    kinova = robot("kinova")
    q = random_configurations(kinova, 1)[0]
    np.testing.assert_allclose(NoisySensor(kinova, 0.0).measure(0.0, q), q)
    y = NoisySensor(kinova, 0.05, seed=1).measure(0.0, q)
    for j in kinova.joints:
        if j.kind == "continuous":
            assert np.hypot(*y[j.idx_q : j.idx_q + 2]) == pytest.approx(1.0)


@pytest.mark.parametrize(("std", "seed"), [(-1e-4, 0), (np.nan, 0), (1e-4, -1), (1e-4, 1.5)])
def test_bad_noise_settings_are_refused(std, seed):
    with pytest.raises(SettingsError):
        NoisySensor(robot("rr"), std, seed=seed)


def test_delay_returns_the_sample_d_periods_ago():
    sensor = DelayedSensor(3)
    inputs = [np.array([float(k), -float(k)]) for k in range(10)]
    outputs = [sensor.measure(0.001 * k, q) for k, q in enumerate(inputs)]
    for k, y in enumerate(outputs):
        np.testing.assert_array_equal(y, inputs[max(k - 3, 0)])
    sensor.reset()
    np.testing.assert_array_equal(sensor.measure(0.0, inputs[5]), inputs[5])
    zero = DelayedSensor(0)
    np.testing.assert_array_equal(zero.measure(0.0, inputs[4]), inputs[4])


@pytest.mark.parametrize("delay", [-1, 1.5, True])
def test_bad_delay_is_refused(delay):
    with pytest.raises(SettingsError, match="delay"):
        DelayedSensor(delay)


def test_chain_applies_stages_in_order_and_resets_them():
    rr = robot("rr")
    quantize = QuantizedSensor(rr, 1000)
    chain = SensorChain(NoisySensor(rr, 1e-3, seed=2), quantize, DelayedSensor(1))
    q = [np.array([0.1 * k, 0.2]) for k in range(5)]
    out = [chain.measure(0.0, qk) for qk in q]
    noise = NoisySensor(rr, 1e-3, seed=2)
    expected = [quantize.measure(0.0, noise.measure(0.0, qk)) for qk in q]
    np.testing.assert_array_equal(out[0], expected[0])
    for k in range(1, 5):
        np.testing.assert_array_equal(out[k], expected[k - 1])
    chain.reset()
    np.testing.assert_array_equal(chain.measure(0.0, q[0]), expected[0])
    with pytest.raises(SettingsError, match="Sensor"):
        SensorChain()
    with pytest.raises(SettingsError, match="Sensor"):
        SensorChain(quantize, "noise")


def test_simulate_sees_the_delayed_noisy_measurement_and_replays_it():
    rr = robot("rr")
    plant = Plant(rr)
    reference = SinusoidalJointReference(rr, [0.2, 0.2], [2.0, 3.0])
    A_e = nominal_diagonal_A_e(rr)

    def run(sensor):
        controller = RobustTrackingController(
            rr,
            A_e=A_e,
            estimator_gains=EstimatorGains(300.0),
            tracking_gains=TrackingGains.from_bandwidth(10.0),
            Ts=1e-3,
        )
        return simulate(plant, controller, reference, duration=0.1, sensor=sensor)

    delayed = run(DelayedSensor(2))
    np.testing.assert_array_equal(delayed.y[2:], delayed.q[:-2])
    np.testing.assert_array_equal(delayed.y[:2], delayed.q[[0, 0]])
    sensor = NoisySensor(rr, 1e-4, seed=5)
    a, b = run(sensor), run(sensor)
    np.testing.assert_array_equal(a.y, b.y)  # simulate resets the seed: same run twice
    np.testing.assert_array_equal(a.tau, b.tau)
    assert 0.5e-4 < np.std(a.y - a.q) < 2e-4
