"""One settings object as the main input; the old call forms through one deprecation table.

Each new settings path gives the bits of the old unpacked path, each old form warns with
what to write instead (the table's entry), and a result keeps its settings across a file.
"""

from __future__ import annotations

import json
import warnings
import zipfile

import numpy as np
import pytest

import lumptrack as lt
from lumptrack import _deprecations
from lumptrack.control.c_export import c_source
from lumptrack.control.controllers import (
    ComputedTorqueController,
    PerfectController,
    RobustLawSettings,
    RobustTrackingController,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.control.tuning import (
    certify_A_e,
    closed_loop_matrix,
    frozen_loops,
    propose_diagonal_A_e,
)
from lumptrack.errors import ResultFileError, SettingsError
from lumptrack.sim.diagnosis import divergence_causes, lambda_beyond_limit
from lumptrack.sim.plant import Plant
from lumptrack.studies.scenarios import Scenario, arm_tracking_scenario

from conftest import law, robot

TS = 1e-3
M_INV = np.array([[20.0, -41.7], [-41.7, 176.0]])


def _settings(r, lam=400.0, omega_c=20.0, hold="linear"):
    return RobustLawSettings(
        A_e=nominal_diagonal_A_e(r), estimator_gains=EstimatorGains(lam),
        tracking_gains=TrackingGains.from_bandwidth(omega_c), Ts=TS, hold=hold,
    )  # fmt: skip


def _old(message_part):
    return pytest.warns(DeprecationWarning, match=message_part)


def test_every_entry_of_the_table_says_what_to_write_instead():
    fields = {"where": "f", "given": "a", "keywords": "a=...", "old": "A_e, lam", "new": "s"}
    for key in _deprecations.OLD_FORMS:
        text = _deprecations.message(key, **fields)
        assert " is deprecated: write " in text and text.endswith("next release"), key
    with pytest.warns(DeprecationWarning, match="is deprecated: write f") as caught:
        _deprecations.warn("simulate-Ts", where="f", stacklevel=2)
    assert caught[0].filename == __file__  # the caller's line, not the table's


def test_loop_matrices_from_settings_are_the_bits_of_the_old_unpacked_form():
    A_e = np.diag([0.05, 0.01])
    lam, K1, K2 = np.array([900.0, 700.0]), np.array([400.0, 900.0]), np.array([40.0, 60.0])
    settings = law(A_e, lam, K1, K2, TS, kappa=(4.0, 5.0, 2.0), hold="zero")
    for delay in (0, 2):
        new = closed_loop_matrix(M_INV, settings, delay=delay, damping=[0.3, 0.1])
        with _old(r"closed_loop_matrix\(\.\.\., A_e, lam, K1, K2, Ts, kappa=\.\.\., hold=\.\.\.\)"):
            old = closed_loop_matrix(M_INV, A_e, lam, K1, K2, TS, kappa=(4.0, 5.0, 2.0),
                                     hold="zero", delay=delay, damping=[0.3, 0.1])  # fmt: skip
        assert np.array_equal(new, old)
    B = np.stack([M_INV, 2 * M_INV, 0.5 * M_INV, M_INV.T, 3 * M_INV])
    with _old("write frozen_loops\\(B, settings\\)"):
        old = frozen_loops(B, A_e, lam, K1, K2, TS, kappa=(4.0, 5.0, 2.0), hold="zero")
    assert np.array_equal(frozen_loops(B, settings), old)
    with pytest.raises(SettingsError, match="not both"):
        closed_loop_matrix(M_INV, settings, hold="zero")
    with pytest.raises(SettingsError, match="needs settings=.*K2=..."):
        closed_loop_matrix(M_INV, A_e, lam, K1)


def test_frozen_loop_statespace_from_settings_is_the_old_form():
    pytest.importorskip("control")
    from lumptrack.control.statespace import frozen_loop_statespace

    A_e = np.diag([0.05, 0.01])
    settings = law(A_e, 500.0, 400.0, 40.0, TS)
    new = frozen_loop_statespace(M_INV, settings)
    with _old("frozen_loop_statespace"):
        old = frozen_loop_statespace(M_INV, A_e, 500.0, 400.0, 40.0, TS)
    for name in ("A", "B", "C", "D"):
        assert np.array_equal(getattr(new, name), getattr(old, name))


def test_certificate_from_settings_is_the_old_keyword_and_positional_forms():
    r = robot("rr")
    settings = _settings(r, hold="zero")
    new = certify_A_e(r, settings, samples=12)
    old_keywords = dict(A_e=settings.A_e, estimator_gains=settings.estimator_gains,
                        tracking_gains=settings.tracking_gains, Ts=TS, hold="zero")  # fmt: skip
    with _old(r"certify_A_e\(\.\.\., A_e=\.\.\., estimator_gains=\.\.\.,.* is deprecated"):
        by_name = certify_A_e(r, **old_keywords, samples=12)
    with _old("certify_A_e"):
        by_position = certify_A_e(r, settings.A_e, settings.estimator_gains,
                                  settings.tracking_gains, TS, hold="zero", samples=12)  # fmt: skip
    for old in (by_name, by_position):
        assert old.spectral_radius == new.spectral_radius and old.g_window == new.g_window
        assert np.array_equal(old.worst_q, new.worst_q) and old.summary() == new.summary()


def test_positional_settings_go_through_the_table_and_keyword_only_is_real():
    import inspect

    r = robot("rr")
    for function in (RobustTrackingController.__init__, PerfectController.__init__,
                     ComputedTorqueController.__init__, propose_diagonal_A_e):  # fmt: skip
        kinds = [p.kind for p in inspect.signature(function).parameters.values()]
        assert inspect.Parameter.VAR_POSITIONAL not in kinds, function
    tracking = TrackingGains.from_bandwidth(10.0)
    with _old(r"ComputedTorqueController\(\.\.\., tracking_gains=\.\.\., Ts=\.\.\.\), passing"):
        old = ComputedTorqueController(r, tracking, TS)
    new = ComputedTorqueController(r, tracking_gains=tracking, Ts=TS)
    assert np.array_equal(old.K1, new.K1) and old.Ts == new.Ts
    with _old("PerfectController"):
        PerfectController(Plant(r), tracking)
    with pytest.raises(SettingsError, match="both by position and by name"):
        ComputedTorqueController(r, tracking, tracking_gains=tracking, Ts=TS)
    gains = EstimatorGains(400.0)
    with _old("propose_diagonal_A_e"):
        old_A_e, _ = propose_diagonal_A_e(r, gains, tracking, TS, samples=4)
    new_A_e, _ = propose_diagonal_A_e(r, estimator_gains=gains, tracking_gains=tracking, Ts=TS,
                                      samples=4)  # fmt: skip
    assert np.array_equal(old_A_e, new_A_e)


def test_diagnosis_from_settings_is_the_old_unpacked_form():
    r = robot("rr")
    settings = _settings(r, lam=9000.0, omega_c=40.0)  # λ beyond its sampled limit
    with _old("lambda_beyond_limit"):
        old = lambda_beyond_limit(np.full(2, 9000.0), TS, np.full(2, 1600.0), np.full(2, 80.0),
                                  (3.0, 3.0, 1.0), "linear")  # fmt: skip
    assert lambda_beyond_limit(settings) == old and old[0] == 0
    separate = dict(A_e=settings.A_e, lam=np.full(2, 9000.0), Ts=TS, K1=np.full(2, 1600.0),
                    K2=np.full(2, 80.0), kappa=(3.0, 3.0, 1.0))  # fmt: skip
    q = r.home()
    assert divergence_causes(r.model, q, r.joint_names, settings=settings) == divergence_causes(
        r.model, q, r.joint_names, **separate
    )
    with pytest.raises(SettingsError, match="not both"):
        divergence_causes(r.model, q, r.joint_names, settings=settings, A_e=settings.A_e)


def test_simulate_takes_the_controllers_period_and_the_redundant_Ts_warns():
    sc = arm_tracking_scenario(robot("rr"), tuned=False)
    new = lt.simulate(sc.plant, sc.robust(), sc.reference, duration=0.05)
    with _old(r"simulate\(\.\.\., Ts=\.\.\.\) with a controller that has its own period"):
        old = lt.simulate(sc.plant, sc.robust(), sc.reference, duration=0.05, Ts=sc.Ts)
    for name in lt.SimulationResult._ARRAYS:
        assert np.array_equal(getattr(new, name), getattr(old, name)), name
    with pytest.raises(SettingsError, match="leave Ts out"):
        lt.simulate(sc.plant, sc.robust(), sc.reference, duration=0.05, Ts=2e-3)
    with _old("simulate_batch"):
        lt.simulate_batch([lt.BatchCase(sc.plant, sc.robust(), sc.reference)] * 2,
                          duration=0.02, Ts=sc.Ts)  # fmt: skip


def test_one_scenario_type_and_its_old_names_warn():
    from lumptrack.studies import paper, scenarios
    from lumptrack.studies.paper import paper_scenario

    ps = paper_scenario(duration=1.0)
    sc = arm_tracking_scenario(robot("rr"), tuned=False)
    assert type(ps) is type(sc) is Scenario
    for module, name in ((scenarios, "ArmScenario"), (paper, "PaperScenario")):
        with _old(f"{name} is deprecated: write lumptrack.studies.scenarios.Scenario"):
            assert getattr(module, name) is Scenario
    # the controllers a scenario builds from its settings are the old keyword-built ones
    for scenario, lam in ((ps, None), (ps, 700.0), (sc, None)):
        old = RobustTrackingController(
            scenario.robot, A_e=scenario.A_e,
            estimator_gains=scenario.estimator_gains if lam is None else EstimatorGains(lam),
            tracking_gains=scenario.tracking_gains, Ts=scenario.Ts,
        )  # fmt: skip
        new = scenario.robust(lam=lam)
        assert np.array_equal(new.law_parameters, old.law_parameters)
        assert np.array_equal(new.estimator.coefficients, old.estimator.coefficients)
    assert ps.controllers()["no_eta"].settings.use_eta is False
    given = _settings(robot("rr"), lam=300.0).replace(Ts=2e-3)
    from_settings = arm_tracking_scenario(robot("rr"), settings=given)
    assert from_settings.settings is given and from_settings.Ts == 2e-3
    assert from_settings.tuning is None
    with pytest.raises(SettingsError, match="not both"):
        arm_tracking_scenario(robot("rr"), settings=given, lam=400.0)
    with pytest.raises(SettingsError, match="differs"):
        arm_tracking_scenario(robot("rr"), settings=given, Ts=1e-3)
    with pytest.raises(SettingsError, match="RobustLawSettings"):
        Scenario(robot=ps.robot, plant=ps.plant, reference=ps.reference, settings=None)
    fields = dict(robot=ps.robot, plant=ps.plant, reference=ps.reference)
    with _old(r"Scenario\(A_e=\.\.\., estimator_gains=.* is deprecated: write Scenario\(settings="):
        old = Scenario(**fields, A_e=ps.A_e, estimator_gains=ps.estimator_gains,
                       tracking_gains=ps.tracking_gains, Ts=ps.Ts)  # fmt: skip
    assert old.settings.to_dict() == ps.settings.to_dict()
    with _old("Scenario"):
        heavier = Scenario(**fields, settings=ps.settings, A_e=2 * ps.A_e)
    assert np.array_equal(heavier.A_e, 2 * ps.A_e) and heavier.Ts == ps.Ts
    import dataclasses

    moved = dataclasses.replace(ps, q0=None)
    assert moved.settings is ps.settings and moved.q0 is None


def test_a_result_saves_its_settings_and_reads_them_back(tmp_path):
    r = robot("rr")
    settings = _settings(r).replace(
        command_limits=lt.CommandLimits(torque=[50.0, np.inf]), max_period=0.01
    )
    controller = RobustTrackingController(r, settings=settings)
    reference = lt.SinusoidalJointReference(r, np.full(2, 0.05), 1.0)
    result = lt.simulate(Plant(r), controller, reference, duration=0.02)
    assert result.settings is controller.settings
    path = result.save(tmp_path / "run.npz")
    back = lt.SimulationResult.load(path).settings
    assert isinstance(back, RobustLawSettings)
    assert back.to_dict() == controller.settings.to_dict()
    assert np.array_equal(back.A_e, settings.A_e) and back.command_limits.torque[1] == np.inf
    # a file written before the settings were saved (no meta["settings"]) still reads
    with zipfile.ZipFile(path) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    meta = json.loads(str(np.load(path)["meta"]))
    for changed, expect in (
        (None, None),
        ({"A_e": [[1.0]]}, ResultFileError),
        ([1], ResultFileError),
    ):
        edited = dict(meta)
        if changed is None:
            del edited["settings"]
        else:
            edited["settings"] = changed
        copy = tmp_path / "edited.npz"
        arrays = {n.removesuffix(".npy"): np.load(path)[n.removesuffix(".npy")]
                  for n in members if n != "meta.npy"}  # fmt: skip
        np.savez_compressed(copy, meta=np.array(json.dumps(edited)), **arrays)
        if expect is None:
            assert lt.SimulationResult.load(copy).settings is None
        else:
            with pytest.raises(expect, match="settings"):
                lt.SimulationResult.load(copy)
    baseline = ComputedTorqueController(r, tracking_gains=settings.tracking_gains, Ts=TS)
    other = lt.simulate(Plant(r), baseline, reference, duration=0.02)
    assert other.settings is None


def test_the_c_export_takes_settings_with_the_robot():
    r = robot("rr")
    settings = _settings(r)
    assert c_source(settings, robot=r) == c_source(RobustTrackingController(r, settings=settings))
    with pytest.raises(SettingsError, match="robot="):
        c_source(settings)


def test_the_signature_count_script_runs():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "settings_signatures.py"
    spec = importlib.util.spec_from_file_location("settings_signatures", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    found = module.unpacked_signatures(path.parents[1] / "src" / "lumptrack")
    names = {line.split()[1] for line in found}
    assert "closed_loop_matrix" not in names and "certify_A_e" not in names
    assert "gain_window" in names  # a per-joint question keeps its numbers
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(found) == len(set(found))
