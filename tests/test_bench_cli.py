"""The benchmark scripts run end to end (their figures are read by people, not asserted here:
speed is never asserted by tests, only that the rows and ratios exist and are positive)."""

from __future__ import annotations

import json
import subprocess
import sys


def _run(*args: str) -> str:
    out = subprocess.run(
        [sys.executable, "-m", *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return out.stdout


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


def test_physics_bench_quick_table_prints_the_speedup_and_the_machine():
    text = _run("physics.bench", "--quick", "--sides", "8")
    assert "machine:" in text and "command:" in text
    assert "Speed-up of the default against the baseline" in text
