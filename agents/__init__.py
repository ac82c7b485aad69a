"""Policies for NetCapture-v0: the paper's sliding-mode controller, baselines, and the glue that
runs them in the physics loop or under Stable-Baselines3.

    from agents import SMCPolicy
    policy = SMCPolicy()
    action = policy.act(obs)          # (120,) -> (12,) or (B, 120) -> (B, 12): env actions
    thrust = policy.action_map.thrust(action)   # [N], through NetCapture-v0's action map

``agents.sb3_vec_env.SB3NetCaptureVecEnv`` (one batched env in process) and
``agents.sharded_vec_env.ShardedVecEnv`` (one batch split over worker processes) need
stable-baselines3 and are imported lazily.
"""

import dataclasses
from typing import Any

from agents.observation import (
    CONTRACT_LAYOUT,
    PolicyController,
    build_observation,
    layout_slices,
    obs_slices,
    tether_force,
)
from agents.policies import (
    DespinAxes,
    PassivePolicy,
    Policy,
    RandomPolicy,
    SMCGains,
    SMCPolicy,
    SMCTrajectory,
)

__all__ = [
    "CONTRACT_LAYOUT",
    "DespinAxes",
    "PassivePolicy",
    "Policy",
    "PolicyController",
    "RandomPolicy",
    "SB3NetCaptureVecEnv",
    "SMCGains",
    "SMCPolicy",
    "SMCTrajectory",
    "ShardedVecEnv",
    "build_observation",
    "layout_slices",
    "make_policy",
    "obs_slices",
    "smc_gains",
    "tether_force",
]


def make_policy(name: str, *, seed: int | None = 0, action_map: Any = None) -> Policy:
    """``smc``, ``passive``, ``random`` or ``random:sigma=S`` (normal actions, ``RandomPolicy``),
    acting through ``action_map`` (a
    ``netcapture_env.ActionMap``; None: the env's default); ValueError names the choices
    otherwise.

    ``smc:KEY=VALUE,...`` is the SMC with those ``SMCGains`` fields changed, e.g.
    ``smc:drag_speed=0.06`` (numbers, ``true``/``false`` for ``cancel_tether``, a
    ``SMCTrajectory`` value for ``trajectory``, a ``DespinAxes`` value for ``despin_axes``);
    an unknown field or a value out of its range raises a ValueError naming it."""
    if name.startswith("smc:"):
        return SMCPolicy(gains=smc_gains(name[len("smc:") :]), action_map=action_map)
    if name == "smc":
        return SMCPolicy(action_map=action_map)
    if name == "passive":
        return PassivePolicy(action_map)
    if name == "random":
        return RandomPolicy(seed, action_map)
    if name.startswith("random:"):
        key, eq, text = (part.strip() for part in name[len("random:") :].partition("="))
        try:
            sigma = float(text) if key == "sigma" and eq else None
        except ValueError:
            sigma = None
        if sigma is None:
            raise ValueError(
                f"policy: {name!r}: expected random:sigma=S (S > 0, the actions' standard "
                "deviation in action units)"
            )
        try:
            return RandomPolicy(seed, action_map, sigma=sigma)
        except ValueError as e:
            raise ValueError(f"policy: {name}: {e}") from None
    raise ValueError(
        "policy: must be one of ['passive', 'random', 'smc'], random:sigma=S or "
        f"smc:KEY=VALUE,..., got {name!r}"
    )


def smc_gains(spec: str, *, field: str = "policy", **options: Any) -> SMCGains:
    """``SMCGains`` with the fields of ``spec``, ``"KEY=VALUE,KEY=VALUE"``, and ``options``
    (fields a command sets with options of its own, e.g. ``--trajectory``) changed from the
    defaults (see :func:`make_policy`); a field in both is refused. ``field`` names the option
    in the errors: ``"policy"`` for a policy ``smc:KEY=VALUE,...`` (``policy: smc:drag: ...``),
    ``"smc"`` for a command's ``--smc KEY=VALUE,...`` (``smc: ...``, ``smc.drag_speed: ...``, as
    ``--net`` names ``net.youngs_modulus``)."""
    from physics.params import key_values

    fields = {f.name: f for f in dataclasses.fields(SMCGains)}
    policy = field == "policy"
    # An error of the whole spec names it; the spec is the policy's label in every table.
    given = key_values(spec, f"policy: smc:{spec}" if policy else field, fields)
    changes: dict[str, Any] = {}
    for key, text in given.items():
        named = f"policy: smc:{key}" if policy else f"{field}.{key}"  # an error of one value
        if key in ("trajectory", "despin_axes"):
            changes[key] = text
        elif "None" in str(fields[key].type) and text.lower() == "none":
            changes[key] = None
        elif key == "cancel_tether":
            if text.lower() not in ("true", "false"):
                raise ValueError(f"{named}: must be true or false, got {text!r}")
            changes[key] = text.lower() == "true"
        else:
            try:
                changes[key] = float(text)
            except ValueError:
                raise ValueError(f"{named}: must be a number, got {text!r}") from None
    for key, value in options.items():
        if key in changes:  # either would have to win silently, and the report would name both
            raise ValueError(f"{key}: given twice (--{key} {value} and in --smc {spec}); give one")
    try:
        return dataclasses.replace(SMCGains(), **changes, **options)  # SMCGains checks each range
    except ValueError as e:
        # SMCGains names the field ("drag_speed: must be ..."); a value from the spec is named as
        # the spec's others are (smc.drag_speed), one from a command's own option as it is.
        key = str(e).partition(":")[0]
        if key not in changes:
            raise
        raise ValueError(f"policy: smc:{e}" if policy else f"{field}.{e}") from None


def __getattr__(name: str):  # type: ignore[no-untyped-def]
    if name == "SB3NetCaptureVecEnv":
        from agents.sb3_vec_env import SB3NetCaptureVecEnv

        return SB3NetCaptureVecEnv
    if name == "ShardedVecEnv":
        from agents.sharded_vec_env import ShardedVecEnv

        return ShardedVecEnv
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
