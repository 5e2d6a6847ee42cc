"""lumptrack: robust tracking control of robot manipulators from any URDF.

A high-gain estimator recovers, from joint positions alone, the velocities and one lumped
state η holding everything the controller does not know; a linearizing-like law cancels
η̂ using only a sign-consistent constant estimate ``A_e`` of the inverse inertia.

The public API is the names in ``__all__`` below, listed once; the subpackages
(``model``, ``control``, ``references``, ``sim``, ``studies``, ``viz``) hold the rest, and
modules whose name starts with an underscore are internal.
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version
from importlib.util import find_spec as _find_spec

from lumptrack.control.c_export import export_c
from lumptrack.control.controllers import (
    CommandLimits,
    ComputedTorqueController,
    Controller,
    EstimateLimits,
    PerfectController,
    ReferenceSample,
    RobustLawSettings,
    RobustTrackingController,
    SafetyMonitor,
    SampleGuard,
    TrackingGains,
    TripReason,
    nominal_diagonal_A_e,
    positive_diagonal_A_e,
)
from lumptrack.control.estimator import EstimatorGains, HighGainEstimator
from lumptrack.control.identification import DitheredController, identify_A_e
from lumptrack.control.tuner import TunedSettings, tune
from lumptrack.control.tuning import certify_A_e, design_gains, propose_diagonal_A_e
from lumptrack.model.robots import ROBOTS, Robot, load_robot, robot_names
from lumptrack.references.rr_reference import RRDuffingReference
from lumptrack.references.trajectories import (
    CartesianDuffingReference,
    DuffingJointReference,
    QuinticReference,
    Reference,
    SinusoidalJointReference,
)
from lumptrack.sim.batch import BatchCase, simulate_batch
from lumptrack.sim.disturbances import NoDisturbance, SinusoidalDisturbance
from lumptrack.sim.friction import JointFriction
from lumptrack.sim.metrics import TrackingMetrics, tracking_metrics
from lumptrack.sim.plant import ModelChange, Payload, Plant, perturbed_model
from lumptrack.sim.plotting_hook import register_result_plotter as _register_result_plotter
from lumptrack.sim.sensors import (
    DelayedSensor,
    Glitch,
    GlitchSensor,
    NoisySensor,
    QuantizedSensor,
    SensorChain,
)
from lumptrack.sim.simulate import SimulationResult, simulate

try:
    __version__ = _version("lumptrack")
    """The installed distribution's version (pyproject.toml is its one source)."""
except PackageNotFoundError:  # pragma: no cover - source tree on sys.path, not installed
    __version__ = "0+unknown"


def _plot_result(result, kind, *, ax=None, **options):
    """``SimulationResult.plot``: :func:`lumptrack.plot.plot`, imported on the first call.

    Registered here, above every layer, so that the core never imports plotting
    (:mod:`lumptrack.sim.plotting_hook`) and ``import lumptrack`` never imports matplotlib.
    """
    from lumptrack.plot import plot

    return plot(result, kind, ax=ax, **options)


_register_result_plotter(_plot_result)

_LAZY = {"MujocoPlant": "lumptrack.sim.mujoco_plant"}
"""Names whose module needs an optional extra, imported on first use only."""

# Names that moved out of the public API; reachable here for one more release.
_MOVED = {
    "PaperScenario": "lumptrack.studies.paper",
    "paper_scenario": "lumptrack.studies.paper",
}


def __getattr__(name: str):
    """Lazy names, imported on first use; moved names warn.

    ``lumptrack.plot`` (matplotlib only when plotting) and ``MujocoPlant`` (MuJoCo: the
    core never imports it).
    """
    import importlib

    if name == "plot":
        return importlib.import_module("lumptrack.plot")
    if name in _LAZY:
        try:
            module = importlib.import_module(_LAZY[name])
        except ImportError as exc:
            raise ImportError(
                f"lumptrack.{name} needs MuJoCo: pip install 'lumptrack[mujoco]' ({exc})"
            ) from exc
        return getattr(module, name)
    if name in _MOVED:
        import warnings

        warnings.warn(
            f"lumptrack.{name} moved to {_MOVED[name]}.{name}; the old name will stop "
            "working in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module 'lumptrack' has no attribute {name!r}")


__all__ = [
    "BatchCase",
    "CartesianDuffingReference",
    "ComputedTorqueController",
    "Controller",
    "DelayedSensor",
    "DitheredController",
    "DuffingJointReference",
    "EstimateLimits",
    "EstimatorGains",
    "HighGainEstimator",
    "JointFriction",
    "ModelChange",
    "MujocoPlant",
    "NoDisturbance",
    "NoisySensor",
    "Glitch",
    "GlitchSensor",
    "CommandLimits",
    "SafetyMonitor",
    "TripReason",
    "RobustLawSettings",
    "Payload",
    "PerfectController",
    "Plant",
    "QuantizedSensor",
    "QuinticReference",
    "ROBOTS",
    "RRDuffingReference",
    "Reference",
    "ReferenceSample",
    "Robot",
    "RobustTrackingController",
    "SampleGuard",
    "SensorChain",
    "SimulationResult",
    "SinusoidalDisturbance",
    "SinusoidalJointReference",
    "TrackingGains",
    "TrackingMetrics",
    "TunedSettings",
    "certify_A_e",
    "design_gains",
    "export_c",
    "identify_A_e",
    "load_robot",
    "nominal_diagonal_A_e",
    "perturbed_model",
    "positive_diagonal_A_e",
    "propose_diagonal_A_e",
    "robot_names",
    "simulate",
    "simulate_batch",
    "tracking_metrics",
    "tune",
]

if _find_spec("mujoco") is None:  # so that `from lumptrack import *` works without the extra
    __all__.remove("MujocoPlant")
