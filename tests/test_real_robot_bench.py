"""The real-robot benchmark script runs (short horizons) and prints every section."""

import importlib.util
import re
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "real_robot.py"


@pytest.mark.slow
def test_real_robot_bench_short_prints_every_figure(capsys, monkeypatch):
    spec = importlib.util.spec_from_file_location("real_robot_bench", SCRIPT)
    bench = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "real_robot_bench", bench)
    spec.loader.exec_module(bench)
    bench.main(["--short"])
    out = capsys.readouterr().out
    for title in ("timing faults", "bumpless take-over", "Python update cost", "exported C"):
        assert f"== {title}" in out
    ratios = [float(x) for x in re.findall(r"measured periods [\d.]+ mm \(([\d.]+)x", out)]
    assert len(ratios) == 4 and all(r > 0 for r in ratios)
    assert len(re.findall(r"n = 6: nominal period\s+[\d.]+ ns/call", out)) == 1
