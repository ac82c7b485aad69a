"""SB3's VecEnv contract on a Gymnasium vector env, without Stable-Baselines3 (no torch).

``VecContract`` is what ``agents.SB3NetCaptureVecEnv`` does on each step and reset, as plain
functions of a ``gymnasium.vector.VectorEnv``, so that the workers of ``agents.ShardedVecEnv``
(processes that hold one batched env each) can apply it without importing SB3 or torch. Per
sub-env i, on ``dones[i]``: the returned observation is the first of the new episode,
``infos[i]["terminal_observation"]`` the last of the finished one and
``infos[i]["TimeLimit.truncated"] = truncated and not terminated``. Autoreset modes:

* SAME_STEP: the env already reset the finished sub-env; its last observation and info are in
  ``info["final_obs"]`` / ``info["final_info"]`` and move to SB3's ``terminal_observation``.
* NEXT_STEP and DISABLED: the finished sub-envs are reset here, in the same step, with
  ``reset(options={"reset_mask": dones})`` (gymnasium >= 1.1), so that the env never sees the
  wasted "reset step" of NEXT_STEP and SB3 gets the first observation of the next episode.
"""

from __future__ import annotations

import traceback
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

__all__ = ["VecContract", "serve", "unbatch_infos"]


def autoreset_mode(venv: Any) -> str:
    """The vector env's autoreset mode as its string value (``"NextStep"`` if it says none)."""
    mode = getattr(venv, "metadata", {}).get("autoreset_mode", None)
    if mode is None:
        mode = getattr(venv, "autoreset_mode", "NextStep")
    return str(getattr(mode, "value", mode))


def unbatch_infos(infos: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """Gymnasium's vector info (dict of arrays with ``_name`` masks) -> one dict per sub-env."""
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, val in infos.items():
        if key.startswith("_") and key[1:] in infos:
            continue
        mask = infos.get("_" + key)
        if isinstance(val, dict):
            sub = unbatch_infos(val, n)
            for i in range(n):
                if (mask is None or bool(mask[i])) and sub[i]:
                    out[i][key] = sub[i]
            continue
        for i in range(n):
            if mask is not None and not bool(mask[i]):
                continue
            try:
                out[i][key] = val[i]
            except (TypeError, IndexError, KeyError):
                out[i][key] = val
    return out


def _take(obs: Any, i: int) -> Any:
    if isinstance(obs, np.ndarray) and obs.dtype == object:
        item = obs[i]
        if isinstance(item, dict):
            return {k: np.array(v, copy=True) for k, v in item.items()}
        return np.array(item, copy=True)
    if isinstance(obs, dict):
        return {k: _take(v, i) for k, v in obs.items()}
    return np.array(obs[i], copy=True)


def _put(dst: Any, src: Any, mask: np.ndarray) -> Any:
    if isinstance(dst, dict):
        return {k: _put(dst[k], src[k], mask) for k in dst}
    out = np.array(dst, copy=True)
    out[mask] = np.asarray(src)[mask]
    return out


class VecContract:
    """SB3's reset and step on one gymnasium vector env.

    Args:
        venv: the vector env, e.g. ``netcapture_env.NetCaptureVectorEnv(num_envs=64)``.

    ``reset_infos`` holds each sub-env's info of its latest reset (SB3's ``VecEnv.reset_infos``).
    """

    def __init__(self, venv: Any) -> None:
        self.venv = venv
        self.num_envs = int(venv.num_envs)
        self.autoreset_mode = autoreset_mode(venv)
        if self.autoreset_mode not in ("NextStep", "SameStep", "Disabled"):
            raise ValueError(
                "autoreset_mode: must be NextStep, SameStep or Disabled, "
                f"got {self.autoreset_mode!r}"
            )
        self.reset_infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]

    def reset(self, seeds: list[int | None], options: dict[str, Any] | None) -> Any:
        """Reset every sub-env, sub-env i with ``seeds[i]`` (None: unseeded); the observations."""
        seed: Any = None if all(s is None for s in seeds) else list(seeds)
        obs, infos = self.venv.reset(seed=seed, options=options)
        self.reset_infos = unbatch_infos(infos, self.num_envs)
        return obs

    def step(self, actions: np.ndarray) -> tuple[Any, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """One step of every sub-env: observations, rewards (float32), dones and infos, with the
        finished sub-envs reset as SB3 expects."""
        obs, rewards, terminated, truncated, infos = self.venv.step(actions)
        n = self.num_envs
        terminated = np.asarray(terminated, dtype=bool)
        truncated = np.asarray(truncated, dtype=bool)
        dones = terminated | truncated
        final_obs = infos.pop("final_obs", None)
        infos.pop("_final_obs", None)
        final_info = infos.pop("final_info", None)
        infos.pop("_final_info", None)
        info_list = unbatch_infos(infos, n)
        if dones.any():
            idx = np.nonzero(dones)[0]
            if self.autoreset_mode == "SameStep":
                if final_obs is None:
                    raise RuntimeError(
                        "SameStep autoreset: the env ended a sub-env without info['final_obs']"
                    )
                ends = unbatch_infos(final_info, n) if isinstance(final_info, dict) else None
                for i in idx:
                    self.reset_infos[i] = info_list[i]
                    info_list[i] = dict(ends[i]) if ends is not None else {}
                    info_list[i]["terminal_observation"] = _take(final_obs, int(i))
            else:
                for i in idx:
                    info_list[i]["terminal_observation"] = _take(obs, int(i))
                new_obs, reset_infos = self.venv.reset(options={"reset_mask": dones.copy()})
                obs = _put(obs, new_obs, dones)
                resets = unbatch_infos(reset_infos, n)
                for i in idx:
                    self.reset_infos[i] = resets[i]
            for i in idx:
                info_list[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, np.asarray(rewards, dtype=np.float32), dones, info_list


def serve(remote: Connection, env_id: str, num_envs: int, env_kwargs: dict[str, Any]) -> None:
    """A worker process of ``agents.ShardedVecEnv``: builds one batched env of ``num_envs``
    envs and answers ``(command, data)`` messages on ``remote`` with ``("ok", result)`` or
    ``("error", exception)`` until ``close`` or until the parent is gone. Imports gymnasium,
    numpy and ``netcapture_env`` only (no SB3, no torch)."""
    import signal

    # Ctrl-C reaches the whole process group: the parent decides when to stop (``netcapture
    # train`` finishes its step and saves), and closes the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import gymnasium as gym

        import netcapture_env  # noqa: F401  (registers NetCapture-v0)

        venv = gym.make_vec(
            env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **env_kwargs
        )
        contract = VecContract(venv)
    except Exception as e:  # reported to the parent, which raises it
        remote.send(("error", _portable(e)))
        remote.close()
        return
    remote.send(("ok", None))
    while True:
        try:
            cmd, data = remote.recv()
        except EOFError:  # the parent is gone
            break
        try:
            if cmd == "step":
                obs, rewards, dones, infos = contract.step(data)
                # The reset infos of the envs that ended (the new episodes').
                resets = {int(j): contract.reset_infos[j] for j in np.flatnonzero(dones)}
                out: Any = (obs, rewards, dones, infos, resets)
            elif cmd == "reset":
                obs = contract.reset(*data)
                out = (obs, contract.reset_infos)
            elif cmd == "get_attr":
                out = getattr(venv, data)
            elif cmd == "set_attr":
                setattr(venv, data[0], data[1])
                out = None
            elif cmd == "env_method":
                name, args, kwargs = data
                out = getattr(venv, name)(*args, **kwargs)
            elif cmd == "render":
                out = venv.render()
            elif cmd == "close":
                venv.close()
                remote.send(("ok", None))
                break
            else:
                raise ValueError(f"unknown command {cmd!r}")
        except Exception as e:
            remote.send(("error", _portable(e)))
        else:
            remote.send(("ok", out))
    remote.close()


def _portable(e: BaseException) -> BaseException:
    """The exception itself if it pickles, else a RuntimeError with its text; the worker's
    traceback goes in its ``__notes__``-like ``worker_traceback`` attribute."""
    import pickle

    text = "".join(traceback.format_exception(type(e), e, e.__traceback__))
    try:
        pickle.dumps(e)
        out: BaseException = e
    except Exception:
        out = RuntimeError(f"{type(e).__name__}: {e}")
    out.worker_traceback = text  # type: ignore[attr-defined]
    return out
