"""The per-arm table, short version: with defaults every registry arm tracks, figures printed.

The default demo on each registry arm (tuned settings, the scenario's reference, a 20 %
heavier plant with friction and a disturbance): RMS joint error ≤ 10 mrad after 1 s and
end effector ≤ 5 mm, each figure printed by ``benchmarks/arm_table.py --short``.
"""

import importlib.util
import re
import sys
from pathlib import Path

from lumptrack.model.robots import robot_names

TABLE = Path(__file__).resolve().parents[1] / "benchmarks" / "arm_table.py"


def test_every_registry_arm_tracks_with_the_tuned_defaults(capsys, monkeypatch):
    spec = importlib.util.spec_from_file_location("arm_table", TABLE)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "arm_table", module)
    spec.loader.exec_module(module)
    rows = module.main(["--short"])
    out = capsys.readouterr().out
    assert sorted(rows) == sorted(f"registry: {name}" for name in robot_names())
    for name, row in rows.items():
        assert row["status"] == "tracked", (name, row)
        assert row["rms_joint_mrad"] <= 10.0 and row["rms_ee_mm"] <= 5.0, (name, row)
        assert row["margin"] > 0 and row["tune_s"] > 0
        printed = re.search(
            rf"^\| {re.escape(name)} \| (\d+) \| ([\d.]+) \| ([\d.]+) \|", out, re.M
        )
        assert printed, name
        assert int(printed.group(1)) == row["joints"]
    n = len(rows)
    assert f"registry: {n} descriptions, {n} load, {n} track (100 %)" in out
