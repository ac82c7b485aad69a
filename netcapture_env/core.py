"""The batched core shared by :class:`NetCaptureEnv` (a batch of 1) and
:class:`NetCaptureVectorEnv` (a batch of B): reset, step, observation, reward, termination.

Everything is batch first and per env: one batched physics call per substep, no Python loop over
envs in :meth:`NetCaptureCore.step`, and every reduction runs along a per-env axis, so B envs in
one batch give bit for bit what B single envs give (the physics is elementwise per env too).

Frames: the physics world frame is the net's initial frame (origin at the initial net centre,
z along the approach direction), so positions and velocities are reported as they are.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from netcapture_env.config import NetCaptureConfig
from physics import (
    Integrator,
    Model,
    NetParams,
    Scenario,
    State,
    ThreadSolver,
    UntestedStepWarning,
    build_model,
    debris_from_mesh,
    initial_state,
    metrics,
    paper_scenario,
    random_debris,
    random_scenario,
    step,
    untested_step,
)
from physics.rigid import quat_to_matrix

__all__ = [
    "LIBRARY_PROGRESS_MIN",
    "OBS_DIM",
    "OBS_SLICES",
    "REWARD_TERMS",
    "TERMINATION_REASONS",
    "NetCaptureCore",
    "dict_shapes",
    "get_model",
    "validate_actions",
]

# ------------------------------------------------------------------------------------------
# Observation layout (flat mode). Units: m, m/s, N, rad/s, m^2, s; net's initial frame.
# ------------------------------------------------------------------------------------------
_OBS_PARTS: tuple[tuple[str, int, float, float], ...] = (
    # name, size, low, high (the observation is clipped into these finite bounds)
    ("actuator_pos", 12, -50.0, 50.0),
    ("actuator_vel", 12, -100.0, 100.0),
    ("tether_force", 12, -1e6, 1e6),
    ("target", 12, -50.0, 50.0),
    ("debris_rel_pos", 3, -50.0, 50.0),
    ("debris_rel_vel", 3, -100.0, 100.0),
    ("debris_quat", 4, -1.0, 1.0),
    ("debris_omega", 3, -1000.0, 1000.0),
    ("net_centroid", 3, -50.0, 50.0),
    ("net_centroid_vel", 3, -100.0, 100.0),
    ("net_nodes", 48, -50.0, 50.0),
    ("open_area", 1, 0.0, 100.0),
    ("max_tension", 1, 0.0, 1e7),
    ("contact_count", 1, 0.0, 1e6),
    ("time", 1, 0.0, 1e6),
    ("time_since_contact", 1, -1.0, 1e6),
)


def _slices() -> dict[str, slice]:
    out, i = {}, 0
    for name, size, _, _ in _OBS_PARTS:
        out[name] = slice(i, i + size)
        i += size
    return out


OBS_SLICES: dict[str, slice] = _slices()
"""Where each quantity lies in the flat observation (see the env docstring for units)."""
OBS_DIM: int = sum(p[1] for p in _OBS_PARTS)
"""Length of the flat observation (120)."""
OBS_LOW = np.concatenate([np.full(s, lo, np.float32) for _, s, lo, _ in _OBS_PARTS])
OBS_HIGH = np.concatenate([np.full(s, hi, np.float32) for _, s, _, hi in _OBS_PARTS])

REWARD_TERMS: tuple[str, ...] = (
    "envelopment",
    "tension",
    "area",
    "drag",
    "spin",
    "effort",
    "fuel",
    "failure",
)
"""Reward terms, in the order they are summed."""
TERMINATION_REASONS: tuple[str, ...] = (
    "nonfinite",
    "thread_broke",
    "actuator_collision",
    "escaped",
    "success",
)
"""Possible ``info["termination_reason"]`` values (besides None), in priority order."""

# Bounds of the dict observation's entries (low, high); shapes in dict_shapes().
_DICT_BOUNDS: dict[str, tuple[float, float]] = {
    "node_pos": (-50.0, 50.0),
    "node_vel": (-100.0, 100.0),
    "tension": (0.0, 1e7),
    "tether_force": (-1e6, 1e6),
    "target": (-50.0, 50.0),
    "drag_target": (-50.0, 50.0),
    "debris_pos": (-50.0, 50.0),
    "debris_vel": (-100.0, 100.0),
    "debris_quat": (-1.0, 1.0),
    "debris_omega": (-1000.0, 1000.0),
    "envelopment": (0.0, 1.0),
    "open_area": (0.0, 100.0),
    "max_tension": (0.0, 1e7),
    "contact_count": (0.0, 1e6),
    "time": (0.0, 1e6),
    "time_since_contact": (-1.0, 1e6),
}

# ------------------------------------------------------------------------------------------
# Model cache: building the shape library costs ~0.3 s a shape; share it per process.
# ------------------------------------------------------------------------------------------
_MODEL_CACHE: dict[tuple[Any, ...], Model] = {}


RENDER_MODES = ("human", "rgb_array")


RESET_OPTIONS = ("reset_mask",)
"""The ``reset`` options NetCapture-v0 reads: ``reset_mask`` (its vector envs; the single env
takes it from ``SyncVectorEnv``, which hands its options to every env, and ignores it)."""


def check_reset_options(options: Any) -> None:
    """A ValueError unless ``options`` is a dict or None; a warning (Gymnasium's logger) naming
    the keys NetCapture-v0 does not read, which it ignores: other tools may pass options of their
    own, but a user who expects ``options={"scenario": ...}`` to choose the episode is told that
    the scenario is an env argument."""
    if options is None:
        return
    if not isinstance(options, dict):
        raise ValueError(f"options: must be a dict or None, got {options!r}")
    unused = sorted(str(k) for k in options if k not in RESET_OPTIONS)
    if unused:
        from gymnasium import logger

        logger.warn(
            f"reset: options {unused} are not NetCapture-v0's and are ignored (its vector envs "
            "take 'reset_mask'); the scenario and the rest are env arguments, e.g. "
            "gym.make('NetCapture-v0', scenario='paper-a')"
        )


def warn_untested_step(config: NetCaptureConfig) -> None:
    """A warning (Gymnasium's logger, ``physics.UntestedStepWarning``) where the config's physics
    step lies outside the range its figures were measured in (``physics.untested_step``):
    ``substeps=1`` takes 50 ms steps, ``thread_solver="sweeps"`` at the default 25 ms stretches
    the threads 625 times more than at the 1 ms the sweeps are kept for. A warning, not an error:
    a coarse look is a user's choice."""
    msg = untested_step(config.dt, integrator=config.integrator, threads=config.thread_solver)
    if msg:
        from gymnasium import logger

        logger.warn(
            f"{msg} (control_period={config.control_period:g}, substeps="
            f"{config.num_substeps}, thread_solver={config.thread_solver!r})",
            category=UntestedStepWarning,
        )


def check_render_mode(render_mode: str | None) -> str | None:
    """The render mode if it is one of ``RENDER_MODES`` or None; ValueError otherwise."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(
            f"render_mode: must be one of {list(RENDER_MODES)} or None, got {render_mode!r}"
        )
    return render_mode


_DEFAULT_SDF_SPACING = NetCaptureConfig.sdf_spacing
"""The built-in debris library's grid [m] (``NetCaptureConfig``'s default)."""

LIBRARY_PROGRESS_MIN = 16
"""A debris library of at least this many shapes shows a progress bar while it is built (on
stderr, in the main process only: a sharded env's workers build theirs silently beside it).
Why: each shape is a mesh and its signed distance grid, about 0.3-0.4 s and 1.75 MB on the
2-core VM, so ``n_shapes=100`` makes the env's constructor take most of a minute."""


def _library(n_shapes: int, sdf_spacing: float) -> list[Any]:
    """``[random_debris(i) for i in range(n_shapes)]``, with a progress bar from
    ``LIBRARY_PROGRESS_MIN`` shapes on (in the main process)."""
    import multiprocessing

    from tqdm.auto import tqdm

    quiet = n_shapes < LIBRARY_PROGRESS_MIN or multiprocessing.parent_process() is not None
    bar = tqdm(range(n_shapes), desc="debris library", unit="shape", disable=quiet, leave=False)
    return [random_debris(i, sdf_spacing=sdf_spacing) for i in bar]


def get_model(
    n_shapes: int,
    sdf_spacing: float,
    *,
    net_nodes: int = 16,
    debris_mesh: str | None = None,
    debris_mass: float | None = None,
    youngs_modulus: float = NetParams.youngs_modulus,
) -> Model:
    """The model with debris library ``[random_debris(i) for i in range(n_shapes)]`` (or the one
    shape of ``debris_mesh`` with ``debris_mass`` [kg]) and a 60 cm net of ``net_nodes`` per
    side, its threads of Young's modulus ``youngs_modulus`` [Pa], cached. A broken mesh raises
    ``physics.debris_from_mesh``'s ValueError."""
    key = (
        int(n_shapes),
        float(sdf_spacing),
        int(net_nodes),
        debris_mesh,
        debris_mass,
        float(youngs_modulus),
    )
    model = _MODEL_CACHE.get(key)
    if model is None:
        if debris_mesh is not None:
            if debris_mass is None:
                raise ValueError("debris_mass: required with debris_mesh (a mass > 0 kg)")
            shapes = [debris_from_mesh(debris_mesh, mass=debris_mass, sdf_spacing=sdf_spacing)]
        else:
            shapes = _library(int(n_shapes), sdf_spacing)
        net = NetParams(
            rest_length=NetParams().side / (int(net_nodes) - 1),
            youngs_modulus=float(youngs_modulus),
        )
        model = build_model(shapes, net=net)
        _MODEL_CACHE[key] = model
    return model


def dict_shapes(nodes_per_side: int) -> dict[str, tuple[int, ...]]:
    """Per-env shapes of the dict observation's entries for an n x n net."""
    n, t = nodes_per_side**2, 2 * nodes_per_side * (nodes_per_side - 1)
    return {
        "node_pos": (n, 3),
        "node_vel": (n, 3),
        "tension": (t,),
        "tether_force": (4, 3),
        "target": (4, 3),
        "drag_target": (3,),
        "debris_pos": (3,),
        "debris_vel": (3,),
        "debris_quat": (4,),
        "debris_omega": (3,),
        "envelopment": (1,),
        "open_area": (1,),
        "max_tension": (1,),
        "contact_count": (1,),
        "time": (1,),
        "time_since_contact": (1,),
    }


def validate_actions(actions: Any, num_envs: int) -> np.ndarray:
    """Actions of ``num_envs`` envs, shape (num_envs, 12), as float64; ValueError otherwise."""
    try:
        a = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"action: must be numeric, got {type(actions).__name__}") from e
    if a.shape != (num_envs, 12):
        raise ValueError(f"action: expected shape {(num_envs, 12)}, got {np.shape(actions)}")
    if not np.isfinite(a).all():
        # Name the first bad entry: in a batch of 64 the user must find which env sent it.
        bad = np.argwhere(~np.isfinite(a))
        i, j = (int(k) for k in bad[0])
        where = f"component {j}" if num_envs == 1 else f"env {i}, component {j}"
        raise ValueError(
            f"action: must be finite (no NaN or inf); "
            f"{'1 entry is' if len(bad) == 1 else f'{len(bad)} entries are'} not, the first "
            f"{a[i, j]} at {where}"
        )
    return a


class NetCaptureCore:
    """B capture episodes stepped together. Not a Gymnasium object; the envs wrap it.

    Attributes:
        state: the physics state of the B envs (``physics.State``); tests may poke it.
        rngs: one scenario generator per env (``np.random.Generator``).
    """

    def __init__(self, config: NetCaptureConfig, num_envs: int):
        if num_envs < 1:
            raise ValueError(f"num_envs: must be >= 1, got {num_envs}")
        self.config = config
        self.num_envs = int(num_envs)
        self._model: Model | None = None
        self.rngs: list[np.random.Generator] = [np.random.default_rng() for _ in range(num_envs)]
        self.state: State | None = None
        self._integrator = Integrator(config.integrator)
        self._threads = ThreadSolver(config.thread_solver)
        self.action_map = config.actions
        b = self.num_envs
        self.scenarios: list[Scenario | None] = [None] * b
        self.targets = np.zeros((b, 4, 3))
        self.drag_target = np.zeros((b, 3))
        self.first_contact = np.full(b, np.nan)
        self.prev_envelopment = np.zeros(b)
        self.prev_distance = np.zeros(b)
        self.prev_spin = np.zeros(b)
        self.steps = np.zeros(b, dtype=np.int64)
        self.tension = np.zeros((b, 0))
        self.max_tension = np.zeros(b)
        self.contact_count = np.zeros(b)
        self.envelopment = np.zeros(b)
        self.parts: dict[str, np.ndarray] = {}
        if config.debris_mesh is not None or config.sdf_spacing != _DEFAULT_SDF_SPACING:
            # A user's mesh, or a user's grid for the built-in debris, is built now, so that a
            # broken file or a grid too coarse for the debris fails at make (the default library
            # is built at the first reset: 2.6 s that a make alone should not cost).
            _ = self.model

    # --- pickling: the model (14 MB of SDF grids) is rebuilt from the cache on demand ---------
    def __getstate__(self) -> dict[str, Any]:
        d = self.__dict__.copy()
        d["_model"] = None
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__dict__.update(d)

    @property
    def model(self) -> Model:
        if self._model is None:
            cfg = self.config
            self._model = get_model(
                cfg.n_shapes,
                cfg.sdf_spacing,
                net_nodes=cfg.net_nodes,
                debris_mesh=cfg.debris_mesh,
                debris_mass=cfg.debris_mass,
                youngs_modulus=cfg.youngs_modulus,
            )
            self._prepare(self._model)
        return self._model

    def _prepare(self, model: Model) -> None:
        act = model.actuators
        edges = model.edges
        eidx, other = [], []
        for a in act:
            ids = np.nonzero((edges[:, 0] == a) | (edges[:, 1] == a))[0]
            eidx.append(ids)
            other.append(np.where(edges[ids, 0] == a, edges[ids, 1], edges[ids, 0]))
        # Corners of a grid have exactly two threads each.
        self._act_edges = np.array(eidx)  # (4, 2)
        self._act_other = np.array(other)  # (4, 2)
        n = model.n
        sub = np.round(np.linspace(0, n - 1, 4)).astype(int)  # rows/cols 0, 5, 10, 15
        self._sub_nodes = (sub[:, None] * n + sub[None, :]).ravel()
        self._allowable = (
            self.config.allowable_tension
            if self.config.allowable_tension is not None
            else model.net.allowable_tension
        )
        if self.tension.shape[1] != model.num_threads:
            self.tension = np.zeros((self.num_envs, model.num_threads))

    @property
    def allowable_tension(self) -> float:
        _ = self.model
        return float(self._allowable)

    # --- reset ---------------------------------------------------------------------------------
    def draw_scenario(self, rng: np.random.Generator) -> Scenario:
        cfg = self.config
        if isinstance(cfg.scenario, Scenario):
            return cfg.scenario
        if cfg.scenario == "random":
            seed = int(rng.integers(2**31 - 1))
            return random_scenario(
                seed,
                max_spin=cfg.max_spin,
                gap_range=cfg.gap_range,
                max_offset=cfg.max_offset,
                n_shapes=cfg.library_size,
                duration=cfg.max_time,
            )
        return paper_scenario(cfg.scenario)

    def reset(self, idx: np.ndarray) -> None:
        """Start new episodes in envs ``idx`` (int array), drawing from their ``rngs``."""
        model = self.model
        idx = np.asarray(idx, dtype=np.intp)
        if idx.size == 0 and self.state is not None:
            return  # a reset mask with no env in it (a worker's share of a sharded reset)
        scs = [self.draw_scenario(self.rngs[i]) for i in idx]
        new = initial_state(model, scs, [sc.shape_seed for sc in scs])
        if self.state is None:
            if len(idx) != self.num_envs:
                raise RuntimeError("the first reset must reset every env")
            self.state = new.copy()
            self.state.assign(idx, new)
        else:
            self.state.assign(idx, new)
        for j, i in enumerate(idx):
            self.scenarios[i] = scs[j]
        self.targets[idx] = np.array([sc.targets for sc in scs], dtype=float)
        self.drag_target[idx] = self.targets[idx].mean(axis=1) + np.asarray(
            self.config.drag_target_offset
        )
        self.first_contact[idx] = np.nan
        self.steps[idx] = 0
        self.tension[idx] = 0.0
        self.max_tension[idx] = 0.0
        self.contact_count[idx] = 0.0
        st = self.state.select(idx)
        env = metrics.envelopment(
            model, st.x, st.debris_pos, st.shape_id, reach=self.config.envelopment_reach
        )
        self.envelopment[idx] = env
        self.prev_envelopment[idx] = env
        self.prev_distance[idx] = np.sqrt(
            np.sum((st.debris_pos - self.drag_target[idx]) ** 2, axis=1)
        )
        self.prev_spin[idx] = np.sqrt(np.sum(st.debris_omega**2, axis=1))
        parts = self._parts(idx, st, env)
        if not self.parts:
            self.parts = {k: np.zeros((self.num_envs, *v.shape[1:])) for k, v in parts.items()}
        for k, v in parts.items():
            self.parts[k][idx] = v

    # --- observation ---------------------------------------------------------------------------
    def _parts(self, idx: np.ndarray, st: State, env: np.ndarray) -> dict[str, np.ndarray]:
        """Every observed quantity of the envs ``idx`` whose state is ``st``, float64."""
        model = self.model
        x, v = st.x, st.v
        m = x.shape[0]
        act = model.actuators
        tension = self.tension[idx]
        d = x[:, self._act_other] - x[:, act][:, :, None, :]  # (m, 4, 2, 3)
        length = np.sqrt(np.sum(d * d, axis=-1, keepdims=True))
        unit = d / np.maximum(length, 1e-12)
        tether = np.sum(tension[:, self._act_edges][..., None] * unit, axis=2)  # (m, 4, 3)
        rot = quat_to_matrix(st.debris_quat)
        omega_w = np.sum(rot * st.debris_omega[:, None, :], axis=-1)
        area3, _ = metrics.opening_area(model, x)
        t = st.t
        fc = self.first_contact[idx]
        tsc = np.where(np.isnan(fc), -1.0, t - np.nan_to_num(fc))
        col = lambda a: np.asarray(a, float).reshape(m, 1)  # noqa: E731
        return {
            "node_pos": x,
            "node_vel": v,
            "tension": tension,
            "tether_force": tether,
            "target": self.targets[idx],
            "drag_target": self.drag_target[idx],
            "debris_pos": st.debris_pos,
            "debris_vel": st.debris_vel,
            "debris_quat": st.debris_quat,
            "debris_omega": omega_w,
            "envelopment": col(env),
            "open_area": col(area3),
            "max_tension": col(self.max_tension[idx]),
            "contact_count": col(self.contact_count[idx]),
            "time": col(t),
            "time_since_contact": col(tsc),
        }

    def flat_obs(self) -> np.ndarray:
        """Flat observations of all envs, (B, OBS_DIM) float32, clipped into the bounds."""
        p = self.parts
        b = self.num_envs
        x = p["node_pos"]
        v = p["node_vel"]
        act = self.model.actuators
        centroid = x.mean(axis=1)
        cvel = v.mean(axis=1)
        out = np.concatenate(
            [
                x[:, act].reshape(b, 12),
                v[:, act].reshape(b, 12),
                p["tether_force"].reshape(b, 12),
                p["target"].reshape(b, 12),
                p["debris_pos"] - centroid,
                p["debris_vel"] - cvel,
                p["debris_quat"],
                p["debris_omega"],
                centroid,
                cvel,
                (x[:, self._sub_nodes] - centroid[:, None]).reshape(b, 48),
                p["open_area"],
                p["max_tension"],
                p["contact_count"],
                p["time"],
                p["time_since_contact"],
            ],
            axis=1,
        )
        return np.clip(out, OBS_LOW, OBS_HIGH).astype(np.float32)

    def dict_obs(self) -> dict[str, np.ndarray]:
        """Dict observations of all envs, each (B, ...) float32, clipped into the bounds."""
        out = {}
        for k, a in self.parts.items():
            lo, hi = _DICT_BOUNDS[k]
            out[k] = np.clip(a, lo, hi).astype(np.float32)
        return out

    def observation(self) -> np.ndarray | dict[str, np.ndarray]:
        return self.flat_obs() if self.config.obs_mode == "flat" else self.dict_obs()

    # --- step ----------------------------------------------------------------------------------
    def validate_actions(self, actions: Any) -> np.ndarray:
        """Actions (B, 12) as float64, or ValueError (nothing is changed)."""
        return validate_actions(actions, self.num_envs)

    def step(self, actions: np.ndarray) -> dict[str, Any]:
        """Advance every env by one control period. ``actions`` (B, 12), already validated.

        Returns per-env arrays: reward (B,), terminated (B,), truncated (B,), reason (B,) object,
        is_success (B,), reward_terms {name: (B,)}, envelopment, open_area, max_tension,
        max_contact_force (the largest estimated resolved contact peak [N]), thrust (B, 4, 3) [N],
        distance_to_target, first_contact_time (-1 before contact), time.
        """
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        cfg = self.config
        model = self.model
        b = self.num_envs
        amap = self.action_map
        thrust = amap.thrust(actions).reshape(b, 4, 3)
        u = thrust.reshape(b, 12) / amap.max_thrust
        dt = cfg.dt
        state = self.state
        dead = np.zeros(b, dtype=bool)
        max_t = np.zeros(b)
        max_f = np.zeros(b)
        tension = self.tension
        counts = zeros = np.zeros(b)
        for _ in range(cfg.num_substeps):
            new, info = step(
                model,
                state,
                thrust,
                dt,
                integrator=self._integrator,
                threads=self._threads,
                iterations=cfg.iterations,
                peak_forces=True,
            )
            assert info.tension_peak is not None and info.contact_peak is not None
            # The rope force of the reward and the thread-break event: the resolved peak, not
            # the step's average, which misses a snap's 16 us pulse by the step over it.
            peak = info.tension_peak.max(axis=1)
            fin = info.finite & ~dead
            ncon = info.contacts.count
            c = np.bincount(info.contacts.env, minlength=b).astype(float) if ncon else zeros
            if fin.all():  # the common case: no masking
                counts = c
                tension = info.tension
                max_t = np.maximum(max_t, peak)
                max_f = np.maximum(max_f, info.contact_peak)
            else:
                bad = np.nonzero(~fin)[0]
                # Keep the last finite state (or the frozen one) of a failed simulation.
                new.assign(bad, state.select(bad))
                dead[bad] = True
                counts = np.where(fin, c, counts)
                tension = np.where(fin[:, None], info.tension, tension)
                max_t = np.where(fin, np.maximum(max_t, peak), max_t)
                max_f = np.where(fin, np.maximum(max_f, info.contact_peak), max_f)
            if ncon:
                newly = fin & np.isnan(self.first_contact) & (c > 0)
                self.first_contact = np.where(newly, new.t, self.first_contact)
            state = new
            if dead.all():
                break
        self.state = state
        self.tension = tension
        self.max_tension = max_t
        self.contact_count = counts
        self.steps += 1

        x = state.x
        all_idx = np.arange(b)
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            env = metrics.envelopment(
                model, x, state.debris_pos, state.shape_id, reach=cfg.envelopment_reach
            )
            area3, _ = metrics.opening_area(model, x)
            dmin = metrics.actuator_min_distance(model, x)
            rel = x - state.debris_pos[:, None]
            nearest = np.sqrt(np.min(np.sum(rel * rel, axis=2), axis=1))
            radius = model.debris.bounding_radius[state.shape_id]
            dist = np.sqrt(np.sum((state.debris_pos - self.drag_target) ** 2, axis=1))
            spin = np.sqrt(np.sum(state.debris_omega**2, axis=1))
            parts = self._parts(all_idx, state, env)
        # A state that is finite can still give a non-finite measure (overflow): treat as failed.
        ok = ~dead & np.isfinite(env) & np.isfinite(area3) & np.isfinite(dist) & np.isfinite(spin)
        ok &= np.isfinite(parts["tether_force"]).all(axis=(1, 2)) & np.isfinite(nearest)
        dead = ~ok
        for k, v in parts.items():
            self.parts[k] = np.where(dead.reshape((b,) + (1,) * (v.ndim - 1)), self.parts[k], v)
        env = np.where(dead, self.prev_envelopment, env)
        area3 = np.where(dead, 0.0, area3)
        dist = np.where(dead, self.prev_distance, dist)
        spin = np.where(dead, self.prev_spin, spin)
        self.envelopment = env

        contacted = ~np.isnan(self.first_contact)
        enveloped = env >= cfg.enveloped_threshold
        broke = ~dead & (max_t > self._allowable)
        collided = ~dead & (dmin < cfg.actuator_collision)
        escaped = ~dead & (nearest > radius + cfg.escape_margin)
        failed = dead | broke | collided | escaped
        # The capture: wrapped, with the mouth closed (a passive net ends wrapped about the
        # debris with its mouth open at 3100 cm^2; the SMC's closes to 800).
        success = ~failed & enveloped & (area3 <= cfg.area_max)
        if cfg.success_radius is not None:
            success &= dist <= cfg.success_radius
        terminated = failed | (success & cfg.terminate_on_success)
        reason = np.full(b, None, dtype=object)
        for name, mask in (
            ("success", success & cfg.terminate_on_success),
            ("escaped", escaped),
            ("actuator_collision", collided),
            ("thread_broke", broke),
            ("nonfinite", dead),
        ):  # lowest priority first: later ones overwrite
            reason[mask] = name
        truncated = ~terminated & (self.steps >= cfg.episode_steps)

        live = ~dead
        ratio = max_t / self._allowable
        below = np.maximum(0.0, (cfg.area_min - area3) / cfg.area_min)
        above = np.where(enveloped, np.maximum(0.0, (area3 - cfg.area_max) / cfg.area_max), 0.0)
        terms = {
            "envelopment": np.where(live, cfg.w_envelopment * (env - self.prev_envelopment), 0.0),
            "tension": np.where(live, -cfg.w_tension * ratio * ratio, 0.0),
            "area": np.where(live, -cfg.w_area * (below + above), 0.0),
            "drag": np.where(live & contacted, cfg.w_drag * (self.prev_distance - dist), 0.0),
            "spin": np.where(live & contacted, cfg.w_spin * (self.prev_spin - spin), 0.0),
            "effort": -cfg.w_effort * np.mean(u * u, axis=1),
            "fuel": -cfg.w_fuel * np.abs(thrust).sum(axis=(1, 2)) * cfg.control_period,
            "failure": np.where(failed, -cfg.failure_penalty, 0.0),
        }
        reward = np.zeros(b)
        for k in REWARD_TERMS:  # fixed order: info["reward_terms"] sums exactly to the reward
            reward = reward + terms[k]
        self.prev_envelopment = env
        self.prev_distance = dist
        self.prev_spin = spin
        return {
            "reward": reward,
            "terminated": terminated,
            "truncated": truncated,
            "reason": reason,
            "is_success": success,
            "reward_terms": terms,
            "envelopment": env,
            "open_area": area3,
            "max_tension": max_t,
            "max_contact_force": max_f,
            "distance_to_target": dist,
            "first_contact_time": np.where(contacted, np.nan_to_num(self.first_contact), -1.0),
            "time": np.where(dead, self.parts["time"][:, 0], state.t),
            "thrust": thrust,
        }
