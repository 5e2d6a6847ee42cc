"""Every writer of lumptrack, on a full disk: the earlier file is intact, the error names it.

The full disk is simulated where every writer ends: the flush to disk (``os.fsync`` in
:mod:`lumptrack.files`) fails with ``ENOSPC``, after the data was written to the
temporary file.
"""

import errno
import os

import numpy as np
import pytest

from lumptrack import files
from lumptrack.files import atomic_folder
from lumptrack.sim.io import write_json
from lumptrack.studies.sweep import SweepTable

ROWS = (
    {"index": 0, "robot": "rr", "seed": 0, "status": "ok", "error": "", "m": 1.0},
    {"index": 1, "robot": "rr", "seed": 1, "status": "ok", "error": "", "m": 2.0},
)


def _result():
    from lumptrack.sim.simulate import simulate
    from lumptrack.studies.paper import paper_scenario

    s = paper_scenario()
    return simulate(s.plant, s.robust(), s.reference, duration=0.05)


def _figure(path):
    from lumptrack.plot import figure, save_figure

    fig, axes = figure(figsize=(2, 2))
    axes[0, 0].plot([0, 1], [0, 1])
    return save_figure(fig, path)


def _c(folder):
    from lumptrack.control.c_export import export_c
    from lumptrack.studies.paper import paper_scenario

    return export_c(paper_scenario().robust(), folder, prefix="ctl")[1]


WRITERS = {  # name -> (file written, write(path) -> None)
    "SimulationResult.save": ("run.npz", lambda p: _result().save(p)),
    "write_json": ("m.json", lambda p: write_json(p, {"a": 1})),
    "SweepTable.to_json": ("t.json", lambda p: SweepTable(rows=ROWS).to_json(p)),
    "SweepTable.to_csv": ("t.csv", lambda p: SweepTable(rows=ROWS).to_csv(p)),
    "save_figure": ("f.png", _figure),
    "export_c": ("out/ctl.h", lambda p: _c(p.parent)),  # the first file it writes
}


def _tree(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _full_disk(monkeypatch):
    def fsync(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", fsync)


@pytest.mark.parametrize("writer", list(WRITERS))
def test_a_full_disk_leaves_the_earlier_file_intact(writer, tmp_path, monkeypatch):
    name, write = WRITERS[writer]
    path = tmp_path / name
    path.parent.mkdir(exist_ok=True)
    write(path)
    before = _tree(tmp_path)
    assert path.stat().st_size > 0
    _full_disk(monkeypatch)
    with pytest.raises(OSError, match="No space left") as failed:
        write(path)
    assert failed.value.filename == str(path)
    assert _tree(tmp_path) == before  # the earlier file, and no temporary left


def test_a_full_disk_leaves_the_earlier_results_folder_intact(tmp_path, monkeypatch):
    out = tmp_path / "paper"
    with atomic_folder(out) as folder:
        write_json(folder / "metrics.json", {"run": 1})
        np.save(folder / "a.npy", np.arange(3))
    before = _tree(tmp_path)
    _full_disk(monkeypatch)
    with pytest.raises(OSError, match="No space left"), atomic_folder(out) as folder:
        write_json(folder / "metrics.json", {"run": 2})
    assert _tree(tmp_path) == before
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".partial")]
