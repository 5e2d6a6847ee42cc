"""The A_e certificate over a task's region, and its prediction against simulation.

The global certificate samples the whole joint space and is rarely stable for a whole
arm; over the configurations the task visits it answers for the task. Its prediction is
checked against a step-by-step simulation of the frozen-pose loop (exact zero-order hold
of q̈ = M⁻¹(q*) τ, the estimator's own discretization, the law) for random gain sets on
every registry arm.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from lumptrack import RobustLawSettings
from lumptrack.control.controllers import TrackingGains, nominal_diagonal_A_e
from lumptrack.control.estimator import EstimatorGains, discretize
from lumptrack.control.tuning import (
    GLOBAL_REGION,
    _inverse_inertia,
    as_region,
    box_region,
    certify_A_e,
    closed_loop_matrix,
    frozen_loops,
    reference_region,
)
from lumptrack.errors import SettingsError
from lumptrack.model.robots import robot_names
from lumptrack.studies.scenarios import arm_tracking_scenario

from conftest import law, robot

TS = 1e-3
GAIN_SETS = 20
UNDECIDED = 8e-3  # |ρ − 1| below this is not decidable in the simulated 1000 samples


def test_batched_loops_are_the_loop_matrix_of_each_pose():
    rng = np.random.default_rng(3)
    n = 4
    X = rng.normal(size=(6, n, n))
    B = X @ X.transpose(0, 2, 1) + 0.1 * np.eye(n)
    A_e = np.diag(rng.uniform(0.5, 2.0, n))
    for delay in (0, 1):
        batch = frozen_loops(B, law(A_e, 500.0, 400.0, 40.0, TS), delay=delay)
        for b, loop in zip(B, batch, strict=True):
            expected = closed_loop_matrix(b, law(A_e, 500.0, 400.0, 40.0, TS), delay=delay)
            np.testing.assert_allclose(
                loop, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max()
            )


def test_the_global_certificate_says_it_is_global_and_a_region_says_what_it_is():
    ur5 = robot("ur5")
    sc = arm_tracking_scenario(ur5)
    glob = certify_A_e(ur5, sc.settings, samples=30)
    assert glob.is_global and glob.region == GLOBAL_REGION and "(global)" in glob.summary()
    task = certify_A_e(ur5, sc.settings, region=reference_region(ur5, sc.reference))
    assert not task.is_global and "reference's 80 samples" in task.summary()
    assert task.samples == 160  # the samples and as many displaced by the allowance
    box = box_region(ur5, ur5.home_theta - 0.1, ur5.home_theta + 0.1, samples=12)
    assert len(box.configurations) == 12 and "joint box" in box.description
    with pytest.raises(SettingsError, match="either configurations or region"):
        certify_A_e(ur5, sc.settings, region=box, configurations=box.configurations)
    with pytest.raises(SettingsError, match="lower ≤ upper"):
        box_region(ur5, ur5.home_theta + 0.1, ur5.home_theta - 0.1)
    with pytest.raises(SettingsError, match="region must be"):
        as_region(ur5, "everywhere")


def test_ur5_demo_is_stable_on_its_region_though_not_globally():
    """λ = 400, ω_c = 10 tracks on the UR5; the task's certificate says so, the global one not."""
    ur5 = robot("ur5")
    sc = arm_tracking_scenario(ur5, lam=400.0, omega_c=10.0)
    region = reference_region(ur5, sc.reference)
    task = certify_A_e(ur5, sc.settings, region=region)
    glob = certify_A_e(ur5, sc.settings)
    assert task.stable and task.margin > 0 and not glob.stable
    # the worst configuration is one of the region's, and its radius is the reported one
    assert any(np.allclose(task.worst_q, q) for q in region.configurations)
    # the tuned demo's settings are certified on the same region
    tuned = arm_tracking_scenario(ur5, tuned=True)
    assert certify_A_e(ur5, tuned.settings, region=tuned.tuning.region).stable


def test_the_papers_rr_scenario_is_stable_on_its_region():
    from lumptrack.studies.paper import paper_scenario

    ps = paper_scenario()
    cert = certify_A_e(ps.robot, ps.settings, region=reference_region(ps.robot, ps.reference))
    assert cert.stable and cert.margin > 0 and cert.g_margin > 1


def test_panda_at_lam_200_omega_20_about_home_is_unstable_as_the_run_shows():
    """The run grows from the start (tests/test_verdict.py); the task's certificate agrees."""
    panda = robot("panda")
    sc = arm_tracking_scenario(panda, lam=200.0, omega_c=20.0)
    cert = certify_A_e(panda, sc.settings, region=reference_region(panda, sc.reference))
    assert not cert.stable and cert.margin < 0
    assert panda.joint_names[cert.worst_joint] in panda.joint_names


def _simulate_frozen(B, A_e, lam, omega, steps=1000, seed=0):
    """Step the frozen loop state by state (no transition matrix); ‖x‖ at N/2 and N."""
    S, n = len(lam), B.shape[0]
    kappa = np.asarray(EstimatorGains(1.0).kappa)
    mats = [discretize(float(lam[s]), kappa, TS, "linear") for s in range(S)]
    Phi = np.array([m[0] for m in mats])  # (S, 3, 3): every joint has the set's λ
    Gam = np.array([m[1] for m in mats])
    A_inv = np.linalg.inv(A_e)  # (S, n, n)
    K1, K2 = omega**2, 2 * omega
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(S, n)) * 1e-3
    v = np.zeros((S, n))
    x = np.zeros((S, 3, n))
    x[:, 0] = q
    log_size = np.zeros(S)  # states rescaled every 50 samples, their log-size kept
    logs = []
    for k in range(steps):
        y = q
        tau = np.einsum("sij,sj->si", A_inv, -x[:, 2] - K1[:, None] * y - K2[:, None] * x[:, 1])
        acc = tau @ B.T
        q, v = q + TS * v + 0.5 * TS**2 * acc, v + TS * acc
        u = np.einsum("sij,sj->si", A_e, tau)
        inputs = np.stack([y, q - y, u], axis=1)  # (S, 3, n)
        x = np.einsum("sab,sbn->san", Phi, x) + np.einsum("sab,sbn->san", Gam, inputs)
        if (k + 1) % 50 == 0:
            size = np.sqrt(np.sum(q**2, 1) + np.sum(v**2, 1) * TS**2 + np.sum(x**2, (1, 2)))
            q, v, x = q / size[:, None], v / size[:, None], x / size[:, None, None]
            log_size += np.log(size)
            if k + 1 in (steps // 2, steps):
                logs.append(log_size.copy())
    norms = logs
    return norms[1] < norms[0]


@pytest.mark.parametrize("name", robot_names())
def test_certificate_prediction_agrees_with_the_simulated_frozen_loop(name):
    """Stable ⇔ the frozen-pose loop converges, for random gains and A_e about home."""
    r = robot(name)
    home = r.home()
    B = _inverse_inertia(r.model, r.model.createData(), home)
    # half the A_e about the nominal diagonal, half about the exact M⁻¹(home): both outcomes
    bases = (nominal_diagonal_A_e(r), B)
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    lams, omegas, A_es, predicted = [], [], [], []
    while len(lams) < GAIN_SETS:
        omega = float(np.exp(rng.uniform(np.log(15.0), np.log(60.0))))
        lam = min(omega * float(np.exp(rng.uniform(np.log(4.0), np.log(60.0)))), 2.0 / TS)
        A_e = bases[len(lams) % 2] * np.exp(rng.uniform(np.log(0.2), np.log(5.0)))
        settings = RobustLawSettings(
            A_e=A_e, estimator_gains=EstimatorGains(lam),
            tracking_gains=TrackingGains.from_bandwidth(omega), Ts=TS,
        )  # fmt: skip
        cert = certify_A_e(r, settings, configurations=[home], window=False)
        if abs(cert.spectral_radius - 1.0) < UNDECIDED:
            continue
        lams.append(lam)
        omegas.append(omega)
        A_es.append(A_e)
        predicted.append(cert.stable)
    converged = _simulate_frozen(B, np.array(A_es), np.array(lams), np.array(omegas))
    np.testing.assert_array_equal(converged, np.array(predicted))
    assert 0 < sum(predicted) < GAIN_SETS, "the gain sets must hold both outcomes"
