"""Policies for NetCapture-v0: the paper's sliding-mode controller, baselines, and the glue that
runs them in the physics loop or under Stable-Baselines3.

    from agents import SMCPolicy
    policy = SMCPolicy()
    action = policy.act(obs)          # (120,) -> (12,) or (B, 120) -> (B, 12), in [-1, 1]

``agents.sb3_vec_env.SB3NetCaptureVecEnv`` needs stable-baselines3 and is imported lazily.
"""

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


def make_policy(name: str, *, seed: int | None = 0) -> Policy:
    """``smc``, ``passive`` or ``random``; ValueError names the choices otherwise."""
    if name == "smc":
        return SMCPolicy()
    if name == "passive":
        return PassivePolicy()
    if name == "random":
        return RandomPolicy(seed)
    raise ValueError(f"policy: must be one of ['passive', 'random', 'smc'], got {name!r}")


def __getattr__(name: str):  # type: ignore[no-untyped-def]
    if name == "SB3NetCaptureVecEnv":
        from agents.sb3_vec_env import SB3NetCaptureVecEnv

        return SB3NetCaptureVecEnv
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
