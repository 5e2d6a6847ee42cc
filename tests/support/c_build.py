"""Compiling the C export in tests, and the Python controller fed the same calls.

One place for what the C tests share: the system compiler (:data:`CC`), the compile
command (:func:`compile_c`), a driver that replays a stream of calls through the
exported update (:class:`Compiled`), the Python controller on the same stream
(:func:`python_replay`) and the agreement the tests ask for (:func:`close`).

A stream of calls is a list of ``(t, op, y, q_r, v_r, a_r, τ_applied)``, ``op`` one of
:data:`UPDATE`, :data:`ACTIVATE` (a take-over without velocity) and :data:`DEACTIVATE`.
"""

from __future__ import annotations

import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np

from lumptrack.control.c_export import COMPILE_FLAGS, export_c
from lumptrack.control.controllers import ReferenceSample
from lumptrack.errors import (
    BadReferenceError,
    ControllerStateError,
    ControlPeriodWarning,
    ControlTimingError,
    MeasurementError,
    SettingsError,
)

CC = shutil.which("cc") or shutil.which("gcc")
"""The system C compiler (``cc`` or ``gcc``), or None."""

STRICT = ("-Wall", "-Wextra", "-pedantic", "-Werror")
"""Warnings the exported source must compile without."""

UPDATE, ACTIVATE, DEACTIVATE = 0, 1, 2
STATUS = {"ok": 0, "long": 1, "reference": -1, "first": -2, "time": -3, "bad": -4,
          "inactive": -5, "argument": -6}  # fmt: skip

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "ctl.h"
#define NQ CTL_NQ
#define NV CTL_NV
int main(int argc, char **argv) {
    if (argc != 3 && argc != 4) return 3;
    FILE *in = fopen(argv[1], "rb"), *out = fopen(argv[2], "wb");
    double n;
    if (!in || !out || fread(&n, sizeof n, 1, in) != 1) return 1;
    ctl_state s;
    ctl_init(&s);
    double row[2 + 2 * NQ + 3 * NV], tau[NV], state[CTL_STATE_SIZE], status;
    for (long k = 0; k < (long)n; ++k) {
        if (fread(row, sizeof row, 1, in) != 1) return 2;
        double t = row[0];
        int op = (int)row[1];
        const double *y = row + 2, *q_r = y + NQ, *v_r = q_r + NQ, *a_r = v_r + NV;
        const double *applied = a_r + NV;
        for (int i = 0; i < NV; ++i) tau[i] = 0.0;
        if (op == 0) status = ctl_update(&s, t, y, q_r, v_r, a_r, applied, tau);
        else if (op == 1) status = ctl_activate(&s, t, y, q_r, v_r, a_r, applied, NULL, tau);
        else { ctl_deactivate(&s); status = 0; }
        ctl_get_state(&s, state);
        fwrite(&status, sizeof status, 1, out);
        fwrite(tau, sizeof tau, 1, out);
        fwrite(state, sizeof state, 1, out);
    }
    fclose(out);
    if (argc == 4) {  /* the names, each ended by a NUL */
        FILE *names = fopen(argv[3], "wb");
        if (!names) return 1;
        fwrite(ctl_name(), 1, strlen(ctl_name()) + 1, names);
        for (int k = 0; k < NV; ++k)
            fwrite(ctl_joint_name(k), 1, strlen(ctl_joint_name(k)) + 1, names);
        if (ctl_joint_name(NV) != NULL || ctl_joint_name(-1) != NULL) return 4;
        fclose(names);
    }
    return 0;
}
"""


def compile_c(sources, output: Path, flags=COMPILE_FLAGS, *, extra=(), link=True):
    """Run the C compiler on ``sources`` (paths) into ``output``.

    Args:
        sources: The ``.c`` files.
        output: The program (``link``) or the object file (``-c``).
        flags: The language and optimization flags (default the export's own).
        extra: Flags added after them (warnings).
        link: Link a program with ``-lm``; else compile one object file.

    Returns:
        The finished :class:`subprocess.CompletedProcess` (text output captured).
    """
    assert CC, "the C export tests need a C compiler on PATH (cc or gcc; .ci/run installs gcc)"
    files = [str(source) for source in sources]
    if link:
        command = [CC, *flags, *extra, "-o", str(output), *files, "-lm"]
    else:
        command = [CC, *flags, *extra, "-c", *files, "-o", str(output)]
    return subprocess.run(command, capture_output=True, text=True)


def build_program(folder: Path, driver: str, name: str = "driver", *, extra=STRICT) -> Path:
    """Compile ``driver`` (C text, beside an export ``ctl.c`` in ``folder``) with it.

    Returns:
        The program's path. Fails the test with the compiler's message if it does not build.
    """
    (folder / f"{name}.c").write_text(driver)
    exe = folder / name
    built = compile_c([folder / f"{name}.c", folder / "ctl.c"], exe, extra=extra)
    assert built.returncode == 0, built.stderr
    return exe


class Compiled:
    """One controller exported with the prefix ``ctl`` and compiled with :data:`DRIVER`."""

    def __init__(self, name, controller, folder, checks=""):
        self.name, self.controller, self.folder = name, controller, folder
        export_c(controller, folder, prefix="ctl")
        self.exe = build_program(folder, DRIVER + checks)

    def names(self) -> list[str]:
        """What ``ctl_name()`` and ``ctl_joint_name(k)`` returned in the last run."""
        return (self.folder / "names.bin").read_bytes().decode().split("\0")[:-1]

    def run(self, calls):
        """``calls``: rows ``(t, op, y, q_r, v_r, a_r, τ)``; returns status, τ, state."""
        c = self.controller
        rows = np.array([np.concatenate([[t, op], *vectors]) for t, op, *vectors in calls])
        data = np.concatenate([[len(rows)], rows.ravel()])
        data.tofile(self.folder / "in.bin")
        subprocess.run([str(self.exe), str(self.folder / "in.bin"), str(self.folder / "out.bin"),
                        str(self.folder / "names.bin")], check=True)  # fmt: skip
        out = np.fromfile(self.folder / "out.bin").reshape(len(rows), -1)
        return out[:, 0].astype(int), out[:, 1 : 1 + c.nv], out[:, 1 + c.nv :]


def python_replay(controller, calls):
    """The Python controller on a stream of calls: statuses, commands and states as C's.

    Returns:
        ``(statuses, commands, states)``: a state is None where the controller has none
        (deactivated).
    """
    statuses, taus, states = [], [], []
    for t, op, y, q_r, v_r, a_r, applied in calls:
        tau, status = np.zeros(controller.nv), STATUS["ok"]
        ref = ReferenceSample(q_r, v_r, a_r)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ControlPeriodWarning)
            try:
                if op == UPDATE:
                    tau = controller.update(t, y, ref, applied_torque=applied)
                elif op == ACTIVATE:
                    tau = controller.activate(t, y, ref, applied_torque=applied)
                else:
                    controller.deactivate()
            except BadReferenceError:
                status = STATUS["reference"]
            except MeasurementError as exc:
                status = STATUS["bad"] if exc.count > 1 else STATUS["first"]
                tau = controller._tau_prev if exc.count > 1 else tau
            except ControlTimingError:
                status = STATUS["time"]
            except ControllerStateError:
                status = STATUS["inactive"]
            except SettingsError:
                status = STATUS["argument"]
        if status == STATUS["ok"] and any(w.category is ControlPeriodWarning for w in caught):
            status = STATUS["long"]
        statuses.append(status)
        taus.append(np.array(tau, dtype=float))
        try:
            states.append(controller.state)
        except ControllerStateError:
            states.append(None)
    return np.array(statuses), np.array(taus), states


def close(c, p) -> bool:
    """``|c − p| ≤ 1e-12 (|p| + max |p|)`` per entry: relative, with the run's scale as floor."""
    scale = np.abs(p).max()
    return bool(np.all(np.abs(c - p) <= 1e-12 * (np.abs(p) + scale)))


def recorded_calls(result):
    """A simulated run as the stream of calls that gave it: its samples, its times, its
    references and the torque applied over each period (the command before, clipped by the
    plant), starting from rest."""
    applied = np.vstack([np.zeros(result.tau.shape[1]), result.tau[:-1]])
    return [
        (result.t[k], UPDATE, result.y[k], result.q_ref[k], result.v_ref[k], result.a_ref[k],
         applied[k])
        for k in range(result.t.size)
    ]  # fmt: skip
