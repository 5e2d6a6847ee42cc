"""A :class:`~lumptrack.sim.simulate.SimulationResult` as a pandas table or xarray Dataset.

Every function takes the result as its first argument (not imported here: the result's
methods call this module).

pandas and xarray are optional (the ``data`` extra): they are imported here, when a
conversion is asked for, never when lumptrack is imported.

Quantities and their units (:data:`UNITS`: one unit per variable, that of a revolute
joint, rad and N m; a prismatic joint's entries are in m and N, the units given by each
variable's ``units_prismatic`` attribute, :data:`PRISMATIC_UNITS`):

- configuration-sized ``q``, ``q_ref``, ``y`` (``nq`` entries; ``nq > nv`` only when the
  arm has continuous joints, stored as ``(cos θ, sin θ)``);
- velocity-sized ``v``, ``v_ref``, ``a_ref``, ``qdd``, ``v_hat``, ``eta``, ``eta_hat``,
  ``tau``, ``tau_command``, ``friction``, ``disturbance`` (``nv`` entries, one per joint).
"""

from __future__ import annotations

import json

import numpy as np

from lumptrack.errors import MissingDependencyError, SettingsError

CONFIGURATION = ("q", "q_ref", "y")
"""Quantities with one entry per configuration coordinate (``nq``)."""

VELOCITY = (
    "v", "v_ref", "a_ref", "qdd", "v_hat", "eta", "eta_hat",
    "tau", "tau_command", "friction", "disturbance",
)  # fmt: skip
"""Quantities with one entry per joint (``nv``)."""

UNITS = {
    "time": "s",
    "q": "rad",
    "q_ref": "rad",
    "y": "rad",
    "v": "rad/s",
    "v_ref": "rad/s",
    "v_hat": "rad/s",
    "a_ref": "rad/s^2",
    "qdd": "rad/s^2",
    "eta": "rad/s^2",
    "eta_hat": "rad/s^2",
    "tau": "N m",
    "tau_command": "N m",
    "friction": "N m",
    "disturbance": "N m",
}
"""Unit of each quantity on a revolute joint: one unit per variable, written so that pint and
UDUNITS (CF tools) parse it (the ``units`` attribute in xarray, ``attrs["units"]`` in
pandas)."""

PRISMATIC_UNITS = {
    "time": "s",
    "q": "m",
    "q_ref": "m",
    "y": "m",
    "v": "m/s",
    "v_ref": "m/s",
    "v_hat": "m/s",
    "a_ref": "m/s^2",
    "qdd": "m/s^2",
    "eta": "m/s^2",
    "eta_hat": "m/s^2",
    "tau": "N",
    "tau_command": "N",
    "friction": "N",
    "disturbance": "N",
}
"""Unit of each quantity on a prismatic joint (the ``units_prismatic`` attribute)."""

CONVENTIONS = "CF-1.10"
"""The metadata conventions the Dataset follows (its ``Conventions`` attribute)."""

DESCRIPTIONS = {
    "q": "true configuration",
    "q_ref": "reference configuration",
    "y": "measurement the controller received",
    "v": "true velocity",
    "v_ref": "reference velocity",
    "v_hat": "velocity estimate the controller used",
    "a_ref": "reference acceleration",
    "qdd": "true acceleration",
    "eta": "true lumped state q'' - A_e tau",
    "eta_hat": "estimate of the lumped state",
    "tau": "torque applied after saturation, held over [t, t + Ts)",
    "tau_command": "torque the controller asked for",
    "friction": "friction torque",
    "disturbance": "disturbance torque",
}
"""Long name of each quantity (the ``long_name`` attribute in xarray)."""


def _require(module: str, feature: str):
    try:
        return __import__(module)
    except ImportError as exc:
        raise MissingDependencyError(
            f"{feature} needs {module}, which is not installed: "
            "pip install 'lumptrack[data]' (pandas, xarray and h5netcdf for netCDF)"
        ) from exc


def coordinate_names(result) -> list[str]:
    """Labels of the configuration coordinates: the joint names when ``nq == nv``."""
    nq = result.q.shape[1]
    if nq == len(result.joint_names):
        return list(result.joint_names)
    return [f"q{i}" for i in range(nq)]


def attributes(result) -> dict[str, str | float | int]:
    """Metadata of a result as netCDF-safe attributes (strings and numbers only)."""
    from importlib.metadata import version

    return {
        "robot": result.robot,
        "controller": result.controller,
        "Ts": float(result.Ts),
        "Ts_units": "s",
        "joint_names": json.dumps(list(result.joint_names)),
        "info": json.dumps(result.info, sort_keys=True),
        "lumptrack_version": version("lumptrack"),
    }


def to_pandas(result, layout: str = "wide"):
    """The result as a :class:`pandas.DataFrame` (see :meth:`SimulationResult.to_pandas`)."""
    pd = _require("pandas", "SimulationResult.to_pandas")
    t = np.asarray(result.t, dtype=float)
    joints = list(result.joint_names)
    if layout == "wide":
        blocks, keys = [], []
        coords = coordinate_names(result)
        for name in (*CONFIGURATION, *VELOCITY):
            labels = coords if name in CONFIGURATION else joints
            blocks.append(pd.DataFrame(getattr(result, name), columns=labels))
            keys.append(name)
        frame = pd.concat(blocks, axis=1, keys=keys, names=["quantity", "joint"])
        frame.index = pd.Index(t, name="time")
    elif layout == "long":
        n, nv = t.size, len(joints)
        columns = {
            "time": np.repeat(t, nv),
            "joint": pd.Categorical(np.tile(np.array(joints, dtype=object), n), joints),
        }
        same = result.q.shape[1] == nv
        for name in (*(CONFIGURATION if same else ()), *VELOCITY):
            columns[name] = np.asarray(getattr(result, name), dtype=float).reshape(-1)
        frame = pd.DataFrame(columns)
    else:
        raise SettingsError(f"layout must be 'wide' or 'long', got {layout!r}")
    present = keys if layout == "wide" else [c for c in frame.columns if c in UNITS]
    frame.attrs.update(attributes(result))
    frame.attrs["units"] = {k: UNITS[k] for k in ("time", *present)}
    return frame


def to_xarray(result):
    """The result as an :class:`xarray.Dataset` (see :meth:`SimulationResult.to_xarray`)."""
    xr = _require("xarray", "SimulationResult.to_xarray")
    joints = list(result.joint_names)
    coords = coordinate_names(result)
    same = coords == joints
    data_vars = {}
    for name in (*CONFIGURATION, *VELOCITY):
        dim = "joint" if (name in VELOCITY or same) else "coordinate"
        attrs = {
            "units": UNITS[name],
            "units_prismatic": PRISMATIC_UNITS[name],
            "long_name": DESCRIPTIONS[name],
        }
        data_vars[name] = (("time", dim), np.asarray(getattr(result, name), dtype=float), attrs)
    coordinates = {
        "time": ("time", np.asarray(result.t, dtype=float), {"units": "s", "long_name": "time"}),
        "joint": ("joint", np.array(joints, dtype=str), {"long_name": "joint, velocity order"}),
    }
    if not same:
        coordinates["coordinate"] = (
            "coordinate",
            np.array(coords, dtype=str),
            {"long_name": "configuration coordinate (continuous joints take two)"},
        )
    return xr.Dataset(
        data_vars, coords=coordinates, attrs={"Conventions": CONVENTIONS, **attributes(result)}
    )
