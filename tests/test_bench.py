"""The benchmark script runs (short horizons) and prints every figure against its floor."""

import importlib.util
import re
import sys
from pathlib import Path

import numpy as np

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench.py"


def test_bench_short_prints_every_figure(capsys, monkeypatch):
    spec = importlib.util.spec_from_file_location("bench", BENCH)
    bench = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "bench", bench)  # the worker processes pickle by name
    spec.loader.exec_module(bench)
    bench.main(["--short"])
    out = capsys.readouterr().out
    for title in ("single run", "controller update", "late slowdown", "Monte Carlo", "cost per"):
        assert f"== {title}" in out
    single = re.findall(
        r"^\s+(rr|ur5|panda)\s+(\d+)\s+(\d+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)$",
        out, re.M,
    )  # fmt: skip
    assert [row[0] for row in single] == ["rr", "ur5", "panda"]
    assert [int(row[1]) for row in single] == [2, 6, 7]
    assert [int(row[2]) for row in single] == [1, 2, 2]  # the scenarios' RK4 substeps
    for _, _, _, per, rtf, floor, ratio in single:
        per, rtf, floor, ratio = map(float, (per, rtf, floor, ratio))
        assert np.isclose(rtf, 1e3 / per, rtol=0.05)  # RTF = Ts / cost per period
        assert np.isclose(ratio, per / floor, rtol=0.05)  # the ratio is of the printed figures
    throughput = re.findall(r":\s+([\d.]+) simulated s / (?:wall|CPU) s", out)
    assert len(throughput) == 6 and all(float(x) > 0 for x in throughput)
    scaling = re.findall(r"^\s+(\d+)\s+[\d.]+\s+[\d.]+\s+([\d.]+) \|", out, re.M)
    assert [int(n) for n, _ in scaling] == [2, 5]
