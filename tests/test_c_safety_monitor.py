"""The safety monitor in the exported C: the same trips, statuses and safe commands.

Each trip stream of ``tests/test_safety_monitor.py`` (a fault from sample ``K0`` on that
breaks one bound), then a take-over (``activate``) and clean samples, is replayed through
the Python controller and the compiled export of the same controller: the C must return
the Python torques to 1e-12 (:func:`support.c_build.close`), the status ``TRIPPED`` exactly
where Python reports the trip, the same reason, joint, time, value and bound, and after
the take-over it must track again (status 0, no trip).
"""

from __future__ import annotations

import numpy as np
import pytest

import lumptrack as lt
from lumptrack.control.controllers import ReferenceSample, SafetyMonitor, TripReason
from lumptrack.studies.scenarios import arm_tracking_scenario
from support.c_build import CC, build_program, close
from test_safety_monitor import K0, N, _controllers, _fault_stream, _guard, _monitor

from conftest import robot

pytestmark = pytest.mark.skipif(CC is None, reason="needs a C compiler")

TRIPPED = 2
UPDATE, ACTIVATE = 0, 1

DRIVER = r"""
#include <stdio.h>
#include "ctl.h"
#define NQ CTL_NQ
#define NV CTL_NV
int main(int argc, char **argv) {
    if (argc != 3) return 3;
    FILE *in = fopen(argv[1], "rb"), *out = fopen(argv[2], "wb");
    double n;
    if (!in || !out || fread(&n, sizeof n, 1, in) != 1) return 1;
    ctl_state s;
    ctl_init(&s);
    double row[2 + 2 * NQ + 3 * NV], tau[NV];
    for (long k = 0; k < (long)n; ++k) {
        if (fread(row, sizeof row, 1, in) != 1) return 2;
        const double *y = row + 2, *q_r = y + NQ, *v_r = q_r + NQ, *a_r = v_r + NV;
        const double *applied = a_r + NV;
        int status = (int)row[1] == 0
            ? ctl_update(&s, row[0], y, q_r, v_r, a_r, applied, tau)
            : ctl_activate(&s, row[0], y, q_r, v_r, a_r, applied, NULL, tau);
        int joint = -1;
        double trip[5];
        trip[0] = ctl_trip(&s, &joint, trip + 2, trip + 3, trip + 4);
        trip[1] = joint;
        double code = status;
        fwrite(&code, sizeof code, 1, out);
        fwrite(tau, sizeof tau, 1, out);
        fwrite(trip, sizeof trip, 1, out);
    }
    fclose(out);
    return 0;
}
"""


def _calls(controller, t, Y, refs, s, after=60):
    """The stream of calls: the fault stream with the applied torque the Python run's own
    last command, then a take-over and ``after`` clean samples of the reference."""
    calls, tau = [], np.zeros(controller.nv)
    for k in range(t.size):
        calls.append((t[k], UPDATE, Y[k], *refs[k], tau.copy()))
        tau = controller.update(t[k], Y[k], refs[k], applied_torque=tau)
    t2 = t[-1] + s.Ts * (1 + np.arange(after))
    Q2, V2, A2 = s.reference.evaluate(t2)
    for j in range(after):
        op = ACTIVATE if j == 0 else UPDATE
        sample = ReferenceSample(Q2[j], V2[j], A2[j])
        calls.append((t2[j], op, Q2[j], Q2[j], V2[j], A2[j], tau.copy()))
        if op == ACTIVATE:
            tau = controller.activate(t2[j], Q2[j], sample, applied_torque=tau)
        else:
            tau = controller.update(t2[j], Q2[j], sample, applied_torque=tau)
    return calls


def _python(controller, calls):
    """Statuses (0 or TRIPPED), torques and trips ``(reason, joint, time, value, bound)``."""
    statuses, taus, trips = [], [], []
    for t, op, y, q_r, v_r, a_r, applied in calls:
        sample = ReferenceSample(q_r, v_r, a_r)
        if op == ACTIVATE:
            tau = controller.activate(t, y, sample, applied_torque=applied)
        else:
            tau = controller.update(t, y, sample, applied_torque=applied)
        trip = controller.trip
        statuses.append(0 if trip is None else TRIPPED)
        taus.append(tau)
        trips.append((0, -1, 0, 0, 0) if trip is None else (
            int(trip.reason), controller.joint_names.index(trip.joint), trip.time, trip.value,
            trip.bound))  # fmt: skip
    return np.array(statuses), np.array(taus), np.array(trips, dtype=float)


def _c(controller, calls, folder):
    from lumptrack.control.c_export import export_c

    export_c(controller, folder, prefix="ctl")
    exe = build_program(folder, DRIVER, "monitor_driver")
    rows = np.array([np.concatenate([[t, op], *vectors]) for t, op, *vectors in calls])
    np.concatenate([[len(rows)], rows.ravel()]).tofile(folder / "in.bin")
    import subprocess

    subprocess.run([str(exe), str(folder / "in.bin"), str(folder / "out.bin")], check=True)
    out = np.fromfile(folder / "out.bin").reshape(len(rows), -1)
    nv = controller.nv
    return out[:, 0].astype(int), out[:, 1 : 1 + nv], out[:, 1 + nv :]


def _same_in_c(monitored_settings, r, calls, tmp_path):
    python = _python(lt.RobustTrackingController(r, settings=monitored_settings), calls)
    c = _c(lt.RobustTrackingController(r, settings=monitored_settings), calls, tmp_path)
    status_p, tau_p, trip_p = python
    status_c, tau_c, trip_c = c
    assert np.array_equal(status_c, status_p)
    assert close(tau_c, tau_p)
    tripped = status_p == TRIPPED
    assert np.array_equal(trip_c[:, 0], trip_p[:, 0])  # the reason (0 while none)
    assert np.array_equal(trip_c[tripped, 1], trip_p[tripped, 1])  # the joint
    assert close(trip_c[tripped, 2:], trip_p[tripped, 2:])  # time, value, bound
    return status_p, tau_p, trip_p


@pytest.mark.parametrize(
    "reason", [r for r in TripReason if r is not TripReason.NONE], ids=lambda r: r.name
)
def test_each_trip_stream_gives_pythons_statuses_and_torques_in_c(reason, tmp_path):
    monitored, _, s = _controllers("rr", _monitor(reason), _guard(reason))
    t, Y, refs = _fault_stream(s, reason)
    calls = _calls(lt.RobustTrackingController(s.robot, settings=monitored.settings), t, Y, refs, s)
    status, tau, trips = _same_in_c(monitored.settings, s.robot, calls, tmp_path)
    first = int(np.argmax(status == TRIPPED))
    assert K0 <= first < N and np.all(status[first:N] == TRIPPED)  # until the take-over
    assert trips[first, 0] == int(reason)
    assert np.all(np.abs(tau[N - 1]) < np.abs(tau[first]))  # decaying
    assert np.all(status[N:] == 0)  # re-armed by the take-over: it tracks again
    assert np.abs(tau[-1]).max() < 10 * np.abs(tau[:K0]).max()


def test_a_continuous_joint_trip_in_c(tmp_path):
    """Kinova (continuous joints): a following-error trip on a continuous joint's angle."""
    r = robot("kinova")
    s = arm_tracking_scenario(r)
    monitor = SafetyMonitor.from_robot(r, following_error=0.02, decay=0.01)
    settings = s.robust().settings.replace(monitor=monitor, sample_guard=lt.SampleGuard())
    t = np.arange(N) * s.Ts
    Q, V, A = s.reference.evaluate(t)
    Y = Q.copy()
    iq = r.joints[0].idx_q
    angle = np.arctan2(Q[K0:, iq + 1], Q[K0:, iq]) + 0.03
    Y[K0:, iq], Y[K0:, iq + 1] = np.cos(angle), np.sin(angle)
    refs = [ReferenceSample(*x) for x in zip(Q, V, A, strict=True)]
    calls = _calls(lt.RobustTrackingController(r, settings=settings), t, Y, refs, s, after=20)
    status, _, trips = _same_in_c(settings, r, calls, tmp_path)
    assert status[K0] == TRIPPED and trips[K0, 0] == int(TripReason.FOLLOWING_ERROR)
    assert trips[K0, 1] == 0 and trips[K0, 3] == pytest.approx(0.03, rel=1e-9)
    assert np.all(status[N:] == 0)


def test_the_header_numbers_the_reasons_as_python(tmp_path):
    from lumptrack.control.c_export import export_c, with_safeguards

    r = robot("rr")
    settings = arm_tracking_scenario(r).robust().settings
    header, _ = export_c(lt.RobustTrackingController(r, settings=settings.replace(
        monitor=SafetyMonitor(following_error=0.1))), tmp_path, prefix="ctl")  # fmt: skip
    text = header.read_text()
    monitored = lt.RobustTrackingController(r, settings=settings.replace(
        monitor=SafetyMonitor(following_error=0.1)))  # fmt: skip
    assert with_safeguards(monitored, r).monitor is monitored.monitor  # kept for the export
    for reason in TripReason:
        assert f"CTL_TRIP_{reason.name} = {int(reason)}" in text
    assert "#define CTL_MONITOR 1" in text and "CTL_TRIPPED = 2" in text
    header, _ = export_c(lt.RobustTrackingController(r, settings=settings), tmp_path, prefix="ctl")
    text = header.read_text()
    assert "#define CTL_MONITOR 0" in text and "Not in this export: a safety monitor" in text


def test_export_c_takes_the_monitor_from_its_flags(tmp_path, capsys):
    from lumptrack.cli import main as cli_main

    flags = ["--following-error", "0.05", "--no-good-sample", "0.02", "--decay", "0.1"]
    assert cli_main(["export-c", "--paper", *flags, "--out", str(tmp_path), "--prefix", "m"]) == 0
    header, source = (tmp_path / "m.h").read_text(), (tmp_path / "m.c").read_text()
    assert "#define M_MONITOR 1" in header and "static const double DECAY = 0.1;" in source
    assert "static const double FOLLOW_MAX[NV] = {0.05, 0.05};" in source
    assert "static const double GOOD_TIMEOUT[NV] = {0.02, 0.02};" in source
    limits = [j.upper for j in robot("rr").joints]  # the reference within the joint limits
    assert f"static const double REF_HIGH[NV] = {{{limits[0]!r}, {limits[1]!r}}};" in source
    warned = capsys.readouterr().err  # the RR arm has no velocity limits: ẑ2 unbounded
    assert "WARNING: safeguards OFF" in warned and "REF_LOW" not in warned  # no monitor row
