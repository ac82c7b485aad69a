"""NetCaptureVectorEnv: B NetCapture-v0 envs stepped in one batched physics call.

Autoreset (``autoreset_mode``, Gymnasium's three modes, https://farama.org/Vector-Autoreset-Mode):

* ``AutoresetMode.SAME_STEP``, the default. When env i terminates or truncates in ``step``, it
  is reset within the same call: the returned observation of env i is the first of its new
  episode, its last observation is in ``info["final_obs"][i]`` (``info["_final_obs"][i]`` True)
  and its last step's info in ``info["final_info"]`` (masked by
  ``info["final_info"]["_<key>"]``), while the top-level info of env i holds its reset info
  (``scenario``, ``shape_id``); the reward, terminated and truncated are those of the finished
  step. This is what Gymnasium's ``SyncVectorEnv(autoreset_mode=SAME_STEP)`` returns, and it maps
  one to one onto SB3's VecEnv contract (``terminal_observation``).
* ``AutoresetMode.NEXT_STEP`` (``SyncVectorEnv``'s default, and what Gymnasium's stateful vector
  wrappers, ``NormalizeObservation`` among them, accept): the ending step returns env i's last
  observation; the next ``step`` resets env i instead of stepping it (its action is ignored) and
  returns its first observation, reward 0, terminated and truncated False, and its reset info.
* ``AutoresetMode.DISABLED``: an env that ended stays ended until ``reset(options={"reset_mask":
  mask})`` resets it; a ``step`` before that raises and changes nothing.

The episodes are the same in every mode (each env draws them from its own generator, one reset
per episode); only when the calls return them differs.

Seeding: ``reset(seed=s)`` seeds env i with ``s + i`` (a list seeds each env), so env i equals a
single ``NetCaptureEnv`` reset with seed ``s + i``; later episodes draw from each env's own
generator, as the single env does across resets.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.error import ClosedEnvironmentError
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from netcapture_env.config import NetCaptureConfig
from netcapture_env.core import (
    REWARD_TERMS,
    NetCaptureCore,
    check_render_mode,
    check_reset_options,
    warn_untested_step,
)
from netcapture_env.env import make_spaces, render_env
from physics.params import check_int
from physics.solvers import as_choice

__all__ = ["NetCaptureVectorEnv"]

_STEP_KEYS = (
    "is_success",
    "envelopment",
    "open_area",
    "max_tension",
    "max_contact_force",
    "distance_to_target",
    "first_contact_time",
    "time",
)


def set_up_batch(
    env: Any,
    num_envs: int,
    config: NetCaptureConfig | None,
    render_mode: str | None,
    kwargs: dict[str, Any],
    autoreset_mode: Any = AutoresetMode.SAME_STEP,
) -> None:
    """A batched env's checked ``num_envs``, ``config``, ``render_mode``, ``autoreset_mode``,
    ``metadata`` and spaces (ValueError / TypeError naming the field otherwise), and the warning
    of a physics step outside its measured range (``warn_untested_step``)."""
    check_int("num_envs", num_envs, 1)
    env.autoreset_mode = as_choice(AutoresetMode, autoreset_mode, "autoreset_mode")
    env.config = NetCaptureConfig.from_kwargs(config, **kwargs)
    env.num_envs = int(num_envs)  # a numpy integer taken, stored as Python's
    env.render_mode = check_render_mode(render_mode)
    env.metadata = {
        **type(env).metadata,
        "render_fps": 1.0 / env.config.control_period,
        "autoreset_mode": env.autoreset_mode,
    }
    env.single_observation_space, env.single_action_space = make_spaces(env.config)
    env.observation_space = batch_space(env.single_observation_space, num_envs)
    env.action_space = batch_space(env.single_action_space, num_envs)
    warn_untested_step(env.config)


def batch_seeds(env: VectorEnv, seed: int | list[int | None] | None) -> list[int | None]:
    """Each env's seed for ``env.reset(seed=...)``: seed + i for an int (which also seeds the
    vector env's own generator, as ``VectorEnv.reset`` does), a list as given, None for none."""
    b = env.num_envs
    if isinstance(seed, int | np.integer):
        VectorEnv.reset(env, seed=int(seed))
        return [int(seed) + i for i in range(b)]
    if seed is None:
        VectorEnv.reset(env, seed=None)
        return [None] * b
    seeds = list(seed)
    if len(seeds) != b:
        raise ValueError(f"seed: expected {b} seeds, got {len(seeds)}")
    return seeds


def reset_mask(
    options: dict[str, Any] | None, num_envs: int, *, started: bool
) -> np.ndarray | None:
    """``options["reset_mask"]`` as a (num_envs,) bool array, None if not given; ValueError for
    another dtype (env indices are not a mask) or shape, or for a partial mask before the first
    reset (``started`` False); options it does not read are named in a warning
    (``check_reset_options``)."""
    check_reset_options(options)
    if not options or "reset_mask" not in options:
        return None
    mask = np.asarray(options["reset_mask"])
    # Gymnasium's own vector envs take a bool mask only; casting would read env indices
    # ([0, 1]) or a NaN as a mask without a word.
    if mask.dtype != np.bool_:
        raise ValueError(
            f"options['reset_mask']: expected a ({num_envs},) bool array (True resets that env), "
            f"got dtype {mask.dtype}"
        )
    if mask.shape != (num_envs,):
        raise ValueError(f"options['reset_mask']: expected shape ({num_envs},), got {mask.shape}")
    if not started and not mask.all():
        raise ValueError("options['reset_mask']: the first reset must reset every env")
    return mask


def check_open(env: VectorEnv, call: str) -> None:
    """Gymnasium's ``ClosedEnvironmentError`` (as its ``AsyncVectorEnv`` raises) for ``call`` on
    a vector env after ``close()``: the sharded env's workers are gone by then, and the
    one-process env answers alike rather than step on as if it were open."""
    if env.closed:
        raise ClosedEnvironmentError(f"{type(env).__name__}: {call}() after close()")


def ended_before(env: Any, mode: AutoresetMode) -> None:
    """Under ``AutoresetMode.DISABLED``, a RuntimeError if an env that ended (``env._ended``) is
    stepped before it was reset; nothing otherwise."""
    if mode is AutoresetMode.DISABLED and env._ended.any():
        raise RuntimeError(
            f"step: envs {np.flatnonzero(env._ended).tolist()} ended and autoreset_mode is "
            "Disabled: reset them first, reset(options={'reset_mask': mask})"
        )


class NetCaptureVectorEnv(VectorEnv):
    """B NetCapture-v0 envs in one batch (see ``NetCaptureEnv`` for the task and this module's
    docstring for autoreset and seeding). Keyword arguments are ``NetCaptureConfig`` fields;
    ``autoreset_mode`` is Gymnasium's (the module docstring; default ``SAME_STEP``)."""

    config: NetCaptureConfig
    autoreset_mode: AutoresetMode
    metadata: dict[str, Any] = {  # noqa: RUF012
        "render_modes": ["human", "rgb_array"],
        "render_fps": 20,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        config: NetCaptureConfig | None = None,
        *,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
        **kwargs: Any,
    ):
        set_up_batch(self, num_envs, config, render_mode, kwargs, autoreset_mode)
        self.core = NetCaptureCore(self.config, num_envs)
        self._renderer: Any = None
        # Envs whose episode ended in the last step and that the vector env has not reset yet
        # (NEXT_STEP resets them in the next step; DISABLED waits for reset()).
        self._ended = np.zeros(num_envs, dtype=bool)

    def __getstate__(self) -> dict[str, Any]:
        d = self.__dict__.copy()
        d["_renderer"] = None
        return d

    # --- helpers -------------------------------------------------------------------------------
    def _obs(self) -> Any:
        return self.core.observation()

    def _obs_row(self, obs: Any, i: int) -> Any:
        if isinstance(obs, dict):
            return {k: v[i].copy() for k, v in obs.items()}
        return obs[i].copy()

    def _reset_info(self, idx: np.ndarray) -> dict[str, Any]:
        b = self.num_envs
        mask = np.zeros(b, dtype=bool)
        mask[idx] = True
        names = np.full(b, None, dtype=object)
        ids = np.zeros(b, dtype=np.int64)
        for i in idx:
            sc = self.core.scenarios[i]
            assert sc is not None
            names[i] = sc.name
            ids[i] = sc.shape_seed
        return {"scenario": names, "_scenario": mask, "shape_id": ids, "_shape_id": mask.copy()}

    def _step_info(self, out: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
        terms: dict[str, Any] = {}
        for k in REWARD_TERMS:
            terms[k] = np.where(mask, out["reward_terms"][k], 0.0)
            terms[f"_{k}"] = mask.copy()
        info: dict[str, Any] = {"reward_terms": terms, "_reward_terms": mask.copy()}
        reason = np.full(self.num_envs, None, dtype=object)
        reason[mask] = out["reason"][mask]
        info["termination_reason"] = reason
        info["_termination_reason"] = mask.copy()
        for k in _STEP_KEYS:
            v = out[k]
            info[k] = np.where(mask, v, np.zeros((), dtype=v.dtype))
            info[f"_{k}"] = mask.copy()
        # The thrust the actions asked for [N], (B, 4, 3): the action's meaning, after its map.
        info["thrust"] = np.where(mask[:, None, None], out["thrust"], 0.0)
        info["_thrust"] = mask.copy()
        return info

    # --- API -----------------------------------------------------------------------------------
    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Any, dict[str, Any]]:
        """Reset every env (or those of ``options["reset_mask"]``, a (B,) bool array)."""
        check_open(self, "reset")
        b = self.num_envs
        seeds = batch_seeds(self, seed)
        mask = reset_mask(options, b, started=self.core.state is not None)
        if mask is None:
            mask = np.ones(b, dtype=bool)
        idx = np.nonzero(mask)[0]
        for i in idx:
            if seeds[i] is not None:
                self.core.rngs[i] = np.random.default_rng(seeds[i])
        self.core.reset(idx)
        self._ended[idx] = False
        return self._obs(), self._reset_info(idx)

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict]:
        check_open(self, "step")
        a = self.core.validate_actions(actions)
        mode = self.autoreset_mode
        ended_before(self, mode)
        out = self.core.step(a)
        term, trunc = out["terminated"], out["truncated"]
        reward = out["reward"]
        done = term | trunc
        if mode is not AutoresetMode.SAME_STEP:
            return self._step_later(out, done)
        obs = self._obs()
        if not done.any():
            return obs, reward, term, trunc, self._step_info(out, np.ones(self.num_envs, bool))
        idx = np.nonzero(done)[0]
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in idx:
            final_obs[i] = self._obs_row(obs, int(i))
        final_info = self._step_info(out, done)
        self.core.reset(idx)
        obs = self._obs()
        info = self._step_info(out, ~done)
        info.update(self._reset_info(idx))
        info["final_obs"] = final_obs
        info["_final_obs"] = done.copy()
        info["final_info"] = final_info
        info["_final_info"] = done.copy()
        return obs, reward, term, trunc, info

    def _step_later(
        self, out: dict[str, Any], done: np.ndarray
    ) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict]:
        """``step``'s result under NEXT_STEP and DISABLED: the envs that ended in the last step
        (NEXT_STEP) are reset now and their step is dropped."""
        reward, term, trunc = (
            out["reward"].copy(),
            out["terminated"].copy(),
            out["truncated"].copy(),
        )
        pending = self._ended.copy()
        if not pending.any():
            self._ended = done.copy()
            return self._obs(), reward, term, trunc, self._step_info(out, np.ones_like(done))
        # Why step them at all: the batch steps as one, and a simulation's step does not depend
        # on the rest of its batch, so the step of a finished episode (from its last state, which
        # is finite: the core keeps the last finite one) is computed and dropped; its reset then
        # sets every per-env figure anew, as in SAME_STEP.
        idx = np.flatnonzero(pending)
        self.core.reset(idx)
        reward[pending] = 0.0
        term[pending] = False
        trunc[pending] = False
        info = self._step_info(out, ~pending)
        info.update(self._reset_info(idx))
        self._ended = term | trunc
        return self._obs(), reward, term, trunc, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """``rgb_array``: a tuple of (H, W, 3) uint8 frames, one per env; ``human``: env 0."""
        check_open(self, "render")
        if self.render_mode is None:
            return None
        if self.render_mode == "human":
            render_env(self, 0)
            return None
        return tuple(render_env(self, i) for i in range(self.num_envs))  # type: ignore[misc]

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
