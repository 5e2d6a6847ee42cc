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
    for title in (
        "versus MuJoCo", "MuJoCo plant", "where a period goes", "single run",
        "controller update", "late slowdown", "Monte Carlo", "cost per",
    ):  # fmt: skip
        assert f"== {title}" in out
    assert "machine: " in out and re.search(r"load [\d.]+, [\d.]+, [\d.]+", out)
    number = r"\s+([\d.]+)"
    section = out.split("== versus MuJoCo")[1].split("\n==")[0]
    peer = re.findall(r"^\s*(rr|ur5|ur5-rigid)" + 10 * number + "$", section, re.M)
    assert [row[0] for row in peer] == ["rr", "ur5", "ur5-rigid"]
    for row in peer:
        ours, ours_med, mj, mj_med, ratio, floor, to_floor, ref, ref_med, strict = map(
            float, row[1:]
        )
        assert np.isclose(ratio, ours / mj, rtol=0.02, atol=0.01)
        assert np.isclose(to_floor, ours / floor, rtol=0.02, atol=0.01)
        assert np.isclose(strict, ours_med / ref_med, rtol=0.02, atol=0.01)
        assert ours <= ours_med and mj <= mj_med and ref <= ref_med  # best ≤ median
        assert min(ours, mj, floor, ref) > 0.0  # figures, not timing claims
    section = out.split("== MuJoCo plant")[1].split("\n==")[0]
    plant = re.findall(r"^\s*(rr|ur5)" + 8 * number + r"\s+(\w+)$", section, re.M)
    assert [row[0] for row in plant] == ["rr", "ur5"]
    for row in plant:
        ours, ours_med, loop, loop_med, ratio, ref, ref_med, strict = map(float, row[1:9])
        assert np.isclose(ratio, ours / loop, rtol=0.02, atol=0.01)
        assert np.isclose(strict, ours_med / ref_med, rtol=0.02, atol=0.01)
        assert row[9] in ("compiled", "general")  # which loop simulate ran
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
    section = out.split("== where a period goes")[1].split("\n==")[0]
    breakdown = re.findall(r"^\s+(rr|ur5)" + 6 * r"\s+(-?[\d.]+|nan)" + "$", section, re.M)
    assert [row[0] for row in breakdown] == ["rr", "ur5"]
    native = "native dynamics: in use" in out
    for row in breakdown:
        total, floor, native_floor, calls, reference, rest = map(float, row[1:])
        dynamics = 0.0 if native else floor  # the native periods include their aba calls
        assert np.isclose(rest, total - dynamics - calls - reference, atol=0.02)
        assert np.isnan(native_floor) != native
    throughput = re.findall(r":\s+([\d.]+) simulated s / (?:wall|CPU) s", out)
    assert len(throughput) == 6 and all(float(x) > 0 for x in throughput)
    scaling = re.findall(r"^\s+(\d+)\s+[\d.]+\s+[\d.]+\s+([\d.]+) \|", out, re.M)
    assert [int(n) for n, _ in scaling] == [2, 5]


def test_mujoco_peer_is_the_same_arm():
    """The peer loop's MuJoCo model has lumptrack's dynamics: its q̈ is Pinocchio's ABA."""
    import mujoco
    import pinocchio as pin

    spec = importlib.util.spec_from_file_location("bench_peer", BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    rng = np.random.default_rng(4)
    for name in ("rr", "ur5"):
        robot = bench.load_robot(name)
        model = bench.mujoco_model(robot)
        data = mujoco.MjData(model)
        assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
        assert model.opt.timestep == bench.TS
        pin_data = robot.model.createData()
        for _ in range(3):
            q = robot.home() + rng.uniform(-0.3, 0.3, robot.nv)
            v, tau = rng.normal(size=robot.nv), rng.normal(size=robot.nv)
            data.qpos[:], data.qvel[:], data.qfrc_applied[:] = q, v, tau
            mujoco.mj_forward(model, data)
            expected = pin.aba(robot.model, pin_data, q, v, tau)
            assert np.allclose(data.qacc, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())


def test_the_page_block_is_rewritten_with_the_date_and_the_machine(tmp_path, monkeypatch, capsys):
    """``--page`` rewrites only the block between the markers of the guide's page."""
    spec = importlib.util.spec_from_file_location("bench_page", BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    guide = Path(__file__).resolve().parents[1] / "docs" / "guide" / "performance.md"
    assert bench.TABLE_START in guide.read_text() and bench.TABLE_END in guide.read_text()
    page = tmp_path / "performance.md"
    page.write_text(f"before\n{bench.TABLE_START}\nold figures\n{bench.TABLE_END}\nafter\n")
    figures = {"native": True, "update/6": 1.8, "late": 0.97}
    figures["peer/ur5"] = ((10.0, 11.0), (20.0, 21.0), (8.0, 8.5), (22.0, 25.0))
    figures["mjplant/ur5"] = ((12.0, 13.0), (18.0, 19.0), (20.0, 26.0))
    figures.update({"mc/batched, 2 workers": 800.0, "mc/cpu": 400.0, "mc/floor": 500.0,
                    "mc/share": 0.8, "mc/speedup": 1.9})  # fmt: skip
    monkeypatch.setattr(bench, "FIGURES", figures)
    table = bench.page_table(3, "1.0, 0.5, 0.2", bench.today(), bench.machine())
    bench.write_page(page, table)
    text = page.read_text()
    assert text.startswith("before\n") and text.endswith("after\n")
    assert "old figures" not in text and "1.8 µs for n = 6" in text and "0.97×" in text
    assert "**0.44×**" in text  # the strict ratio: median 11 over the loop's median 25
    assert "| 0.50× |" in text  # the MuJoCo plant's strict ratio, 13 / 26
    assert "80%" in text and "1.90×" in text  # the batch's share of its floor, 2 workers
    assert re.search(r"Measured on \d{4}-\d\d-\d\d by one", text)
    assert f"({__import__('os').cpu_count()} cores" in text
    page.write_text("no markers\n")
    with __import__("pytest").raises(SystemExit, match="no"):
        bench.write_page(page, table)
