"""NetCapture-v0: the single Gymnasium environment (a batch of one of :class:`NetCaptureCore`)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import Env, logger, spaces

from netcapture_env.config import NetCaptureConfig
from netcapture_env.core import (
    _DICT_BOUNDS,
    OBS_DIM,
    OBS_HIGH,
    OBS_LOW,
    NetCaptureCore,
    check_render_mode,
    check_reset_options,
    dict_shapes,
    warn_untested_step,
)

__all__ = ["NetCaptureEnv", "make_spaces"]


def make_spaces(config: NetCaptureConfig) -> tuple[spaces.Space, spaces.Box]:
    """(observation_space, action_space) of one env, without building the model."""
    high = config.actions.high
    action_space = spaces.Box(-high, high, shape=(12,), dtype=np.float32)
    if config.obs_mode == "flat":
        obs_space: spaces.Space = spaces.Box(OBS_LOW, OBS_HIGH, shape=(OBS_DIM,), dtype=np.float32)
    else:
        shapes = dict_shapes(config.net_nodes)
        obs_space = spaces.Dict(
            {k: spaces.Box(*_DICT_BOUNDS[k], shape=s, dtype=np.float32) for k, s in shapes.items()}
        )
    return obs_space, action_space


class NetCaptureEnv(Env):
    """
    ## Description

    A square flexible net (60 x 60 cm, 16 x 16 nodes, 480 Zylon threads) flies toward a tumbling
    piece of space debris, driven by four 10 kg thrusters at its corners (Ru et al., "Capture
    Dynamics and Control of a Flexible Net for Space Debris Removal", Aerospace 2022). The net
    makes contact, envelops the debris and then drags it toward a target, as in the paper's
    post-capture process. The agent commands the thrust of the four actuators every control
    period; the physics (``physics.step``, XPBD threads solved to their physical strain, soft
    contact with friction and restitution, rigid debris) runs ``substeps`` steps in between: by
    default two steps of ``physics.DEFAULT_DT`` = 25 ms per 50 ms control period, the same
    physics as ``netcapture simulate``.

    By default every episode is a seeded random capture (``physics.random_scenario``): spin rate
    uniform in [0, 6.28] rad/s about a uniformly random axis, gap 4-10 cm (the paper's distances),
    centre offset up to 5 cm, random attitude, one of ``n_shapes`` random convex debris shapes.
    ``scenario="paper-a"`` ... ``"paper-d"`` replays a paper scenario.

    ## Action Space

    ``Box(-L, L, (12,), float32)``, L = ``action_limit`` (10 by default): the thrust of the four
    actuators, row-major (4, 3) in actuator order (``model.actuators``: grid corners (0, 0),
    (0, 15), (15, 15), (15, 0), counter-clockwise about +z), world axes, per axis
    ``thrust [N] = 100 N (clip(action, -L, L) / L)^3`` (``action_map="cubic"``, the default;
    ``"linear"``: ``100 N clip(action, -1, 1)``). The full 100 N (the engines' limit, eq. 16)
    is reached at |action| = L; the cube spreads the small thrusts a capture needs over the box
    (the SMC's largest, 0.62 N, is 1.84; 0.1 N is 1.0), so that exploring with actions ~ N(0, 1),
    as an untrained SB3 PPO policy does, asks 0.39 N r.m.s. instead of snapping the net (see
    ``netcapture_env.actions`` for the measurement). ``info["thrust"]``: the thrust [N] (4, 3)
    of the step; ``netcapture_env.ActionMap`` converts both ways. A NaN or infinite action, or
    one of another shape, raises ``ValueError`` and leaves the env unchanged.

    ## Observation Space

    ``obs_mode="flat"`` (default): ``Box(float32, (120,))`` of what a real capture system
    measures, in the net's initial frame (origin at the initial net centre, z along the approach
    direction). ``netcapture_env.OBS_SLICES`` gives each slice:

    | slice | size | unit | meaning |
    | --- | --- | --- | --- |
    | actuator_pos | 12 | m | actuator positions, (4, 3) row-major |
    | actuator_vel | 12 | m/s | actuator velocities |
    | tether_force | 12 | N | load cell: sum over the actuator's threads of tension x unit vector |
    |  |  |  | toward the thread's far end (last substep; 0 at reset) |
    | target | 12 | m | the actuators' post-capture targets (``scenario.targets``) |
    | debris_rel_pos | 3 | m | debris centre minus net centroid (mean node position) |
    | debris_rel_vel | 3 | m/s | debris velocity minus the net's mean node velocity |
    | debris_quat | 4 | - | debris attitude (w, x, y, z), body to world |
    | debris_omega | 3 | rad/s | debris angular velocity, world frame |
    | net_centroid | 3 | m | mean node position |
    | net_centroid_vel | 3 | m/s | mean node velocity |
    | net_nodes | 48 | m | nodes of grid rows/cols 0, 5, 10, 15 (row-major), minus the centroid |
    | open_area | 1 | m^2 | 3-D area of the actuators' quadrilateral |
    | max_tension | 1 | N | largest estimated resolved peak thread tension (``physics.peaks``) |
    |  |  |  | over the last control period's substeps |
    | contact_count | 1 | - | active contact points at the last substep |
    | time | 1 | s | time since reset |
    | time_since_contact | 1 | s | time since first contact, -1 before it |

    Values are clipped into the box's finite bounds (far outside any capture). ``obs_mode="dict"``
    gives the full state instead: node positions and velocities (256, 3), thread tensions (480,),
    tether forces, targets, drag target, debris position, velocity, attitude and world angular
    velocity, envelopment, open area, max tension, contact count, time, time since contact.

    ## Rewards

    The reward is the sum, in this order, of the terms reported in ``info["reward_terms"]``:

    - ``envelopment``: ``w_envelopment * (E_t - E_{t-1})``, E the envelopment in [0, 1]
      (``physics.metrics.envelopment``, reach ``envelopment_reach``).
    - ``tension``: ``-w_tension * (max_tension / allowable_tension)^2``.
    - ``area``: ``-w_area * (max(0, (area_min - A) / area_min) + [wrapped] max(0, (A - area_max)
      / area_max))``, A the open area; the second part only once E >= ``enveloped_threshold``.
    - ``drag``: after first contact, ``w_drag * (d_{t-1} - d_t)``, d the distance [m] from the
      debris centre to the drag target (mean of the targets + ``drag_target_offset``). The SMC's
      drag goes on past the target, so this term penalises it, and a faster drag more, although
      that captures more (measured in ``NetCaptureConfig.w_drag``): train a policy on the drag
      with ``w_drag=0``.
    - ``spin``: after first contact, ``w_spin * (w_{t-1} - w_t)``, w the debris' spin rate
      [rad/s]; ``w_spin`` is 0 by default (for training on the residual spin).
    - ``effort``: ``-w_effort * mean((thrust / 100 N)^2)``.
    - ``fuel``: ``-w_fuel * sum(|thrust|) * control_period``, the step's fuel [N s] (the sum over
      the 12 axes); ``w_fuel`` is 0 by default (for training on the fuel).
    - ``failure``: ``-failure_penalty`` on the step that ends the episode in failure.

    ## Starting State

    The net lies flat and deployed in z = 0, every node moving at the scenario's net velocity
    (4 cm/s along +z); the debris sits ``gap`` above it at its attitude and spin
    (``physics.initial_state``). ``reset(seed=s)`` seeds the scenario generator
    (``np.random.default_rng``): the same seed gives the same episode bit for bit. ``reset``
    reads no ``options`` (the scenario is an env argument); keys it does not read are named in a
    warning and ignored, except ``reset_mask``, which Gymnasium's ``SyncVectorEnv`` hands on.

    ## Episode End

    Termination (``info["termination_reason"]``, None otherwise), in priority order:
    ``"nonfinite"`` (the simulation went non-finite; the last finite observation is returned),
    ``"thread_broke"`` (an estimated resolved peak tension above ``allowable_tension``,
    395.84 N by default),
    ``"actuator_collision"`` (two actuators closer than ``actuator_collision``), ``"escaped"``
    (the debris centre farther than its bounding radius + ``escape_margin`` from every node),
    and ``"success"`` only with ``terminate_on_success``. Truncation after ``max_episode_steps``
    steps (240 = 12 s by default; a paper scenario's preset runs the paper's 20 or 22.5 s, which
    ``gymnasium.make`` needs ``max_episode_steps=400`` or ``450`` for: its registered
    ``TimeLimit`` of 240 steps ends the episode first otherwise). A step after the env's own
    end without ``reset()`` warns once (Gymnasium's logger, as CartPole does) and goes on from
    the last state, outside any episode. ``info["is_success"]``: the
    capture, enveloped (E >= 0.7) with the mouth closed (open area <= ``area_max``) and no
    failure (not escaped, no collision, the net intact); with ``success_radius`` set, also the
    debris within it of the drag target.

    Other step info: ``envelopment``, ``open_area`` [m^2], ``max_tension`` and
    ``max_contact_force`` [N] (the largest estimated resolved peaks of the step,
    ``physics.peaks``), ``distance_to_target`` [m], ``first_contact_time`` [s] (-1 before it),
    ``time`` [s], ``thrust`` [N] (4, 3).

    ## Arguments

    ``gymnasium.make("NetCapture-v0", **kwargs)`` (or ``"netcapture_env:NetCapture-v0"``) with any
    field of :class:`NetCaptureConfig` as keyword argument, or ``config=NetCaptureConfig(...)``,
    plus ``render_mode`` ("rgb_array" or "human"). ``scenario="paper-a"`` starts from the preset
    ``NetCaptureConfig.paper("paper-a")``. The batched form:
    ``gymnasium.make_vec("NetCapture-v0", num_envs=64, vectorization_mode="vector_entry_point")``.
    A bad field raises a ValueError naming it; a physics step outside the range its figures were
    measured in (above ``physics.DEFAULT_DT`` with the direct threads, above 1 ms with the
    sweeps) builds with a ``physics.UntestedStepWarning``.

    ## Version History

    - v0: initial version.

    ## Example

    >>> import gymnasium as gym
    >>> import netcapture_env
    >>> env = gym.make("NetCapture-v0", control_period=0.02, substeps=10, n_shapes=2)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape
    (120,)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> sum(info["reward_terms"].values()) == reward
    True
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 20}  # noqa: RUF012

    def __init__(
        self,
        config: NetCaptureConfig | None = None,
        *,
        render_mode: str | None = None,
        **kwargs: Any,
    ):
        self.config = NetCaptureConfig.from_kwargs(config, **kwargs)
        self.render_mode = check_render_mode(render_mode)
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.config.control_period}
        self.observation_space, self.action_space = make_spaces(self.config)
        self.core = NetCaptureCore(self.config, 1)
        self._renderer: Any = None
        self._ended = False  # a step of this episode returned terminated or truncated
        self._warned = False  # of a step after that
        warn_untested_step(self.config)

    def __getstate__(self) -> dict[str, Any]:
        d = self.__dict__.copy()
        d["_renderer"] = None  # matplotlib figures are not pickled; redrawn on demand
        return d

    def _obs(self) -> Any:
        if self.config.obs_mode == "flat":
            return self.core.flat_obs()[0]
        return {k: v[0] for k, v in self.core.dict_obs().items()}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        check_reset_options(options)
        super().reset(seed=seed)
        self.core.rngs[0] = self.np_random
        self.core.reset(np.array([0]))
        self._ended = self._warned = False
        sc = self.core.scenarios[0]
        assert sc is not None
        if self.render_mode == "human":
            self.render()
        return self._obs(), {"scenario": sc.name, "shape_id": int(sc.shape_seed)}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        a = np.asarray(action)
        if a.shape != (12,):
            raise ValueError(f"action: expected shape (12,), got {a.shape}")
        a = self.core.validate_actions(a[None])
        if self._ended and not self._warned:
            # As Gymnasium's own envs do (CartPole): the steps after an episode's end belong to
            # no episode, and their rewards and flags mean nothing. Once per episode.
            logger.warn(
                "NetCapture-v0: step() after the episode ended (terminated or truncated) "
                "without reset(); the simulation goes on from its last state, outside any "
                "episode. Call reset() first."
            )
            self._warned = True
        out = self.core.step(a)
        terms = {k: float(v[0]) for k, v in out["reward_terms"].items()}
        reward = float(out["reward"][0])
        info = {
            "reward_terms": terms,
            "termination_reason": out["reason"][0],
            "is_success": bool(out["is_success"][0]),
            "envelopment": float(out["envelopment"][0]),
            "open_area": float(out["open_area"][0]),
            "max_tension": float(out["max_tension"][0]),
            "max_contact_force": float(out["max_contact_force"][0]),
            "distance_to_target": float(out["distance_to_target"][0]),
            "first_contact_time": float(out["first_contact_time"][0]),
            "time": float(out["time"][0]),
            "thrust": out["thrust"][0].copy(),
        }
        if self.render_mode == "human":
            self.render()
        terminated, truncated = bool(out["terminated"][0]), bool(out["truncated"][0])
        self._ended |= terminated or truncated
        return self._obs(), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            logger.warn(
                "You are calling render method without specifying any render mode. "
                'Set render_mode="rgb_array" or "human" when making NetCapture-v0.'
            )
            return None
        return render_env(self, 0)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def render_env(env: Any, i: int) -> np.ndarray | None:
    """Draw env ``i`` of ``env.core`` with ``env._renderer`` (created on first use)."""
    from netcapture_env.rendering import Renderer

    if env._renderer is None:
        env._renderer = Renderer(
            env.render_mode,
            env.config.render_width,
            env.config.render_height,
            fps=env.metadata["render_fps"],
        )
    core = env.core
    if core.state is None:
        raise RuntimeError("call reset() before render()")
    p = core.parts
    st = core.state
    sc = core.scenarios[i]
    title = (
        f"{sc.name if sc else ''}  t = {p['time'][i, 0]:.2f} s  "
        f"E = {p['envelopment'][i, 0]:.2f}  A = {p['open_area'][i, 0] * 1e4:.0f} cm$^2$"
    )
    return env._renderer.draw(
        core.model,
        p["node_pos"][i],
        p["debris_pos"][i],
        p["debris_quat"][i],
        int(st.shape_id[i]),
        core.targets[i],
        title=title,
    )
