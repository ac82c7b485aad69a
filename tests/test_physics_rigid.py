"""Torque-free debris: conservation laws and the stability of rotation about principal axes."""

from __future__ import annotations

import numpy as np
import pytest
from physics_helpers import state_for

from physics import Integrator, NetParams, build_model, random_debris, step
from physics.rigid import free_rotate, quat_to_matrix

EPS = np.finfo(float).eps


def _invariants(q, omega, inertia):
    ell_body = inertia * omega
    ell_world = np.einsum("bij,bj->bi", quat_to_matrix(q), ell_body)
    energy = 0.5 * np.sum(inertia * omega * omega, axis=1)
    return ell_world, energy


def test_free_rotation_conserves_inertial_momentum_to_roundoff_and_energy_to_h2():
    inertia = np.array([[2.15e-4, 2.88e-4, 4.41e-4]])  # the default debris' principal moments
    omega = np.array([[1.5, -4.0, 3.0]])
    q = np.array([[1.0, 0.0, 0.0, 0.0]])
    h = 1e-3
    l0, e0 = _invariants(q, omega, inertia)
    n = 20000
    errs = []
    for _ in range(n):
        q, omega = free_rotate(q, omega, inertia, h)
        ell, e = _invariants(q, omega, inertia)
        errs.append(abs(e[0] / e0[0] - 1))
    # Every sub-flow is an exact rotation: |L| and the inertial L change only by round-off,
    # a few ulps per step, growing like a random walk at worst linearly: n * 16 eps.
    assert np.abs(ell - l0).max() / np.linalg.norm(l0) < n * 16 * EPS
    # Symplectic splitting of order 2: the energy error is bounded (no drift) by
    # C (h |omega|)^2 with C of order max(I) / min(I) (the split terms' commutators).
    wmax = np.linalg.norm(omega)
    c = inertia.max() / inertia.min()
    assert max(errs) < c * (h * wmax) ** 2
    assert np.mean(errs[-2000:]) < c * (h * wmax) ** 2  # no secular growth


@pytest.fixture(scope="module")
def spin_drift():
    """Largest departure of |omega| along the spin axis from 2 rad/s, spinning about each axis.

    The three spins run as one batch of three bodies (``free_rotate`` is batched row by row), one
    per principal axis of the same body, 20 s at 1 ms: 40 rad of spin. About the intermediate
    axis a perturbation of 1e-4 rad/s grows at lambda = 2 / sqrt(3) /s (below) and reaches the
    spin's own size, where the body flips, after about ln(2 / 1e-4) / lambda = 8.6 s: 20 s is
    twice that. About the other two axes it oscillates at Omega sqrt((I2 - I1) (I3 - I1) / (I2 I3))
    = 1.15 and Omega sqrt((I3 - I1) (I3 - I2) / (I1 I2)) = 2 rad/s: 20 s is 3.7 and 6.4 periods."""
    inertia = np.tile([1.0, 2.0, 3.0], (3, 1))
    omega = np.full((3, 3), 1e-4)
    axes = np.arange(3)
    omega[axes, axes] = 2.0
    q = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    drift = np.zeros(3)
    for _ in range(20000):
        q, omega = free_rotate(q, omega, inertia, 1e-3)
        drift = np.maximum(drift, np.abs(np.abs(omega[axes, axes]) - 2.0))
    return drift


@pytest.mark.parametrize(("axis", "stable"), [(0, True), (1, False), (2, True)])
def test_rotation_is_unstable_only_about_the_intermediate_axis(spin_drift, axis, stable):
    drift = spin_drift[axis]
    if stable:
        # About a max or min axis a 5e-5 relative perturbation stays of that order.
        assert drift < 1e-3
    else:
        # About the intermediate axis it grows exponentially, at the rate
        # Omega sqrt((I2 - I1) (I3 - I2) / (I1 I3)) = 2 / sqrt(3) ~ 1.15 /s here, until the body
        # flips: the spin along the axis falls far from its start.
        assert drift > 1.0


def test_torque_free_debris_through_the_step_keeps_its_invariants():
    shape = random_debris(3)
    model = build_model(shape, net=NetParams(side=0.08))
    state = state_for(model, model.rest_positions, debris_omega=np.array([0.3, 6.0, -0.5]))
    inertia = model.debris.inertia[state.shape_id]
    l0, e0 = _invariants(state.debris_quat, state.debris_omega, inertia)
    for integrator, dt, n in ((Integrator.XPBD, 1e-3, 3000), (Integrator.REFERENCE, 2e-6, 3000)):
        s = state
        for _ in range(n):
            s, info = step(model, s, None, dt, integrator=integrator)
        assert info.contacts.count == 0
        ell, e = _invariants(s.debris_quat, s.debris_omega, inertia)
        assert np.linalg.norm(ell - l0) / np.linalg.norm(l0) < n * 16 * EPS
        c = inertia.max() / inertia.min()
        assert abs(e[0] / e0[0] - 1) < c * (dt * 6.1) ** 2
