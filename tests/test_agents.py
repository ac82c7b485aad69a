"""agents: SMC / passive / random policies, the physics adapter and the SB3 VecEnv wrapper."""

from __future__ import annotations

import types
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

from agents import (
    CONTRACT_LAYOUT,
    DespinAxes,
    PassivePolicy,
    PolicyController,
    RandomPolicy,
    SMCGains,
    SMCPolicy,
    SMCTrajectory,
    build_observation,
    layout_slices,
    make_policy,
    obs_slices,
)
from physics import PAPER_TARGETS

OBS_DIM = 120


def _env_slices() -> dict[str, slice] | None:
    try:
        from netcapture_env import OBS_SLICES
    except ImportError:
        return None
    return dict(OBS_SLICES)


DRAG_ONLY = SMCGains(bag_depth=None, despin_gain=None)
"""The drag-only SMC (``smc:bag_depth=none``): close, then drag on at ``drag_speed``."""

# The env's layout when it is importable, else the contract's local copy.
SL = _env_slices() or layout_slices(CONTRACT_LAYOUT)


def make_obs(
    b: int = 1,
    *,
    t: float | np.ndarray = 0.0,
    tsc: float | np.ndarray = -1.0,
    pos: np.ndarray | None = None,
    vel: np.ndarray | None = None,
    target: np.ndarray | None = None,
    tether: np.ndarray | None = None,
) -> np.ndarray:
    o = np.zeros((b, OBS_DIM), np.float32)
    o[:, SL["time"]] = np.asarray(t, np.float32).reshape(-1, 1)
    o[:, SL["time_since_contact"]] = np.asarray(tsc, np.float32).reshape(-1, 1)
    for name, val in (
        ("actuator_pos", pos),
        ("actuator_vel", vel),
        ("target", target),
        ("tether_force", tether),
    ):
        if val is not None:
            o[:, SL[name]] = np.broadcast_to(np.asarray(val, np.float32), (b, 4, 3)).reshape(b, 12)
    if target is None:
        o[:, SL["target"]] = np.broadcast_to(PAPER_TARGETS, (b, 4, 3)).reshape(b, 12)
    return o


CORNERS = np.array([[-0.3, -0.3, 0.0], [0.3, -0.3, 0.0], [0.3, 0.3, 0.0], [-0.3, 0.3, 0.0]])


# --- layout --------------------------------------------------------------------------------------
def test_layout_is_the_contract_and_the_envs() -> None:
    contract = layout_slices(CONTRACT_LAYOUT)
    assert max(s.stop for s in contract.values()) == OBS_DIM
    assert obs_slices() == SL
    env = _env_slices()
    if env is None:
        pytest.skip("netcapture_env not importable yet")
    assert env == contract


# --- SMC -----------------------------------------------------------------------------------------
def test_smc_shapes_and_range_single_and_batch() -> None:
    pol = SMCPolicy()
    single = pol.act(make_obs(1, t=2.0, tsc=0.5, pos=CORNERS)[0])
    assert single.shape == (12,) and single.dtype == np.float32
    pol = SMCPolicy()
    far = CORNERS + np.array([50.0, -50.0, 40.0])  # huge errors saturate at +-100 N
    batch = pol.act(make_obs(5, t=2.0, tsc=0.5, pos=far, vel=np.full((4, 3), 30.0)))
    assert batch.shape == (5, 12) and batch.dtype == np.float32
    thrust = pol.action_map.thrust(batch)
    assert np.all(np.abs(batch) <= pol.action_map.high)  # inside the env's action box
    assert np.allclose(np.abs(thrust), 100.0)  # saturated at the engines' limit, eq. 16


def test_smc_is_zero_before_contact() -> None:
    pol = SMCPolicy()
    obs = make_obs(3, t=[0.0, 1.0, 5.0], tsc=-1.0, pos=CORNERS + 1.0, vel=np.ones((4, 3)))
    assert np.all(pol.act(obs) == 0.0)
    # contact in env 1 only
    obs = make_obs(3, t=[0.05, 1.05, 5.05], tsc=[-1.0, 0.0, -1.0], pos=CORNERS + 0.1)
    a = pol.act(obs)
    assert np.all(a[[0, 2]] == 0.0) and np.abs(a[1]).max() > 0


def test_smc_cancels_measured_tether_force() -> None:
    # At the start of control with the actuator on its line at the line's speed, the only thrust
    # left is minus the measured thread force.
    g = SMCGains(trajectory=SMCTrajectory.LINE)
    pol = SMCPolicy(g)
    d = PAPER_TARGETS - CORNERS
    vd = g.v_traj * d / np.linalg.norm(d, axis=1, keepdims=True)
    tether = np.array([[0.3, -0.2, 0.1]] * 4)
    a = pol.act(make_obs(1, t=1.0, tsc=0.0, pos=CORNERS, vel=vd, tether=tether))
    np.testing.assert_allclose(pol.action_map.thrust(a).reshape(4, 3), -tether, atol=1e-4)
    off = SMCPolicy(SMCGains(cancel_tether=False, trajectory=SMCTrajectory.LINE))
    a = off.act(make_obs(1, t=1.0, tsc=0.0, pos=CORNERS, vel=vd, tether=tether))
    np.testing.assert_allclose(off.action_map.thrust(a), 0.0, atol=1e-3)  # [N]


def _double_integrator(
    gains: SMCGains,
    *,
    t_contact: float = 1.0,
    duration: float = 30.0,
    disturbance: np.ndarray | None = None,
    reference_velocity: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Four 10 kg point masses under the SMC law: 1 ms steps, control held for 0.05 s
    (``reference_velocity`` [m/s], (4, 3): given to every ``act``)."""
    m = 10.0
    dt, ctrl = 1e-3, 50
    x = CORNERS.copy()
    v = np.tile([0.0, 0.0, 0.04], (4, 1))
    dist = np.zeros((4, 3)) if disturbance is None else disturbance
    pol = SMCPolicy(gains)
    f = np.zeros((4, 3))
    fmax = 0.0
    dev = 0.0
    p0 = None
    ts, xs = [], []
    for i in range(round(duration / dt)):
        t = i * dt
        if i % ctrl == 0:
            tsc = t - t_contact if t >= t_contact else -1.0
            o = make_obs(1, t=t, tsc=tsc, pos=x, vel=v, tether=dist)
            a = pol.act(o, reference_velocity) if reference_velocity is not None else pol.act(o[0])
            f = pol.action_map.thrust(a).reshape(4, 3)
            fmax = max(fmax, float(np.abs(f).max()))
            if tsc >= 0 and p0 is None:
                p0 = x.copy()
        if p0 is not None:  # distance from the straight line p0 -> target
            u = (PAPER_TARGETS - p0) / np.linalg.norm(PAPER_TARGETS - p0, axis=1, keepdims=True)
            r = x - p0
            dev = max(
                dev, float(np.linalg.norm(r - np.sum(r * u, 1, keepdims=True) * u, axis=1).max())
            )
        v = v + dt * (f + dist) / m
        x = x + dt * v
        ts.append(t)
        xs.append(x.copy())
    return {
        "x": x,
        "v": v,
        "fmax": np.array(fmax),
        "dev": np.array(dev),
        "t": np.array(ts),
        "xs": np.array(xs),
    }


def test_smc_converges_an_isolated_actuator_without_exceeding_the_limit() -> None:
    out = _double_integrator(SMCGains(trajectory=SMCTrajectory.LINE))
    assert np.abs(out["x"] - PAPER_TARGETS).max() < 1e-3
    assert np.abs(out["v"]).max() < 1e-3
    assert out["fmax"] < 100.0
    assert out["fmax"] < 5.0  # the gains keep thrust far below the limit
    assert out["dev"] < 0.01  # it follows the straight line
    assert (out["xs"][:, :, 2] - PAPER_TARGETS[:, 2]).max() < 1e-3  # no overshoot (decel ramp)
    # Before contact it coasts: at t = 0.9 s the actuators moved 3.6 cm along z only.
    k = np.searchsorted(out["t"], 0.9)
    np.testing.assert_allclose(out["xs"][k] - CORNERS, [[0, 0, 0.036]] * 4, atol=1e-3)


def test_smc_rejects_a_constant_net_pull_and_supports_xi_and_duration() -> None:
    pull = np.tile([0.5, -0.5, -0.8], (4, 1))  # measured (tether_force) and applied
    gains = SMCGains(xi=0.5, traj_duration=6.0, trajectory=SMCTrajectory.LINE)
    out = _double_integrator(gains, duration=25.0, disturbance=pull)
    assert np.abs(out["x"] - PAPER_TARGETS).max() < 1e-3
    assert out["fmax"] < 100.0
    # over a duration: the targets are reached about 6 s after control starts (t = 7 s)
    k = np.searchsorted(out["t"], 8.5)
    assert np.abs(out["xs"][k] - PAPER_TARGETS).max() < 0.02


def test_smc_close_and_drag_closes_xy_and_drags_at_the_drag_speed() -> None:
    # The default trajectory without the bag-depth limit (the drag-only SMC) on four free 10 kg
    # actuators (contact at 1 s, at z = 0.04 m after the 0.04 m/s approach): (x, y) reach the
    # targets' within the close time, z moves at the drag speed from contact on, so it passes
    # the targets' z at 1 s + (0.45 - 0.04) / drag_speed (11.25 s at 0.04 m/s); the thrust
    # stays far below the limit.
    g = DRAG_ONLY
    assert g.trajectory is SMCTrajectory.CLOSE_AND_DRAG
    out = _double_integrator(g, duration=15.0)
    t, xs = out["t"], out["xs"]
    k = np.searchsorted(t, 1.0 + g.close_time + 0.5)
    # The loop's only error source is the 0.05 s zero-order hold of a 1 rad/s loop (and the
    # step from the approach speed to the drag speed at contact, which has decayed by
    # exp(-t) t 0.01 m/s = 1e-5 m when z passes the targets).
    np.testing.assert_allclose(
        xs[k:, :, :2], np.broadcast_to(PAPER_TARGETS[:, :2], xs[k:, :, :2].shape), atol=1e-3
    )
    k_z = np.searchsorted(t, 1.0 + (0.45 - 0.04) / g.drag_speed)
    np.testing.assert_allclose(xs[k_z, :, 2], PAPER_TARGETS[:, 2], atol=1e-3)
    np.testing.assert_allclose(out["v"][:, 2], g.drag_speed, atol=1e-4)
    np.testing.assert_allclose(out["v"][:, :2], 0.0, atol=1e-4)
    assert out["fmax"] < 5.0
    with pytest.raises(ValueError, match="trajectory"):
        SMCGains(trajectory="spiral")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="close_time"):
        SMCGains(close_time=0.0)
    with pytest.raises(ValueError, match="drag_speed"):
        SMCGains(drag_speed=-0.01)


def test_smc_default_follows_a_debris_that_gains_and_never_drags_slower() -> None:
    # The default (bag_depth 0.30 m, bag_max_speed 0.2 m/s, the floor at drag_speed) on the same
    # free actuators, the debris at rest at z = 0 (its fields are zero): the desired z speed is
    # max(0.04, bag_gain (0.30 - lead)), so from the lead of 0.04 m at contact it is
    # 0.2 (0.30 - lead) (0.052 m/s at contact) until the lead reaches 0.10 m, at
    # 1 + ln(0.26 / 0.2) / 0.2 = 2.31 s, then the drag-only SMC's 0.04 m/s: at 15 s the lead is
    # 0.10 + 0.04 (15 - 2.31) = 0.608 m. The loop lags its reference by v / alpha (0.4 mm at
    # 0.04 m/s, the same for the drag-only SMC) plus the decaying transient of the jump of the
    # desired speed at contact: 1 mm. (x, y) close as without the limit.
    g = SMCGains()
    assert (g.bag_depth, g.bag_max_speed, g.bag_min_speed) == (0.30, 0.2, None)
    out = _double_integrator(g, duration=15.0)
    lead = out["xs"][:, :, 2].mean(axis=1)
    t1 = 1.0 + np.log(0.26 / 0.2) / 0.2
    assert abs(lead[-1] - (0.10 + 0.04 * (15.0 - t1))) < 1e-3
    np.testing.assert_allclose(out["v"][:, 2], 0.04, atol=1e-4)
    drag = _double_integrator(DRAG_ONLY, duration=15.0)
    np.testing.assert_allclose(out["xs"][:, :, :2], drag["xs"][:, :, :2], atol=1e-12)
    # It leads the drag-only SMC by the head start of the first 1.3 s: about
    # 0.10 - 0.04 - 0.04 (t1 - 1) = 0.0076 m.
    gain = float(lead[-1] - drag["xs"][-1, :, 2].mean())
    assert abs(gain - (0.06 - 0.04 * (t1 - 1.0))) < 1e-3
    assert out["fmax"] < 5.0


def test_smc_reference_velocity_moves_the_desired_trajectory() -> None:
    # The trajectory residual's interface: a reference velocity dv is added to the desired
    # velocity and its integral to the desired position, so +0.02 m/s on every z is the drag at
    # 0.06 m/s (the make_policy test below), on the same free actuators and to the same
    # tolerance; dv = 0 is the plain SMC, bit for bit.
    dv = np.tile([0.0, 0.0, 0.02], (4, 1))
    out = _double_integrator(DRAG_ONLY, duration=8.0, reference_velocity=dv)
    np.testing.assert_allclose(out["v"][:, 2], 0.06, atol=1e-4)
    ref = _double_integrator(replace(DRAG_ONLY, drag_speed=0.06), duration=8.0)
    # Both track z = p0 + 0.06 tau. The offset sums the ticks between the float32 times, whose
    # float64 differences and sums are exact, so the references differ only by the rounding of
    # 0.04 tau + 0.02 tau against 0.06 tau (an ulp of 0.5 m, 1e-16 m), which the stable loop
    # does not amplify: 1e-12 m leaves four orders for the summation order.
    np.testing.assert_allclose(out["xs"], ref["xs"], atol=1e-12)
    plain = _double_integrator(DRAG_ONLY, duration=3.0)
    zero = _double_integrator(DRAG_ONLY, duration=3.0, reference_velocity=np.zeros((4, 3)))
    assert np.array_equal(plain["xs"], zero["xs"])
    # desired() reports the moved trajectory: 0.05 s after contact the reference is 0.02 m/s
    # faster and 0.02 m/s x 0.05 s = 1 mm further along z than the plain SMC's.
    pol, plain_pol = SMCPolicy(DRAG_ONLY), SMCPolicy(DRAG_ONLY)
    for t in (1.0, 1.05):
        o = make_obs(1, t=t, tsc=t - 1.0, pos=CORNERS)
        pol.act(o, dv)
        plain_pol.act(o)
    (xd, vd, _), (xp, vp, _) = pol.desired(o), plain_pol.desired(o)
    np.testing.assert_allclose(vd - vp, np.broadcast_to(dv, vd.shape), atol=1e-12)
    np.testing.assert_allclose((xd - xp)[..., 2], 1e-3, rtol=1e-5)
    # Before contact it does nothing: the SMC is off.
    pol = SMCPolicy()
    a = pol.act(make_obs(1, t=0.5, tsc=-1.0, pos=CORNERS), dv)
    assert np.all(a == 0)
    for bad in (np.zeros((4, 2)), np.full((4, 3), np.nan)):
        with pytest.raises(ValueError, match="reference_velocity"):
            pol.act(make_obs(1, t=0.55, tsc=-1.0, pos=CORNERS), bad)


def test_smc_bag_depth_stops_the_corners_gaining_on_the_debris() -> None:
    # The debris of these observations sits at z = 0 (its fields are zero). With bag_depth D the
    # desired z speed is min(drag_speed, v_debris + bag_gain (D - lead)): the drag is the plain
    # SMC's, bit for bit, until the lead reaches D - drag_speed / bag_gain (0.3 m, at
    # 1 + (0.3 - 0.04) / 0.04 = 7.5 s), then the lead closes onto D as exp(-bag_gain t).
    g = SMCGains(bag_depth=0.5, bag_max_speed=None)
    out = _double_integrator(g, duration=30.0)
    plain = _double_integrator(DRAG_ONLY, duration=30.0)
    t = out["t"]
    before = t < 7.5 - 0.05  # the slowdown starts within a control tick of 7.5 s
    assert np.array_equal(out["xs"][before], plain["xs"][before])
    lead = out["xs"][:, :, 2].mean(axis=1)
    # At 30 s: 0.5 - 0.2 exp(-0.2 x 22.5) = 0.4978 m, moving at 0.2 x 2.2 mm = 0.44 mm/s; the
    # loop lags its reference by v / alpha (0.4 mm), within the 1 mm allowed, and never passes D.
    assert abs(lead[-1] - (0.5 - 0.2 * np.exp(-0.2 * 22.5))) < 1e-3
    assert lead.max() < 0.5
    # The reference speed is bag_gain (D - lead) of the actual lead; the loop's velocity lags it
    # by about the derivative of the position lag, bag_gain v / alpha = 0.09 mm/s at most here,
    # and the actual lead is within 0.06 mm of the formula's (0.012 mm/s of speed): 0.1 mm/s.
    np.testing.assert_allclose(out["v"][:, 2], 0.2 * 0.2 * np.exp(-0.2 * 22.5), atol=1e-4)
    np.testing.assert_allclose(out["v"][:, 2], 0.2 * (0.5 - lead[-1]), atol=1e-4)
    # One tick with a moving debris: lead D - 0.05 m, debris at 0.01 m/s along z.
    pol = SMCPolicy(SMCGains(bag_depth=0.4, bag_max_speed=None))
    pos = CORNERS + np.array([0.0, 0.0, 0.35])
    for tick in (1.0, 1.05):
        o = make_obs(1, t=tick, tsc=tick - 1.0, pos=pos)
        o[:, SL["debris_rel_vel"]] = [0.0, 0.0, 0.01]
        pol.act(o)
    _, vd, _ = pol.desired(o)
    np.testing.assert_allclose(vd[..., 2], 0.01 + 0.2 * 0.05, rtol=1e-6)
    for bad in ({"bag_depth": 0.0}, {"bag_depth": float("nan")}, {"bag_gain": 0.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            SMCGains(**bad)
    assert make_policy("smc:bag_depth=0.33").gains == SMCGains(bag_depth=0.33)
    assert make_policy("smc:bag_depth=none,despin_gain=none").gains == DRAG_ONLY


def test_smc_bag_max_speed_keeps_the_lead_from_both_sides() -> None:
    # With bag_max_speed the desired z speed is min(bag_max_speed, max(bag_min_speed, v_debris +
    # bag_gain (D - lead))), here with bag_min_speed = 0: a debris that gains on the corners
    # (paper-d's, thrown forward by the wrap) is followed faster than drag_speed, up to
    # bag_max_speed; a bag deeper than D slows the corners down to rest at most, never backwards.
    # One tick each, lead 0.35 m, D = 0.4 m.
    def desired_vz(gains: SMCGains, debris_vz: float, lead: float = 0.35) -> np.ndarray:
        pol = SMCPolicy(gains)
        pos = CORNERS + np.array([0.0, 0.0, lead])
        for tick in (1.0, 1.05):
            o = make_obs(1, t=tick, tsc=tick - 1.0, pos=pos)
            o[:, SL["debris_rel_vel"]] = [0.0, 0.0, debris_vz]
            pol.act(o)
        return pol.desired(o)[1][..., 2]

    follow = SMCGains(bag_depth=0.4, bag_max_speed=0.2, bag_min_speed=0.0)
    # 0.08 + 0.2 x 0.05 = 0.09 m/s, past the 0.04 m/s drag; without bag_max_speed the drag caps it.
    np.testing.assert_allclose(desired_vz(follow, 0.08), 0.09, rtol=1e-6)
    without = SMCGains(bag_depth=0.4, bag_max_speed=None)
    np.testing.assert_allclose(desired_vz(without, 0.08), 0.04, rtol=1e-6)
    np.testing.assert_allclose(desired_vz(follow, 0.3), 0.2, rtol=1e-6)  # capped
    # Below the drag speed both read the same: 0.01 + 0.2 x 0.05 = 0.02 m/s.
    np.testing.assert_allclose(desired_vz(follow, 0.01), 0.02, rtol=1e-6)
    # Lead 1.0 m: 0.2 x (0.4 - 1.0) = -0.12 m/s asked, floored at rest.
    np.testing.assert_allclose(desired_vz(follow, 0.0, lead=1.0), 0.0, atol=1e-12)
    # bag_min_speed = drag_speed: the same following of a debris that gains on the corners, but
    # a bag deeper than D drags on at the drag speed (0.04 m/s) instead of stopping.
    # The default's floor (bag_min_speed None) is drag_speed itself.
    up = SMCGains(bag_depth=0.4)
    assert up == SMCGains(bag_depth=0.4, bag_max_speed=0.2, bag_min_speed=None)
    np.testing.assert_allclose(desired_vz(up, 0.08), 0.09, rtol=1e-6)
    np.testing.assert_allclose(desired_vz(up, 0.0, lead=1.0), 0.04, rtol=1e-6)
    np.testing.assert_allclose(desired_vz(up, 0.01), 0.04, rtol=1e-6)  # 0.02 asked, floored
    fast = SMCGains(bag_depth=0.4, drag_speed=0.06)
    np.testing.assert_allclose(desired_vz(fast, 0.0, lead=1.0), 0.06, rtol=1e-6)
    for bad in (-0.01, 0.3, float("nan")):
        with pytest.raises(ValueError, match=r"bag_min_speed: must be finite and in \[0, "):
            SMCGains(bag_depth=0.4, bag_max_speed=0.2, bag_min_speed=bad)
    # Without bag_depth, bag_max_speed is unused: any drag speed goes.
    assert make_policy("smc:bag_depth=none,drag_speed=0.3").gains.drag_speed == 0.3
    with pytest.raises(ValueError, match=r"bag_max_speed: must be finite and >= drag_speed \(0.3"):
        make_policy("smc:drag_speed=0.3")  # following (the default) caps it at 0.2 m/s
    assert make_policy("smc:bag_max_speed=none").gains == SMCGains(bag_max_speed=None)
    assert make_policy("smc:bag_min_speed=0").gains.bag_min_speed == 0.0
    # Every optional field takes "none" (decel too: stop abruptly at the target).
    assert make_policy("smc:decel=none,bag_min_speed=none").gains == SMCGains(decel=None)
    with pytest.raises(ValueError, match="drag_speed: must be a number"):
        make_policy("smc:drag_speed=none")  # not optional
    for bad in (0.03, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="bag_max_speed: must be finite and >= drag_speed"):
            SMCGains(bag_depth=0.4, bag_max_speed=bad)
    assert make_policy("smc:bag_depth=0.33,bag_max_speed=0.2").gains == SMCGains(
        bag_depth=0.33, bag_max_speed=0.2
    )


def _despin_run(gains: SMCGains, omega, until: float) -> tuple[np.ndarray, np.ndarray]:
    """The desired corner positions [m] (K, 4, 3) and times [s] (K,) of an SMC ticking every
    0.05 s from contact at t = 1 s to ``until``, the debris spinning at ``omega`` [rad/s]."""
    pol = SMCPolicy(gains)
    ts, xs = [], []
    for k in range(round((until - 1.0) / 0.05) + 1):
        t = 1.0 + 0.05 * k
        o = make_obs(1, t=t, tsc=t - 1.0, pos=CORNERS)
        o[:, SL["debris_omega"]] = omega
        pol.act(o)
        ts.append(float(o[0, SL["time"]][0]))
        xs.append(pol.desired(o)[0][0])
    return np.array(ts), np.array(xs)


def _angle(xs: np.ndarray, plain: np.ndarray, axis: tuple[int, int]) -> np.ndarray:
    """The angle [rad] (K,) that turns the plain SMC's corner 1 about the formation's centroid
    onto the twisted one's, in the plane of the two coordinates ``axis``."""
    a, b = axis
    r = xs[:, 1] - xs.mean(axis=1)
    rp = plain[:, 1] - plain.mean(axis=1)
    return np.unwrap(np.arctan2(r[:, b], r[:, a]) - np.arctan2(rp[:, b], rp[:, a]))


def test_smc_despin_turns_the_corners_rigidly_against_the_spin() -> None:
    # With despin_gain k the desired formation of the four corners is the plain SMC's turned
    # about its centroid, at Omega = -k omega (at most despin_max_rate), ramped in over
    # despin_ramp from despin_start (3 s here, halfway through the close: the closing
    # formation turns as a whole). The drag-only SMC keeps the formation level. Here the
    # twist about the bag's axis alone (no tilt, no yield).
    g = SMCGains(bag_depth=None, despin_gain=0.5, despin_axes=DespinAxes.AXIAL, despin_yield=None)
    start = 1.0 + g.despin_start
    until = start + g.despin_ramp + 5.0
    t, xs = _despin_run(g, [0.0, 0.0, 0.4], until=until)
    _, plain = _despin_run(DRAG_ONLY, [0.0, 0.0, 0.4], until=until)
    # Until the twist starts it is the SMC without it, bit for bit.
    before = t <= start + 1e-6
    assert np.array_equal(xs[before], plain[before])
    # Rigid at every tick, closing or closed: the corners' distances and the centroid are the
    # plain SMC's (to round-off: each tick's offset is the exact rotation of the next tick's
    # plain formation, whose tick is the last one's to the float32 clock's 1e-7 s).
    dist = np.linalg.norm(xs[:, :, None] - xs[:, None], axis=-1)
    plain_dist = np.linalg.norm(plain[:, :, None] - plain[:, None], axis=-1)
    np.testing.assert_allclose(dist, plain_dist, atol=1e-8)
    np.testing.assert_allclose(xs.mean(axis=1), plain.mean(axis=1), atol=1e-8)
    np.testing.assert_allclose(xs[:, :, 2], plain[:, :, 2], atol=1e-12)
    # The angle turned: -k omega_z = -0.2 rad/s once ramped in, and since the start the
    # integral of the linear ramp, 0.2 (despin_ramp / 2 + 5 s) = 1.1 rad, which the
    # reference's 0.05 s zero-order hold of the ramp misses by at most one tick of the rate,
    # 0.01 rad.
    ang = _angle(xs, plain, (0, 1))
    ramped = t >= start + g.despin_ramp + 0.05 - 1e-6
    # Each tick turns by the rate times the last tick, measured here over this one: both are
    # differences of float32 times, each within an ulp at `until` of the true 0.05 s.
    clock = float(2 * np.spacing(np.float32(until))) / 0.05
    np.testing.assert_allclose(np.diff(ang[ramped]) / np.diff(t[ramped]), -0.2, rtol=2 * clock)
    assert abs(ang[-1] - (-0.2 * (g.despin_ramp / 2 + 5.0))) <= 0.2 * 0.05 + 1e-9
    # The rate is capped: omega_z = 4 rad/s asks 2 rad/s, the corners turn at despin_max_rate.
    g = replace(g, despin_max_rate=0.5)
    t, xs = _despin_run(g, [0.0, 0.0, 4.0], until=start + g.despin_ramp + 1.0)
    _, plain = _despin_run(DRAG_ONLY, [0.0, 0.0, 4.0], until=start + g.despin_ramp + 1.0)
    ang = _angle(xs, plain, (0, 1))
    ramped = t >= start + g.despin_ramp + 0.05 - 1e-6
    np.testing.assert_allclose(np.diff(ang[ramped]) / np.diff(t[ramped]), -0.5, rtol=2 * clock)
    # With DespinAxes.AXIAL a tumble about x changes nothing: the formation stays level (and
    # despin_max_tilt, which acts only with DespinAxes.ALL, is ignored).
    _, plain = _despin_run(DRAG_ONLY, [0.4, 0.0, 0.0], until=start + g.despin_ramp + 1.0)
    _, xs = _despin_run(g, [0.4, 0.0, 0.0], until=start + g.despin_ramp + 1.0)
    assert np.array_equal(xs, plain)
    assert g.despin_max_tilt is not None
    # With DespinAxes.ALL it tilts the formation about x: y and z of each corner turn, x stays.
    g = replace(g, despin_axes=DespinAxes.ALL, despin_max_tilt=None)
    t, xs = _despin_run(g, [0.4, 0.0, 0.0], until=start + g.despin_ramp + 1.0)
    np.testing.assert_allclose(xs[:, :, 0], plain[:, :, 0], atol=1e-12)
    ang = _angle(xs, plain, (1, 2))
    assert abs(ang[-1] - (-0.2 * (g.despin_ramp / 2 + 1.0))) <= 0.2 * 0.05 + 1e-9
    for bad in (
        {"despin_gain": 0.0},
        {"despin_gain": float("nan")},
        {"despin_max_rate": 0.0},
        {"despin_start": -1.0},
        {"despin_ramp": -1.0},
        {"despin_axes": "diagonal"},
    ):
        with pytest.raises(ValueError, match=next(iter(bad))):
            SMCGains(**bad)
    assert make_policy("smc:despin_gain=0.5").gains == SMCGains(despin_gain=0.5)
    assert make_policy("smc:despin_axes=axial").gains.despin_axes is DespinAxes.AXIAL
    # The default SMC twists (docs/smc.md, "The default: the capped tilt with the yield").
    d = SMCGains()
    assert (d.despin_gain, d.despin_axes, d.despin_max_tilt, d.despin_yield) == (
        0.5,
        DespinAxes.ALL,
        0.35,
        3000.0,
    )
    # Without the twist (despin_gain None) no other despin_* field acts: the corners of the
    # plain SMC's formation, bit for bit, whatever they are set to.
    plain = _despin_run(DRAG_ONLY, [0.4, 0.0, 4.0], until=6.0)[1]
    for other in ({}, {"despin_axes": DespinAxes.AXIAL}, {"despin_yield": 10.0}):
        off = replace(DRAG_ONLY, despin_max_tilt=0.1, **other)
        assert np.array_equal(_despin_run(off, [0.4, 0.0, 4.0], until=6.0)[1], plain)


def _twist(
    gains: SMCGains, omegas: list[tuple[float, list[float]]], tether: np.ndarray | None = None
) -> tuple[np.ndarray, ...]:
    """Times [s] (K,), the twist's accumulated rotations (K, 3, 3) and their tilts [rad] (K,)
    (the angle between world z and z turned by the twist so far) at each 0.05 s tick of an SMC
    from contact at t = 1 s, the corners at ``CORNERS`` with the tether forces ``tether`` [N]
    (4, 3) (none by default), the debris spinning at each (until [s], omega [rad/s]) of
    ``omegas`` in turn."""
    pol = SMCPolicy(gains)
    times, rots, t = [], [], 1.0
    for until, omega in omegas:
        while t <= until + 1e-9:
            o = make_obs(1, t=t, tsc=t - 1.0, pos=CORNERS, tether=tether)
            o[:, SL["debris_omega"]] = omega
            pol.act(o)
            times.append(float(o[0, SL["time"]][0]))
            rots.append(pol._mem.rot[0].copy())
            t += 0.05
    rot = np.array(rots)
    return np.array(times), rot, np.arccos(np.clip(rot[:, 2, 2], -1.0, 1.0))


def _turn_about_z(times: np.ndarray, rots: np.ndarray, late: np.ndarray) -> np.ndarray:
    """Each tick's turn about z [rad], read back from consecutive accumulated rotations (the
    rotation vector of R_k R_{k-1}^T, its z component) at the ticks ``late``."""
    rel = np.einsum("kij,klj->kil", rots[late], rots[late - 1])
    sin_z = 0.5 * (rel[:, 1, 0] - rel[:, 0, 1])
    angle = np.arccos(np.clip(0.5 * (np.trace(rel, axis1=1, axis2=2) - 1.0), -1.0, 1.0))
    return np.asarray(angle / np.sin(angle) * sin_z)


def test_smc_despin_tilt_is_capped() -> None:
    # DespinAxes.ALL tilts the formation against a tumble across the bag's axis; with
    # despin_max_tilt the part of Omega that tilts it further is scaled by 1 - tilt / cap, so
    # under a steady tumble the tilt rises as cap (1 - exp(-k omega t / cap)) towards the cap
    # and never past it. Here k omega = 0.2 rad/s and cap = 0.1 rad: a time constant of 0.5 s.
    g = SMCGains(
        bag_depth=None,
        despin_gain=0.5,
        despin_axes=DespinAxes.ALL,
        despin_max_tilt=None,
        despin_yield=None,
    )
    start = 1.0 + g.despin_start + g.despin_ramp
    free = _twist(g, [(start + 10.0, [0.4, 0.0, 0.0])])[2]
    assert free[-1] == pytest.approx(0.2 * (g.despin_ramp / 2 + 10.0), abs=0.2 * 0.05 + 1e-9)
    capped = replace(g, despin_max_tilt=0.1)
    tilt = _twist(capped, [(start + 10.0, [0.4, 0.0, 0.0])])[2]
    assert tilt.max() <= 0.1
    # Each tick closes k omega tick / cap = a tenth of the gap to the cap: after the 200 ticks
    # of these 10 s, 0.9^200 ~ 1e-9 of it is left.
    assert tilt[-1] >= 0.1 * (1.0 - 1e-6)
    # The component about z is not limited (the tilting direction a = z x zr has none): each
    # tick turns the formation by R(Omega tick) (its rotation is composed so), and Omega_z stays
    # -k omega_z = -0.2 rad/s while the tilt sits at the cap. Read back from consecutive
    # rotations, exactly up to round-off (arccos loses ~eps / sin(0.01 rad) ~ 2e-14 rad there).
    times, rots, tilt = _twist(capped, [(start + 10.0, [0.4, 0.0, 0.4])])
    late = np.flatnonzero(times >= start + 5.0)
    phi_z = _turn_about_z(times, rots, late)
    # (-k times the observation's omega_z, which is float32: 0.4 is 0.4 + 6e-9 there.)
    omega_z = -g.despin_gain * float(np.float32(0.4))
    np.testing.assert_allclose(phi_z, omega_z * np.diff(times)[late - 1], rtol=0, atol=1e-12)
    assert tilt.max() <= 0.1
    # A tumble the other way tilts it back at the full rate: nothing limits a falling tilt.
    # (Each tick is a difference of float32 times, within an ulp at that time of 0.05 s.)
    back = _twist(capped, [(start + 10.0, [0.4, 0.0, 0.0]), (start + 10.25, [-0.4, 0.0, 0.0])])[2]
    clock = float(2 * np.spacing(np.float32(start + 10.25))) / 0.05
    np.testing.assert_allclose(np.diff(back[-5:]), -0.2 * 0.05, rtol=2 * clock)
    for bad in (0.0, -0.1, 4.0, float("nan")):
        with pytest.raises(ValueError, match=r"despin_max_tilt: must be in \(0, pi\]"):
            replace(g, despin_max_tilt=bad)
    parsed = make_policy("smc:despin_max_tilt=0.2,despin_yield=none").gains
    assert parsed == replace(g, bag_depth=SMCGains().bag_depth, despin_max_tilt=0.2)


def test_smc_despin_yields_to_the_net_torque() -> None:
    # With despin_yield = c the formation also turns about z at c tau_z, tau the torque that
    # the tether forces W_i exert on the corners about their centroid, sum (x_i - c) x W_i.
    # Here each corner is pulled along the formation's turning direction, W_i = s z x (x_i - c):
    # tau_z = s sum |x_i - c|^2 = 4 s 0.18 m^2.
    g = SMCGains(bag_depth=None, despin_gain=0.5, despin_axes=DespinAxes.AXIAL, despin_yield=200.0)
    start = 1.0 + g.despin_start + g.despin_ramp
    s = 1e-3  # [N/m]
    tether = s * np.stack([-CORNERS[:, 1], CORNERS[:, 0], np.zeros(4)], axis=1)
    tau_z = 4 * s * 0.18
    times, rots, _ = _twist(g, [(start + 2.0, [0.0, 0.0, 0.0])], tether)
    late = np.flatnonzero(times >= start + 0.05)

    def rate_of(times: np.ndarray, rots: np.ndarray) -> np.ndarray:
        return _turn_about_z(times, rots, late) / np.diff(times)[late - 1]

    def readback(rate: float) -> float:
        # What reading the turn back costs [rad/s]: arccos near 1 loses about eps / phi of a
        # tick's angle phi = rate x 0.05 s, divided by the tick.
        return float(np.finfo(float).eps / (abs(rate) * 0.05) / 0.05)

    # The observation is float32: each of the positions and forces in tau_z carries 2^-24 of
    # relative rounding, so tau_z as observed is within 4 x 2^-24 of tau_z.
    want = g.despin_yield * tau_z
    tol = 4 * 2.0**-24 * want + readback(want)
    np.testing.assert_allclose(rate_of(times, rots), want, rtol=0, atol=tol)
    # It turns the way the net pulls (the opposite forces turn it the other way), it adds to
    # the twist's -k omega_z (exact for the float32 omega), and despin_max_rate caps the sum.
    times, rots, _ = _twist(g, [(start + 2.0, [0.0, 0.0, 0.0])], -tether)
    np.testing.assert_allclose(rate_of(times, rots), -want, rtol=0, atol=tol)
    times, rots, _ = _twist(g, [(start + 2.0, [0.0, 0.0, 0.4])], tether)
    both = -g.despin_gain * float(np.float32(0.4)) + want
    np.testing.assert_allclose(
        rate_of(times, rots), both, rtol=0, atol=4 * 2.0**-24 * want + readback(both)
    )
    fast = replace(g, despin_yield=2000.0)  # asks 1.44 rad/s, above despin_max_rate = 1
    times, rots, _ = _twist(fast, [(start + 2.0, [0.0, 0.0, 0.0])], tether)
    top = g.despin_max_rate
    np.testing.assert_allclose(rate_of(times, rots), top, rtol=0, atol=readback(top))
    # Without it the same forces turn nothing.
    rots = _twist(replace(g, despin_yield=None), [(start + 2.0, [0.0, 0.0, 0.0])], tether)[1]
    assert np.array_equal(rots[-1], np.eye(3))
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=r"despin_yield: must be finite and > 0"):
            replace(g, despin_yield=bad)
    # Nor without the twist (despin_gain None): the yield acts only with it.
    rots = _twist(replace(g, despin_gain=None), [(start + 2.0, [0.0, 0.0, 0.0])], tether)[1]
    assert np.array_equal(rots[-1], np.eye(3))
    parsed = make_policy("smc:despin_axes=axial,despin_yield=300").gains
    assert parsed == SMCGains(despin_axes=DespinAxes.AXIAL, despin_yield=300.0)


def test_smc_memory_reset_and_new_episode() -> None:
    pol = SMCPolicy()
    pol.act(make_obs(2, t=1.0, tsc=0.0, pos=CORNERS))
    assert pol._mem.started.all()
    pol.reset(np.array([True, False]))
    assert pol._mem.started.tolist() == [False, True]
    pol.act(make_obs(2, t=[0.0, 1.1], tsc=[-1.0, 0.1], pos=CORNERS))
    # time went backwards in env 1: a new episode, not started before contact
    a = pol.act(make_obs(2, t=[0.05, 0.0], tsc=[-1.0, -1.0], pos=CORNERS))
    assert not pol._mem.started.any() and np.all(a == 0)
    pol.reset()
    assert pol._mem.started.shape == (0,)


def test_smc_gains_are_validated() -> None:
    with pytest.raises(ValueError, match="lam"):
        SMCGains(lam=1.0)
    with pytest.raises(ValueError, match="alpha"):
        SMCGains(alpha=0.0)
    with pytest.raises(ValueError, match="xi"):
        SMCGains(xi=-1.0)


def test_make_policy_takes_smc_gains_by_name() -> None:
    # "smc:KEY=VALUE,..." reaches the controller: on the free actuators the drag runs at the
    # given speed from contact on (the trajectory test above, at 0.06 m/s).
    pol = make_policy("smc:bag_depth=none, drag_speed=0.06, close_time=3")
    assert isinstance(pol, SMCPolicy)
    assert pol.gains == SMCGains(bag_depth=None, drag_speed=0.06, close_time=3.0)
    out = _double_integrator(pol.gains, duration=8.0)
    np.testing.assert_allclose(out["v"][:, 2], 0.06, atol=1e-4)
    assert make_policy("smc:cancel_tether=false,traj_duration=none").gains == SMCGains(
        cancel_tether=False
    )
    for spec, field in (
        ("smc:drag=0.06", "is not KEY=VALUE"),
        ("smc:drag=0.06", r"\(did you mean 'drag_speed'\?\)"),
        ("smc:despin_gian=0.5", r"\(did you mean 'despin_gain' or"),
        ("smc:", "is not KEY=VALUE"),
        ("smc:drag_speed=fast", "drag_speed: must be a number"),
        ("smc:drag_speed=-0.01", "drag_speed: must be finite and >= 0"),
        ("smc:cancel_tether=maybe", "cancel_tether: must be true or false"),
        ("smc:trajectory=spiral", "trajectory: must be one of"),
        ("smc:drag_speed=0.06,drag_speed=0.05", "drag_speed is given twice"),
    ):
        with pytest.raises(ValueError, match=field):
            make_policy(spec)


# --- baselines -----------------------------------------------------------------------------------
def test_random_with_sigma_is_normal_about_zero_clipped_to_the_box() -> None:
    """random:sigma=S: what an untrained SB3 PPO policy sends (normal, S action units, clipped)."""
    obs = make_obs(4000)
    for sigma in (0.5, 1.0):
        a = make_policy(f"random:sigma={sigma}", seed=3).act(obs).astype(float)
        assert a.shape == (4000, 12)
        # 48000 draws: the sample's standard deviation is within 1 % of sigma at about 3 of its
        # standard errors (sigma / sqrt(2 n) = 0.32 %), its mean within 3 sigma / sqrt(n).
        assert a.std() == pytest.approx(sigma, rel=0.01)
        assert abs(a.mean()) < 3 * sigma / np.sqrt(a.size)
        np.testing.assert_array_equal(a, RandomPolicy(3, sigma=sigma).act(obs))
    wide = make_policy("random:sigma=20", seed=0).act(obs)
    h = RandomPolicy().action_map.high
    assert np.abs(wide).max() == pytest.approx(h) and np.mean(np.abs(wide) == h) > 0.5
    for spec, message in (
        ("random:sigma=0", "policy: random:sigma=0: sigma: must be a finite number > 0"),
        ("random:sigma=nan", "sigma: must be a finite number > 0"),
        ("random:sigma=big", "expected random:sigma=S"),
        ("random:scale=1", "expected random:sigma=S"),
        ("random:", "expected random:sigma=S"),
    ):
        with pytest.raises(ValueError, match=message):
            make_policy(spec)


def test_passive_and_random() -> None:
    obs1, obsb = make_obs(1)[0], make_obs(7)
    p = PassivePolicy()
    assert p.act(obs1).shape == (12,) and np.all(p.act(obsb) == 0) and p.act(obsb).shape == (7, 12)
    r1, r2 = RandomPolicy(3), RandomPolicy(3)
    a, b = r1.act(obsb), r2.act(obsb)
    assert a.shape == (7, 12) and a.dtype == np.float32
    np.testing.assert_array_equal(a, b)
    h = r1.action_map.high  # uniform over the env's action box
    assert np.all(np.abs(a) <= h) and a.std() > 0.3 * h
    assert r1.act(obs1).shape == (12,)
    assert not np.array_equal(RandomPolicy(4).act(obsb), a)
    assert isinstance(make_policy("smc"), SMCPolicy)
    with pytest.raises(ValueError, match="policy"):
        make_policy("pid")
    # Named where they are given, not at the first act (numpy's "expected non-negative integer").
    for seed in (-1, 1.5, True):
        with pytest.raises(ValueError, match="seed: must be an integer >= 0 or None"):
            RandomPolicy(seed)  # type: ignore[arg-type]
    for name in ("smc", "passive", "random", "random:sigma=1"):
        with pytest.raises(ValueError, match=r"action_map: must be a netcapture_env\.ActionMap"):
            make_policy(name, action_map="cubic")
    # The SMC reads the env's flat layout: another width or a dict observation is named, not an
    # IndexError from inside its slices.
    smc = SMCPolicy()
    for obs, message in (
        (np.zeros(119), r"obs: expected shape \(120,\) or \(B, 120\), got \(119,\)"),
        (np.zeros((2, 3, 120)), r"got \(2, 3, 120\)"),
        ({"node_pos": np.zeros((256, 3))}, "obs: expected the env's flat observation array"),
    ):
        with pytest.raises(ValueError, match=message):
            smc.act(obs)


# --- observation builder ---------------------------------------------------------------------
def test_build_observation_matches_the_env() -> None:
    ne = pytest.importorskip("netcapture_env")
    env = ne.NetCaptureVectorEnv(num_envs=2, scenario="paper-a")
    obs, _ = env.reset(seed=0)
    pol = SMCPolicy()
    for _ in range(30):  # past first contact (~1 s)
        obs, *_ = env.step(pol.act(obs))
    core = env.core
    info = types.SimpleNamespace(tension=core.tension, contacts=types.SimpleNamespace(count=0))
    mine = build_observation(core.model, core.state, info, core.targets, core.first_contact)
    assert mine.shape == obs.shape and mine.dtype == np.float32
    for name, sl in SL.items():
        if name in ("max_tension", "contact_count"):  # env: over its control period
            continue
        np.testing.assert_allclose(mine[:, sl], obs[:, sl], atol=1e-6, err_msg=name)
    assert np.all(obs[:, SL["time_since_contact"]] >= 0)


# --- SB3 VecEnv ----------------------------------------------------------------------------------
class _Counter(gym.Env):
    """obs = [episode step, index]; env 0 terminates at step 3, others truncate at 4 (TimeLimit)."""

    def __init__(self, index: int = 0) -> None:
        self.index = index
        self.observation_space = gym.spaces.Box(-100, 100, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1, 1, (12,), np.float32)
        self.k = 0
        self.render_mode = None

    def reset(self, *, seed=None, options=None):  # type: ignore[no-untyped-def]
        super().reset(seed=seed)
        self.k = 0
        return np.array([0, self.index], np.float32), {"reset": True}

    def step(self, action):  # type: ignore[no-untyped-def]
        self.k += 1
        term = self.index == 0 and self.k == 3
        return np.array([self.k, self.index], np.float32), 1.0, term, False, {"k": self.k}


def _counter_vec(mode: str) -> gym.vector.SyncVectorEnv:
    return gym.vector.SyncVectorEnv(
        [lambda i=i: gym.wrappers.TimeLimit(_Counter(i), 4) for i in range(2)],
        autoreset_mode=gym.vector.AutoresetMode(mode),
    )


@pytest.mark.parametrize("mode", ["NextStep", "SameStep", "Disabled"])
def test_sb3_vecenv_contract_in_every_autoreset_mode(mode: str) -> None:
    pytest.importorskip("stable_baselines3")
    from agents.sb3_vec_env import SB3NetCaptureVecEnv

    venv = SB3NetCaptureVecEnv(_counter_vec(mode))
    assert venv.autoreset_mode == mode
    obs = venv.reset()
    np.testing.assert_array_equal(obs[:, 0], [0, 0])
    act = np.zeros((2, 12), np.float32)
    seen = []
    for _ in range(8):
        obs, rew, dones, infos = venv.step(act)
        seen.append(obs[:, 0].tolist())
        assert isinstance(infos, list) and len(infos) == 2
        for i in range(2):
            if dones[i]:
                assert obs[i, 0] == 0  # first observation of the new episode
                term_obs = infos[i]["terminal_observation"]
                assert term_obs[0] == (3 if i == 0 else 4)
                assert infos[i]["TimeLimit.truncated"] is (i == 1)
            else:
                assert "terminal_observation" not in infos[i]
        assert rew.dtype == np.float32 and np.all(rew == 1.0)
    # env 0: episodes of 3 steps, env 1: of 4, no wasted reset step in any mode
    assert [s[0] for s in seen] == [1, 2, 0, 1, 2, 0, 1, 2]
    assert [s[1] for s in seen] == [1, 2, 3, 0, 1, 2, 3, 0]
    venv.close()


def test_sb3_vecenv_methods_and_attributes() -> None:
    pytest.importorskip("stable_baselines3")
    from agents.sb3_vec_env import SB3NetCaptureVecEnv

    venv = SB3NetCaptureVecEnv(_counter_vec("SameStep"))
    assert venv.get_attr("index") == [0, 1]
    venv.set_attr("index", 5, indices=[1])
    assert venv.get_attr("index", indices=1) == [5]
    assert venv.env_is_wrapped(gym.wrappers.TimeLimit) == [True, True]
    assert venv.env_is_wrapped(gym.wrappers.RecordEpisodeStatistics) == [False, False]
    assert venv.seed(10) == [10, 11]
    venv.reset()
    assert venv.env_method("reset", indices=[0])[0][1] == {"reset": True}
    assert venv.reset_infos[0].get("reset")
    # As SB3's own VecEnvs: an index past the end raises (the batched env has one value for all,
    # which it returned for any index); a negative seed is named before the reset it would break.
    for call in (
        lambda: venv.get_attr("index", indices=[2]),
        lambda: venv.env_method("reset", indices=5),
    ):
        with pytest.raises(IndexError, match="out of range for 2 envs"):
            call()
    with pytest.raises(ValueError, match="seed: must be an integer >= 0 or None"):
        venv.seed(-1)
    venv.close()
    with pytest.raises(ValueError, match="venv: must be a gymnasium VectorEnv"):
        SB3NetCaptureVecEnv(gym.make("CartPole-v1"))


def test_sb3_vecenv_on_the_batched_netcapture_env() -> None:
    pytest.importorskip("stable_baselines3")
    ne = pytest.importorskip("netcapture_env")
    from agents.sb3_vec_env import SB3NetCaptureVecEnv

    inner = ne.NetCaptureVectorEnv(num_envs=3, scenario="paper-a", max_episode_steps=3)
    venv = SB3NetCaptureVecEnv(inner)
    assert venv.num_envs == 3 and venv.observation_space.shape == (OBS_DIM,)
    assert venv.action_space.shape == (12,)
    venv.seed(0)
    obs = venv.reset()
    assert obs.shape == (3, OBS_DIM)
    act = np.zeros((3, 12), np.float32)
    for _ in range(3):
        obs, rew, dones, infos = venv.step(act)
        assert rew.shape == (3,) and dones.shape == (3,)
    assert dones.all()
    for i in range(3):
        term = infos[i]["terminal_observation"]
        assert term.shape == (OBS_DIM,)
        np.testing.assert_allclose(term[SL["time"]], 0.15, atol=1e-6)
        assert infos[i]["TimeLimit.truncated"] is True
    np.testing.assert_allclose(obs[:, SL["time"]], 0.0)  # already reset
    assert venv.get_attr("num_envs") == [3, 3, 3]
    assert venv.env_is_wrapped(gym.Wrapper) == [False] * 3
    # No sub-envs: a partial index set would act on the whole batch (a reset of env 0 would
    # reset all three), so it raises and changes nothing; every index, or None, is the batch.
    before = inner.core.state.x.copy()
    for call in (
        lambda: venv.env_method("reset", indices=[0]),
        lambda: venv.env_method("reset", indices=0),
        lambda: venv.set_attr("render_mode", "rgb_array", indices=[1, 2]),
    ):
        with pytest.raises(ValueError, match="one batched env with no sub-envs"):
            call()
    np.testing.assert_array_equal(inner.core.state.x, before)
    assert inner.render_mode is None
    venv.set_attr("render_mode", "rgb_array", indices=[0, 1, -1])
    assert venv.get_attr("render_mode") == ["rgb_array"] * 3
    assert len(venv.env_method("reset", indices=None)) == 3
    venv.close()


def test_scripted_policies_take_sb3s_predict_and_evaluate_policy() -> None:
    """``Policy.predict`` is SB3's form: ``evaluate_policy`` runs the SMC on the SB3 wrapper and
    gets the returns of the plain ``act`` loop on the Gymnasium vector env, bit for bit."""
    pytest.importorskip("stable_baselines3")
    ne = pytest.importorskip("netcapture_env")
    from stable_baselines3.common.evaluation import evaluate_policy

    from agents.sb3_vec_env import SB3NetCaptureVecEnv

    kw = {"num_envs": 2, "scenario": "paper-a", "max_episode_steps": 50}  # contact at ~1 s
    vec = ne.NetCaptureVectorEnv(**kw)
    smc, obs = SMCPolicy(), vec.reset(seed=0)[0]
    ret, thrust = np.zeros(2), 0.0
    for _ in range(50):
        a = smc.act(obs)
        thrust = max(thrust, float(np.abs(smc.action_map.thrust(a)).max()))
        obs, r, *_ = vec.step(a)
        ret += r.astype(np.float32)  # SB3's VecEnv rewards are float32
    assert thrust > 0.01  # the SMC acted: the comparison is not of zero actions
    venv = SB3NetCaptureVecEnv(ne.NetCaptureVectorEnv(**kw))
    venv.seed(0)
    rets, lens = evaluate_policy(
        SMCPolicy(), venv, n_eval_episodes=2, return_episode_rewards=True, warn=False
    )
    assert lens == [50, 50] and np.array_equal(np.sort(rets), np.sort(ret))
    venv.close()

    class Counting(PassivePolicy):  # per-env state that only a reset forgets
        n = np.zeros(0)

        def reset(self, mask: np.ndarray | None = None) -> None:
            self.n = np.zeros(2) if mask is None else np.where(mask, 0, self.n)

        def act(self, obs: np.ndarray) -> np.ndarray:
            self.n = self.n + 1
            return np.repeat(self.n[:, None], 12, axis=1).astype(np.float32)

    p, o = Counting(), make_obs(2)
    assert p.predict(o, episode_start=np.ones(2, bool))[0][:, 0].tolist() == [1, 1]
    assert p.predict(o, episode_start=np.zeros(2, bool))[0][:, 0].tolist() == [2, 2]
    a, state = p.predict(o, episode_start=np.array([False, True]))
    assert a[:, 0].tolist() == [3, 1] and state is None
    assert p.predict(o[0])[0].shape == (12,)  # one observation, no episode_start
    with pytest.raises(ValueError, match="state: must be None"):
        p.predict(o, state=(np.zeros(1),))
    with pytest.raises(ValueError, match=r"episode_start: expected a \(2,\) bool array"):
        p.predict(o, episode_start=np.ones(3, bool))


@pytest.mark.slow
def test_sb3_ppo_runs_on_the_wrapper() -> None:
    pytest.importorskip("torch")
    sb3 = pytest.importorskip("stable_baselines3")
    ne = pytest.importorskip("netcapture_env")
    from agents.sb3_vec_env import SB3NetCaptureVecEnv

    venv = SB3NetCaptureVecEnv(
        ne.NetCaptureVectorEnv(num_envs=2, scenario="paper-a", max_episode_steps=5)
    )
    model = sb3.PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=16)
    assert model.num_timesteps >= 16
    venv.close()


# --- acceptance ----------------------------------------------------------------------------------
@pytest.mark.slow
def test_smc_envelops_paper_a_without_actuator_collision() -> None:
    """Acceptance: SMC from first contact envelops the debris in paper scenario a; the
    actuators reach their targets without colliding, thrust stays far below 100 N."""
    from physics import build_model, initial_state, paper_scenario
    from physics.simulate import run

    sc = paper_scenario("paper-a")
    model = build_model(sc.debris())
    state = initial_state(model, [sc], [0])
    ctl = PolicyController(SMCPolicy(), model, np.asarray(sc.targets))
    rec = run(model, state, duration=14.0, controller=ctl, progress=False)
    s = rec.summary[0]
    assert not s["nonfinite"]
    assert s["first_contact_s"] is not None
    assert s["enveloped_s"] is not None and s["enveloped_s"] > s["first_contact_s"]
    assert s["envelopment_final"] >= 0.7
    assert not s["actuator_collision"]
    assert not s["escaped"]
    assert s["fuel_Ns"] > 0
    # Closed onto the targets' formation, dragged along z at the approach speed. The default
    # SMC's twist turns the formation rigidly about its centroid (and tilts it by at most
    # despin_max_tilt), so the corners' distances to one another and their centroid in (x, y)
    # are the targets' (a level formation, the close being in x and y), and their mean z speed
    # is the drag's.
    act = rec.series["actuator_pos_m"][0, -1]
    level = PAPER_TARGETS * np.array([1.0, 1.0, 0.0])

    def distances(p: np.ndarray) -> np.ndarray:
        return np.linalg.norm(p[:, None] - p[None], axis=-1)

    assert np.abs(distances(act) - distances(level)).max() < 0.01
    assert np.abs(act.mean(axis=0)[:2] - PAPER_TARGETS.mean(axis=0)[:2]).max() < 0.01
    vz = rec.series["actuator_vel_m_s"][0, -1, :, 2]
    assert abs(vz.mean() - SMCGains().drag_speed) < 5e-3
    assert np.abs(rec.series["thrust_N"]).max() < 10.0
    assert s["max_tension_N"] < model.net.allowable_tension
    assert 700.0 < s["final_open_area_cm2"] < 900.0


@pytest.mark.slow
def test_an_untrained_ppo_policy_lasts_half_an_episode() -> None:
    """Issue 9's target for the action map: an untrained SB3 PPO policy (default
    initialisation, actions ~ N(0, 1) per axis) on the registered defaults averages at least half
    the episode length (measured with 16 envs: 235.5 of 240 steps; with ``action_map="linear"``
    4.9, every episode ended by ``thread_broke``)."""
    sb3 = pytest.importorskip("stable_baselines3")
    from agents import SB3NetCaptureVecEnv

    n = 8
    venv = SB3NetCaptureVecEnv(
        gym.make_vec("NetCapture-v0", num_envs=n, vectorization_mode="vector_entry_point")
    )
    venv.seed(0)
    model = sb3.PPO("MlpPolicy", venv, seed=0, device="cpu")
    steps = 240  # the registered time limit (netcapture_env.MAX_EPISODE_STEPS)
    obs = venv.reset()
    first = np.full(n, steps)
    cur = np.zeros(n, dtype=int)
    for _ in range(steps):
        action, _ = model.predict(obs, deterministic=False)
        obs, _, dones, _ = venv.step(action)
        cur += 1
        for i in np.flatnonzero(dones):
            first[i] = min(first[i], cur[i])
            cur[i] = 0
    assert first.mean() >= steps / 2, f"first-episode lengths {first.tolist()}"
    venv.close()
