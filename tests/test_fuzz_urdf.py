"""Corrupted URDFs either load into a model with finite dynamics or raise a lumptrack error.

Corruptions of the RR arm's and the UR5's URDF text, seeded: a deleted element, two
numbers swapped, one number replaced by NaN, ±inf, its negative, zero, a huge value or a
word. Every case must end in a :class:`~lumptrack.errors.LumptrackError` or in a robot
whose forward dynamics (ABA), mass matrix and gravity are finite at random states —
never another exception, never a model that gives NaN later.
"""

from __future__ import annotations

import re
import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from lumptrack.errors import LumptrackError, RobotLoadWarning
from lumptrack.model.robots import example_robot_data_share, load_robot
from lumptrack.model.rr_urdf import rr_arm_urdf

CASES_PER_ROBOT = 200
NUMBER = re.compile(r"-?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _sources() -> dict[str, str]:
    ur5 = (
        example_robot_data_share() / "example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
    )
    return {"rr": rr_arm_urdf(), "ur5": ur5.read_text()}


def _delete_element(xml: str, rng: np.random.Generator) -> str:
    root = ET.fromstring(xml)
    pairs = [(parent, child) for parent in root.iter() for child in parent]
    parent, child = pairs[rng.integers(len(pairs))]
    parent.remove(child)
    return ET.tostring(root, encoding="unicode")


def _number_spans(xml: str) -> list[tuple[int, int]]:
    spans = []
    for attribute in re.finditer(r'="([^"]*)"', xml):
        for number in NUMBER.finditer(attribute.group(1)):
            start = attribute.start(1) + number.start()
            spans.append((start, start + len(number.group())))
    return spans


def _swap_numbers(xml: str, rng: np.random.Generator) -> str:
    spans = _number_spans(xml)
    i, j = sorted(rng.choice(len(spans), size=2, replace=False))
    (a0, a1), (b0, b1) = spans[i], spans[j]
    return xml[:a0] + xml[b0:b1] + xml[a1:b0] + xml[a0:a1] + xml[b1:]


def _replace_number(xml: str, rng: np.random.Generator) -> str:
    spans = _number_spans(xml)
    start, end = spans[rng.integers(len(spans))]
    old = xml[start:end]
    choices = ("nan", "inf", "-inf", f"-{old.lstrip('-')}", "0", "1e9", "-1e-3", "abc", "")
    return xml[:start] + choices[rng.integers(len(choices))] + xml[end:]


CORRUPTIONS = (_delete_element, _swap_numbers, _replace_number)


def _check_dynamics(robot, text: str, rng: np.random.Generator) -> None:
    model = robot.model
    # nothing was dropped silently: the model carries every kilogram the URDF states
    root = ET.fromstring(text)
    stated = sum(float(m.get("value")) for m in root.findall("link/inertial/mass"))
    loaded = sum(model.inertias[i].mass for i in range(model.njoints))
    assert np.isclose(loaded, stated, rtol=1e-9), (loaded, stated)
    data = model.createData()
    for _ in range(3):
        theta = rng.uniform(-np.pi, np.pi, model.nv)
        q = pin.integrate(model, pin.neutral(model), theta)
        v = rng.normal(size=model.nv)
        tau = rng.normal(size=model.nv)
        a = pin.aba(model, data, q, v, tau)
        M = pin.crba(model, data, q)
        g = pin.computeGeneralizedGravity(model, data, q)
        assert np.all(np.isfinite(a)) and np.all(np.isfinite(M)) and np.all(np.isfinite(g))
        assert np.all(np.isfinite(robot.frame_position(q)))


@pytest.mark.parametrize("name", ["rr", "ur5"])
def test_corrupted_urdfs_load_validly_or_raise_a_lumptrack_error(name, tmp_path):
    xml = _sources()[name]
    rng = np.random.default_rng(20261214 + len(name))
    outcomes = {"loaded": 0, "refused": 0}
    path = tmp_path / f"{name}_fuzz.urdf"
    for case in range(CASES_PER_ROBOT):
        corrupt = CORRUPTIONS[case % len(CORRUPTIONS)]
        text = corrupt(xml, rng)
        path.write_text(text)
        try:
            with warnings.catch_warnings():  # a chosen end effector, a repair: said, fine
                warnings.simplefilter("ignore", RobotLoadWarning)
                robot = load_robot(path)
        except LumptrackError as exc:
            # the message names the culprit: 'link1' (ours) or [joint1] (the parser's)
            assert re.search(r"'[^']+'|\[[^\]]+\]", str(exc)), f"case {case}: {exc}"
            outcomes["refused"] += 1
            continue
        except Exception as exc:  # pragma: no cover - this is the failure being hunted
            pytest.fail(f"case {case} ({corrupt.__name__}) raised {type(exc).__name__}: {exc}")
        _check_dynamics(robot, text, rng)
        outcomes["loaded"] += 1
    print(name, outcomes)
    # the corruptions must exercise both outcomes, or the test proves nothing
    assert outcomes["loaded"] >= 0.1 * CASES_PER_ROBOT, outcomes
    assert outcomes["refused"] >= 0.1 * CASES_PER_ROBOT, outcomes
