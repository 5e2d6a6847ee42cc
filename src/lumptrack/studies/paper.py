r"""The paper's RR example (Section 4) as one experiment: scenario, baselines, λ study.

:func:`paper_scenario` builds the experiment; every default below is our choice where
the paper prints nothing, and the reason is given with it (``docs/theory/paper-readings.md``):

- *Robot*: the generated RR URDF (``load_robot("rr")``), the paper's parameters. The
  controller is told nothing else about it except A_e.
- *True plant*: the URDF rigid body plus the paper's friction (eq. 2), the *literal*
  reading ``tanh(ω q̇)`` by default, the *sharp* reading ``tanh(q̇/ω)`` on request, and
  the 8 / 7 N·m sinusoidal disturbances at 1 rad/s. These are large for this arm: with
  P2 ≈ 0.011 kg·m², η on joint 2 is several hundred rad/s².
- *Substeps* of the plant's RK4 per period: 1 for the literal friction (the torque is
  held, the friction smooth, and RK4 at 1 ms is far below the arm's time scales) and 12
  for the sharp one, whose slope ∂B/∂q̇ ≈ 10³ N·m·s/rad on joint 2 makes it stiff at
  velocity reversals. :func:`substep_check` (``lumptrack paper --check-substeps``)
  measures how much doubling them moves the result.
- *Reference*: :class:`~lumptrack.references.rr_reference.RRDuffingReference` with
  c = (0.30, 0.25) m, S = 0.08 m, elbow up.
- *Initial state*: 0.05 rad above and 0.05 rad below the reference on joints 1 and 2,
  at rest (about 2.5 cm from the reference tip), so the transient is visible.
- *Sampling*: Ts = 1 ms, positions only (the ideal sensor).
- *A_e* = diag(M⁻¹) of the nominal URDF at the path's centre pose IK(c) (≈ diag(16.5,
  94.7) 1/(kg·m²)): positive and sign-consistent, no other model knowledge.
- *Tracking gains*: ω_c = 40 rad/s (K1 = 1600 1/s², K2 = 80 1/s): the error falls as
  1/ω_c², and 40 rad/s is still 25 times below the sampling rate.
- *Estimator*: λ = 1000 rad/s, κ = (3, 3, 1) (triple pole at −λ). The error falls
  about as 1/λ until it flattens at the sampling floor; λ·Ts = 1 leaves a wide margin
  to the sampled stability limit (the λ study of :func:`reproduce` and
  ``benchmarks/lambda_limit.py`` measure both; docs/guide/controllers.md gives the figures).
- *Payload variant* (``payload_mass > 0``): a point mass at the tip, picked up at
  ``payload_time`` (a :class:`~lumptrack.sim.plant.ModelChange`), with nothing retuned.

The baselines, under identical plant, reference, initial state and sampling
(:meth:`~lumptrack.studies.scenarios.Scenario.controllers`): the perfect controller (true
model, velocity and disturbance), the η̂ = 0 ablation (same estimator and law, η̂ not cancelled) and a
computed-torque controller on the URDF with a 30 % mass error and finite-difference
velocities.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from lumptrack import _deprecations
from lumptrack._compat import _UNSET, renamed
from lumptrack.control.controllers import RobustLawSettings, TrackingGains, nominal_diagonal_A_e
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import SettingsError, SimulationDivergedError
from lumptrack.model.robots import Robot, load_robot
from lumptrack.model.rr_arm import PAPER_RR, forward_kinematics, inverse_kinematics
from lumptrack.references.rr_reference import DEFAULT_CENTER, DEFAULT_SCALE, RRDuffingReference
from lumptrack.sim.disturbances import SinusoidalDisturbance
from lumptrack.sim.friction import JointFriction
from lumptrack.sim.metrics import tracking_metrics
from lumptrack.sim.plant import ModelChange, Payload, Plant, perturbed_model
from lumptrack.sim.simulate import SimulationResult
from lumptrack.studies.scenarios import Scenario

SUBSTEPS = {"literal": 1, "sharp": 12}
"""Plant RK4 substeps per period for each friction reading (module docstring)."""

TRANSIENT = 2.0
"""Initial window skipped by the paper's metrics [s]: the start transient of every run."""

INITIAL_OFFSET = (0.05, -0.05)
"""Initial joint offset from the reference [rad]."""

CONTROLLER_NAMES = ("robust", "perfect", "no_eta", "computed_torque")
"""The controllers :meth:`~lumptrack.studies.scenarios.Scenario.controllers` builds, in order."""


__getattr__ = _deprecations.old_attribute(__name__, "PaperScenario", Scenario, key="scenario-type")


def paper_scenario(
    *,
    friction_reading: str = "literal",
    lam: float = 1000.0,
    omega_c: float = 40.0,
    Ts: float = 1e-3,
    duration: float = 60.0,
    substeps: int | None = None,
    payload_mass: float = 0.0,
    payload_time: float = 5.0,
    mass_scale: float = 1.0,
    friction_scale: float = 1.0,
    friction=_UNSET,
    horizon=_UNSET,
) -> Scenario:
    """The paper's RR experiment with the defaults of the module docstring.

    Args:
        friction_reading: ``"literal"`` (default) or ``"sharp"`` reading of the paper's
            friction.
        lam: Estimator gain λ [rad/s].
        omega_c: Tracking bandwidth ω_c [rad/s] (K1 = ω_c², K2 = 2 ω_c).
        Ts: Control period [s].
        duration: Longest run the reference is prepared for [s].
        substeps: Plant RK4 substeps per period; default :data:`SUBSTEPS` [friction].
        payload_mass: Mass picked up at the tip [kg]; 0 for none.
        payload_time: When it is picked up [s].
        mass_scale: True link masses and inertias relative to the URDF (Monte Carlo draws;
            the controller's A_e stays that of the URDF).
        friction_scale: Factor on every friction coefficient of the true plant.
        friction: Deprecated name of ``friction_reading``.
        horizon: Deprecated name of ``duration``.

    Raises:
        SettingsError: An unknown friction reading or a negative payload.
    """
    friction = renamed("paper_scenario", "friction", "friction_reading", friction,
                       friction_reading, "literal")  # fmt: skip
    duration = renamed("paper_scenario", "horizon", "duration", horizon, duration, 60.0)
    if friction not in SUBSTEPS:
        raise SettingsError(f"friction_reading must be 'literal' or 'sharp', got {friction!r}")
    if not (np.isfinite(payload_mass) and payload_mass >= 0):
        raise SettingsError(f"payload_mass must be finite and ≥ 0 [kg], got {payload_mass}")
    if not (np.isfinite(payload_time) and payload_time >= 0):
        raise SettingsError(f"payload_time must be finite and ≥ 0 [s], got {payload_time}")
    if not (np.isfinite(friction_scale) and friction_scale >= 0):
        raise SettingsError(f"friction_scale must be finite and ≥ 0, got {friction_scale}")
    robot = load_robot("rr")
    true_model = robot.model if mass_scale == 1.0 else perturbed_model(robot, mass_scale=mass_scale)
    changes = ()
    if payload_mass > 0:
        loaded = perturbed_model(
            robot, mass_scale=mass_scale, payloads=[Payload("tip", payload_mass)]
        )
        changes = (ModelChange(payload_time, loaded),)
    plant = Plant(
        robot,
        model=true_model,
        friction=JointFriction.paper(friction).scaled(friction_scale),
        disturbance=SinusoidalDisturbance.paper(),
        substeps=SUBSTEPS[friction] if substeps is None else substeps,
        changes=changes,
    )
    reference = RRDuffingReference(duration=duration)
    q_mid = inverse_kinematics(np.asarray(DEFAULT_CENTER), PAPER_RR, elbow=reference.elbow)
    q0 = reference.sample(0.0).q + np.asarray(INITIAL_OFFSET)
    settings = RobustLawSettings(
        A_e=nominal_diagonal_A_e(robot.model, q_mid),
        estimator_gains=EstimatorGains(lam),
        tracking_gains=TrackingGains.from_bandwidth(omega_c),
        Ts=Ts,
    )
    return Scenario(
        robot=robot, plant=plant, reference=reference, settings=settings, q0=q0,
        v0=np.zeros(2), friction_reading=friction,
    )  # fmt: skip


def workspace_error(result: SimulationResult) -> np.ndarray:
    """Tip position error Y − Y_R in the arm's (x, z) plane [m], ``(N, 2)``."""
    return forward_kinematics(result.q, PAPER_RR) - forward_kinematics(result.q_ref, PAPER_RR)


def summary(result: SimulationResult, robot: Robot, *, transient: float = TRANSIENT) -> dict:
    """The issue's table row of one run, JSON-ready.

    Returns:
        ``rms_joint_error_rad`` (per joint), ``rms_workspace_error_mm``,
        ``max_workspace_error_mm``, ``rms_eta_error`` (per joint [rad/s²], ``None``
        without an estimate) and ``peak_torque_nm`` (per joint, whole run).
    """
    m = tracking_metrics(result, robot, transient=transient)
    return {
        "rms_joint_error_rad": m.rms_joint_error.tolist(),
        "rms_workspace_error_mm": m.rms_ee_error * 1e3,
        "max_workspace_error_mm": m.max_ee_error * 1e3,
        "rms_eta_error": None if m.rms_eta_error is None else m.rms_eta_error.tolist(),
        "peak_torque_nm": m.peak_torque.tolist(),
    }


LAMBDA_DURATION = 4.5
"""Simulated time of each λ study point [s]; its error is measured after a third of it.

Long enough to hold velocity reversals of both joints (t ≈ 3.16 s and 4.03 s), where
the sharp friction acts; shorter than the main runs to keep the study cheap.
"""

LAMBDAS = (125.0, 250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0, 16000.0)
"""λ values of the default study [rad/s]: doublings from λ·Ts = 0.125 to 16."""


@dataclass(frozen=True)
class LambdaPoint:
    """One point of the λ study.

    Attributes:
        lam: λ [rad/s].
        rms_workspace_error_mm: RMS workspace error after the transient [mm]; ``None``
            when the run diverged (beyond the sampled stability limit).
        diverged_at: Time of divergence [s], or ``None``.
    """

    lam: float
    rms_workspace_error_mm: float | None
    diverged_at: float | None = None


def lambda_study(
    scenario: Scenario,
    lambdas: Sequence[float] = LAMBDAS,
    *,
    duration: float = LAMBDA_DURATION,
    transient: float = LAMBDA_DURATION / 3,
    progress: Callable[[int, float], None] | None = None,
) -> list[LambdaPoint]:
    """RMS workspace error of the robust controller against λ at the scenario's Ts.

    Each point is a shorter run than the main one (``duration`` [s], error measured after
    ``transient`` [s]) to keep the study cheap; the points are comparable with each
    other, not with the main table. A run that diverges is recorded, not raised.

    Args:
        scenario: The experiment (its plant, reference, gains other than λ).
        lambdas: λ values [rad/s], > 0.
        duration: Simulated time per point [s].
        transient: Window skipped [s], shorter than ``duration``.
        progress: Called with (index of the point, fraction done of its run).
    """
    if not transient < duration:
        raise SettingsError(
            f"λ study transient ({transient} s) must be shorter than its duration ({duration} s)"
        )
    points = []
    for i, lam in enumerate(lambdas):
        report = None if progress is None else (lambda f, i=i: progress(i, f))
        try:
            result = scenario.run(scenario.robust(lam=lam), duration=duration, progress=report)
        except SimulationDivergedError as exc:
            points.append(LambdaPoint(float(lam), None, float(exc.time)))
            continue
        m = tracking_metrics(result, scenario.robot, transient=transient)
        points.append(LambdaPoint(float(lam), m.rms_ee_error * 1e3))
    return points


def decrease_per_doubling(points: Sequence[LambdaPoint]) -> list[tuple[float, float]]:
    """(λ, e(λ/2) / e(λ)) for consecutive doublings where both runs stayed stable."""
    out = []
    for a, b in zip(points[:-1], points[1:], strict=True):
        if a.rms_workspace_error_mm is None or b.rms_workspace_error_mm is None:
            continue
        if not np.isclose(b.lam, 2 * a.lam):
            continue
        out.append((b.lam, a.rms_workspace_error_mm / b.rms_workspace_error_mm))
    return out


@dataclass(frozen=True)
class SubstepCheck:
    """The robust run with the scenario's substeps and with twice as many.

    Attributes:
        base: :func:`summary` of the run with the scenario's substeps.
        doubled: :func:`summary` of the run with twice the substeps.
        rms_change: Relative change of the RMS workspace error.
        max_change: Relative change of the max workspace error.
    """

    base: dict
    doubled: dict
    rms_change: float
    max_change: float


def substep_check(
    scenario: Scenario, *, duration: float, transient: float = TRANSIENT
) -> SubstepCheck:
    """Run the robust controller with the scenario's plant substeps and with twice as many.

    The plant is accurate enough when the result barely moves (< 1 % for the
    sharp friction).
    """
    base = scenario.plant
    doubled = Plant(
        base.robot, model=base.model, friction=base.friction, disturbance=base.disturbance,
        torque_limits=base.torque_limits, substeps=2 * base.substeps, changes=base.changes,
    )  # fmt: skip
    rows = [
        summary(
            scenario.run(scenario.robust(), duration=duration, plant=plant),
            base.robot,
            transient=transient,
        )
        for plant in (base, doubled)
    ]

    def change(key: str) -> float:
        return abs(rows[1][key] / rows[0][key] - 1.0)

    return SubstepCheck(
        rows[0], rows[1], change("rms_workspace_error_mm"), change("max_workspace_error_mm")
    )


@dataclass(frozen=True, eq=False)
class Reproduction:
    """Every run of the reproduction and its λ study.

    Attributes:
        scenario: The experiment.
        results: Runs by controller name: :data:`CONTROLLER_NAMES` plus
            ``"robust_payload"`` when a payload variant was run.
        lambda_points: The λ study (empty when it was skipped).
        transient: Window skipped by the metrics [s].
        payload_mass: Mass of the payload variant [kg] (0: not run).
        payload_time: When the payload is picked up [s].
    """

    scenario: Scenario
    results: dict[str, SimulationResult]
    lambda_points: list[LambdaPoint]
    transient: float
    payload_mass: float
    payload_time: float

    def metrics(self) -> dict:
        """The JSON document of ``metrics.json`` (without ``format_version``).

        Keys: ``controllers.<name>`` (see :func:`summary`), ``lambda_sweep`` (a list of
        ``{"lambda", "rms_workspace_error_mm"}``; the error is ``null`` where the run
        diverged) and ``scenario`` (the settings that produced them).
        """
        s = self.scenario
        lam = s.estimator_gains.lam
        duration = float(len(self.results["robust"]) * s.Ts)
        return {
            "controllers": {
                name: summary(result, s.robot, transient=self.transient)
                for name, result in self.results.items()
            },
            "lambda_sweep": [
                {"lambda": p.lam, "rms_workspace_error_mm": p.rms_workspace_error_mm}
                for p in self.lambda_points
            ],
            "scenario": {
                "friction": s.friction_reading,
                "substeps": s.plant.substeps,
                "Ts_s": s.Ts,
                "duration_s": duration,
                "transient_s": self.transient,
                "lambda_rad_s": lam.tolist(),
                "kappa": list(s.estimator_gains.kappa),
                "K1": s.tracking_gains.K1.tolist(),
                "K2": s.tracking_gains.K2.tolist(),
                "A_e_diag": np.diag(s.A_e).tolist(),
                "q0_rad": s.q0.tolist(),
                "payload_kg": self.payload_mass,
                "payload_time_s": self.payload_time,
                "lambda_study_duration_s": min(LAMBDA_DURATION, duration),
            },
        }

    def table(self, metrics: dict | None = None) -> str:
        """The issue's table as fixed-width text (from ``metrics``, default :meth:`metrics`)."""
        head = (
            f"{'controller':<16} {'RMS joint err [rad]':>22} {'RMS ws [mm]':>11} "
            f"{'max ws [mm]':>11} {'RMS η err [rad/s²]':>20} {'peak τ [N·m]':>14}"
        )
        lines = [head, "-" * len(head)]
        metrics = self.metrics() if metrics is None else metrics
        for name, row in metrics["controllers"].items():
            joint = " ".join(f"{x:.2e}" for x in row["rms_joint_error_rad"])
            eta = (
                "—"
                if row["rms_eta_error"] is None
                else " ".join(f"{x:.3g}" for x in row["rms_eta_error"])
            )
            peak = " ".join(f"{x:.2f}" for x in row["peak_torque_nm"])
            lines.append(
                f"{name:<16} {joint:>22} {row['rms_workspace_error_mm']:>11.4f} "
                f"{row['max_workspace_error_mm']:>11.4f} {eta:>20} {peak:>14}"
            )
        return "\n".join(lines)


def reproduce(
    *,
    friction_reading: str = "literal",
    duration: float = 10.0,
    lambdas: Sequence[float] = LAMBDAS,
    payload_mass: float = 0.3,
    progress: Callable[[str, float], None] | None = None,
) -> Reproduction:
    """Run the paper scenario with every controller, the payload variant and the λ study.

    Args:
        friction_reading: ``"literal"`` or ``"sharp"``.
        duration: Simulated time of each main run [s]; the metrics skip
            ``min(2 s, duration / 2)``.
        lambdas: λ values of the study [rad/s] (each run :data:`LAMBDA_DURATION`, or
            ``duration`` if shorter); empty to skip it.
        payload_mass: Tip payload picked up at ``duration / 2`` by the robust controller
            with nothing retuned [kg]; 0 skips the variant.
        progress: Called with (label, fraction done of that run).
    """
    duration = float(duration)
    if not (np.isfinite(duration) and duration > 0):
        raise SettingsError(f"duration must be finite and > 0 [s], got {duration}")
    if not (np.isfinite(payload_mass) and payload_mass >= 0):
        raise SettingsError(f"payload_mass must be finite and ≥ 0 [kg], got {payload_mass}")
    longest = max(duration, LAMBDA_DURATION) + 1.0
    scenario = paper_scenario(friction_reading=friction_reading, duration=longest)

    def reporter(label: str):
        return None if progress is None else (lambda f: progress(label, f))

    results = {
        name: scenario.run(controller, duration=duration, progress=reporter(name))
        for name, controller in scenario.controllers().items()
    }
    payload_time = duration / 2
    if payload_mass > 0:
        loaded = paper_scenario(
            friction_reading=friction_reading, duration=longest, payload_mass=payload_mass,
            payload_time=payload_time,
        )  # fmt: skip
        results["robust_payload"] = loaded.run(
            loaded.robust(name="robust_payload"), duration=duration,
            progress=reporter("robust_payload"),
        )  # fmt: skip
    points = []
    if len(lambdas):
        lam_duration = min(LAMBDA_DURATION, duration)
        points = lambda_study(
            scenario, lambdas, duration=lam_duration, transient=lam_duration / 3,
            progress=None if progress is None
            else (lambda i, f: progress(f"λ = {lambdas[i]:g}", f)),
        )  # fmt: skip
    return Reproduction(
        scenario=scenario,
        results=results,
        lambda_points=points,
        transient=min(TRANSIENT, duration / 2),
        payload_mass=float(payload_mass),
        payload_time=payload_time,
    )


__all__ = [
    "CONTROLLER_NAMES",
    "DEFAULT_CENTER",
    "DEFAULT_SCALE",
    "LAMBDAS",
    "LambdaPoint",
    "Reproduction",
    "Scenario",
    "decrease_per_doubling",
    "lambda_study",
    "paper_scenario",
    "reproduce",
    "SubstepCheck",
    "substep_check",
    "summary",
    "workspace_error",
]


def run_paper_case(case) -> dict[str, float]:
    """Run the paper scenario for one sweep case (robot "rr").

    The case is a :class:`~lumptrack.studies.sweep.Case`.

    Parameters understood: the keywords of :func:`paper_scenario` (``mass_scale``,
    ``friction_scale``, ``lam`` [rad/s], ``omega_c`` [rad/s], ``friction_reading``, ...),
    and the run's ``duration`` [s] (default 10) and ``transient`` [s] (default 2).
    The robust controller keeps the scenario's A_e: nothing is retuned.

    Returns:
        ``rms_workspace_error_mm``, ``max_workspace_error_mm`` and ``peak_torque_nm``
        (worst joint).

    Raises:
        SettingsError: Another robot than "rr", or an unknown parameter.
        SimulationDivergedError: The run diverged.
    """
    from lumptrack.studies.sweep import case_parameters

    if case.robot != "rr":
        raise SettingsError(f"run_paper_case runs the RR paper scenario, got robot {case.robot!r}")
    kwargs, run = case_parameters(
        case, paper_scenario, run={"duration": 10.0, "transient": TRANSIENT},
        runner="run_paper_case",
    )  # fmt: skip
    duration, transient = run["duration"], run["transient"]
    scenario = paper_scenario(duration=duration + 1.0, **kwargs)
    result = scenario.run(scenario.robust(), duration=duration)
    row = summary(result, scenario.robot, transient=transient)
    return {
        "rms_workspace_error_mm": row["rms_workspace_error_mm"],
        "max_workspace_error_mm": row["max_workspace_error_mm"],
        "peak_torque_nm": max(row["peak_torque_nm"]),
    }


run_paper_case.units = {
    "rms_workspace_error_mm": "mm",
    "max_workspace_error_mm": "mm",
    "peak_torque_nm": "N m",
    "payload_mass": "kg",
    "payload_time": "s",
}  # the units of its sweep columns, read by run_sweep
