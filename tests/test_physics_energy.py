"""Energy without thrust: it only falls, and it bounds how fast passive actuators can close in.

The paper's passive scenario a ends with the four actuators colliding and a zero opening area
within 6.3 s of first contact. Without thrust, the centre-of-mass kinetic energy of net,
actuators and debris can only fall (tension-only Kelvin-Voigt threads, damped contacts and
friction dissipate; their stored elastic energy is negligible), which bounds the actuators'
closing speed: ``physics.metrics.collision_time_bound``. Through the same contacts, the momentum of
the whole system changes by exactly the thrust's impulse (Newton's third law in the contact
passes and the thread solve).
"""

from __future__ import annotations

import numpy as np
import pytest

from physics import DEFAULT_DT, build_model, initial_state, metrics, paper_scenario, step


def _paper_batch():
    names = ["paper-a", "paper-b", "paper-c", "paper-d"]
    scen = [paper_scenario(n) for n in names]
    model = build_model(scen[0].debris())
    return scen, model, initial_state(model, scen, [0] * 4)


def test_relative_kinetic_energy_of_the_paper_start_is_the_two_body_formula() -> None:
    # At t = 0 every node moves at v (4 cm/s along z), the debris is at rest and spins at omega:
    # E = mu v^2 / 2 + omega . I omega / 2, mu = M m / (M + m) the reduced mass.
    _scen, model, state = _paper_batch()
    big_m = model.mass.sum()
    m = model.debris.mass[0]
    mu = big_m * m / (big_m + m)
    w = state.debris_omega  # body frame, where the inertia is diagonal
    spin = 0.5 * np.einsum("bi,i,bi->b", w, model.debris.inertia[0], w)
    expected = 0.5 * mu * 0.04**2 + spin
    np.testing.assert_allclose(metrics.relative_kinetic_energy(model, state), expected, rtol=1e-12)
    # Bound for a pair of 10 kg actuators 0.6 m apart closing to 0.1 m: (0.6 - 0.1) / sqrt(4 E / m).
    bound = metrics.collision_time_bound(model, state, distance=0.1)
    np.testing.assert_allclose(bound, 0.5 / np.sqrt(4.0 * expected / 10.0), rtol=1e-9)
    with pytest.raises(ValueError, match="distance"):
        metrics.collision_time_bound(model, state, distance=0.0)


def test_passive_actuators_cannot_collide_within_the_papers_time_in_a() -> None:
    # Paper scenario a: with 4.7e-4 J to spend, two actuators 60 cm apart need >= 36 s to come
    # within 10 cm, far beyond the paper's 20 s run (6.3 s after its first contact).
    _, model, state = _paper_batch()
    bound = metrics.collision_time_bound(model, state, distance=0.10)
    assert bound[0] > 20.0
    assert bound[:3].min() > 30.0  # a-c: 1 rad/s spins
    assert bound[3] < 20.0  # d: 6.28 rad/s carries 15x the energy; the bound allows it there


@pytest.mark.parametrize("dt", [DEFAULT_DT])
def test_energy_never_rises_without_thrust(dt: float) -> None:
    # 8 s of the four paper scenarios, passive, through first contact and the wrap (d despins
    # and loses 78 % of its energy by then): the energy never exceeds its start value, up to the
    # round-off of the sum (1e-12 relative).
    _, model, state = _paper_batch()
    e0 = metrics.relative_kinetic_energy(model, state)
    e_max = e0.copy()
    for _ in range(round(8.0 / dt)):
        state, _ = step(model, state, np.zeros((4, 4, 3)), dt)
        e_max = np.maximum(e_max, metrics.relative_kinetic_energy(model, state))
    assert np.all(e_max <= e0 * (1.0 + 1e-12))
    assert np.all(metrics.relative_kinetic_energy(model, state) < 0.9 * e0)  # contact dissipated


def test_contact_and_threads_pass_momentum_on_thrust_adds_exactly_its_impulse() -> None:
    # Newton's third law through the contact passes (normal, restitution, both frictions) and
    # the thread solve: over 4 s of the four paper scenarios at the default step, through first
    # contact (1.0-2.6 s) and the start of the wrap, the momentum of net, actuators and debris
    # changes by exactly the thrust's impulse, sum(F) dt per step. The thrust is random and
    # small (0.2 N per axis r.m.s., the SMC's scale), so that it moves the momentum by an amount
    # the check must account for. Round-off: each step adds a few ulps of the largest momentum
    # term per body, as in tests/test_physics_net.py's free net.
    _, model, state = _paper_batch()
    rng = np.random.default_rng(0)

    def momentum(s):  # (B, 3) [kg m/s]
        m = model.mass[None, :, None]
        return (m * s.v).sum(axis=1) + model.debris.mass[s.shape_id][:, None] * s.debris_vel

    p0 = momentum(state)
    impulse = np.zeros_like(p0)
    n_steps = round(4.0 / DEFAULT_DT)
    touched = np.zeros(4, bool)
    for _ in range(n_steps):
        state, info = step(model, state, rng.normal(0.0, 0.2, (4, 4, 3)), DEFAULT_DT)
        impulse += info.thrust.sum(axis=1) * DEFAULT_DT
        touched[np.unique(info.contacts.env)] = True
    assert touched.all(), "every scenario must reach contact"
    m = model.mass[None, :, None]
    scale = (m * np.abs(state.v)).sum(axis=(1, 2)) + model.debris.mass[state.shape_id] * np.abs(
        state.debris_vel
    ).sum(axis=1)
    bound = n_steps * (model.num_nodes + 1) * 8 * np.finfo(float).eps * scale
    assert np.all(np.abs(momentum(state) - p0 - impulse).max(axis=1) <= bound)
    assert np.all(np.abs(impulse).max(axis=1) > 1e3 * bound)  # the thrust's share is not noise
