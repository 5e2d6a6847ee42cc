"""Visualization of simulation results (never imported by the core).

- :mod:`lumptrack.viz.meshcat`: animated, self-contained HTML snapshots built by a real
  meshcat server (:func:`write_snapshot`), and the pieces for interactive use.
"""

from lumptrack.viz.meshcat import (
    AnimationFrames,
    MeshcatServer,
    SnapshotSettings,
    build_scene,
    connect,
    notebook_view,
    snapshot_html,
    write_snapshot,
)

__all__ = [
    "AnimationFrames",
    "MeshcatServer",
    "SnapshotSettings",
    "build_scene",
    "connect",
    "notebook_view",
    "snapshot_html",
    "write_snapshot",
]
