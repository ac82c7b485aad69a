"""``netcapture train`` and ``netcapture evaluate`` as a user runs them: the CLI in a subprocess.

Short PPO and SAC runs (2 envs, a few hundred steps) train, save, resume and load; a run sent
SIGTERM leaves a loadable checkpoint; ``evaluate`` gives one row per policy per suite and the same
numbers for the same seed. Those three are in the slow set (about 100 s together); the argument
checks run by default, and so does a check that a seed trains the same PPO weights bit for bit,
in one process or over two (SAC's form of it is slow).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

from physics_helpers import run_cli

from train.rl import load_config

REPO = Path(__file__).resolve().parents[1]
SMALL = [
    "--set", "n_envs=2", "--set", "checkpoint_every=128",
    "--set", "env.max_episode_steps=40",
]  # fmt: skip
PPO_SMALL = [*SMALL, "--set", "hyperparams.n_steps=64", "--set", "hyperparams.batch_size=64"]
SAC_SMALL = [*SMALL, "--set", "hyperparams.batch_size=32", "--set", "hyperparams.buffer_size=2000"]


_cli = run_cli


def _run_folder(stdout: str) -> Path:
    return Path(stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_train_ppo_saves_resumes_and_evaluates(tmp_path: Path) -> None:
    from stable_baselines3 import PPO

    r = _cli("train", "ppo", "--runs", str(tmp_path), *PPO_SMALL, "--set", "total_timesteps=128")
    assert r.returncode == 0, r.stderr
    assert "step/s]" in r.stderr  # the progress bar
    run = _run_folder(r.stdout)
    assert run.name.startswith("NetCapture-v0__ppo__0__")
    cfg = (run / "config.yaml").read_text()
    assert "n_steps: 64" in cfg and "seed: 0" in cfg
    assert PPO.load(str(run / "model.zip"), device="cpu").num_timesteps == 128
    assert any((run / "tb_0").iterdir())  # TensorBoard events
    # --resume continues the step count.
    r = _cli(
        "train", "ppo", "--resume", str(run), "--set", "total_timesteps=256", "--no-progress"
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "step/s]" not in r.stderr and "done at 256 steps" in r.stderr
    assert PPO.load(str(run / "model.zip"), device="cpu").num_timesteps == 256
    assert (run / "checkpoints" / "model_256_steps.zip").is_file()
    bad = _cli("train", "ppo", "--resume", str(run), "--set", "hyperparams.gamma=0.5")
    assert bad.returncode == 2 and "resume" in bad.stderr
    # evaluate: one row per policy and suite, the same numbers for the same seed, also with the
    # random episodes over two processes.
    outs = []
    for k in range(2):
        out = tmp_path / f"eval{k}"
        e = _cli(
            "evaluate", "smc", "random", str(run), "--episodes", "2", "--seed", "3",
            "--env", "max_episode_steps=20", "--out", str(out), "--json", "--no-progress",
            "--no-plots", "--workers", str(k + 1),
        )  # fmt: skip
        assert e.returncode == 0, e.stderr
        outs.append(json.loads(e.stdout))
    rows = outs[0]["summary"]
    assert [(x["policy"], x["suite"]) for x in rows] == [
        (p, s) for s in ("paper", "random") for p in ("smc", "random", run.name)
    ]
    assert all(x["episodes"] == (4 if x["suite"] == "paper" else 2) for x in rows)
    assert outs[0]["summary"] == outs[1]["summary"]
    csvs = [(tmp_path / f"eval{k}" / "episodes.csv").read_text() for k in range(2)]
    assert csvs[0] == csvs[1]
    assert (tmp_path / "eval0" / "summary.csv").is_file()
    assert (tmp_path / "eval0" / "episodes.csv").read_text().count("\n") == 1 + 3 * 6


def _train_and_evaluate(
    tmp_path: Path, algo: str, small: list[str], *, exp: str, steps: int, residual: str,
    episode_steps: int, plots: bool,
) -> tuple[Path, list[dict]]:  # fmt: skip
    """A short residual run through the CLI, then ``evaluate`` of it on one random episode (and
    the paper's four) of ``episode_steps``: the run folder and the summary rows."""
    r = _cli(
        "train", algo, "--runs", str(tmp_path), "--exp", exp, *small,
        "--set", f"total_timesteps={steps}", "--set", f"residual={residual}",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    run = _run_folder(r.stdout)
    assert run.name.startswith(f"NetCapture-v0__{exp}__0__")
    plot_args = [] if plots else ["--no-plots"]
    e = _cli(
        "evaluate", str(run), "--episodes", "1", "--env", f"max_episode_steps={episode_steps}",
        "--out", str(tmp_path / "ev"), "--json", "--no-progress", *plot_args,
    )  # fmt: skip
    assert e.returncode == 0, e.stderr
    return run, json.loads(e.stdout)["summary"]


@pytest.mark.slow
def test_train_sac_residual_trains_and_evaluates(tmp_path: Path) -> None:
    run, rows = _train_and_evaluate(
        tmp_path, "sac", SAC_SMALL, exp="res", steps=64, residual="true", episode_steps=20,
        plots=True,
    )  # fmt: skip
    assert rows[0]["policy"] == run.name + " (residual)"
    assert (tmp_path / "ev" / "evaluation.png").is_file()
    # A checkpoint of a residual run is evaluated as residual too (its config is a folder up).
    ckpt = run / "checkpoints" / "model_64_steps.zip"
    ckpt.parent.mkdir(exist_ok=True)
    shutil.copy(run / "model.zip", ckpt)
    e = _cli(
        "evaluate", str(ckpt), "--episodes", "0", "--env", "max_episode_steps=5",
        "--out", str(tmp_path / "ev2"), "--json", "--no-progress", "--no-plots",
    )  # fmt: skip
    assert e.returncode == 0, e.stderr
    assert json.loads(e.stdout)["summary"][0]["policy"] == "model_64_steps.zip (residual)"


@pytest.mark.slow
def test_train_ppo_trajectory_residual_trains_and_evaluates(tmp_path: Path) -> None:
    run, rows = _train_and_evaluate(
        tmp_path, "ppo", PPO_SMALL, exp="traj", steps=128, residual="trajectory",
        episode_steps=30, plots=False,
    )  # fmt: skip
    assert "residual: trajectory" in (run / "config.yaml").read_text()
    assert rows[0]["policy"] == run.name + " (trajectory residual)"
    assert all(row["fuel_Ns"] > 0 for row in rows)  # the SMC acted after contact


@pytest.mark.slow
def test_sigterm_leaves_a_loadable_checkpoint(tmp_path: Path) -> None:
    from stable_baselines3 import PPO

    proc = subprocess.Popen(
        [sys.executable, "-m", "train.cli", "train", "ppo", "--runs", str(tmp_path), *PPO_SMALL],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ},
    )
    # Wait until training has started (the run folder and its config exist), then stop it.
    deadline = time.time() + 120
    while time.time() < deadline and not list(tmp_path.glob("*/config.yaml")):
        time.sleep(0.5)
    time.sleep(8.0)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    run = _run_folder(out)
    assert "stopped" in err
    model = PPO.load(str(run / "model.zip"), device="cpu")
    assert 0 < model.num_timesteps < 200_000
    assert (run / "checkpoints" / f"model_{model.num_timesteps}_steps.zip").is_file()


def test_train_rejects_bad_config(tmp_path: Path) -> None:
    from train.cli import main

    with pytest.raises(ValueError, match="n_envs"):
        load_config("ppo", ["n_envs=0"])
    with pytest.raises(ValueError, match="hyperparams"):
        load_config("ppo", ["learning_rate=1"])
    with pytest.raises(ValueError, match="algo"):
        load_config("td3")
    assert load_config("sac", ["hyperparams.tau=0.01", "env.net_nodes=6"])["env"] == {
        "net_nodes": 6
    }
    assert main(["evaluate", "not-a-model", "--out", str(tmp_path / "e"), "--no-progress"]) == 2
    # A run folder without a model names the policy; a seed numpy cannot take is named too.
    from train.rl import _actor

    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="policy: no model in"):
        _actor(str(tmp_path / "empty"), 0)
    from train.rl import train_command

    for bad in (-1, True, 2**32, 1.0):
        with pytest.raises(ValueError, match=r"seed: must be an integer in \[0, 4294967295\]"):
            train_command("ppo", runs=tmp_path / "r", exp=None, seed=bad, overrides=[], resume=None)
    # evaluate's integers are named before any policy loads (seed=-1 got numpy's "expected
    # non-negative integer", episodes=True was taken as 1); nothing is written.
    from train.rl import evaluate_command

    for field, kwargs in (
        ("episodes", {"episodes": True}),
        ("episodes", {"episodes": -1}),
        ("seed", {"seed": -1}),
        ("seed", {"seed": 0.5}),
        ("workers", {"workers": 0}),
    ):
        args = {"episodes": 0, "seed": 0, "workers": 1, **kwargs}
        with pytest.raises(ValueError, match=f"{field}: must be an integer"):
            evaluate_command(["passive"], out=tmp_path / "ev", as_json=True, plots=False, **args)
    assert not (tmp_path / "ev").exists()
    # The experiment name is one field of one folder name: {env}__{exp}__{seed}__{time}.
    for exp in ("a/b", "../up", "x__y", "", "-x"):
        with pytest.raises(ValueError, match="exp: must be letters, digits"):
            train_command("ppo", runs=tmp_path / "r", exp=exp, seed=0, overrides=[], resume=None)
    assert not (tmp_path / "r").exists()
    for argv in (["train", "ppo", "--seed", "-1"], ["evaluate", "smc", "--seed", "-1"]):
        with pytest.raises(SystemExit) as exc:
            main([*argv, "--no-progress"])
        assert exc.value.code == 2, argv
    with pytest.raises(ValueError, match="residual: must be false, true or one of"):
        load_config("ppo", ["residual=setpoint"])
    with pytest.raises(ValueError, match="residual_speed: must be a number > 0"):
        load_config("ppo", ["residual=trajectory", "residual_speed=0"])
    assert load_config("ppo", ["residual=trajectory"])["residual_speed"] == 0.05
    # Checked where no residual reads it too (the run's config records it), and what the run is
    # cannot be --set: `--set algo=sac` wrote a PPO run whose config said SAC.
    for items, message in (
        (["residual_speed=-1"], "residual_speed: must be a number > 0"),
        (["residual_speed=[1, 2]"], "residual_speed: must be a number > 0"),
        (["algo=sac"], r"--set: algo is the command's \(netcapture train ppo\)"),
        (["total_steps=10"], r"--set: unknown key 'total_steps' \(did you mean 'total_timesteps'"),
        (["env_id=CartPole-v1"], "--set: env_id is NetCapture-v0, the env this trains"),
        (["hyperparams.policy=CnnPolicy"], "hyperparams.policy: must be MlpPolicy for env"),
        (["env.obs_mode=dict"], "hyperparams.policy: must be MultiInputPolicy for env.obs_mode"),
        (
            ["env.obs_mode=dict", "hyperparams.policy=MultiInputPolicy", "residual=trajectory"],
            "residual: the SMC it acts through reads the flat observation",
        ),
    ):
        with pytest.raises(ValueError, match=message):
            load_config("ppo", items)


@pytest.mark.parametrize(
    ("algo", "item", "message"),
    [
        ("ppo", "hyperparams.batch_size=3.5", "hyperparams.batch_size: must be an integer >= 1"),
        ("ppo", "hyperparams.n_epochs=0", "hyperparams.n_epochs: must be an integer >= 1"),
        ("ppo", "hyperparams.gamma=2", r"hyperparams.gamma: must be a finite number in \[0, 1\]"),
        ("ppo", "hyperparams.gae_lambda=.nan", r"gae_lambda: must be a finite number in \[0, 1\]"),
        ("ppo", "hyperparams.learning_rate=0", "learning_rate: must be a finite number > 0"),
        ("ppo", "hyperparams.target_kl=-1", "target_kl: must be a finite number > 0 or null"),
        ("ppo", "hyperparams.use_sde=1", "hyperparams.use_sde: must be true or false"),
        ("ppo", "hyperparams.sde_sample_freq=-2", "sde_sample_freq: must be -1 or an integer >= 0"),
        ("ppo", "hyperparams.ent_coef=auto", "ent_coef: must be a finite number >= 0, got 'auto'"),
        ("sac", "hyperparams.tau=0", r"hyperparams.tau: must be a finite number in \(0, 1\]"),
        ("sac", "hyperparams.learning_starts=-1", "learning_starts: must be an integer >= 0"),
        ("sac", "hyperparams.gradient_steps=0", "gradient_steps: must be -1 or an integer >= 1"),
        ("sac", "hyperparams.ent_coef=auto_x", "ent_coef: must be a finite number >= 0, 'auto'"),
        ("sac", "hyperparams.target_entropy=high", "target_entropy: must be 'auto' or a finite"),
        ("sac", "hyperparams.train_freq=[1, epoch]", "train_freq: must be an integer >= 1 or"),
        ("sac", "hyperparams.train_freq=[1, episode]", r"\[N, 'episode'\] needs n_envs = 1"),
        ("sac", "hyperparams=3", "hyperparams: must be a mapping with a policy"),
        # Unknown names: SB3 named only the first, without a guess.
        ("ppo", "hyperparams.learning_rat=1e-4", r"'learning_rat': did you mean 'learning_rate'"),
        ("sac", "hyperparams.buffer=10", r"\['buffer'\] are not SAC's arguments \('buffer': did"),
        ("sac", "hyperparams.seed=3", r"hyperparams.seed: netcapture train sets it \(--seed\)"),
        ("ppo", "hyperparams.device=cuda", "hyperparams.device: netcapture train sets it"),
        (
            "ppo",
            "hyperparams.policy_kwargs.log_std_int=-1",
            r"policy_kwargs: \['log_std_int'\] are not ActorCriticPolicy's arguments \('log_std_",
        ),
        ("sac", "hyperparams.policy_kwargs.netarch=[64]", r"'netarch': did you mean 'net_arch'"),
    ],
)
def test_hyperparameters_out_of_range_are_named_before_sb3_sees_them(
    algo: str, item: str, message: str
) -> None:
    # SB3 checks few of them: a gamma of 2 trained into NaN weights and a batch_size of 3.5 failed
    # at the first update, each after the run folder was written.
    with pytest.raises(ValueError, match=message):
        load_config(algo, [item])


def test_evaluate_takes_a_runs_checkpoints_folder(tmp_path: Path) -> None:
    # run/checkpoints itself: its last checkpoint, read as its run's (here the shipped policy's
    # trajectory residual), as run/checkpoints/model_N_steps.zip is.
    import shutil

    import numpy as np

    from train.rl import SHIPPED, _actor

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    shutil.copy(SHIPPED / "config.yaml", run / "config.yaml")
    shutil.copy(SHIPPED / "model.zip", run / "checkpoints" / "model_128_steps.zip")
    (run / "checkpoints" / "model_64_steps.zip").write_text("not a model")  # not the last one
    whole = _actor(str(run / "checkpoints" / "model_128_steps.zip"), 0)
    folder = _actor(str(run / "checkpoints"), 0)
    assert folder[0] == "checkpoints (trajectory residual)"
    assert folder[3][:1] == whole[3][:1] == ("trajectory",) and folder[5] == whole[5]
    obs = np.zeros((2, 120), dtype=np.float32)
    np.testing.assert_array_equal(folder[1](obs), whole[1](obs))


def test_hyperparameters_in_range_pass() -> None:
    from train.rl import load_yaml

    for algo, items in [
        ("ppo", ["hyperparams.clip_range_vf=null", "hyperparams.gamma=1",
                 "hyperparams.use_sde=true", "hyperparams.sde_sample_freq=-1",
                 "hyperparams.target_kl=0.02"]),
        ("sac", ["hyperparams.ent_coef=auto_0.1", "hyperparams.gradient_steps=-1",
                 "hyperparams.train_freq=[4, step]", "hyperparams.target_entropy=-3"]),
        ("sac", ["n_envs=1", "hyperparams.train_freq=[1, episode]", "hyperparams.ent_coef=0.05"]),
    ]:  # fmt: skip
        cfg = load_config(algo, items)
        for item in items:
            key, _, text = item.partition("=")
            *path, last = key.split(".")
            node = cfg[path[0]] if path else cfg
            assert node[last] == load_yaml(text), item


def test_set_and_env_read_exponent_floats_and_a_bad_set_writes_nothing(tmp_path: Path) -> None:
    import yaml

    from train.cli import _key_values
    from train.rl import load_yaml, train_command

    # YAML 1.1 (PyYAML) reads 1e-4 and 3.6e9 as strings; the configs and --set / --env do not.
    cfg = load_config("ppo", ["hyperparams.learning_rate=1e-4", "env.youngs_modulus=3.6e9"])
    assert cfg["hyperparams"]["learning_rate"] == 1e-4 and cfg["env"]["youngs_modulus"] == 3.6e9
    assert load_config("ppo", ["env.drag_target_offset=[0, 0, -3.2e-1]"])["env"][
        "drag_target_offset"
    ] == [0, 0, -0.32]
    assert load_yaml("'1e3'") == "1e3" and load_yaml("1e3") == 1000.0  # quoted: a string
    assert _key_values(["youngs_modulus=3.6e9", "scenario=paper-a"]) == {
        "youngs_modulus": 3.6e9,
        "scenario": "paper-a",
    }
    # A bad env field or hyperparameter is named, and no run folder is left behind.
    runs = tmp_path / "runs"
    small = [
        "n_envs=2",
        "total_timesteps=64",
        "hyperparams.n_steps=32",
        "hyperparams.batch_size=64",
    ]
    for bad, field in [
        ("env.youngs_modulus=-1", "youngs_modulus"),
        ("hyperparams.learning_rate=fast", "hyperparams"),
        ("hyperparams.gamma_x=0.9", "gamma_x"),
        ("hyperparams.gamma=2", "hyperparams.gamma"),
    ]:
        with pytest.raises(ValueError, match=field):
            train_command("ppo", runs=runs, exp=None, seed=0, overrides=[*small, bad], resume=None)
        assert not runs.exists() or not any(runs.iterdir()), bad
    # A name that is not an env argument is an error naming the option, not a traceback; an
    # evaluation that cannot start writes no folder either.
    from train.rl import evaluate_command

    with pytest.raises(ValueError, match=r"--set env\.\*: NetCapture-v0: unknown argument.*bogus"):
        load_config("ppo", ["env.bogus=1"])
    ev = tmp_path / "ev"
    for policies, env, field in [
        (["smc"], {"bogus": 1}, "--env: NetCapture-v0: unknown"),
        (["smc"], {"youngs_modulus": "soft"}, "youngs_modulus"),
        (["smc", str(tmp_path / "nothing.zip")], {}, "policy"),
        (["smc"], {"scenario": "paper-a"}, "--env: scenario is the suite's own"),
        (["smc"], {"obs_mode": "dict"}, "--env: obs_mode is each policy's own"),
    ]:
        with pytest.raises(ValueError, match=field):
            evaluate_command(
                policies, episodes=1, seed=0, out=ev, as_json=True, plots=False,
                env_kwargs=env, progress=False,
            )  # fmt: skip
        assert not ev.exists(), policies
    # --resume with a bad count leaves the run's config as it was.
    run = tmp_path / "run"
    run.mkdir()
    text = yaml.safe_dump({**load_config("ppo", small), "seed": 0}, sort_keys=False)
    (run / "config.yaml").write_text(text)
    with pytest.raises(ValueError, match="total_timesteps"):
        train_command(
            "ppo", runs=runs, exp=None, seed=0, overrides=["total_timesteps=0"], resume=run
        )
    assert (run / "config.yaml").read_text() == text
    # What names the run is its own: another algorithm, seed or experiment name is refused, not
    # dropped in silence (the CLI used to take `train sac --resume` of a PPO run quietly).
    for algo, seed, exp, field in (
        ("sac", None, None, "algo: .* is a ppo run; resume it with netcapture train ppo"),
        ("ppo", 5, None, "seed: .* was trained with seed 0, got 5"),
        ("ppo", None, "other", "exp: not with --resume"),
    ):
        with pytest.raises(ValueError, match=field):
            train_command(algo, runs=runs, exp=exp, seed=seed, overrides=[], resume=run)
    assert (run / "config.yaml").read_text() == text


def test_residual_smc_is_recorded_in_the_run_config_and_rebuilt_from_it() -> None:
    """``residual_smc``: the SMC a residual acts through, resolved into every ``SMCGains`` field
    in the run's config, rebuilt from it by training (``make_vec_env``) and by ``evaluate``
    (``_actor``); a config without the key (a run from before it) gets the gains of that time,
    the shipped policy's among them."""
    import dataclasses

    import yaml

    from agents import SMCGains
    from train.rl import (
        SHIPPED,
        SMC_BEFORE_RESIDUAL_SMC,
        _actor,
        make_vec_env,
        residual_gains,
    )

    assert load_config("ppo")["residual_smc"] == SMCGains().to_dict()
    follow = ["residual_smc.bag_depth=0.3", "residual_smc.bag_max_speed=0.2"]
    cfg = load_config("ppo", ["residual=trajectory", *follow])
    expect = SMCGains(bag_depth=0.3, bag_max_speed=0.2)
    assert cfg["residual_smc"] == expect.to_dict()
    # What the run folder's config.yaml holds gives the same gains back.
    assert residual_gains(yaml.safe_load(yaml.safe_dump(cfg, sort_keys=False))) == expect
    cfg.update(n_envs=1, env={"net_nodes": 6})
    venv = make_vec_env(cfg, seed=0)
    assert venv.venv.smc.gains == expect  # VecMonitor(_Residual)
    venv.close()
    for bad, match in (
        (["residual_smc.bag_dept=0.3"], r"residual_smc: unknown field\(s\) \['bag_dept'\]"),
        (["residual_smc.bag_dept=0.3"], r"\('bag_dept': did you mean 'bag_depth'\?\)"),
        (["residual_smc.bag_depth=-1"], r"residual_smc\.bag_depth: must be finite and > 0"),
        (["residual_smc=3"], "residual_smc: must be a mapping"),
        # A wrong type is named too (numpy's "ufunc 'isfinite' not supported" before).
        (["residual_smc.drag_speed=abc"], r"residual_smc\.drag_speed: must be a number, got 'abc'"),
        (
            ["residual_smc.bag_depth=[1, 2]"],
            r"residual_smc\.bag_depth: must be a number \(or None\)",
        ),
        (["residual_smc.cancel_tether=3"], r"residual_smc\.cancel_tether: must be true or false"),
    ):
        with pytest.raises(ValueError, match=match):
            load_config("ppo", bad)
    # The runs before the key: every field written out.
    names = {f.name for f in dataclasses.fields(SMCGains)}
    assert set(SMC_BEFORE_RESIDUAL_SMC) == names
    before = SMCGains(**SMC_BEFORE_RESIDUAL_SMC)
    assert residual_gains({"residual": "trajectory"}) == before
    # The shipped policy acts through the SMC its config records (every field): the default SMC
    # of its training, which follows the debris and twists against its spin.
    shipped = yaml.safe_load((SHIPPED / "config.yaml").read_text())
    assert set(shipped["residual_smc"]) == names
    recorded = SMCGains(**shipped["residual_smc"])
    assert recorded.bag_depth == 0.3 and recorded.bag_max_speed == 0.2
    assert residual_gains(shipped) == recorded
    assert _actor("shipped", 0)[3][2] == recorded


def test_trajectory_residual_moves_the_smc_reference() -> None:
    """``residual: trajectory``: the policy's action in [-1, 1]^12 times ``residual_speed`` is a
    reference velocity for the SMC, so +0.4 on every z at 0.05 m/s per unit is the drag-only SMC
    dragging at 0.06 m/s: the env gets that SMC's actions on the same observations (paper-a,
    contact at about 1 s, 1.5 s of capture)."""
    from dataclasses import replace

    import gymnasium as gym
    import numpy as np

    import netcapture_env  # noqa: F401  (registers NetCapture-v0 when this test runs alone)
    from agents import SB3NetCaptureVecEnv, SMCGains, SMCPolicy
    from train.rl import ResidualSMCVecEnv

    vec = gym.make_vec(
        "NetCapture-v0", num_envs=2, vectorization_mode="vector_entry_point", scenario="paper-a"
    )
    sb3 = SB3NetCaptureVecEnv(vec)
    drag_only = SMCGains(bag_depth=None)
    env = ResidualSMCVecEnv(sb3, mode="trajectory", speed=0.05, gains=drag_only)
    assert env.action_space.shape == (12,)
    assert env.action_space.low.min() == -1.0 and env.action_space.high.max() == 1.0
    assert ResidualSMCVecEnv(sb3, mode="trajectory").smc.gains == SMCGains()  # None: defaults
    fast = SMCPolicy(replace(drag_only, drag_speed=0.06), action_map=vec.config.actions)
    own = np.zeros((2, 12), np.float32)
    own[:, 2::3] = 0.4
    sent = []
    original = sb3.step_async
    sb3.step_async = lambda a: (sent.append(np.array(a)), original(a))[1]  # type: ignore[method-assign]
    obs = env.reset()
    on = 0
    for _ in range(50):
        expect = fast.act(obs)
        env.step_async(own)
        obs, _, dones, _ = env.step_wait()
        assert not dones.any()
        # The two references differ by the float32 action: 0.05 x float32(0.4) is 0.02 m/s to
        # 1.5e-8 relative, which reaches the thrust at that order; 1e-6 leaves a factor 60.
        np.testing.assert_allclose(sent[-1], expect, rtol=1e-6, atol=1e-12)
        on += int(np.abs(expect).max() > 0)
    assert on >= 20  # the SMC was on for the last 1.5 s at least
    with pytest.raises(ValueError, match="mode: must be one of"):
        ResidualSMCVecEnv(sb3, mode="setpoint")
    with pytest.raises(ValueError, match=r"^speed: must be a number > 0"):
        ResidualSMCVecEnv(sb3, mode="trajectory", speed=(0.05, -0.01, 0.05))


def test_evaluate_takes_the_smc_with_changed_gains(tmp_path: Path) -> None:
    # Two SMCs on the same 2 s episodes (first contact at about 1 s): the same until contact,
    # then the faster drag asks for more thrust along +z, so it spends more fuel.
    from train.rl import evaluate_command

    evaluate_command(
        ["smc", "smc:drag_speed=0.08"], episodes=1, seed=0, out=tmp_path, as_json=True,
        plots=False, env_kwargs={"max_episode_steps": 40}, progress=False,
    )  # fmt: skip
    data = json.loads((tmp_path / "evaluation.json").read_text())
    rows = {(r["policy"], r["suite"]): r for r in data["summary"]}
    policies = ("smc", "smc:drag_speed=0.08")
    assert set(rows) == {(p, s) for p in policies for s in ("paper", "random")}
    for suite in ("paper", "random"):
        assert rows["smc:drag_speed=0.08", suite]["fuel_Ns"] > rows["smc", suite]["fuel_Ns"] > 0
    with pytest.raises(ValueError, match="drag_speed: must be a number"):
        evaluate_command(["smc:drag_speed=x"], episodes=0, seed=0, out=tmp_path, as_json=True,
                         plots=False, progress=False)  # fmt: skip


def test_evaluate_summary_reports_the_largest_spin_captured() -> None:
    from train.rl import EvalResult, _eval_table, _summary

    def ep(spin: float, success: bool, suite: str = "random") -> dict[str, object]:
        figures = {
            "time_to_envelop_s": 4.0,
            "max_tension_N": 1.0,
            "max_contact_force_N": 1.0,
            "final_open_area_cm2": 800.0,
            "residual_spin_rad_s": 0.5,
            "fuel_Ns": 12.0,
        }
        return {
            "suite": suite,
            "success": success,
            "initial_spin_rad_s": spin,
            **figures,
            "ended": "time_limit",
        }

    res = EvalResult("p", [ep(3.0, True), ep(5.0, False), ep(2.0, True), ep(9.0, False, "paper-d")])
    random_row, paper_row = _summary(res, "random"), _summary(res, "paper")
    # The fastest success, not the fastest episode: the 5 rad/s one failed.
    assert random_row["largest_spin_captured_rad_s"] == 3.0
    assert random_row["success"] == pytest.approx(2 / 3)
    assert paper_row["largest_spin_captured_rad_s"] is None
    table = _eval_table([random_row, paper_row])
    assert "largest spin captured [rad/s]" in table and "| 3 |" in table


def test_evaluation_plot_shows_a_zero_rate_and_a_missing_figure() -> None:
    """A success rate of 0 and no time to envelop (NaN in every episode: none enveloped) drew
    no bar on an axis of [-0.05, 0.05]: the rate keeps its [0, 1] axis and the missing figure
    says "none"."""
    from train.rl import FIGURES, EvalResult, _eval_figure, _summary

    def ep(policy: str) -> dict[str, object]:
        return {
            "suite": "random", "success": False, "initial_spin_rad_s": 1.0,
            "time_to_envelop_s": float("nan"), "max_tension_N": 2.0, "max_contact_force_N": 1.0,
            "final_open_area_cm2": 3000.0, "residual_spin_rad_s": 1.0, "fuel_Ns": 3.0,
            "ended": "time_limit",
        }  # fmt: skip

    rows = []
    for name in ("smc", "passive"):
        row = _summary(EvalResult(name, [ep(name), ep(name)]), "random")
        row["policy"] = name
        rows.append(row)
    keys = [k for k, _ in FIGURES]
    fig = _eval_figure(rows, ["random"])
    axs = fig.axes
    # The policies in one legend (long specs as tick labels squeezed the panels).
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["smc", "passive"]
    assert axs[keys.index("success")].get_ylim() == (0.0, 1.05)
    texts = [t.get_text() for t in axs[keys.index("time_to_envelop_s")].texts]
    assert texts == ["none", "none"]
    assert len(axs[keys.index("max_tension_N")].texts) == 0


@pytest.mark.slow  # loads torch and runs ten short episodes (about 15 s)
def test_the_shipped_policy_loads_and_evaluates(tmp_path: Path) -> None:
    from train.rl import SHIPPED

    assert (SHIPPED / "model.zip").is_file() and (SHIPPED / "config.yaml").is_file()
    e = _cli(
        "evaluate", "shipped", "smc", "--episodes", "1", "--env", "max_episode_steps=40",
        "--out", str(tmp_path / "ev"), "--json", "--no-progress", "--no-plots",
    )  # fmt: skip
    assert e.returncode == 0, e.stderr
    rows = json.loads(e.stdout)["summary"]
    assert [r["policy"] for r in rows] == ["shipped (trajectory residual)", "smc"] * 2
    # After first contact (about 1 s into these 2 s) it moves the SMC's trajectory: the thrust,
    # hence the fuel, differs from the SMC's.
    assert rows[0]["fuel_Ns"] > 0 and rows[0]["fuel_Ns"] != rows[1]["fuel_Ns"]


@pytest.mark.slow  # loads torch, builds a PPO model and runs five short episodes (about 10 s)
def test_evaluate_applies_a_model_through_its_own_action_map(tmp_path: Path, monkeypatch) -> None:
    """A model trained with ``env.action_map=linear`` is evaluated for the thrust it asks for:
    its actions go through its own map, then into the suite's env as that env's action."""
    import warnings

    import gymnasium as gym
    import numpy as np
    import yaml
    from stable_baselines3 import PPO

    import netcapture_env.vector as vector
    from agents import SB3NetCaptureVecEnv
    from netcapture_env import ActionMap
    from train import rl

    own = {"action_map": "linear", "action_limit": 1000.0, "net_nodes": 6}
    vec = gym.make_vec("NetCapture-v0", num_envs=1, vectorization_mode="vector_entry_point", **own)
    model = PPO("MlpPolicy", SB3NetCaptureVecEnv(vec), seed=0, device="cpu")
    run = tmp_path / "run"
    run.mkdir()
    model.save(str(run / "model.zip"))
    (run / "config.yaml").write_text(yaml.safe_dump({"algo": "ppo", "residual": False, "env": own}))
    _, act, _, residual, amap, trained = rl._actor(str(run), 0)
    assert amap == ActionMap("linear", 1000.0) and not residual and trained == own

    sent: list[tuple[np.ndarray, np.ndarray]] = []
    original = vector.NetCaptureVectorEnv.step

    def record(self, actions):  # type: ignore[no-untyped-def]
        out = original(self, actions)
        sent.append((np.asarray(self._last_obs_for_test), np.asarray(actions)))
        self._last_obs_for_test = out[0]
        return out

    original_reset = vector.NetCaptureVectorEnv.reset

    def reset(self, *a, **k):  # type: ignore[no-untyped-def]
        out = original_reset(self, *a, **k)
        self._last_obs_for_test = out[0]
        return out

    monkeypatch.setattr(vector.NetCaptureVectorEnv, "step", record)
    monkeypatch.setattr(vector.NetCaptureVectorEnv, "reset", reset)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        rl._run_suite(
            rl._actor(str(run), 0),
            episodes=1,
            seed=0,
            env_kwargs={"net_nodes": 6, "max_episode_steps": 4},
        )
    assert not [w for w in seen if "trained with env" in str(w.message)]

    cubic = ActionMap()
    assert len(sent) == 5 * 4  # five suites (four paper scenarios, one random) of 4 steps
    for obs, action in sent:
        asked = amap.thrust(np.asarray(act(obs), dtype=np.float64))
        # The untrained model asks for ~1e-3 N; through the cubic map unconverted, its actions
        # would give ~1e-8 N.
        assert np.abs(asked).max() > 1e-5
        # The suite's env (cubic) gets the action of that thrust, to float32's rounding.
        np.testing.assert_allclose(cubic.thrust(action), asked, rtol=1e-5, atol=1e-9)
    # On its own 6 x 6 net (above) nothing was said; on the default 16 x 16 net it is warned.
    with pytest.warns(UserWarning, match=r"trained with env net_nodes=6 \(the suite: 16\)"):
        rl._run_suite(
            rl._actor(str(run), 0), episodes=0, seed=0, env_kwargs={"max_episode_steps": 1}
        )


def test_evaluate_names_the_training_env_fields_the_suite_sets_otherwise() -> None:
    """``training_env_mismatch``: physics, observation and debris fields of a model's training
    env that differ from the suite's are named; reward weights, the action map and the suite's
    own fields (scenario, episode length) are not."""
    from netcapture_env import NetCaptureConfig
    from train.rl import training_env_mismatch

    suite = NetCaptureConfig()
    trained = {
        "net_nodes": 6,
        "w_fuel": 1.0,
        "failure_penalty": 3.0,
        "action_map": "linear",
        "action_limit": 1000,
        "scenario": "paper-a",
        "max_episode_steps": 40,
        "drag_target_offset": [0.0, 0.0, -0.32],  # YAML gives a list: the same as the tuple
        "thread_solver": "direct",
    }
    assert training_env_mismatch(trained, suite) == ["net_nodes=6 (the suite: 16)"]
    assert training_env_mismatch(trained, NetCaptureConfig(net_nodes=6)) == []
    assert training_env_mismatch({"drag_target_offset": [0, 0, -0.3]}, suite) == [
        "drag_target_offset=[0, 0, -0.3] (the suite: (0.0, 0.0, -0.32))"
    ]
    # A field the run left at its default, which the suite sets otherwise, is named too (not
    # the paper suites' one-shape library, which is theirs by design).
    soft = NetCaptureConfig.paper("paper-a", youngs_modulus=3.6e9)
    assert training_env_mismatch({"w_drag": 0.0}, soft) == [
        "youngs_modulus=180000000000.0, the default (the suite: 3600000000.0)"
    ]
    assert training_env_mismatch({}, NetCaptureConfig.paper("paper-a")) == []


def test_evaluate_runs_the_papers_scenarios_for_the_papers_run_lengths() -> None:
    # As `netcapture paper` runs them (20 / 22.5 / 22.5 / 20 s, 50 ms a step), not the env's
    # registered 12 s; a length given with --env holds for every suite, and another control
    # period keeps the run length.
    from train.paper import PAPER
    from train.rl import _paper_suite_kwargs, batched_env

    for name, steps in (("paper-a", 400), ("paper-b", 450), ("paper-c", 450), ("paper-d", 400)):
        assert _paper_suite_kwargs(name, {}) == {"scenario": name, "max_episode_steps": steps}
        assert steps * 0.05 == pytest.approx(PAPER[name]["duration_s"])
    assert _paper_suite_kwargs("paper-b", {"control_period": 0.1})["max_episode_steps"] == 225
    for own in ({"max_episode_steps": 40}, {"max_time": 5.0}):
        assert _paper_suite_kwargs("paper-a", own) == {"scenario": "paper-a"}
    vec = batched_env("NetCapture-v0", 1, 1, _paper_suite_kwargs("paper-c", {}))
    assert vec.config.episode_steps == 450
    vec.close()


def test_a_model_of_the_dict_observation_trains_and_evaluates(tmp_path: Path) -> None:
    """``env.obs_mode=dict`` with SB3's MultiInputPolicy: ``evaluate`` runs the model on the dict
    observation it was trained on (it read the flat layout's slices and failed)."""
    from train.rl import evaluate_command, train_command

    items = [
        "total_timesteps=16", "n_envs=2", "checkpoint_every=16", "env.max_episode_steps=4",
        "env.obs_mode=dict", "hyperparams.policy=MultiInputPolicy", "hyperparams.n_steps=8",
        "hyperparams.batch_size=16", "hyperparams.n_epochs=1",
    ]  # fmt: skip
    runs = tmp_path / "runs"
    assert train_command("ppo", runs=runs, exp=None, seed=0, overrides=items, resume=None) == 0
    (run,) = runs.iterdir()
    out = tmp_path / "ev"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the suite's env is the model's own: no mismatch warning
        evaluate_command(
            [str(run), "smc"], episodes=1, seed=0, out=out, as_json=True, plots=False,
            env_kwargs={"max_episode_steps": 4}, progress=False,
        )  # fmt: skip
    report = json.loads((out / "evaluation.json").read_text())
    rows, smc = report["episodes"][run.name], report["episodes"]["smc"]
    assert len(rows) == 5 and all(np.isfinite(e["residual_spin_rad_s"]) for e in rows)
    # The same episodes' starts: the initial spins agree between the two observation layouts.
    assert [e["initial_spin_rad_s"] for e in rows] == pytest.approx(
        [e["initial_spin_rad_s"] for e in smc], rel=1e-6
    )


@pytest.mark.parametrize("algo", ["ppo", pytest.param("sac", marks=pytest.mark.slow)])
def test_seeded_training_is_deterministic_and_workers_change_nothing(
    tmp_path: Path, algo: str
) -> None:
    """The same ``--seed`` trains the same weights bit for bit, also with the batch split over
    two processes (``workers=2``: the README lets ``workers`` change on ``--resume`` because the
    episodes are the same); another seed trains others, so the comparison can fail. PPO's
    update and SAC's random warm-up actions and replay sampling both go through the seed (SAC's
    form is in the slow set: 14 s against PPO's 12)."""
    import torch
    from stable_baselines3 import PPO, SAC

    from train.rl import train_command

    small = {
        "ppo": ["hyperparams.n_steps=16", "hyperparams.batch_size=32", "hyperparams.n_epochs=2"],
        "sac": [
            "hyperparams.batch_size=16", "hyperparams.buffer_size=200",
            "hyperparams.learning_starts=8",
        ],
    }[algo]  # fmt: skip
    items = [
        "total_timesteps=64", "n_envs=2", "checkpoint_every=64", "env.max_episode_steps=10",
        "env.net_nodes=6", *small,
    ]  # fmt: skip

    def weights(name: str, seed: int, *extra: str) -> dict[str, torch.Tensor]:
        runs = tmp_path / name
        assert train_command(
            algo, runs=runs, exp=None, seed=seed, overrides=[*items, *extra], resume=None,
            progress=False,
        ) == 0  # fmt: skip
        (run,) = runs.iterdir()
        model = {"ppo": PPO, "sac": SAC}[algo].load(str(run / "model.zip"), device="cpu")
        assert model.num_timesteps == 64
        return dict(model.policy.state_dict())

    def same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
        return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)

    first = weights("a", 5)
    assert same(first, weights("b", 5))
    assert same(first, weights("w", 5, "workers=2"))
    assert not same(first, weights("c", 6))


def test_train_says_why_it_stops_past_total_timesteps(tmp_path: Path, capsys) -> None:
    """SB3's PPO checks ``total_timesteps`` only between rollouts of ``n_steps x n_envs``: 40
    asked with rollouts of 2 x 16 = 32 ends at 64, and the closing line says why."""
    from stable_baselines3 import PPO

    from train.rl import train_command

    items = [
        "total_timesteps=40", "n_envs=2", "checkpoint_every=64", "env.max_episode_steps=10",
        "env.net_nodes=6", "hyperparams.n_steps=16", "hyperparams.batch_size=32",
        "hyperparams.n_epochs=1",
    ]  # fmt: skip
    code = train_command(
        "ppo", runs=tmp_path, exp=None, seed=0, overrides=items, resume=None, progress=False
    )
    assert code == 0
    (run,) = tmp_path.iterdir()
    assert PPO.load(str(run / "model.zip"), device="cpu").num_timesteps == 64
    err = capsys.readouterr().err
    assert "done at 64 steps (total_timesteps 40: PPO collects n_steps x n_envs = 32 steps" in err


def test_learning_curve_of_one_rollout_draws_its_point(tmp_path: Path) -> None:
    """``learning_curve`` reads a run's TensorBoard events into its CSV and plot. A run of one
    rollout has one point per tag, which a bare line did not draw: each panel shows a marker,
    and the success rate keeps its [0, 1] axis."""
    from torch.utils.tensorboard import SummaryWriter

    from train.rl import CURVE_TAGS, _curve_figure, learning_curve

    run = tmp_path / "NetCapture-v0__ppo__0__1"
    writer = SummaryWriter(str(run / "tb_0"))
    # float32 in the events: values that it holds exactly
    values = {"rollout/ep_rew_mean": -63.0, "env/success": 0.0, "env/envelopment": 0.5}
    for tag, value in values.items():
        writer.add_scalar(tag, value, 4096)
    writer.close()
    assert learning_curve(run) == ["learning_curve.csv", "learning_curve.png"]
    rows = (run / "learning_curve.csv").read_text().splitlines()
    assert rows[0] == "tag,step,value"
    assert sorted(rows[1:]) == sorted(f"{t},4096,{v}" for t, v in values.items())
    assert (run / "learning_curve.png").stat().st_size > 0
    tags = [(t, label) for t, label in CURVE_TAGS if t in values]
    fig = _curve_figure({t: [(4096, v)] for t, v in values.items()}, tags, run.name)
    for ax, (tag, _) in zip(fig.axes, tags, strict=True):
        (line,) = ax.get_lines()
        assert line.get_marker() == "o", tag
        if tag == "env/success":
            assert ax.get_ylim() == (-0.03, 1.03)
