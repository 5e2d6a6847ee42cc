"""Every remedy a refusal names works; inertia="geometry" never leaves a moving link massless."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

from lumptrack.errors import RobotLoadWarning, RobotModelError
from lumptrack.model.robots import load_robot
from support.mjcf_corpus import box_stl

INERTIA = '<inertia ixx="{a}" iyy="{b}" izz="{c}" ixy="0" ixz="0" iyz="0"/>'


def urdf(upper_inertial: str, upper_geometry: str, tmp_path, name="arm.urdf"):
    text = f"""<?xml version="1.0"?>
<robot name="arm">
  <link name="base"/>
  <link name="upper">{upper_inertial}{upper_geometry}</link>
  <link name="fore">
    <inertial><origin xyz="0 0 0.1"/><mass value="0.6"/>
      {INERTIA.format(a=0.01, b=0.01, c=0.002)}</inertial>
  </link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="50" velocity="3"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="50"
    velocity="3"/></joint>
</robot>
"""
    path = tmp_path / name
    path.write_text(text)
    return path


BOX = '<collision><geometry><box size="0.05 0.05 0.3"/></geometry></collision>'
BAD = (
    '<inertial><origin xyz="0 0 0.15"/><mass value="1.0"/>'
    + INERTIA.format(a=0.01, b=0.01, c=0.0214)  # I1 + I2 < I3 by 7 %
    + "</inertial>"
)


def _load(path, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RobotLoadWarning)
        return load_robot(path, end_effector="fore", **options)


def _remedy(message: str) -> dict:
    """The load options a refusal's message names, parsed from it."""
    options = {}
    for key, value in re.findall(r"(\w+)=(\"[^\"]*\"|'[^']*'|\[[^\]]*\]|\{[^}]*\})", message):
        options[key] = eval(value)  # noqa: S307 - the message's own Python literal
    return options


def test_the_geometry_remedy_replaces_an_invalid_inertial(tmp_path):
    path = urdf(BAD, BOX, tmp_path)
    with pytest.raises(RobotModelError, match='inertia="geometry"') as info:
        _load(path)
    options = _remedy(str(info.value))
    assert options == {"inertia": "geometry"}
    robot = _load(path, **options)  # the remedy works
    (fill,) = robot.inertia_fills
    assert fill.link == "upper" and np.isclose(fill.mass, 1000 * 0.05 * 0.05 * 0.3)
    assert "upper" in robot.describe()


def test_the_lock_remedies_work(tmp_path):
    path = urdf(BAD.replace("0.0214", "0.004"), BOX, tmp_path)  # a valid arm
    text = path.read_text().replace(
        'type="revolute"><parent link="upper"',
        'type="revolute"><mimic joint="shoulder" multiplier="1"/><parent link="upper"',
    )
    path.write_text(text)
    assert _load(path).nv == 1  # by default the follower moves with its leader
    with pytest.raises(RobotModelError, match="locked_joints") as info:
        _load(path, mimic="lock")
    message = str(info.value)
    named = re.findall(r"(\w+)=(\"[^\"]*\"|'[^']*'|\[[^\]]*\])", message)
    assert named[1:] == [("mimic", "'follow'"), ("locked_joints", "['shoulder']"),
                     ("mimic", "'independent'")]  # fmt: skip
    assert _load(path, mimic="follow").joint_names == ["shoulder"]  # each remedy it names
    with pytest.raises(RobotModelError, match="every movable joint is locked"):
        _load(path, mimic="lock", locked_joints=["shoulder"])  # a different, documented refusal
    robot = _load(path, mimic="independent")
    assert robot.nv == 2
    stuck = path.read_text().replace('lower="-2" upper="2"', 'lower="0.5" upper="0.5"', 1)
    path.write_text(stuck.replace('<mimic joint="shoulder" multiplier="1"/>', ""))
    with pytest.raises(RobotModelError, match="cannot") as info:
        _load(path)
    message = str(info.value)
    locked = re.search(r"locked_joints=(\[[^\]]*\])", message).group(1)
    positions = re.search(r"locked_positions=(\{[^}]*\})", message).group(1)
    robot = _load(path, locked_joints=eval(locked), locked_positions=eval(positions))  # noqa: S307
    assert robot.joint_names == ["elbow"]


@pytest.mark.parametrize("case", ["empty", "garbage", "flat", "zero scale", "nan size"])
def test_degenerate_geometry_never_leaves_a_moving_link_massless(case, tmp_path):
    mesh = tmp_path / "m.stl"
    scale = "1 1 1"
    if case == "empty":
        mesh.write_bytes(bytes(80) + (0).to_bytes(4, "little"))
    elif case == "garbage":
        mesh.write_bytes(b"solid \x00\xff not a mesh at all" * 7)
    elif case == "flat":
        box_stl(mesh, [0, 0, 0], [0.05, 0.05, 0.0])
    else:
        box_stl(mesh, [0, 0, 0], [0.05, 0.05, 0.3])
        scale = "0 0 0" if case == "zero scale" else "1 1 1"
    if case == "nan size":
        bad = '<collision><geometry><box size="nan 0.05 0.3"/></geometry></collision>'
    else:
        bad = (
            f'<collision><geometry><mesh filename="{mesh}" scale="{scale}"/></geometry></collision>'
        )
    # only that geometry: a typed refusal naming the link and what to give it
    path = urdf("", bad, tmp_path, "only.urdf")
    with pytest.raises(RobotModelError, match="link 'upper'.*give the link an <inertial>"):
        _load(path, inertia="geometry")
    # with a readable visual box too: the fill falls back to it and says why
    visual = '<visual><geometry><box size="0.05 0.05 0.3"/></geometry></visual>'
    path = urdf("", bad + visual, tmp_path, "fallback.urdf")
    robot = _load(path, inertia="geometry")
    (fill,) = robot.inertia_fills
    assert fill.source.startswith("visual") and "skipped a collision shape" in fill.note
    assert np.isclose(fill.mass, 1000 * 0.05 * 0.05 * 0.3)
