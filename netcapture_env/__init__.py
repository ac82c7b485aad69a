"""NetCapture-v0: capturing tumbling space debris with a thruster-driven flexible net.

Importing this package registers ``NetCapture-v0`` with Gymnasium (also reachable as
``"netcapture_env:NetCapture-v0"`` without importing it first)::

    import gymnasium as gym
    import netcapture_env

    env = gym.make("NetCapture-v0")                        # random scenarios
    env = gym.make("NetCapture-v0", scenario="paper-a", control_period=0.1)
    venv = gym.make_vec("NetCapture-v0", num_envs=64, vectorization_mode="vector_entry_point")
    venv = gym.make_vec("NetCapture-v0", num_envs=64, vectorization_mode="vector_entry_point",
                        autoreset_mode="NextStep")  # for Gymnasium's stateful vector wrappers
    venv = netcapture_env.ShardedNetCaptureVectorEnv(num_envs=64, workers=4)  # on 4 cores

Depends on physics, gymnasium, numpy and matplotlib (for rendering, imported when rendering);
imageio (the ``render`` extra) only for recording episodes.
"""

from gymnasium.envs.registration import register, registry

from netcapture_env.actions import ActionMap
from netcapture_env.config import NetCaptureConfig
from netcapture_env.core import (
    OBS_DIM,
    OBS_SLICES,
    REWARD_TERMS,
    TERMINATION_REASONS,
    NetCaptureCore,
    get_model,
)
from netcapture_env.env import NetCaptureEnv
from netcapture_env.rendering import record_episode
from netcapture_env.sharded import ShardedNetCaptureVectorEnv
from netcapture_env.vector import NetCaptureVectorEnv

__all__ = [
    "ENV_ID",
    "MAX_EPISODE_STEPS",
    "OBS_DIM",
    "OBS_SLICES",
    "REWARD_TERMS",
    "TERMINATION_REASONS",
    "ActionMap",
    "NetCaptureConfig",
    "NetCaptureCore",
    "NetCaptureEnv",
    "NetCaptureVectorEnv",
    "ShardedNetCaptureVectorEnv",
    "get_model",
    "record_episode",
]

ENV_ID = "NetCapture-v0"
MAX_EPISODE_STEPS = NetCaptureConfig().episode_steps
"""Registered time limit (240 steps of 0.05 s = 12 s)."""

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="netcapture_env.env:NetCaptureEnv",
        vector_entry_point="netcapture_env.vector:NetCaptureVectorEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )
