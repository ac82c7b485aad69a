"""One batch of NetCapture-v0 envs split over worker processes, as one SB3 ``VecEnv``.

``ShardedVecEnv(num_envs, workers=W)`` holds W processes, each with one batched
``NetCapture-v0`` env (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``) of
about ``num_envs / W`` envs, and steps them together: each step sends every worker its slice of
the actions and concatenates what they return. Why: the batched env steps its whole batch in
one process, on one core (numpy's small-array work and LAPACK's banded solves do not thread), so
on a machine with more cores it leaves them idle. Sharding is not a faster solver: every env does
the same work as in one process, on more cores at once.

The result does not depend on the sharding, bit for bit: a simulation's step does not depend on
the rest of its batch (``tests/test_physics_batch.py``), each env draws its episodes from its own
generator (``NetCaptureVectorEnv``: env i seeded with seed + i), and the workers apply the same
SB3 contract (``agents.vec_contract.VecContract``: ``terminal_observation``,
``TimeLimit.truncated``, same-step resets) as ``agents.SB3NetCaptureVecEnv`` does in process.
``tests/test_sharded_vec_env.py`` checks it against the in-process env step by step.

A worker's own code (``agents.vec_contract.serve``) imports gymnasium, numpy and
``netcapture_env`` only, not torch or SB3. (With ``forkserver`` or ``spawn`` a worker also
imports the main module, as every multiprocessing child does, so a main script that imports
torch at its top loads it there too; ``netcapture train``'s does not.) Each worker builds its
own debris library when it first resets (a second or two). Actions are checked in this process
before any worker steps, so a bad action changes nothing; an exception in a worker is raised
here with the worker named (one inside a worker's step, which a checked action does not cause,
leaves the shards a step apart: close the env).

Requires stable-baselines3 (the ``train`` extra), for the ``VecEnv`` base class.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Sequence
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
    tile_images,
)

# The workers' loop lives in a module without SB3, so that a worker never imports torch.
from agents.vec_contract import serve

__all__ = ["ShardedVecEnv", "shard_sizes"]


def shard_sizes(num_envs: int, workers: int) -> list[int]:
    """Envs per worker: as even as possible, the first workers taking one more."""
    base, extra = divmod(num_envs, workers)
    return [base + (k < extra) for k in range(workers)]


class ShardedVecEnv(VecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` NetCapture-v0 envs in ``workers`` processes.

    Args:
        num_envs: envs in all, >= 1.
        workers: processes, 1 <= workers <= num_envs; worker k holds ``shard_sizes(...)[k]``
            consecutive envs (env i of the whole is env i - offset_k of worker k).
        env_id: the registered env, ``NetCapture-v0``.
        env_kwargs: its keyword arguments (``netcapture_env.NetCaptureConfig`` fields), the same
            for every worker; checked here first (a 1-env instance is built, not reset).
        start_method: multiprocessing start method; None: ``forkserver`` where available, else
            ``spawn`` (as SB3's ``SubprocVecEnv``: forking a process that has started torch's
            threads can deadlock).

    ``get_attr`` / ``set_attr`` / ``env_method`` act on the batched env of each worker that holds
    one of ``indices`` (there are no sub-env objects), and the answer is repeated for each of its
    indices: ``set_attr`` changes the whole shard.
    """

    def __init__(
        self,
        num_envs: int,
        workers: int,
        *,
        env_id: str = "NetCapture-v0",
        env_kwargs: dict[str, Any] | None = None,
        start_method: str | None = None,
    ) -> None:
        import gymnasium as gym

        import netcapture_env  # noqa: F401  (registers NetCapture-v0)

        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs: must be an integer >= 1, got {num_envs!r}")
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers:
            raise ValueError(f"workers: must be an integer >= 1, got {workers!r}")
        if workers > num_envs:
            raise ValueError(f"workers: must be at most num_envs = {num_envs}, got {workers}")
        kwargs = dict(env_kwargs or {})
        # The spaces, and the kwargs checked, before any process starts.
        probe = gym.make_vec(env_id, num_envs=1, vectorization_mode="vector_entry_point", **kwargs)
        obs_space, act_space = probe.single_observation_space, probe.single_action_space
        probe.close()
        methods = mp.get_all_start_methods()
        if start_method is None:
            start_method = "forkserver" if "forkserver" in methods else "spawn"
        elif start_method not in methods:
            raise ValueError(f"start_method: must be one of {methods}, got {start_method!r}")
        ctx: Any = mp.get_context(start_method)
        self.sizes = shard_sizes(num_envs, workers)
        self._bounds = np.cumsum([0, *self.sizes])
        self._remotes: list[Connection] = []
        self._procs: list[Any] = []
        self._closed = False
        self._waiting = False
        for size in self.sizes:
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=serve, args=(child, env_id, size, kwargs), daemon=True)
            proc.start()
            child.close()
            self._remotes.append(parent)
            self._procs.append(proc)
        try:
            for k in range(workers):
                self._recv(k)
        except BaseException:
            self.close()
            raise
        super().__init__(num_envs, obs_space, act_space)

    # --- plumbing ------------------------------------------------------------------------------
    def _recv(self, k: int) -> Any:
        try:
            status, data = self._remotes[k].recv()
        except EOFError:
            raise RuntimeError(
                f"ShardedVecEnv: worker {k} (pid {self._procs[k].pid}) ended unexpectedly "
                f"(exit code {self._procs[k].exitcode})"
            ) from None
        if status == "error":
            raise data from RuntimeError(
                f"in ShardedVecEnv worker {k}:\n{getattr(data, 'worker_traceback', '')}"
            )
        return data

    def _call(self, shards: Sequence[int], cmd: str, data: Sequence[Any]) -> list[Any]:
        """Send ``(cmd, data[j])`` to each worker ``shards[j]``, then collect their answers
        (every answer is read, so an error in one leaves no other answer unread)."""
        for k, d in zip(shards, data, strict=True):
            self._remotes[k].send((cmd, d))
        out: list[Any] = []
        error: BaseException | None = None
        for k in shards:
            try:
                out.append(self._recv(k))
            except BaseException as e:
                error = error or e
                out.append(None)
        if error is not None:
            raise error
        return out

    def _shard_of(self, indices: VecEnvIndices) -> dict[int, list[int]]:
        """The workers that hold ``indices``, each with those indices."""
        out: dict[int, list[int]] = {}
        for i in self._get_indices(indices):
            if not 0 <= i < self.num_envs:
                raise IndexError(f"indices: {i} is out of range for {self.num_envs} envs")
            k = int(np.searchsorted(self._bounds, i, side="right")) - 1
            out.setdefault(k, []).append(i)
        return out

    @staticmethod
    def _concat(parts: list[Any]) -> Any:
        if isinstance(parts[0], dict):
            return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}
        return np.concatenate(parts)

    # --- core ----------------------------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        seeds = list(self._seeds)
        lo, hi = self._bounds[:-1], self._bounds[1:]
        data = []
        for a, b in zip(lo, hi, strict=True):
            opts = self._options[a] if self._options and self._options[a] else None
            data.append((seeds[a:b], opts))
        answers = self._call(range(len(self.sizes)), "reset", data)
        self.reset_infos = [info for _, infos in answers for info in infos]
        self._reset_seeds()
        self._reset_options()
        return self._concat([obs for obs, _ in answers])

    def step_async(self, actions: np.ndarray) -> None:
        from netcapture_env.core import validate_actions

        if self._waiting:
            raise RuntimeError("step_async: the last step_async has not been waited for")
        a = validate_actions(actions, self.num_envs)  # before any worker steps
        for k, (lo, hi) in enumerate(zip(self._bounds[:-1], self._bounds[1:], strict=True)):
            self._remotes[k].send(("step", a[lo:hi]))
        self._waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        if not self._waiting:
            raise RuntimeError("step_wait: call step_async first")
        self._waiting = False
        answers: list[Any] = []
        error: BaseException | None = None
        for k in range(len(self.sizes)):
            try:
                answers.append(self._recv(k))
            except BaseException as e:
                error = error or e
        if error is not None:
            raise error
        obs = self._concat([a[0] for a in answers])
        rewards = np.concatenate([a[1] for a in answers])
        dones = np.concatenate([a[2] for a in answers])
        infos = [info for a in answers for info in a[3]]
        for k, a in enumerate(answers):
            for j, info in a[4].items():
                self.reset_infos[int(self._bounds[k]) + j] = info
        return obs, rewards, dones, infos

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._waiting:
            for k in range(len(self._remotes)):
                try:
                    self._remotes[k].recv()
                except (EOFError, OSError):
                    pass
        for remote in self._remotes:
            try:
                remote.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for remote in self._remotes:
            try:
                remote.recv()
            except (EOFError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
        for remote in self._remotes:
            remote.close()

    # --- attributes and methods ----------------------------------------------------------------
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        shards = self._shard_of(indices)
        values = self._call(list(shards), "get_attr", [attr_name] * len(shards))
        by_index = {i: v for v, idx in zip(values, shards.values(), strict=True) for i in idx}
        return [by_index[i] for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        shards = self._shard_of(indices)
        self._call(list(shards), "set_attr", [(attr_name, value)] * len(shards))

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        shards = self._shard_of(indices)
        call = (method_name, method_args, method_kwargs)
        values = self._call(list(shards), "env_method", [call] * len(shards))
        by_index = {i: v for v, idx in zip(values, shards.values(), strict=True) for i in idx}
        return [by_index[i] for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def _get_indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int | np.integer):
            return [int(indices)]
        return [int(i) for i in indices]

    # --- seeding and rendering -----------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next ``reset`` (seed + i for env i of the whole), as SB3 does."""
        if seed is None:
            seed = int(np.random.default_rng().integers(0, 2**31 - 1))
        self._seeds = [seed + i for i in range(self.num_envs)]
        return self._seeds

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self._call(range(len(self.sizes)), "render", [None] * len(self.sizes))
        out: list[np.ndarray | None] = []
        for size, f in zip(self.sizes, frames, strict=True):
            got = [] if f is None else list(f)
            out += got + [None] * (size - len(got))
        return out

    def render(self, mode: str | None = None) -> np.ndarray | None:
        images = [im for im in self.get_images() if im is not None]
        if not images:
            return None
        return tile_images(images) if len(images) > 1 else images[0]

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
