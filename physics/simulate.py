"""Run a capture from a state for a duration, recording the paper's critical variables.

This is the loop behind ``netcapture simulate``: it steps the physics at ``dt``, asks an optional
controller for thrust every ``control_period``, and records a time series every
``record_period`` plus a summary. Progress is shown with tqdm.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from physics import metrics
from physics.model import Model, State
from physics.rigid import quat_to_matrix
from physics.solvers import (
    DEFAULT_DT,
    Integrator,
    StepInfo,
    ThreadSolver,
    UntestedStepWarning,
    as_choice,
    step,
    untested_step,
)

__all__ = ["CaptureThresholds", "Controller", "Recording", "run"]

Controller = Callable[[State, StepInfo | None, np.ndarray], np.ndarray]
"""``controller(state, last_info, first_contact) -> thrust [N], shape (B, 4, 3)``, called every
control period: ``last_info`` is the last physics step's (None before the first step) and
``first_contact`` [s], shape (B,), the time of each simulation's first contact, NaN before it
(tracked at every physics step, so a contact between two ticks is not missed)."""

SAMPLE_NODES = ((4, 4), (4, 11), (11, 11), (11, 4))
"""Grid (row, col) of the four net nodes whose motion is recorded (paper Fig. 9), scaled to the
net's size."""


@dataclass(frozen=True)
class CaptureThresholds:
    """Definitions of the capture events (our choices; the paper gives none)."""

    enveloped: float = 0.7
    """Envelopment (see ``physics.metrics``) at or above which the debris counts as enveloped."""
    envelopment_reach: float = 0.05
    """How far beyond the debris' bounding radius the net counts for envelopment [m]."""
    actuator_collision: float = 0.10
    """Two actuators closer than this collide [m] (centre distance; the paper gives no size:
    taken as 10 cm bodies)."""
    escape_margin: float = 0.20
    """After first contact, the debris has escaped once its centre is farther than its bounding
    radius plus this from every node [m]."""
    pierce_depth: float = 0.005
    """The net counts as pierced once a node or thread point is found this far inside the debris
    [m] (5 thread radii; the soft contact itself allows 1 % of one radius at v_max), checked on
    the state at every record (``metrics.penetration``: after the step's contact correction, so
    that a large step's prediction does not count). A debris corner poking into a cell between
    threads does not count: a 4 cm mesh allows that."""


@dataclass
class Recording:
    """Time series (one row per record) and summary of a run, batch first."""

    series: dict[str, np.ndarray] = field(default_factory=dict)
    summary: list[dict[str, Any]] = field(default_factory=list)
    contact_points: list[np.ndarray] = field(default_factory=list)
    """Per record: contact points in the debris body frame [m], (C_b, 3), of simulation 0."""
    final_state: State | None = None
    """The state at the end of the run (the state passed in is not changed)."""


def _sample_nodes(n: int) -> np.ndarray:
    scale = (n - 1) / 15.0
    return np.array([round(r * scale) * n + round(c * scale) for r, c in SAMPLE_NODES])


def run(
    model: Model,
    state: State,
    *,
    duration: float,
    dt: float = DEFAULT_DT,
    integrator: Integrator = Integrator.XPBD,
    controller: Controller | None = None,
    control_period: float = 0.05,
    record_period: float = 0.05,
    thresholds: CaptureThresholds | None = None,
    progress: bool = True,
    threads: ThreadSolver = ThreadSolver.DIRECT,
    iterations: int | None = None,
) -> Recording:
    """Simulate B captures for ``duration`` [s] and record them.

    Forces are reported as physical peaks, not step averages: each step estimates the resolved
    peak tension of every thread and peak force of every contact (``step(...,
    peak_forces=True)``, ``physics.peaks``); the summary's ``max_tension_N`` and
    ``max_contact_force_N`` are their largest values over the run, and the series record their
    largest values over each record period (``record_period``, 50 ms by default): forces, not one
    step's impulse / dt. The step averages are kept as ``max_tension_avg_N`` and
    ``max_contact_force_avg_N``. Series ``contact_count`` is the last step's number of contact
    points, ``contact_fraction`` the fraction of the record period's steps that touched: the
    windows "in contact" are those with ``contact_fraction > 0``, a condition that means the same
    at any dt (the last step of a window touches in 28 % of such windows at 1 ms on paper-d, a
    bouncing contact, against 72 % at 25 ms). Series ``max_strike_speed_m_s`` is the fastest
    normal speed at which a point struck the debris in the record period
    (``StepInfo.strike_speed``), 0 where the contact only rested: a window with a strike has a
    pulse for its contact force, one without only the load of the points resting on the debris.

    Stops early for a simulation whose state goes non-finite (its summary says so); the others go
    on. Raises ValueError for a non-positive duration, dt or period; warns
    (``UntestedStepWarning``) for a step above the range its figures were measured in
    (``physics.solvers.untested_step``).
    """
    integrator = as_choice(Integrator, integrator, "integrator")
    threads = as_choice(ThreadSolver, threads, "threads")
    for name, val in (("duration", duration), ("dt", dt), ("control_period", control_period)):
        if not (np.isfinite(val) and val > 0):
            raise ValueError(f"{name}: must be a finite time > 0 s, got {val!r}")
    if not (np.isfinite(record_period) and record_period > 0):
        raise ValueError(f"record_period: must be a finite time > 0 s, got {record_period!r}")
    if dt > record_period:
        # Named as dt: a step longer than the record period is what a user typed (--dt 1).
        raise ValueError(f"dt: must be <= record_period ({record_period:g} s), got {dt!r}")
    thr = thresholds or CaptureThresholds()
    bsz = state.batch_size
    n_steps = round(duration / dt)
    ctrl_every = max(1, round(control_period / dt))
    rec_every = max(1, round(record_period / dt))
    for name, period, every in (
        ("control_period", control_period, ctrl_every),
        ("record_period", record_period, rec_every),
    ):
        # A period is counted in whole steps: --dt 0.03 would have controlled every 60 ms. Within
        # 1 % (the reference integrator's step, 0.95 of its stability limit, is no divisor).
        if abs(every * dt - period) > 0.01 * period:
            raise ValueError(
                f"dt: the {name} of {period:g} s is not a whole number of steps of {dt:g} s (it "
                f"would be {every * dt:g} s); take dt = {period:g} s / k for an integer k"
            )
    untested = untested_step(dt, integrator=integrator, threads=threads)
    if untested:
        warnings.warn(untested, UntestedStepWarning, stacklevel=2)
    samples = _sample_nodes(model.n)
    act = model.actuators
    lib = model.debris
    radius = lib.bounding_radius[state.shape_id]

    rows: dict[str, list[np.ndarray]] = {}
    contact_points: list[np.ndarray] = []

    def record(key: str, value: np.ndarray) -> None:
        rows.setdefault(key, []).append(np.array(value, copy=True))

    first_contact = np.full(bsz, np.nan)
    enveloped_at = np.full(bsz, np.nan)
    max_tension = np.zeros(bsz)
    max_contact = np.zeros(bsz)
    max_tension_avg = np.zeros(bsz)
    max_contact_avg = np.zeros(bsz)
    window_tension = np.zeros(bsz)  # largest peaks since the last record
    window_contact = np.zeros(bsz)
    window_strike = np.zeros(bsz)
    window_touch = np.zeros(bsz)  # steps in contact since the last record
    window_steps = 0
    max_strain = np.zeros(bsz)
    collided = np.zeros(bsz, dtype=bool)
    escaped = np.zeros(bsz, dtype=bool)
    pierced = np.zeros(bsz, dtype=bool)
    alive = np.ones(bsz, dtype=bool)
    failed_at = np.full(bsz, np.nan)
    fuel = np.zeros(bsz)
    thrust = np.zeros((bsz, 4, 3))
    info: StepInfo | None = None
    wall0 = time.perf_counter()
    bar = tqdm(total=n_steps, desc="simulate", unit="step", disable=not progress, mininterval=0.5)
    for i in range(n_steps):
        if controller is not None and i % ctrl_every == 0:
            thrust = np.where(alive[:, None, None], controller(state, info, first_contact), 0.0)
        new_state, info = step(
            model,
            state,
            thrust,
            dt,
            integrator=integrator,
            threads=threads,
            iterations=iterations,
            peak_forces=True,
        )
        bad = alive & ~info.finite
        if bad.any():
            failed_at[bad] = new_state.t[bad]
            alive &= ~bad
            # Keep the last finite state of a failed simulation so nothing NaN is recorded.
            new_state.assign(np.nonzero(bad)[0], state.select(np.nonzero(bad)[0]))
        state = new_state
        fuel += np.where(alive, np.abs(info.thrust).sum(axis=(1, 2)) * dt, 0.0)
        assert info.tension_peak is not None and info.contact_peak is not None
        assert info.strike_speed is not None
        peak_t = np.where(alive, info.tension_peak.max(axis=1), 0.0)
        peak_c = np.where(alive, info.contact_peak, 0.0)
        max_tension = np.maximum(max_tension, peak_t)
        max_contact = np.maximum(max_contact, peak_c)
        window_tension = np.maximum(window_tension, peak_t)
        window_contact = np.maximum(window_contact, peak_c)
        window_strike = np.maximum(window_strike, np.where(alive, info.strike_speed, 0.0))
        max_tension_avg = np.where(
            alive, np.maximum(max_tension_avg, info.tension.max(axis=1)), max_tension_avg
        )
        con = info.contacts
        counts = np.bincount(con.env, minlength=bsz)
        window_touch += counts > 0
        window_steps += 1
        if con.count:
            fmag = np.zeros(bsz)
            np.maximum.at(fmag, con.env, np.sqrt(np.sum(info.contact_force**2, axis=1)))
            max_contact_avg = np.where(alive, np.maximum(max_contact_avg, fmag), max_contact_avg)
            newly = np.isnan(first_contact) & (counts > 0)
            first_contact[newly] = state.t[newly]
        if (i + 1) % rec_every == 0 or i == n_steps - 1:
            x = state.x
            area3, areap = metrics.opening_area(model, x)
            env = metrics.envelopment(
                model, x, state.debris_pos, state.shape_id, reach=thr.envelopment_reach
            )
            rot = quat_to_matrix(state.debris_quat)
            strain = metrics.thread_strain(model, x).max(axis=1)
            max_strain = np.maximum(max_strain, strain)
            dmin = metrics.actuator_min_distance(model, x)
            pierced |= alive & (metrics.penetration(model, state) > thr.pierce_depth)
            collided |= dmin < thr.actuator_collision
            rel = x - state.debris_pos[:, None]
            nearest = np.sqrt(np.min(np.sum(rel * rel, axis=2), axis=1))
            escaped |= ~np.isnan(first_contact) & (nearest > radius + thr.escape_margin)
            hit = np.isnan(enveloped_at) & (env >= thr.enveloped)
            enveloped_at[hit] = state.t[hit]
            omega_w = np.einsum("bij,bj->bi", rot, state.debris_omega)
            record("t", state.t)
            record("max_tension_N", window_tension)
            record("max_strain", strain)
            record("open_area_cm2", area3 * 1e4)
            record("open_area_projected_cm2", areap * 1e4)
            record("envelopment", env)
            record("contact_count", counts)
            record("contact_fraction", window_touch / window_steps)
            record("max_contact_force_N", window_contact)
            record("max_strike_speed_m_s", window_strike)
            record("debris_pos_m", state.debris_pos)
            record("debris_vel_m_s", state.debris_vel)
            record("debris_omega_rad_s", omega_w)
            record("actuator_pos_m", x[:, act])
            record("actuator_vel_m_s", state.v[:, act])
            record("node_pos_m", x[:, samples])
            record("node_vel_m_s", state.v[:, samples])
            record("thrust_N", info.thrust)
            record("actuator_min_distance_m", dmin)
            sel = con.env == 0
            contact_points.append(con.p_body[sel].copy())
            window_tension = np.zeros(bsz)
            window_contact = np.zeros(bsz)
            window_strike = np.zeros(bsz)
            window_touch = np.zeros(bsz)
            window_steps = 0
        bar.update(1)
        if not alive.any():
            break
    bar.close()
    wall = time.perf_counter() - wall0
    series = {k: np.stack(v, axis=1) for k, v in rows.items()}  # (B, R, ...)
    rot = quat_to_matrix(state.debris_quat)
    omega_final = np.einsum("bij,bj->bi", rot, state.debris_omega)
    area3, _ = metrics.opening_area(model, state.x)
    env_final = series["envelopment"][:, -1] if "envelopment" in series else np.zeros(bsz)
    summaries = []
    for b in range(bsz):
        summaries.append(
            {
                "duration_s": float(state.t[b]),
                "wall_s": wall,
                "integrator": integrator.value,
                "threads": threads.value if integrator is Integrator.XPBD else None,
                "dt_s": dt,
                "first_contact_s": _opt(first_contact[b]),
                "enveloped_s": _opt(enveloped_at[b]),
                "envelopment_final": float(env_final[b]),
                "max_tension_N": float(max_tension[b]),
                "max_tension_avg_N": float(max_tension_avg[b]),
                "max_stress_Pa": float(metrics.thread_stress(model, max_tension[b])),
                "max_strain": float(max_strain[b]),
                "max_contact_force_N": float(max_contact[b]),
                "max_contact_force_avg_N": float(max_contact_avg[b]),
                "final_open_area_cm2": float(area3[b] * 1e4),
                "residual_spin_rad_s": [float(v) for v in omega_final[b]],
                "escaped": bool(escaped[b]),
                "actuator_collision": bool(collided[b]),
                "pierced": bool(pierced[b]),
                "fuel_Ns": float(fuel[b]),
                "nonfinite": bool(not alive[b]),
                "nonfinite_at_s": _opt(failed_at[b]),
            }
        )
    return Recording(
        series=series, summary=summaries, contact_points=contact_points, final_state=state
    )


def _opt(v: float) -> float | None:
    return None if np.isnan(v) else float(v)
