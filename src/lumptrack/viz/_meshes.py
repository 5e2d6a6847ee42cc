"""Meshes of a snapshot: a byte budget, simplification to fit it, and stand-ins.

A snapshot embeds every mesh file it draws (base64 in the HTML, 4/3 of the file's bytes).
When the meshes of a robot, fixed and locked parts included, would exceed the budget,
each mesh is simplified by *vertex clustering*: vertices are merged on a regular grid
whose cell is chosen (by bisection) so that the mesh keeps its share of the budget, and
triangles that collapse are dropped. The result is embedded as a triangle buffer (float32
positions, uint32 indices), in the mesh's main colour.

A part whose mesh is missing or unreadable is drawn as a *stand-in*: its collision
geometry when the link has some, else a capsule from the link's origin to its children's
joints (a sphere for a leaf link).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pinocchio as pin

BASE64 = 4.0 / 3.0
"""Size of base64 text per byte embedded."""

BYTES_PER_FACE = 45.0
"""Embedded bytes per triangle of a simplified mesh [B]: 12 B of indices and about one
vertex of 12 B, as base64 (34 B measured on Baxter's meshes), with a margin."""

_EMBEDDED_SUFFIXES = (".dae", ".stl", ".obj")  # meshcat embeds these files as they are


def embedded_bytes(obj: pin.GeometryObject) -> float:
    """Bytes a geometry object adds to the HTML when embedded as it is [B]."""
    path = obj.meshPath
    if not path or not os.path.isfile(path):
        return 0.0
    size = os.path.getsize(path)
    if path.lower().endswith(_EMBEDDED_SUFFIXES):
        return BASE64 * size
    return BASE64 * 2.0 * size  # converted to a triangle buffer by Pinocchio: about 2x


def face_targets(geom: pin.GeometryModel, budget: float) -> dict[int, int]:
    """Triangles each mesh may keep so that all meshes fit ``budget`` bytes.

    Returns an empty dict when everything fits as it is; otherwise, for every mesh, the
    triangle count of its share of the budget (shares proportional to the bytes as is).
    """
    sizes = {i: embedded_bytes(obj) for i, obj in enumerate(geom.geometryObjects)}
    total = sum(sizes.values())
    if total <= budget:
        return {}
    targets = {}
    for i, size in sizes.items():
        if size > 0:
            targets[i] = max(12, int(budget * size / total / BYTES_PER_FACE))
    return targets


def load_triangles(path: str) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float] | None]:
    """Vertices ``(V, 3)``, triangles ``(F, 3)`` and main colour (RGB 0–1, or ``None``)."""
    import trimesh

    mesh = trimesh.load(path, force="mesh")
    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if faces.size == 0:
        raise ValueError(f"{path} holds no triangles")
    color = None
    visual = getattr(mesh, "visual", None)
    try:
        main = np.asarray(visual.main_color, dtype=float)[:3] / 255.0
        color = tuple(float(c) for c in main)
    except (AttributeError, TypeError, ValueError, IndexError):
        color = None
    return vertices, faces, color


def cluster(vertices: np.ndarray, faces: np.ndarray, cell: float):
    """Merge vertices on a grid of ``cell`` [m]; drop collapsed and repeated triangles."""
    keys = np.floor((vertices - vertices.min(axis=0)) / cell).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    count = int(inverse.max()) + 1
    merged = np.zeros((count, 3))
    np.add.at(merged, inverse, vertices)
    merged /= np.bincount(inverse, minlength=count)[:, None]
    tri = inverse[faces]
    keep = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
    tri = tri[keep]
    if tri.size:
        _, first = np.unique(np.sort(tri, axis=1), axis=0, return_index=True)
        tri = tri[np.sort(first)]
    used, tri = np.unique(tri, return_inverse=True)
    return merged[used], tri.reshape(-1, 3)


def simplify(vertices: np.ndarray, faces: np.ndarray, target: int):
    """A mesh of at most about ``target`` triangles (vertex clustering, cell by bisection)."""
    if len(faces) <= target:
        return vertices, faces
    extent = float(np.max(np.ptp(vertices, axis=0)))
    if not extent > 0:
        return vertices, faces[:target]
    lo, hi = extent * 1e-4, extent
    best = cluster(vertices, faces, hi)
    for _ in range(14):
        mid = math.sqrt(lo * hi)
        v, f = cluster(vertices, faces, mid)
        if len(f) > target:
            lo = mid
        else:
            hi, best = mid, (v, f)
        if hi / lo < 1.05:
            break
    return best


def capsule_ends(model: pin.Model, frame_id: int) -> tuple[np.ndarray, np.ndarray]:
    """Ends of a stand-in capsule in the frame's joint frame [m]: link origin → children."""
    frame = model.frames[frame_id]
    start = frame.placement.translation.copy()
    joint = frame.parentJoint
    children = [
        model.jointPlacements[k].translation
        for k in range(1, model.njoints)
        if model.parents[k] == joint
    ]
    children += [
        f.placement.translation
        for f in model.frames
        if f.parentFrame == frame_id and f.parentJoint == joint
    ]
    children = [c for c in children if np.linalg.norm(c - start) > 1e-6]
    end = np.mean(children, axis=0) if children else start
    return start, np.asarray(end, dtype=float)
