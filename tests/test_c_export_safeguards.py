"""The safeguards travel with a C export: the header lists them, the CLI takes them, and the
source refuses the compiler flags that would delete its NaN guards."""

import re
import warnings

import numpy as np
import pytest

from lumptrack import _kernels as kernels
from lumptrack.cli import main as cli_main
from lumptrack.control.c_export import (
    COMPILE_FLAGS,
    c_source,
    export_c,
    safeguards,
    with_safeguards,
)
from lumptrack.control.controllers import (
    CommandLimits,
    EstimateLimits,
    RobustTrackingController,
    SampleGuard,
    TrackingGains,
    nominal_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import SettingsError
from support.c_build import compile_c

from conftest import robot


def _plain(name, **kw):
    r = robot(name)
    return r, RobustTrackingController(
        r, A_e=nominal_diagonal_A_e(r), estimator_gains=EstimatorGains(400.0),
        tracking_gains=TrackingGains.from_bandwidth(10.0), Ts=1e-3, **kw,
    )  # fmt: skip


def _listed(header: str) -> dict[str, list[str]]:
    """The header's safeguard listing: C name → the values (or OFF lines) under it."""
    block = header.split("Safeguards (per joint")[1].split("Safeguards off:")[0]
    listed, current = {}, None
    for line in block.splitlines()[1:]:
        text = line.lstrip(" *")
        head = re.match(r"([A-Z_]+): ", text)
        if head and line.startswith(" *   ") and not line.startswith(" *     "):
            current = head.group(1)
            listed[current] = []
        elif line.startswith(" *       ") and current:
            listed[current].append(text)
    return listed


def _source_array(source: str, name: str) -> np.ndarray:
    body = re.search(rf"static const double {name}\[NV\] = \{{([^}}]*)\}};", source).group(1)
    return np.array([np.inf if x.strip() == "INFINITY" else float(x) for x in body.split(",")])


def test_the_description_defaults_are_the_documented_ones():
    r, plain = _plain("ur5")
    c = with_safeguards(plain, r)
    limits = EstimateLimits.from_limits(r, plain.A_e, velocity_margin=1.5)
    P = c.law_parameters
    assert np.array_equal(P[kernels.V_MAX], 1.5 * r.model.velocityLimit)
    assert np.array_equal(P[kernels.ETA_MAX], limits.eta)
    assert np.array_equal(c.sample_guard.jump_speed, 2.0 * r.model.velocityLimit)
    # everything else is the controller's, bit for bit
    for name in ("A_e", "K1", "K2"):
        assert np.array_equal(getattr(c, name), getattr(plain, name))
    assert np.array_equal(c.estimator.coefficients, plain.estimator.coefficients)
    assert (c.Ts, c.max_period, c.use_eta, c.name) == (plain.Ts, plain.max_period, True, "robust")
    # given bounds win; inf turns one off; a scalar is every joint's
    given = with_safeguards(plain, r, v_max=np.inf, eta_max=[1, 2, 3, 4, 5, 6], jump_speed=3.0,
                            max_consecutive=7)  # fmt: skip
    assert np.all(np.isinf(given.law_parameters[kernels.V_MAX]))
    assert given.law_parameters[kernels.ETA_MAX].tolist() == [1, 2, 3, 4, 5, 6]
    assert given.sample_guard.jump_speed.tolist() == [3.0] * 6
    assert given.sample_guard.max_consecutive == 7


def test_a_description_without_limits_leaves_the_safeguards_off():
    r, plain = _plain("rr")
    c = with_safeguards(plain, r)
    for _, symbol, values in safeguards(c)[:3]:
        assert np.all(np.isinf(values)), symbol
    header, _ = c_source(c, prefix="ctl")
    assert "#define CTL_SAFEGUARDS_OFF 6" in header
    listed = _listed(header)
    for symbol in ("V_MAX", "ETA_MAX", "JUMP_SPEED"):
        assert listed[symbol] == ["OFF on every joint (INFINITY: no bound)"]
    assert "Safeguards off: 6 joint bound(s) OFF" in header


@pytest.mark.parametrize("bad", [-1.0, 0.0, np.nan, [1.0, 2.0, 3.0], "fast"])
def test_a_bound_that_is_not_positive_per_joint_is_refused(bad):
    r, plain = _plain("rr")
    with pytest.raises(SettingsError, match="v_max"):
        with_safeguards(plain, r, v_max=bad)


def test_the_header_lists_each_safeguard_with_the_exported_value():
    r, plain = _plain("ur5")
    c = with_safeguards(plain, r, eta_max=[np.inf, 200.0, 300.0, 400.0, 500.0, 600.0])
    header, source = c_source(c, prefix="ctl")
    listed = _listed(header)
    assert set(listed) == {"V_MAX", "ETA_MAX", "JUMP_SPEED", "JUMP_ACCELERATION",
                           "MAX_CONSECUTIVE", "MAX_PERIOD", "TAU_MAX", "RATE_MAX"}  # fmt: skip
    guard = SampleGuard.from_robot(r)
    assert np.array_equal(_source_array(source, "JUMP_ACCELERATION"), guard.jump_acceleration)
    for _, symbol, values in safeguards(c):
        if values.size == 1:
            assert float(listed[symbol][0]) == values[0]
            continue
        assert np.array_equal(_source_array(source, symbol), values)  # what the C runs
        if np.all(np.isinf(values)):
            assert listed[symbol] == ["OFF on every joint (INFINITY: no bound)"]
            continue
        if np.all(values == values[0]):
            assert listed[symbol] == [f"{values[0]!r} on every joint"]
            continue
        for joint, line, value in zip(c.joint_names, listed[symbol], values, strict=True):
            name, shown = line.split(": ", 1)
            assert name == joint
            assert shown.startswith("OFF") if np.isinf(value) else float(shown) == value
    assert listed["ETA_MAX"][0] == "shoulder_pan_joint: OFF (INFINITY: no bound)"
    assert "#define CTL_SAFEGUARDS_OFF 1" in header
    assert "Command limits (TAU_MAX, RATE_MAX above), inside the update" in header
    # the default command limits: the effort limits, and no rate limit, saying why
    assert np.array_equal(_source_array(source, "TAU_MAX"), r.model.effortLimit)
    assert listed["RATE_MAX"] == ["OFF on every joint (INFINITY: no bound)"]
    assert "OFF by default: no description states a torque rate" in " ".join(
        w for w in header.split() if w != "*"
    )
    assert "#define CTL_TORQUE_LIMITS_OFF 0" in header
    assert "#define CTL_RATE_LIMITS_OFF 6" in header


def _compile(folder, flags, prefix="ctl"):
    return compile_c([folder / f"{prefix}.c"], folder / f"{prefix}.o", flags, link=False)


@pytest.mark.parametrize("flag", ["-ffast-math", "-Ofast", "-ffinite-math-only"])
def test_fast_math_refuses_to_compile_with_a_message(flag, tmp_path):
    export_c(_plain("rr")[1], tmp_path, prefix="ctl")
    built = _compile(tmp_path, ["-std=c99", flag])
    assert built.returncode != 0
    assert "ctl.c needs IEEE arithmetic for its NaN and infinity guards" in built.stderr
    assert "cc -std=c99 -O2 -ffp-contract=off -c ctl.c" in built.stderr


def test_the_documented_flags_compile_cleanly(tmp_path):
    r, plain = _plain("kinova")
    header, _ = export_c(with_safeguards(plain, r), tmp_path, prefix="ctl")
    line = re.search(r"Compile with: cc (.*) -c ctl\.c", header.read_text()).group(1)
    assert line.split() == list(COMPILE_FLAGS)
    built = _compile(tmp_path, [*line.split(), "-Wall", "-Wextra", "-pedantic", "-Werror"])
    assert built.returncode == 0, built.stderr


def test_cli_export_takes_the_description_limits_and_the_flags(tmp_path, capsys):
    given = ["export-c", "--robot", "ur5", "--lam", "400", "--omega-c", "10"]
    assert cli_main([*given, "--out", str(tmp_path), "--prefix", "a"]) == 0
    capsys.readouterr()
    source = (tmp_path / "a.c").read_text()
    limit = robot("ur5").model.velocityLimit
    assert np.array_equal(_source_array(source, "V_MAX"), 1.5 * limit)
    assert np.array_equal(_source_array(source, "JUMP_SPEED"), 2.0 * limit)
    assert np.all(np.isfinite(_source_array(source, "ETA_MAX")))
    assert "#define A_SAFEGUARDS_OFF 0" in (tmp_path / "a.h").read_text()
    guard = SampleGuard.from_robot(robot("ur5"))
    assert np.array_equal(_source_array(source, "JUMP_ACCELERATION"), guard.jump_acceleration)
    flags = ["--v-max", "inf", "--eta-max", "50", "--jump-speed", "1,2,3,4,5,6",
             "--jump-acceleration", "0"]  # fmt: skip
    assert cli_main([*given, *flags, "--out", str(tmp_path), "--prefix", "b"]) == 0
    err = capsys.readouterr().err
    assert "WARNING: safeguards OFF in the export: V_MAX on shoulder_pan_joint" in err
    source = (tmp_path / "b.c").read_text()
    assert np.all(np.isinf(_source_array(source, "V_MAX")))
    assert _source_array(source, "ETA_MAX").tolist() == [50.0] * 6
    assert _source_array(source, "JUMP_SPEED").tolist() == [1, 2, 3, 4, 5, 6]
    assert _source_array(source, "JUMP_ACCELERATION").tolist() == [0.0] * 6
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert cli_main([*given, "--v-max", "1,2", "--out", str(tmp_path)]) == 2
    assert "v_max must be one number or 6" in capsys.readouterr().err


def test_cli_paper_export_says_its_safeguards_are_off_and_takes_them_given(tmp_path, capsys):
    assert cli_main(["export-c", "--paper", "--out", str(tmp_path), "--prefix", "p"]) == 0
    err = capsys.readouterr().err
    assert "V_MAX on joint1, joint2; ETA_MAX on joint1, joint2; JUMP_SPEED on joint1" in err
    assert "TAU_MAX on joint1, joint2" in err  # the RR URDF states no effort limit
    assert "#define P_SAFEGUARDS_OFF 6" in (tmp_path / "p.h").read_text()
    assert "#define P_TORQUE_LIMITS_OFF 2" in (tmp_path / "p.h").read_text()
    flags = ["--v-max", "8", "--eta-max", "2000", "--jump-speed", "10", "--torque-limit", "20,10"]
    assert cli_main(["export-c", "--paper", *flags, "--out", str(tmp_path), "--prefix", "q"]) == 0
    assert "WARNING" not in capsys.readouterr().err
    header, source = (tmp_path / "q.h").read_text(), (tmp_path / "q.c").read_text()
    assert "#define Q_SAFEGUARDS_OFF 0" in header
    assert _source_array(source, "JUMP_SPEED").tolist() == [10.0, 10.0]
    assert "#define Q_TORQUE_LIMITS_OFF 0" in header
    assert _source_array(source, "TAU_MAX").tolist() == [20.0, 10.0]


def test_cli_export_takes_the_command_limits(tmp_path, capsys):
    """Default: the effort limits, no rate limit; --torque-limit off, --rate-limit given."""
    given = ["export-c", "--robot", "ur5", "--lam", "400", "--omega-c", "10"]
    effort = robot("ur5").model.effortLimit
    assert cli_main([*given, "--out", str(tmp_path), "--prefix", "a"]) == 0
    assert "WARNING" not in capsys.readouterr().err  # the rate limit is off by default
    source, header = (tmp_path / "a.c").read_text(), (tmp_path / "a.h").read_text()
    assert np.array_equal(_source_array(source, "TAU_MAX"), effort)
    assert np.all(np.isinf(_source_array(source, "RATE_MAX")))
    assert "#define A_RATE_LIMITS_OFF 6" in header
    flags = ["--torque-limit", "off,1,2,3,4,5", "--rate-limit", "500"]
    assert cli_main([*given, *flags, "--out", str(tmp_path), "--prefix", "b"]) == 0
    assert "TAU_MAX on shoulder_pan_joint" in capsys.readouterr().err
    source, header = (tmp_path / "b.c").read_text(), (tmp_path / "b.h").read_text()
    assert _source_array(source, "TAU_MAX").tolist() == [np.inf, 1, 2, 3, 4, 5]
    assert _source_array(source, "RATE_MAX").tolist() == [500.0] * 6
    assert "#define B_TORQUE_LIMITS_OFF 1" in header and "#define B_RATE_LIMITS_OFF 0" in header
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        assert cli_main([*given, "--rate-limit", "0", "--out", str(tmp_path)]) == 2
    assert "rate_limit must be > 0" in capsys.readouterr().err


def test_with_safeguards_keeps_the_controllers_command_limits():
    r, plain = _plain("ur5", command_limits=CommandLimits(torque=[10.0, np.inf, 3, 4, 5, 6],
                                                          rate=800.0))  # fmt: skip
    c = with_safeguards(plain, r)
    P = c.law_parameters
    assert P[kernels.TAU_MAX].tolist() == [10.0, r.model.effortLimit[1], 3, 4, 5, 6]
    assert P[kernels.RATE_MAX].tolist() == [800.0] * 6
    off = with_safeguards(plain, r, torque_limit=np.inf, rate_limit=np.inf)
    assert off.command_limits.off


def test_a_controller_without_the_anti_windup_is_not_exported():
    r, plain = _plain("rr", command_limits=CommandLimits(torque=5.0, anti_windup=False))
    with pytest.raises(SettingsError, match="anti-windup off"):
        c_source(plain)
