"""lumptrack: robust tracking control of robot manipulators from any URDF.

A high-gain estimator recovers, from joint positions alone, the velocities and one lumped
state η holding everything the controller does not know; a linearizing-like law cancels
η̂ using only a sign-consistent constant estimate ``A_e`` of the inverse inertia.
"""

from lumptrack.batch import BatchCase, simulate_batch
from lumptrack.controllers import (
    Controller,
    PerfectController,
    ReferenceSample,
    RobustTrackingController,
    TrackingGains,
    nominal_diagonal_A_e,
    positive_diagonal_A_e,
)
from lumptrack.disturbances import NoDisturbance, SinusoidalDisturbance
from lumptrack.estimator import EstimatorGains, HighGainEstimator
from lumptrack.friction import JointFriction
from lumptrack.metrics import TrackingMetrics, tracking_metrics
from lumptrack.plant import ModelChange, Payload, Plant, perturbed_model
from lumptrack.references import Reference, SinusoidalJointReference
from lumptrack.robots import ROBOTS, Robot, load_robot, robot_names
from lumptrack.simulate import SimulationResult, simulate

__version__ = "0.1.0"

__all__ = [
    "ROBOTS",
    "BatchCase",
    "Controller",
    "EstimatorGains",
    "HighGainEstimator",
    "JointFriction",
    "ModelChange",
    "NoDisturbance",
    "Payload",
    "PerfectController",
    "Plant",
    "Reference",
    "ReferenceSample",
    "Robot",
    "RobustTrackingController",
    "SimulationResult",
    "SinusoidalDisturbance",
    "SinusoidalJointReference",
    "TrackingGains",
    "TrackingMetrics",
    "load_robot",
    "nominal_diagonal_A_e",
    "perturbed_model",
    "positive_diagonal_A_e",
    "robot_names",
    "simulate",
    "simulate_batch",
    "tracking_metrics",
]
