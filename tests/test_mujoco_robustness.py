"""The robustness claim on MuJoCo plants, on a short horizon (the guide's table runs longer:
benchmarks/mujoco_robustness.py).

The robust law keeps A_e = diag(M⁻¹) of the nominal Pinocchio model and nothing else; the
MuJoCo twins add armature (half the joint's inertia), damping, frictionloss and joint-limit
constraints to the mass error and disturbances of the Pinocchio scenarios.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("mujoco", reason="MuJoCo is optional: pip install 'lumptrack[mujoco]'")

from lumptrack.sim.mujoco_plant import MujocoPlant  # noqa: E402
from lumptrack.studies.mujoco_study import (  # noqa: E402
    ARMATURE_RATIO,
    arm_controller,
    drive_effects,
    mujoco_arm_plant,
    paper_on_both_engines,
    run_arm_on_mujoco,
)
from lumptrack.studies.paper import paper_scenario, summary  # noqa: E402
from lumptrack.studies.scenarios import ROBOT_MATRIX, arm_tracking_scenario  # noqa: E402
from lumptrack.studies.sweep import Case, run_sweep  # noqa: E402

from conftest import robot  # noqa: E402

DURATION = 4.0  # [s], as test_robot_matrix.py
JOINT_BOUND = 25e-3  # [rad] the robot matrix's bounds (test_robot_matrix.py)
EE_BOUND = 15e-3  # [m]
BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@cache
def paper_runs():
    sc = paper_scenario(duration=10.0)
    return sc, paper_on_both_engines(sc, duration=3.0, controllers=("robust", "computed_torque"))


def test_paper_rr_on_mujoco_stays_within_twice_its_pinocchio_error():
    sc, runs = paper_runs()
    twin = runs["mujoco"]["robust"]
    assert np.all(twin.tau != 0)
    pin_mm = summary(runs["pinocchio"]["robust"], sc.robot)["rms_workspace_error_mm"]
    mj_mm = summary(twin, sc.robot)["rms_workspace_error_mm"]
    assert mj_mm <= 2.0 * pin_mm, (mj_mm, pin_mm)
    # and computed torque on the nominal model is far behind the robust law on both
    ct_mm = summary(runs["mujoco"]["computed_torque"], sc.robot)["rms_workspace_error_mm"]
    assert ct_mm > 20 * mj_mm, (ct_mm, mj_mm)


def test_the_arm_twin_keeps_the_plant_s_model_changes():
    import dataclasses

    from lumptrack.sim.plant import ModelChange, perturbed_model

    r = robot("ur5")
    sc = arm_tracking_scenario(r, duration=DURATION)
    payload = ModelChange(0.5, perturbed_model(r, mass_scale=1.4))
    sc = dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, changes=(payload,)))
    twin = mujoco_arm_plant(sc)
    assert [(c.time, c.model) for c in twin.changes] == [(0.5, payload.model)]
    assert twin.model is sc.plant.model


def test_the_twin_has_the_drive_effects_and_the_controller_none_of_them():
    r = robot("ur5")
    sc = arm_tracking_scenario(r, reference="duffing", duration=DURATION)
    twin = mujoco_arm_plant(sc)
    m = twin.mujoco_model()
    effects = drive_effects(r, sc.plant.friction)
    M_nominal = pin.crba(r.model, r.model.createData(), r.home())
    assert np.allclose(m.dof_armature, ARMATURE_RATIO * np.diag(M_nominal))
    assert np.array_equal(effects.armature, m.dof_armature)
    assert np.allclose(m.dof_damping, sc.plant.friction.viscous)
    assert np.allclose(m.dof_frictionloss, sc.plant.friction.coulomb + sc.plant.friction.stribeck)
    assert np.all(effects.frictionloss > 0) and twin.joint_limits
    ctrl = arm_controller(sc, "robust")
    assert np.array_equal(ctrl.A_e, sc.A_e)  # the nominal Pinocchio A_e, nothing else


@pytest.mark.parametrize("name", ROBOT_MATRIX)
def test_matrix_arm_on_mujoco_keeps_its_pinocchio_error_bound(name):
    row = run_arm_on_mujoco(Case(name, {"duration": DURATION}))
    assert row["rms_joint_error"] < JOINT_BOUND, row
    assert row["rms_ee_error"] < EE_BOUND, row


def test_computed_torque_and_the_ablation_degrade_on_mujoco():
    rows = {
        c: run_arm_on_mujoco(Case("ur5", {"duration": DURATION, "controller": c}))
        for c in ("robust", "no_eta", "computed_torque")
    }
    assert rows["computed_torque"]["rms_ee_error"] > 10 * rows["robust"]["rms_ee_error"]
    assert rows["no_eta"]["rms_ee_error"] > 10 * rows["robust"]["rms_ee_error"]


def test_a_sweep_runs_mujoco_cases_with_the_runner():
    import concurrent.futures

    cases = [Case("rr", {"duration": 1.5, "engine": e}) for e in ("pinocchio", "mujoco")]
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        table = run_sweep(cases, runner=run_arm_on_mujoco, executor=pool, progress=False)
    assert [row["status"] for row in table.rows] == ["ok", "ok"]
    assert all(row["rms_ee_error"] < EE_BOUND for row in table.rows)
    bad = run_sweep([Case("rr", {"engine": "bullet"})], runner=run_arm_on_mujoco,
                    executor=concurrent.futures.ThreadPoolExecutor(1), progress=False)  # fmt: skip
    assert bad.rows[0]["status"] == "failed" and "engine" in bad.rows[0]["error"]


def _module(name: str):
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_the_cost_benchmark_prints_every_variant(capsys):
    _module("mujoco_plant").main(["--arms", "rr", "--rounds", "1", "--duration", "0.05"])
    out = capsys.readouterr().out
    row = re.search(r"^\| rr \(2 joints\) \|" + r"\s*([\d.]+) \|" * 5 + "$", out, re.M)
    assert row is not None, out
    assert all(float(x) > 0 for x in row.groups())


def test_mujoco_plant_is_a_plant_for_simulate():
    sc = arm_tracking_scenario(robot("rr"), duration=1.0)
    twin = mujoco_arm_plant(sc)
    assert isinstance(twin, MujocoPlant)
    from lumptrack.sim.simulate import simulate

    result = simulate(twin, arm_controller(sc, "robust"), sc.reference, duration=0.2)
    assert np.all(np.isfinite(result.q)) and np.allclose(
        result.friction, result.v * sc.plant.friction.viscous
    )


def test_the_robustness_benchmark_prints_its_table(capsys):
    bench = _module("mujoco_robustness")
    bench.main(["--duration", "2.5", "--arms", "rr", "--workers", "1", "--breakdown"])
    out = capsys.readouterr().out
    paper_row = re.search(r"^\| rr \(paper\) \|.*\| ([\d.]+)× ≤ 2×: (met|NOT met) \|", out, re.M)
    assert paper_row is not None, out
    assert paper_row.group(2) == "met"
    arm_row = re.search(
        r"^\| rr \| ([\d.]+) / ([\d.]+) \| ([\d.]+) / ([\d.]+) \| met \|", out, re.M
    )
    assert arm_row is not None, out


def test_the_agreement_benchmark_prints_its_table(capsys):
    _module("mujoco_agreement").main(["--arms", "rr", "kinova", "--duration", "0.2"])
    out = capsys.readouterr().out
    rows = re.findall(
        r"^\| (\w+) \(.*\) \| ([\d.e+-]+) \| ([\d.e+-]+) \| ([\d.e+-]+) \|$", out, re.M
    )
    assert [r[0] for r in rows] == ["rr", "kinova"], out
    for _, m, b, gap in rows:
        assert float(m) < 1e-8 and float(b) < 1e-8 and float(gap) < 1e-6
