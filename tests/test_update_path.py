"""The robust controller's lean ``update``: one dispatch-free compiled call per sample.

``update`` reaches the controller's fixed arrays through an address table
(:func:`lumptrack._kernels.law_update_at`), calls machine code compiled for any 1-D
float64 vector without numba's dispatch, and learns from the kernel's status that a run
of bad samples is too long. References: the kernel :func:`~lumptrack._kernels.law_update`
called with every array (the bits must be the same), a contiguous copy of every vector,
and a twin controller that tolerates longer runs of bad samples.
"""

import copy
import pickle
import warnings

import numpy as np
import pytest

from lumptrack import _kernels as kernels
from lumptrack.control.controllers import (
    ReferenceSample,
    RobustTrackingController,
    SampleGuard,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import ControlPeriodWarning, MeasurementError, SettingsError

from conftest import robot

TS = 1e-3
ROBOTS = ["rr", "ur5", "kinova"]  # kinova has continuous joints (nq > nv)


def _controller(r, **kw):
    return RobustTrackingController(
        r,
        A_e=nominal_diagonal_A_e(r),
        estimator_gains=EstimatorGains(400.0),
        tracking_gains=TrackingGains.from_bandwidth(20.0),
        Ts=TS,
        **kw,
    )


def _samples(r, n, seed=0):
    """Measurements, references and applied torques [N·m] of a smooth motion from home."""
    import pinocchio as pin

    rng = np.random.default_rng(seed)
    v = rng.uniform(-0.3, 0.3, r.nv)
    ys, refs, taus = [], [], []
    for k in range(n):
        dq = v * (k * TS) + 0.01 * np.sin(3.0 * k * TS)
        ys.append(pin.integrate(r.model, r.home(), dq))
        q_r = pin.integrate(r.model, r.home(), 0.99 * dq)
        refs.append(ReferenceSample(q_r, v.copy(), 0.1 * np.cos(k * TS + np.arange(r.nv))))
        taus.append(0.2 * np.sin(0.05 * k + np.arange(r.nv)))
    return ys, refs, taus


def _plain_joint(c):
    """The last joint with one configuration coordinate, and that coordinate's index."""
    layout = c.estimator.layout
    k = max(k for k in range(layout.shape[0]) if layout[k, 1] == 0)
    return k, int(layout[k, 0])


# -- the kernel through its table ---------------------------------------------------------------


@pytest.mark.parametrize("name", ROBOTS)
def test_the_table_kernel_gives_law_updates_bits_and_the_too_many_bad_status(name):
    """Same state and torque as law_update given every array; TOO_MANY_BAD at the m-th."""
    r = robot(name)
    c = _controller(r, sample_guard=SampleGuard(jump_speed=5.0, max_consecutive=3))
    e = c.estimator
    arrays = [e.workspace, e.positions, c._scratch, c._guard, c._C_period]
    twins = [x.copy() for x in arrays]
    ys, refs, taus = _samples(r, 16)
    tau_last = np.zeros(r.nv)
    joint, iq = _plain_joint(c)
    for k in range(16):
        y = ys[k].copy()
        if k >= 10:
            y[iq] += 1.0  # 1 rad in a period: beyond 5 rad/s, a bad sample
        mode = kernels.START if k == 0 else kernels.ADVANCE
        dt, nominal = (TS, True) if k % 4 else (1.3 * TS, False)  # off the near-nominal band
        if k % 4 == 2:
            dt, nominal = 1.01 * TS, False  # near-nominal
            assert abs(dt - TS) <= c.near_nominal_band
        out, twin_out = np.empty(r.nv), np.empty(r.nv)
        vectors = (y, *refs[k], taus[k], tau_last)
        status = kernels.law_update_at(c._address, *vectors, mode, dt, nominal, out)
        E, Z, W, G, C_period = twins
        twin = kernels.law_update(
            E, Z, W, G, *vectors, c.law_parameters, e.coefficients, C_period, c.A_e[None],
            c.A_e_inv[None], c._kappa, True, e.layout, mode, dt, nominal, twin_out, c._near,
        )  # fmt: skip
        assert twin == status
        assert status == (kernels.TOO_MANY_BAD if k >= 12 else kernels.UPDATED)
        np.testing.assert_array_equal(out, twin_out)
        for x, x_twin in zip(arrays, twins, strict=True):
            np.testing.assert_array_equal(x, x_twin)
        tau_last = out
    assert c._guard[kernels.CONSECUTIVE_BAD].tolist() == [
        6 if i == joint else 0 for i in range(r.nv)
    ]


def test_the_table_refuses_arrays_the_kernel_cannot_address():
    r = robot("rr")
    c = _controller(r)
    e = c.estimator
    arrays = [e.workspace, e.positions, c._scratch, c._guard, c.law_parameters,
              e.coefficients, c._C_period, c.A_e, c.A_e_inv, c._kappa, e.layout]  # fmt: skip
    strided = list(arrays)
    strided[0] = np.zeros((kernels.ESTIMATOR_ROWS, 4))[:, ::2]
    with pytest.raises(ValueError, match="C-contiguous float64"):
        kernels.update_table(*strided, True, c._near)
    with pytest.raises(ValueError, match="C-contiguous float64"):
        kernels.update_table(*arrays, True, np.asfortranarray(c._near))
    wrong_layout = list(arrays)
    wrong_layout[10] = e.layout.astype(np.int32)
    with pytest.raises(ValueError, match="layout"):
        kernels.update_table(*wrong_layout, True, c._near)


# -- too many bad samples: the kernel's status, the same error at the same sample -------------


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("bad", ["nan", "jump"])
@pytest.mark.parametrize("m", [1, 4])
def test_too_many_bad_samples_raise_at_the_mth_with_the_update_done(name, bad, m):
    """The m-th bad sample in a row raises, after the update (as a twin that tolerates it)."""
    r = robot(name)
    guard = dict(jump_speed=20.0)
    c = _controller(r, sample_guard=SampleGuard(**guard, max_consecutive=m))
    twin = _controller(r, sample_guard=SampleGuard(**guard, max_consecutive=m + 5))
    ys, refs, taus = _samples(r, 20)
    joint, iq = _plain_joint(c)
    for k in range(20):
        y = ys[k].copy()
        if k >= 10:
            y[iq] = np.nan if bad == "nan" else y[iq] + 0.5  # 500 rad/s: beyond 20
        expected = twin.update(k * TS, y, refs[k], applied_torque=taus[k])
        if k < 10 + m - 1:
            np.testing.assert_array_equal(
                c.update(k * TS, y, refs[k], applied_torque=taus[k]), expected
            )
            continue
        with pytest.raises(MeasurementError, match=rf"{m} consecutive bad samples of joint") as e:
            c.update(k * TS, y, refs[k], applied_torque=taus[k])
        break
    assert k == 10 + m - 1
    assert e.value.joint == c.joint_names[joint] and e.value.count == m
    assert e.value.value == y[iq] or (np.isnan(e.value.value) and np.isnan(y[iq]))
    assert f"jump limit {20.0:g} per second" in str(e.value)
    # the sample that raised was used: the state is the twin's, bit for bit
    np.testing.assert_array_equal(c.state, twin.state)
    assert c.consecutive_bad_samples[joint] == m and c.bad_samples.sum() == m
    # the next bad sample raises again, a good one ends the run
    with pytest.raises(MeasurementError, match=rf"{m + 1} consecutive bad samples"):
        c.update((k + 1) * TS, y, refs[k], applied_torque=taus[k])
    if m > 1:
        c2 = _controller(r, sample_guard=SampleGuard(**guard, max_consecutive=m))
        for j in range(10 + m - 1):
            y = ys[j].copy()
            if j >= 10:
                y[iq] += 0.5
            c2.update(j * TS, y, refs[j], applied_torque=taus[j])
        c2.update((10 + m - 1) * TS, ys[10 + m - 1], refs[10], applied_torque=taus[10])
        assert c2.consecutive_bad_samples.tolist() == [0] * r.nv


def test_the_joint_named_is_the_one_with_the_longest_run():
    r = robot("ur5")
    c = _controller(r, sample_guard=SampleGuard(jump_speed=np.inf, max_consecutive=5))
    ys, refs, taus = _samples(r, 20)
    with pytest.raises(MeasurementError, match=f"joint '{c.joint_names[1]}'") as e:
        for k in range(20):
            y = ys[k].copy()
            if k >= 6:
                y[1] = np.nan  # joint 1 from sample 6: its 5th bad one at sample 10
            if k >= 8:
                y[3] = np.nan
            c.update(k * TS, y, refs[k], applied_torque=taus[k])
    assert k == 10 and e.value.count == 5
    assert c.consecutive_bad_samples.tolist() == [0, 5, 0, 3, 0, 0]


# -- any 1-D float64 vector -------------------------------------------------------------------


def _readonly(x):
    x = x.copy()
    x.flags.writeable = False
    return x


def _strided(x):
    big = np.full(3 * x.size, np.nan)
    big[::3] = x
    return big[::3]


def _reversed(x):
    return x[::-1].copy()[::-1]


def _unaligned(x):
    buffer = bytearray(8 * x.size + 1)
    out = np.frombuffer(buffer, dtype=float, offset=1, count=x.size)
    out[:] = x
    return out


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("form", [_readonly, _strided, _reversed, _unaligned])
@pytest.mark.parametrize("which", ["y", "all"])
def test_a_readonly_or_non_contiguous_vector_gives_the_contiguous_copys_torque(name, form, which):
    r = robot(name)
    a, b = _controller(r), _controller(r)
    ys, refs, taus = _samples(r, 12)
    for k in range(12):
        y, (q_r, v_r, a_r), tau = ys[k], refs[k], taus[k]
        if k == 7:
            y = y.copy()
            y[0] = np.nan  # a bad sample too
        tau_a = b.update(k * TS, y, ReferenceSample(q_r, v_r, a_r), applied_torque=tau)
        vectors = [form(x) for x in (y, q_r, v_r, a_r, tau)]
        if which == "y":
            vectors[1:] = q_r, v_r, a_r, tau
        assert (
            not vectors[0].flags.c_contiguous
            or not vectors[0].flags.writeable
            or (form is _unaligned and not vectors[0].flags.aligned)
        )
        out = a.update(
            k * TS, vectors[0], ReferenceSample(*vectors[1:4]), applied_torque=vectors[4]
        )
        np.testing.assert_array_equal(out, tau_a)
    np.testing.assert_array_equal(a.state, b.state)


def test_lists_ints_float32_and_numpy_times_are_converted_as_before():
    r = robot("rr")
    a, b = _controller(r), _controller(r)
    ys, refs, taus = _samples(r, 6)
    for k in range(6):
        t = [k * TS, np.float64(k * TS), np.float32(k * TS)][k % 3]
        y = [list(ys[k]), ys[k].astype(np.float32), ys[k]][k % 3]
        tau = [taus[k], list(taus[k]), taus[k]][k % 3]
        expected = b.update(
            float(t), np.asarray(y, dtype=float), refs[k], applied_torque=np.asarray(tau)
        )
        np.testing.assert_array_equal(a.update(t, y, refs[k], applied_torque=tau), expected)
    ref = ReferenceSample(np.zeros(2, dtype=int), [0.0, 0.0], np.zeros(2))
    assert np.all(np.isfinite(a.update(6 * TS, ys[5], ref)))


def test_a_vector_of_another_dimension_or_size_is_refused_by_name():
    r = robot("rr")
    c = _controller(r)
    ys, refs, taus = _samples(r, 3)
    c.update(0.0, ys[0], refs[0])
    with pytest.raises(SettingsError, match=r"measurement y must have shape \(2,\)"):
        c.update(TS, ys[1][None], refs[1], applied_torque=taus[1])
    with pytest.raises(SettingsError, match=r"applied torque τ must have shape \(2,\)"):
        c.update(TS, ys[1], refs[1], applied_torque=np.zeros((2, 1)))
    with pytest.raises(SettingsError, match=r"reference sample q̇_r must have shape \(2,\)"):
        c.update(TS, ys[1], ReferenceSample(refs[1].q, np.zeros(3), refs[1].a))
    with pytest.raises(SettingsError, match="last command must have shape"):
        c.load_state(c.estimator.workspace, c.estimator.positions, np.zeros((1, 2)))
    assert np.all(np.isfinite(c.update(TS, ys[1], refs[1], applied_torque=taus[1])))


# -- the rare paths stay as they were ----------------------------------------------------------


def test_a_nominal_period_beyond_max_period_still_warns_at_the_caller():
    """max_period = Ts and a period within the tolerance above it: the warning, as before."""
    r = robot("rr")
    c = _controller(r, max_period=TS)
    ys, refs, taus = _samples(r, 3)
    c.update(0.0, ys[0], refs[0])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        c.update(TS * (1 + 5e-7), ys[1], refs[1], applied_torque=taus[1])
    assert [w.category for w in caught] == [ControlPeriodWarning]
    assert caught[0].filename == __file__


def test_a_long_period_warns_at_the_caller_of_update():
    r = robot("rr")
    c = _controller(r)
    ys, refs, taus = _samples(r, 3)
    c.update(0.0, ys[0], refs[0])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        c.update(9 * TS, ys[1], refs[1], applied_torque=taus[1])
    assert [w.category for w in caught] == [ControlPeriodWarning]
    assert caught[0].filename == __file__


@pytest.mark.parametrize("how", ["pickle", "deepcopy", "copy"])
def test_a_copied_controller_runs_on_its_own_arrays(how):
    """A copy made mid-run continues bit for bit like the original and never touches it."""
    r = robot("kinova")
    c = _controller(r)
    ys, refs, taus = _samples(r, 30)
    for k in range(15):
        c.update(k * TS, ys[k], refs[k], applied_torque=taus[k])
    d = {"pickle": lambda x: pickle.loads(pickle.dumps(x)), "deepcopy": copy.deepcopy}.get(
        how, copy.copy
    )(c)
    if how == "copy":  # a shallow copy shares the arrays: its table points at them
        assert d._address != c._address and d.estimator is c.estimator
        return
    before = c.state.copy()
    out = [d.update(k * TS, ys[k], refs[k], applied_torque=taus[k]) for k in range(15, 30)]
    np.testing.assert_array_equal(c.state, before)
    for k in range(15, 30):
        np.testing.assert_array_equal(
            c.update(k * TS, ys[k], refs[k], applied_torque=taus[k]), out[k - 15]
        )
    np.testing.assert_array_equal(c.state, d.state)


def test_the_dispatcher_fallback_gives_the_same_bits(monkeypatch):
    """Where numba cannot hand out the machine code, update calls the dispatcher: same bits."""
    from lumptrack.control import controllers

    r = robot("kinova")
    a, b = _controller(r), _controller(r)
    ys, refs, taus = _samples(r, 12)
    fast = [a.update(k * TS, ys[k], refs[k], applied_torque=taus[k]) for k in range(12)]
    monkeypatch.setattr(controllers, "_UPDATE", kernels.law_update_at)
    for k in range(12):
        y = ys[k][::-1].copy()[::-1] if k % 2 else ys[k]
        np.testing.assert_array_equal(b.update(k * TS, y, refs[k], applied_torque=taus[k]), fast[k])
    assert controllers._UPDATE is kernels.law_update_at


@pytest.mark.parametrize("name", ["ur5", "kinova"])
def test_two_stacked_arms_get_one_arms_bits_on_measured_periods(name):
    """law_update on B = 2 identical arms: each arm's command is the arm alone's, bit for
    bit, on nominal, near-nominal (Taylor table per arm) and far (exponential) periods."""
    r = robot(name)
    c = _controller(r)
    e = c.estimator
    ys, refs, taus = _samples(r, 6)
    fixed = (e.workspace, e.positions, c._scratch, c._guard, c.law_parameters,
             e.coefficients, c._C_period, c._near)  # fmt: skip
    commands = {}
    for B in (1, 2):
        E, Z, W, G, P, C, C_period, near = (np.concatenate([x] * B, axis=-1) for x in fixed)
        A_e, A_e_inv = np.stack([c.A_e] * B), np.stack([c.A_e_inv] * B)
        tau_last, rows = np.zeros(B * r.nv), []
        for k in range(6):
            dt = (TS, 1.01 * TS, 1.3 * TS)[k % 3]
            assert (abs(dt - TS) <= c.near_nominal_band) == (k % 3 != 2)  # 1.3 Ts: beyond
            out = np.empty(B * r.nv)
            tile = [np.tile(x, B) for x in (ys[k], *refs[k], taus[k])]
            mode = kernels.START if k == 0 else kernels.ADVANCE
            status = kernels.law_update(
                E, Z, W, G, *tile, tau_last, P, C, C_period, A_e, A_e_inv, c._kappa, True,
                e.layout, mode, dt, k % 3 == 0, out, near,
            )  # fmt: skip
            assert status == kernels.UPDATED
            rows.append(out.reshape(B, r.nv))
            tau_last = out
        commands[B] = np.array(rows)
    assert np.all(np.isfinite(commands[1]))
    for b in range(2):
        np.testing.assert_array_equal(commands[2][:, b], commands[1][:, 0])
