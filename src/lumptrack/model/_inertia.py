r"""Inertia of a robot description: repair of tiny violations, and filling from geometry.

**Repair** (``inertia="urdf"``, the default). A link's principal moments about its centre
of mass must be ≥ 0 and obey the triangle inequalities (see
:mod:`lumptrack.model.validation`). CAD exporters print moments with 4 to 6 significant
digits and round small off-diagonal terms, so a tiny violation is a rounding artefact. A
violation is *tiny* when it is at most :data:`REPAIR_RELATIVE` of the link's largest moment
or at most :data:`REPAIR_ABSOLUTE`: a change of that size alters the link's dynamics by
less than 0.1 %, or by the inertia of a 10 g part 3 mm away, which no arm's behaviour can
show. A tiny violation is repaired by the smallest change of the principal moments (each
negative moment raised to 0, then the two smaller moments raised equally until
``I1 + I2 = I3``), with a warning naming the link and the change; a larger one is refused.
A link fixed to the world (the root link and what is fixed to it) never moves, so its
inertia does not enter the dynamics: a violation there of any size is repaired the same
way, and the warning says why.

**Filling** (``inertia="geometry"``). Every link without a usable ``<inertial>`` (none, a
mass ≤ 0, or values no body can have) gets the mass, centre of mass and inertia of a solid
of uniform density filling its collision geometry (its visual geometry when it has no
collision geometry): boxes, cylinders, spheres and meshes (through ``trimesh``; a mesh
that is not closed is replaced by its convex hull, and the report says so). The density
is given, or chosen so that the whole robot has a given total mass.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from lumptrack.errors import RobotModelError, SettingsError
from lumptrack.model.validation import INERTIA_TOLERANCE

REPAIR_RELATIVE = 1e-3
"""A violation up to this fraction of the link's largest principal moment is repaired."""

REPAIR_ABSOLUTE = 1e-7
"""A violation up to this many kg·m² is repaired whatever the link's size."""

DEFAULT_DENSITY = 1000.0
"""Density used by ``inertia="geometry"`` when neither density nor total mass is given [kg/m³]."""

INERTIA_MODES = ("urdf", "geometry")

_NAMES = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
_INDEX = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


@dataclass(frozen=True)
class InertiaRepair:
    """A tiny violation repaired at load time.

    Attributes:
        link: The link.
        before: Principal moments as given [kg·m²], ascending.
        after: Principal moments used [kg·m²].
    """

    link: str
    before: tuple[float, float, float]
    after: tuple[float, float, float]
    note: str = ""

    def __str__(self) -> str:
        change = float(np.max(np.abs(np.subtract(self.after, self.before))))
        return (
            f"link '{self.link}': principal moments {_fmt(self.before)} -> {_fmt(self.after)} "
            f"kg·m² (largest change {change:.3g}{'; ' + self.note if self.note else ''})"
        )


@dataclass(frozen=True)
class InertiaFill:
    """A link given an inertial from its geometry.

    Attributes:
        link: The link.
        source: Which geometry was used (``"collision: mesh base.stl, box"``).
        mass: Mass given [kg].
        com: Centre of mass in the link frame [m].
        moments: Principal moments about the centre of mass [kg·m²].
        volume: Volume of the geometry [m³].
        note: Anything approximated (a mesh replaced by its convex hull), or ``""``.
    """

    link: str
    source: str
    mass: float
    com: tuple[float, float, float]
    moments: tuple[float, float, float]
    volume: float
    note: str = ""


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"


def _inertia_matrix(tag: ET.Element) -> np.ndarray:
    ixx, ixy, ixz, iyy, iyz, izz = (float(tag.get(n)) for n in _NAMES)
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _violation(moments: np.ndarray) -> float:
    """How far the principal moments are from physical [kg·m²] (≤ 0 when physical)."""
    return float(max(-moments[0], moments[2] - moments[0] - moments[1]))


def _usable(link: ET.Element) -> bool:
    """True when the link's inertial gives a positive mass and a physical inertia."""
    inertial = link.find("inertial")
    if inertial is None:
        return False
    try:
        mass = float(inertial.find("mass").get("value"))
        tag = inertial.find("inertia")
        inertia = _inertia_matrix(tag) if tag is not None else np.zeros((3, 3))
    except (AttributeError, TypeError, ValueError):
        return False
    if not (np.isfinite(mass) and mass > 0 and np.all(np.isfinite(inertia))):
        return False
    moments = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    return _violation(moments) <= _tolerance(moments)


def _invalid_massive(link: ET.Element) -> bool:
    """True when the link's inertial is unusable and not simply massless (mass 0)."""
    inertial = link.find("inertial")
    if inertial is None:
        return False
    try:
        return float(inertial.find("mass").get("value")) != 0.0
    except (AttributeError, TypeError, ValueError):
        return True


def _tolerance(moments: np.ndarray) -> float:
    return INERTIA_TOLERANCE * max(float(moments[-1]), 0.0) + 1e-300


def repair_tiny_violations(root: ET.Element, source: str, *, mode: str) -> list[InertiaRepair]:
    """Repair each tiny violation in place; refuse a gross one (``mode="urdf"``).

    With ``mode="geometry"`` a gross violation is left for :func:`fill_from_geometry`.

    Raises:
        RobotModelError: A gross violation with ``mode="urdf"``, naming the link, the
            moments and both remedies.
    """
    repairs: list[InertiaRepair] = []
    world_fixed = _fixed_to_world(root)
    for link in root.findall("link"):
        inertial = link.find("inertial")
        tag = inertial.find("inertia") if inertial is not None else None
        if tag is None or any(tag.get(n) is None for n in _NAMES):
            continue
        try:
            inertia = _inertia_matrix(tag)
        except ValueError:
            continue  # not numbers: the validation names them
        if not np.all(np.isfinite(inertia)):
            continue
        sym = 0.5 * (inertia + inertia.T)
        moments, axes = np.linalg.eigh(sym)
        excess = _violation(moments)
        if excess <= _tolerance(moments):
            continue
        tiny = excess <= max(REPAIR_RELATIVE * max(float(moments[-1]), 0.0), REPAIR_ABSOLUTE)
        inert = link.get("name") in world_fixed
        if not tiny and not inert:
            if mode == "geometry":
                continue
            kind = (
                "a negative principal moment"
                if moments[0] < 0
                else "principal moments that break the triangle inequality I1 + I2 ≥ I3"
            )
            raise RobotModelError(
                f"{source}: link '{link.get('name')}' has {kind}: moments {_fmt(moments)} "
                f"kg·m² (off by {excess:.3g} kg·m², more than the {REPAIR_RELATIVE:g} "
                f"relative / {REPAIR_ABSOLUTE:g} kg·m² lumptrack repairs); correct its "
                '<inertia>, or load with inertia="geometry" to compute this link\'s inertia '
                "from its geometry"
            )
        fixed = np.maximum(moments, 0.0)
        deficit = fixed[2] - fixed[0] - fixed[1]
        if deficit > 0:
            fixed[0] += 0.5 * deficit
            fixed[1] += 0.5 * deficit
        new = axes @ np.diag(fixed) @ axes.T
        for name, (i, j) in zip(_NAMES, _INDEX, strict=True):
            tag.set(name, repr(float(new[i, j])))
        note = "" if tiny else "fixed to the world: its inertia never enters the dynamics"
        repairs.append(
            InertiaRepair(
                link.get("name"), tuple(map(float, moments)), tuple(map(float, fixed)), note
            )
        )
    return repairs


def _fixed_to_world(root: ET.Element) -> set[str]:
    """Links joined to the root link by fixed joints only (they never move)."""
    children = {
        j.find("child").get("link") for j in root.findall("joint") if j.find("child") is not None
    }
    fixed: set[str] = {l.get("name") for l in root.findall("link")} - children
    grew = True
    while grew:
        grew = False
        for joint in root.findall("joint"):
            parent, child = joint.find("parent"), joint.find("child")
            if parent is None or child is None or joint.get("type") != "fixed":
                continue
            if parent.get("link") in fixed and child.get("link") not in fixed:
                fixed.add(child.get("link"))
                grew = True
    return fixed


# -- geometry ------------------------------------------------------------------------------


def _origin(element: ET.Element) -> np.ndarray:
    T = np.eye(4)
    origin = element.find("origin")
    if origin is None:
        return T
    xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
    r, p, y = (float(v) for v in origin.get("rpy", "0 0 0").split())
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    T[:3, :3] = np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
    T[:3, 3] = xyz
    return T


def _shape(geometry: ET.Element) -> tuple[str, float, np.ndarray, np.ndarray, str]:
    """Unit-density volume [m³], centre [m] and inertia about it [m⁵] of one shape."""
    box, cyl, sph, mesh = (geometry.find(t) for t in ("box", "cylinder", "sphere", "mesh"))
    if box is not None:
        a, b, c = (float(v) for v in box.get("size").split())
        vol = a * b * c
        inertia = vol / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
        return "box", vol, np.zeros(3), inertia, ""
    if cyl is not None:
        r, h = float(cyl.get("radius")), float(cyl.get("length"))
        vol = math.pi * r * r * h
        side = vol * (3 * r * r + h * h) / 12.0
        return "cylinder", vol, np.zeros(3), np.diag([side, side, 0.5 * vol * r * r]), ""
    if sph is not None:
        r = float(sph.get("radius"))
        vol = 4.0 / 3.0 * math.pi * r**3
        return "sphere", vol, np.zeros(3), np.eye(3) * 0.4 * vol * r * r, ""
    if mesh is not None:
        import trimesh

        path = mesh.get("filename")
        scale = [float(v) for v in mesh.get("scale", "1 1 1").split()]
        try:
            tm = trimesh.load(path, force="mesh")
        except Exception as exc:  # noqa: BLE001 - any reader failure: skip the shape
            raise _Unreadable(f"{path}: {exc}") from exc
        if not hasattr(tm, "faces") or len(tm.faces) == 0:
            raise _Unreadable(f"{path}: no triangles")
        tm.apply_scale(scale)
        note = ""
        if not tm.is_volume:
            tm = tm.convex_hull
            note = f"{Path_name(path)} is not a closed surface: its convex hull was used"
        vol = float(tm.volume)
        if not vol > 0:
            raise _Unreadable(f"{path}: zero volume")
        return f"mesh {Path_name(path)}", vol, np.asarray(tm.center_mass), tm.moment_inertia, note
    raise _Unreadable("no box, cylinder, sphere or mesh")


def Path_name(path: str) -> str:  # noqa: N802 - tiny helper
    """File name of ``path``."""
    return path.replace("\\", "/").rsplit("/", 1)[-1]


class _Unreadable(Exception):
    pass


def _link_solid(link: ET.Element) -> tuple[str, float, np.ndarray, np.ndarray, str] | None:
    """Unit-density solid of a link: source, volume, centre, inertia about it, note."""
    notes: list[str] = []
    for kind in ("collision", "visual"):
        parts, names = [], []
        for element in link.findall(kind):
            geometry = element.find("geometry")
            if geometry is None:
                continue
            try:
                name, vol, com, inertia, note = _shape(geometry)
                if not (np.isfinite(vol) and vol > 0 and np.all(np.isfinite(inertia))):
                    raise _Unreadable(f"{name} has volume {vol:g} m³")
                if not np.all(np.isfinite(com)):
                    raise _Unreadable(f"{name} has no finite centre")
            except Exception as exc:  # noqa: BLE001 - empty, garbage, flat, NaN: skip it
                notes.append(f"skipped a {kind} shape ({type(exc).__name__}: {exc})")
                continue
            T = _origin(element)
            R = T[:3, :3]
            parts.append((vol, T[:3, :3] @ com + T[:3, 3], R @ inertia @ R.T))
            names.append(name)
            if note:
                notes.append(note)
        if parts:
            volume = sum(p[0] for p in parts)
            com = sum(p[0] * p[1] for p in parts) / volume
            inertia = np.zeros((3, 3))
            for vol, c, inertia_c in parts:
                d = c - com
                inertia += inertia_c + vol * (d @ d * np.eye(3) - np.outer(d, d))
            return f"{kind}: {', '.join(names)}", volume, com, inertia, "; ".join(notes)
    if notes:
        raise _NoSolid("; ".join(notes))
    return None


class _NoSolid(Exception):
    """A link has geometry, and none of it gives a solid (the reasons are the message)."""


def fill_from_geometry(
    root: ET.Element,
    source: str,
    *,
    density: float | None,
    total_mass: float | None,
) -> list[InertiaFill]:
    """Give every link without a usable inertial one computed from its geometry (in place).

    Args:
        root: The ``<robot>`` element, meshes already resolved to absolute paths.
        source: Robot name for messages.
        density: Uniform density [kg/m³]; exclusive with ``total_mass``.
        total_mass: Mass of the whole robot [kg]: the density is chosen so that the filled
            links and the links that kept their own inertial add up to it.

    Raises:
        SettingsError: Both or a non-positive ``density`` / ``total_mass``, or a total mass
            not above the mass the given inertials already have.
    """
    if density is not None and total_mass is not None:
        raise SettingsError("give either density or total_mass for inertia='geometry', not both")
    for label, value in (("density", density), ("total_mass", total_mass)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise SettingsError(f"{label} must be a finite number > 0, got {value}")
    solids: list[tuple[ET.Element, tuple]] = []
    kept_mass = 0.0
    world_fixed = _fixed_to_world(root)
    for link in root.findall("link"):
        if _usable(link):
            kept_mass += float(link.find("inertial/mass").get("value"))
            continue
        try:
            solid = _link_solid(link)
        except _NoSolid as exc:
            if link.get("name") in world_fixed:  # never moves: its inertia does not matter
                continue
            raise RobotModelError(
                f"{source}: inertia='geometry' cannot give link '{link.get('name')}' a mass: "
                f"none of its geometry is a solid ({exc}); give the link an <inertial>, or a "
                "collision box, cylinder or sphere of its size"
            ) from exc
        if solid is None and _invalid_massive(link) and link.get("name") not in world_fixed:
            raise RobotModelError(
                f"{source}: link '{link.get('name')}' has an unusable <inertial> and no "
                "geometry for inertia='geometry' to replace it from; correct its <inertial>, "
                "or give it a collision box, cylinder or sphere of its size"
            )
        if solid is not None:
            solids.append((link, solid))
    if total_mass is not None:
        volume = sum(s[1] for _, s in solids)
        if total_mass <= kept_mass or volume <= 0:
            raise SettingsError(
                f"{source}: total_mass {total_mass} kg leaves nothing for the links to fill "
                f"(the links with their own inertial already weigh {kept_mass:.4g} kg, the "
                f"geometry to fill has volume {volume:.4g} m³); give a larger total mass or "
                "a density"
            )
        rho = (total_mass - kept_mass) / volume
    else:
        rho = DEFAULT_DENSITY if density is None else float(density)
    fills = []
    for link, (name, vol, com, inertia, note) in solids:
        old = link.find("inertial")
        if old is not None:
            link.remove(old)
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "origin", xyz=" ".join(repr(float(c)) for c in com), rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=repr(rho * vol))
        I = rho * 0.5 * (inertia + inertia.T)
        ET.SubElement(
            inertial,
            "inertia",
            {n: repr(float(I[i, j])) for n, (i, j) in zip(_NAMES, _INDEX, strict=True)},
        )
        fills.append(
            InertiaFill(
                link=link.get("name"),
                source=name,
                mass=rho * vol,
                com=tuple(map(float, com)),
                moments=tuple(map(float, np.linalg.eigvalsh(I))),
                volume=vol,
                note=note,
            )
        )
    return fills


def fill_table(fills: list[InertiaFill]) -> str:
    """The filled links as a text table a user can read."""
    if not fills:
        return "no link was filled from geometry"
    head = f"{'link':<28} {'mass [kg]':>10} {'volume [m³]':>12}  {'centre of mass [m]':<28} source"
    rows = [head, "-" * len(head)]
    for f in fills:
        com = "(" + ", ".join(f"{c:+.3f}" for c in f.com) + ")"
        line = f"{f.link:<28} {f.mass:>10.4g} {f.volume:>12.4g}  {com:<28} {f.source}"
        rows.append(line + (f" [{f.note}]" if f.note else ""))
    return "\n".join(rows)
