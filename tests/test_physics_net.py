"""The net on its own: one thread, energy, momentum, validation."""

from __future__ import annotations

import numpy as np
import pytest
from physics_helpers import four_node_model, net_energy, state_for

from physics import (
    ContactParams,
    Integrator,
    NetParams,
    ThreadSolver,
    build_model,
    random_debris,
    step,
)
from physics.model import Model

INTEGRATORS = [Integrator.XPBD, Integrator.REFERENCE]


def _one_thread_positions(model: Model, stretch: float) -> np.ndarray:
    """Nodes of a 2 x 2 net with only thread (0, 1) taut, stretched by ``stretch`` [m]."""
    l0 = model.rest_length
    return np.array(
        [
            [0.0, 0.0, 0.0],
            [l0 + stretch, 0.0, 0.0],
            [0.0, 0.5 * l0, 0.0],  # thread (0, 2): 0.5 l0, slack
            [0.3 * l0, 0.5 * l0, 0.0],  # threads (2, 3) and (1, 3): slack
        ]
    )


def test_thread_oscillates_at_sqrt_k_over_m_eff_then_goes_slack():
    m = 1e-3
    model = four_node_model(node_mass=m, damping_ratio=0.0)
    k = model.stiffness
    omega = np.sqrt(k / (m / 2))  # m_eff = m1 m2 / (m1 + m2)
    eps = 1e-5
    state = state_for(model, _one_thread_positions(model, eps))
    dt = 2e-8
    assert dt < model.reference_dt_max()
    length = []
    for _ in range(int(0.6 * np.pi / omega / dt)):
        state, _ = step(model, state, None, dt, integrator=Integrator.REFERENCE)
        length.append(np.linalg.norm(state.x[0, 1] - state.x[0, 0]))
    stretch = np.array(length) - model.rest_length
    t = dt * np.arange(1, len(stretch) + 1)
    # Released at rest, the taut thread follows eps cos(omega t) until it is slack at a quarter
    # period. Symplectic Euler staggers velocities half a step behind positions, so starting
    # from v = 0 runs its clock dt / 2 ahead; its frequency error is (omega dt)^2 / 24 = 5e-7
    # and the linearly interpolated crossing is good to (omega dt)^2 ~ 1e-5: 1e-4 is safe.
    i = np.nonzero(stretch < 0)[0][0]
    t_cross = t[i - 1] + dt * stretch[i - 1] / (stretch[i - 1] - stretch[i])
    assert t_cross + dt / 2 == pytest.approx(np.pi / (2 * omega), rel=1e-4)
    taut = t < 0.9 * t_cross
    expected = eps * np.cos(omega * (t[taut] + dt / 2))
    np.testing.assert_allclose(stretch[taut], expected, atol=1e-4 * eps)
    # Slack: no force, so the nodes coast at the speed the thread gave them, eps * omega.
    rel_v = state.v[0, 1] - state.v[0, 0]
    assert np.linalg.norm(rel_v) == pytest.approx(eps * omega, rel=1e-3)
    before = rel_v.copy()
    for _ in range(50):
        state, info = step(model, state, None, dt, integrator=Integrator.REFERENCE)
        assert np.all(info.tension == 0.0)
    np.testing.assert_array_equal(state.v[0, 1] - state.v[0, 0], before)


@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_slack_threads_exert_nothing(integrator):
    model = four_node_model(node_mass=1e-3)
    x = _one_thread_positions(model, -1e-3)  # every thread shorter than l0
    v = np.zeros((4, 3))
    v[1] = [0.0, 0.0, 0.01]
    state = state_for(model, x, v)
    dt = 1e-3 if integrator is Integrator.XPBD else 1e-7
    for _ in range(20):
        state, info = step(model, state, None, dt, integrator=integrator)
        assert np.all(info.tension == 0.0)
    np.testing.assert_allclose(state.v[0], v, rtol=0, atol=1e-15)
    np.testing.assert_allclose(state.x[0], x + 20 * dt * v, rtol=0, atol=1e-15)


def _free_net(seed: int, *, damping_ratio: float = 0.5):
    net = NetParams(side=0.12, damping_ratio=damping_ratio)  # 4 x 4 nodes
    model = build_model(random_debris(0), net=net)
    rng = np.random.default_rng(seed)
    x = model.rest_positions * 0.98 + rng.normal(scale=2e-4, size=(model.num_nodes, 3))
    v = rng.normal(scale=0.05, size=(model.num_nodes, 3))
    v[model.actuators] *= 0.01
    v += [0.02, -0.01, 0.04]
    return model, state_for(model, x, v)


def _momenta(model: Model, state) -> tuple[np.ndarray, np.ndarray]:
    m = model.mass[:, None]
    p = np.sum(m * state.v[0], axis=0)
    ang = np.sum(m * np.cross(state.x[0], state.v[0]), axis=0)
    return p, ang


@pytest.mark.parametrize(
    ("integrator", "threads"),
    [
        (Integrator.XPBD, ThreadSolver.DIRECT),
        (Integrator.XPBD, ThreadSolver.SWEEPS),
        (Integrator.REFERENCE, ThreadSolver.DIRECT),
    ],
)
def test_free_net_conserves_linear_and_angular_momentum(integrator, threads):
    model, state = _free_net(1)
    p0, l0 = _momenta(model, state)
    dt = 1e-3 if integrator is Integrator.XPBD else 0.9 * model.reference_dt_max()
    n_steps = 300 if integrator is Integrator.XPBD else 3000
    taut = 0
    for _ in range(n_steps):
        state, info = step(model, state, None, dt, integrator=integrator, threads=threads)
        taut += int((info.tension > 0).sum())
    assert taut > 0, "the test must load the threads"
    p1, l1 = _momenta(model, state)
    # Round-off: each step adds a few ulps of the largest momentum term per node; bound by
    # steps x nodes x eps x scale.
    scale_p = np.sum(model.mass[:, None] * np.abs(state.v[0]))
    scale_l = np.sum(model.mass[:, None] * np.abs(state.x[0]) * np.abs(state.v[0]).max())
    eps = np.finfo(float).eps
    assert np.abs(p1 - p0).max() <= n_steps * model.num_nodes * 8 * eps * scale_p
    assert np.abs(l1 - l0).max() <= n_steps * model.num_nodes * 8 * eps * scale_l


def test_reference_conserves_energy_without_damping():
    model, state = _free_net(2, damping_ratio=0.0)
    # Light nodes only, so that thread forces dominate: pull the net slightly taut.
    e0 = net_energy(model, state)
    dt = 0.5 * model.reference_dt_max()
    energies = []
    for _ in range(4000):
        state, _ = step(model, state, None, dt, integrator=Integrator.REFERENCE)
        energies.append(net_energy(model, state))
    energies = np.array(energies)
    # Symplectic Euler conserves a shadow energy within O(h omega) of the true one and does not
    # drift; its true energy oscillates with a relative amplitude of at most h omega_max / 2
    # (omega_max of the stiffest thread mode). Tension-only threads switch on and off, but each
    # switch happens at zero stretch, where the elastic energy is continuous.
    omega_max = np.sqrt(4 * model.stiffness / model.mass.min())
    bound = dt * omega_max / 2
    assert np.abs(energies / e0 - 1).max() <= bound
    # No drift: late mean equals early mean within the same bound.
    assert abs(energies[-1000:].mean() - energies[:1000].mean()) / e0 <= bound


def test_xpbd_energy_never_grows_in_a_passive_free_net():
    model, state = _free_net(3, damping_ratio=0.0)
    state.x[0] = model.rest_positions * 0.97  # no thread taut at the start: energy is all kinetic
    e0 = net_energy(model, state)
    ke0 = 0.5 * np.sum(model.mass[:, None] * state.v[0] ** 2)
    assert e0 == pytest.approx(ke0, rel=1e-15)
    kinetic = []
    for _ in range(500):
        state, info = step(model, state, None, 1e-3)
        kinetic.append(0.5 * np.sum(model.mass[:, None] * state.v[0] ** 2))
    assert (info.tension > 0).any()
    # XPBD projects the inextensible threads inelastically: energy goes out, never in. (The
    # step's residual stretch is not elastic energy to count: the next projection removes it.)
    assert max(kinetic) <= ke0 * (1 + 1e-12)
    assert kinetic[-1] < ke0


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"rest_length": 0.0}, "net.rest_length"),
        ({"actuator_mass": -1.0}, "net.actuator_mass"),
        ({"actuator_mass": 0.0}, "net.actuator_mass"),
        ({"density": float("nan")}, "net.density"),
        ({"side": 0.61}, "net.side"),
        ({"damping_ratio": -0.1}, "net.damping_ratio"),
        ({"youngs_modulus": 0.0}, "net.youngs_modulus"),
        ({"damping_ratio": True}, "net.damping_ratio"),  # a bool is not a ratio (True read 1)
    ],
)
def test_invalid_net_parameters_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        NetParams(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"restitution": 0.0}, "contact.restitution"),
        ({"restitution": 1.5}, "contact.restitution"),
        ({"mu_static": 0.5, "mu_dynamic": 0.8}, "contact.mu_dynamic"),
        ({"samples_per_thread": -1}, "contact.samples_per_thread"),
        ({"v_max": 0.0}, "contact.v_max"),
        ({"restitution": True}, "contact.restitution"),
    ],
)
def test_invalid_contact_parameters_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ContactParams(**kwargs)


def test_reference_refuses_a_step_above_its_stability_limit_and_changes_nothing():
    model, state = _free_net(4)
    before = state.copy()
    dt = 2 * model.reference_dt_max()
    with pytest.raises(ValueError, match=r"dt: .* <= .* s"):
        step(model, state, None, dt, integrator=Integrator.REFERENCE)
    np.testing.assert_array_equal(state.x, before.x)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dt": 0.1}, r"dt: must be <= record_period \(0.05 s\), got 0.1"),
        ({"dt": float("nan")}, "dt: must be a finite time > 0 s"),
        ({"dt": 0.03}, r"dt: the control_period of 0.05 s is not a whole number of steps of 0.03"),
        ({"dt": 0.02, "control_period": 0.04}, r"record_period of 0.05 s .* would be 0.04 s"),
        ({"record_period": 0.0}, "record_period: must be a finite time > 0 s"),
        ({"duration": -1.0}, "duration: must be a finite time > 0 s"),
    ],
)
def test_run_names_a_bad_time(kwargs, match):
    # A step longer than the record period is the step's fault (a user's --dt), so it is named.
    from physics.simulate import run

    model, state = _free_net(4)
    with pytest.raises(ValueError, match=match):
        run(model, state, **{"duration": 0.1, "progress": False, **kwargs})


def test_run_warns_of_a_step_above_the_measured_range_and_only_there():
    """``untested_step``: the direct solve is measured up to ``DEFAULT_DT`` (the
    step-independence tolerances), the sweeps at ``BASELINE_DT`` (their strain grows as dt^2);
    ``run`` warns of a step beyond and runs it, and stays silent at the defaults."""
    import warnings

    from physics import BASELINE_DT, DEFAULT_DT, UntestedStepWarning, untested_step
    from physics.simulate import run

    for dt in (BASELINE_DT, 0.01, DEFAULT_DT, 0.05 / 2, 0.075 / 3):
        assert untested_step(dt) is None, dt
    assert untested_step(BASELINE_DT, threads="sweeps") is None
    assert untested_step(1e-6, integrator="reference") is None  # step() refuses its own
    msg = untested_step(0.05)
    assert msg is not None and msg.startswith("dt: 0.05 s is above physics.DEFAULT_DT (0.025 s)")
    msg = untested_step(DEFAULT_DT, threads=ThreadSolver.SWEEPS)
    assert msg is not None and "625 times their strain at the 0.001 s step" in msg  # (25 / 1)^2
    with pytest.raises(ValueError, match="threads: must be one of"):
        untested_step(0.05, threads="cg")

    model, state = _free_net(4)
    with pytest.warns(UntestedStepWarning, match=r"dt: 0.05 s is above physics.DEFAULT_DT"):
        rec = run(model, state, duration=0.1, dt=0.05, progress=False)
    assert rec.summary[0]["dt_s"] == 0.05
    with warnings.catch_warnings():
        warnings.simplefilter("error", UntestedStepWarning)
        run(model, state, duration=0.05, progress=False)
        run(model, state, duration=0.01, dt=BASELINE_DT, threads="sweeps", progress=False)


@pytest.mark.parametrize(
    ("thrust", "match"),
    [
        (np.full((1, 4, 3), np.nan), "thrust: must be finite"),
        (np.zeros((1, 12)), r"thrust: expected shape \(1, 4, 3\)"),
    ],
)
def test_bad_thrust_raises(thrust, match):
    model, state = _free_net(5)
    with pytest.raises(ValueError, match=match):
        step(model, state, thrust, 1e-3)


def test_bad_thread_options_raise():
    model, state = _free_net(5)
    with pytest.raises(
        ValueError,
        match=r"threads: must be one of \['direct', 'sweeps'\] or a member of ThreadSolver",
    ):
        step(model, state, None, 1e-3, threads="cg")
    with pytest.raises(
        ValueError,
        match=r"integrator: must be one of \['reference', 'xpbd'\] or a member of Integrator",
    ):
        step(model, state, None, 1e-3, integrator="euler")
    # The choices' values name them as well as the enums do, bit for bit.
    by_name, _ = step(model, state, None, 1e-3, integrator="xpbd", threads="sweeps")
    by_enum, _ = step(model, state, None, 1e-3, threads=ThreadSolver.SWEEPS)
    np.testing.assert_array_equal(by_name.x, by_enum.x)
    with pytest.raises(ValueError, match="iterations: must be an integer >= 1"):
        step(model, state, None, 1e-3, iterations=0)


def test_thrust_is_clipped_per_axis():
    model, state = _free_net(6)
    thrust = np.zeros((1, 4, 3))
    thrust[0, 0] = [250.0, -20.0, -1e6]
    _, info = step(model, state, thrust, 1e-3)
    np.testing.assert_array_equal(info.thrust[0, 0], [100.0, -20.0, -100.0])


def test_reference_stability_limit_matches_the_thread_formula():
    """Paper notes: about 4e-6 s (2 / sqrt(4 k / m)) without damping; damping lowers it."""
    model = build_model(random_debris(0))
    m = model.mass.min()
    undamped = 2 / np.sqrt(4 * model.stiffness / m + model.omega_contact**2)
    assert 3.5e-6 < undamped < 5.5e-6
    assert model.reference_dt_max() < undamped


@pytest.mark.parametrize("side", [0.04, 0.12, 0.6])
def test_thread_band_assembles_j_minv_jt(side):
    """The banded matrix the direct solve factorises is J M^-1 J^T, exactly (signs, masses and
    band positions), with the pair products computed by grid slices."""
    from physics.solvers import _pair_dots

    model = build_model(random_debris(0), net=NetParams(side=side))
    band, nt = model.band, model.num_threads
    u = np.random.default_rng(0).normal(size=(1, nt, 3))
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    # Dense: row e of J is -u_e at the thread's first node and +u_e at its second.
    jac = np.zeros((nt, 3 * model.num_nodes))
    for e, (a, b) in enumerate(model.edges):
        jac[e, 3 * a : 3 * a + 3] = -u[0, e]
        jac[e, 3 * b : 3 * b + 3] = u[0, e]
    dense = jac @ np.diag(np.repeat(model.inv_mass, 3)) @ jac.T
    # Banded, as ``_solve_threads`` writes it, then unpacked into band order.
    block = np.zeros(nt * (band.kd + 1))
    block[band.flat_pair] = band.pair_coef * _pair_dots(u, model.n)[0]
    block[band.flat_diag] = band.diag
    ab = block.reshape(nt, band.kd + 1)
    banded = np.zeros((nt, nt))
    for j in range(nt):
        for k in range(min(band.kd + 1, nt - j)):
            banded[j + k, j] = banded[j, j + k] = ab[j, k]
    # Each entry is a sum of at most two products of unit-vector dots and inverse masses.
    inv = np.argsort(band.order)
    tol = 8 * np.finfo(float).eps * model.inv_mass.max()
    np.testing.assert_allclose(banded, dense[np.ix_(inv, inv)], rtol=0, atol=tol)


def test_factor_taut_solves_each_simulations_taut_system():
    """``_factor_taut`` lays every simulation's taut threads' band out in one flat buffer (its own
    size and half-bandwidth) and factorises it in place: each solution is the dense solve of
    (J M^-1 J^T + alpha I) restricted to that simulation's taut threads, and the factor it keeps
    solves the same system again (``dpbtrs``, as the Newton iterations reuse it)."""
    from scipy.linalg import lapack

    from physics.solvers import _factor_taut, _pair_dots

    model = build_model(random_debris(0))
    band, nt = model.band, model.num_threads
    rng = np.random.default_rng(1)
    sims = 5
    u = rng.normal(size=(sims, nt, 3))
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    active = np.stack(
        [
            np.ones(nt, bool),  # all taut: the full band
            rng.random(nt) < 0.8,  # a capture's share
            rng.random(nt) < 0.1,  # a few: a narrow band
            np.zeros(nt, bool),  # none
            np.arange(nt) == 7,  # one
        ]
    )
    alpha = 1.0 / (model.stiffness * 0.025**2)
    coupling = band.pair_coef * _pair_dots(u, model.n)
    target = rng.normal(size=(sims, nt)) * 1e-6
    factors, solutions, ok = _factor_taut(band, active, coupling, band.diag + alpha, target)
    assert all(ok)
    for j in range(sims):
        jac = np.zeros((nt, 3 * model.num_nodes))
        for e, (a, b) in enumerate(model.edges):
            jac[e, 3 * a : 3 * a + 3] = -u[j, e]
            jac[e, 3 * b : 3 * b + 3] = u[j, e]
        dense = jac @ np.diag(np.repeat(model.inv_mass, 3)) @ jac.T + alpha * np.eye(nt)
        taut = factors[j][1]  # the threads the factor solves for, in band order
        assert np.array_equal(np.sort(taut), np.flatnonzero(active[j]))
        assert np.all(np.diff(band.order[taut]) > 0)
        if taut.size == 0:
            assert solutions[j].size == 0
            continue
        sub = dense[np.ix_(taut, taut)]
        want = np.linalg.solve(sub, target[j, taut])
        # Cholesky and LU solves of an m x m system are backward stable with a backward error of
        # about 3 m eps (Higham, Accuracy and Stability, Thm 10.4 and 9.4), so each is within
        # 3 m cond eps (relative) of the exact solution, and the two within twice that.
        m = taut.size
        tol = 6 * m * np.linalg.cond(sub) * np.finfo(float).eps * np.abs(want).max()
        np.testing.assert_allclose(solutions[j], want, rtol=0, atol=tol)
        again, info = lapack.dpbtrs(factors[j][0], target[j, taut], lower=1)
        assert info == 0
        np.testing.assert_allclose(again, want, rtol=0, atol=tol)
