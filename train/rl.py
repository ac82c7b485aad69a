"""``netcapture train {ppo,sac}`` and ``netcapture evaluate``: SB3 on the batched env, and one
seeded suite on which the SMC, the baselines and learned policies are compared.

Training (rl-zoo / CleanRL conventions). Hyperparameters come from one YAML per algorithm shipped
in ``train/configs`` and are overridden with ``--set key=value`` (dotted keys reach nested ones:
``--set env.scenario=paper-a``, ``--set hyperparams.learning_rate=1e-4``). The run folder is
``{runs}/{env}__{exp}__{seed}__{unix time}`` and holds ``config.yaml`` (the resolved config),
TensorBoard logs (SB3's scalars plus the env's: success rate, envelopment, max tension, max
contact force, opening area, fuel and the termination reasons, per finished episode),
``checkpoints/`` and ``model.zip``. The env is ``agents.SB3NetCaptureVecEnv`` over one
``NetCaptureVectorEnv`` (all envs in one numpy step, in process), or with ``--set workers=W``
over ``netcapture_env.ShardedNetCaptureVectorEnv``, the same batch split over W processes (the
same episodes, bit for bit, on W cores). ``--resume RUN`` loads the
run's last model and continues its step count to the config's ``total_timesteps``. Ctrl-C or
SIGTERM stops at the next env step, saves a checkpoint and the model, and exits with 0.

Residual policies (``ResidualSMCVecEnv``; ``evaluate`` applies the same to a residual run):

* ``residual: true`` (or ``thrust``): the learned action is added to the SMC's as thrust,
  ``clip(F_smc + F_policy, -100 N, 100 N)`` per axis, through the env's action map.
* ``residual: trajectory``: the learned action, in [-1, 1]^12, moves the SMC's desired trajectory
  instead: ``residual_speed`` [m/s] times it is added to each actuator's desired velocity, and its
  integral to the desired position (``agents.SMCPolicy.act(obs, reference_velocity=...)``); the
  SMC's thrust is what the env gets. A thrust residual cannot drag faster than the SMC: its
  feedback cancels a constant thrust offset with a constant tracking error (1 cm per 0.1 N), and
  a faster drag is what captures more random debris (``smc:drag_speed=0.06``). Before contact the
  SMC is off and such an action does nothing.
* ``residual_smc``: the SMC's gains, ``agents.SMCGains`` fields changed from the defaults (e.g.
  ``--set residual_smc.despin_gain=null`` for the SMC that follows the debris without the despin
  twist, which the policy shipped before acts through); the run's ``config.yaml`` records all of
  them, resolved, and ``evaluate`` and ``--resume`` rebuild the residual's SMC from them, so that a
  change of the defaults cannot change what a trained policy acts through (a config without the key
  is a run trained before it: ``SMC_BEFORE_RESIDUAL_SMC``).

Evaluation. The suite is the paper's four scenarios, each for the paper's run length (20 / 22.5 /
22.5 / 20 s, as ``netcapture paper`` runs them, unless ``--env`` sets a length), plus
``--episodes`` random ones of the registered 12 s (seeded: random episode i is ``reset(seed=seed +
i)`` of the registered env), the same episodes for every policy. Per episode: success
(``info["is_success"]`` at its end), time to envelop (first envelopment >= 0.7), max tension, max
contact force, final opening area, residual spin, fuel (sum of |thrust| dt [N s]), the debris'
initial spin and how it ended. Per policy and suite: each figure's mean and spread, the largest
initial spin among the successes ("largest spin captured") and the failures by reason.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import functools
import json
import math
import re
import signal
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ALGOS",
    "EvalResult",
    "evaluate_command",
    "load_config",
    "load_yaml",
    "train_command",
    "training_env_mismatch",
]

ALGOS = ("ppo", "sac")
CONFIG_DIR = Path(__file__).parent / "configs"
SHIPPED = Path(__file__).parent / "models" / "ppo_trajectory"
"""The shipped policy (``netcapture evaluate shipped``): a run folder (config.yaml, model.zip)."""
ENV_METRICS = ("envelopment", "max_tension", "max_contact_force", "open_area")
RESIDUAL_MODES = ("thrust", "trajectory")
"""What a residual policy's action changes: the SMC's thrust, or its desired trajectory."""
SEED_MAX = 2**32 - 1
"""The largest seed numpy's generators and SB3 take (``--seed`` of every command)."""
_EXP_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._-]*")
"""An experiment name: one path component of the run folder ``{env}__{exp}__{seed}__{time}``."""
RESUMABLE = ("total_timesteps", "checkpoint_every", "workers")
"""Config keys that ``--set`` may change on ``--resume`` (to train a run further; ``workers``
changes no result, only how many processes step the batch)."""


# --- config --------------------------------------------------------------------------------------
_EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$")
"""A float in exponent notation as YAML 1.2 reads it: ``1e-4``, ``3.6e9``, ``-2E+3``."""


@functools.cache
def _loader() -> Any:
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    # Why: PyYAML reads YAML 1.1, whose floats need a dot and a signed exponent (1.0e-4), so
    # ``--set hyperparams.learning_rate=1e-4`` and ``--env youngs_modulus=3.6e9`` were strings.
    Loader.add_implicit_resolver("tag:yaml.org,2002:float", _EXPONENT_FLOAT, list("-+0123456789."))
    return Loader


def load_yaml(text: str) -> Any:
    """YAML as the configs, ``--set`` and ``--env`` read it: ``yaml.safe_load`` with YAML 1.2's
    floats, so that ``1e-4`` and ``3.6e9`` are numbers (a quoted ``'1e-4'`` stays a string)."""
    import yaml

    return yaml.load(text, Loader=_loader())  # a SafeLoader subclass: no arbitrary objects


def _check_env_kwargs(kwargs: dict[str, Any], *, option: str) -> None:
    """NetCapture-v0 keyword arguments (``--set env.*``, ``--env``) checked as the env checks
    them (``netcapture_env.NetCaptureConfig.from_kwargs``), before a run or an evaluation
    starts: a ValueError naming the field and its range, or, for a name that is not an env
    argument, ``option`` and the fields (the env's own TypeError, which would end the command
    in a traceback)."""
    from netcapture_env import NetCaptureConfig

    try:
        NetCaptureConfig.from_kwargs(**kwargs)
    except TypeError as exc:
        raise ValueError(f"{option}: {exc}") from None


def _check_counts(cfg: dict[str, Any]) -> None:
    """``n_envs``, ``total_timesteps`` and ``checkpoint_every``: integers >= 1, and ``workers``
    in [1, n_envs], or ValueError naming the key."""
    for name in ("n_envs", "total_timesteps", "checkpoint_every"):
        v = cfg.get(name)
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise ValueError(f"{name}: must be an integer >= 1, got {v!r}")
    check_workers(cfg)


_HP_INTS = {
    "n_steps": 1,
    "batch_size": 1,
    "n_epochs": 1,
    "buffer_size": 1,
    "learning_starts": 0,
    "target_update_interval": 1,
    "stats_window_size": 1,
    "verbose": 0,
}
"""Integer hyperparameters of SB3's PPO and SAC, and their least value."""
_HP_INTS_OR_ALL = {"gradient_steps": 1, "sde_sample_freq": 0}
"""Integers that also take -1 (SB3: as many gradient steps as env steps in the rollout; gSDE's
noise drawn once per rollout, as with 0), and their least value otherwise (no gradient step at
all, 0, would train nothing)."""
_HP_REALS: dict[str, tuple[float, bool, float]] = {
    # name: (least value, whether it is allowed itself, largest value)
    "learning_rate": (0.0, False, math.inf),
    "gamma": (0.0, True, 1.0),
    "gae_lambda": (0.0, True, 1.0),
    "clip_range": (0.0, False, math.inf),
    "clip_range_vf": (0.0, False, math.inf),
    "vf_coef": (0.0, True, math.inf),
    "max_grad_norm": (0.0, False, math.inf),
    "target_kl": (0.0, False, math.inf),
    "tau": (0.0, False, 1.0),
}
"""Real hyperparameters, and their ranges (SB3 checks few of them: a ``gamma`` of 2 trained into
NaN weights and a ``batch_size`` of 3.5 failed at the first update, after the run folder was
written)."""
_HP_OPTIONAL = ("clip_range_vf", "target_kl")
"""Reals that may be null (SB3's None: no clipping of the value function, no KL limit)."""
_HP_BOOLS = ("use_sde", "normalize_advantage", "optimize_memory_usage", "use_sde_at_warmup")


def _check_hyperparams(algo: str, hp: Any, n_envs: int) -> None:
    """The hyperparameters of ``hp`` that SB3's PPO and SAC share or have alone, checked against
    their types and ranges before SB3 sees them: a ValueError naming ``hyperparams.KEY`` and the
    range; a key that is not an argument of the algorithm at all is named with a guess
    (``_check_argument_names``). Keys not listed here (``policy``, ``policy_kwargs``, ...) are
    left to SB3."""

    def is_int(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool)

    def is_real(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)

    def in_range(v: Any, lo: float, closed: bool, hi: float) -> bool:
        return is_real(v) and (float(v) >= lo if closed else float(v) > lo) and float(v) <= hi

    if not isinstance(hp, dict) or "policy" not in hp:
        raise ValueError(f"hyperparams: must be a mapping with a policy, got {hp!r}")
    _check_argument_names(algo, hp)
    for key, v in hp.items():
        name = f"hyperparams.{key}"
        if key in _HP_INTS and not (is_int(v) and v >= _HP_INTS[key]):
            raise ValueError(f"{name}: must be an integer >= {_HP_INTS[key]}, got {v!r}")
        if key in _HP_INTS_OR_ALL and not (is_int(v) and (v == -1 or v >= _HP_INTS_OR_ALL[key])):
            least = _HP_INTS_OR_ALL[key]
            raise ValueError(f"{name}: must be -1 or an integer >= {least}, got {v!r}")
        if key in _HP_REALS and not (v is None and key in _HP_OPTIONAL):
            lo, closed, hi = _HP_REALS[key]
            if not in_range(v, lo, closed, hi):
                if hi < math.inf:
                    rng = f"in {'[' if closed else '('}{lo:g}, {hi:g}]"
                else:
                    rng = f"{'>=' if closed else '>'} {lo:g}"
                extra = " or null" if key in _HP_OPTIONAL else ""
                raise ValueError(f"{name}: must be a finite number {rng}{extra}, got {v!r}")
        if key in _HP_BOOLS and not isinstance(v, bool):
            raise ValueError(f"{name}: must be true or false, got {v!r}")
    if "ent_coef" in hp:
        ent = hp["ent_coef"]
        # SAC also learns it: 'auto', or 'auto_X' to start from X > 0.
        text = ent[5:] if algo == "sac" and isinstance(ent, str) and ent.startswith("auto_") else ""
        try:
            learned = (algo == "sac" and ent == "auto") or (bool(text) and float(text) > 0.0)
        except ValueError:
            learned = False
        if not (learned or in_range(ent, 0.0, True, math.inf)):
            also = ", 'auto' or 'auto_X' (X > 0)" if algo == "sac" else ""
            raise ValueError(
                f"hyperparams.ent_coef: must be a finite number >= 0{also}, got {ent!r}"
            )
    target = hp.get("target_entropy", "auto")
    if not (target == "auto" or is_real(target)):
        raise ValueError(
            f"hyperparams.target_entropy: must be 'auto' or a finite number, got {target!r}"
        )
    freq = hp.get("train_freq", 1)
    if isinstance(freq, list | tuple) and len(freq) == 2 and freq[1] == "episode" and n_envs > 1:
        raise ValueError(
            f"hyperparams.train_freq: [N, 'episode'] needs n_envs = 1 (SB3), got n_envs = {n_envs}"
        )
    by_unit = (
        isinstance(freq, list | tuple)
        and len(freq) == 2
        and is_int(freq[0])
        and freq[0] >= 1
        and freq[1] in ("step", "episode")
    )
    if not ((is_int(freq) and freq >= 1) or by_unit):
        raise ValueError(
            "hyperparams.train_freq: must be an integer >= 1 or [N, 'step' | 'episode'], "
            f"got {freq!r}"
        )


def load_config(algo: str, overrides: list[str] | None = None) -> dict[str, Any]:
    """The shipped YAML of ``algo`` with ``key=value`` overrides (dotted keys for nested ones)."""
    if algo not in ALGOS:
        raise ValueError(f"algo: must be one of {list(ALGOS)}, got {algo!r}")
    cfg = load_yaml((CONFIG_DIR / f"{algo}.yaml").read_text())
    for item in overrides or []:
        if "=" not in item:
            raise ValueError(f"--set: expected key=value, got {item!r}")
        key, text = item.split("=", 1)
        # What the run is, `train ALGO` on NetCapture-v0: `--set algo=sac` wrote a PPO run whose
        # config said SAC, and another env_id failed after the run folder was made.
        if key == "algo":
            raise ValueError(
                f"--set: algo is the command's (netcapture train {algo}), got {item!r}"
            )
        if key == "env_id":
            raise ValueError(f"--set: env_id is {cfg['env_id']}, the env this trains, got {item!r}")
        parts = key.split(".")
        node = cfg
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(f"--set: {key!r} goes through a value that is not a mapping")
        if parts[-1] not in node and len(parts) == 1:
            from physics.params import did_you_mean_suffix

            raise ValueError(
                f"--set: unknown key {key!r}{did_you_mean_suffix(key, cfg)}; top-level keys "
                f"are {sorted(cfg)} (hyperparameters go under hyperparams.)"
            )
        node[parts[-1]] = load_yaml(text)
    _check_counts(cfg)
    _check_hyperparams(algo, cfg.get("hyperparams"), cfg["n_envs"])
    if not isinstance(cfg.get("env") or {}, dict):
        raise ValueError(f"env: must be a mapping of NetCapture-v0 arguments, got {cfg['env']!r}")
    _check_env_kwargs(cfg.get("env") or {}, option="--set env.*")
    # SB3's policy for the env's observation (its own error prints the whole 120-entry Box).
    obs_mode = (cfg.get("env") or {}).get("obs_mode", "flat")
    policy = {"flat": "MlpPolicy", "dict": "MultiInputPolicy"}[obs_mode]
    if cfg["hyperparams"]["policy"] != policy:
        raise ValueError(
            f"hyperparams.policy: must be {policy} for env.obs_mode {obs_mode!r}, "
            f"got {cfg['hyperparams']['policy']!r}"
        )
    if residual_of(cfg) is not None and obs_mode != "flat":
        raise ValueError(
            "residual: the SMC it acts through reads the flat observation; "
            f"not with env.obs_mode {obs_mode!r}"
        )
    residual_speed(cfg)  # checked even where no residual reads it: the run's config records it
    cfg.setdefault("residual_smc", {})  # a new run acts through today's defaults
    # The resolved gains, every field, so that the run's config.yaml says what its residual
    # acts through even if the defaults change later.
    cfg["residual_smc"] = residual_gains(cfg).to_dict()
    return cfg


def check_workers(cfg: dict[str, Any]) -> None:
    """``cfg["workers"]`` (1 where a config has none, as the runs before it): an integer in
    [1, n_envs], or ValueError."""
    cfg.setdefault("workers", 1)
    w, n = cfg["workers"], cfg["n_envs"]
    if not isinstance(w, int) or isinstance(w, bool) or not 1 <= w <= n:
        raise ValueError(f"workers: must be an integer in [1, n_envs = {n}], got {w!r}")


SMC_BEFORE_RESIDUAL_SMC: dict[str, Any] = {
    "alpha": 1.0, "rho1": 0.05, "rho2": 1.0, "lam": 0.5, "xi": 0.0, "v_traj": 0.04,
    "traj_duration": None, "decel": 0.02, "actuator_mass": 10.0, "max_thrust": 100.0,
    "cancel_tether": True, "trajectory": "close_and_drag", "close_time": 4.0,
    "drag_speed": 0.04, "bag_depth": None, "bag_gain": 0.2, "bag_max_speed": None,
    "bag_min_speed": None, "despin_gain": None, "despin_max_rate": 1.0, "despin_axes": "axial",
    "despin_max_tilt": None, "despin_yield": None, "despin_start": 2.0, "despin_ramp": 1.0,
}  # fmt: skip
"""The SMC gains (every ``agents.SMCGains`` field) of the runs trained before their config
recorded ``residual_smc``: the defaults of that time, written out so that a later change of the
defaults does not change what those runs' policies act through."""


_SET_BY_TRAIN = {
    "policy": "hyperparams.policy",
    "env": "the batched NetCapture-v0 of env and n_envs",
    "seed": "--seed",
    "device": "torch's cpu device",
    "tensorboard_log": "the run folder",
}
"""``cls.__init__``'s arguments that ``train`` sets itself, and from what."""


def _check_names(what: str, owner: str, fn: Any, keys: Any, passed: tuple[str, ...]) -> None:
    """A ValueError naming the ``keys`` that ``fn`` does not take as arguments, or that are among
    ``passed`` (what its caller sets itself), each with a guess, and listing those it takes (not
    its private ones); nothing if it takes ``**kwargs``. SB3's own TypeError names only the
    first unknown key, without a guess."""
    import inspect

    params = inspect.signature(fn).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    unknown = sorted(k for k in keys if k not in params or k in passed)
    if unknown:
        from physics.params import did_you_mean_each

        names = sorted(p for p in params if p[0] != "_" and p not in passed)
        raise ValueError(
            f"{what}: {unknown} are not {owner}'s arguments"
            f"{did_you_mean_each(unknown, names)}; its arguments are {names}"
        )


def _check_argument_names(algo: str, hp: dict[str, Any]) -> None:
    """A ValueError, before the env is built, for a key of ``hp`` that ``netcapture train`` sets
    itself (``_SET_BY_TRAIN``), one that the SB3 algorithm does not take, or one of
    ``hp["policy_kwargs"]`` that its policy does not take (``_check_names``)."""
    from stable_baselines3 import PPO, SAC

    for key in hp:
        if key in _SET_BY_TRAIN and key != "policy":
            raise ValueError(
                f"hyperparams.{key}: netcapture train sets it ({_SET_BY_TRAIN[key]}), "
                f"got {hp[key]!r}"
            )
    cls: Any = {"ppo": PPO, "sac": SAC}[algo]
    passed = ("self", *(k for k in _SET_BY_TRAIN if k != "policy"))
    _check_names("hyperparams", algo.upper(), cls.__init__, hp, passed)
    kwargs = hp.get("policy_kwargs")
    policy = cls.policy_aliases.get(hp["policy"]) if isinstance(hp["policy"], str) else None
    if isinstance(kwargs, dict) and policy is not None:
        # What SB3 passes the policy itself.
        own = ("self", "observation_space", "action_space", "lr_schedule")
        _check_names("hyperparams.policy_kwargs", policy.__name__, policy.__init__, kwargs, own)


def residual_gains(cfg: dict[str, Any]) -> Any:
    """The SMC (``agents.SMCGains``) a residual run acts through: its config's
    ``residual_smc``, the fields changed from ``agents.SMCGains``'s defaults (a run folder's
    ``config.yaml`` has all of them, resolved by :func:`load_config`). A config without the key
    is a run trained before it existed, on the SMC of that time: ``SMC_BEFORE_RESIDUAL_SMC``.
    A ValueError names the field for an unknown one or a value out of its range."""
    import dataclasses

    from agents import SMCGains

    raw = cfg["residual_smc"] if "residual_smc" in cfg else SMC_BEFORE_RESIDUAL_SMC
    raw = raw or {}
    names = sorted(f.name for f in dataclasses.fields(SMCGains))
    if not isinstance(raw, dict):
        raise ValueError(f"residual_smc: must be a mapping of agents.SMCGains fields, got {raw!r}")
    unknown = sorted(set(raw) - set(names))
    if unknown:
        from physics.params import did_you_mean_each

        hint = did_you_mean_each(unknown, names)
        raise ValueError(f"residual_smc: unknown field(s) {unknown}{hint}; the fields are {names}")
    try:
        return dataclasses.replace(SMCGains(), **raw)
    except (TypeError, ValueError) as err:
        raise ValueError(f"residual_smc.{err}") from None


def residual_of(cfg: dict[str, Any]) -> tuple[str, np.ndarray] | None:
    """A config's residual: (mode, speed) with mode one of ``RESIDUAL_MODES`` and speed its
    ``residual_speed`` (:func:`residual_speed`; used by the trajectory mode), or None; a
    ValueError naming the key for anything else. ``residual: true`` is ``thrust`` (the runs
    before the trajectory mode)."""
    v = cfg.get("residual", False)
    if v is False or v is None:
        return None
    mode = "thrust" if v is True else v
    if mode not in RESIDUAL_MODES:
        raise ValueError(
            f"residual: must be false, true or one of {list(RESIDUAL_MODES)}, got {v!r}"
        )
    return str(mode), residual_speed(cfg)


RESIDUAL_SPEED = 0.05
"""Default ``residual_speed`` [m/s per unit of action] of ``residual: trajectory``: an action of 1
on an actuator's z drags it at 0.09 m/s instead of the SMC's 0.04, -0.8 stops the drag."""


def residual_speed(cfg: dict[str, Any]) -> np.ndarray:
    """A config's ``residual_speed`` as (x, y, z) [m/s per unit of action], shape (3,): one
    number for all three axes or three numbers, each > 0; a ValueError naming the key else."""
    return _speed_xyz(cfg.get("residual_speed", RESIDUAL_SPEED), "residual_speed")


def _speed_xyz(raw: Any, name: str) -> np.ndarray:
    """``raw`` as (x, y, z) [m/s], shape (3,); a ValueError naming ``name`` if it is not one or
    three finite numbers > 0."""
    items = list(np.ravel(raw)) if isinstance(raw, (list, tuple, np.ndarray)) else [raw]
    number = (int, float, np.integer, np.floating)
    ok = len(items) in (1, 3) and all(
        isinstance(x, number) and not isinstance(x, bool) and np.isfinite(x) and x > 0
        for x in items
    )
    if not ok:
        raise ValueError(
            f"{name}: must be a number > 0 [m/s] or three of them (x, y, z), got {raw!r}"
        )
    return np.broadcast_to(np.asarray(items, dtype=np.float64), (3,)).copy()


# --- envs ----------------------------------------------------------------------------------------
def batched_env(env_id: str, num_envs: int, workers: int, env_kwargs: dict[str, Any]) -> Any:
    """The batched vector env as ``gym.make_vec(env_id, ..., vectorization_mode=
    "vector_entry_point")`` builds it, or, for ``workers`` > 1, the same batch over that many
    processes (``netcapture_env.ShardedNetCaptureVectorEnv``: the same episodes, bit for bit),
    given the registered time limit as ``make_vec`` gives it, so that the two configs are equal."""
    import gymnasium as gym

    import netcapture_env

    if workers <= 1:
        return gym.make_vec(
            env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **env_kwargs
        )
    if env_id != netcapture_env.ENV_ID:
        raise ValueError(f"workers: only {netcapture_env.ENV_ID} can be sharded, got {env_id!r}")
    limit = {"max_episode_steps": gym.spec(env_id).max_episode_steps}
    return netcapture_env.ShardedNetCaptureVectorEnv(
        num_envs=num_envs, workers=workers, **{**limit, **env_kwargs}
    )


def make_vec_env(cfg: dict[str, Any], *, seed: int):  # type: ignore[no-untyped-def]
    """The SB3 VecEnv of a config: the batched env (split over ``workers`` processes when
    that is above 1, see :func:`batched_env`), wrapped for residual policies."""
    from stable_baselines3.common.vec_env import VecMonitor

    from agents import SB3NetCaptureVecEnv

    vec = batched_env(
        cfg["env_id"], cfg["n_envs"], int(cfg.get("workers", 1)), dict(cfg.get("env", {}))
    )
    venv = SB3NetCaptureVecEnv(vec)
    venv.seed(seed)
    res = residual_of(cfg)
    if res is not None:
        venv = ResidualSMCVecEnv(venv, mode=res[0], speed=res[1], gains=residual_gains(cfg))
    # Episode returns and lengths for SB3's rollout/ep_rew_mean and ep_len_mean.
    return VecMonitor(venv)


def residual_action(amap: Any, smc_action: np.ndarray, own_action: np.ndarray) -> np.ndarray:
    """The env action of a residual policy: clip(F_smc + F_policy, +-max_thrust) per axis, both
    actions through the env's action map ``amap`` (``netcapture_env.ActionMap``)."""
    total = amap.thrust(smc_action) + amap.thrust(own_action)
    return amap.action(np.clip(total, -amap.max_thrust, amap.max_thrust))


def residual_env_action(
    smc: Any, obs: np.ndarray, own_action: np.ndarray, *, mode: str, speed: Any
) -> np.ndarray:
    """The env action of a residual policy whose action is ``own_action`` (B, 12): ``thrust``
    adds it to the SMC's thrust (``residual_action``), ``trajectory`` gives the SMC ``speed``
    [m/s] (one number, or (x, y, z)) times it, clipped to [-1, 1], as a reference velocity.
    ``smc``: an ``agents.SMCPolicy`` acting through the env's action map, reading the same
    observations."""
    own = np.asarray(own_action, dtype=np.float64)
    if mode == "trajectory":
        dv = np.asarray(speed, dtype=np.float64) * np.clip(own.reshape(-1, 4, 3), -1.0, 1.0)
        return np.asarray(smc.act(obs, reference_velocity=dv))
    return residual_action(smc.action_map, smc.act(obs), own)


def _residual_class():  # type: ignore[no-untyped-def]
    from gymnasium import spaces
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class _Residual(VecEnvWrapper):
        """A policy acting through the SMC (``residual_env_action``): its thrust added to the
        SMC's (``thrust``), or its action in [-1, 1]^12 moving the SMC's desired trajectory at up
        to ``speed`` m/s per axis (``trajectory``, whose action space is that box).

        The SMC (``agents.SMCPolicy``, the env's action map) reads the same observations; its
        per-env memory is reset with each finished episode.
        """

        def __init__(  # type: ignore[no-untyped-def]
            self, venv, mode: str = "thrust", speed: Any = RESIDUAL_SPEED, gains: Any = None
        ):
            space = None
            if mode == "trajectory":
                space = spaces.Box(-1.0, 1.0, venv.action_space.shape, np.float32)
            super().__init__(venv, action_space=space)
            from agents import SMCPolicy

            amap = venv.get_attr("config")[0].actions if hasattr(venv, "get_attr") else None
            self.smc = SMCPolicy(gains, action_map=amap)
            self.amap = self.smc.action_map
            self.mode, self.speed = mode, speed
            self._obs: np.ndarray | None = None

        def reset(self):  # type: ignore[no-untyped-def]
            self.smc.reset()
            self._obs = self.venv.reset()
            return self._obs

        def step_async(self, actions):  # type: ignore[no-untyped-def]
            assert self._obs is not None, "reset() first"
            own = np.asarray(actions)
            self.venv.step_async(
                residual_env_action(self.smc, self._obs, own, mode=self.mode, speed=self.speed)
            )

        def step_wait(self):  # type: ignore[no-untyped-def]
            obs, rew, dones, infos = self.venv.step_wait()
            if dones.any():
                self.smc.reset(dones)
            self._obs = obs
            return obs, rew, dones, infos

    return _Residual


def ResidualSMCVecEnv(  # type: ignore[no-untyped-def]
    venv, *, mode: str = "thrust", speed: Any = RESIDUAL_SPEED, gains: Any = None
):
    """Wrap an SB3 VecEnv of NetCapture-v0 so that actions are corrections to the SMC (``gains``,
    an ``agents.SMCGains``; None: its defaults): to its thrust (``mode="thrust"``) or to its
    desired trajectory (``"trajectory"``, ``speed`` [m/s] per unit of action, one number or
    (x, y, z)); see ``residual_env_action``."""
    if mode not in RESIDUAL_MODES:
        raise ValueError(f"mode: must be one of {list(RESIDUAL_MODES)}, got {mode!r}")
    return _residual_class()(venv, mode, _speed_xyz(speed, "speed"), gains)


# --- train ---------------------------------------------------------------------------------------
def _callbacks(  # type: ignore[no-untyped-def]
    run: Path,
    cfg: dict[str, Any],
    total: int,
    start: int,
    stop: dict[str, bool],
    progress: bool = True,
):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
    from tqdm.auto import tqdm

    class EnvMetrics(BaseCallback):
        """The env's figures per finished episode, averaged over each rollout, to TensorBoard;
        a tqdm bar; stops learning when asked (signal)."""

        def _on_training_start(self) -> None:
            n = self.training_env.num_envs
            self.fuel = np.zeros(n)
            self.first_env = np.full(n, np.nan)
            self.finished: list[dict[str, Any]] = []
            self.bar = tqdm(
                total=total, initial=start, desc="train", unit="step", disable=not progress
            )
            self.dt = float(self.training_env.get_attr("config")[0].control_period)

        def _on_step(self) -> bool:
            infos = self.locals.get("infos", [])
            dones = self.locals.get("dones", np.zeros(len(infos), bool))
            for i, info in enumerate(infos):
                th = info.get("thrust")
                if th is not None:
                    self.fuel[i] += float(np.abs(th).sum()) * self.dt
                if bool(dones[i]):
                    ep: dict[str, Any] = {k: float(info.get(k, np.nan)) for k in ENV_METRICS}
                    ep["success"] = float(bool(info.get("is_success", False)))
                    ep["fuel"] = self.fuel[i]
                    ep["reason"] = info.get("termination_reason") or "time_limit"
                    self.finished.append(ep)
                    self.fuel[i] = 0.0
            self.bar.update(len(infos))
            if self.bar.n > self.bar.total:
                # PPO ends on a whole rollout (n_steps x n_envs), past total_timesteps.
                self.bar.total = self.bar.n
            return not stop["now"]

        def _on_rollout_end(self) -> None:
            if not self.finished:
                return
            for k in (*ENV_METRICS, "success", "fuel"):
                self.logger.record(f"env/{k}", float(np.mean([e[k] for e in self.finished])))
            reasons: dict[str, int] = {}
            for e in self.finished:
                reasons[e["reason"]] = reasons.get(e["reason"], 0) + 1
            for r, c in reasons.items():
                self.logger.record(f"env/ended_{r}", c / len(self.finished))
            self.finished = []

        def _on_training_end(self) -> None:
            self.bar.close()

    every = max(1, cfg["checkpoint_every"] // cfg["n_envs"])
    ckpt = CheckpointCallback(every, str(run / "checkpoints"), name_prefix="model")
    return CallbackList([EnvMetrics(), ckpt])


def train_command(
    algo: str,
    *,
    runs: Path,
    exp: str | None,
    seed: int | None,
    overrides: list[str],
    resume: Path | None,
    progress: bool = True,
) -> int:
    """Train (or resume) a run; returns 0, also when stopped by Ctrl-C / SIGTERM. The env and
    the model are built before anything is written: a bad ``--set`` (an env field out of its
    range, a hyperparameter SB3 rejects) is a ValueError that leaves no run folder behind and
    a resumed run's config unchanged. ``seed`` None: 0 for a new run, the run's own with
    ``resume``, which keeps its algorithm, seed and folder name (a different ``algo``, ``seed``
    or any ``exp`` is refused, not ignored)."""
    import yaml
    from stable_baselines3 import PPO, SAC

    from physics.params import check_int

    algos: dict[str, Any] = {"ppo": PPO, "sac": SAC}
    if seed is not None:
        check_int("seed", seed, 0, SEED_MAX)
        seed = int(seed)  # numpy's integer taken, written to config.yaml as Python's
    if resume is not None:
        run = Path(resume)
        if not (run / "config.yaml").is_file():
            raise ValueError(f"resume: {run} is not a run folder (no config.yaml)")
        cfg = load_yaml((run / "config.yaml").read_text())
        # What names the run cannot change under it: the CLI's values would be dropped silently.
        if algo != cfg["algo"]:
            raise ValueError(
                f"algo: {run} is a {cfg['algo']} run; resume it with "
                f"netcapture train {cfg['algo']} --resume {run}"
            )
        if seed is not None and seed != int(cfg["seed"]):
            raise ValueError(f"seed: {run} was trained with seed {cfg['seed']}, got {seed}")
        if exp is not None:
            raise ValueError(f"exp: not with --resume ({run} keeps its name)")
        for item in overrides:
            key, _, text = item.partition("=")
            if key not in RESUMABLE:
                raise ValueError(
                    f"--set: with --resume only {list(RESUMABLE)} may change, got {item!r}"
                )
            cfg[key] = load_yaml(text)
        _check_counts(cfg)
        algo, seed = cfg["algo"], int(cfg["seed"])
    else:
        if exp is not None and not (_EXP_NAME.fullmatch(exp) and "__" not in exp):
            raise ValueError(
                "exp: must be letters, digits, '.', '-' or '_' (not starting with '.' or '-', "
                f"no '__', which separates the run folder's fields), got {exp!r}"
            )
        cfg = load_config(algo, overrides)
        seed = 0 if seed is None else seed
        cfg["seed"] = seed
        name = f"{cfg['env_id']}__{exp or algo}__{seed}__{int(time.time())}"
        run = Path(runs) / name
        if run.exists():
            raise ValueError(f"runs: {run} exists already (a run of the same second)")
        cfg["run"] = str(run)
    venv = make_vec_env(cfg, seed=seed)  # raises on a bad env field, before anything is written
    cls = algos[algo]
    if resume is not None:
        model = cls.load(str(_last_model(run)), env=venv, device="cpu")
        model.set_random_seed(seed)
    else:
        hp = copy.deepcopy(cfg["hyperparams"])
        policy = hp.pop("policy")
        if isinstance(hp.get("train_freq"), list):  # YAML's [N, unit]: SB3 takes a tuple
            hp["train_freq"] = tuple(hp["train_freq"])
        try:
            model = cls(policy, venv, seed=seed, device="cpu", tensorboard_log=str(run), **hp)
        except (TypeError, ValueError, AssertionError) as exc:  # SB3's checks of its arguments
            venv.close()
            raise ValueError(f"hyperparams: {algo.upper()} rejects them: {exc}") from None
    if resume is None:
        run.mkdir(parents=True)
    if resume is None or overrides:
        (run / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    total = int(cfg["total_timesteps"])
    start = int(model.num_timesteps)
    stop = {"now": False}

    def handler(signum, frame):  # type: ignore[no-untyped-def]
        stop["now"] = True

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if start < total:
            model.learn(
                total_timesteps=total - start,
                callback=_callbacks(run, cfg, total, start, stop, progress),
                reset_num_timesteps=False,
                tb_log_name="tb",
                progress_bar=False,
            )
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    ckpt = run / "checkpoints" / f"model_{model.num_timesteps}_steps.zip"
    ckpt.parent.mkdir(exist_ok=True)
    model.save(str(ckpt))
    model.save(str(run / "model.zip"))
    venv.close()
    learning_curve(run)
    state = "stopped" if stop["now"] else "done"
    past = ""
    if model.num_timesteps > total and model.num_timesteps > start:
        # SB3 checks total_timesteps only between rollouts: say why the count is past it.
        unit = (
            f"PPO collects n_steps x n_envs = {model.n_steps * venv.num_envs} steps a rollout"
            if algo == "ppo"
            else f"{algo.upper()} steps its {venv.num_envs} envs together"
        )
        past = f" (total_timesteps {total}: {unit})"
    print(f"train: {state} at {model.num_timesteps} steps{past}; run folder {run}", file=sys.stderr)
    print(str(run))
    return 0


CURVE_TAGS = (
    ("rollout/ep_rew_mean", "episode return"),
    ("env/success", "success rate (training episodes)"),
    ("env/envelopment", "final envelopment"),
    ("env/max_tension", "max tension [N]"),
)


def learning_curve(run: Path) -> list[str]:
    """``learning_curve.csv`` and ``learning_curve.png`` of a run from its TensorBoard events:
    the env's per-episode figures and SB3's episode return against the env steps."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    series: dict[str, list[tuple[int, float]]] = {tag: [] for tag, _ in CURVE_TAGS}
    for events in sorted(run.glob("tb_*")):
        acc = EventAccumulator(str(events))
        acc.Reload()
        have = set(acc.Tags().get("scalars", []))
        for tag in series:
            if tag in have:
                series[tag] += [(e.step, e.value) for e in acc.Scalars(tag)]
    tags = [(tag, label) for tag, label in CURVE_TAGS if series[tag]]
    if not tags:
        return []
    with open(run / "learning_curve.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["tag", "step", "value"])
        for tag, pts in series.items():
            for step, value in sorted(pts):
                w.writerow([tag, step, value])
    _curve_figure(series, tags, run.name).savefig(run / "learning_curve.png", dpi=100)
    return ["learning_curve.csv", "learning_curve.png"]


def _curve_figure(
    series: dict[str, list[tuple[int, float]]], tags: list[tuple[str, str]], title: str
) -> Any:
    """One panel per tag of (env steps, value) points (a matplotlib ``Figure``, Agg canvas)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.0 * len(tags), 3.2))
    FigureCanvasAgg(fig)
    axs = fig.subplots(1, len(tags), squeeze=False)
    for ax, (tag, label) in zip(axs[0], tags, strict=True):
        pts = sorted(series[tag])
        # Markers on short runs: a run of one rollout has one point, which a bare line does
        # not draw (its panels were empty).
        style = {"marker": "o", "markersize": 3} if len(pts) < 50 else {}
        ax.plot([p[0] for p in pts], [p[1] for p in pts], **style)
        if tag == "env/success":
            ax.set_ylim(-0.03, 1.03)
        ax.set(xlabel="env steps", title=label)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


def _last_model(run: Path, field: str = "resume") -> Path:
    """The run's last checkpoint, else its model.zip; a ValueError naming ``field`` if it has
    neither."""
    cks = sorted(
        (run / "checkpoints").glob("model_*_steps.zip"),
        key=lambda p: int(p.stem.split("_")[1]),
    )
    if cks:
        return cks[-1]
    if (run / "model.zip").is_file():
        return run / "model.zip"
    raise ValueError(f"{field}: no model in {run} (checkpoints/ or model.zip)")


# --- evaluate ------------------------------------------------------------------------------------
@dataclass
class EvalResult:
    """Per-episode figures of one policy on the suite."""

    policy: str
    episodes: list[dict[str, Any]] = field(default_factory=list)


_NOT_COMPARED = (
    "failure_penalty",
    "action_map",
    "action_limit",
    "render_width",
    "render_height",
    # The suite's own: which episodes, how long, and what counts as a success.
    "scenario",
    "max_episode_steps",
    "max_time",
    "terminate_on_success",
    "success_radius",
)


def training_env_mismatch(run_env: dict[str, Any], config: Any) -> list[str]:
    """The fields of a model's training env (its run's ``env`` overrides) that the suite's env
    (``config``, a ``netcapture_env.NetCaptureConfig``) sets otherwise, as "key=trained (the
    suite: value)": the model is evaluated on other physics, observations or debris than it was
    trained on. A field the run did not override was trained at its default: where the suite
    sets it otherwise (``--env youngs_modulus=3.6e9`` on the shipped policy) it is named as
    "key=default, the default (the suite: value)". Not compared: the reward weights (``w_*``,
    ``failure_penalty``), the action map (``evaluate`` applies the model's own), the render size
    and the suite's own fields (scenario, episode length, success)."""

    def norm(v: Any) -> Any:
        v = getattr(v, "value", v)  # an enum as its value
        return tuple(norm(x) for x in v) if isinstance(v, (list, tuple)) else v

    def compared(key: str) -> bool:
        return not key.startswith("w_") and key not in _NOT_COMPARED

    out = []
    for key, trained in sorted(run_env.items()):
        if not compared(key):
            continue
        suite = getattr(config, key, None)
        if norm(suite) != norm(trained):
            out.append(f"{key}={trained!r} (the suite: {suite!r})")
    defaults = type(config)()
    for f in sorted(dataclasses.fields(config), key=lambda f: f.name):
        # n_shapes: the paper suites' preset library (the paper's one shape), by design.
        if f.name in run_env or not compared(f.name) or f.name == "n_shapes":
            continue
        default, suite = getattr(defaults, f.name), getattr(config, f.name)
        if norm(suite) != norm(default):
            out.append(f"{f.name}={default!r}, the default (the suite: {suite!r})")
    return out


def _actor(spec: str, seed: int):  # type: ignore[no-untyped-def]
    """(name, act(obs) -> action, reset(mask), residual, action map, training env) for a policy
    spec: smc, passive, random, or a model path (a run folder or a .zip; residual if its run's
    config says so: residual is then (mode, residual_speed, the SMC's gains from
    :func:`residual_gains`), else None). The action map is the
    one the model was trained with (its run's ``env.action_map`` and ``env.action_limit``), None
    for the hand-written policies, which act for the env's; the training env is the run's
    ``env`` overrides (None for those policies and for a model without its run's config: not
    known, so not compared)."""
    from agents import make_policy
    from netcapture_env import ActionMap, NetCaptureConfig

    if spec in ("smc", "passive", "random") or spec.startswith(("smc:", "random:")):
        pol = make_policy(spec, seed=seed)
        return spec, pol.act, pol.reset, None, None, None
    path = SHIPPED if spec == "shipped" else Path(spec)
    if path.is_dir() and path.name == "checkpoints" and (path.parent / "config.yaml").is_file():
        path = _last_model(path.parent, "policy")  # a run's checkpoints folder: its last one
    # The run's config says whether it is residual: beside model.zip, or one folder up for a
    # checkpoint (run/checkpoints/model_N_steps.zip).
    cfg_path = path / "config.yaml" if path.is_dir() else path.parent / "config.yaml"
    if not path.is_dir() and path.parent.name == "checkpoints":
        cfg_path = path.parent.parent / "config.yaml"
    if path.is_dir():
        path = path / "model.zip" if (path / "model.zip").is_file() else _last_model(path, "policy")
    if not path.is_file():
        raise ValueError(
            f"policy: {spec!r} is neither smc, passive, random, random:sigma=S, smc:KEY=VALUE,... "
            "nor a saved model"
        )
    algo, residual = None, None
    env_cfg: dict[str, Any] = {}
    trained_env: dict[str, Any] | None = None
    if cfg_path.is_file():
        c = load_yaml(cfg_path.read_text())
        algo, res = c.get("algo"), residual_of(c)
        if res is not None:
            residual = (*res, residual_gains(c))
        env_cfg = trained_env = c.get("env") or {}
    amap = ActionMap(
        env_cfg.get("action_map", NetCaptureConfig.action_map), env_cfg.get("action_limit")
    )
    from stable_baselines3 import PPO, SAC

    known: dict[str, Any] = {"ppo": PPO, "sac": SAC}
    cls = known.get(algo or "")
    model: Any = None
    candidates: list[Any] = [cls] if cls else [PPO, SAC]
    for candidate in candidates:
        try:
            model = candidate.load(str(path), device="cpu")
            break
        except Exception:  # a zip of the other algorithm: try the next
            continue
    if model is None:
        raise ValueError(f"policy: could not load {path} as a PPO or SAC model")

    def act(obs: np.ndarray) -> np.ndarray:
        a, _ = model.predict(obs, deterministic=True)
        return np.asarray(a)

    label = "shipped" if spec == "shipped" else spec.rstrip("/").split("/")[-1]
    kind = {None: "", "thrust": " (residual)", "trajectory": " (trajectory residual)"}
    name = label + kind[residual[0] if residual else None]
    return name, act, (lambda mask=None: None), residual, amap, trained_env


def _merged(info: dict[str, Any], done: np.ndarray, key: str) -> np.ndarray:
    """A step figure per env: the finished episodes' from ``final_info`` (same-step autoreset)."""
    v = np.asarray(info[key])
    if not done.any():
        return v
    fin = np.asarray(info["final_info"][key])
    shape = (-1,) + (1,) * (v.ndim - 1)
    return np.where(done.reshape(shape), fin, v)


def _paper_suite_kwargs(scenario: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The env keyword arguments of a paper scenario's suite: the scenario, run for the paper's
    run length (20 s for a and d, 22.5 s for b and c, as ``netcapture paper`` runs them), not the
    registered 12 s of the env's episodes, unless ``env_kwargs`` sets a length of its own
    (``max_episode_steps`` or ``max_time``). Why: the SMC's despin twist dips a's envelopment below
    the threshold at 12 s, before its bag closes again (``agents.SMCGains``), and the paper
    measures its captures at the end of these run lengths. The length is the env preset's own
    (``NetCaptureConfig.paper``, whose ``max_time`` is ``physics.Scenario.duration``), given as
    ``max_episode_steps`` because ``make_vec`` would otherwise pass the registered 240."""
    from netcapture_env import NetCaptureConfig

    kw: dict[str, Any] = {"scenario": scenario}
    if not {"max_episode_steps", "max_time"} & set(env_kwargs):
        timing = {k: env_kwargs[k] for k in ("control_period",) if k in env_kwargs}
        kw["max_episode_steps"] = NetCaptureConfig.paper(scenario, **timing).episode_steps
    return kw


def _omega(obs: Any) -> np.ndarray:
    """The debris' angular velocity, world frame [rad/s], from a flat observation (..., OBS_DIM)
    or a dict one: shape (..., 3)."""
    from netcapture_env import OBS_SLICES

    if isinstance(obs, dict):
        return np.asarray(obs["debris_omega"], dtype=np.float64)
    return np.asarray(obs, dtype=np.float64)[..., OBS_SLICES["debris_omega"]]


def _run_suite(
    actor: tuple, *, episodes: int, seed: int, env_kwargs: dict[str, Any], workers: int = 1
) -> EvalResult:
    """One policy (``actor``: what :func:`_actor` returns for its spec) on the suite: the
    paper's four scenarios, then ``episodes`` random ones (over up to ``workers`` processes,
    ``netcapture_env.ShardedNetCaptureVectorEnv``: the same episodes, bit for bit)."""
    from agents import SMCPolicy

    name, act, reset, residual, own_map, trained_env = actor
    result = EvalResult(name)
    suites: list[tuple[str, dict[str, Any], int]] = [
        (p, _paper_suite_kwargs(p, env_kwargs), 1)
        for p in ("paper-a", "paper-b", "paper-c", "paper-d")
    ]
    if episodes:
        suites.append(("random", {}, episodes))
    check_env = trained_env is not None  # a run's model: once, on the first suite's env
    # A model trained on the dict observation is evaluated on it (the layout changes no physics);
    # the hand-written policies read the flat one.
    own_obs = {} if trained_env is None else {"obs_mode": trained_env.get("obs_mode", "flat")}
    for label, kw, n in suites:
        vec = batched_env("NetCapture-v0", n, min(workers, n), {**own_obs, **env_kwargs, **kw})
        cfg = vec.config
        if check_env:
            check_env = False
            differ = training_env_mismatch(trained_env, cfg)
            if differ:
                warnings.warn(
                    f"evaluate: {name} was trained with env {', '.join(differ)}; it is evaluated "
                    "on the suite's env (pass --env KEY=VALUE to evaluate on its own)",
                    stacklevel=2,
                )
        amap = cfg.actions
        smc = SMCPolicy(residual[2], action_map=amap) if residual else None
        # A trajectory residual's action is a reference velocity, not thrust: no action map.
        traj = residual is not None and residual[0] == "trajectory"
        obs, _ = vec.reset(seed=[seed + i for i in range(n)])
        spin0 = np.linalg.norm(_omega(obs), axis=-1)
        reset()
        live = np.ones(n, bool)  # only each env's first episode counts
        fuel = np.zeros(n)
        t_env = np.full(n, np.nan)
        max_t = np.zeros(n)
        max_f = np.zeros(n)
        eps: list[dict[str, Any] | None] = [None] * n
        for _ in range(cfg.episode_steps):
            a = np.asarray(act(obs), dtype=np.float64).reshape(n, 12)
            if own_map is not None and own_map != amap and not traj:
                # A model trained with another action map: the thrust it asks for, as this
                # env's action.
                a = amap.action(own_map.thrust(a)).astype(np.float64)
            if smc is not None and residual is not None:
                a = residual_env_action(smc, obs, a, mode=residual[0], speed=residual[1])
            obs, _, term, trunc, info = vec.step(a.astype(np.float32))
            done = term | trunc
            fuel += np.where(live, np.abs(_merged(info, done, "thrust")).sum(axis=(1, 2)), 0.0)
            max_t = np.where(live, np.maximum(max_t, _merged(info, done, "max_tension")), max_t)
            mf = _merged(info, done, "max_contact_force")
            max_f = np.where(live, np.maximum(max_f, mf), max_f)
            envl = _merged(info, done, "envelopment")
            hit = live & np.isnan(t_env) & (envl >= cfg.enveloped_threshold)
            t_env[hit] = _merged(info, done, "time")[hit]
            for i in np.flatnonzero(done & live):
                fin = info["final_info"]
                omega = _omega(info["final_obs"][i])
                eps[i] = {
                    "suite": label,
                    "episode": label if n == 1 else f"{label}-{seed + i}",
                    "success": bool(fin["is_success"][i]),
                    "initial_spin_rad_s": float(spin0[i]),
                    "time_to_envelop_s": float(t_env[i]),
                    "max_tension_N": float(max_t[i]),
                    "max_contact_force_N": float(max_f[i]),
                    "final_open_area_cm2": float(fin["open_area"][i]) * 1e4,
                    "residual_spin_rad_s": float(np.linalg.norm(omega)),
                    "fuel_Ns": float(fuel[i] * cfg.control_period),
                    "ended": fin["termination_reason"][i] or "time_limit",
                }
            live &= ~done
            if not live.any():
                break
        vec.close()
        result.episodes += [e for e in eps if e is not None]
    return result


FIGURES = (
    ("success", "success rate"),
    ("time_to_envelop_s", "time to envelop [s]"),
    ("max_tension_N", "max tension [N]"),
    ("max_contact_force_N", "max contact force [N]"),
    ("final_open_area_cm2", "final opening area [cm^2]"),
    ("residual_spin_rad_s", "residual spin [rad/s]"),
    ("fuel_Ns", "fuel [N s]"),
)


def _summary(res: EvalResult, suite: str) -> dict[str, Any]:
    eps = [e for e in res.episodes if (e["suite"] == "random") == (suite == "random")]
    out: dict[str, Any] = {"policy": res.policy, "suite": suite, "episodes": len(eps)}
    for key, _ in FIGURES:
        v = np.array([float(e[key]) for e in eps], dtype=float)
        v = v[np.isfinite(v)]
        out[key] = float(v.mean()) if v.size else None
        out[key + "_std"] = float(v.std()) if v.size else None
    # The fastest debris captured (the training issue's "largest spin captured"): the largest
    # initial spin among the suite's successful episodes, None if none succeeded.
    won = [float(e["initial_spin_rad_s"]) for e in eps if e["success"]]
    out["largest_spin_captured_rad_s"] = max(won) if won else None
    reasons: dict[str, int] = {}
    for e in eps:
        if not e["success"]:
            reasons[e["ended"]] = reasons.get(e["ended"], 0) + 1
    out["failures"] = reasons
    return out


def evaluate_command(
    policies: list[str],
    *,
    episodes: int,
    seed: int,
    out: Path,
    as_json: bool,
    plots: bool,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = True,
    workers: int = 1,
) -> int:
    """Evaluate each policy on the same seeded suite; table on stdout (or JSON), CSV, JSON and
    plots in ``out``. ``workers`` > 1 splits the random episodes over that many processes (the
    same episodes, bit for bit)."""
    from tqdm.auto import tqdm

    if not policies:
        raise ValueError("policies: give at least one (smc, passive, random or a model path)")
    for k, spec in enumerate(policies):
        if spec in policies[:k]:  # the same suite again: twice the time for a duplicate row
            raise ValueError(f"policies: {spec} is given twice")
    from physics.params import check_int

    # Named here, before any policy loads (seed=-1 got numpy's "expected non-negative
    # integer", episodes=True was taken as 1); numpy's integers are taken, and written to
    # evaluation.json as Python's.
    check_int("episodes", episodes, 0)
    check_int("seed", seed, 0, SEED_MAX)
    check_int("workers", workers, 1)
    episodes, seed, workers = int(episodes), int(seed), int(workers)
    _check_env_kwargs(env_kwargs or {}, option="--env")
    if "scenario" in (env_kwargs or {}):
        # The suite is its scenarios: --env scenario=paper-a ran paper-a as every "random" episode.
        raise ValueError(
            "--env: scenario is the suite's own (the paper's four and --episodes random ones); "
            "for one scenario use netcapture paper --scenario or netcapture simulate --scenario"
        )
    if "obs_mode" in (env_kwargs or {}):
        # Each policy reads its own: a model the one it was trained on, the others the flat one.
        raise ValueError(
            "--env: obs_mode is each policy's own (a model's from its run's config; the flat "
            "observation for smc, passive and random)"
        )
    if out.exists() and not out.is_dir():
        raise ValueError(f"out: {out} is a file, not a folder")
    # Every spec loads before the first suite runs: a typo is named at once, not an hour in.
    actors = [_actor(spec, seed) for spec in policies]
    results = []
    for actor in tqdm(actors, desc="evaluate", unit="policy", disable=not progress):
        results.append(
            _run_suite(
                actor, episodes=episodes, seed=seed, env_kwargs=env_kwargs or {}, workers=workers
            )
        )
    suites = ["paper"] + (["random"] if episodes else [])
    rows = [_summary(r, s) for s in suites for r in results]
    out.mkdir(parents=True, exist_ok=True)  # only now: a policy that fails to load writes nothing
    with open(out / "episodes.csv", "w", newline="") as fh:
        keys = ["policy", *results[0].episodes[0].keys()]
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in results:
            for e in r.episodes:
                w.writerow({"policy": r.policy, **e})
    with open(out / "summary.csv", "w", newline="") as fh:
        keys = [k for k in rows[0] if k != "failures"] + ["failures"]
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for row in rows:
            w.writerow({**row, "failures": json.dumps(row["failures"], sort_keys=True)})
    data = {
        "seed": seed,
        "episodes_random": episodes,
        "command": " ".join(sys.argv),
        "summary": rows,
        "episodes": {r.policy: r.episodes for r in results},
    }
    (out / "evaluation.json").write_text(json.dumps(data, indent=2, default=float))
    table = _eval_table(rows)
    (out / "evaluation.md").write_text(table + "\n")
    if plots:
        _eval_plots(out, rows, suites)
    if as_json:
        print(json.dumps(data, indent=2, default=float))
    else:
        print(table)
        files = "evaluation.md, evaluation.json, summary.csv, episodes.csv"
        print(f"evaluate: wrote {files}{', evaluation.png' if plots else ''} to {out}")
    return 0


def _eval_table(rows: list[dict[str, Any]]) -> str:
    head = ["policy", "suite", "episodes"] + [label for _, label in FIGURES]
    head += ["largest spin captured [rad/s]", "failures"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["policy"], r["suite"], str(r["episodes"])]
        for key, _ in FIGURES:
            m, sd = r[key], r[key + "_std"]
            cells.append("-" if m is None else f"{m:.3g} +- {sd:.2g}")
        top = r["largest_spin_captured_rad_s"]
        cells.append("-" if top is None else f"{top:.3g}")
        fails = ", ".join(f"{k} {v}" for k, v in sorted(r["failures"].items())) or "-"
        lines.append("| " + " | ".join([*cells, fails]) + " |")
    return "\n".join(lines)


def _eval_plots(out: Path, rows: list[dict[str, Any]], suites: list[str]) -> None:
    fig = _eval_figure(rows, suites)
    fig.savefig(out / "evaluation.png", dpi=100)


def _eval_figure(rows: list[dict[str, Any]], suites: list[str]) -> Any:
    """One bar chart per figure and suite (a matplotlib ``Figure``, drawn on the Agg canvas)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    names = list(dict.fromkeys(r["policy"] for r in rows))  # one colour per policy, in order
    legend_rows = -(-len(names) // 3)
    legend_h = 0.3 * legend_rows + 0.2  # [in]
    fig = Figure(figsize=(3.0 * len(FIGURES), 3.0 * len(suites) + legend_h))
    FigureCanvasAgg(fig)
    axs = fig.subplots(len(suites), len(FIGURES), squeeze=False)
    for si, suite in enumerate(suites):
        sub = [r for r in rows if r["suite"] == suite]
        for fi, (key, label) in enumerate(FIGURES):
            ax = axs[si, fi]
            m = np.array([np.nan if r[key] is None else r[key] for r in sub], dtype=float)
            sd = np.array([0.0 if r[key + "_std"] is None else r[key + "_std"] for r in sub])
            # Mean +- std, kept within what the figure can be (every one is >= 0, a rate <= 1):
            # a bar's whisker below zero read as a negative spin or force.
            top = 1.0 if key == "success" else np.inf
            err = np.nan_to_num(np.stack([np.minimum(sd, m), np.minimum(sd, top - m)]))
            colors = [f"C{names.index(r['policy']) % 10}" for r in sub]
            ax.bar(range(len(sub)), m, yerr=err, color=colors)
            # The policies in one legend below, not as tick labels: long specs such as
            # smc:bag_depth=none,despin_gain=none,drag_speed=0.06 squeezed the panels.
            ax.set_xticks([])
            # A rate of 0 or a figure with no value (no episode enveloped: no time to envelop)
            # drew no bar, on an axis of [-0.05, 0.05], which read as a plotting failure.
            if key == "success":
                ax.set_ylim(0.0, 1.05)
            elif np.isnan(m).all():
                ax.set_ylim(0.0, 1.0)
                ax.set_yticks([])
            ax.set_xlim(-0.6, len(sub) - 0.4)  # the bars' place, also where none is drawn
            for i in np.flatnonzero(np.isnan(m)):
                ax.text(i, 0.0, "none" if key == "time_to_envelop_s" else "-", ha="center",
                        va="bottom", fontsize=8)  # fmt: skip
            ax.set_title(f"{label}\n({suite})", fontsize=8)
    handles = [Patch(color=f"C{i % 10}", label=n) for i, n in enumerate(names)]
    fig.legend(handles=handles, loc="lower center", ncols=min(3, len(names)), fontsize=8)
    fig.tight_layout(rect=(0.0, legend_h / fig.get_figheight(), 1.0, 1.0))
    return fig
