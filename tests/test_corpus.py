"""The corpus: every URDF of example-robot-data and broken variants load and run, or are refused.

Each description is loaded as a user would (``load_robot(path)``, nothing else; a stripped
one with ``inertia="geometry"``, as its refusal says) and runs one second of closed loop:
the robust controller with A_e = M⁻¹(home) of the nominal model, λ = 100 rad/s, ω_c = 10 rad/s at
Ts = 2 ms, on the nominal plant without torque limits (the URDF's would make it a
test of actuator sizing; a fixed-base humanoid cannot hold its legs up), tracking sinusoids
of 0.15 rad (or 1 cm, within the joint limits) around home. A description that is not
run is refused with a :class:`~lumptrack.errors.LumptrackError` whose message matches one
of :data:`REFUSALS`. The counts by outcome are the user guide's table
(docs/guide/any-arm.md), checked here.
"""

from __future__ import annotations

import io
import re
import warnings
from collections import Counter
from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from PIL import Image

from lumptrack.control.controllers import RobustTrackingController, TrackingGains
from lumptrack.control.estimator import EstimatorGains
from lumptrack.errors import (
    InertiaRepairWarning,
    LumptrackError,
    LumptrackWarning,
    MissingMeshWarning,
    SimulationDivergedError,
)
from lumptrack.model.robots import load_robot
from lumptrack.references.trajectories import SinusoidalJointReference
from lumptrack.sim.plant import Plant
from lumptrack.sim.simulate import simulate
from lumptrack.viz import write_snapshot
from support.browser import HeadlessChromium, find_chromium
from support.corpus import (
    add_mimic_gripper,
    erd_robots,
    erd_urdfs,
    kinematic_result,
    label,
    ros_package,
    strip_inertials,
    tiny_violation,
)

GUIDE_PAGE = Path(__file__).resolve().parent.parent / "docs" / "guide" / "any-arm.md"

REFUSALS = {
    "floating base": r"floating base",
    "no movable joint": r"has no movable joint",
    "impossible inertia": r"(negative principal moment|break the triangle inequality)",
    "a joint moves no inertia": r"(mass matrix is singular|moves nothing with mass)",
    "not a valid URDF": r"Pinocchio cannot parse",
}
"""Every reason a description of the corpus may be refused for: name → message pattern."""

TS, LAM, OMEGA, DURATION = 2e-3, 100.0, 10.0, 1.0  # [s], [rad/s], [rad/s], [s]

# Arms the variants are made of: (URDF, end-effector link the gripper is fixed to).
ARMS = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0"),
    "panda": ("panda_description/urdf/panda.urdf", "panda_link8"),
    "kinova": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef"),
    "so101": ("so_arm_description/urdf/so101.urdf", "gripper_frame_link"),
    "double_pendulum": ("double_pendulum_description/urdf/double_pendulum.urdf", "link2"),
}


def run_closed_loop(robot) -> dict:
    """One second of closed loop; the facts the test checks."""
    A_e = pin.computeMinverse(robot.model, robot.model.createData(), robot.home())
    A_e = np.triu(A_e) + np.triu(A_e, 1).T  # M⁻¹(home): coupled trees need the full one
    # the default sample guard: its jump check allows for the acceleration the torque range
    # gives, so the untuned start that lets TIAGo's torso fall faster than twice its
    # velocity limit before η̂ holds it is not taken for a broken encoder
    controller = RobustTrackingController(
        robot, A_e=A_e, estimator_gains=EstimatorGains(LAM),
        tracking_gains=TrackingGains.from_bandwidth(OMEGA), Ts=TS,
    )  # fmt: skip
    prismatic = np.array([j.kind == "prismatic" for j in robot.joints])
    room = np.minimum(robot.home_theta - robot.lower_limits, robot.upper_limits - robot.home_theta)
    amplitude = np.minimum(np.where(prismatic, 0.01, 0.15), 0.5 * room)
    reference = SinusoidalJointReference(robot, amplitude, 0.5, center=robot.home_theta)
    plant = Plant(robot, torque_limits=np.full(robot.nv, np.inf))
    result = simulate(plant, controller, reference, duration=DURATION)
    return {
        "finite": bool(np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.tau))),
        "samples": len(result),
        "error": float(np.abs(result.q - result.q_ref).max()) if robot.nq == robot.nv else 0.0,
    }


def outcome(path: Path, **options) -> tuple[str, str, list[str]]:
    """``(outcome, detail, warning classes)`` of loading and running one description."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LumptrackWarning)
        try:
            robot = load_robot(path, **options)
        except LumptrackError as exc:
            message = str(exc)
            reason = next((k for k, p in REFUSALS.items() if re.search(p, message)), None)
            if reason is None:
                return "unlisted refusal", f"{type(exc).__name__}: {message}", []
            if reason == "impossible inertia" and "inertia" not in options:
                # the refusal names the remedy: take it, as a user would
                got, detail, kinds = outcome(path, inertia="geometry", **options)
                if got.startswith("ran"):
                    return "ran with inertia='geometry'", detail, kinds
            return f"refused: {reason}", message, []
        try:
            facts = run_closed_loop(robot)
        except SimulationDivergedError as exc:
            return "diverged", str(exc)[:300], []
    kinds = sorted({w.category.__name__ for w in caught if issubclass(w.category, Warning)})
    if not facts["finite"] or facts["samples"] != round(DURATION / TS):
        return "failed run", str(facts), kinds
    repaired = any(w.category is InertiaRepairWarning for w in caught)
    if options.get("inertia") == "geometry":
        return "ran with inertia='geometry'", f"{robot!r}", kinds
    return ("ran after a stated repair" if repaired else "ran as given"), f"{robot!r}", kinds


@cache
def variants(folder: str) -> dict[str, tuple[Path, dict]]:
    """The generated variants: name → (URDF path, loading options)."""
    root = Path(folder)
    out: dict[str, tuple[Path, dict]] = {}
    for arm, (urdf, tip) in ARMS.items():
        xml = (erd_robots() / urdf).read_text()
        base = erd_robots() / urdf
        for kind, text, options in (
            ("stripped", strip_inertials(xml), {"inertia": "geometry"}),
            ("mimic gripper", add_mimic_gripper(xml, parent=tip), {}),
            ("tiny violation", tiny_violation(xml)[0], {}),
        ):
            path = root / kind.replace(" ", "_") / base.parent.relative_to(erd_robots()) / base.name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)  # its package:// meshes still resolve to example-robot-data
            out[f"{arm}: {kind}"] = (path, options)
    for arm, layout, extra in (
        ("ur5", "package name != folder", {}),
        ("ur5", "mesh missing", {"missing": ("forearm.dae",)}),
        ("so101", "upper-case extensions", {"upper_case": True}),
    ):
        where = root / layout.replace(" ", "_").replace("!=", "ne")
        path = ros_package(
            erd_robots() / ARMS[arm][0], where, package=f"{arm}_description",
            folder=f"{arm}_e_description", **extra,
        )  # fmt: skip
        out[f"{arm}: {layout}"] = (path, {})
    return out


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict[str, tuple[str, str, list[str]]]:
    folder = tmp_path_factory.mktemp("corpus")
    cases = {f"erd: {label(p)}": (p, {}) for p in erd_urdfs()}
    cases.update(variants(str(folder)))
    return {name: outcome(path, **options) for name, (path, options) in cases.items()}


def table(results: dict) -> str:
    """The guide's table: counts by outcome, for the shipped URDFs and the variants."""
    kinds = sorted({r[0] for r in results.values()})
    rows = ["| outcome | example-robot-data URDFs | generated variants |", "|---|---:|---:|"]
    erd = Counter(r[0] for n, r in results.items() if n.startswith("erd: "))
    gen = Counter(r[0] for n, r in results.items() if not n.startswith("erd: "))
    for kind in kinds:
        rows.append(f"| {kind} | {erd[kind]} | {gen[kind]} |")
    rows.append(f"| **total** | {sum(erd.values())} | {sum(gen.values())} |")
    return "\n".join(rows)


def test_the_corpus_holds_every_shipped_urdf():
    assert len(erd_urdfs()) >= 60


@pytest.mark.slow
def test_every_description_runs_or_is_refused_for_a_listed_reason(corpus):
    for name, (got, detail, _) in sorted(corpus.items()):
        print(f"{name:70s} {got}")
        assert got.startswith(("ran", "refused: ")), f"{name}: {got}: {detail}"
    print(table(corpus))


@pytest.mark.slow
def test_the_variants_run_and_say_what_was_done(corpus):
    for arm in ARMS:
        assert corpus[f"{arm}: stripped"][0] == "ran with inertia='geometry'", arm
        assert corpus[f"{arm}: mimic gripper"][0].startswith("ran"), arm
        got, _, kinds = corpus[f"{arm}: tiny violation"]
        assert got == "ran after a stated repair" and "InertiaRepairWarning" in kinds, arm
    assert corpus["ur5: package name != folder"][0] == "ran as given"
    assert "MissingMeshWarning" in corpus["ur5: mesh missing"][2]
    assert corpus["so101: upper-case extensions"][0] == "ran as given"
    assert "MissingMeshWarning" not in corpus["so101: upper-case extensions"][2]
    # the registry's arms run as given from their files too
    for urdf, _ in ARMS.values():
        assert corpus[f"erd: {urdf}"][0].startswith("ran"), urdf


@pytest.mark.slow
def test_the_guide_table_is_the_measured_one(corpus):
    text = GUIDE_PAGE.read_text()
    start = text.index("<!-- corpus table -->")
    end = text.index("<!-- /corpus table -->")
    assert text[start:end].split("\n", 1)[1].strip() == table(corpus), table(corpus)


def test_mesh_missing_variant_names_the_mesh(tmp_path):
    path, _ = variants(str(tmp_path))["ur5: mesh missing"]
    with pytest.warns(MissingMeshWarning, match="forearm.dae"):
        load_robot(path, end_effector="tool0")


SNAPSHOT_CASES = (
    "so101: upper-case extensions",
    "panda: mimic gripper",
    "ur5: mesh missing",
    "erd: talos_data/robots/talos_left_arm.urdf",
)


@pytest.mark.browser
@pytest.mark.slow
def test_a_subset_gives_snapshots_that_draw_in_chromium(tmp_path):
    if find_chromium() is None:
        pytest.skip("headless Chromium not found")
    cases = {f"erd: {label(p)}": (p, {}) for p in erd_urdfs()}
    cases.update(variants(str(tmp_path / "variants")))
    with HeadlessChromium(width=320, height=240) as browser:
        for name in SNAPSHOT_CASES:
            path, options = cases[name]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", LumptrackWarning)  # the load says what it did
                robot = load_robot(path, **options)
                html = write_snapshot(
                    kinematic_result(robot), tmp_path / f"{len(name)}.html", robot=robot
                )
            report = browser.load(html, settle=0.5)
            assert report.errors == [], (name, report.errors)
            browser.wait_for("window.viewer && viewer.animator.actions.length > 0")
            browser.show_snapshot_time(0.0)
            shown = _pixels(browser.screenshot())
            browser.evaluate(
                "viewer.scene_tree.find(['meshcat','lumptrack','robot']).object.visible = false;"
                " true"
            )
            browser.show_snapshot_time(0.0)
            hidden = _pixels(browser.screenshot())
            share = float(np.mean(np.max(np.abs(shown - hidden), axis=-1) > 24))
            print(f"{name}: the robot covers {share:.1%} of the view")
            assert share > 0.01, name
            assert html.stat().st_size <= 15e6, name


def _pixels(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
