"""The exported C99 controller against the Python one, compiled with the system C compiler.

Each robot's controller is exported and compiled once per module with a small driver that
reads a stream of calls (time, operation, sample, reference, applied torque) from a file
and writes, per call, the status, the command and the state vector. The reference is the
Python controller fed the same stream: a recorded 10 s closed-loop run (RR paper arm,
UR5; 3 s of the Kinova arm, whose continuous joints exercise the SO(2) arithmetic), and a
stream with jittered and long periods, NaN bursts, bad torques, a bad reference and a
take-over. Agreement: ``|τ_C − τ_py| ≤ 1e-12 (|τ_py| + max |τ_py|)`` per entry (relative,
with the run's torque scale as the floor for entries crossing zero).
"""

import re
import warnings

import numpy as np
import pytest

from lumptrack.cli import main as cli_main
from lumptrack.control.c_export import c_identifier, c_source, check_prefix
from lumptrack.control.controllers import (
    RobustTrackingController,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import (
    SettingsError,
)
from lumptrack.sim.simulate import simulate
from lumptrack.studies.paper import paper_scenario
from lumptrack.studies.scenarios import arm_tracking_scenario
from support.c_build import (
    ACTIVATE,
    DEACTIVATE,
    UPDATE,
    Compiled,
    compile_c,
    recorded_calls,
)
from support.c_build import close as _close
from support.c_build import python_replay as _python

from conftest import robot


def _scenario(name):
    if name == "rr":
        s = paper_scenario()
        return s.plant, s.robust(), s.reference, 10.0
    r = robot(name)
    s = arm_tracking_scenario(r, tuned=False)
    c = RobustTrackingController(
        r, A_e=s.A_e, estimator_gains=s.estimator_gains, tracking_gains=s.tracking_gains,
        Ts=s.Ts,
    )  # fmt: skip
    return s.plant, c, s.reference, 10.0 if name == "ur5" else 3.0


@pytest.fixture(scope="module", params=["rr", "ur5", "kinova"])
def case(request, tmp_path_factory):
    name = request.param
    plant, controller, reference, duration = _scenario(name)
    result = simulate(plant, controller, reference, duration=duration)
    fresh = _scenario(name)[1]
    compiled = Compiled(name, fresh, tmp_path_factory.mktemp(f"c_{name}"))
    return name, result, compiled


def test_recorded_run_gives_pythons_torques(case):
    name, result, compiled = case
    status, tau, _ = compiled.run(recorded_calls(result))
    assert np.all(status == 0)
    assert _close(tau, result.tau_command), np.abs(tau - result.tau_command).max()


def _fault_stream(c, result, n=1500):
    """Calls with jitter, lost samples, NaN bursts, a NaN torque, a bad reference, a stalled
    clock, a take-over, a deactivation and a permanent dropout."""
    rng = np.random.default_rng(1)
    periods = c.Ts * (1 + rng.uniform(-0.2, 0.2, n))
    periods[::10] = 4 * c.Ts  # three lost samples
    periods[700] = 8 * c.Ts  # longer than max_period: the warning status
    t = np.concatenate([[0.0], np.cumsum(periods[:-1])])
    applied = np.vstack([np.zeros(c.nv), result.tau[: n - 1]])
    calls = []
    for k in range(n):
        y, tau = result.y[k].copy(), applied[k].copy()
        q_r, v_r, a_r = result.q_ref[k], result.v_ref[k], result.a_ref[k].copy()
        op = UPDATE
        if k == 0:
            op = ACTIVATE  # a take-over without velocity: two bumpless samples
            tau = np.linspace(-2.0, 2.0, c.nv)
        if 200 <= k < 210 or k == 300:
            y[:] = np.nan
        if k == 400:
            y[-1] = np.inf
        if k == 450:
            y[0] += 5.0  # an absurd jump
        if k in (500, 501):
            tau[0] = np.nan
        if k == 600:
            a_r[-1] = np.nan  # refused, state untouched
        if k == 650:
            t[k] = t[k - 1]  # refused: no time elapsed
        if k == 900:
            op = DEACTIVATE
        if k == 901:
            op = UPDATE  # refused while deactivated
        if k == 902:
            op = ACTIVATE
        calls.append((t[k], op, y, q_r, v_r, a_r, tau))
    for k in range(1000, 1030):  # a permanent dropout until the stop
        calls[k][2][:] = np.nan
    return calls


def _compare(python, compiled, calls):
    p_status, p_tau, p_state = _python(python, calls)
    status, tau, state = compiled.run(calls)
    assert status.tolist() == p_status.tolist()
    assert {-1, -3, -5, 1, -4} <= set(status.tolist())
    assert _close(tau, p_tau), np.abs(tau - p_tau).max()
    for k in range(len(calls)):
        if p_state[k] is not None:
            assert _close(state[k][:-1], p_state[k][:-1]), k
            assert state[k][-1] == p_state[k][-1] or np.isnan(p_state[k][-1])
    assert np.all(np.isfinite(tau))
    return p_tau


def test_a_stream_with_every_real_time_fault_gives_pythons_torques_and_states(case):
    name, result, compiled = case
    calls = _fault_stream(compiled.controller, result)
    _compare(_scenario(name)[1], compiled, calls)


VARIANTS = {
    "estimate limits": dict(estimate_limits="tight"),
    "no η̂, zero hold": dict(use_eta=False, hold="zero"),
    "full A_e, distinct λ, jump check": dict(A_e="full", lam="distinct", guard=True),
    "command limits": dict(command_limits=True),
    "jump check with an acceleration allowance": dict(guard="acceleration"),
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_every_setting_of_the_law_is_exported(variant, tmp_path):
    """UR5 controllers with the options the scenario's does not use, on the fault stream."""
    import pinocchio as pin

    from lumptrack.control.controllers import CommandLimits, EstimateLimits, SampleGuard

    r = robot("ur5")
    plant, base, reference, _ = _scenario("ur5")
    result = simulate(plant, base, reference, duration=1.6)
    options = VARIANTS[variant]

    def build():
        kw = {}
        A_e = nominal_diagonal_A_e(r)
        lam = EstimatorGains(400.0)
        if options.get("A_e") == "full":
            M_inv = pin.computeMinverse(r.model, r.model.createData(), r.home())
            A_e = np.triu(M_inv) + np.triu(M_inv, 1).T
        if options.get("lam") == "distinct":
            lam = EstimatorGains(np.array([300.0, 300.0, 400.0, 500.0, 500.0, 600.0]))
        if options.get("estimate_limits") == "tight":
            kw["estimate_limits"] = EstimateLimits(velocity=0.05, eta=2.0)
        if options.get("guard") is True:
            kw["sample_guard"] = SampleGuard(jump_speed=3.0, max_consecutive=12)
        if options.get("guard") == "acceleration":
            kw["sample_guard"] = SampleGuard(  # believes 468 wrist-3 samples the speed refuses
                jump_speed=2.0, max_consecutive=12,
                jump_acceleration=[0.0, 50.0, 300.0, 1000.0, 3000.0, 1e4],
            )  # fmt: skip
        if options.get("command_limits"):  # tight: at work on the take-overs and faults
            kw["command_limits"] = CommandLimits(
                torque=[20.0, 30.0, 8.0, 2.0, 1.0, 0.5],
                rate=[300.0, 500.0, np.inf, 100.0, 50.0, 20.0],
            )
        for key in ("use_eta", "hold"):
            if key in options:
                kw[key] = options[key]
        return RobustTrackingController(
            r, A_e=A_e, estimator_gains=lam, tracking_gains=TrackingGains.from_bandwidth(10.0),
            Ts=1e-3, **kw,
        )  # fmt: skip

    compiled = Compiled("ur5", build(), tmp_path)
    commands = _compare(build(), compiled, _fault_stream(compiled.controller, result))
    if options.get("command_limits"):  # the limits were at work, by size and by rate
        limit = compiled.controller.command_limits.torque
        assert np.sum(np.abs(commands) == limit) > 100
        steps = np.abs(np.diff(commands, axis=0))
        assert np.sum(np.isclose(steps[:, 5], 20.0 * 1e-3, rtol=0.25)) > 100


def test_export_refuses_what_it_cannot_write(tmp_path):
    r = robot("rr")
    c = RobustTrackingController(
        r, A_e=nominal_diagonal_A_e(r), estimator_gains=EstimatorGains(100.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3,
    )  # fmt: skip
    with pytest.raises(SettingsError, match="C identifier"):
        c_source(c, prefix="1bad-name")
    with pytest.raises(SettingsError, match="only a RobustTrackingController"):
        c_source(object())
    header, source = c_source(c)
    assert "malloc" not in source and "#include <math.h>" in source
    assert "LUMPTRACK_NV 2" in header


def test_cli_export_c_writes_a_compilable_pair(tmp_path, capsys):
    assert cli_main(["export-c", "--paper", "--out", str(tmp_path), "--prefix", "rr_paper"]) == 0
    assert "wrote" in capsys.readouterr().out
    built = compile_c([tmp_path / "rr_paper.c"], tmp_path / "rr_paper.o",
                      ["-std=c99", "-pedantic", "-Wall", "-Werror"], link=False)  # fmt: skip
    assert built.returncode == 0, built.stderr
    assert cli_main(["export-c", "--robot", "no-such-robot", "--out", str(tmp_path)]) == 2


# -- names from the description never reach the C text as they are --------------------------

INJECTION = "shoulder\n*/\n#define memcpy(a, b, c) ((void)(a), (void)(b), (void)(c))\n/*"
SHORT_INJECTION = "s\n*/\n#define memcpy(a,b,c) 0\n/*"  # its C name fits in 63 characters

HOSTILE = {  # (joint 1, joint 2, controller name): compiled, run, compared
    "the #define memcpy injection": (SHORT_INJECTION, "elbow", INJECTION),
    "comment terminators": ("a*/b", "/*c//d", "*/"),
    "newlines and a line splice": ("a\nb\r", "trailing\\", "x\\\n#error boom"),
    "quotes and backslashes": ('say "hi"', "it's \\\" \\n", '"); int x = ("'),
    "trigraphs": ("??/", "??=??'??(", "??/\n#error"),
    "bidi and control characters": ("\u202eevil\u2066", "\x01\x1b[31m\t\x7f", "\u200b\ufeff"),
    "C keywords": ("int", "while", "return"),
    "macro names": ("_MATH", "memcpy", "NULL"),
    "internal names": ("NQ", "__LINE__", "ctl_state"),
    "format and template text": ("{U}", "%s%n{P}", "{name}"),
    "non-ASCII letters": ("épaule", "肘", "контроллер"),
    "long names": ("j" * 40, "k" * 44, "n" * 4095),
}

REFUSED = {  # (joint 1, joint 2): the export refuses them, naming why
    "names equal after mapping": (("a-b", "a b"), "both map to the C name"),
    "a very long name": (("j" * 5000, "elbow"), "longer than 63"),
    "an empty name": (("", "elbow"), "non-empty"),
    "a NUL character": (("sh\x00oulder", "elbow"), "NUL"),
}


def _renamed_controller(joint_names, name="ctl"):
    """The RR arm's controller with the joints of its model renamed."""
    from lumptrack.model.robots import load_robot

    model = robot("rr").model.copy()
    for k, joint in enumerate(joint_names, start=1):
        model.names[k] = joint
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = load_robot(model)
    return RobustTrackingController(
        r, A_e=nominal_diagonal_A_e(r), estimator_gains=EstimatorGains(100.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3, name=name,
    )  # fmt: skip


def _stream(n=300, Ts=1e-3):
    rng = np.random.default_rng(3)
    calls = []
    for k in range(n):
        t = k * Ts
        q_r = np.array([0.3 * np.sin(2 * t), -0.2 * np.cos(3 * t)])
        v_r = np.array([0.6 * np.cos(2 * t), 0.6 * np.sin(3 * t)])
        a_r = np.array([-1.2 * np.sin(2 * t), 1.8 * np.cos(3 * t)])
        y = q_r + rng.normal(0.0, 1e-3, 2)
        calls.append((t, ACTIVATE if k == 0 else UPDATE, y, q_r, v_r, a_r, rng.normal(0, 2, 2)))
    return calls


_STRING = r'"(?:[ !#-\[\]-~]|\\[0-7]{3})*"'
_NAME_LINES = {  # the lines a name may change, and the only form each may take
    "#define CTL_JOINT_": r"#define CTL_JOINT_\w+ \d+  /\* [^*/\\?]* \*/",
    "/* The robust": r'/\* The robust tracking controller "[^*/\\?]*" exported by .*',
    " * Joints": r" \* Joints \(velocity order\): [^*/\\?]*\. Control period .*",
    "static const char *const NAME": rf"static const char \*const NAME = {_STRING};",
    "static const char *const JOINT_NAMES": (
        rf"static const char \*const JOINT_NAMES\[NV\] = \{{{_STRING}(, {_STRING})*\}};"
    ),
}


def _only_escaped_names(text, baseline):
    """Every line that differs from the C of plain names is a name line, of its form."""
    lines, plain = text.splitlines(), set(baseline.splitlines())
    assert len(lines) == len(baseline.splitlines())  # no line break got through
    for line in lines:
        assert line.isascii() and "??" not in line, line
        if line in plain:
            continue
        start = next((s for s in _NAME_LINES if line.startswith(s)), None)
        assert start is not None, f"a name changed the line {line!r}"
        assert re.fullmatch(_NAME_LINES[start], line), line


@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_names_compile_with_werror_and_give_pythons_torques(case, tmp_path):
    *joints, name = HOSTILE[case]
    controller = _renamed_controller(joints, name)
    header, source = c_source(controller, prefix="ctl")
    _only_escaped_names(header + source, "".join(c_source(_renamed_controller(["a", "b"], "c"),
                                                          prefix="ctl")))  # fmt: skip
    checks = "".join(  # each joint's macro is its velocity index
        f"typedef char joint_{k}_index[CTL_JOINT_{c_identifier(j)} == {k} ? 1 : -1];\n"
        for k, j in enumerate(joints)
    )
    compiled = Compiled("rr", controller, tmp_path, checks=checks)
    calls = _stream()
    _, p_tau, _ = _python(_renamed_controller(joints, name), calls)
    status, tau, _ = compiled.run(calls)
    assert np.all(status == 0)
    assert _close(tau, p_tau), np.abs(tau - p_tau).max()
    assert compiled.names() == [name, *joints]  # the exact names, byte for byte


def test_the_memcpy_injection_is_neutralized(tmp_path):
    """The attack: a joint name that closes the comment and redefines memcpy.

    As a joint name its C name is too long, so the export refuses it; a shorter one, and
    the same text as the controller's name, are escaped: the C gives Python's torques.
    """
    with pytest.raises(SettingsError, match="longer than 63"):
        c_source(_renamed_controller([INJECTION, "elbow"]), prefix="ctl")
    joints = [SHORT_INJECTION, "elbow"]
    header, source = c_source(_renamed_controller(joints, INJECTION), prefix="ctl")
    plain = "".join(c_source(_renamed_controller(["a", "b"], "c"), prefix="ctl"))
    _only_escaped_names(header + source, plain)  # the text stays inside its comment
    assert not any(line.startswith("#define memcpy") for line in (header + source).splitlines())
    compiled = Compiled("rr", _renamed_controller(joints, INJECTION), tmp_path)
    calls = _stream(50)
    _, p_tau, _ = _python(_renamed_controller(joints, INJECTION), calls)
    _, tau, _ = compiled.run(calls)
    assert np.abs(p_tau).max() > 0.1 and _close(tau, p_tau)  # not the injected 0 N·m


@pytest.mark.parametrize("case", list(REFUSED))
def test_names_the_mapping_cannot_keep_apart_are_refused(case):
    joints, message = REFUSED[case]
    with pytest.raises(SettingsError, match=message):
        c_source(_renamed_controller(joints), prefix="ctl")


def test_a_controller_name_longer_than_a_c_string_is_refused():
    with pytest.raises(SettingsError, match="longer than 4095 bytes"):
        c_source(_renamed_controller(["a", "b"], "n" * 10_000), prefix="ctl")


@pytest.mark.parametrize(
    "prefix",
    ["_MATH", "__x", "memcpy", "math", "String", "int", "strx", "memo", "fp", "FP_x",
     "a" * 21, "ctl\n", "ctl*/", "ctlé", "", "1ctl", "NULL"],
)  # fmt: skip
def test_a_prefix_that_could_clash_with_c_is_refused(prefix):
    with pytest.raises(SettingsError, match="prefix"):
        check_prefix(prefix)


@pytest.mark.parametrize("prefix", ["ctl", "robot_ctl", "lumptrack", "str", "FPx", "a" * 20])
def test_an_ordinary_prefix_is_kept(prefix):
    assert check_prefix(prefix) == prefix


def test_the_name_mapping_is_the_documented_one():
    assert c_identifier("shoulder_pan_joint") == "shoulder_pan_joint"
    assert c_identifier("elbow-joint 2") == "elbow_joint_2"
    assert c_identifier("épaule\u202e*/") == "_paule___"


def test_a_full_disk_leaves_the_earlier_export_intact(tmp_path, monkeypatch, capsys):
    import errno
    import os

    from lumptrack import files

    assert cli_main(["export-c", "--paper", "--out", str(tmp_path), "--prefix", "ctl"]) == 0
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real_fsync = os.fsync
    written = []

    def full_disk(fd):  # the second file (the source) does not fit
        written.append(fd)
        if len(written) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(files.os, "fsync", full_disk)
    capsys.readouterr()
    code = cli_main(["export-c", "--paper", "--Ts", "2e-3", "--out", str(tmp_path),
                     "--prefix", "ctl"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 1
    assert f"'{tmp_path / 'ctl.c'}'" in err and "No space left on device" in err
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before  # no temporaries


def test_the_cli_refuses_a_prefix_that_is_a_path(tmp_path, capsys):
    assert cli_main(["export-c", "--paper", "--out", str(tmp_path), "--prefix", "../up"]) == 2
    assert "prefix must be a C identifier" in capsys.readouterr().err
    assert not any(tmp_path.parent.glob("up.*")) and not any(tmp_path.iterdir())
