"""``python -m train.bench_env`` runs end to end (figures are read by people, never asserted)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


@pytest.mark.slow  # a few seconds of simulation in a subprocess
def test_bench_env_quick_json_has_both_configs_and_speedups():
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "train.bench_env",
            "--quick",
            "--n-shapes",
            "1",
            "--sizes",
            "1",
            "2",
            "--policies",
            "smc",
            "random",
            "random:sigma=1",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    res = json.loads(out.stdout)
    assert {"machine", "command", "configs", "settings", "results", "speedups"} <= res.keys()
    assert set(res["configs"]) == {"baseline", "default"}
    for cfg in res["configs"].values():
        assert {"integrator", "thread_solver", "dt", "substeps"} <= cfg["physics"].keys()
        assert cfg["physics"]["dt"] > 0 and cfg["physics"]["substeps"] >= 1
    assert res["configs"]["baseline"]["physics"]["thread_solver"] == "direct"
    assert res["configs"]["baseline"]["physics"]["substeps"] == 50
    rows = [r for r in res["results"] if "skipped" not in r]
    for r in rows:
        assert r["env_steps_per_s"] > 0 and r["ms_per_batch_step"] > 0
    batched = {(r["config"], r["policy"], r["B"]) for r in rows if r["backend"] == "batched"}
    policies = ("smc", "random", "random:sigma=1")
    for b in (1, 2):
        for policy in policies:
            assert {("baseline", policy, b), ("default", policy, b)} <= batched
    assert {(s["policy"], s["B"]) for s in res["speedups"]} == {
        (p, b) for p in policies for b in (1, 2)
    }
    # The normal rows are timed as the uniform ones are (not the SMC's warm-up and steps).
    steps = {r["policy"]: r["steps"] for r in rows if r["backend"] == "batched"}
    assert steps["random:sigma=1"] == steps["random"] == res["settings"]["random_steps"]
    assert all(s["speedup"] > 0 for s in res["speedups"])
    assert {r["backend"] for r in rows} == {"batched", "sync", "subproc", "sharded"}
    sharded = {r["B"]: r for r in res["results"] if r["backend"] == "sharded"}
    assert "skipped" in sharded[1] and sharded[2]["workers"] == 2


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--sizes", "0"], "--sizes: each batch size must be at least 1"),
        (["--scenario", "paper-z"], "the baseline configuration: scenario: must be"),
        (["--n-shapes", "0"], "n_shapes: must be an integer >= 1"),
        (["--seed", "-1"], "--seed: must be in [0, 4294967295]"),
        (["--default-kwargs", '{"foo": 1}'], "the default configuration: NetCapture-v0: unknown"),
        (["--policies", "pid"], "must be one of ['smc', 'random'] or random:sigma=S"),
        (["--policies", "random:sigma=-1"], "sigma: must be a finite number > 0"),
    ],
)
def test_bench_env_names_a_bad_argument_before_timing(args, message, capsys):
    """Each came out as a traceback from inside the first env, after the model was built."""
    from train.bench_env import main

    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2 and message in capsys.readouterr().err
