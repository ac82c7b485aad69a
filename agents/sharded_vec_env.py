"""One batch of NetCapture-v0 envs split over worker processes, as one SB3 ``VecEnv``.

``ShardedVecEnv(num_envs, workers)`` is ``agents.SB3NetCaptureVecEnv`` over
``netcapture_env.ShardedNetCaptureVectorEnv``: the batched env's envs held by ``workers``
processes (about ``num_envs / workers`` each), so that a machine's cores step them together,
with SB3's contract (``terminal_observation``, ``TimeLimit.truncated``, same-step resets)
applied here. The episodes are those of one process, bit for bit (``netcapture_env.sharded``
says why; ``tests/test_sharded_vec_env.py`` checks it step by step). ``netcapture train --set
workers=W`` trains on it.

Requires stable-baselines3 (the ``train`` extra); the workers do not import it (nor torch).
"""

from __future__ import annotations

from typing import Any

from agents.sb3_vec_env import SB3NetCaptureVecEnv

__all__ = ["ShardedVecEnv"]


class ShardedVecEnv(SB3NetCaptureVecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` NetCapture-v0 envs in ``workers`` processes.

    Args:
        num_envs: envs in all, >= 1.
        workers: processes, in [1, num_envs] (``netcapture_env.sharded.shard_sizes``).
        env_kwargs: NetCapture-v0 keyword arguments (``netcapture_env.NetCaptureConfig``
            fields), checked here before any process starts.
        start_method: multiprocessing start method (None: ``forkserver`` where available).

    ``get_attr`` / ``set_attr`` / ``env_method`` act on the sharded vector env in this process
    (its ``config``, ``sizes``, ...), the answer repeated for every index; ``set_attr`` and
    ``env_method`` take every index or none (``SB3NetCaptureVecEnv``).
    """

    def __init__(
        self,
        num_envs: int,
        workers: int,
        *,
        env_kwargs: dict[str, Any] | None = None,
        start_method: str | None = None,
    ) -> None:
        from netcapture_env.sharded import ShardedNetCaptureVectorEnv

        venv = ShardedNetCaptureVectorEnv(
            num_envs, workers, start_method=start_method, **dict(env_kwargs or {})
        )
        super().__init__(venv)

    @property
    def sizes(self) -> list[int]:
        """Envs per worker (``netcapture_env.sharded.shard_sizes``)."""
        return list(self.venv.sizes)
