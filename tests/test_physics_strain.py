"""Thread strain left by the fast integrator: the open part of the physics issue.

The paper's tensions stay below 1 N, i.e. a physical strain of about 1e-6 (T / EA). XPBD at the
default 1 ms step rebuilds each tension from zero every step and leaves T dt^2 / m_node of
stretch per thread instead (see ``physics.solvers``). These tests pin both facts: the strain
that loads between actuators leave (carried by the edge constraints: physical), and the strain
the passive paper-a approach leaves (not yet physical, marked as an expected failure so that a
solver that fixes it turns this suite red until the mark is removed).
"""

from __future__ import annotations

import numpy as np
import pytest

from physics import build_model, initial_state, metrics, paper_scenario, random_debris, step


def test_actuator_loads_leave_physical_strain_through_the_edge_constraints():
    model = build_model(random_debris(0))
    state = initial_state(model, [paper_scenario("paper-a")], [0])
    state.debris_pos[:] = 10.0  # out of the way
    corners = model.rest_positions[model.actuators]
    thrust = 20.0 * (corners / np.linalg.norm(corners, axis=1, keepdims=True))[None]
    for _ in range(200):
        state, info = step(model, state, thrust, 1e-3)
    area, _ = metrics.opening_area(model, state.x)
    # Statics of a corner pulled along its diagonal by F between two edges at 90 degrees:
    # each edge carries F / sqrt(2). The net cannot open beyond its 3600 cm^2.
    edge = info.tension[0, model.edge_threads[0]]
    np.testing.assert_allclose(edge, 20.0 / np.sqrt(2.0), rtol=1e-3)
    assert area[0] <= 0.36 * (1 + 1e-3)
    # Strain: the threads' own T / EA (2.5e-5 at 14 N) plus XPBD's residual on the light
    # nodes, which these loads do not reach: within a few times T / EA.
    assert metrics.thread_strain(model, state.x).max() < 5 * 14.2 / (model.stiffness * 0.04)


@pytest.mark.xfail(strict=True, reason="XPBD at 1 ms leaves ~5.7e-3 strain at 0.03 N (issue 2)")
def test_the_passive_approach_leaves_physical_strain():
    model = build_model(random_debris(0))
    state = initial_state(model, [paper_scenario("paper-a")], [0])
    worst = 0.0
    for i in range(3000):
        state, info = step(model, state, None, 1e-3)
        if i % 25 == 0:
            worst = max(worst, float(metrics.thread_strain(model, state.x).max()))
    # Physical: the tension's own T / EA, with a factor 10 of margin (tensions here ~0.03 N).
    t_max = float(info.tension.max())
    assert worst < 10 * max(t_max, 0.1) / (model.stiffness * model.rest_length)
