"""The ``netcapture`` command end to end, in subprocesses."""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from physics_helpers import run_cli

# What both `simulate`'s summary and each run of the demo's table report.
CAPTURE_KEYS = {
    "first_contact_s",
    "envelopment_final",
    "enveloped_s",
    "max_tension_N",
    "max_contact_force_N",
    "final_open_area_cm2",
    "residual_spin_rad_s",
    "actuator_collision",
    "escaped",
    "pierced",
    "fuel_Ns",
}
SUMMARY_KEYS = CAPTURE_KEYS | {
    "duration_s",
    "wall_s",
    "nonfinite",
    "scenario",
    "control",
    "paper",
    "machine",
    "command",
}


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return run_cli(*args, timeout=timeout)


def test_version_is_the_installed_distributions() -> None:
    from importlib.metadata import version

    out = cli("--version")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f"netcapture {version('netcapture')}"


def test_simulate_passive_writes_summary(tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = cli(
        "simulate",
        "--scenario",
        "paper-a",
        "--out",
        str(out),
        "--no-control",
        "--duration",
        "1.5",
        "--no-progress",
    )
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(s)
    assert s["control"] == "none" and s["scenario"] == "paper-a"
    assert s["fuel_Ns"] == 0.0
    assert abs(s["duration_s"] - 1.5) < 1e-6
    assert s["first_contact_s"] is not None  # 4 cm at 4 cm/s: about 1 s
    assert (out / "timeseries.npz").exists()


def test_simulate_steps_at_the_default_dt_and_the_sweeps_at_1_ms(tmp_path: Path) -> None:
    from physics import BASELINE_DT, DEFAULT_DT

    for threads, dt in (("direct", DEFAULT_DT), ("sweeps", BASELINE_DT)):
        out = tmp_path / threads
        args = ["--threads", threads, "--no-control", "--duration", "0.1", "--no-progress"]
        r = cli("simulate", "--scenario", "paper-a", "--out", str(out), *args)
        assert r.returncode == 0, r.stderr
        assert "UntestedStepWarning" not in r.stderr
        s = json.loads((out / "summary.json").read_text())
        assert s["threads"] == threads and s["dt_s"] == dt


def test_simulate_warns_of_a_step_above_the_measured_range_and_runs_it(tmp_path: Path) -> None:
    """50 ms failed 7 of the 14 step-independence checks (``physics.untested_step``); a user may
    still take a coarse look, told so on stderr."""
    args = ["--no-control", "--duration", "0.1", "--no-progress", "--out", str(tmp_path)]
    r = cli("simulate", "--scenario", "paper-a", "--dt", "0.05", *args)
    assert r.returncode == 0, r.stderr
    assert "UntestedStepWarning: dt: 0.05 s is above physics.DEFAULT_DT (0.025 s)" in r.stderr
    assert json.loads((tmp_path / "summary.json").read_text())["dt_s"] == 0.05


def test_simulate_runs_the_smc_by_default(tmp_path: Path) -> None:
    out = tmp_path / "smc"
    r = cli("simulate", "--out", str(out), "--duration", "1.5", "--no-progress")
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["control"] == "smc"
    assert s["fuel_Ns"] > 0.0  # control starts at first contact (~1 s)


def test_simulate_random_policy(tmp_path: Path) -> None:
    out = tmp_path / "rnd"
    r = cli(
        "simulate", "--out", str(out), "--duration", "0.2", "--policy", "random", "--no-progress"
    )
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["control"] == "random" and s["fuel_Ns"] > 0.0


def test_simulate_seed_reaches_the_random_scenario_and_policy(tmp_path: Path) -> None:
    """``--seed`` seeds ``--scenario random`` (as ``random:SEED`` does) and the random policy's
    thrust; where nothing reads it, or a ``random:SEED`` carries its own, it is refused (the
    table below)."""
    from train.cli import main

    def summary(name: str, *args: str) -> dict:
        out = tmp_path / name
        assert main(["simulate", "--out", str(out), "--no-progress", *args]) == 0
        return json.loads((out / "summary.json").read_text())

    quick = ["--duration", "0.1"]
    assert summary("s3", "--scenario", "random", "--seed", "3", "--no-control", *quick)[
        "scenario"
    ] == "random-3"  # fmt: skip
    assert summary("s0", "--scenario", "random", "--no-control", *quick)["scenario"] == "random-0"
    fuel = [summary(f"p{k}", "--policy", "random", "--seed", k, *quick)["fuel_Ns"] for k in "01"]
    assert fuel[0] != fuel[1]
    assert summary("pd", "--policy", "random", *quick)["fuel_Ns"] == fuel[0]  # the default, 0


def test_simulate_takes_the_smc_with_changed_gains(tmp_path: Path) -> None:
    out = tmp_path / "smc"
    r = cli(
        "simulate", "--out", str(out), "--duration", "0.2", "--policy", "smc:drag_speed=0.06",
        "--no-progress",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["control"] == "smc:drag_speed=0.06"


def test_simulate_takes_another_net(tmp_path: Path) -> None:
    out = tmp_path / "soft"
    r = cli(
        "simulate", "--out", str(out), "--duration", "0.2", "--net", "youngs_modulus=3.6e9",
        "--no-progress",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    net = json.loads((out / "summary.json").read_text())["net"]
    assert net["youngs_modulus"] == 3.6e9 and net["side"] == 0.6  # the rest at the defaults


def test_bad_debris_mesh_exits_2_naming_the_field(tmp_path: Path) -> None:
    bad = tmp_path / "broken.stl"
    bad.write_text("solid broken\n  facet normal 0 0 1\nendsolid\n")
    r = cli(
        "simulate",
        "--out",
        str(tmp_path / "o"),
        "--debris-mesh",
        str(bad),
        "--debris-mass",
        "0.3",
        "--no-progress",
    )
    assert r.returncode == 2
    assert "debris_mesh" in r.stderr
    r = cli("simulate", "--out", str(tmp_path / "o"), "--debris-mesh", str(bad), "--no-progress")
    assert r.returncode == 2 and "debris_mass" in r.stderr


def test_a_large_mesh_runs_on_a_coarser_sdf_grid(tmp_path: Path) -> None:
    # A 0.8 m cube needs 3.6e7 points at the default 2.5 mm grid (over the 2e7 limit): the error
    # names sdf_spacing, which --sdf-spacing sets.
    import trimesh

    mesh = tmp_path / "big.stl"
    trimesh.creation.box(extents=(0.8, 0.8, 0.8)).export(mesh)
    base = ["simulate", "--debris-mesh", str(mesh), "--debris-mass", "2", "--no-progress"]
    r = cli(*base, "--out", str(tmp_path / "fine"), "--duration", "0.05")
    assert r.returncode == 2 and "sdf_spacing" in r.stderr and not (tmp_path / "fine").exists()
    out = tmp_path / "coarse"
    r = cli(*base, "--out", str(out), "--duration", "0.05", "--sdf-spacing", "0.02")
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["duration_s"] == pytest.approx(0.05)
    r = cli(*base, "--out", str(tmp_path / "x"), "--sdf-spacing", "-1")
    assert r.returncode == 2 and "sdf_spacing" in r.stderr
    r = cli("simulate", "--out", str(tmp_path / "y"), "--sdf-spacing", "0.01", "--no-progress")
    assert r.returncode == 2 and "sdf_spacing: only with --debris-mesh" in r.stderr


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (["--duration", "-1"], "duration"),
        (["--dt", "nan"], "dt"),
        (["--policy", "pid"], "policy"),
        (["--policy", "smc:drag_speed=-1"], "drag_speed"),
        (["--policy", "smc:gain=1"], "KEY=VALUE"),
        (["--scenario", "paper-z"], "scenario"),
        (["--scenario", "random:x"], "random:SEED"),
        (["--scenario", "random:-3"], "random:SEED"),
        (["--net", "youngs_modulus=-1"], "net.youngs_modulus"),
        (["--net", "rest_length=0.02"], "net: rest_length"),
        (["--seed", "-1"], "seed: must be in [0, 4294967295]"),
        (["--seed", "1.5"], "seed: expected an integer"),
        (["--dt", "0.1"], "dt: must be <= record_period (0.05 s)"),
        (["--dt", "0.03"], "dt: the control_period of 0.05 s is not a whole number of steps"),
        (["--integrator", "reference", "--threads", "sweeps"], "threads: only with --integrator"),
        (["--no-control", "--policy", "random"], "policy: not with --no-control"),
        (["--seed", "3"], "seed: only with --scenario random or --policy random"),
        (["--no-control", "--seed", "3", "--scenario", "paper-d"], "the passive policy is"),
        (["--scenario", "random:7", "--seed", "3"], "seed: --scenario random:7 carries its own"),
    ],
)
def test_bad_arguments_exit_2(tmp_path: Path, args: list[str], field: str) -> None:
    r = cli("simulate", "--out", str(tmp_path / "o"), "--no-progress", *args)
    assert r.returncode == 2
    assert field in r.stderr


def test_demo_takes_another_net_and_rejects_a_bad_one_before_writing(tmp_path: Path) -> None:
    out = tmp_path / "soft"
    r = cli(
        "demo", "--out", str(out), "--duration", "0.1", "--net", "youngs_modulus=3.6e9",
        "--no-plots", "--no-progress",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["net"]["youngs_modulus"] == 3.6e9
    assert "net youngs_modulus=3.6e9." in (out / "summary.md").read_text()
    bad = tmp_path / "bad"
    r = cli("demo", "--out", str(bad), "--net", "damping=x", "--no-plots", "--no-progress")
    assert r.returncode == 2 and "net: 'damping=x'" in r.stderr and not bad.exists()


@pytest.mark.slow  # a few seconds of simulation in a subprocess
def test_demo_writes_table_plots_and_animation(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    r = cli("demo", "--out", str(out), "--duration", "1.3", "--frames", "4", "--no-progress")
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "summary.json").read_text())
    assert set(data["ours"]) == {"smc", "passive"}
    for run in data["ours"].values():
        assert CAPTURE_KEYS <= set(run)
    assert data["paper"]["final_open_area_cm2"]["control"] == "839.2552"
    md = (out / "summary.md").read_text()
    assert "| final opening area [cm^2] | 839.2552 |" in md and "the default net." in md
    for name in (
        "tension_area.png",
        "actuators.png",
        "nodes.png",
        "debris_motion.png",
        "contact_forces.png",
        "contact_points.png",
        "control_forces.png",
        "capture.gif",
    ):
        assert (out / name).stat().st_size > 1000, name


def test_an_output_folder_that_cannot_be_made_is_named_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from train.cli import check_out_folder, main

    afile = tmp_path / "afile"
    afile.write_text("")
    for argv, message in (
        (["simulate", "--out", str(afile)], f"out: {afile} is a file, not a folder"),
        (["paper", "--out", str(afile / "a" / "b")], f"out: cannot create the folder {afile}/a/b"),
        (["ensemble", "--out", str(afile)], "out: "),
        (["robustness", "--out", str(afile)], "out: "),
        (["demo", "--out", str(afile)], "out: "),
        (["evaluate", "smc", "--out", str(afile)], "out: "),
        (["train", "ppo", "--runs", str(afile)], f"runs: {afile} is a file"),
        # A resumed run writes into its own folder: --runs is not read, so not checked.
        (["train", "ppo", "--runs", str(afile), "--resume", str(tmp_path)], "resume: "),
    ):
        assert main(argv) == 2, argv
        assert message in capsys.readouterr().err, argv
    # The folders made to find out are removed again; an existing folder passes as it is.
    deep = tmp_path / "new" / "deeper" / "out"
    check_out_folder(deep)
    assert not (tmp_path / "new").exists()
    check_out_folder(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_a_scenario_or_policy_given_twice_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from train.cli import main

    twice = ["--scenario", "paper-b", "--scenario", "paper-a", "--scenario", "paper-b"]
    for argv, message in (
        (["paper", *twice], "scenario: paper-b is given twice"),
        (["ensemble", *twice], "scenario: paper-b is given twice"),
        (["evaluate", "smc", "passive", "smc"], "policies: smc is given twice"),
        (
            ["robustness", "--trajectory", "line", "--smc", "bag_depth=0.3,trajectory=line"],
            "trajectory: given twice (--trajectory line and in --smc",
        ),
    ):
        out = tmp_path / argv[0]
        assert main([*argv, "--out", str(out), "--no-progress"]) == 2, argv
        assert message in capsys.readouterr().err, argv
        assert not out.exists()


def test_the_smc_option_is_named_as_the_user_gave_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A bad ``--smc`` is named ``smc`` (``smc.KEY`` for one value, as ``--net`` names
    ``net.KEY``), a bad ``smc:...`` policy ``policy``, before anything runs or is written."""
    from train.cli import main

    for argv, message in (
        (["robustness", "--smc", "drag=1"], "smc: 'drag=1' is not KEY=VALUE with KEY one of"),
        (["robustness", "--smc", "drag=1"], "(did you mean 'drag_speed'?)"),
        (["paper", "--smc", "drag_speed=fast"], "smc.drag_speed: must be a number, got 'fast'"),
        (["ensemble", "--smc", "drag_speed=-1"], "smc.drag_speed: must be finite and >= 0"),
        (["paper", "--smc", "despin_axes=foo"], "smc.despin_axes: must be one of"),
        (["ensemble", "--smc", "xi=1,xi=2"], "smc: xi is given twice"),
        (["evaluate", "smc:drag=1"], "policy: smc:drag=1: 'drag=1' is not KEY=VALUE"),
        (["evaluate", "smc:drag_speed=-1"], "policy: smc:drag_speed: must be finite and >= 0"),
    ):
        out = tmp_path / argv[0]
        assert main([*argv, "--out", str(out), "--no-progress"]) == 2, argv
        err = capsys.readouterr().err
        assert message in err, (argv, err)
        assert "policy" not in err or argv[0] == "evaluate", (argv, err)
        assert not out.exists()


def test_ctrl_c_ends_a_command_with_a_line_not_a_traceback(tmp_path: Path) -> None:
    import signal
    import sys
    import time

    from physics_helpers import ROOT

    def default_sigint() -> None:
        # A shell's background job (`cmd &` without job control, as CI may be started) runs
        # with SIGINT ignored, which its children inherit, and Python then installs no
        # KeyboardInterrupt handler: the run went on to its end. The child gets the default
        # disposition of a command run in a terminal.
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    argv = ["simulate", "--out", str(tmp_path / "o"), "--scenario", "paper-d", "--duration", "600"]
    with subprocess.Popen(
        [sys.executable, "-m", "train.cli", *argv],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=default_sigint,
    ) as proc:  # the pipe closed and the child reaped on the way out
        try:
            assert proc.stderr is not None
            # SIGINT once the run shows progress (the bar is on stderr), inside the physics.
            seen, deadline = "", time.monotonic() + 120
            while "simulate:" not in seen and time.monotonic() < deadline:
                chunk = proc.stderr.read(16)
                assert chunk, f"the run ended before it was interrupted: {seen}"
                seen += chunk
            proc.send_signal(signal.SIGINT)
            try:  # bounded: a SIGINT that does nothing failed only when the 600 s run ended
                rest = proc.communicate(timeout=60)[1]
            except subprocess.TimeoutExpired:
                pytest.fail("SIGINT did not end the run within 60 s")
            err = seen + rest
            assert proc.returncode == 130
        finally:
            if proc.poll() is None:
                proc.kill()
    assert "netcapture simulate: interrupted" in err and "Traceback" not in err


def test_a_missing_extra_is_named_not_a_traceback(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A bare ``pip install netcapture`` has the env and the physics; ``train`` needs the train
    extra and the demo's GIF the render extra (both were a ModuleNotFoundError's traceback, the
    demo's after its runs)."""
    import sys

    from train.cli import main

    monkeypatch.setitem(sys.modules, "yaml", None)  # `import yaml` raises ModuleNotFoundError
    assert main(["train", "ppo", "--runs", str(tmp_path / "runs")]) == 1
    err = capsys.readouterr().err
    assert "needs the train extra (no module named 'yaml')" in err
    assert 'pip install "netcapture[train]"' in err
    assert "https://download.pytorch.org/whl/cpu" in err  # torch's CPU build, not its CUDA one
    monkeypatch.setattr("importlib.util.find_spec", lambda name, *a: None)
    assert main(["demo", "--out", str(tmp_path / "demo"), "--no-progress"]) == 1
    assert "needs the render extra (no module named 'imageio')" in capsys.readouterr().err
    assert not (tmp_path / "demo").exists() and not (tmp_path / "runs").exists()


def test_the_demo_animation_ends_on_the_runs_final_state() -> None:
    """The GIF's frames were snapshots at control ticks, so it stopped up to a snapshot interval
    before the end of the run its table describes; the last frame is now the final state
    (``physics.simulate.Recording.final_state``), and ``frames`` bounds the count."""
    from physics import build_model, initial_state, paper_scenario
    from train.cli import _demo_run

    sc = paper_scenario("paper-a")
    model = build_model(sc.debris(), net=None)
    state = initial_state(model, [sc], [0])
    x0 = state.x.copy()
    for frames, times in ((3, [0.0, 0.15, 0.3]), (4, [0.0, 0.1, 0.2, 0.3]), (1, [0.0])):
        rec, snaps = _demo_run(model, sc, state, None, 0.3, frames, False)
        assert snaps.t == pytest.approx(times, abs=1e-9), frames
        assert len(snaps.x) == len(snaps.debris_quat) == len(times)
    assert rec.final_state is not None
    assert float(rec.final_state.t[0]) == pytest.approx(0.3, abs=1e-9)
    assert np.array_equal(snaps.x[0], x0[0]) and np.array_equal(state.x, x0)  # input unchanged


def test_simulate_plots_its_run_on_request(tmp_path: Path) -> None:
    """``--plots`` writes the critical variables' plots of the one run (as ``paper`` does for
    each scenario); without it only the summary and the time series."""
    from train.cli import main

    plots = {
        "tension_area.png", "actuators.png", "nodes.png", "debris_motion.png",
        "contact_forces.png", "contact_points.png", "control_forces.png",
    }  # fmt: skip
    for args, expect in (([], set()), (["--plots"], plots)):
        out = tmp_path / ("p" if args else "n")
        argv = ["simulate", "--out", str(out), "--duration", "0.3", "--no-progress", *args]
        assert main(argv) == 0
        names = {p.name for p in out.iterdir()}
        assert names == {"summary.json", "timeseries.npz"} | expect
        assert all((out / n).stat().st_size > 1000 for n in expect)


def test_help_names_every_subcommand() -> None:
    """The module docstring's list and the parser's subcommands agree, and ``--help`` prints
    plain text (argparse shows the description as is: no RST markup)."""
    import train.cli

    parser = train.cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    doc = train.cli.__doc__ or ""
    entries = doc.split("Subcommands:")[1].splitlines()
    # An entry starts at the list's indent; its continuation lines are indented further.
    listed = {e.split()[0] for e in entries if e.startswith(" " * 4) and e[4:5] != " "}
    assert listed == set(sub.choices)
    assert "``" not in parser.format_help()
