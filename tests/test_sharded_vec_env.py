"""One batch over worker processes equals the batch in one process, bit for bit.

``netcapture_env.ShardedNetCaptureVectorEnv`` against ``NetCaptureVectorEnv`` (the raw vector
infos included: ``final_obs``, ``final_info``, reset infos) and ``agents.ShardedVecEnv`` against
``agents.SB3NetCaptureVecEnv``, through episode ends (truncations every 3 steps, and whatever
random actions end). The claim is exact: a simulation's step does not depend on the rest of its
batch, and each env draws its episodes from its own generator. Also its errors: bad arguments
before any process starts, a bad action before any worker steps, the env usable after them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents import SB3NetCaptureVecEnv, ShardedVecEnv
from netcapture_env import NetCaptureVectorEnv, ShardedNetCaptureVectorEnv
from netcapture_env.sharded import shard_sizes

# A small net (6 x 6 nodes, 60 threads), two debris shapes (each worker builds its own library)
# and 3-step episodes: several episode ends in a few steps.
KW: dict[str, Any] = {"net_nodes": 6, "max_episode_steps": 3, "n_shapes": 2}
N = 5


def _same(a: Any, b: Any, where: str) -> None:
    """Equal, bit for bit (arrays exactly, NaN where NaN), through dicts and lists."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), f"{where}: keys {a.keys()} {b.keys()}"
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert isinstance(b, np.ndarray) and b.dtype == object and a.shape == b.shape, where
        for i, (x, y) in enumerate(zip(a.ravel(), b.ravel(), strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where, strict=True)
    else:
        assert a == b or (a != a and b != b), f"{where}: {a!r} != {b!r}"


def test_shard_sizes_cover_the_batch() -> None:
    assert shard_sizes(5, 2) == [3, 2]
    assert shard_sizes(64, 3) == [22, 21, 21]
    assert shard_sizes(4, 4) == [1, 1, 1, 1]


def _no_torch(procs: list[Any]) -> None:
    """The workers run without torch (this process has it: SB3 imports it)."""
    for proc in procs:
        maps = Path(f"/proc/{proc.pid}/maps")
        if maps.exists():
            assert "libtorch" not in maps.read_text(), f"worker {proc.pid} loaded torch"


def test_gymnasium_vector_env_equals_one_process_bit_for_bit() -> None:
    """5 envs over 3 workers (2, 2 and 1 envs) against one process: observations, rewards,
    flags and the raw vector infos, through episode ends, a masked reset and a rejected action."""
    ref = NetCaptureVectorEnv(num_envs=N, **KW)
    env = ShardedNetCaptureVectorEnv(num_envs=N, workers=3, **KW)
    try:
        assert env.sizes == [2, 2, 1]
        assert env.observation_space == ref.observation_space
        assert env.action_space == ref.action_space
        assert env.metadata == ref.metadata and env.config == ref.config
        # A partial first reset is refused before any worker resets.
        for venv in (env, ref):
            with pytest.raises(ValueError, match="first reset"):
                venv.reset(seed=11, options={"reset_mask": np.array([1, 1, 0, 0, 0], bool)})
        _same(list(env.reset(seed=11)), list(ref.reset(seed=11)), "reset")
        rng = np.random.default_rng(0)
        ends = 0
        for k in range(7):
            if k == 4:
                bad = np.zeros((N, 12))
                bad[N - 1, 0] = np.nan  # in the last worker only: the others must not step either
                with pytest.raises(ValueError, match="finite"):
                    env.step(bad)
                with pytest.raises(ValueError, match=r"shape \(5, 12\)"):
                    env.step(np.zeros((N, 11)))
                mask = np.array([False, True, False, False, True])
                opts = {"reset_mask": mask}
                _same(list(env.reset(options=opts)), list(ref.reset(options=opts)), "masked")
            a = rng.uniform(-3.0, 3.0, size=(N, 12))
            got, want = env.step(a), ref.step(a)
            _same(list(got), list(want), f"step {k}")
            ends += int(np.sum(want[2] | want[3]))
        assert ends >= N * 2  # every env truncated at least twice
        _no_torch(env._procs)
    finally:
        env.close()
        ref.close()
    assert all(not p.is_alive() for p in env._procs)


@pytest.mark.parametrize("mode", ["NextStep", "Disabled"])
def test_the_other_autoreset_modes_equal_one_process_bit_for_bit(mode: str) -> None:
    """NEXT_STEP's resets happen in the workers, one call after an episode ends; DISABLED's
    refusal to step an ended env comes before any worker steps."""
    ref = NetCaptureVectorEnv(num_envs=N, autoreset_mode=mode, **KW)
    env = ShardedNetCaptureVectorEnv(num_envs=N, workers=2, autoreset_mode=mode, **KW)
    try:
        assert env.metadata == ref.metadata and env.autoreset_mode is ref.autoreset_mode
        _same(list(env.reset(seed=11)), list(ref.reset(seed=11)), "reset")
        rng = np.random.default_rng(0)
        ends = 0
        for k in range(8):
            a = rng.uniform(-3.0, 3.0, size=(N, 12))
            if mode == "Disabled" and ref._ended.any():
                for venv in (env, ref):
                    with pytest.raises(RuntimeError, match="reset them first"):
                        venv.step(a)
                opts = {"reset_mask": ref._ended.copy()}
                _same(list(env.reset(options=opts)), list(ref.reset(options=opts)), "masked")
            got, want = env.step(a), ref.step(a)
            _same(list(got), list(want), f"step {k}")
            ends += int(np.sum(want[2] | want[3]))
        assert ends >= N
    finally:
        env.close()
        ref.close()


def test_sb3_vecenv_equals_one_process_bit_for_bit() -> None:
    ref = SB3NetCaptureVecEnv(NetCaptureVectorEnv(num_envs=N, **KW))
    env = ShardedVecEnv(N, 2, env_kwargs=KW)
    try:
        assert env.sizes == [3, 2]
        ref.seed(11)
        env.seed(11)
        _same(env.reset(), ref.reset(), "reset obs")
        _same(env.reset_infos, ref.reset_infos, "reset infos")
        rng = np.random.default_rng(1)
        for k in range(7):
            a = rng.uniform(-3.0, 3.0, size=(N, 12))
            _same(list(env.step(a)), list(ref.step(a)), f"step {k}")
            _same(env.reset_infos, ref.reset_infos, f"step {k} reset infos")
        assert env.get_attr("sizes") == [[3, 2]] * N
    finally:
        env.close()
        ref.close()


def test_bad_arguments_fail_before_any_worker_starts() -> None:
    for workers in (0, True, N + 1):
        with pytest.raises(ValueError, match="workers"):
            ShardedVecEnv(N, workers)
    with pytest.raises(ValueError, match="num_envs"):
        ShardedVecEnv(0, 1)
    with pytest.raises(ValueError, match="net_nodes"):
        ShardedVecEnv(N, 2, env_kwargs={"net_nodes": 1})
    with pytest.raises(ValueError, match="start_method"):
        ShardedVecEnv(N, 2, env_kwargs=KW, start_method="teleport")


@pytest.mark.parametrize("sharded", [False, True], ids=["one-process", "sharded"])
def test_a_closed_vector_env_refuses_to_go_on(sharded: bool) -> None:
    """Gymnasium's ClosedEnvironmentError, as its AsyncVectorEnv raises, from both forms alike:
    the one-process env stepped on after close() (and its renderer was gone), the sharded one
    raised a RuntimeError. close() twice is fine."""
    from gymnasium.error import ClosedEnvironmentError

    kw = {**KW, "render_mode": "rgb_array"}
    env = (
        ShardedNetCaptureVectorEnv(num_envs=2, workers=2, **kw)
        if sharded
        else NetCaptureVectorEnv(num_envs=2, **kw)
    )
    env.reset(seed=0)
    env.step(np.zeros((2, 12), dtype=np.float32))
    env.close()
    name = type(env).__name__
    for call, run in (
        ("step", lambda: env.step(np.zeros((2, 12), dtype=np.float32))),
        ("reset", lambda: env.reset(seed=0)),
        ("render", env.render),
    ):
        with pytest.raises(ClosedEnvironmentError, match=rf"{name}: {call}\(\) after close\(\)"):
            run()
    env.close()


def test_ppo_trains_on_the_sharded_env() -> None:
    from stable_baselines3 import PPO

    env = ShardedVecEnv(4, 2, env_kwargs={**KW, "max_episode_steps": 4})
    try:
        env.seed(0)
        model = PPO("MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu")
        model.learn(total_timesteps=32)
        assert model.num_timesteps == 32
    finally:
        env.close()


def test_training_config_workers() -> None:
    """``netcapture train --set workers=W``: checked against n_envs, and the run's env is the
    sharded one, seeded as the in-process one is."""
    from stable_baselines3.common.vec_env import VecMonitor

    from train.rl import load_config, make_vec_env

    assert load_config("ppo")["workers"] == 1
    for bad in ("workers=0", "workers=17", "workers=true", "workers=1.5"):
        with pytest.raises(ValueError, match="workers"):
            load_config("ppo", [bad])
    sets = ["n_envs=3", "env.net_nodes=6", "env.n_shapes=2", "env.max_episode_steps=3"]
    one = make_vec_env(load_config("ppo", sets), seed=5)
    two = make_vec_env(load_config("ppo", [*sets, "workers=2"]), seed=5)
    try:
        assert isinstance(two, VecMonitor)
        sharded = two.venv.venv
        assert isinstance(sharded, ShardedNetCaptureVectorEnv) and sharded.sizes == [2, 1]
        assert sharded.config == one.venv.venv.config  # the registered time limit included
        # Under VecMonitor, whose episode info holds wall times: the envs it wraps compared.
        inner_two, inner_one = two.venv, one.venv
        _same(inner_two.reset(), inner_one.reset(), "reset")
        a = np.full((3, 12), 0.25)
        for k in range(4):
            _same(list(inner_two.step(a)), list(inner_one.step(a)), f"step {k}")
    finally:
        two.close()
        one.close()


def test_a_script_without_a_main_guard_is_told_to_add_one(tmp_path: Path) -> None:
    """The README's snippet run as a script: with ``forkserver`` (or ``spawn``) each worker
    imports the main module, so a script that makes the env at its top level makes it again in
    every worker, which Python refuses. The error names the cause and the fix; the same script
    under ``if __name__ == "__main__":`` runs."""
    import subprocess
    import sys

    body = (
        "import netcapture_env\n"
        "venv = netcapture_env.ShardedNetCaptureVectorEnv(num_envs=2, workers=2, net_nodes=6, "
        "n_shapes=1)\n"
        "print(venv.reset(seed=0)[0].shape)\n"
        "venv.close()\n"
    )
    bare = tmp_path / "bare.py"
    bare.write_text(body)
    r = subprocess.run([sys.executable, str(bare)], capture_output=True, text=True, timeout=120)
    assert r.returncode != 0
    assert "ended unexpectedly" in r.stderr
    assert "make the env under 'if __name__ == \"__main__\":'" in r.stderr
    guarded = tmp_path / "guarded.py"
    indented = "".join(f"    {line}\n" for line in body.splitlines()[1:])
    guarded.write_text(f"import netcapture_env\nif __name__ == '__main__':\n{indented}")
    r = subprocess.run([sys.executable, str(guarded)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "(2, 120)" in r.stdout


def test_a_step_outside_the_measured_range_is_warned_of_once(tmp_path: Path) -> None:
    """``substeps=1`` takes 50 ms steps (``physics.untested_step``): the sharded env warns in
    this process, as the one-process env does, and its workers, which build the same config,
    do not repeat it (their stderr is this process's: a script run shows what a user sees)."""
    import subprocess
    import sys

    script = tmp_path / "coarse.py"
    script.write_text(
        "import netcapture_env\n"
        "if __name__ == '__main__':\n"
        "    venv = netcapture_env.ShardedNetCaptureVectorEnv(num_envs=2, workers=2, "
        "net_nodes=6, n_shapes=1, substeps=1)\n"
        "    venv.reset(seed=0)\n"
        "    venv.close()\n"
        "    netcapture_env.NetCaptureVectorEnv(num_envs=2, net_nodes=6, n_shapes=1).close()\n"
    )
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("dt: 0.05 s is above physics.DEFAULT_DT") == 1, r.stderr
    assert "UntestedStepWarning" in r.stderr
