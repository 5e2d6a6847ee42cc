"""The verdict of a run: tracked or not, and why, from the run's evidence in time order.

Each case is a run whose cause is known by construction: gains unstable for the arm
(the Panda at λ = 200, ω_c = 20 about its home), λ beyond the largest stable λ (the RR at
λ = 20000 with torque limits that keep it from diverging), torque limits below what the
task needs, and a steady error from too low a bandwidth.
"""

from __future__ import annotations

import copy
import warnings
from functools import cache

import numpy as np
import pytest

from lumptrack import cli
from lumptrack.errors import SaturationWarning
from lumptrack.sim.diagnosis import GROWTH_FACTOR, error_envelope, saturation_onset
from lumptrack.sim.metrics import VERDICT_CAUSES, tracking_metrics
from lumptrack.sim.plant import Plant
from lumptrack.sim.simulate import simulate
from lumptrack.studies.scenarios import arm_tracking_scenario

from conftest import robot


def _limited(sc, limits):
    p = sc.plant
    return Plant(
        sc.robot, model=p.model, friction=p.friction, disturbance=p.disturbance, substeps=2,
        torque_limits=np.asarray(limits, dtype=float),
    )  # fmt: skip


@cache
def _run(name, lam, omega_c, duration, limits=None, tuned=False):
    r = robot(name)
    sc = arm_tracking_scenario(r, lam=lam, omega_c=omega_c, duration=duration, tuned=tuned)
    plant = sc.plant if limits is None else _limited(sc, limits)
    controller = sc.robust()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = simulate(plant, controller, sc.reference, duration=duration)
    m = tracking_metrics(result, r, transient=1.0, controller=controller)
    return result, m, [w for w in caught if issubclass(w.category, SaturationWarning)]


def test_envelope_finds_a_growing_oscillation_and_not_a_steady_one():
    t = np.arange(0, 3, 1e-3)
    amplitude = np.array([0.1])
    growing = (1e-3 * np.exp(2.0 * t) * np.sin(23 * t))[:, None]
    env = error_envelope(t, growing, amplitude, tolerance=0.1)
    assert env.growing and env.growth >= GROWTH_FACTOR
    # it first exceeds 10 % of 0.1 rad (1e-2) where 1e-3 e^{2t} does: t = ln(10)/2
    assert env.exceeded_at == pytest.approx(np.log(10) / 2, abs=0.2)
    steady = (0.05 * np.sin(23 * t))[:, None]  # 50 % of the amplitude, never growing
    env = error_envelope(t, steady, amplitude, tolerance=0.1)
    assert not env.growing and env.exceeded_at == 0.0


def test_saturation_onset_is_the_first_clipped_sample():
    t = np.arange(5) * 0.1
    command = np.array([[1.0], [2.0], [5.0], [1.0], [9.0]])
    tau = np.minimum(command, 4.0)
    assert saturation_onset(t, tau, command) == pytest.approx(0.2)
    assert saturation_onset(t, command, command) is None


def test_a_tracking_run_is_tracked():
    _, m, _ = _run("rr", 400.0, 10.0, 2.0)
    assert m.verdict.tracked and m.verdict.cause == "tracked"
    assert m.verdict.relative_error < 0.1
    assert m.verdict.summary().startswith("verdict: tracked")


def test_panda_at_lam_200_omega_20_is_the_gains_not_the_limits():
    """The oscillation grows from the start; the clipping comes later: the gains."""
    result, m, saturation = _run("panda", 200.0, 20.0, 3.0)
    v = m.verdict
    assert not v.tracked and v.cause == "gains"
    assert v.saturation_onset is not None and v.growth_onset < v.saturation_onset
    assert "the gains are unstable for this arm, not the limits" in v.reason
    assert v.suggestion.startswith("the tuner chooses λ = ")
    # the run's SaturationWarning no longer blames the limits
    assert saturation, "the run clips the torque"
    message = str(saturation[0].message)
    assert "the gains are unstable for this arm, not the limits" in message
    assert "come from the limits" not in message


def test_lambda_beyond_its_limit_is_named_not_the_limits():
    """RR, λ = 20000: beyond the largest stable λ; the torque limits keep the run bounded."""
    _, m, saturation = _run("rr", 20000.0, 20.0, 2.0, limits=(20.0, 10.0))
    v = m.verdict
    assert not v.tracked and v.cause == "lambda"
    assert "beyond the largest stable λ of its sampled loop" in v.reason
    assert saturation and "beyond the largest stable λ" in str(saturation[0].message)


def test_limits_below_the_task_are_the_limits():
    _, m, saturation = _run("rr", None, None, 2.0, limits=(1.5, 0.5), tuned=True)
    v = m.verdict
    assert not v.tracked and v.cause == "saturation"
    assert (
        v.saturation_onset == 0.0
        and v.growth_onset is None
        or (v.growth_onset >= v.saturation_onset)
    )
    assert "the limits are the likely cause" in str(saturation[0].message)


def test_a_steady_error_is_named_as_such():
    """The double pendulum at λ = 400, ω_c = 10: 13 % of its amplitude, steady."""
    _, m, _ = _run("double_pendulum", 400.0, 10.0, 3.0)
    v = m.verdict
    assert v.cause in VERDICT_CAUSES
    assert not v.tracked and v.cause == "error" and v.relative_error > 0.1
    assert v.growth_onset is None and v.saturation_onset is None


def test_a_clip_or_two_does_not_make_the_limits_the_cause():
    """The same steady error with a few clipped samples is still an error; with clipping
    on a tenth of the measured window it is the limits."""
    result, _, _ = _run("double_pendulum", 400.0, 10.0, 3.0)
    r = robot("double_pendulum")

    def clipped(share):
        run = copy.copy(result)
        run.tau = result.tau.copy()
        rows = np.flatnonzero(result.t >= 1.5)[: max(1, int(share * np.sum(result.t >= 1.0)))]
        run.tau[rows, 0] = 0.5 * result.tau_command[rows, 0]
        return tracking_metrics(run, r, transient=1.0).verdict

    few = clipped(0.0)  # one sample
    assert few.saturation_onset == pytest.approx(1.5, abs=1e-3)
    assert not few.tracked and few.cause == "error", few.reason
    many = clipped(0.1)
    assert not many.tracked and many.cause == "saturation" and "10%" in many.reason, many.reason


def test_absolute_tolerances_are_part_of_the_verdict():
    result, m, _ = _run("rr", 400.0, 10.0, 2.0)
    r = robot("rr")
    strict = tracking_metrics(result, r, transient=1.0, joint_tolerance=1e-4)
    assert m.verdict.tracked and not strict.verdict.tracked
    assert "joint error above 0.1 mrad" in strict.verdict.reason


def test_demo_prints_the_verdict_and_exits_3_when_the_arm_does_not_track(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("always")  # as on a command line: printed, not raised
        code = cli.main(
            ["demo", "--robot", "panda", "--duration", "3", "--lam", "200", "--omega-c", "20"]
        )
    captured = capsys.readouterr()
    out = captured.out
    warned = [line for line in captured.err.splitlines() if line.startswith("lumptrack: warning:")]
    # the clipping is reported, with the evidence that the gains came first
    (clipped,) = [line for line in warned if "clipped at the effort limits" in line]
    assert "already growing" in clipped and "before the first clipping" in clipped
    # the gains given are outside the certified region: by how much, and the tuner's choice
    (outside,) = [line for line in warned if "outside the certified region" in line]
    assert "spectral radius 1.0" in outside and "the tuner would choose" in outside
    assert code == cli.EXIT_NOT_TRACKED == 3
    assert "verdict: NOT TRACKED (gains)" in out and "the tuner chooses" in out


def test_demo_with_defaults_tracks_and_exits_0(capsys):
    assert cli.main(["demo", "--robot", "rr", "--duration", "2"]) == 0
    out = capsys.readouterr().out
    assert "(tuned)" in out and "verdict: tracked" in out
    assert "certificate on the reference's" in out
