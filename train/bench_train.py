"""Training throughput: SB3 PPO on the batched env against SB3's SubprocVecEnv of single envs.

``python -m train.bench_train [--n-envs 16] [--steps 4096]`` trains PPO (the shipped
``train/configs/ppo.yaml`` hyperparameters, ``n_steps`` cut to fit ``--steps``) for the same number
of env steps on

* ``batched``: ``agents.SB3NetCaptureVecEnv`` over one ``NetCaptureVectorEnv`` (all envs in one
  numpy step, in process), what ``netcapture train`` uses;
* ``sharded``: ``agents.ShardedVecEnv``, the same batch split over ``--workers`` processes
  (``netcapture train --set workers=W``; the same episodes, bit for bit, on W cores);
* ``subproc``: ``stable_baselines3.common.vec_env.SubprocVecEnv`` of ``n_envs`` single
  ``gym.make("NetCapture-v0")`` envs, one process each,

and prints training steps per second (env steps, PPO updates included) with the machine and the
command. Compare the two within one run: absolute rates vary with the machine and its load.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

__all__ = ["KINDS", "main"]

KINDS = ("batched", "sharded", "subproc")
"""The VecEnvs compared (see the module docstring)."""


def _single() -> Any:
    import gymnasium as gym

    import netcapture_env  # noqa: F401

    return gym.make("NetCapture-v0")


def _measure(kind: str, n_envs: int, steps: int, seed: int, workers: int) -> float:
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import SubprocVecEnv

    import netcapture_env  # noqa: F401
    from agents import SB3NetCaptureVecEnv, ShardedVecEnv
    from train.rl import load_config

    cfg = load_config("ppo")
    hp = dict(cfg["hyperparams"])
    policy = hp.pop("policy")
    hp["n_steps"] = max(8, min(int(hp["n_steps"]), steps // n_envs))
    hp["batch_size"] = min(int(hp["batch_size"]), hp["n_steps"] * n_envs)
    if kind == "batched":
        venv: Any = SB3NetCaptureVecEnv(
            gym.make_vec("NetCapture-v0", num_envs=n_envs, vectorization_mode="vector_entry_point")
        )
    elif kind == "sharded":
        venv = ShardedVecEnv(n_envs, workers)
    else:
        venv = SubprocVecEnv([_single for _ in range(n_envs)])
    venv.seed(seed)
    model = PPO(policy, venv, seed=seed, device="cpu", **hp)
    venv.reset()  # builds each process's model (debris SDFs) outside the timed part
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - t0
    venv.close()
    return model.num_timesteps / wall


def main(argv: list[str] | None = None) -> int:
    from physics.bench import command_line, machine_info

    p = argparse.ArgumentParser(
        prog="python -m train.bench_train",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--n-envs", type=int, default=16, help="envs in both (default 16)")
    p.add_argument("--steps", type=int, default=4096, help="env steps per measurement")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--kinds", nargs="+", choices=list(KINDS), default=["batched", "sharded", "subproc"]
    )
    p.add_argument(
        "--workers", type=int, default=2, help="processes of the sharded kind (default 2)"
    )
    args = p.parse_args(argv)
    if args.n_envs < 1 or args.steps < args.n_envs:
        raise SystemExit("bench_train: --n-envs must be >= 1 and --steps >= --n-envs")
    if not 1 <= args.workers <= args.n_envs:
        raise SystemExit("bench_train: --workers must be in [1, --n-envs]")
    from train.rl import SEED_MAX

    if not 0 <= args.seed <= SEED_MAX:  # SB3 seeds numpy's legacy generator with it
        raise SystemExit(f"bench_train: --seed must be in [0, {SEED_MAX}], got {args.seed}")
    print(f"machine: {machine_info()}")
    print(f"command: {command_line()}")
    rates = {}
    for kind in args.kinds:
        rates[kind] = _measure(kind, args.n_envs, args.steps, args.seed, args.workers)
        label = f"{kind} ({args.workers} workers)" if kind == "sharded" else kind
        print(f"{label:20s} n_envs={args.n_envs} steps={args.steps}: {rates[kind]:.1f} steps/s")
    for other in ("sharded", "subproc"):
        if "batched" in rates and other in rates:
            print(f"{other} / batched: {rates[other] / rates['batched']:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
