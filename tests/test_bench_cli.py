"""The benchmark scripts run end to end (their figures are read by people, not asserted here:
speed is never asserted by tests, only that the rows and ratios exist and are positive)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def _run(*args: str) -> str:
    out = subprocess.run(
        [sys.executable, "-m", *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return out.stdout


@pytest.mark.slow  # a few seconds of simulation in a subprocess
def test_physics_bench_quick_json_has_baseline_default_rows_and_speedups():
    rows = json.loads(_run("physics.bench", "--quick", "--json"))
    assert isinstance(rows, list) and rows
    timed = [r for r in rows if "skipped" not in r]
    for row in timed:
        assert {
            "config",
            "integrator",
            "threads",
            "B",
            "nodes",
            "rtf",
            "step_s",
            "speedup",
            "machine",
            "command",
        } <= row.keys()
        assert row["rtf"] > 0 and row["step_s"] > 0
        assert row["speedup"] is None or row["speedup"] > 0
    configs = {r["config"] for r in timed}
    assert {"baseline", "default", "sweeps", "reference"} <= configs
    assert {r["B"] for r in timed} == {1, 4}
    assert {r["nodes"] for r in timed} == {64, 256}
    for b in (1, 4):
        for nodes in (64, 256):
            (default,) = [
                r for r in timed if r["config"] == "default" and (r["B"], r["nodes"]) == (b, nodes)
            ]
            assert any(
                r["config"] == "baseline" and (r["B"], r["nodes"]) == (b, nodes) for r in timed
            )
            assert default["speedup"] is not None and default["speedup"] > 0
            assert default["dt"] > 0 and default["linear"] is not None


def test_physics_bench_table_prints_the_machine_command_and_speedup():
    # The table from made-up rows (no physics run: the --json test above runs the bench).
    from physics import bench

    def row(cfg: bench.Config, b: int, side: int, step_s: float) -> bench.Row:
        return bench.Row(
            config=cfg.name,
            integrator=cfg.integrator.value,
            threads=None if cfg.threads is None else cfg.threads.value,
            B=b,
            nodes=side * side,
            net=f"{side}x{side}",
            preroll="baseline",
            dt=cfg.dt or 2e-6,
            steps=5,
            runs=1,
            step_s=step_s,
            contacts_per_sim=4.0,
            in_contact=1.0,
            finite=True,
        )

    rows = [
        row(bench.BASELINE, 1, 16, 1e-3),
        row(bench.DEFAULT, 1, 16, 2.5e-3),
        row(bench.DEFAULT, 1, 32, 1e-2),
    ]
    skipped = [bench.Skipped("all", None, 4096, "64x64", "pre-roll over its budget")]
    machine = {**bench.machine_info(), "cpu_share": 1.0, "bench_wall_s": 1.0}
    settings = {"scenario": "paper-a", "repeat": 1, "seconds": 0.5, "quick": True}
    text = bench.report(rows, skipped, machine, "python -m physics.bench", settings)
    assert "machine:" in text and "command:  python -m physics.bench" in text
    assert "Speed-up of the default against the baseline" in text
    assert "= 10.0x" in text  # (0.025 / 2.5e-3) / (1e-3 / 1e-3)
    assert "1.00 x that at 16 x 16" in text and "skipped: pre-roll over its budget" in text


def test_machine_summary_names_what_the_figures_depend_on():
    # A capture amplifies round-off, and OpenBLAS's kernels (chosen per CPU) and the library
    # versions set it (README, "Reproducing the figures"): every table names them.
    import numpy as np
    import scipy

    from physics import bench

    info = bench.machine_info()
    assert info["numpy"] == np.__version__ and info["scipy"] == scipy.__version__
    assert isinstance(info["simd"], str) and info["simd"]
    line = bench.machine_summary()
    assert f"numpy {np.__version__} ({info['simd']})" in line
    assert f"scipy {scipy.__version__} ({info['lapack']})" in line and info["cpu"] in line


@pytest.mark.slow  # 25 ms of the reference (12 700 steps of two captures) in a subprocess
def test_bench_despin_json_has_a_reference_row_and_xpbd_rows_per_scenario():
    # 0.95-0.975 s: before first contact (0.99 s at the earliest), so no contact impulse at all.
    rows = json.loads(_run("train.bench_despin", "--duration", "0.025", "--json", "--no-progress"))
    assert {r["scenario"] for r in rows} == {"paper-a", "paper-d"}
    for name in ("paper-a", "paper-d"):
        mine = [r for r in rows if r["scenario"] == name]
        assert [r["integrator"] for r in mine] == ["reference", "xpbd", "xpbd", "xpbd"]
        assert [r["dt"] for r in mine[1:]] == [1e-3, 5e-3, 25e-3]
        for r in mine:
            assert r["spin_start"] > 0
            assert r["normal_impulse"] == 0.0 and r["friction_impulse"] == 0.0
            # No 50 ms record touched: no median; the window's largest tension is the net's own
            # (the threads' flight, well under a newton).
            assert r["peak_tension_median"] is None and 0.0 <= r["peak_tension_max"] < 1.0
            assert {"machine", "command"} <= r.keys()


def test_bench_despin_rejects_a_window_out_of_range():
    # Out of range, and a window that the 25 ms step cannot end with the others.
    for duration, message in (
        ("0", "--duration: must be in (0, 5] s"),
        ("0.02", "--duration: must be a multiple of 0.025 s"),
    ):
        out = subprocess.run(
            [sys.executable, "-m", "train.bench_despin", "--duration", duration],
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert out.returncode == 2 and message in out.stderr, (duration, out.stderr)


def test_bench_bound_timers_leave_the_physics_bit_for_bit_and_count_the_solve():
    # The bound is only a bound on *these* steps if timing them changes nothing: the same steps
    # from the same contact state (a 6 x 6 net, both configurations) with and without the timers.
    import numpy as np

    from physics import NetParams, State, bench, build_model, random_debris, solvers, step
    from physics.bench_bound import instrumented

    model = build_model(random_debris(0), net=NetParams(side=5 * 0.04))
    start = State.concatenate([bench.contact_state(model, bench.BASELINE)] * 2)
    originals = (solvers._solve_threads, solvers._dpbsv, solvers._dpbtrs)

    def run(cfg: bench.Config, n: int) -> State:
        s = start
        for _ in range(n):
            s, _ = step(model, s, None, cfg.step_of(model), integrator=cfg.integrator)
        return s

    for cfg, n in ((bench.BASELINE, 20), (bench.DEFAULT, 4)):
        plain = run(cfg, n)
        with instrumented() as timers:
            timed = run(cfg, n)
        assert (solvers._solve_threads, solvers._dpbsv, solvers._dpbtrs) == originals
        for f in ("x", "v", "debris_pos", "debris_vel", "debris_quat", "debris_omega", "t"):
            np.testing.assert_array_equal(getattr(timed, f), getattr(plain, f), f)
        assert timers.solves >= n and timers.factorisations >= n
        assert 0.0 < timers.lapack_s < timers.solve_s


def test_bench_bound_quick_json_has_rows_bounds_and_costs_per_node(capsys):
    from physics import bench_bound

    assert bench_bound.main(["--quick", "--json", "--sides", "8"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"machine", "command", "settings", "rows", "bounds", "per_node"} <= out.keys()
    # The default net is always timed, with both configurations; the other net the default only.
    assert {(r["config"], r["nodes"], r["B"]) for r in out["rows"]} == {
        (c, 256, b) for c in ("baseline", "default") for b in (1, 2)
    } | {("default", 64, b) for b in (1, 2)}
    assert [(n["nodes"], n["B"]) for n in out["per_node"]] == [(64, 1), (64, 2)]
    for n in out["per_node"]:
        assert n["measured"] > 0 and n["lapack_free"] > 0 and n["solve_free"] > 0
    for r in out["rows"]:
        assert 0.0 < r["lapack_s"] < r["solve_s"] < r["step_s"]
        assert r["rest_s"] == pytest.approx(r["step_s"] - r["solve_s"])
        assert r["factorisations"] >= 1.0
    for b in out["bounds"]:
        assert b["speedup"] > 0 and b["lapack_free"] > 0 and b["solve_free"] > 0


def test_bench_bound_ratios_subtract_the_free_part_from_both_steps():
    # Made-up rows (no physics run): the speed-up per simulated second and the cost per node,
    # each as measured and with LAPACK or the whole thread solve taken out of both steps.
    from physics.bench_bound import PartRow, bounds, per_node

    def row(config: str, nodes: int, dt: float, step: float, solve: float, lapack: float):
        return PartRow(config, 1, nodes, dt, 5, 1, step, solve, lapack, 4.0, 1.0)

    rows = [
        row("baseline", 256, 1e-3, 1.0e-3, 0.6e-3, 0.2e-3),
        row("default", 256, 25e-3, 2.5e-3, 2.0e-3, 1.0e-3),
        row("default", 1024, 25e-3, 20e-3, 18e-3, 12e-3),
    ]
    (b,) = bounds(rows)
    assert b.speedup == pytest.approx(25 * 1.0 / 2.5)  # 10x
    assert b.lapack_free == pytest.approx(25 * 0.8 / 1.5)
    assert b.solve_free == pytest.approx(25 * 0.4 / 0.5)
    (n,) = per_node(rows)
    assert n.nodes == 1024
    assert n.measured == pytest.approx(20 / 2.5 / 4)
    assert n.lapack_free == pytest.approx(8 / 1.5 / 4)
    assert n.solve_free == pytest.approx(2 / 0.5 / 4)
