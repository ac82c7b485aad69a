"""Typed configuration of NetCapture-v0: one frozen dataclass, a docstring under each field.

Every field can be overridden by a keyword argument of ``gymnasium.make`` /
``gymnasium.make_vec`` (``make("NetCapture-v0", scenario="paper-a", control_period=0.1)``). A
paper scenario name given as ``scenario`` starts from the preset :meth:`NetCaptureConfig.paper`.
Invalid values raise ``ValueError`` naming the field and the allowed range.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from netcapture_env.actions import ActionMap
from physics import DEFAULT_DT, PAPER_SCENARIOS, Integrator, NetParams, Scenario
from physics.params import check_int, check_positive, did_you_mean_each, is_number
from physics.simulate import CaptureThresholds
from physics.solvers import ThreadSolver

# One definition of the capture events for the simulate command and the env.
_EVENTS = CaptureThresholds()

__all__ = ["NetCaptureConfig"]

MAX_RENDER_PX = 4096
"""Largest ``render_width`` / ``render_height`` [px]: a 4K frame."""
OBS_MODES = ("flat", "dict")


@dataclass(frozen=True)
class NetCaptureConfig:
    """Configuration of one NetCapture-v0 environment (or of every env of a vector env)."""

    # --- Scenario ---------------------------------------------------------------------------
    scenario: str | Scenario = "random"
    """``"random"``: a seeded random capture per episode (``physics.random_scenario``);
    ``"paper-a"`` ... ``"paper-d"``: the paper's scenario every episode; or a ``Scenario``."""
    n_shapes: int = 8
    """Size of the debris shape library: shape ``i`` is ``physics.random_debris(i)``. Random
    scenarios draw their shape from it; a fixed scenario needs ``shape_seed < n_shapes``. Each
    shape costs about 0.3-0.4 s to build and 1.75 MB (2-core VM); from
    ``netcapture_env.core.LIBRARY_PROGRESS_MIN`` shapes on the build shows a progress bar."""
    sdf_spacing: float = 0.0025
    """Cell size of the debris signed distance grids [m]."""
    debris_mesh: str | None = None
    """A user's debris: a watertight STL/OBJ/PLY file [m] (``physics.debris_from_mesh``), used
    in every episode (the library is that one shape; random scenarios still draw spin, gap,
    offset and attitude). Needs ``debris_mass``."""
    debris_mass: float | None = None
    """Mass of ``debris_mesh`` [kg] (its density follows from the mesh's volume)."""
    net_nodes: int = 16
    """Nodes per side of the 60 cm net: 16 is the paper's (4 cm threads); 6 gives a 6 x 6 net of
    12 cm threads, about 8 times fewer threads, for quick runs such as the trainers' smoke tests
    (not the paper's net)."""
    youngs_modulus: float = NetParams.youngs_modulus
    """Young's modulus E of the threads [Pa]: 180 GPa, the paper's stated Zylon (the default);
    3.6e9 is the modulus for which the paper's allowable tension, 395.84 N, is its 3.5 %
    elongation, at which every snap's peak tension is sqrt(50) = 7.1 times lower (README, "What
    is not reached, and why"; ``netcapture paper --net youngs_modulus=3.6e9``)."""
    max_spin: float = 6.28
    """Random scenarios: largest debris spin rate [rad/s] (uniform in [0, max_spin], any axis)."""
    gap_range: tuple[float, float] = (0.04, 0.10)
    """Random scenarios: range of the initial net-to-debris gap [m] (the paper's 4 and 10 cm)."""
    max_offset: float = 0.05
    """Random scenarios: largest offset of the debris centre from the net axis [m]."""

    # --- Time -------------------------------------------------------------------------------
    control_period: float = 0.05
    """Time between two agent actions [s]; the thrust is held over it."""
    substeps: int | None = None
    """Physics steps per control period; ``None``: the fewest of at most ``physics.DEFAULT_DT``,
    ``ceil(control_period / DEFAULT_DT)`` (2 steps of 25 ms by default, the same physics as
    ``netcapture simulate``; 2 of 15 ms for ``control_period=0.03``). The
    physics step is ``dt = control_period / substeps``; ``substeps=50`` is the 1 ms baseline of
    ``python -m train.bench_env``."""
    max_time: float = 12.0
    """Episode length [s] used when ``max_episode_steps`` is None."""
    max_episode_steps: int | None = None
    """Truncation after this many env steps; ``None``: ``ceil(max_time / control_period)``
    (240 by default). ``gymnasium.make`` also wraps the env in ``TimeLimit(240)`` (the registered
    value) and takes ``max_episode_steps=`` for itself (the env does not see it): the shorter of
    the two ends the episode, so pass ``max_episode_steps=`` to ``make`` as well when you lengthen
    the episode, e.g. ``make("NetCapture-v0", scenario="paper-a", max_episode_steps=400)`` for
    the paper's 20 s (the preset's ``max_time``), or ``max_time=20, max_episode_steps=400``."""
    integrator: str = "xpbd"
    """Physics integrator (``physics.Integrator`` value); ``"xpbd"`` is the only practical one at
    millisecond steps."""
    thread_solver: str = "direct"
    """How XPBD projects the threads (``physics.ThreadSolver`` value). ``"direct"`` (the
    default, as in ``netcapture simulate``): all threads solved together to their physical
    strain T / EA. ``"sweeps"``: one Gauss-Seidel pass, threads stretchy by T dt^2 / m_node
    (5.7e-3 strain at 0.03 N at 1 ms, growing as dt^2); kept for comparison, not for training."""
    iterations: int | None = None
    """XPBD thread iterations per physics step; ``None``: the solver's default (``"direct"``: at
    most ``physics.solvers.THREAD_ITERATIONS`` Newton iterations; ``"sweeps"``: one pass)."""

    # --- Action -----------------------------------------------------------------------------
    action_map: str = "cubic"
    """How an action maps to thrust, per axis (``netcapture_env.actions``): ``"cubic"``,
    thrust = 100 N (a / L)^3 on [-L, L] (the default, so that exploring with actions ~ N(0, 1)
    does not snap the net at once), or ``"linear"``, thrust = 100 N a on [-1, 1]."""
    action_limit: float | None = None
    """Half-width L of the action box; ``None``: 10 for ``"cubic"``, 1 for ``"linear"``."""

    # --- Observation ------------------------------------------------------------------------
    obs_mode: str = "flat"
    """``"flat"``: a float32 vector laid out as ``netcapture_env.OBS_SLICES`` (what a real system
    measures); ``"dict"``: the full state as a ``Dict`` of float32 boxes."""

    # --- Events -----------------------------------------------------------------------------
    enveloped_threshold: float = _EVENTS.enveloped
    """Envelopment (``physics.metrics.envelopment``) at or above which the debris is wrapped."""
    envelopment_reach: float = _EVENTS.envelopment_reach
    """How far beyond the debris' bounding radius the net counts for envelopment [m]."""
    actuator_collision: float = _EVENTS.actuator_collision
    """Two actuators closer than this [m] have collided (episode ends)."""
    escape_margin: float = _EVENTS.escape_margin
    """The debris has escaped (episode ends) once its centre is farther than its bounding radius
    plus this from every net node [m]."""
    allowable_tension: float | None = None
    """A thread breaks (episode ends) when its estimated resolved peak tension
    (``physics.peaks``) exceeds this [N]; ``None``: the model's ``net.allowable_tension``
    (395.84 N, the paper's figure)."""
    drag_target_offset: tuple[float, float, float] = (0.0, 0.0, -0.32)
    """Drag target of the debris = mean of the four actuator targets plus this [m]: where the
    wrapped debris hangs when the actuators hold their targets. With the paper's targets the
    corners sit 0.20 m off the axis and the net's corner-to-centre line is at most 0.42 m
    (half its diagonal), so the bag is at most sqrt(0.42^2 - 0.20^2) = 0.37 m deep, and the
    debris centre sits about its 5 cm half-height above the bottom: 0.32 m below the targets."""
    success_radius: float | None = None
    """Success is the capture: wrapped (E >= ``enveloped_threshold``) with the mouth closed
    (open area <= ``area_max``) and no failure, as ``netcapture robustness`` counts a capture
    plus the closed mouth (piercing is not tracked by the env). A radius [m] adds a towing goal:
    the debris centre within it of the drag target as well.

    Why the closed mouth: a passive net ends wrapped about the debris with its mouth open, and
    that is not a capture. Why no radius by default: the close-and-drag SMC keeps the net
    moving to hold the debris (a net that stops lets it drift out through the mouth), and
    captured debris does not sit at the drag target. Measured at the end of 12 s over 16 random
    episodes (seeds 0-15 / 1000-1015): the SMC (the drag-only one, the default of the time)
    wrapped 7 / 4 with the mouth at 798 cm^2, of which 4 / 1 lay within 0.10 m of the drag
    target (all of them within 0.04-0.29 m); the passive net wrapped 9 / 10 with the mouth at
    2778-3213 cm^2. With 0.10 m (the old default) success measured where in the bag the debris
    sat at 12 s, not whether it was caught."""
    terminate_on_success: bool = False
    """End the episode (reason ``"success"``) at the first successful step."""

    # --- Reward -----------------------------------------------------------------------------
    w_envelopment: float = 10.0
    """Weight of the envelopment progress (increase of envelopment since the last step)."""
    w_tension: float = 1.0
    """Weight of the rope-force penalty ``-(max_tension / allowable_tension)^2``."""
    w_area: float = 1.0
    """Weight of the opening-area band penalty (relative shortfall below ``area_min``, relative
    excess above ``area_max`` once wrapped)."""
    area_min: float = 0.02
    """Opening area below which the actuators are about to collide [m^2]."""
    area_max: float = 0.12
    """Opening area above which a wrapped net is too open [m^2] (the paper ends at 0.084)."""
    w_drag: float = 10.0
    """Weight of the drag progress [1/m] (decrease of the debris' distance to the drag target,
    after first contact).

    It rewards bringing the debris to the target and then holding it there, and so penalises
    the SMC, whose drag goes on past the target, and a faster drag more, although that
    captures more. Measured over 16 random episodes (seeds 5000-5015, 12 s): under the
    drag-only SMC (the default of the time, ``smc:bag_depth=none``) the
    term sums to +0.001 per episode over the first 3 s, then -0.05, -0.15, -0.31 and -0.34 over
    4-6, 6-8, 8-10 and 10-12 s, -0.85 in all (3 captures); the SMC dragging at 0.06 m/s ends
    at -1.86 (8 captures), and the two returns were 0.64 and -0.87. A policy
    meant to learn the capture on the drag (``residual: trajectory`` in ``netcapture train``)
    trains with ``w_drag=0``, where the envelopment term (2.23 against 4.30 on those episodes)
    decides."""
    w_spin: float = 0.0
    """Weight of the despin progress [1/(rad/s)] (decrease of the debris' spin rate, after first
    contact). 0 by default: the paper's task has no such term; it is there for training a policy
    on the residual spin, which no other term rewards."""
    w_effort: float = 0.01
    """Weight of the control effort penalty ``-mean((thrust / 100 N)^2)`` (per axis)."""
    w_fuel: float = 0.0
    """Weight of the fuel penalty [1/(N s)]: ``-w_fuel * sum(|thrust|) * control_period``, the
    step's share of the fuel that ``netcapture evaluate`` reports (the sum over the 12 axes of
    |thrust| [N], times the step [s]). 0 by default: the paper's task has none, and the effort
    term above is quadratic in thrust / 100 N, 1e-5 of a 0.3 N thrust, so it does not see the
    SMC's fuel at all; it is there for training a policy on the fuel (the drag-only SMC spends
    12 N s in an episode, nearly all of it while closing the net; the default, which follows the
    debris, 14-17 N s)."""
    failure_penalty: float = 10.0
    """Reward subtracted once when the episode ends in failure (any termination but success)."""

    # --- Rendering --------------------------------------------------------------------------
    render_width: int = 480
    """Width of an ``rgb_array`` frame [px], 16 to ``MAX_RENDER_PX``."""
    render_height: int = 480
    """Height of an ``rgb_array`` frame [px], 16 to ``MAX_RENDER_PX``."""

    def __post_init__(self) -> None:
        if isinstance(self.scenario, str):
            if self.scenario != "random" and self.scenario not in PAPER_SCENARIOS:
                raise ValueError(
                    "scenario: must be 'random', one of "
                    f"{sorted(PAPER_SCENARIOS)} or a physics.Scenario, got {self.scenario!r}"
                )
        elif not isinstance(self.scenario, Scenario):
            raise ValueError(f"scenario: must be a str or Scenario, got {self.scenario!r}")
        check_int("n_shapes", self.n_shapes, 1)
        check_int("net_nodes", self.net_nodes, 4)
        check_positive("youngs_modulus", self.youngs_modulus)
        if self.debris_mesh is not None:
            if not isinstance(self.debris_mesh, str) or not os.path.isfile(self.debris_mesh):
                raise ValueError(f"debris_mesh: no such file: {self.debris_mesh!r}")
            if self.debris_mass is None:
                raise ValueError("debris_mass: required with debris_mesh (a mass > 0 kg)")
        if self.debris_mass is not None:
            if self.debris_mesh is None:
                raise ValueError("debris_mass: only with debris_mesh")
            check_positive("debris_mass", self.debris_mass)
        sc = self.scenario
        if isinstance(sc, Scenario) and not 0 <= sc.shape_seed < self.library_size:
            raise ValueError(
                f"n_shapes: must exceed the scenario's shape_seed {sc.shape_seed}, "
                f"got {self.library_size}"
            )
        for name in (
            "sdf_spacing",
            "control_period",
            "max_time",
            "envelopment_reach",
            "escape_margin",
            "area_min",
            "area_max",
        ):
            check_positive(name, getattr(self, name))
        if self.success_radius is not None:
            check_positive("success_radius", self.success_radius)
        _nonneg("max_spin", self.max_spin)
        _nonneg("max_offset", self.max_offset)
        _nonneg("actuator_collision", self.actuator_collision)
        gaps = _finite_numbers(self.gap_range, 2)
        if gaps is None or not 0 <= gaps[0] <= gaps[1]:
            raise ValueError(
                f"gap_range: must be (lo, hi) with 0 <= lo <= hi [m], got {self.gap_range!r}"
            )
        if not isinstance(self.terminate_on_success, bool):
            raise ValueError(
                f"terminate_on_success: must be True or False, got {self.terminate_on_success!r}"
            )
        if self.substeps is not None:
            check_int("substeps", self.substeps, 1)
        if self.max_episode_steps is not None:
            check_int("max_episode_steps", self.max_episode_steps, 1)
        if self.iterations is not None:
            check_int("iterations", self.iterations, 1)
        if self.thread_solver not in [t.value for t in ThreadSolver]:
            raise ValueError(
                f"thread_solver: must be one of {[t.value for t in ThreadSolver]}, "
                f"got {self.thread_solver!r}"
            )
        if self.integrator not in [i.value for i in Integrator]:
            raise ValueError(
                f"integrator: must be one of {[i.value for i in Integrator]}, "
                f"got {self.integrator!r}"
            )
        ActionMap(self.action_map, self.action_limit)  # validates both
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode: must be one of {OBS_MODES}, got {self.obs_mode!r}")
        thr = self.enveloped_threshold
        if not (is_number(thr) and 0.0 < thr <= 1.0):
            raise ValueError(
                f"enveloped_threshold: must be in (0, 1], got {self.enveloped_threshold!r}"
            )
        if self.allowable_tension is not None:
            check_positive("allowable_tension", self.allowable_tension)
        if _finite_numbers(self.drag_target_offset, 3) is None:
            raise ValueError(
                f"drag_target_offset: must be 3 finite numbers [m], got {self.drag_target_offset}"
            )
        for name in (
            "w_envelopment",
            "w_tension",
            "w_area",
            "w_drag",
            "w_spin",
            "w_effort",
            "w_fuel",
        ):
            _nonneg(name, getattr(self, name))
        _nonneg("failure_penalty", self.failure_penalty)
        if self.area_min >= self.area_max:
            raise ValueError(
                f"area_min: must be below area_max ({self.area_max}), got {self.area_min}"
            )
        # 4096 px: a 4K frame; render_width=10**6 drew a 1.4 GB frame without a word.
        check_int("render_width", self.render_width, 16, MAX_RENDER_PX)
        check_int("render_height", self.render_height, 16, MAX_RENDER_PX)

    # --- Derived ----------------------------------------------------------------------------
    @property
    def library_size(self) -> int:
        """Shapes in the debris library: 1 with ``debris_mesh``, else ``n_shapes``."""
        return 1 if self.debris_mesh is not None else int(self.n_shapes)

    @property
    def num_substeps(self) -> int:
        """Physics steps per control period."""
        if self.substeps is not None:
            return int(self.substeps)
        # The fewest steps of at most DEFAULT_DT, the largest step measured to hold the physics'
        # tolerances (a rounded count gave a 30 ms step for control_period=0.03); the slack keeps
        # an exact multiple (0.05 / 0.025) from gaining a step through rounding.
        return max(1, math.ceil(self.control_period / DEFAULT_DT - 1e-9))

    @property
    def dt(self) -> float:
        """Physics step [s]."""
        return self.control_period / self.num_substeps

    @property
    def actions(self) -> ActionMap:
        """The action map (thrust per axis from an action; the engines' 100 N limit)."""
        return ActionMap(self.action_map, self.action_limit)

    @property
    def episode_steps(self) -> int:
        """Env steps before truncation."""
        if self.max_episode_steps is not None:
            return int(self.max_episode_steps)
        return max(1, math.ceil(self.max_time / self.control_period - 1e-9))

    # --- Construction -----------------------------------------------------------------------
    @classmethod
    def paper(cls, name: str, **overrides: Any) -> NetCaptureConfig:
        """Preset for a paper scenario (``"paper-a"`` ... ``"paper-d"``): that scenario every
        episode, a one-shape library (the paper's shape is ``random_debris(0)``), and as
        ``max_time`` the paper's run length (``physics.Scenario.duration``: 20 s for a and d,
        22.5 s for b and c; 400 and 450 steps at the 0.05 s control period). Under
        ``gymnasium.make`` the registered ``TimeLimit`` (240 steps) still ends the episode first
        unless ``make`` is given ``max_episode_steps`` too (and ``make_vec`` passes the registered
        240 as ``max_episode_steps``, which wins over ``max_time``)."""
        if name not in PAPER_SCENARIOS:
            raise ValueError(f"scenario: must be one of {sorted(PAPER_SCENARIOS)}, got {name!r}")
        base: dict[str, Any] = {
            "scenario": name,
            "n_shapes": 1,
            "max_time": PAPER_SCENARIOS[name].duration,
        }
        base.update(overrides)
        return cls(**base)

    @classmethod
    def from_kwargs(cls, config: NetCaptureConfig | None = None, **kwargs: Any) -> NetCaptureConfig:
        """A config from ``gymnasium.make`` keyword arguments, on top of ``config`` if given.

        Without ``config``, a paper scenario name as ``scenario`` starts from :meth:`paper`.
        Unknown names raise ``TypeError`` listing the fields.
        """
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - names)
        if unknown:
            hint = ""
            if "autoreset_mode" in unknown:
                # A vector env's argument, which gym.make_vec's sync and async modes hand to each
                # single env unless it comes through vector_kwargs.
                hint = (
                    " (autoreset_mode is the vector envs': NetCaptureVectorEnv(autoreset_mode=...),"
                    " or vector_kwargs={'autoreset_mode': ...} for gym.make_vec's sync and async"
                    " modes)"
                )
            # A misspelt or shortened field is the usual cause: name the fields it may mean.
            hint += did_you_mean_each(unknown, names)
            raise TypeError(
                f"NetCapture-v0: unknown argument(s) {unknown}{hint}; config fields are "
                f"{sorted(names)}"
            )
        if config is not None:
            if not isinstance(config, NetCaptureConfig):
                raise ValueError(
                    f"config: must be a NetCaptureConfig or None, got {type(config).__name__}"
                    " (its fields go in as keyword arguments)"
                )
            return replace(config, **kwargs)
        sc = kwargs.get("scenario")
        if isinstance(sc, str) and sc in PAPER_SCENARIOS:
            rest = {k: v for k, v in kwargs.items() if k != "scenario"}
            return cls.paper(sc, **rest)
        return cls(**kwargs)


def _finite_numbers(value: object, n: int) -> np.ndarray | None:
    """``value`` as ``n`` finite floats (a tuple, YAML's list, an array), or None if it is not
    that: (0.04,), None, a string."""
    if isinstance(value, list | tuple) and not all(is_number(x) for x in value):
        return None  # a bool (YAML's on/yes) would read as 1.0, a string as its number
    try:
        arr = np.asarray(value)
    except ValueError:  # a ragged nesting
        return None
    if arr.dtype.kind not in "iuf":  # an array of bools or strings, None, a dict
        return None
    arr = arr.astype(float)
    return arr if arr.shape == (n,) and np.isfinite(arr).all() else None


def _nonneg(name: str, v: float) -> None:
    check_positive(name, v, allow_zero=True)
