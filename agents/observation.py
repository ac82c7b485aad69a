"""Observations from the physics state, and the adapter that runs a policy in the simulate loop.

The observation layout is the env's (``netcapture_env.OBS_SLICES``, 120 floats, the net's initial
frame). :func:`obs_slices` returns it, imported lazily so that ``agents`` can be imported before
(or without) the env; :data:`CONTRACT_LAYOUT` is the layout agreed with the env and is used only
when the env does not export one.

:func:`build_observation` computes the observation as a pure function of (model, state, last step
info, targets, first-contact time); :class:`PolicyController` turns any ``Policy`` into a
``physics.simulate.Controller`` (state, info, first_contact) -> thrust [N] (B, 4, 3).

netcapture_env computes its observation inside its batched core (``NetCaptureCore``, from its own
substep loop), not as a function of a physics state, so this module rebuilds the same layout from
(model, state, info): same quantities, frame, node subsample (net nodes relative to the net
centroid) and clipping bounds. Two differences, both from what ``physics.simulate.run`` hands a
controller: "max_tension" and "contact_count" are those of the last physics step, where the env
reports the maximum / last count over its control period.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from physics import Model, State, StepInfo

__all__ = [
    "CONTRACT_LAYOUT",
    "PolicyController",
    "build_observation",
    "layout_slices",
    "obs_slices",
    "tether_force",
]

CONTRACT_LAYOUT: tuple[tuple[str, int], ...] = (
    ("actuator_pos", 12),
    ("actuator_vel", 12),
    ("tether_force", 12),
    ("target", 12),
    ("debris_rel_pos", 3),
    ("debris_rel_vel", 3),
    ("debris_quat", 4),
    ("debris_omega", 3),
    ("net_centroid", 3),
    ("net_centroid_vel", 3),
    ("net_nodes", 48),
    ("open_area", 1),
    ("max_tension", 1),
    ("contact_count", 1),
    ("time", 1),
    ("time_since_contact", 1),
)
"""(name, size) in order: the observation contract agreed with netcapture_env (120 floats)."""


def layout_slices(layout: tuple[tuple[str, int], ...] = CONTRACT_LAYOUT) -> dict[str, slice]:
    """Slices of a (name, size) layout."""
    out: dict[str, slice] = {}
    i = 0
    for name, size in layout:
        out[name] = slice(i, i + size)
        i += size
    return out


_SLICES: dict[str, slice] | None = None


def obs_slices() -> dict[str, slice]:
    """The env's ``OBS_SLICES`` (the contract layout if netcapture_env does not export one)."""
    global _SLICES
    if _SLICES is None:
        try:
            from netcapture_env import OBS_SLICES  # type: ignore[attr-defined]

            _SLICES = dict(OBS_SLICES)
        except ImportError:
            _SLICES = layout_slices()
    return _SLICES


def obs_dim() -> int:
    return max(s.stop for s in obs_slices().values())


def _incident(model: Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each actuator's threads: (actuator slot, thread index, other end node)."""
    slots, threads, others = [], [], []
    for k, node in enumerate(model.actuators):
        for t, (a, b) in enumerate(model.edges):
            if a == node or b == node:
                slots.append(k)
                threads.append(t)
                others.append(b if a == node else a)
    return np.array(slots), np.array(threads), np.array(others)


_INCIDENT_CACHE: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def tether_force(model: Model, x: np.ndarray, tension: np.ndarray) -> np.ndarray:
    """Net thread force on each actuator [N], (B, 4, 3): the sum over its threads of the tension
    times the unit vector from the actuator to the thread's other end (what a load cell reads)."""
    key = id(model)
    if key not in _INCIDENT_CACHE:
        _INCIDENT_CACHE[key] = _incident(model)
    slots, threads, others = _INCIDENT_CACHE[key]
    act_nodes = np.asarray(model.actuators)[slots]
    d = x[:, others] - x[:, act_nodes]  # (B, K, 3)
    n = np.sqrt(np.sum(d * d, axis=2, keepdims=True))
    u = np.divide(d, n, out=np.zeros_like(d), where=n > 0)
    f = u * tension[:, threads][:, :, None]
    return np.stack([f[:, slots == k].sum(axis=1) for k in range(4)], axis=1)


def _net_sample_nodes(n: int, k: int = 4) -> np.ndarray:
    idx = np.round(np.linspace(0, n - 1, k)).astype(int)
    return (idx[:, None] * n + idx[None, :]).reshape(-1)


def build_observation(
    model: Model,
    state: State,
    info: StepInfo | None,
    targets: np.ndarray,
    t_contact: np.ndarray,
) -> np.ndarray:
    """Observation (B, 120) float32 from the physics state, in the contract layout.

    Args:
        model, state: the physics (the world frame is the net's initial frame).
        info: the last step's info (thread tension, contacts); None before the first step.
        targets: actuator targets [m], (4, 3) or (B, 4, 3).
        t_contact: time of first contact per env [s], (B,), NaN before contact.
    """
    from physics import metrics
    from physics.rigid import quat_to_matrix

    sl = obs_slices()
    b = state.batch_size
    x, v = state.x, state.v
    act = np.asarray(model.actuators)
    obs = np.zeros((b, max(s.stop for s in sl.values())))

    def put(name: str, val: np.ndarray) -> None:
        if name in sl:
            obs[:, sl[name]] = np.asarray(val, float).reshape(b, -1)

    tension = info.tension if info is not None else np.zeros((b, model.num_threads))
    centroid = x.mean(axis=1)
    centroid_v = v.mean(axis=1)
    rot = quat_to_matrix(state.debris_quat)
    put("actuator_pos", x[:, act])
    put("actuator_vel", v[:, act])
    put("tether_force", tether_force(model, x, tension))
    put("target", np.broadcast_to(np.asarray(targets, float), (b, 4, 3)))
    put("debris_rel_pos", state.debris_pos - centroid)
    put("debris_rel_vel", state.debris_vel - centroid_v)
    put("debris_quat", state.debris_quat)
    put("debris_omega", np.einsum("bij,bj->bi", rot, state.debris_omega))
    put("net_centroid", centroid)
    put("net_centroid_vel", centroid_v)
    put("net_nodes", x[:, _net_sample_nodes(model.n)] - centroid[:, None])
    put("open_area", metrics.opening_area(model, x)[0])
    put("max_tension", tension.max(axis=1) if tension.size else np.zeros(b))
    cnt = np.zeros(b)
    if info is not None and info.contacts.count:
        cnt = np.bincount(info.contacts.env, minlength=b).astype(float)
    put("contact_count", cnt)
    put("time", state.t)
    tc = np.asarray(t_contact, float)
    put("time_since_contact", np.where(np.isnan(tc), -1.0, state.t - tc))
    bounds = _env_bounds()
    if bounds is not None and bounds[0].shape[0] == obs.shape[1]:
        obs = np.clip(obs, bounds[0], bounds[1])
    return obs.astype(np.float32)


def _env_bounds() -> tuple[np.ndarray, np.ndarray] | None:
    """The env's observation bounds (the env clips into them), when it is importable."""
    try:
        from netcapture_env.core import OBS_HIGH, OBS_LOW  # type: ignore[attr-defined]
    except ImportError:
        return None
    return np.asarray(OBS_LOW, float), np.asarray(OBS_HIGH, float)


class PolicyController:
    """A ``physics.simulate.Controller`` driven by a policy: (state, info) -> thrust [N].

    First contact per env comes from ``physics.simulate.run`` (its third argument, tracked at
    every physics step); called from another loop without it, the last step's contacts are used.
    Builds the observation and maps the policy's action to thrust with the policy's
    ``action_map`` (a policy without one: thrust = clip(action, -1, 1) x max_thrust). Set
    ``record`` to keep every observation.
    """

    def __init__(
        self,
        policy: Any,
        model: Model,
        targets: np.ndarray,
        *,
        obs_fn: Callable[..., np.ndarray] | None = None,
        record: bool = False,
    ) -> None:
        self.policy = policy
        self.model = model
        self.targets = np.asarray(targets, float)
        self.obs_fn = obs_fn or build_observation
        self.t_contact: np.ndarray | None = None
        self.record = record
        self.observations: list[np.ndarray] = []
        self.times: list[np.ndarray] = []

    def __call__(
        self, state: State, info: StepInfo | None, first_contact: np.ndarray | None = None
    ) -> np.ndarray:
        b = state.batch_size
        if self.t_contact is None or self.t_contact.shape[0] != b:
            self.t_contact = np.full(b, np.nan)
            if hasattr(self.policy, "reset"):
                self.policy.reset()
        if first_contact is not None:
            # physics.simulate.run tracks first contact at every physics step.
            new = np.isnan(self.t_contact) & ~np.isnan(first_contact)
            self.t_contact[new] = first_contact[new]
        elif info is not None and info.contacts.count:
            # A loop of one's own: contacts of the last step only.
            touched = np.bincount(info.contacts.env, minlength=b) > 0
            new = touched & np.isnan(self.t_contact)
            self.t_contact[new] = state.t[new]
        obs = self.obs_fn(self.model, state, info, self.targets, self.t_contact)
        if self.record:
            self.observations.append(np.array(obs, copy=True))
            self.times.append(state.t.copy())
        a = np.asarray(self.policy.act(obs), float).reshape(b, 4, 3)
        amap = getattr(self.policy, "action_map", None)
        if amap is None:  # a policy of one's own without a map: actions as thrust / F_max
            return np.clip(a, -1.0, 1.0) * self.model.net.max_thrust
        return amap.thrust(a)
