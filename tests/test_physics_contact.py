"""Contact between the net and the debris: restitution, friction, tunnelling, piercing."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from physics_helpers import four_node_model, state_for

from physics import (
    CONTACT_ITERATIONS,
    DEFAULT_DT,
    ContactParams,
    Integrator,
    box_debris,
    build_model,
    debris_from_mesh,
    detect,
    step,
)
from physics.rigid import quat_to_matrix

KAPPA = 1e-3  # thread radius [m]
TOP = 0.1  # top face of the default 20 cm test box [m]


def _node_above_face(model, *, gap: float, vz: float = 0.0, vx: float = 0.0):
    """Node 0 just above the box's top face; the others higher, their threads slack and away."""
    x = np.array(
        [
            [0.0, 0.0, TOP + KAPPA + gap],
            # Above the middle of node 0's path (x in [0, 3.5 cm]): threads stay slack.
            [0.018, 0.0, TOP + 0.03],
            [0.018, 0.01, TOP + 0.03],
            [0.028, 0.01, TOP + 0.03],
        ]
    )
    v = np.zeros((4, 3))
    v[0] = [vx, 0.0, vz]
    return state_for(model, x, v, debris_pos=np.zeros(3))


def _relative_vz(state):
    return state.v[0, 0, 2] - state.debris_vel[0, 2]


@pytest.mark.parametrize("integrator", [Integrator.XPBD, Integrator.REFERENCE])
def test_node_rebounds_from_a_face_with_restitution_one_half(integrator):
    model = four_node_model(node_mass=1e-3)
    v_in = -0.1
    if integrator is Integrator.XPBD:
        dt, gap, n = 1e-3, 0.05e-3, 5
    else:
        dt, gap, n = 1e-7, 1e-6, 1500
    state = _node_above_face(model, gap=gap, vz=v_in)
    touched = False
    for _ in range(n):
        state, info = step(model, state, None, dt, integrator=integrator)
        touched |= info.contacts.count > 0
    assert touched and info.contacts.count == 0, "the node must have hit and left the face"
    e = -_relative_vz(state) / v_in
    if integrator is Integrator.XPBD:
        # The velocity pass sets the relative normal speed to -e times its value before the
        # step: exact but for round-off.
        assert e == pytest.approx(0.5, rel=1e-9)
    else:
        # Eq. 6 makes the linear spring-dashpot's restitution exactly 0.5 in continuous time
        # (contact while the depth is positive). Explicit steps detect entry and exit within
        # one step, each worth at most dt * a_max / v_in = (1 + 2 zeta) omega_c dt of e.
        tol = (1 + 2 * model.zeta_contact) * model.omega_contact * dt
        assert e == pytest.approx(0.5, abs=tol)


def _press(model, integrator, dt, n, *, tangential: float, normal: float, vx: float = 0.0):
    state = _node_above_face(model, gap=0.0, vx=vx)
    thrust = np.zeros((1, 4, 3))
    thrust[0, 0] = [tangential, 0.0, -normal]
    xs, vs = [], []
    for _ in range(n):
        state, _ = step(model, state, thrust, dt, integrator=integrator)
        # Slip relative to the debris, which the friction drags along (and turns) too.
        rel = state.x[0, 0] - state.debris_pos[0]
        rot = quat_to_matrix(state.debris_quat[0])
        omega_w = rot @ state.debris_omega[0]
        xs.append((rot.T @ rel)[0])
        vs.append((state.v[0, 0] - state.debris_vel[0] - np.cross(omega_w, rel))[0])
    return np.array(xs), np.array(vs)


FRICTION = dict(mu_static=1.0, mu_dynamic=0.8)
# A box so heavy that it does not move: the friction law alone is under test. (With a 100 kg box
# the friction drags and turns the box, and a single Jacobi pass leaves a slip of the box's share
# of the correction, w_box / w_node ~ 1e-2 of the step's slip.)
ANVIL = box_debris((0.2, 0.2, 0.2), mass=1e6)


# XPBD runs 100 steps of 1 ms: short enough that a sliding node stays on the 20 cm face (7 m/s^2
# for 0.1 s: 3.5 cm).
# The reference runs a few ms by default (n_short steps of 2 us, chosen per test below) and 50 ms
# in the slow set. The slowest transients are the static creep (time constant m eps / (mu_s N) =
# 1e-4 s) and the normal force's ringing (exp(-zeta omega_c t), 1 / (zeta omega_c) = 9e-5 s for
# omega_c = 5e4 rad/s). Where a window depends on n, the short run still starts it at least 13 of
# those time constants in (noted at each test); the decelerating node's fit window is set by
# t_stop alone, in either run.
def _cases(n_short: int) -> list:
    return [
        (Integrator.XPBD, 1e-3, 100),
        (Integrator.REFERENCE, 2e-6, n_short),
        pytest.param(Integrator.REFERENCE, 2e-6, 25000, marks=pytest.mark.slow),
    ]


# 5 ms: the second half, which the reference's bounds read, starts 25 time constants in.
@pytest.mark.parametrize(("integrator", "dt", "n"), _cases(2500))
def test_static_friction_holds_below_mu_s_times_the_load(integrator, dt, n):
    m, load = 1.0, 10.0
    model = four_node_model(node_mass=m, debris=ANVIL, **FRICTION)
    xs, vs = _press(model, integrator, dt, n, tangential=0.5 * 1.0 * load, normal=load)
    if integrator is Integrator.XPBD:
        # Position-level static friction removes the slip of each step but for the anvil's
        # share of the correction, w_box / w_node (2.5e-6 here), which accumulates as velocity:
        # at most n^2 w_box / w_node F_t dt^2 / m after n steps (free sliding: 0.1 m).
        w_box = 1 / 1e6 + 0.1**2 / (1e6 * 0.08 / 12)
        assert np.abs(xs - xs[0]).max() < n**2 * w_box * 5.0 * dt**2
    else:
        # Eq. 8 regularised: below the slip speed eps the friction is linear in the slip rate,
        # so the node creeps at F_t eps / (mu_s N) = eps / 2 and never faster than eps. That
        # creep is the fixed point of the explicit step (exact, not an approximation of it); it is
        # reached with time constant m eps / (mu_s N) = 1e-4 s and the normal force's ringing
        # decays as exp(-zeta omega_c t), both long gone in the second half of the run.
        eps = model.contact.slip_speed
        assert np.abs(vs[n // 2 :]).max() <= eps
        assert np.mean(vs[n // 2 :]) == pytest.approx(0.5 * eps, rel=1e-4)


# 5 ms, as above: the second half starts 25 creep time constants in.
def test_the_reference_holds_a_light_node_pressed_hard_at_its_creep():
    """Eq. 8's regularised static branch is a damper c = mu_s |F_N| / eps on the slip. For a
    0.3 g node pressed with 1 N, c w dt = 6.7 at 2e-6 s: explicit Euler (stable below 2) made it
    chatter at up to 9 eps, a mean slip of 2.7 eps (paper-d's first wrap presses thread points
    with up to 6 N, c w dt = 14-17). Taken implicitly it creeps at the regularised law's fixed
    point, F_t eps / (mu_s N) = eps / 2, as the 1 kg node of the test above does."""
    m, load, dt, n = 3e-4, 1.0, 2e-6, 2500
    model = four_node_model(node_mass=m, debris=ANVIL, **FRICTION)
    # Explicit Euler on the static damper would be unstable here: c w dt > 2.
    assert FRICTION["mu_static"] * load / model.contact.slip_speed * dt / m > 2.0
    _, vs = _press(model, Integrator.REFERENCE, dt, n, tangential=0.5 * load, normal=load)
    eps = model.contact.slip_speed
    assert np.abs(vs[n // 2 :]).max() <= eps
    assert np.mean(vs[n // 2 :]) == pytest.approx(0.5 * eps, rel=1e-4)


# 5 ms: the fit starts at n / 4 = 1.25 ms, 13 ringing time constants in (the force is N to 2e-6).
@pytest.mark.parametrize(("integrator", "dt", "n"), _cases(2500))
def test_sliding_friction_is_mu_d_times_the_load(integrator, dt, n):
    m, load, push = 1.0, 10.0, 15.0
    model = four_node_model(node_mass=m, debris=ANVIL, **FRICTION)
    _, vs = _press(model, integrator, dt, n, tangential=push, normal=load)
    t = dt * np.arange(1, n + 1)
    late = slice(n // 4, None)
    accel = np.polyfit(t[late], vs[late], 1)[0]
    # Above mu_s N the node slides and Coulomb friction mu_d N opposes it. The reference's
    # normal force rings at omega_c with damping ratio 0.215 for ~1e-4 s, then is N to 1e-6.
    assert accel == pytest.approx((push - 0.8 * load) / m, rel=1e-4)


# 10 ms: the windows are set by t_stop = 6.25 ms, not by n; the stopped one (t > 1.2 t_stop =
# 7.5 ms) needs n dt > 7.5 ms and gets 2.5 ms, 25 creep time constants.
@pytest.mark.parametrize(("integrator", "dt", "n"), _cases(5000))
def test_a_sliding_node_decelerates_at_mu_d_load_over_m_and_stops(integrator, dt, n):
    m, load, v0 = 1.0, 10.0, 0.05
    model = four_node_model(node_mass=m, debris=ANVIL, **FRICTION)
    _, vs = _press(model, integrator, dt, n, tangential=0.0, normal=load, vx=v0)
    t = dt * np.arange(1, n + 1)
    decel = 0.8 * load / m
    t_stop = v0 / decel
    moving = (t > 0.1 * t_stop) & (t < 0.8 * t_stop)
    slope = np.polyfit(t[moving], vs[moving], 1)[0]
    assert slope == pytest.approx(-decel, rel=1e-3)
    # Stopped: static friction holds it (the reference within its slip speed).
    assert np.abs(vs[t > 1.2 * t_stop]).max() <= model.contact.slip_speed


@pytest.mark.parametrize(
    ("dt", "speed", "thickness"),
    [
        pytest.param(1e-3, 1.0, 0.004, id="1ms-1m/s-4mm"),
        pytest.param(DEFAULT_DT, 0.2, 0.012, id="default-0.2m/s-12mm"),
    ],
)
def test_a_fast_node_does_not_tunnel_through_a_thin_plate(dt, speed, thickness):
    """The SDF's depth (not just its sign) sends a node back out of the side it entered while
    its step into the plate, speed x dt, stays below half the thickness: at 1 ms a node at 1 m/s
    moves 1 mm a step (a 4 mm plate); at the default 25 ms a node at 0.2 m/s (the tip speed of
    the 6.28 rad/s debris is 0.4 m/s, the net's nodes move slower) moves 5 mm (a 12 mm plate).
    Thinner parts at the default step need a smaller step."""
    plate = box_debris((0.06, 0.06, thickness), mass=100.0, sdf_spacing=0.001)
    model = four_node_model(node_mass=3.6e-4, debris=plate)
    top = thickness / 2
    x = np.array(
        [[0.0, 0.0, top + KAPPA + 0.5e-3], [0.01, 0, 0.03], [0, 0.01, 0.03], [0.01, 0.01, 0.03]]
    )
    v = np.zeros((4, 3))
    v[0, 2] = -speed
    state = state_for(model, x, v, debris_pos=np.zeros(3))
    for _ in range(round(0.02 / 1e-3) if dt < 0.01 else 4):
        state, _ = step(model, state, None, dt)
        assert state.x[0, 0, 2] > 0.0, "the node passed the plate's mid-plane"
    assert state.x[0, 0, 2] > top
    assert _relative_vz(state) == pytest.approx(0.5 * speed, rel=1e-9)  # it rebounded, e = 0.5


def _wedge(half_angle: float, height: float = 0.04, length: float = 0.1) -> trimesh.Trimesh:
    """Triangular prism with its knife edge along x at z = 0 (before centring)."""
    w = height * np.tan(half_angle)
    prof = [(0.0, 0.0), (w, height), (-w, height)]
    verts = [(x, y, z) for x in (-length / 2, length / 2) for (y, z) in prof]
    faces = [[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 0, 3], [2, 3, 5]]
    mesh = trimesh.Trimesh(vertices=verts, faces=faces, process=True)
    mesh.fix_normals()
    return mesh


def _push_wedge_into_a_cell(samples: int) -> float:
    """Largest protrusion [m] of the wedge's edge beyond the threads it crosses."""
    theta = np.deg2rad(30.0)
    mesh = _wedge(theta)
    shape = debris_from_mesh(mesh, mass=2.0, sdf_spacing=0.002)
    model = build_model(shape, contact=ContactParams(samples_per_thread=samples))
    # Body frame: the knife edge is the minimum-z line of the mesh in the body frame.
    verts = shape.vertices
    n = model.n
    l0 = model.rest_length
    row = n // 2 - 1
    y_edge = model.rest_positions[row * n, 1] + 0.375 * l0  # between two thread points
    edge_z_body = verts[:, 2].min()
    edge_y_body = verts[np.argmin(verts[:, 2]), 1]
    # The principal frame may flip axes: keep the edge along x by checking the extents.
    assert np.ptp(verts[:, 0]) == pytest.approx(0.1, rel=1e-6)
    pos = np.array([0.0, y_edge - edge_y_body, KAPPA + 0.5e-3 - edge_z_body])
    state = state_for(model, model.rest_positions, debris_pos=pos, debris_vel=[0.0, 0.0, -0.2])
    worst = -np.inf
    cols = np.nonzero(np.abs(model.rest_positions[:n, 0]) < 0.045)[0]
    for i in range(300):
        state, _ = step(model, state, None, 1e-3)
        if i % 10:
            continue
        z_edge = state.debris_pos[0, 2] + edge_z_body
        # Vertical threads (along y) of the crossed columns, between rows row and row + 1.
        a = state.x[0, row * n + cols]
        b = state.x[0, (row + 1) * n + cols]
        t = (y_edge - a[:, 1]) / (b[:, 1] - a[:, 1])
        z_thread = a[:, 2] + t * (b[:, 2] - a[:, 2])
        worst = max(worst, float(np.max(z_thread - z_edge)))
    return worst


def test_a_sharp_edge_pushed_into_a_cell_is_stopped_by_the_threads():
    theta = np.deg2rad(30.0)
    s = ContactParams().samples_per_thread
    # Thread points l0 / (S + 1) apart meet an edge between them once it is
    # (l0 / (2 (S + 1))) / tan(theta) past them, plus the contact radius along the wedge face.
    bound = (0.04 / (2 * (s + 1))) / np.tan(theta) + KAPPA / np.sin(theta)
    assert _push_wedge_into_a_cell(s) < bound
    # Node contact alone lets the same edge through the cell (the check can fail).
    assert _push_wedge_into_a_cell(0) > 2 * bound


@pytest.mark.parametrize("passes", [1, CONTACT_ITERATIONS])
def test_the_contact_passes_push_a_sunk_patch_out_at_the_jacobi_rate(monkeypatch, passes):
    """A flat 2 x 2 net at rest, sunk 2 mm into the anvil's top face, after one 25 ms step.

    Every point of the patch has the same depth and normal, so each position pass moves the
    patch as a whole by a fixed fraction of the depth. A corner node carries its own point and
    the 3 points of each of its 2 threads, 7 in all, and every point's correction is shared by
    ``Contacts.scale`` = 1 / 7. A node point moves its node by 1/7 of the depth; a thread point
    at t moves its end a by (1 - t) / ((1 - t)^2 + t^2) / 7 (its correction along its
    generalised mass), which sums to (1.2 + 1 + 0.4) / 7 over t = 1/4, 1/2, 3/4. A pass thus
    removes f = (1 + 2 x 2.6) / 7 of the depth and leaves (1 - f) = 0.8 / 7, so after P passes
    (1 - f)^P of it is left. The threads stay at their rest length and do nothing. The velocity
    pass makes as many normal passes at the same rate: the push-out, depth0 (1 - (1 - f)^P) / dt
    outward, is left as (1 - f)^P of itself (the target is 0: the patch was at rest).
    """
    import physics.solvers as solvers

    monkeypatch.setattr(solvers, "CONTACT_ITERATIONS", passes)
    model = four_node_model(node_mass=1e-3, debris=ANVIL, **FRICTION)
    assert model.contact.samples_per_thread == 3
    depth0 = 2e-3
    x = model.rest_positions.copy()
    x[:, 2] = TOP + KAPPA - depth0
    state = state_for(model, x, debris_pos=np.zeros(3))
    state, _ = step(model, state, None, DEFAULT_DT)
    rot = quat_to_matrix(state.debris_quat)
    con = detect(model, state.x, state.debris_pos, rot, state.shape_id)
    expected = depth0 * (0.8 / 7.0) ** passes
    # The anvil's share of each correction (w_box / w_node = 1e-9) and the contact compliance,
    # 1 / (omega_c dt)^2 = 6e-7 of it, are what separates the passes from the ratio: per pass a
    # relative 6e-7 of the fraction removed, so (1 - f)^P moves by at most P x 6e-7 / (1 - f)
    # relative, 2.1e-5 at P = 4; held at 3e-5.
    assert con.depth.max() == pytest.approx(expected, rel=3e-5)
    assert con.depth.min() == pytest.approx(expected, rel=3e-5)
    left = (0.8 / 7.0) ** passes
    v_out = left * (depth0 - expected) / DEFAULT_DT
    np.testing.assert_allclose(state.v[0, :, 2], v_out, rtol=6e-5)  # both passes' errors


def _fast_spinner_depths(duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Paper-a's net and debris, the debris spinning at 4 pi rad/s about z (``netcapture
    robustness``'s fastest cell, 4 cm gap), with the default SMC at the default step: per step,
    the deepest net point inside the debris at its end [m] and the steps it took."""
    from dataclasses import replace

    from agents import PolicyController, SMCPolicy
    from physics import initial_state, metrics, paper_scenario

    base = paper_scenario("paper-a")
    scen = replace(base, spin=(0.0, 0.0, 4.0 * np.pi), gap=0.04)
    model = build_model(base.debris())
    state = initial_state(model, [scen], [0])
    ctl = PolicyController(SMCPolicy(), model, np.asarray(base.targets))
    first = np.full(1, np.nan)
    info, thrust = None, np.zeros((1, 4, 3))
    depth, substeps = [], []
    for i in range(round(duration / DEFAULT_DT)):
        if i % 2 == 0:  # the 50 ms control period
            thrust = ctl(state, info, first)
        state, info = step(model, state, thrust, DEFAULT_DT)
        if info.contacts.count and np.isnan(first[0]):
            first[0] = state.t[0]
        depth.append(info.penetration[0])
        substeps.append(info.substeps[0])
    # The measure by which ``physics.simulate`` counts piercing, on the same state.
    assert info is not None and info.penetration[0] == metrics.penetration(model, state)[0]
    return np.array(depth), np.array(substeps)


def test_the_threads_do_not_pull_the_net_into_a_fast_spinner(monkeypatch):
    """The threads, projected after the contacts, pull the points that the contacts pushed out
    back in by about T dt^2 / m_node: at 25 ms a few millinewtons sink a 0.3 g node by
    millimetres. A step that ends with a point deeper than ``SPLIT_DEPTH`` is redone in halves,
    so every step that is not at the smallest halving ends within it."""
    import physics.solvers as solvers

    limit = solvers.SPLIT_DEPTH
    smallest = 2 ** int(np.floor(np.log2(DEFAULT_DT / solvers.SPLIT_MIN_DT) + 1e-9))
    depth, substeps = _fast_spinner_depths(3.5)
    assert (depth[substeps < smallest] <= limit).all()
    assert (substeps > 1).any()  # the split acted
    # Without the split the same capture sinks further into the debris (the check can fail):
    # 3.9 mm by 3.5 s measured, where the split holds it to the 2 mm limit.
    monkeypatch.setattr(solvers, "SPLIT_DEPTH", np.inf)
    depth_free, _ = _fast_spinner_depths(3.5)
    assert depth_free.max() > limit
