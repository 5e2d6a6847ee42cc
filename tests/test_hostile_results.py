"""A received result file is untrusted input: every hostile form is a one-line typed error
(exit 2), and nothing from outside the description's own packages is read or embedded."""

import json
import warnings

import numpy as np
import pytest

from lumptrack.cli import main as cli_main
from lumptrack.errors import MissingMeshWarning, ResultFileError
from lumptrack.model.robots import robot_for_result
from lumptrack.sim.simulate import SimulationResult


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    from lumptrack.sim.simulate import simulate
    from lumptrack.studies.paper import paper_scenario

    s = paper_scenario()
    result = simulate(s.plant, s.robust(), s.reference, duration=0.05)
    path = tmp_path_factory.mktemp("good") / "run.npz"
    result.save(path)
    return path


def _rewritten(good, path, *, meta=None, arrays=None, meta_text=None):
    """``good`` with its metadata (a dict, or raw JSON text) or arrays replaced."""
    with np.load(good) as data:
        content = {name: data[name] for name in data.files}
    document = json.loads(str(content["meta"]))
    if meta is not None:
        meta(document)
    content["meta"] = np.array(meta_text if meta_text is not None else json.dumps(document))
    if arrays is not None:
        arrays(content)
    np.savez_compressed(path, **content)
    return path


def _plot_fails(path, tmp_path, capsys, message, command="plot"):
    capsys.readouterr()
    out = tmp_path / ("figures" if command == "plot" else "snap.html")
    assert cli_main([command, str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("lumptrack: error:") and len(err.strip().splitlines()) == 1, err
    assert message in err, err
    assert not out.exists() or (out.is_dir() and not any(out.iterdir()))


def _source(document, **record):
    document["info"]["robot_source"] = {"kind": "registry", "location": "rr", "text": "",
                                        "options": {}, **record}  # fmt: skip


HOSTILE_SOURCES = {
    "an unknown option": (dict(options={"evil": 1}), "option 'evil'"),
    "an option of the wrong type": (dict(options={"locked_joints": 5}), "a list of joint names"),
    "a mapping of the wrong type": (dict(options={"xacro_args": {"a": 1}}), "name -> string"),
    "an unknown key": (dict(command="rm -rf /"), "key 'command'"),
    "an unknown kind": (dict(kind="python"), "kind is 'python'"),
    "options that are a list": (dict(options=[1, 2]), "a mapping of loading options"),
}


@pytest.mark.parametrize("case", list(HOSTILE_SOURCES))
def test_stored_loading_options_are_checked_against_their_schema(case, good, tmp_path, capsys):
    record, message = HOSTILE_SOURCES[case]
    path = _rewritten(good, tmp_path / "bad.npz", meta=lambda d: _source(d, **record))
    with pytest.raises(ResultFileError, match="robot_source"):
        SimulationResult.load(path)
    _plot_fails(path, tmp_path, capsys, message)


def test_the_options_the_loader_stores_are_accepted(good, tmp_path):
    options = {
        "locked_joints": ["a"],
        "locked_positions": {"a": 0.5},
        "lock_grippers": True,
        "package_dirs": ["/opt/pkgs"],
        "xacro_args": {"arm": "left"},
        "density": None,
    }
    path = _rewritten(good, tmp_path / "ok.npz", meta=lambda d: _source(d, options=options))
    assert SimulationResult.load(path).info["robot_source"]["options"] == options


def test_metadata_nested_100000_deep_is_refused(good, tmp_path, capsys):
    head = '{"format_version": 1, "Ts": 0.001, "robot": "rr", "controller": "x", '
    head += '"joint_names": ["joint1", "joint2"], "info": {"x": '
    deep = head + "[" * 100_000 + "]" * 100_000 + "}}"
    path = _rewritten(good, tmp_path / "deep.npz", meta_text=deep)
    _plot_fails(path, tmp_path, capsys, "nested too deeply")


def test_metadata_nested_past_the_bound_is_refused(good, tmp_path, capsys):
    def nest(document):
        value = 1
        for _ in range(40):
            value = [value]
        document["info"]["x"] = value

    path = _rewritten(good, tmp_path / "deep.npz", meta=nest)
    _plot_fails(path, tmp_path, capsys, "nested deeper than 32 levels")


def test_garbage_model_text_is_a_typed_error(good, tmp_path, capsys):
    def garbage(document):
        _source(document, kind="model", text="garbage \x00 not a model")

    path = _rewritten(good, tmp_path / "garbage.npz", meta=garbage)
    _plot_fails(path, tmp_path, capsys, "serialized pin.Model cannot be read", "snapshot")


def test_zero_samples_and_time_running_backwards_are_refused(good, tmp_path, capsys):
    def empty(content):
        for name, value in content.items():
            if name != "meta":
                content[name] = value[:0]

    def backwards(content):
        content["t"] = content["t"][::-1].copy()

    path = _rewritten(good, tmp_path / "empty.npz", arrays=empty)
    _plot_fails(path, tmp_path, capsys, "holds no samples")
    path = _rewritten(good, tmp_path / "back.npz", arrays=backwards)
    _plot_fails(path, tmp_path, capsys, "its time does not increase at sample 1")


URDF = """<robot name="evil">
  <link name="base"/>
  <link name="arm">
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>
      <origin xyz="0 0 0.1"/></inertial>
    <visual><geometry><mesh filename="{uri}"/></geometry></visual>
  </link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
</robot>
"""


@pytest.mark.parametrize("how", ["package", "relative", "absolute", "file"])
def test_a_mesh_path_that_leaves_its_package_is_never_read(how, tmp_path):
    secret = tmp_path / "x" / "secret.stl"
    secret.parent.mkdir()
    secret.write_text("solid secret\nendsolid secret\n")
    climb = "../" * 40 + str(secret).lstrip("/")
    uri = {
        "package": f"package://evil/{climb}", "relative": climb, "absolute": str(secret),
        "file": f"file://{secret}",
    }[how]  # fmt: skip
    (tmp_path / "evil" / "urdf").mkdir(parents=True)
    info = {"robot_source": {"kind": "urdf", "location": str(tmp_path / "evil/urdf/gone.urdf"),
                             "text": URDF.format(uri=uri), "options": {}}}  # fmt: skip
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot, how_built = robot_for_result(info, "evil", ["j"])
    assert "embedded" in how_built
    missing = [w for w in caught if issubclass(w.category, MissingMeshWarning)]
    assert missing and any("not searched" in str(w.message) for w in missing), [
        str(w.message) for w in caught
    ]
    assert str(secret) not in robot.urdf_xml and "secret" not in robot.urdf_xml


def test_an_absolute_mesh_path_is_read_below_a_folder_the_user_allows(tmp_path):
    """The remedy the refusal names: the folder passed as a package dir is allowed."""
    mesh = tmp_path / "meshes" / "arm.stl"
    mesh.parent.mkdir()
    import trimesh

    trimesh.creation.box((0.05, 0.05, 0.2)).export(mesh)
    (tmp_path / "evil" / "urdf").mkdir(parents=True)
    info = {"robot_source": {"kind": "urdf", "location": str(tmp_path / "evil/urdf/gone.urdf"),
                             "text": URDF.format(uri=str(mesh)), "options": {}}}  # fmt: skip
    with pytest.warns(MissingMeshWarning, match="outside the description's folders"):
        robot_for_result(info, "evil", ["j"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", MissingMeshWarning)
        robot, _ = robot_for_result(info, "evil", ["j"], package_dirs=[str(tmp_path / "meshes")])
    assert str(mesh.resolve()) in robot.urdf_xml
