"""External-acceleration hooks (G(r) and F_per of eq. 2, Clohessy-Wiltshire); non-finite states."""

from __future__ import annotations

import numpy as np
import pytest
from physics_helpers import state_for

from physics import HookParams, Integrator, NetParams, build_model, random_debris, step


def _slack_net(hooks: HookParams):
    model = build_model(random_debris(0), net=NetParams(side=0.08), hooks=hooks)
    # Shrunk so that every thread is slack: the nodes move freely.
    return model, state_for(model, 0.9 * model.rest_positions, debris_pos=np.array([0.0, 0, 1.0]))


@pytest.mark.parametrize(
    ("integrator", "dt"), [(Integrator.XPBD, 1e-3), (Integrator.REFERENCE, 1e-6)]
)
def test_a_constant_gravity_hook_gives_exact_free_fall(integrator, dt):
    g = np.array([0.0, 0.0, -9.81])
    model, state = _slack_net(HookParams(gravity=lambda x, v, t: np.broadcast_to(g, x.shape)))
    x0, d0 = state.x.copy(), state.debris_pos.copy()
    n = 200
    for _ in range(n):
        state, info = step(model, state, None, dt, integrator=integrator)
        assert np.all(info.tension == 0)
    # Symplectic Euler under a constant acceleration: x_n = x_0 + g dt^2 n (n + 1) / 2, exactly.
    drop = g * dt * dt * n * (n + 1) / 2
    # Round-off only: n steps of a few ulps of positions of order 1 m.
    atol = n * 4 * np.finfo(float).eps
    np.testing.assert_allclose(state.x - x0, np.broadcast_to(drop, x0.shape), rtol=0, atol=atol)
    np.testing.assert_allclose(state.debris_pos - d0, drop[None], rtol=0, atol=atol)


# 2 s of relative orbit at 1 ms steps by default, at 0.1 ms in the slow set. The tolerance below is
# proportional to dt, so it holds for either step; at 1 ms it is 5 mm, a tenth of the smallest
# motion it checks (y: 4.8 cm of Coriolis drift), so a missing or sign-flipped term still fails.
@pytest.mark.parametrize(
    "dt", [1e-3, pytest.param(1e-4, marks=pytest.mark.slow)], ids=["dt=1e-3", "dt=1e-4"]
)
def test_clohessy_wiltshire_hook_follows_hills_solution(dt):
    n_orb = 0.5  # [rad/s], large so that 2 s show the relative-orbit motion
    model, state = _slack_net(HookParams(cw_mean_motion=n_orb))
    x0, z0 = 0.05, 1.0  # z0: clear of the net
    state.debris_pos[:] = [x0, 0.0, z0]
    steps = round(2.0 / dt)
    for _ in range(steps):
        state, _ = step(model, state, None, dt)
    t = dt * steps
    # Released at rest: x = (4 - 3 cos nt) x0, y = 6 (sin nt - nt) x0, z = z0 cos nt.
    nt = n_orb * t
    expected = np.array([(4 - 3 * np.cos(nt)) * x0, 6 * (np.sin(nt) - nt) * x0, z0 * np.cos(nt)])
    # Symplectic Euler is first order: the error after time t is about n^2 |r0| dt t.
    tol = 10 * n_orb**2 * z0 * dt * t
    np.testing.assert_allclose(state.debris_pos[0], expected, atol=tol)


def test_a_non_finite_state_is_flagged():
    model, state = _slack_net(HookParams())
    state.x[0, 3, 1] = np.nan
    _, info = step(model, state, None, 1e-3)
    assert not info.finite[0]
    assert state.finite().tolist() == [False]
