"""Stable-Baselines3 view of a Gymnasium vector env (NetCapture's batched one in particular).

``SB3NetCaptureVecEnv`` puts SB3's ``VecEnv`` interface on a ``gymnasium.vector.VectorEnv`` of the
same batch, in process (no subprocesses): ``netcapture_env.NetCaptureVectorEnv`` steps all its
simulations in one numpy call, so SB3 gets the batching for free. Any gymnasium VectorEnv works
(``SyncVectorEnv`` included), whatever its autoreset mode (``metadata["autoreset_mode"]``):

* SAME_STEP: the env already reset the finished sub-env; its last observation and info are in
  ``info["final_obs"]`` / ``info["final_info"]`` and move to SB3's ``terminal_observation``.
* NEXT_STEP and DISABLED: the wrapper resets the finished sub-envs itself, in the same step, with
  ``reset(options={"reset_mask": dones})`` (gymnasium >= 1.1), so that the env never sees the
  wasted "reset step" of NEXT_STEP and SB3 gets the first observation of the next episode.

SB3's contract, per sub-env i, on ``dones[i]``: the returned observation is the first of the new
episode, ``infos[i]["terminal_observation"]`` the last of the finished one and
``infos[i]["TimeLimit.truncated"] = truncated and not terminated``.

Requires stable-baselines3 (the ``train`` extra).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
    tile_images,
)

__all__ = ["SB3NetCaptureVecEnv", "unbatch_infos"]


def _autoreset_mode(venv: Any) -> str:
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


def _get(env: Any, name: str) -> Any:
    """An attribute through gymnasium wrappers (which no longer forward attributes)."""
    if hasattr(env, "get_wrapper_attr"):
        return env.get_wrapper_attr(name)
    return getattr(env, name)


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


class SB3NetCaptureVecEnv(VecEnv):
    """SB3 ``VecEnv`` over one gymnasium ``VectorEnv`` (same batch, in process).

    Args:
        venv: the vector env, e.g. ``netcapture_env.NetCaptureVectorEnv(num_envs=64, ...)`` or
            ``gymnasium.make_vec("NetCapture-v0", num_envs=64)``.

    ``get_attr`` / ``set_attr`` / ``env_method`` / ``env_is_wrapped`` go to the sub-envs when the
    vector env has them (``venv.envs``, as ``SyncVectorEnv``); a batched env has none, so they
    act on the vector env itself and the answer is repeated for every index. ``set_attr`` and
    ``env_method`` then take every index or none (``indices=None``): a partial set raises a
    ValueError, because the call would act on the whole batch (``env_method("reset",
    indices=[0])`` would reset every env; a partial reset is the vector env's
    ``reset(options={"reset_mask": mask})``).
    """

    def __init__(self, venv: Any) -> None:
        missing = [
            a for a in ("num_envs", "single_observation_space", "single_action_space", "step")
            if not hasattr(venv, a)
        ]  # fmt: skip
        if missing:  # a single env or anything else: named, not an AttributeError below
            raise ValueError(
                f"venv: must be a gymnasium VectorEnv (e.g. netcapture_env.NetCaptureVectorEnv); "
                f"{type(venv).__name__} has no {', '.join(missing)}"
            )
        self.venv = venv
        self.autoreset_mode = _autoreset_mode(venv)
        if self.autoreset_mode not in ("NextStep", "SameStep", "Disabled"):
            raise ValueError(
                "autoreset_mode: must be NextStep, SameStep or Disabled, "
                f"got {self.autoreset_mode!r}"
            )
        self._actions: np.ndarray | None = None
        super().__init__(
            int(venv.num_envs), venv.single_observation_space, venv.single_action_space
        )

    @classmethod
    def make(cls, num_envs: int, **kwargs: Any) -> SB3NetCaptureVecEnv:
        """Build ``netcapture_env.NetCaptureVectorEnv(num_envs=num_envs, **kwargs)`` and wrap it."""
        from netcapture_env import NetCaptureVectorEnv  # type: ignore[attr-defined]

        return cls(NetCaptureVectorEnv(num_envs=num_envs, **kwargs))

    # --- core -----------------------------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        seeds = self._seeds
        seed: Any = None if all(s is None for s in seeds) else list(seeds)
        options = self._options[0] if self._options and self._options[0] else None
        obs, infos = self.venv.reset(seed=seed, options=options)
        self.reset_infos = unbatch_infos(infos, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait: call step_async first")
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        self._actions = None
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
        return (
            obs,
            np.asarray(rewards, dtype=np.float32),
            dones,
            info_list,
        )

    def close(self) -> None:
        self.venv.close()

    # --- attributes and methods -----------------------------------------------------------------
    def _subenvs(self) -> Sequence[Any] | None:
        envs = getattr(self.venv, "envs", None)
        return envs if isinstance(envs, list | tuple) and len(envs) == self.num_envs else None

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        idx = self._checked_indices(indices)
        envs = self._subenvs()
        if envs is not None:
            return [_get(envs[i], attr_name) for i in idx]
        val = getattr(self.venv, attr_name)
        return [val for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        idx = self._checked_indices(indices)
        envs = self._subenvs()
        if envs is not None:
            for i in idx:
                if hasattr(envs[i], "set_wrapper_attr"):
                    envs[i].set_wrapper_attr(attr_name, value)
                else:
                    setattr(envs[i], attr_name, value)
            return
        self._whole_batch("set_attr", idx)
        setattr(self.venv, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        idx = self._checked_indices(indices)
        envs = self._subenvs()
        if envs is not None:
            return [_get(envs[i], method_name)(*method_args, **method_kwargs) for i in idx]
        self._whole_batch("env_method", idx)
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        idx = self._checked_indices(indices)
        envs = self._subenvs()
        if envs is None:
            return [False for _ in idx]
        out = []
        for i in idx:
            env, found = envs[i], False
            while env is not None:
                if isinstance(env, wrapper_class):
                    found = True
                    break
                env = getattr(env, "env", None)
            out.append(found)
        return out

    def _whole_batch(self, call: str, idx: list[int]) -> None:
        """A ValueError unless ``idx`` names every env: without sub-envs, ``call`` acts on the
        whole batch, which SB3's contract (only the envs of ``indices``) does not allow for less."""
        if {i % self.num_envs for i in idx} != set(range(self.num_envs)):
            raise ValueError(
                f"indices: {type(self.venv).__name__} is one batched env with no sub-envs, so "
                f"{call} acts on all {self.num_envs} envs at once; pass indices=None (every env), "
                "not a part of them (to reset some envs: "
                "venv.reset(options={'reset_mask': mask}))"
            )

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int | np.integer):
            return [int(indices)]
        return [int(i) for i in indices]

    # --- seeding and rendering ------------------------------------------------------------------
    def _checked_indices(self, indices: VecEnvIndices) -> list[int]:
        """``indices`` as a list, each in [0, num_envs): one past the end read env 0's value
        (the batched env has one value for all) where SB3's own VecEnvs raise."""
        idx = [int(i) for i in self._get_indices(indices)]
        bad = [i for i in idx if not -self.num_envs <= i < self.num_envs]
        if bad:
            raise IndexError(f"indices: {bad} out of range for {self.num_envs} envs")
        return idx

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next ``reset`` (seed + i for sub-env i), as SB3 does."""
        from physics.params import check_seed  # here: agents imports without the physics

        check_seed("seed", seed, optional=True)
        if seed is None:
            seed = int(np.random.default_rng().integers(0, 2**31 - 1))
        self._seeds = [seed + i for i in range(self.num_envs)]
        return self._seeds

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames = self.venv.render()
        if frames is None:
            return [None for _ in range(self.num_envs)]
        if isinstance(frames, list | tuple):
            out = list(frames)
        else:
            arr = np.asarray(frames)
            out = list(arr) if arr.ndim == 4 else [arr]
        return out + [None] * (self.num_envs - len(out))

    def render(self, mode: str | None = None) -> np.ndarray | None:
        images = [im for im in self.get_images() if im is not None]
        if not images:
            return None
        return tile_images(images) if len(images) > 1 else images[0]
