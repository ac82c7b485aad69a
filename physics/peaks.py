"""Resolved peak forces from what one XPBD step knows.

Why: XPBD reports each thread's tension as its multiplier over the step / dt^2 and each contact
point's force as its impulses / dt, i.e. the step's AVERAGE force. A slack thread that snaps taut
(or a node that strikes the debris) is arrested by a pulse far shorter than any step XPBD takes:
pi / omega with omega = sqrt(k / m_eff), about 16 us for a thread between light nodes, and about
60 us for the soft-sphere contact (eqs. 4-6). The paper's forces (0.87 N in a rope, the 395.84 N
allowable tension, contact forces below 1 N) are resolved forces, so the average of a 1 ms step
(0.007 N where the resolved peak is 1-2 N) is not comparable with them and depends on dt.

The estimate. Over a step the force on a thread (or a contact point) is split in two:

* an impulsive part, the pulse that arrests the relative velocity of the two sides along the
  thread (along the contact normal) at the instant the thread becomes taut (the point touches).
  On the pulse's time scale everything else is frozen, so it is the free response of the
  Kelvin-Voigt spring-damper (k, c) on an effective mass m_e, started at zero stretch with the
  arrival speed v0: its peak is ``G(zeta) omega m_e v0`` (:func:`pulse_peak_factor`), which
  depends on the masses, the stiffness and the arrival speed, not on dt. For a thread, m_e is
  what XPBD's network-wide solve stopped through it, J / dv (from the step's impulse and the
  arrest it made), floored at its ends' 1 / (w_a + w_b): two 10 kg corners arrested through a
  chain of light nodes load every thread of the chain with the corners' mass
  (:func:`thread_peak_tension`). For a contact point it is the point's mass with the debris'
  generalised mass (:func:`contact_pulse_coefficient`), and the pulse is shared among the points
  on its nodes that touch before its peak, not among all those the step ends with
  (:func:`contact_peak_force`);
* a sustained part: the last step's tension for a thread taut at the start (the contact's
  average normal force beyond its collision impulse). A steady load (an actuator pulling
  slowly, a taut net, a node pressed on the debris) has no arrival speed, so its estimate is its
  step average, unchanged.

The peak is the pulse riding on the sustained part.

What it neglects (``python -m physics.bench_peaks`` and ``tests/test_physics_peaks.py`` measure
it against the reference):

* the rebound: the reference's Kelvin-Voigt thread returns a fraction e(zeta) of the arrival speed
  (0.30 at zeta = 0.5, :func:`thread_restitution`) while XPBD arrests it (inelastic). A node that
  a snap sent off at (1 + e) v snaps its next thread at up to (1 + e) v in the reference but at v
  in XPBD: in a cascade of light-node snaps the estimate can be low by up to 1 / (1 + e) (-23 %);
* snaps inside the step that the step's start does not show: the arrival speed is read from the
  start-of-step velocities (plus the free acceleration of thrust and hooks up to the moment of
  arrival); a node that a first snap sets moving and that snaps a second thread within the same
  step is seen only through the first;
* friction (at most mu_s times the normal force) in the contact estimate.

Units: SI throughout. B simulations, T threads (``model.edges`` order), C contact points
(``StepInfo.contacts`` order).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from physics.contact import Contacts, body_to_world, world_to_body
from physics.model import Model, State
from physics.rigid import quat_to_matrix
from physics.solvers import StepInfo, _cross, _thread_vectors

__all__ = [
    "contact_peak_force",
    "contact_peak_force_per_sim",
    "contact_pulse_coefficient",
    "contact_strike",
    "pulse_peak_factor",
    "thread_peak_tension",
    "thread_pulse_coefficient",
    "thread_restitution",
]


def pulse_peak_factor(zeta: ArrayLike) -> np.ndarray:
    """Peak of a spring-damper's arrest pulse, as a fraction of m_eff omega v0 [-], zeta's shape.

    Derivation. An effective mass m on a spring k and a damper c (omega^2 = k / m,
    zeta = c / (2 sqrt(k m))) starts at zero stretch with stretching speed v0:
    m x'' + c x' + k x = 0, x(0) = 0, x'(0) = v0. In tau = omega t and x = (v0 / omega) y,
    y'' + 2 zeta y' + y = 0, y(0) = 0, y'(0) = 1, and the force is
    F = k x + c x' = m omega v0 f(tau) with f = y + 2 zeta y'. For zeta < 1, with
    w = sqrt(1 - zeta^2),

        f(tau) = exp(-zeta tau) (2 zeta cos(w tau) + (1 - 2 zeta^2) / w sin(w tau)),

    f(0) = 2 zeta (the damper's jump: F(0) = c v0) and f'(0) = 1 - 4 zeta^2. Setting f' = 0:
    tan(w tau*) = w (1 - 4 zeta^2) / (zeta (3 - 4 zeta^2)).

    * zeta < 1/2: f rises first; its first stationary point tau* (with w tau* in (0, pi / 2))
      is the maximum, G = f(tau*). G(0) = 1 (the undamped half sine, F = m omega v0, which is
      ``J omega / 2`` for the elastic impulse J = 2 m v0).
    * zeta >= 1/2 (and overdamped): f'(0) <= 0 and f falls until the force returns to zero, where
      the response ends (tension only; contact ends at zero depth later still, past the peak):
      G = 2 zeta, i.e. the peak is the damper's c v0 at the instant of arrival.

    ``tests/test_physics_peaks.py`` checks G against a numerical integration of the ODE.
    """
    return _pulse(zeta)[0]


def _pulse(zeta: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """G(zeta) (:func:`pulse_peak_factor`) and omega t*, the phase of the pulse's peak [-]: the
    first stationary point of f for zeta < 1/2, 0 (the instant of arrival) from zeta = 1/2 on."""
    z = np.asarray(zeta, dtype=float)
    zc = np.clip(z, 0.0, 0.5)
    w = np.sqrt(1.0 - zc * zc)
    tau = np.arctan2(w * (1.0 - 4.0 * zc * zc), zc * (3.0 - 4.0 * zc * zc)) / w
    under = np.exp(-zc * tau) * (
        2.0 * zc * np.cos(w * tau) + (1.0 - 2.0 * zc * zc) / w * np.sin(w * tau)
    )
    return np.where(z < 0.5, under, 2.0 * z), tau


def thread_restitution(zeta: ArrayLike) -> np.ndarray:
    """Restitution of a tension-only Kelvin-Voigt thread's arrest [-], zeta's shape (zeta < 1).

    The response of :func:`pulse_peak_factor` ends when f returns to zero,
    tan(w tau_end) = -2 zeta w / (1 - 2 zeta^2) with w tau_end in (pi / 2, pi], and the ends then
    separate at e v0 with e = -y'(tau_end) = y(tau_end) / (2 zeta) (the force y + 2 zeta y' is
    zero there; y = exp(-zeta tau) sin(w tau) / w). 0.30 at
    zeta = 0.5; 1 at zeta = 0. XPBD arrests the thread instead (e = 0): this is what a cascade of
    snaps loses (see the module docstring).
    """
    z = np.asarray(zeta, dtype=float)
    w = np.sqrt(1.0 - z * z)
    phase = np.arctan2(2.0 * z * w, -(1.0 - 2.0 * z * z))  # in (pi / 2, pi]
    tau = np.where(z > 0.0, phase, np.pi) / w
    y = np.exp(-z * tau) * np.sin(w * tau) / w
    yp = np.exp(-z * tau) * (np.cos(w * tau) - z / w * np.sin(w * tau))
    # At zeta = 0 the response ends at tau = pi with y' = -1.
    return np.where(z > 0.0, y / (2.0 * np.where(z > 0.0, z, 1.0)), -yp)


def thread_pulse_coefficient(model: Model) -> np.ndarray:
    """P = G(zeta) omega m_eff of each thread [N s/m], shape (T,): the arrest pulse's peak per
    unit arrival speed.

    m_eff = 1 / (w_a + w_b) of the thread's two ends (both free on the pulse's time scale),
    omega = sqrt(k / m_eff), zeta = c / (2 sqrt(k m_eff)). For zeta >= 1/2 (every thread between
    two light nodes of the default net: m_eff <= rho A l0, the mass that c is made for) P is c
    itself, 50.6 N s/m: the peak is the damper's force at arrival.
    """
    w = model.inv_mass[model.edges[:, 0]] + model.inv_mass[model.edges[:, 1]]
    m_eff = 1.0 / w
    k, c = model.stiffness, model.damping
    zeta = c / (2.0 * np.sqrt(k * m_eff))
    return pulse_peak_factor(zeta) * np.sqrt(k * m_eff)


def _arrival(
    gap: np.ndarray, speed: np.ndarray, accel: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Closing speed [m/s] and time [s] into the step when a gap [m] closes under constant
    acceleration, all the same shape.

    gap > 0 closes as speed t + accel t^2 / 2; if that happens within dt, the speed then is
    sqrt(speed^2 + 2 accel gap) (energy, no root to solve). Otherwise something the free flight
    does not show (the network, another contact) closed it, at a time the step does not resolve:
    the speed at the end of the free flight, speed + accel dt, is used, and the time is dt.
    gap <= 0 (closed at the start): the start speed, at time 0. Negative speeds (opening) are
    clipped at zero.
    """
    disc = speed * speed + 2.0 * accel * gap
    root = np.sqrt(np.maximum(disc, 0.0))
    # Time to close, in the form without cancellation: t = 2 gap / (speed + root).
    denom = speed + root
    t_close = np.where(denom > 0.0, 2.0 * gap / np.where(denom > 0.0, denom, 1.0), np.inf)
    reached = (disc >= 0.0) & (t_close <= dt)
    closed = gap <= 0.0
    out = np.where(closed, speed, np.where(reached, root, speed + accel * dt))
    when = np.where(closed, 0.0, np.where(reached, t_close, dt))
    return np.maximum(out, 0.0), when


def _free_acceleration(model: Model, state: State, thrust: np.ndarray) -> np.ndarray:
    """Acceleration of every node from thrust and hooks [m/s^2], (B, N, 3): what moves the ends
    of a slack thread during the step besides the threads themselves."""
    acc = np.zeros_like(state.x)
    acc[:, model.actuators] += model.inv_mass[model.actuators][None, :, None] * thrust
    if model.hooks.active:
        acc += model.hooks.acceleration(state.x, state.v, state.t)
    return acc


MASS_FROM_STEP_MIN = 0.1
"""A step measures a thread's effective mass J / dv only where it saw at least this fraction of
the arrest: a thread that snaps at the very end of a step has J and dv both near zero there
(the next step, where it starts taut, sees the rest), and their ratio is noise."""


def thread_peak_tension(
    model: Model, state: State, new_state: State, info: StepInfo, dt: float
) -> np.ndarray:
    """Estimated resolved peak tension of each thread over an XPBD step [N], shape (B, T).

    Args:
        model: the static model.
        state: the step's input state: positions [m] (B, N, 3), velocities [m/s] (B, N, 3),
            ``state.tension`` [N] (B, T), the last step's average tension.
        new_state: the step's output state (velocities [m/s] (B, N, 3)).
        info: what the step measured: ``info.tension`` [N] (B, T), the step's average tension,
            and ``info.thrust`` [N] (B, 4, 3), the clipped thrust.
        dt: the step [s].

    Per thread taut at the end of the step (``info.tension > 0``), along its start-of-step
    direction u:

    * arrest the step saw: dv = max(u . (v_b - v_a) before - after, 0) [m/s] (start-of-step and
      end-of-step velocities; for the mass below, the predicted closing speed, thrust and hooks
      included, dv_pred), and the impulsive part of its impulse,
      J = (T_avg - T_s) dt [N s], where T_s, the sustained tension, is the last step's
      (``state.tension``, at most T_avg) for a thread taut at the start and 0 for one that was
      slack;
    * effective mass m_e = J / dv_pred [kg]: the mass that XPBD's (inelastic, network-wide) solve
      stopped through this thread. For a snap between free light nodes it is 1 / (w_a + w_b);
      for the threads of a chain that arrests two 10 kg actuators it is the actuators' (a chain
      of N threads in series: each stores F^2 / (2 k) of the ½ J dv_e it dissipates, with
      sum dv_e the actuators' closing speed, and F = sqrt(k J dv_e) is the chain's peak
      sqrt(k / N * m) v). It is floored at 1 / (w_a + w_b) (the ends alone) and used only where
      dv_pred is at least ``MASS_FROM_STEP_MIN`` of the arrival speed;
    * arrival speed v0: for a thread slack at the start, its ends' closing speed when its length
      reaches l0 (start-of-step velocity plus the free acceleration of thrust and hooks over the
      gap l0 - L, :func:`_arrival`), since XPBD spreads a snap inside a step over that step
      and the next (the velocity after a step is its average, which includes the time before the
      snap); for a thread taut at the start, dv.

    Then, with omega = sqrt(k / m_e), zeta = c / (2 sqrt(k m_e)) and G from
    :func:`pulse_peak_factor`,

        peak = max(T_avg, T_s + G(zeta) omega m_e v0):

    the arrest pulse riding on the sustained tension, or the step average where that is larger.
    A steady load has no arrest (dv = 0, J = 0) and gives back T_avg; a slowly growing one adds
    only sqrt(k J dv) of its step-to-step change, second order in dt.
    """
    edges = model.edges
    a, b = edges[:, 0], edges[:, 1]
    grid = (state.batch_size, model.n, model.n, 3)

    def ends(q: np.ndarray) -> np.ndarray:
        """q_b - q_a of every thread (B, T, 3), from slices of the node grid (no gather)."""
        return _thread_vectors(q.reshape(grid))

    d = ends(state.x)
    length = np.sqrt(np.einsum("bti,bti->bt", d, d))
    u = d / np.where(length > 0.0, length, 1.0)[..., None]
    rate = np.einsum("bti,bti->bt", ends(state.v), u)
    rate_new = np.einsum("bti,bti->bt", ends(new_state.v), u)
    accel = np.zeros_like(rate)
    if model.hooks.active or np.any(info.thrust):
        acc = _free_acceleration(model, state, np.asarray(info.thrust, dtype=float))
        accel = np.einsum("bti,bti->bt", ends(acc), u)
    gap = model.rest_length - length
    tension = np.asarray(info.tension, dtype=float)
    taut = tension > 0.0
    slack_start = gap > 0.0
    sustained = np.where(slack_start, 0.0, np.minimum(np.asarray(state.tension, float), tension))
    impulse = (tension - sustained) * dt
    dv = np.maximum(rate - rate_new, 0.0)
    v0 = np.where(slack_start, _arrival(gap, rate, accel, dt)[0], dv)
    v0 = np.where(taut, v0, 0.0)
    # The mass is measured against the predicted closing speed (thrust included): J holds the
    # momentum that the thrust gave one end and the thread passed on to the other.
    dv_pred = np.maximum(rate + accel * dt - rate_new, 0.0)
    m_local = 1.0 / (model.inv_mass[a] + model.inv_mass[b])
    measured = (dv_pred >= MASS_FROM_STEP_MIN * v0) & (dv_pred > 0.0)
    m_e = np.where(measured, impulse / np.where(measured, dv_pred, 1.0), 0.0)
    m_e = np.maximum(m_e, m_local)
    k, c = model.stiffness, model.damping
    zeta = c / (2.0 * np.sqrt(k * m_e))
    pulse = pulse_peak_factor(zeta) * np.sqrt(k * m_e) * v0
    return np.maximum(tension, sustained + pulse)


def _relative_inverse_mass(
    model: Model, state: State, info: StepInfo, rot: np.ndarray | None = None
) -> np.ndarray:
    """1 / m_rel of each contact point along its normal [1/kg], (C,): the point's w plus the
    debris' translation and rotation, 1 / M + (r x n) . I^-1 (r x n), in the start-of-step
    attitude (the step turns the debris by far less than a degree; ``rot``, its (B, 3, 3)
    rotation matrices, if the caller has them)."""
    con = info.contacts
    lib = model.debris
    sid = state.shape_id[con.env]
    rot = (quat_to_matrix(state.debris_quat) if rot is None else rot)[con.env]
    rn = _cross(con.r, con.normal)
    i_rn = body_to_world(world_to_body(rn, rot) / lib.inertia[sid], rot)
    return con.w + 1.0 / lib.mass[sid] + np.einsum("ci,ci->c", rn, i_rn)


def contact_pulse_coefficient(
    model: Model, state: State, info: StepInfo, w_rel: np.ndarray | None = None
) -> np.ndarray:
    """P = G(zeta) omega m_rel of each contact point [N s/m], shape (C,): the soft-sphere
    pulse's peak per unit approach speed.

    The reference's contact (eqs. 4-6) is a spring K = m_pt omega_c^2 and a damper
    C = 2 zeta_c m_pt omega_c, with m_pt = 1 / contacts.w the point's own mass, acting between the
    point and the debris: their relative normal motion has the generalised mass
    m_rel = 1 / (w + 1 / M + (r x n) . I^-1 (r x n)) (the debris' translation and rotation about
    its centre of mass, r from it to the point). So omega = omega_c sqrt(m_pt / m_rel) and
    zeta = zeta_c sqrt(m_pt / m_rel); for a debris much heavier than a node, m_rel = m_pt and
    P = G(0.215) omega_c m_pt. The point's force is shared by ``contacts.scale`` (the nodes'
    averaging over their points), as in both integrators; :func:`contact_peak_force` shares a
    strike's pulse among the points touching during it instead (:func:`_share_at_touch`).
    """
    con = info.contacts
    if con.count == 0:
        return np.zeros(0)
    if w_rel is None:
        w_rel = _relative_inverse_mass(model, state, info)
    return con.scale * _contact_pulse(model, con, w_rel)[0]


def _contact_pulse(model: Model, con: Contacts, w_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each contact point's pulse before sharing: G(zeta) omega m_rel [N s/m] and the time from
    the touch to the peak [s], both (C,) (:func:`contact_pulse_coefficient`)."""
    ratio = np.sqrt(w_rel / con.w)  # sqrt(m_pt / m_rel) >= 1
    omega = model.omega_contact * ratio
    zeta = model.zeta_contact * ratio
    g, tau = _pulse(zeta)
    return g * omega / w_rel, tau / omega


def _share_at_touch(con: Contacts, touch: np.ndarray, rise: np.ndarray, nodes: int) -> np.ndarray:
    """The share of a strike's pulse that each contact point carries [-], (C,).

    Why not ``contacts.scale``: that divides each point's force by the number of points on its
    most shared node at the END of the step. In the resolved dynamics (the reference reads the
    count at every 2 us step) a pulse is shared by the points that touch before its peak, and a
    25 ms step ends with points inside the debris that arrive much later: a thread striking a
    face tilted by 2 degrees (node first, its thread points 4-11 ms later) ends the step with
    four points on the node, and its estimate came out 0.50 of the reference's peak at 25 ms,
    0.79 at 5 ms (``physics.bench_peaks`` "thread-tilted"; 0.99 with this share at every step).

    So point p's share is 1 / max over its nodes of the number of points on the node (a node's
    own point once, a thread point at both ends, as ``contacts.scale`` counts) that touch no
    later than p's peak, ``touch_q <= touch_p + rise_p``. When they all touch together (a
    thread landing flat) this is ``contacts.scale``.

    Args:
        con: the step's contact points.
        touch: when each point touches, from the step's start [s], (C,) (:func:`_arrival`).
        rise: time from its touch to its pulse's peak [s], (C,) (:func:`_contact_pulse`).
        nodes: nodes per simulation.

    Comparisons are between times only, per node, so a simulation's shares do not depend on the
    rest of the batch (bit for bit).
    """
    thread = np.flatnonzero(~con.is_node)
    owner = np.concatenate([np.arange(con.count), thread])
    node = np.concatenate([con.env * nodes + con.a, (con.env * nodes + con.b)[thread]])
    t = touch[owner]
    order = np.lexsort((t, node))  # by node, then by time
    node_s, t_s = node[order], t[order]
    limit = (touch + rise)[owner][order]
    # Entries before one in its node's group touch no later (sorted), so they count; those after
    # it count while they touch by its limit (a group holds at most 13 entries).
    start = np.searchsorted(node_s, node_s, side="left")
    end = np.searchsorted(node_s, node_s, side="right")
    count = np.arange(node_s.size) - start + 1
    for k in range(1, int((end - start).max())):
        ahead = np.arange(node_s.size - k)
        count[ahead] += (ahead + k < end[ahead]) & (t_s[ahead + k] <= limit[ahead])
    most = np.ones(con.count)
    np.maximum.at(most, owner[order], count.astype(float))
    return 1.0 / most


def contact_peak_force(model: Model, state: State, info: StepInfo, dt: float) -> np.ndarray:
    """Estimated resolved peak normal force of each contact point over an XPBD step [N], (C,):
    the first of :func:`contact_strike`'s two arrays (its docstring has the estimate)."""
    return contact_strike(model, state, info, dt)[0]


def contact_strike(
    model: Model, state: State, info: StepInfo, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Estimated resolved peak normal force [N] and arrival speed [m/s] of each contact point
    over an XPBD step, both (C,).

    The arrival speed is v0 below: the normal closing speed at the moment the point touches,
    0 for resting contact (at most ``contact.restitution_threshold``). It tells the two kinds
    of contact apart: a strike, whose peak is the soft-sphere pulse, and a point resting on the
    debris, whose peak is its average force (``tests/test_step_independence.py`` compares the
    two steps' pulses over the records with a strike).

    Args:
        model: the static model.
        state: the step's input state.
        info: what the step measured: ``info.contacts`` (the step's C points),
            ``info.contact_force`` [N] (C, 3), the step's average force on each point, and
            ``info.thrust`` [N] (B, 4, 3).
        dt: the step [s].

    The approach speed v0 [m/s] is the point's normal velocity relative to the debris material
    point under it at the start of the step (velocity, angular velocity and lever arm of the
    debris, along the surface normal under the point's start-of-step position), carried to the
    moment of touching by the free acceleration along that normal over the start-of-step gap
    (the point's distance to the surface less the thread radius). Below
    ``contact.restitution_threshold`` it counts as resting contact (no pulse, as in XPBD). Then

        peak = max(F_n,avg - scale (1 + e) m_rel v0 / dt, 0) + s G omega m_rel v0,

    the sustained part of the step's normal impulse (what XPBD's collision, restitution e
    included, does not account for) plus the soft-sphere pulse (:func:`contact_pulse_coefficient`
    before its sharing), with the share s of the points touching before the pulse's peak
    (:func:`_share_at_touch`, where the touch is the moment the gap closes; ``scale`` when all
    the step's points touch together).
    A node pressed on the debris has v0 = 0 and gives back its average normal force. Friction is
    not included: it is at most mu_s times the normal force.
    """
    con = info.contacts
    if con.count == 0:
        return np.zeros(0), np.zeros(0)
    bsz, nn, _ = state.x.shape
    env, nrm, tc = con.env, con.normal, con.t[:, None]
    ia, ib = env * nn + con.a, env * nn + con.b
    vf = state.v.reshape(bsz * nn, 3)
    af = _free_acceleration(model, state, np.asarray(info.thrust, dtype=float)).reshape(-1, 3)
    rot = quat_to_matrix(state.debris_quat)
    omega_w = body_to_world(state.debris_omega, rot)[env]
    # The approach is read in the start-of-step geometry: the point's own lever arm and the
    # surface normal under it at the step's start. The contact's (``con.r``, ``con.normal``) are
    # those of the predicted pose, after the debris has turned by omega dt (9 degrees at
    # 6.28 rad/s and 25 ms): a face sweeping into a resting node has the normal speed
    # r omega sin(alpha) of the angle alpha at the touch, not at the step's end (read there it
    # was 1.25 times the reference's peak at 25 ms, ``physics.bench_peaks`` "spin-face").
    xf = state.x.reshape(bsz * nn, 3)
    r0 = xf[ia] * (1.0 - tc) + xf[ib] * tc - state.debris_pos[env]
    rot_c = rot[env]
    phi0, grad0 = model.debris.query(state.shape_id[env], world_to_body(r0, rot_c))
    nrm0 = body_to_world(grad0, rot_c)
    v_pt = vf[ia] * (1.0 - tc) + vf[ib] * tc
    v_rel = v_pt - state.debris_vel[env] - _cross(omega_w, r0)
    approach = -np.einsum("ci,ci->c", v_rel, nrm0)  # > 0 approaching
    # Debris under hooks only (contact is what the pulse is): its free acceleration.
    a_deb = np.zeros((bsz, 3))
    if model.hooks.active:
        a_deb = model.hooks.acceleration(
            state.debris_pos[:, None], state.debris_vel[:, None], state.t
        )[:, 0]
    a_pt = af[ia] * (1.0 - tc) + af[ib] * tc - a_deb[env]
    closing_accel = -np.einsum("ci,ci->c", a_pt, nrm0)
    # Start-of-step gap: the point's distance to the surface, less the thread radius.
    gap = phi0 - model.kappa
    v0, touch = _arrival(gap, approach, closing_accel, dt)
    v0 = np.where(v0 > model.contact.restitution_threshold, v0, 0.0)
    w_rel = _relative_inverse_mass(model, state, info, rot)
    coef, rise = _contact_pulse(model, con, w_rel)
    # XPBD's collision impulse is shared by contacts.scale (all the step's points); the resolved
    # pulse by the points that touch before its peak.
    collision = con.scale * (1.0 + model.contact.restitution) * v0 / w_rel
    f_n = np.einsum("ci,ci->c", np.asarray(info.contact_force, dtype=float), nrm)
    sustained = np.maximum(f_n - collision / dt, 0.0)
    if not v0.any():  # resting contact only: no pulse to share
        return sustained, v0
    return sustained + _share_at_touch(con, touch, rise, nn) * coef * v0, v0


def contact_peak_force_per_sim(model: Model, state: State, info: StepInfo, dt: float) -> np.ndarray:
    """Largest estimated peak normal force of any contact point of each simulation [N], (B,);
    zero where a simulation has no contact (:func:`contact_peak_force`)."""
    out = np.zeros(state.batch_size)
    peaks = contact_peak_force(model, state, info, dt)
    if peaks.size:
        np.maximum.at(out, info.contacts.env, peaks)
    return out
