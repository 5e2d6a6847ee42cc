"""One preparation step: simulate_batch refuses, warns and reports exactly as simulate does.

Every bad input below is given once to :func:`simulate` and once to :func:`simulate_batch`
(as the second case of a batch whose first case is good); both must raise the same error
type with the same message. The fast path is a declared capability, not an exact type.
"""

import warnings

import numpy as np
import pytest

from lumptrack.control.controllers import RobustTrackingController, TrackingGains
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import ReferenceJumpWarning, ReferenceTrackingError, SettingsError
from lumptrack.references.trajectories import Reference, SinusoidalJointReference
from lumptrack.sim.batch import BatchCase, simulate_batch
from lumptrack.sim.plant import Plant
from lumptrack.sim.sensors import IdealSensor
from lumptrack.sim.simulate import compiled_loop_runs, simulate

from conftest import robot


def _controller(r, Ts=1e-3, lam=300.0):
    return RobustTrackingController(
        r, A_e=[2.0, 5.0], estimator_gains=EstimatorGains(lam),
        tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=Ts,
    )  # fmt: skip


class _Constant(Reference):
    """A reference that stands at ``q`` (any values, even non-finite)."""

    def __init__(self, q, nv):
        self.q, self.nv = np.asarray(q, dtype=float), nv

    def evaluate(self, t):
        n = np.size(t)
        return np.tile(self.q, (n, 1)), np.zeros((n, self.nv)), np.zeros((n, self.nv))


def _good():
    r = robot("rr")
    ref = SinusoidalJointReference(r, amplitudes=[0.2, 0.2], frequencies=1.0)
    return r, Plant(r, substeps=1), ref


def _bad_inputs():
    r, plant, ref = _good()
    upper = r.joints[0].upper
    return {
        "reference outside the joint limits": (
            dict(reference=_Constant([upper + 0.5, 0.0], 2)), dict(duration=0.05)),
        "non-finite reference": (dict(reference=_Constant([np.nan, 0.0], 2)), dict(duration=0.05)),
        "duration shorter than Ts": (dict(), dict(duration=1e-4)),
        "duration not a number": (dict(), dict(duration="long")),
        "duration a boolean": (dict(), dict(duration=True)),
        "duration infinite": (dict(), dict(duration=np.inf)),
        "Ts zero": (dict(), dict(duration=0.05, Ts=0.0)),
        "q0 of the wrong size": (dict(q0=np.zeros(3)), dict(duration=0.05)),
        "v0 not finite": (dict(v0=[np.nan, 0.0]), dict(duration=0.05)),
        "A_e of the wrong size": (dict(A_e=np.ones(3)), dict(duration=0.05)),
        "reference of the wrong width": (dict(reference=_Constant([0.0], 1)), dict(duration=0.05)),
        "not a plant": (dict(plant=object()), dict(duration=0.05)),
    }  # fmt: skip


BAD = _bad_inputs()


def _single(case, run):
    r, plant, ref = _good()
    args = dict(plant=plant, controller=_controller(r), reference=ref, q0=None, v0=None, A_e=None)
    args.update(case)
    return simulate(args.pop("plant"), args.pop("controller"), args.pop("reference"), **args,
                    **run)  # fmt: skip


def _batched(case, run):
    r, plant, ref = _good()
    good = BatchCase(plant, _controller(r), ref)
    args = dict(plant=Plant(r, substeps=1), controller=_controller(r), reference=ref)
    args.update(case)
    return simulate_batch([good, BatchCase(**args)], **run)


@pytest.mark.parametrize("name", sorted(BAD))
def test_the_batch_refuses_what_simulate_refuses(name):
    case, run = BAD[name]
    with pytest.raises((SettingsError, ReferenceTrackingError)) as single:
        _single(case, run)
    with pytest.raises(type(single.value)) as batched:
        _batched(case, run)
    assert str(batched.value) == str(single.value)


def test_a_batch_refuses_a_case_discretized_for_another_period():
    """A run takes its controller's period; a batch's cases must share the first one's."""
    r, plant, ref = _good()
    slow = BatchCase(Plant(r, substeps=1), _controller(r, Ts=2e-3), ref)
    with pytest.raises(SettingsError, match="discretized for Ts = 0.002 s but the run uses"):
        simulate_batch([BatchCase(plant, _controller(r), ref), slow], duration=0.05)


def test_the_batch_warns_of_a_reference_jump_as_simulate_does():
    r, plant, ref = _good()
    q0 = r.home() + np.array([0.5, 0.0])
    with pytest.warns(ReferenceJumpWarning) as single:
        simulate(plant, _controller(r), ref, duration=0.02, q0=q0)
    with pytest.warns(ReferenceJumpWarning) as batched:
        simulate_batch([BatchCase(plant, _controller(r), ref, q0=q0)], duration=0.02)
    assert [str(w.message) for w in batched] == [str(w.message) for w in single]
    assert single[0].filename == batched[0].filename == __file__  # it points at the caller


def test_single_and_batch_results_have_the_same_info_keys():
    r, plant, ref = _good()
    single = simulate(plant, _controller(r), ref, duration=0.02)
    (batched,) = simulate_batch([BatchCase(plant, _controller(r), ref)], duration=0.02)
    assert set(batched.info) == set(single.info) | {"batch_index"}
    assert {k: batched.info[k] for k in single.info} == single.info


def test_the_run_period_defaults_to_the_controller_s():
    r, plant, ref = _good()
    result = simulate(plant, _controller(r, Ts=2e-3), ref, duration=0.02)
    assert result.Ts == 2e-3 and result.t.size == 10


class _LoggingController(RobustTrackingController):
    def update(self, *args, **kwargs):
        self.calls = getattr(self, "calls", 0) + 1
        return super().update(*args, **kwargs)


class _NamedController(RobustTrackingController):
    """A subclass that changes nothing about the law keeps the compiled loop."""


class _DoubledPlant(Plant):
    def step(self, *args, **kwargs):
        return super().step(*args, **kwargs)


def test_the_fast_path_is_a_capability_that_a_subclass_keeps_or_loses_as_it_should():
    r, plant, ref = _good()
    assert compiled_loop_runs(plant, _controller(r), IdealSensor())
    named = _NamedController(
        r, A_e=[2.0, 5.0], estimator_gains=EstimatorGains(300.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3,
    )  # fmt: skip
    assert compiled_loop_runs(plant, named, None)
    logging = _LoggingController(
        r, A_e=[2.0, 5.0], estimator_gains=EstimatorGains(300.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3,
    )  # fmt: skip
    assert not compiled_loop_runs(plant, logging, None)
    result = simulate(plant, logging, ref, duration=0.01)
    assert logging.calls == result.t.size  # its update really ran, every period
    assert not compiled_loop_runs(_DoubledPlant(r, substeps=1), _controller(r), None)
    with pytest.raises(SettingsError, match="compiled law"):
        simulate_batch([BatchCase(plant, logging, ref)], duration=0.01)


def test_old_positional_settings_still_work_with_a_deprecation_warning():
    r = robot("rr")
    new = _controller(r)
    with pytest.warns(DeprecationWarning, match="by name"):
        old = RobustTrackingController(
            r, [2.0, 5.0], EstimatorGains(300.0), TrackingGains.from_bandwidth(10.0), 1e-3
        )
    with pytest.warns(DeprecationWarning, match="Robot"):
        from_model = RobustTrackingController(
            r.model, A_e=[2.0, 5.0], estimator_gains=EstimatorGains(300.0),
            tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3,
        )  # fmt: skip
    for c in (old, from_model):
        assert np.array_equal(c.law_parameters, new.law_parameters)
        assert np.array_equal(c.estimator.coefficients, new.estimator.coefficients)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _controller(r)  # the keyword form is silent
    with pytest.raises(SettingsError, match="estimator_gains=..."):
        RobustTrackingController(r, A_e=[2.0, 5.0], Ts=1e-3,
                                 tracking_gains=TrackingGains(1.0, 1.0))  # fmt: skip


def test_renamed_keywords_keep_working_for_one_release():
    from lumptrack.references.duffing import DuffingSignal
    from lumptrack.references.rr_reference import RRDuffingReference
    from lumptrack.studies.paper import paper_scenario
    from lumptrack.studies.scenarios import arm_tracking_scenario

    with pytest.warns(DeprecationWarning, match="friction_reading"):
        old = paper_scenario(friction="sharp")
    assert old.friction_reading == "sharp"
    with pytest.warns(DeprecationWarning, match="duration"):
        assert paper_scenario(horizon=7.0).reference.signal.duration == 7.0
    with pytest.warns(DeprecationWarning, match="duration"):
        assert RRDuffingReference(horizon=8.0).signal.duration == 8.0
    with pytest.warns(DeprecationWarning, match="duration"):
        signal = DuffingSignal(horizon=9.0)
    with pytest.warns(DeprecationWarning, match="duration"):
        assert signal.horizon == signal.duration == 9.0
    with pytest.warns(DeprecationWarning, match="mass_scale"):
        heavy = arm_tracking_scenario(robot("rr"), mass_error=0.5)
    assert heavy.plant.model.inertias[1].mass == pytest.approx(
        1.5 * robot("rr").model.inertias[1].mass
    )
    with pytest.raises(SettingsError, match="only"):
        paper_scenario(friction="sharp", friction_reading="sharp")  # both named
