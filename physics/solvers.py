"""Two integrators behind one step interface: ``step(model, state, thrust, dt) -> (state, info)``.

``Integrator.REFERENCE`` is explicit symplectic Euler of the paper's equations as written, at the
real thread and contact stiffness: Kelvin-Voigt threads (eq. 1), soft-sphere contact (eqs. 4-6),
regularised Coulomb friction (eq. 8), Newton-Euler debris (eq. 3). It is stable only for
``dt <= model.reference_dt_max()`` (2.07e-6 s for the defaults) and exists to check the other.

``Integrator.XPBD`` is the workhorse: extended position-based dynamics with small steps (Macklin et
al., "XPBD", 2016, and "Small Steps in Physics Simulation", 2019; Mueller et al., "Detailed Rigid
Body Simulation with XPBD", 2020). Why XPBD rather than implicit Euler:

* The threads are stiff strings (k dt^2 = 14 kg at dt = 1e-3 s against 3.6e-4 kg nodes): XPBD
  treats each as a compliant distance constraint with compliance 1/k, unconditionally stable, and
  tension-only by correcting a thread only while it is longer than l0. Implicit Euler needs a
  linear solve per step whose conditioning is poor at this stiffness and mass ratio (10 kg corners
  against 0.36 g nodes); batched CG needs many iterations, a direct banded solve costs O(N n^2).
* One Gauss-Seidel sweep costs four vectorised slice operations on the grid (even and odd threads
  of each direction share no node), with no gather or scatter: linear in the node count.
* Contact with restitution and Coulomb friction at large steps is what MuJoCo's soft contact lost
  at 1 ms; XPBD's velocity pass sets the normal relative velocity to -e times its value before the
  step, so the paper's restitution 0.5 holds at any step, and static friction is enforced at the
  position level.

One step of size dt is one XPBD substep with one iteration ("small steps"): predict, one contact
pass (Jacobi over contacts, averaged per node, see ``physics.contact``), the long-range edge
constraints between the actuators, four thread sweeps, update velocities, one velocity pass
(restitution, dynamic friction).

What it leaves: each step rebuilds the thread tensions from zero, so a light node (0.27 g) carries
a tension T only by stretching its threads by about T dt^2 / m: 5.7e-3 strain at 0.03 N in the
passive paper-a run at 1 ms, falling with dt (warm-starting the tensions from the last step would
remove it, but with one sweep it winds up and diverges; tried). Loads between actuators go
through the edge constraints instead and leave 5e-5 at 14 N. Its error is first order in dt and
it converges to the reference as dt shrinks (``tests/test_convergence.py``). The thread damping of
eq. 1 enters XPBD as gamma = c / (k dt), below 0.4 % at dt >= 1e-3 s against a constraint that the
step already makes rigid (the axial mode the damping acts on is far above 1/dt and not resolved),
so it is omitted there; the reference integrates it.

The debris rotates torque-free with the splitting of ``physics.rigid.free_rotate`` in both; contact
torques are applied as impulses (reference: a kick before the free flight; XPBD: the positional
correction and the velocity pass).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from physics.contact import Contacts, body_to_world, detect, world_to_body
from physics.model import Model, State
from physics.rigid import free_rotate, quat_to_matrix, rotate_quat_world

__all__ = ["Integrator", "StepInfo", "clip_thrust", "step"]


class Integrator(enum.Enum):
    """Choice of integrator."""

    REFERENCE = "reference"
    """Explicit symplectic Euler at the real stiffness (dt below 2.07e-6 s for the defaults)."""
    XPBD = "xpbd"
    """Small-step XPBD, stable at the real stiffness for dt of 1e-3 s and more."""


@dataclass
class StepInfo:
    """What a step measured, batch first."""

    tension: np.ndarray
    """Thread tensions [N], shape (B, T), in ``model.edges`` order."""
    contacts: Contacts
    """The active contact points of the step."""
    contact_force: np.ndarray
    """Force of the debris on each contact point (normal + friction) [N], shape (C, 3)."""
    debris_force: np.ndarray
    """Total contact force on the debris [N], shape (B, 3)."""
    debris_torque: np.ndarray
    """Total contact torque on the debris about its centre of mass, world frame [N m], (B, 3)."""
    thrust: np.ndarray
    """The thrust applied after clipping [N], shape (B, 4, 3)."""
    finite: np.ndarray
    """Whether the new state is finite, shape (B,), bool."""


def clip_thrust(model: Model, thrust: np.ndarray, batch: int) -> np.ndarray:
    """Validate and clip actuator thrust (B, 4, 3) [N] to +-F_max per axis (eq. 16)."""
    f = np.asarray(thrust, dtype=float)
    if f.shape != (batch, 4, 3):
        raise ValueError(f"thrust: expected shape ({batch}, 4, 3) [N], got {f.shape}")
    if not np.isfinite(f).all():
        raise ValueError("thrust: must be finite (no NaN or inf)")
    fmax = model.net.max_thrust
    return np.clip(f, -fmax, fmax)


def step(
    model: Model,
    state: State,
    thrust: np.ndarray | None,
    dt: float,
    *,
    integrator: Integrator = Integrator.XPBD,
    iterations: int = 1,
) -> tuple[State, StepInfo]:
    """Advance B simulations by dt [s]; the input state is not modified.

    Args:
        model: static model.
        state: state at time t.
        thrust: actuator thrust [N], shape (B, 4, 3), clipped at +-F_max per axis; None for zero.
        dt: step [s].
        integrator: which integrator.
        iterations: XPBD only: Gauss-Seidel passes over the threads per step. More passes cost
            about 40 us each at B = 1 and reduce the residual strain slowly (1 -> 8 passes:
            6e-3 -> 1.9e-3 on paper-a); a smaller dt reduces it faster.

    Returns:
        The state at t + dt and what the step measured. A simulation whose state went non-finite
        is flagged in ``info.finite``; its numbers are not to be trusted from then on.
    """
    bsz = state.batch_size
    if not (isinstance(dt, int | float | np.floating) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: must be a finite step > 0 s, got {dt!r}")
    f = np.zeros((bsz, 4, 3)) if thrust is None else clip_thrust(model, thrust, bsz)
    if integrator is Integrator.XPBD:
        if not isinstance(iterations, int | np.integer) or iterations < 1:
            raise ValueError(f"iterations: must be an integer >= 1, got {iterations!r}")
        return _xpbd_step(model, state, f, float(dt), int(iterations))
    if integrator is Integrator.REFERENCE:
        dt_max = model.reference_dt_max()
        if dt > dt_max:
            raise ValueError(
                f"dt: the reference integrator is stable only for 0 < dt <= {dt_max:.3e} s "
                f"(explicit limit of the real thread and contact stiffness), got {dt:.3e} s"
            )
        return _reference_step(model, state, f, float(dt))
    raise ValueError(
        f"integrator: must be one of {[i.value for i in Integrator]}, got {integrator!r}"
    )


_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (M, 3) arrays (np.cross carries a large fixed overhead)."""
    return a[:, _NEXT] * b[:, _PREV] - a[:, _PREV] * b[:, _NEXT]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (M, 3) arrays."""
    return np.einsum("mi,mi->m", a, b)


def _inv_inertia_world(u: np.ndarray, rot: np.ndarray, inv_inertia: np.ndarray) -> np.ndarray:
    """I_world^-1 u = R diag(1/I) R^T u for rows u (M, 3), rot (M, 3, 3), inv_inertia (M, 3)."""
    return body_to_world(world_to_body(u, rot) * inv_inertia, rot)


def _external_acceleration(model: Model, state: State) -> tuple[np.ndarray, np.ndarray] | None:
    hooks = model.hooks
    if not hooks.active:
        return None
    a_nodes = hooks.acceleration(state.x, state.v, state.t)
    a_debris = hooks.acceleration(state.debris_pos[:, None], state.debris_vel[:, None], state.t)
    return a_nodes, a_debris[:, 0]


def _solve_edges(model: Model, x: np.ndarray, x_start: np.ndarray, dt: float) -> np.ndarray:
    """Long-range constraints between actuators joined by a boundary edge (in place on x).

    Why: the threads alone cannot carry a load between two 10 kg actuators through the 14 light
    nodes (0.27 g) of the edge between them within a step. A Gauss-Seidel sweep moves the light
    nodes and hardly the actuators, so the load takes O(n^2) sweeps to cross, and under thrust
    the net stretches like a soft spring of stiffness m_node / dt^2 per thread (20 N on the
    corners opened a 3600 cm^2 net to 4500 cm^2). An edge of inextensible threads implies
    |x_a - x_b| <= (n - 1) l0 between its actuators: that inequality is enforced directly, with
    the compliance of the (n - 1) threads in series, (n - 1) / k. It is inactive unless the edge
    is pulled straight, exact when it is, and long-range attachments of this kind (Kim et al.,
    "Long Range Attachments", 2012) are the usual remedy for inextensible cloth. Its tension
    is carried by the edge threads and is added to theirs.

    Returns:
        Tension of each edge [N], shape (B, 4), in ``model.edge_pairs`` order.
    """
    act = model.actuators
    rest = (model.n - 1) * model.rest_length
    alpha = (model.n - 1) / (model.stiffness * dt * dt)
    w = model.inv_mass[act]
    out = np.zeros((x.shape[0], 4))
    for colour in (slice(0, 2), slice(2, 4)):
        ia = act[model.edge_pairs[colour, 0]]
        ib = act[model.edge_pairs[colour, 1]]
        wsum = w[model.edge_pairs[colour, 0]] + w[model.edge_pairs[colour, 1]]
        d0 = x_start[:, ib] - x_start[:, ia]
        u0 = d0 / np.sqrt(np.einsum("...i,...i->...", d0, d0))[..., None]
        d = x[:, ib] - x[:, ia]
        length = np.sqrt(np.einsum("...i,...i->...", d, d))
        cos = np.maximum(np.einsum("...i,...i->...", d, u0) / length, 0.5)
        dlam = np.maximum(length - rest, 0.0) / (wsum * cos + alpha)
        corr = u0 * dlam[..., None]
        x[:, ia] += model.inv_mass[ia][None, :, None] * corr
        x[:, ib] -= model.inv_mass[ib][None, :, None] * corr
        out[:, colour] = dlam / (dt * dt)
    return out


def _solve_threads(
    model: Model, x: np.ndarray, x_start: np.ndarray, dt: float, iterations: int = 1
) -> np.ndarray:
    """Project the threads (in place on x); returns their tensions lambda / dt^2 [N] (B, T).

    Four Gauss-Seidel sweeps: even and odd horizontal threads, even and odd vertical threads.
    Threads of one sweep share no node, so each sweep is one vectorised slice update, with no
    gather or scatter. Tension-only: a thread is corrected only while it is longer than l0.

    Corrections act along each thread's direction at the start of the step (SHAKE, Ryckaert et
    al. 1977), with the Newton denominator of the current direction: a force along the segment
    between the old positions has no moment about the old positions, which makes the free net
    conserve angular momentum exactly (to round-off), not only linear momentum.

    No warm start from the last step's tensions: with light nodes between 10 kg actuators a
    warm-started single sweep acts as an integrator on the chain's tension and winds up (it was
    tried: round-off grew to 1 N in 0.3 s of free flight).
    """
    bsz = x.shape[0]
    n = model.n
    grid = x.reshape(bsz, n, n, 3)
    g0 = x_start.reshape(bsz, n, n, 3)
    wg = model.w_grid
    l0 = model.rest_length
    h2 = dt * dt
    alpha = 1.0 / (model.stiffness * h2)
    d0h = g0[:, :, 1:] - g0[:, :, :-1]
    d0v = g0[:, 1:] - g0[:, :-1]
    u0h = d0h / np.sqrt(np.einsum("...i,...i->...", d0h, d0h))[..., None]
    u0v = d0v / np.sqrt(np.einsum("...i,...i->...", d0v, d0v))[..., None]
    lam_h = np.zeros((bsz, n, n - 1))
    lam_v = np.zeros((bsz, n - 1, n))
    sweeps = (
        (lam_h, u0h, model.w_h + alpha, (slice(None), slice(None))),
        (lam_v, u0v, model.w_v + alpha, (slice(None),)),
    )
    for lam_all, u0_all, denom_all, lead in sweeps * iterations:
        for first in (0, 1):
            sl_a = (*lead, slice(first, n - 1, 2))
            sl_b = (*lead, slice(first + 1, n, 2))
            a = grid[sl_a]
            b = grid[sl_b]
            u0 = u0_all[sl_a]
            d = b - a
            length = np.sqrt(np.einsum("...i,...i->...", d, d))
            # The exact Newton step along u0 would divide by (w_a + w_b) u.u0; a thread turns
            # by milliradians in a step, so u.u0 = 1 - O(1e-6) and is left out (three calls).
            dlam = np.maximum(length - l0, 0.0) / denom_all[sl_a[1:]]
            corr = u0 * dlam[..., None]
            a += wg[sl_a[1:]] * corr
            b -= wg[sl_b[1:]] * corr
            lam_all[sl_a] += dlam
    return np.concatenate([lam_h.reshape(bsz, -1), lam_v.reshape(bsz, -1)], axis=1) / h2


def _xpbd_step(
    model: Model, state: State, thrust: np.ndarray, dt: float, iterations: int
) -> tuple[State, StepInfo]:
    bsz = state.batch_size
    act = model.actuators
    lib = model.debris
    sid = state.shape_id
    inv_m_deb = 1.0 / lib.mass[sid]  # (B,)
    inertia = lib.inertia[sid]  # (B, 3)
    inv_inertia = 1.0 / inertia

    # Predict.
    v = state.v.copy()
    v[:, act] += (dt * model.inv_mass[act])[None, :, None] * thrust
    dvel = state.debris_vel.copy()
    ext = _external_acceleration(model, state)
    if ext is not None:
        v += dt * ext[0]
        dvel += dt * ext[1]
    x = state.x + dt * v
    dpos = state.debris_pos + dt * dvel
    quat, omega_b = free_rotate(state.debris_quat, state.debris_omega, inertia, dt)

    def solve_net() -> np.ndarray:
        """Edges, then threads, in place on x: their tensions [N] (B, T)."""
        edge_tension = _solve_edges(model, x, state.x, dt)
        tension = _solve_threads(model, x, state.x, dt, iterations)
        tension[:, model.edge_threads.ravel()] += np.repeat(edge_tension, model.n - 1, axis=1)
        return tension

    # Contacts before the net: a thread (k = 1.4e7 N/m) is stiffer than the soft-sphere contact
    # (K = m omega_c^2, 7e5 N/m for a node), so the threads are projected last. The other order
    # let each contact correction stretch the threads it had just satisfied: on paper-d it left
    # twice the strain (3.2e-2 against 1.6e-2) and twice the penetration (0.49 against 0.27 mm).
    rot = quat_to_matrix(quat)
    con = detect(model, x, dpos, rot, sid)
    debris_force = np.zeros((bsz, 3))
    debris_torque = np.zeros((bsz, 3))
    if con.count:
        v, dpos, dvel, quat, omega_b, contact_force, tension = _xpbd_contacts(
            model,
            state,
            con,
            x,
            dpos,
            dvel,
            quat,
            rot,
            omega_b,
            inv_m_deb,
            inv_inertia,
            dt,
            debris_force,
            debris_torque,
            solve_net,
        )
    else:
        tension = solve_net()
        contact_force = np.zeros((0, 3))
        v = (x - state.x) / dt
    out = State(
        x=x,
        v=v,
        debris_pos=dpos,
        debris_vel=dvel,
        debris_quat=quat,
        debris_omega=omega_b,
        shape_id=state.shape_id,
        t=state.t + dt,
    )
    info = StepInfo(
        tension=tension,
        contacts=con,
        contact_force=contact_force,
        debris_force=debris_force,
        debris_torque=debris_torque,
        thrust=thrust,
        finite=out.finite(),
    )
    return out, info


def _xpbd_contacts(
    model: Model,
    state: State,
    con: Contacts,
    x: np.ndarray,
    dpos: np.ndarray,
    dvel: np.ndarray,
    quat: np.ndarray,
    rot: np.ndarray,
    omega_b: np.ndarray,
    inv_m_deb: np.ndarray,
    inv_inertia: np.ndarray,
    dt: float,
    debris_force: np.ndarray,
    debris_torque: np.ndarray,
    solve_net: Callable[[], np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The contact passes of an XPBD step (Mueller et al. 2020, sections 3.5 and 3.6).

    Position pass: each contact point is pushed out along the debris normal (compliance of the
    soft-sphere stiffness, eq. 5) and, where that takes less than mu_s times the normal
    multiplier, its tangential slip over the step is undone (static friction). Velocities follow
    from positions. Velocity pass: the relative normal velocity is set to -e times its value
    before the step (restitution; zero for approach speeds below the threshold), and dynamic
    friction removes tangential relative velocity up to mu_d |f_n| dt. The debris takes every
    impulse with the opposite sign. Nodes move in place in ``x``; ``debris_force`` and
    ``debris_torque`` accumulate in place.

    ``solve_net`` projects the net (edges and threads) between the two passes and returns the
    tensions.

    Returns:
        v, dpos, dvel, quat, omega_b after the contacts, the force on each contact point [N]
        (C, 3), and the thread tensions [N] (B, T).
    """
    bsz, nn, _ = x.shape
    cp = model.contact
    env, nrm, r = con.env, con.normal, con.r
    rot_c = rot[env]
    inv_i_c = inv_inertia[env]
    inv_md_c = inv_m_deb[env]
    ia, ib = env * nn + con.a, env * nn + con.b
    tc = con.t[:, None]
    inner = ~con.is_node
    # Per-point weights that hand a point's impulse to its end nodes.
    w_to_a = (1.0 - tc) * model.inv_mass[con.a][:, None]
    w_to_b = (tc * model.inv_mass[con.b][:, None])[inner]
    ib_in = ib[inner]

    def gen_mass(d: np.ndarray) -> np.ndarray:
        """Point plus debris inverse mass along unit directions d (C, 3) [1/kg]."""
        rd = _cross(r, d)
        return con.w + inv_md_c + _dot(rd, _inv_inertia_world(rd, rot_c, inv_i_c))

    def apply(flat: np.ndarray, imp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Impulse on each point (C, 3) to its nodes; its sum and moment per simulation."""
        np.add.at(flat, ia, w_to_a * imp)
        np.add.at(flat, ib_in, w_to_b * imp[inner])
        total = np.zeros((bsz, 3))
        moment = np.zeros((bsz, 3))
        np.add.at(total, env, imp)
        np.add.at(moment, env, _cross(r, imp))
        return total, moment

    # Start-of-step kinematics of each point and of the debris material point under it.
    xf0 = state.x.reshape(bsz * nn, 3)
    vf0 = state.v.reshape(bsz * nn, 3)
    rot0 = quat_to_matrix(state.debris_quat)
    rot0_c = rot0[env]
    omega_w0 = body_to_world(state.debris_omega, rot0)
    v_pt0 = vf0[ia] * (1.0 - tc) + vf0[ib] * tc
    vn0 = _dot(v_pt0 - state.debris_vel[env] - _cross(omega_w0[env], r), nrm)

    # Position pass: normal constraint with compliance w / (omega_c dt)^2 (K = m omega_c^2).
    w_n = gen_mass(nrm)
    dlam_n = con.scale * con.depth / (w_n + con.w / (model.omega_contact * dt) ** 2)
    p0 = xf0[ia] * (1.0 - tc) + xf0[ib] * tc
    anchor_move = (
        (dpos[env] - state.debris_pos[env])
        + body_to_world(con.p_body, rot_c)
        - body_to_world(con.p_body, rot0_c)
    )
    slip = (con.p - p0) - anchor_move
    slip -= _dot(slip, nrm)[:, None] * nrm
    slip_len = np.sqrt(_dot(slip, slip))
    tang = slip / np.where(slip_len > 0.0, slip_len, 1.0)[:, None]
    dlam_t = con.scale * slip_len / gen_mass(tang)
    dlam_t = np.where(dlam_t < cp.mu_static * dlam_n, dlam_t, 0.0)
    imp = dlam_n[:, None] * nrm - dlam_t[:, None] * tang
    total, moment = apply(x.reshape(bsz * nn, 3), imp)
    # The debris takes the opposite impulse: its velocity is the free-flight prediction plus
    # the correction over the step.
    dpos = dpos - total * inv_m_deb[:, None]
    dvel = dvel - total * (inv_m_deb / dt)[:, None]
    dtheta = -_inv_inertia_world(moment, rot, inv_inertia)
    # Only where there was contact: renormalising an untouched attitude would change its last
    # bit, and a simulation must not depend on what else is in the batch.
    touched = np.bincount(env, minlength=bsz) > 0
    quat = np.where(touched[:, None], rotate_quat_world(quat, dtheta), quat)
    omega_b = omega_b + world_to_body(dtheta / dt, rot)
    inv_dt2 = 1.0 / (dt * dt)
    force = imp * inv_dt2
    debris_force -= total * inv_dt2
    debris_torque -= moment * inv_dt2
    tension = solve_net()  # the net's projection sits between the two contact passes
    v = (x - state.x) / dt

    # Velocity pass: restitution and dynamic friction (the attitude change of the position pass
    # is far below a degree, so the predicted frame is kept for the lever arms).
    vf = v.reshape(bsz * nn, 3)
    omega_w = body_to_world(omega_b, rot)
    v_rel = vf[ia] * (1.0 - tc) + vf[ib] * tc - dvel[env] - _cross(omega_w[env], r)
    vn = _dot(v_rel, nrm)
    target = np.where(vn0 < -cp.restitution_threshold, -cp.restitution * vn0, 0.0)
    jn = con.scale * (target - vn) / w_n
    vt = v_rel - vn[:, None] * nrm
    vt_len = np.sqrt(_dot(vt, vt))
    tang = vt / np.where(vt_len > 0.0, vt_len, 1.0)[:, None]
    fn = np.maximum(dlam_n * inv_dt2, 0.0)
    jt = np.minimum(cp.mu_dynamic * fn * dt, con.scale * vt_len / gen_mass(tang))
    imp = jn[:, None] * nrm - jt[:, None] * tang
    total, moment = apply(vf, imp)
    dvel -= total * inv_m_deb[:, None]
    omega_b -= world_to_body(_inv_inertia_world(moment, rot, inv_inertia), rot)
    # The velocity pass's impulses act over the step: reported as forces, with the same sign.
    force += imp / dt
    debris_force -= total / dt
    debris_torque -= moment / dt
    return v, dpos, dvel, quat, omega_b, force, tension


def _reference_step(
    model: Model, state: State, thrust: np.ndarray, dt: float
) -> tuple[State, StepInfo]:
    bsz = state.batch_size
    n = model.n
    nn = n * n
    lib = model.debris
    sid = state.shape_id
    k, c, l0 = model.stiffness, model.damping, model.rest_length
    force = np.zeros((bsz, nn, 3))

    # Threads, eq. 1: tension-only Kelvin-Voigt, damping on the relative velocity along the thread.
    # (The extracted text writes the norm of the relative velocity; projecting it is the standard
    # form, and it vanishes for rigid motion.) A string cannot push: the total is clamped at 0.
    xg = state.x.reshape(bsz, n, n, 3)
    vg = state.v.reshape(bsz, n, n, 3)
    fg = force.reshape(bsz, n, n, 3)
    tensions = []
    for sl_a, sl_b in (
        ((slice(None), slice(None), slice(0, n - 1)), (slice(None), slice(None), slice(1, n))),
        ((slice(None), slice(0, n - 1)), (slice(None), slice(1, n))),
    ):
        d = xg[sl_b] - xg[sl_a]
        length = np.sqrt(np.einsum("...i,...i->...", d, d))
        u = d / length[..., None]
        rate = np.einsum("...i,...i->...", vg[sl_b] - vg[sl_a], u)
        ten = np.where(length > l0, np.maximum(k * (length - l0) + c * rate, 0.0), 0.0)
        fu = u * ten[..., None]
        fg[sl_a] += fu
        fg[sl_b] -= fu
        tensions.append(ten.reshape(bsz, -1))
    tension = np.concatenate(tensions, axis=1)
    force[:, model.actuators] += thrust
    ext = _external_acceleration(model, state)
    if ext is not None:
        force += model.mass[None, :, None] * ext[0]

    rot = quat_to_matrix(state.debris_quat)
    con = detect(model, state.x, state.debris_pos, rot, sid)
    debris_force = np.zeros((bsz, 3))
    debris_torque = np.zeros((bsz, 3))
    if con.count:
        env, nrm, r = con.env, con.normal, con.r
        ia, ib = env * nn + con.a, env * nn + con.b
        tc = con.t[:, None]
        vf = state.v.reshape(bsz * nn, 3)
        v_pt = vf[ia] * (1.0 - tc) + vf[ib] * tc
        omega_w = body_to_world(state.debris_omega, rot)
        v_rel = v_pt - state.debris_vel[env] - _cross(omega_w[env], r)
        vn = _dot(v_rel, nrm)
        # Soft sphere, eqs. 4-6, with the point's effective mass: K = m omega^2, C = 2 zeta m omega.
        m_pt = 1.0 / con.w
        om = model.omega_contact
        fn = con.scale * m_pt * (om * om * con.depth - 2.0 * model.zeta_contact * om * vn)
        # Coulomb friction, eq. 8, regularised: below the slip speed eps the static force grows
        # linearly with the slip rate up to mu_s |F_N| (eq. 8 as printed is discontinuous at zero
        # slip and chatters in an explicit integrator); above it, mu_d |F_N| against the slip.
        vt = v_rel - vn[:, None] * nrm
        vt_len = np.sqrt(_dot(vt, vt))
        cp = model.contact
        eps = cp.slip_speed
        mag = np.where(
            vt_len <= eps,
            cp.mu_static * np.abs(fn) / eps,
            cp.mu_dynamic * np.abs(fn) / np.maximum(vt_len, eps),
        )
        contact_force = fn[:, None] * nrm - mag[:, None] * vt
        ff = force.reshape(bsz * nn, 3)
        np.add.at(ff, ia, (1.0 - tc) * contact_force)
        node = con.is_node
        np.add.at(ff, ib[~node], (tc * contact_force)[~node])
        np.add.at(debris_force, env, -contact_force)
        np.add.at(debris_torque, env, -_cross(r, contact_force))
    else:
        contact_force = np.zeros((0, 3))
    if ext is not None:
        debris_force_total = debris_force + lib.mass[sid][:, None] * ext[1]
    else:
        debris_force_total = debris_force

    v = state.v + dt * force * model.inv_mass[None, :, None]
    x = state.x + dt * v
    dvel = state.debris_vel + dt * debris_force_total / lib.mass[sid][:, None]
    dpos = state.debris_pos + dt * dvel
    inertia = lib.inertia[sid]
    omega_kick = state.debris_omega + dt * world_to_body(debris_torque, rot) / inertia
    quat, omega_b = free_rotate(state.debris_quat, omega_kick, inertia, dt)
    out = replace(
        state,
        x=x,
        v=v,
        debris_pos=dpos,
        debris_vel=dvel,
        debris_quat=quat,
        debris_omega=omega_b,
        t=state.t + dt,
    )
    info = StepInfo(
        tension=tension,
        contacts=con,
        contact_force=contact_force,
        debris_force=debris_force,
        debris_torque=debris_torque,
        thrust=thrust,
        finite=out.finite(),
    )
    return out, info
