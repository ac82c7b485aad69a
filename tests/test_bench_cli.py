"""The benchmark scripts run end to end (their figures are read by people, not asserted here)."""

from __future__ import annotations

import json
import subprocess
import sys


def test_physics_bench_quick_json_lists_rows_for_both_integrators():
    out = subprocess.run(
        [sys.executable, "-m", "physics.bench", "--quick", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    rows = json.loads(out.stdout)
    assert isinstance(rows, list) and rows
    for row in rows:
        assert {"integrator", "B", "nodes", "rtf", "step_s", "machine", "command"} <= row.keys()
        assert row["rtf"] > 0 and row["step_s"] > 0
    assert {r["integrator"] for r in rows} == {"xpbd", "reference"}
    assert {r["B"] for r in rows} >= {1, 64}
    assert {r["nodes"] for r in rows} >= {64, 256, 1024, 4096}
