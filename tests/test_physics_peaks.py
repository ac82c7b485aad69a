"""Resolved peak forces (``physics.peaks``) against the ODE, the reference and steady loads."""

from __future__ import annotations

import numpy as np
import pytest
from physics_helpers import four_node_model, state_for
from scipy.integrate import solve_ivp

from physics import Integrator, box_debris, step
from physics.bench_peaks import CASES, DTS, REFERENCE_SAFETY, Case, _node_lands, run_case
from physics.contact import Contacts
from physics.peaks import (
    _share_at_touch,
    contact_peak_force,
    contact_pulse_coefficient,
    pulse_peak_factor,
    thread_peak_tension,
    thread_pulse_coefficient,
    thread_restitution,
)


def _ode_pulse(zeta: float) -> tuple[float, float]:
    """Peak of f = y + 2 zeta y' and the rebound -y' where f returns to zero, by integrating
    y'' + 2 zeta y' + y = 0 from y = 0, y' = 1 (independent of the closed forms)."""

    def rhs(_t, s):
        return [s[1], -2.0 * zeta * s[1] - s[0]]

    def force(_t, s):
        return s[0] + 2.0 * zeta * s[1]

    force.terminal = True
    force.direction = -1
    sol = solve_ivp(
        rhs, (0.0, 20.0), [0.0, 1.0], events=force, rtol=1e-11, atol=1e-13, dense_output=True
    )
    t_end = sol.t_events[0][0] if sol.t_events[0].size else sol.t[-1]
    t = np.linspace(0.0, t_end, 200001)
    y, yp = sol.sol(t)
    return float(np.max(y + 2.0 * zeta * yp)), float(-yp[-1])


@pytest.mark.parametrize("zeta", [0.0, 0.1, 0.215, 0.409, 0.5, 0.58, 0.9, 1.5])
def test_pulse_peak_factor_and_restitution_match_the_damped_oscillator(zeta):
    peak, rebound = _ode_pulse(zeta)
    # The grid of 2e5 points over tau < 20 samples the peak to (d tau)^2 ~ 1e-8.
    assert pulse_peak_factor(zeta) == pytest.approx(peak, rel=1e-6)
    if zeta < 1.0:
        assert thread_restitution(zeta) == pytest.approx(rebound, rel=1e-6)


def test_default_threads_between_light_nodes_peak_at_the_damper_force():
    # m_eff <= rho A l0 gives zeta >= 1/2: P is c itself.
    from physics import build_model

    model = build_model(box_debris((0.1, 0.1, 0.1), mass=1.0))
    light = ~np.isin(model.edges, model.actuators).any(axis=1)
    np.testing.assert_allclose(thread_pulse_coefficient(model)[light], model.damping, rtol=1e-12)


def _tolerance(case: Case, model) -> float:
    """What the comparison neglects, derived per case (see ``physics.bench_peaks.Case.refine``).

    The reference samples the pulse every h: a thread's first taut step has a stretch up to
    v0 h, which adds up to k v0 h to a peak P v0 (k h / P); the contact's peak, at omega t of
    order 1, is off by up to K v0 h (omega h / G of it, omega the point's contact frequency).
    The estimate itself is exact for an isolated spring-damper arrest; 1 % is left for the rest
    (the start-of-step direction, the other threads' and the debris' motion during the pulse).
    """
    h = REFERENCE_SAFETY * model.reference_dt_max() / case.refine
    if case.kind == "thread":
        return model.stiffness * h / float(thread_pulse_coefficient(model).min()) + 0.01
    # Light box: omega = omega_c sqrt(m_pt / m_rel) < 1.2 omega_c (m_rel from the case) and G
    # > 0.81 for any zeta (its minimum, near zeta = 0.3).
    return 1.2 * model.omega_contact * h / 0.81 + 0.01


SLOW = {"actuator-thrust", "corners-pull"}


@pytest.mark.parametrize(
    "case",
    [pytest.param(c, marks=pytest.mark.slow) if c.name in SLOW else c for c in CASES],
    ids=lambda c: c.name,
)
def test_peak_estimate_matches_the_resolved_reference_peak_at_every_step(case):
    model, _, _ = case.build()
    result = run_case(case)
    # The step average is no estimate: it falls as 1 / dt (it is 1 % of the peak at best).
    for dt in DTS:
        assert result.average[dt] < 0.5 * result.reference or case.name == "corners-pull"
    tol = _tolerance(case, model)
    if case.name == "corners-pull":
        # Two 10 kg corners arrested through the light node between them: the estimate is the
        # exact undamped chain (zeta = 5e-3: G = 1 - 0.8 % ) by the symmetry that holds the
        # edge node still; 25 % is the aim for a cascade, where XPBD's arrest loses the
        # rebound 1 / (1 + e) (e = 0.30, -23 %) of the light nodes' later snaps.
        tol = 0.25
    for dt in DTS:
        assert result.ratio(dt) == pytest.approx(1.0, abs=tol), f"dt = {dt}"


@pytest.mark.parametrize("name", ["light-snap", "light-snap-soft"])
def test_light_snap_is_the_damper_force_c_v(name):
    # zeta = 0.50 for m_eff = 1.8e-4 kg at any modulus: the peak is c v0 at the instant of
    # arrival, c = 2 zeta sqrt(rho A l0 k) (50.6 N s/m at 180 GPa, 7.15 at 3.6 GPa).
    model, state, thrust = next(c for c in CASES if c.name == name).build()
    dt = 1e-3
    new, info = step(model, state, thrust, dt)
    est = thread_peak_tension(model, state, new, info, dt)
    assert est.max() == pytest.approx(model.damping * 0.05, rel=2e-3)
    assert est[0, 0] == est.max()  # thread 0-1, and nothing on the slack ones
    np.testing.assert_array_equal(est[0, 1:], 0.0)


@pytest.mark.parametrize("dt", DTS)
@pytest.mark.parametrize("pull", ["opposed", "dragged"])
def test_a_steady_load_gives_back_its_step_average(dt, pull):
    # Two pairs of 10 kg corners, each on a taut thread (0-1 and 2-3; the threads between the
    # pairs half slack): held apart by opposed 20 N thrusts (T = 20 N at rest), or the first of
    # each pair dragging the second (T = 10 N, both pairs accelerating alike).
    model = four_node_model(node_mass=10.0)
    l0 = model.rest_length
    x = np.array([[0.0, 0, 0], [l0, 0, 0], [0.0, 0.5 * l0, 0], [l0, 0.5 * l0, 0]])
    state = state_for(model, x)
    thrust = np.zeros((1, 4, 3))
    thrust[0, [1, 2], 0] = 20.0  # actuators 1 and 2 are nodes 1 and 3
    if pull == "opposed":
        thrust[0, [0, 3], 0] = -20.0  # nodes 0 and 2
    # Switched on at once, the load rings the pair at sqrt(k / 5 kg) = 1681 rad/s, which XPBD's
    # implicit steps damp (omega dt >= 1.7); once that has died out the thread is steady.
    for i in range(40):
        new, info = step(model, state, thrust, dt)
        est = thread_peak_tension(model, state, new, info, dt)
        if i >= 30:
            # Steady: no arrival speed along the thread, no impulsive part: the average back.
            np.testing.assert_allclose(est, info.tension, rtol=1e-6, atol=1e-9)
        state = new
    taut = [0, 1]  # threads 0-1 and 2-3
    np.testing.assert_allclose(
        info.tension[0, taut], 20.0 if pull == "opposed" else 10.0, rtol=1e-3
    )
    np.testing.assert_array_equal(info.tension[0, 2:], 0.0)


def test_a_node_pressed_on_the_debris_gives_back_its_load():
    model = four_node_model(node_mass=1.0, debris=box_debris((0.2, 0.2, 0.2), mass=1e6))
    x = np.array([[0.0, 0, 0.1 + 1e-3], [0.018, 0, 0.13], [0.018, 0.01, 0.13], [0.028, 0.01, 0.13]])
    state = state_for(model, x, debris_pos=np.zeros(3))
    thrust = np.zeros((1, 4, 3))
    thrust[0, 0, 2] = -10.0
    for i in range(20):
        new, info = step(model, state, thrust, 1e-3, peak_forces=True)
        if i >= 10:
            fn = np.einsum("ci,ci->c", info.contact_force, info.contacts.normal)
            assert fn.sum() == pytest.approx(10.0, rel=1e-3)
            np.testing.assert_allclose(contact_peak_force(model, state, info, 1e-3), fn, rtol=1e-9)
            # At rest on the face: no strike (``StepInfo.strike_speed``).
            assert info.strike_speed[0] == 0.0
        state = new


def _thread_contacts(envs: list[int]) -> Contacts:
    """Per simulation: node 0's point, the three points of thread 0-1 (t = 1/4, 1/2, 3/4) and
    node 1's point: four points on each node at the step's end (a thread point counts at both
    ends), so ``scale`` is 1/4 for all."""
    env = np.repeat(envs, 5)
    a = np.tile([0, 0, 0, 0, 1], len(envs))
    b = np.tile([0, 1, 1, 1, 1], len(envs))
    t = np.tile([0.0, 0.25, 0.5, 0.75, 0.0], len(envs))
    z, z3 = np.zeros(env.size), np.zeros((env.size, 3))
    return Contacts(
        env=env, a=a, b=b, t=t, p=z3, p_body=z3, r=z3, normal=z3, depth=z, w=z + 1.0,
        scale=z + 0.25, is_node=t == 0.0,
    )  # fmt: skip


def test_a_strike_is_shared_by_the_points_touching_before_its_peak():
    rise = np.full(10, 1e-5)
    # Simulation 0: the thread tilted, node 0 touches first and its points follow 4 ms apart;
    # simulation 1: all five touch together (a thread landing flat).
    touch = np.concatenate([[0.0, 4e-3, 8e-3, 12e-3, 16e-3], np.zeros(5)])
    share = _share_at_touch(_thread_contacts([0, 1]), touch, rise, nodes=4)
    # Point k touches with k points of node 0 in contact (itself included); node 1's own
    # point last, with all four of node 1's.
    np.testing.assert_array_equal(share[:5], [1.0, 1 / 2, 1 / 3, 1 / 4, 1 / 4])
    np.testing.assert_array_equal(share[5:], 0.25)  # = contacts.scale
    # A point touching within another's rise shares that one's peak; each simulation alone
    # gives the same shares (bit for bit).
    alone = _share_at_touch(_thread_contacts([0]), touch[:5], rise[:5], nodes=4)
    np.testing.assert_array_equal(alone, share[:5])
    close = _share_at_touch(_thread_contacts([0]), np.array([0.0, 5e-6, 1, 1, 1]), rise[:5], 4)
    assert close[0] == 0.5 and close[1] == 0.5


def test_contact_pulse_uses_the_debris_generalised_mass():
    # Off centre on a 2 g box the point's relative mass is 1 / (w + 1/M + (r x n)^2 / I): the
    # pulse coefficient differs from the anvil's G(zeta_c) omega_c m_pt.
    light, heavy = CASES[4], CASES[3]
    p = []
    for case in (heavy, light):
        model, state, thrust = case.build()
        _, info = step(model, state, thrust, 1e-3)
        p.append(float(contact_pulse_coefficient(model, state, info)[0]))
    m_pt = 3.6e-4
    assert p[0] == pytest.approx(
        float(pulse_peak_factor(model.zeta_contact)) * model.omega_contact * m_pt, rel=1e-4
    )
    assert p[1] < 0.95 * p[0]


def test_reference_is_the_resolved_force_the_estimate_is_compared_with():
    # The reference's own peak converges as its step shrinks (what ``refine`` relies on): the
    # light snap at h and h / 10 differ by the sampling term k v0 h, the estimate is the limit.
    case = CASES[0]
    model, state, thrust = case.build()
    h = REFERENCE_SAFETY * model.reference_dt_max()
    peaks = []
    for hh in (h, h / 10):
        s, peak = state, 0.0
        for _ in range(int(5e-5 / hh)):
            s, info = step(model, s, thrust, hh, integrator=Integrator.REFERENCE)
            peak = max(peak, float(info.tension.max()))
        peaks.append(peak)
    cv = model.damping * 0.05
    assert cv < peaks[1] < peaks[0] <= cv + model.stiffness * 0.05 * h * 1.01
    assert peaks[1] - cv < model.stiffness * 0.05 * h / 10 * 1.01


@pytest.mark.parametrize("dt", DTS)
def test_strike_speed_is_the_arrival_speed_and_zero_at_rest(dt):
    # A node falling at 0.1 m/s onto a 100 kg box touches inside a step at every dt; it flies
    # freely until then (no thrust, no hooks, its threads slack), so it arrives at 0.1 m/s. The
    # reference reads the same speed at its first step in contact.
    model, state, thrust = _node_lands(0.25e-3)()
    s, speeds = state, []
    for _ in range(max(1, round(5e-3 / dt))):
        s, info = step(model, s, thrust, dt, peak_forces=True)
        speeds.append(float(info.strike_speed[0]))
        if info.contacts.count:
            break
    assert speeds[-1] == pytest.approx(0.1, rel=1e-9)
    assert all(v == 0.0 for v in speeds[:-1])  # no contact, no strike
    h = REFERENCE_SAFETY * model.reference_dt_max()
    s = state
    for _ in range(round(5e-3 / h)):
        s, info = step(model, s, thrust, h, integrator=Integrator.REFERENCE, peak_forces=True)
        if info.contacts.count:
            break
    assert info.contacts.count
    assert float(info.strike_speed[0]) == pytest.approx(0.1, rel=1e-3)
