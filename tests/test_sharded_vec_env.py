"""agents.ShardedVecEnv: one batch over worker processes equals the batch in one process.

The claim it makes is exact: a simulation's step does not depend on the rest of its batch, and
each env draws its episodes from its own generator, so splitting the batch changes nothing, bit
for bit. These tests hold it to that against ``agents.SB3NetCaptureVecEnv`` over one
``NetCaptureVectorEnv``, through episode ends (truncations every 3 steps, and whatever random
actions end), and check its errors: bad arguments before any process starts, a bad action
before any worker steps, a worker's exception raised here with the env still usable.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents import SB3NetCaptureVecEnv, ShardedVecEnv
from agents.sharded_vec_env import shard_sizes
from netcapture_env import NetCaptureVectorEnv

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
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where, strict=True)
    else:
        assert a == b or (a != a and b != b), f"{where}: {a!r} != {b!r}"


def test_shard_sizes_cover_the_batch() -> None:
    assert shard_sizes(5, 2) == [3, 2]
    assert shard_sizes(64, 3) == [22, 21, 21]
    assert shard_sizes(4, 4) == [1, 1, 1, 1]


def test_sharded_equals_one_process_bit_for_bit() -> None:
    """5 envs over 3 workers (2, 2 and 1 envs) against one process, through episode ends, a
    rejected action and a worker's exception."""
    ref = SB3NetCaptureVecEnv(NetCaptureVectorEnv(num_envs=N, **KW))
    env = ShardedVecEnv(N, 3, env_kwargs=KW)
    try:
        assert env.sizes == [2, 2, 1]
        assert env.observation_space == ref.observation_space
        assert env.action_space == ref.action_space
        ref.seed(11)
        env.seed(11)
        _same(env.reset(), ref.reset(), "reset obs")
        _same(env.reset_infos, ref.reset_infos, "reset infos")
        rng = np.random.default_rng(0)
        ends = 0
        for k in range(7):
            if k == 4:
                bad = np.zeros((N, 12))
                bad[N - 1, 0] = np.nan  # in the last shard only: the others must not step either
                with pytest.raises(ValueError, match="finite"):
                    env.step(bad)
                with pytest.raises(ValueError, match=r"shape \(5, 12\)"):
                    env.step(np.zeros((N, 11)))
                with pytest.raises(AttributeError, match="no_such_method"):
                    env.env_method("no_such_method")
            a = rng.uniform(-3.0, 3.0, size=(N, 12))
            got, want = env.step(a), ref.step(a)
            _same(list(got), list(want), f"step {k}")
            _same(env.reset_infos, ref.reset_infos, f"step {k} reset infos")
            ends += int(np.sum(want[2]))
        assert ends >= N * 2  # every env truncated at steps 3 and 6, at least
        # Attributes route to the shard that holds each index.
        assert env.get_attr("num_envs") == [2, 2, 2, 2, 1]
        assert env.get_attr("num_envs", indices=[N - 1]) == [1]
        assert env.env_is_wrapped(object) == [False] * N
        # The workers run without torch (the parent has it: SB3's VecEnv base class).
        for proc in env._procs:
            maps = Path(f"/proc/{proc.pid}/maps")
            if maps.exists():
                assert "libtorch" not in maps.read_text(), f"worker {proc.pid} loaded torch"
    finally:
        env.close()
        ref.close()
    assert all(not p.is_alive() for p in env._procs)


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
        assert isinstance(two, VecMonitor) and isinstance(two.venv, ShardedVecEnv)
        assert two.venv.sizes == [2, 1]
        # Under VecMonitor, whose episode info holds wall times: the envs it wraps compared.
        inner_two, inner_one = two.venv, one.venv
        _same(inner_two.reset(), inner_one.reset(), "reset")
        a = np.full((3, 12), 0.25)
        for k in range(4):
            _same(list(inner_two.step(a)), list(inner_one.step(a)), f"step {k}")
    finally:
        two.close()
        one.close()
