"""Thread strain left by the fast integrator: physical (the tension's own T / EA).

The paper's tensions stay below 1 N, a physical strain of about 1e-6 (T / EA with
EA = k l0 = 5.7e5 N). XPBD projects all the threads together each step, to ``THREAD_TOLERANCE``
(1e-7 strain), so the strain left is T / EA plus at most that.
"""

from __future__ import annotations

import numpy as np
import pytest

from physics import build_model, initial_state, metrics, paper_scenario, random_debris, step
from physics.solvers import DEFAULT_DT, SPLIT_MIN_DT, SPLIT_STRAIN, THREAD_TOLERANCE


def test_actuator_loads_cross_the_net_and_leave_physical_strain():
    model = build_model(random_debris(0))
    state = initial_state(model, [paper_scenario("paper-a")], [0])
    state.debris_pos[:] = 10.0  # out of the way
    corners = model.rest_positions[model.actuators]
    outward = (corners / np.linalg.norm(corners, axis=1, keepdims=True))[None]
    force, dt, ramp, hold = 20.0, 1e-3, 0.2, 0.1
    # The corners and the edges between them (10 kg on 15 threads in series) ring at
    # omega = sqrt(2 k / (15 M)) = 434 rad/s, with almost no damping (zeta ~ 1e-3). A
    # raised-cosine ramp over tau leaves an oscillation of about pi^2 / (omega tau)^2 = 1.3e-3 of
    # the load, and averaging over the hold's 7 periods takes it below 1e-3.
    ea = model.stiffness * model.rest_length
    edge_tension, edge_strain, excess, residual = [], 0.0, 0.0, 0.0
    for i in range(round((ramp + hold) / dt)):
        t = i * dt
        scale = 0.5 * (1.0 - np.cos(np.pi * min(t / ramp, 1.0)))
        state, info = step(model, state, force * scale * outward, dt)
        if t >= ramp:
            edge_tension.append(info.tension[0, model.edge_threads[0]])
            strain = metrics.thread_strain(model, state.x)[0]
            edge = model.edge_threads
            edge_strain = max(edge_strain, float(np.abs(strain - info.tension[0] / ea)[edge].max()))
            excess = max(excess, float((strain - info.tension[0] / ea).max()))
            residual = max(residual, float(info.thread_residual[0]))
    area, _ = metrics.opening_area(model, state.x)
    # Statics of a corner pulled along its diagonal by F between two edges at 90 degrees: each
    # edge carries F / sqrt(2), every thread of it alike. The net cannot open beyond 3600 cm^2.
    np.testing.assert_allclose(np.mean(edge_tension, axis=0), force / np.sqrt(2.0), rtol=1e-3)
    assert area[0] <= 0.36 * (1 + 1e-3)
    # Strain of the loaded threads: their own T / EA (2.5e-5 at 14.1 N) within the tolerance.
    assert edge_strain < THREAD_TOLERANCE
    # Elsewhere the interior is slack and flutters; what any thread has beyond its T / EA is
    # what the solver reports having left (it ends at its iteration limit in this flutter).
    assert excess <= max(residual, THREAD_TOLERANCE) * (1 + 1e-6)


@pytest.mark.parametrize(
    ("dt", "every"),
    [
        pytest.param(DEFAULT_DT, 1, id="default-step"),
        pytest.param(1e-3, 5, id="1ms", marks=pytest.mark.slow),
    ],
)
def test_the_passive_approach_leaves_physical_strain(dt, every):
    model = build_model(random_debris(0))
    state = initial_state(model, [paper_scenario("paper-a")], [0])
    ea = model.stiffness * model.rest_length
    worst_excess = 0.0
    residual = 0.0
    for i in range(round(3.0 / dt)):  # 1 s of approach, then 2 s of contact and wrapping
        state, info = step(model, state, None, dt)
        residual = max(residual, float(info.thread_residual.max()))
        if i % every == 0:
            # Each thread's strain beyond what its own tension explains (the state's tension:
            # its last sub-step's, where a step was split).
            strain = metrics.thread_strain(model, state.x)[0]
            excess = strain - np.maximum(state.tension[0], 0.0) / ea
            worst_excess = max(worst_excess, float(excess.max()))
    assert info.contacts.count > 0, "the run must reach contact"
    # Converged steps leave at most the tolerance; a step that ends at the iteration limit
    # (about 1 in 200 here) reports what it left, and that stays below the strain of the paper's
    # largest tensions (below 1 N: 1 N / EA = 1.8e-6).
    assert worst_excess <= max(residual, THREAD_TOLERANCE) * (1 + 1e-6)
    assert residual < 1.0 / ea


def test_corners_driven_inward_at_full_thrust_stay_converged():
    """Regression: full thrust drives the corners inward across a flat net whose threads are all
    at their rest length, so that most of them must go slack rather than push when a corner
    sweeps past its light neighbours. Clamping the would-be pushers after the solve, instead of
    solving again without them, made the Newton iterations diverge (5e2 strain in one step)."""
    model = build_model(random_debris(0))
    state = initial_state(model, [paper_scenario("paper-a")], [0])
    state.debris_pos[:] = 10.0  # out of the way
    corners = model.rest_positions[model.actuators]
    thrust = -model.net.max_thrust * np.sign(corners)[None]
    thrust[..., 2] = 0.0
    ea = model.stiffness * model.rest_length
    for _ in range(250):  # until the corners are 3 cm apart
        state, info = step(model, state, thrust, 1e-3)
        assert info.finite.all()
        assert info.thread_residual[0] <= THREAD_TOLERANCE
        excess = metrics.thread_strain(model, state.x)[0] - info.tension[0] / ea
        assert excess.max() <= THREAD_TOLERANCE
    assert metrics.actuator_min_distance(model, state.x)[0] < 0.05


def test_violent_random_thrust_stays_finite():
    """Random full-scale thrusts (100 N per axis, redrawn every 50 ms) whip the light nodes at
    metres per second, a quarter of a thread per step, where the Newton iterations fail. At the
    default step those steps are redone in halves (``SPLIT_STRAIN``), down to ``SPLIT_MIN_DT``,
    where the sweeps finish what still fails (without either, a run like this went non-finite at
    0.65 s). The state stays finite, each step reports the strain it left (the state's tension
    is its last sub-step's, the one its geometry satisfies), and a step that did not reach the
    smallest halves leaves at most ``SPLIT_STRAIN``."""
    from physics import random_scenario

    sc = random_scenario(7)
    model = build_model(sc.debris())
    state = initial_state(model, [sc], [0])
    rng = np.random.default_rng(0)
    ea = model.stiffness * model.rest_length
    dt = DEFAULT_DT
    halvings = int(np.floor(np.log2(dt / SPLIT_MIN_DT) + 1e-9))  # 4: 25 ms -> 1.6 ms
    split = 0
    for i in range(24):
        if i % 2 == 0:
            thrust = rng.uniform(-100.0, 100.0, size=(1, 4, 3))
        state, info = step(model, state, thrust, dt)
        assert info.finite.all(), f"non-finite at step {i}"
        excess = metrics.thread_strain(model, state.x)[0] - state.tension[0] / ea
        assert excess.max() <= max(info.thread_residual[0], THREAD_TOLERANCE) * (1 + 1e-6)
        split += int(info.substeps[0] > 1)
        if info.substeps[0] <= halvings:  # no path down to SPLIT_MIN_DT
            assert info.thread_residual[0] <= SPLIT_STRAIN
    assert split > 0, "the run must exercise the split"
