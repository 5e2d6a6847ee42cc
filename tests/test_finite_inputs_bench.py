"""The benchmark of random finite inputs runs (20 sequences per arm) and finds nothing."""

import importlib.util
import re
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "finite_inputs.py"


@pytest.mark.slow
def test_finite_inputs_bench_short_finds_no_non_finite_value_and_c_equals_python(
    capsys, monkeypatch
):
    spec = importlib.util.spec_from_file_location("finite_inputs_bench", SCRIPT)
    bench = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "finite_inputs_bench", bench)
    spec.loader.exec_module(bench)
    bench.main(["--short"])
    out = capsys.readouterr().out
    rows = re.findall(
        r"(\w+) n = \d+: 20 sequences, (\d+) calls; non-finite commands or states: "
        r"C (\d+), Python (\d+); largest command difference ([\d.e+-]+)",
        out,
    )
    assert [row[0] for row in rows] == ["rr", "ur5", "kinova"]
    for _, calls, c_bad, p_bad, difference in rows:
        assert int(calls) == 800 and int(c_bad) == 0 and int(p_bad) == 0
        assert float(difference) <= 1e-12
