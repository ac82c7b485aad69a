"""Policies for NetCapture-v0: the paper's sliding-mode controller, baselines, and the glue that
runs them in the physics loop or under Stable-Baselines3.

    from agents import SMCPolicy
    policy = SMCPolicy()
    action = policy.act(obs)          # (120,) -> (12,) or (B, 120) -> (B, 12): env actions
    thrust = policy.action_map.thrust(action)   # [N], through NetCapture-v0's action map

``agents.sb3_vec_env.SB3NetCaptureVecEnv`` needs stable-baselines3 and is imported lazily.
"""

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
    PassivePolicy,
    Policy,
    RandomPolicy,
    SMCGains,
    SMCPolicy,
    SMCTrajectory,
)

__all__ = [
    "CONTRACT_LAYOUT",
    "PassivePolicy",
    "Policy",
    "PolicyController",
    "RandomPolicy",
    "SB3NetCaptureVecEnv",
    "SMCGains",
    "SMCPolicy",
    "SMCTrajectory",
    "build_observation",
    "layout_slices",
    "make_policy",
    "obs_slices",
    "tether_force",
]


def make_policy(name: str, *, seed: int | None = 0, action_map: Any = None) -> Policy:
    """``smc``, ``passive`` or ``random``, acting through ``action_map`` (a
    ``netcapture_env.ActionMap``; None: the env's default); ValueError names the choices
    otherwise."""
    if name == "smc":
        return SMCPolicy(action_map=action_map)
    if name == "passive":
        return PassivePolicy(action_map)
    if name == "random":
        return RandomPolicy(seed, action_map)
    raise ValueError(f"policy: must be one of ['passive', 'random', 'smc'], got {name!r}")


def __getattr__(name: str):  # type: ignore[no-untyped-def]
    if name == "SB3NetCaptureVecEnv":
        from agents.sb3_vec_env import SB3NetCaptureVecEnv

        return SB3NetCaptureVecEnv
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
