"""Two integrators behind one step interface: ``step(model, state, thrust, dt) -> (state, info)``.

``Integrator.REFERENCE`` is explicit symplectic Euler of the paper's equations as written, at the
real thread and contact stiffness: Kelvin-Voigt threads (eq. 1), soft-sphere contact (eqs. 4-6),
regularised Coulomb friction (eq. 8), Newton-Euler debris (eq. 3). It is stable only for
``dt <= model.reference_dt_max()`` (2.07e-6 s for the defaults) and exists to check the other.

``Integrator.XPBD`` is the workhorse: extended position-based dynamics with small steps (Macklin et
al., "XPBD", 2016, and "Small Steps in Physics Simulation", 2019; Mueller et al., "Detailed Rigid
Body Simulation with XPBD", 2020). Why XPBD rather than implicit Euler:

* The threads are stiff strings (k dt^2 = 14 kg at dt = 1e-3 s against 2.7e-4 kg nodes): XPBD
  treats each as a compliant distance constraint with compliance 1/k, stable at any step, and
  tension-only by correcting a thread only while it is taut. Implicit Euler needs the same
  linear solve per step, on the nodes (3N unknowns, half-bandwidth 3n) instead of the threads
  (T unknowns, half-bandwidth 2n - 1), with the 4e4 stiffness-to-mass ratio in its matrix.
* Contact with restitution and Coulomb friction at large steps is what MuJoCo's soft contact lost
  at 1 ms; XPBD's velocity pass sets the normal relative velocity to -e times its value before the
  step, so the paper's restitution 0.5 holds at any step, and static friction is enforced at the
  position level.

One step of size dt is one XPBD substep ("small steps"): predict, ``CONTACT_ITERATIONS`` contact
position passes (Jacobi over the contacts found at the step's start, averaged per node, see
``physics.contact``), the threads, update velocities, as many velocity passes (restitution,
dynamic friction). The threads (``ThreadSolver``):

* ``DIRECT`` (default) solves all threads together to ``THREAD_TOLERANCE`` (1e-7 strain) with
  Newton iterations on a banded Cholesky factorisation of the taut threads' rows
  (``_solve_threads``): the strain left is the threads' own T / EA, and a load between the 10 kg
  actuators crosses the net within the step. Its cost is O(T n^2) per simulation and
  factorisation (16 x 16 in contact: about 0.12 ms); a step makes about two at 1 ms and five at
  ``DEFAULT_DT`` = 25 ms, where the taut set changes by 10-25 threads a step. A step whose solve
  fails is redone in halves (``SPLIT_STRAIN``, ``SPLIT_MIN_DT``, ``StepInfo.substeps``).
* ``SWEEPS`` is one Gauss-Seidel pass (four slice colours) plus long-range constraints between the
  actuators: linear in the node count and faster in large batches, but it rebuilds each tension
  from zero every step, so a light node carries T only by stretching its threads by about
  T dt^2 / m (5.7e-3 strain at 0.03 N in the passive paper-a run at 1 ms). Its one use in the
  default physics: it finishes a step that fails even at ``SPLIT_MIN_DT``.

Why 25 ms by default: the 1 ms step the direct solve was built at runs 0.63 times real time; at
25 ms it runs about 18 times faster per simulated second at B = 1 and 10-13 times at B = 64
(``python -m physics.bench``), and the capture's figures stay within 10 % of the 1 ms step's
(envelopment, opening area, spin, fuel, contact time: ``tests/test_step_independence.py``;
its resolved peaks within 1.3 times: tensions x 0.78-1.19, contact forces x 0.80-0.86).
At 50 ms they did not: paper-d's spin after 2.5 s was 15 % off and its resolved peaks 4-15 times
lower. Forces are reported as resolved peaks estimated from each step (``step(...,
peak_forces=True)``, ``physics.peaks``), not as the step's averages.

Its error is first order in dt and it converges to the reference as dt shrinks
(``tests/test_convergence.py``). The thread damping of eq. 1 enters XPBD as gamma = c / (k dt),
below 0.4 % at dt >= 1e-3 s; it is omitted there (its damping ratio on the slowest mode it acts on,
10 kg corners on an edge of 15 threads, is 8e-4); the reference integrates it.

The debris rotates torque-free with the splitting of ``physics.rigid.free_rotate`` in both; contact
torques are applied as impulses (reference: a kick before the free flight; XPBD: the positional
correction and the velocity pass).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TypeVar

import numpy as np
from scipy.linalg import lapack

from physics import metrics
from physics.contact import Contacts, body_to_world, detect, world_to_body
from physics.model import Model, State, ThreadBand
from physics.rigid import free_rotate, quat_to_matrix, rotate_quat_world

__all__ = [
    "BASELINE_DT",
    "CONTACT_ITERATIONS",
    "DEFAULT_DT",
    "SPLIT_GROSS",
    "SPLIT_MIN_DT",
    "SPLIT_STRAIN",
    "THREAD_ITERATIONS",
    "THREAD_TOLERANCE",
    "Integrator",
    "StepInfo",
    "ThreadSolver",
    "UntestedStepWarning",
    "clip_thrust",
    "shake_tension_limit",
    "step",
    "untested_step",
]

DEFAULT_DT = 0.025
"""The XPBD step [s] that ``netcapture simulate``, the env and the benchmarks use by default
(two steps per 50 ms control period of the env)."""

BASELINE_DT = 1e-3
"""The step [s] of the baseline configuration (``ThreadSolver.DIRECT`` at 1 ms) that the
benchmarks and the step-independence tests compare the default against."""

THREAD_TOLERANCE = 1e-7
"""Residual of the threads' constraints that ends the XPBD projection, as strain. The paper's
tensions (below 1 N) strain a thread by T / EA of up to 1.8e-6; a tenth of the smallest strain
of interest (the 0.1 N of a gently touched net, 1.8e-7) is left as error."""

THREAD_ITERATIONS = 10
"""Most Newton iterations of the XPBD thread projection per step (two or three are typical; more
when contact makes many threads taut at once)."""

_dpbsv = lapack.dpbsv
_dpbtrs = lapack.dpbtrs


class Integrator(enum.Enum):
    """Choice of integrator."""

    REFERENCE = "reference"
    """Explicit symplectic Euler at the real stiffness (dt below 2.07e-6 s for the defaults)."""
    XPBD = "xpbd"
    """Small-step XPBD, stable at the real stiffness for dt of 1e-3 s and more."""


class ThreadSolver(enum.Enum):
    """How XPBD projects the threads each step."""

    DIRECT = "direct"
    """All threads together, Newton iterations with a banded Cholesky factorisation, to
    ``THREAD_TOLERANCE``: the strain left is the threads' own T / EA. The default."""
    SWEEPS = "sweeps"
    """One Gauss-Seidel pass in four slice colours plus long-range constraints between the
    actuators: at 1 ms 3.5 times faster than the direct solve at B = 64 in contact (1.2 times at
    B = 1) and linear in the node count, but slower than the direct solve at ``DEFAULT_DT``
    (``python -m physics.bench``), and each step rebuilds the tensions from zero, so a light
    node carries T only by stretching its threads by about T dt^2 / m (5.7e-3 strain at 0.03 N
    on paper-a at 1 ms). Kept as the last resort of ``DIRECT`` and for comparison."""


_EDGE_PAIRS = np.array([[0, 1], [2, 3], [1, 2], [3, 0]])
"""Actuator pairs joined by a boundary edge, as indices into ``model.actuators``, in
``model.edge_threads`` order: two colours of two pairs that share no actuator."""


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
    thread_iterations: np.ndarray | None = None
    """XPBD: iterations of the thread projection, shape (B,), int; None for reference."""
    thread_residual: np.ndarray | None = None
    """XPBD: the largest thread constraint residual left by the projection, as strain, shape
    (B,): below ``THREAD_TOLERANCE`` with ``ThreadSolver.DIRECT`` unless ``thread_iterations``
    reached its limit (and below ``SPLIT_STRAIN`` unless even the smallest sub-step failed);
    the largest thread strain with ``ThreadSolver.SWEEPS``."""
    tension_peak: np.ndarray | None = None
    """Estimated resolved peak tension of each thread over the step [N], shape (B, T), when
    ``step(..., peak_forces=True)``: the Kelvin-Voigt pulse of a thread snapping taut, which
    ``tension`` (the step's average) misses by up to the step over the pulse's 16 us
    (``physics.peaks.thread_peak_tension``); the reference resolves it, and reports its own
    tension here."""
    contact_peak: np.ndarray | None = None
    """Estimated resolved peak contact force of each simulation over the step [N], shape (B,),
    the largest over its contact points, when ``step(..., peak_forces=True)``
    (``physics.peaks.contact_peak_force``; normal force, the reference's own full force)."""
    strike_speed: np.ndarray | None = None
    """Fastest normal speed at which a contact point of each simulation struck the debris over
    the step [m/s], shape (B,), when ``step(..., peak_forces=True)``: 0 where every point rested
    on it (approach at most ``contact.restitution_threshold``) or none touched. XPBD: the arrival
    speed of ``physics.peaks.contact_strike``; the reference: its points' own approach speed.
    It tells a strike, whose force is a pulse, from resting contact, whose force is its load."""
    substeps: np.ndarray | None = None
    """XPBD: how many steps the step was taken in, shape (B,), int: 1, or more where a failed
    direct thread solve or a net pulled into the debris made it redo the step in halves (see
    ``SPLIT_STRAIN`` and ``SPLIT_DEPTH``)."""
    penetration: np.ndarray | None = None
    """XPBD with ``ThreadSolver.DIRECT`` at a step that can be halved (dt >= 2 ``SPLIT_MIN_DT``):
    the deepest penetration of a net point into the debris at the step's end [m], shape (B,), 0
    where none is inside (``physics.metrics.penetration`` of the new state, which decides
    ``SPLIT_DEPTH``); None otherwise."""


def clip_thrust(model: Model, thrust: np.ndarray, batch: int) -> np.ndarray:
    """Validate and clip actuator thrust (B, 4, 3) [N] to +-F_max per axis (eq. 16)."""
    f = np.asarray(thrust, dtype=float)
    if f.shape != (batch, 4, 3):
        raise ValueError(f"thrust: expected shape ({batch}, 4, 3) [N], got {f.shape}")
    if not np.isfinite(f).all():
        raise ValueError("thrust: must be finite (no NaN or inf)")
    fmax = model.net.max_thrust
    return np.clip(f, -fmax, fmax)


_E = TypeVar("_E", bound=enum.Enum)


def as_choice(cls: type[_E], value: object, name: str) -> _E:
    """``value`` as a member of the enum ``cls`` (the member itself or its value, e.g.
    ``"xpbd"``); a ValueError naming ``name`` and the choices otherwise. Also the env's check
    of Gymnasium's ``AutoresetMode``."""
    if isinstance(value, cls):
        return value
    if isinstance(value, str):
        for member in cls:
            if member.value == value:
                return member
    choices = [m.value for m in cls]
    raise ValueError(
        f"{name}: must be one of {choices} or a member of {cls.__name__}, got {value!r}"
    )


class UntestedStepWarning(UserWarning):
    """A step outside the range its figures were measured in (``untested_step``'s message)."""


def untested_step(
    dt: float,
    *,
    integrator: Integrator | str = Integrator.XPBD,
    threads: ThreadSolver | str = ThreadSolver.DIRECT,
) -> str | None:
    """Why a step of ``dt`` [s] lies outside the range its figures were measured in, or None.

    ``step`` takes any XPBD step (it is stable at any), so this is a warning for the callers
    that pick one (``physics.simulate.run``, the env), not an error: a user may want a coarse
    look. ``ThreadSolver.DIRECT`` holds the capture's figures within the tolerances of
    ``tests/test_step_independence.py`` up to ``DEFAULT_DT``, the largest step measured to (at
    50 ms 7 of its 14 checks failed: docs/speed.md, "Tried and dropped"). ``ThreadSolver.SWEEPS``
    stretch a thread by T dt^2 / m_node, 5.7e-3 strain at 0.03 N at ``BASELINE_DT``, the step
    they are kept for. The reference integrator refuses a step above its stability limit itself.
    """
    integrator = as_choice(Integrator, integrator, "integrator")
    threads = as_choice(ThreadSolver, threads, "threads")
    if integrator is not Integrator.XPBD:
        return None
    # The slack keeps in a step that is DEFAULT_DT up to rounding (an env's control_period / k).
    if threads is ThreadSolver.DIRECT and dt > DEFAULT_DT * (1 + 1e-9):
        return (
            f"dt: {dt:g} s is above physics.DEFAULT_DT ({DEFAULT_DT:g} s), the largest XPBD step "
            "measured to keep the capture's figures (envelopment, spin, opening area, fuel, "
            "peak forces) within the step-independence tolerances; at 0.05 s 7 of their 14 "
            "checks failed, so results may depend on the step"
        )
    if threads is ThreadSolver.SWEEPS and dt > BASELINE_DT * (1 + 1e-9):
        return (
            f"dt: {dt:g} s with the sweeps, which stretch each thread by T dt^2 / m_node: "
            f"{(dt / BASELINE_DT) ** 2:.3g} times their strain at the {BASELINE_DT:g} s step "
            "they are kept for; the direct thread solve keeps the threads at their physical "
            "strain at any step"
        )
    return None


def step(
    model: Model,
    state: State,
    thrust: np.ndarray | None,
    dt: float,
    *,
    integrator: Integrator = Integrator.XPBD,
    threads: ThreadSolver = ThreadSolver.DIRECT,
    iterations: int | None = None,
    peak_forces: bool = False,
) -> tuple[State, StepInfo]:
    """Advance B simulations by dt [s]; the input state is not modified.

    Args:
        model: static model.
        state: state at time t.
        thrust: actuator thrust [N], shape (B, 4, 3), clipped at +-F_max per axis; None for zero.
        dt: step [s].
        integrator: which integrator.
        threads: XPBD only: how the threads are projected (``ThreadSolver``).
        iterations: XPBD only: with ``ThreadSolver.DIRECT`` the most Newton iterations per step
            (default ``THREAD_ITERATIONS``; it stops earlier once within ``THREAD_TOLERANCE``, and
            ``info.thread_residual`` says what is left); with ``ThreadSolver.SWEEPS`` the
            Gauss-Seidel passes (default 1).
        peak_forces: also estimate the resolved peak forces of the step
            (``info.tension_peak``, ``info.contact_peak``; ``physics.peaks``), which the step's
            averages miss when a thread snaps taut or a point strikes the debris.

    Returns:
        The state at t + dt and what the step measured. A simulation whose state went non-finite
        is flagged in ``info.finite``; its numbers are not to be trusted from then on.
    """
    bsz = state.batch_size
    if not (isinstance(dt, int | float | np.floating) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: must be a finite step > 0 s, got {dt!r}")
    f = np.zeros((bsz, 4, 3)) if thrust is None else clip_thrust(model, thrust, bsz)
    integrator = as_choice(Integrator, integrator, "integrator")
    if integrator is Integrator.XPBD:
        threads = as_choice(ThreadSolver, threads, "threads")
        if iterations is None:
            iterations = THREAD_ITERATIONS if threads is ThreadSolver.DIRECT else 1
        if not isinstance(iterations, int | np.integer) or iterations < 1:
            raise ValueError(f"iterations: must be an integer >= 1, got {iterations!r}")
        return _xpbd_adaptive(
            model, state, f, float(dt), threads, int(iterations), bool(peak_forces)
        )
    if integrator is Integrator.REFERENCE:
        dt_max = model.reference_dt_max()
        if dt > dt_max:
            raise ValueError(
                f"dt: the reference integrator is stable only for 0 < dt <= {dt_max:.3e} s "
                f"(explicit limit of the real thread and contact stiffness), got {dt:.3e} s"
            )
        out, info = _reference_step(model, state, f, float(dt))
        if peak_forces:  # the reference resolves them
            info.tension_peak = info.tension
            con = info.contacts
            info.contact_peak = _per_sim_max(
                np.sqrt(np.einsum("ci,ci->c", info.contact_force, info.contact_force)),
                con.env,
                bsz,
            )
            info.strike_speed = _per_sim_max(_reference_approach(model, state, con), con.env, bsz)
        return out, info
    raise AssertionError(integrator)  # every Integrator is handled above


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


def _pair_dots(u: np.ndarray, n: int) -> np.ndarray:
    """u_e . u_f of every pair of threads sharing a node, (B, P), in ``ThreadBand`` pair order.

    Six slice products over the grid (no gather): at node (r, c) the threads to its left and
    right, below and above. ``u`` is (B, T, 3) in ``model.edges`` order.
    """
    bsz = u.shape[0]
    nh = n * (n - 1)
    uh = u[:, :nh].reshape(bsz, n, n - 1, 3)
    uv = u[:, nh:].reshape(bsz, n - 1, n, 3)
    dots = (
        (uh[:, :, :-1], uh[:, :, 1:]),
        (uv[:, :-1], uv[:, 1:]),
        (uh[:, 1:], uv[:, :, 1:]),
        (uh[:, :-1], uv[:, :, 1:]),
        (uh[:, 1:], uv[:, :, :-1]),
        (uh[:, :-1], uv[:, :, :-1]),
    )
    return np.concatenate(
        [np.einsum("...i,...i->...", a, b).reshape(bsz, -1) for a, b in dots], axis=1
    )


def _thread_vectors(grid: np.ndarray) -> np.ndarray:
    """End-to-end vectors x_b - x_a of all threads [m], (B, T, 3), from node grids (B, n, n, 3)."""
    bsz = grid.shape[0]
    dh = grid[:, :, 1:] - grid[:, :, :-1]
    dv = grid[:, 1:] - grid[:, :-1]
    return np.concatenate([dh.reshape(bsz, -1, 3), dv.reshape(bsz, -1, 3)], axis=1)


def shake_tension_limit(model: Model, dt: float) -> float:
    """Tension [N] up to which XPBD corrects a thread along its start-of-step direction.

    Along the old direction (SHAKE) a thread's turning within the step is explicit, like
    symplectic Euler on the transverse vibration of the threads. The fastest one, nodes of mass m
    alternating about a net whose four threads pull with T, has omega^2 = 8 T / (m l0); explicit
    is stable for omega dt < 2, i.e. T < m l0 / (2 dt^2). Half of that is kept as margin:
    m_min l0 / (4 dt^2), 2.7 N for the default net at 1 ms, above the paper's tensions (below
    1 N). A thread that pulled harder in the last step is corrected along its current direction
    instead, an implicit treatment of its turning that is stable at any tension (the projection
    of Goldenthal et al., "Efficient Simulation of Inextensible Cloth", 2007); it conserves
    angular momentum only to O(dt) of its moment, where SHAKE conserves it to round-off.
    """
    return float(model.mass.min()) * model.rest_length / (4.0 * dt * dt)


def _solve_threads(
    model: Model,
    x: np.ndarray,
    x_start: np.ndarray,
    tension_start: np.ndarray,
    dt: float,
    max_iterations: int,
    fallback: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project the threads onto their compliant constraints (in place on x), solved to tolerance.

    Why a direct solve: the threads are 4e4 times stiffer than their nodes can follow in a step
    (k dt^2 = 14 kg against 0.27 g), so each step must find the tensions that hold every light
    node, a coupled problem over the whole net. Gauss-Seidel sweeps converge too slowly for this
    (one sweep left 5.7e-3 strain at 0.03 N on paper-a, eight 1.9e-3; warm-starting them wound
    up and diverged), and the strain they leave grows as T dt^2 / m. Here each iteration is a
    Newton step of all the threads together: (A + alpha I) dmu = C - alpha mu, with
    A = J M^-1 J^T, C the stretch of each thread and alpha = 1 / (k dt^2) its compliance (XPBD),
    factorised with LAPACK's banded Cholesky (``dpbsv``, half-bandwidth 2 n - 1, see
    ``physics.model.ThreadBand``); an iteration that has the same taut threads as the last
    factorisation reuses it (``dpbtrs``). Its conditioning is that of a chain of n light nodes
    between the 10 kg actuators, about n^2 (97 for 16 x 16 measured), so the solve is accurate to
    round-off, and an actuator's load crosses the net within the step.

    Tension only: a thread takes part in an iteration while it is taut (within the tolerance) or
    holds tension; a multiplier that would turn negative is clamped at zero and the thread is
    left slack for the rest of the step unless it is stretched again. Threads at their rest
    length and those taut in the last step enter the first iteration: a straight chain pulled at
    one end otherwise becomes taut one thread per iteration. Iterations stop, per simulation,
    when every taut thread satisfies C = alpha mu and every slack one C <= 0 within
    ``THREAD_TOLERANCE`` (as strain; l0 times it in length). At convergence the strain is the
    thread's own T / EA.

    Directions: a thread is corrected along its start-of-step direction (SHAKE, Ryckaert et al.
    1977) while its tension at the start of the step is below ``shake_tension_limit``; a force
    along the segment between the old positions has no moment about them, so the free net
    conserves angular momentum to round-off. A thread that pulls harder is corrected along its
    current direction, which is stable at any tension (see ``shake_tension_limit``).

    Fallback: a simulation still above ``_FALLBACK_STRAIN`` after the last iteration and the
    clean-up sweeps takes the step with ``ThreadSolver.SWEEPS``
    from the same start instead (random 100 N thrusts whip light nodes a quarter of a thread per
    step, beyond what the linearisation follows; a failed solve fed into the next steps went
    non-finite). ``thread_residual`` then reports the sweeps' strain.

    Each simulation's factorisation is its own LAPACK call: its result depends on nothing else
    in the batch (bit for bit), and one block-diagonal call was slower (11.6 against 9.6 ms at
    B = 64).

    Returns:
        Tension of each thread [N], shape (B, T); Newton iterations taken, shape (B,), int; the
        largest constraint residual left, as strain, shape (B,).
    """
    band = model.band
    bsz = x.shape[0]
    n = model.n
    nt = model.num_threads
    nh = n * (n - 1)
    l0 = model.rest_length
    alpha = 1.0 / (model.stiffness * dt * dt)
    tol = THREAD_TOLERANCE * l0
    w = model.inv_mass.reshape(n, n, 1)
    grid_all = x.reshape(bsz, n, n, 3)
    # Where the threads' projection starts, for the fallback below (not needed when a failed
    # step is redone in halves instead).
    x_hat = grid_all.copy() if fallback else None
    d0 = _thread_vectors(x_start.reshape(bsz, n, n, 3))
    u0 = d0 / np.sqrt(np.einsum("...i,...i->...", d0, d0))[..., None]
    implicit = tension_start > shake_tension_limit(model, dt)
    # The threads taut in the last step start in the taut set: most stay taut, and the set
    # would otherwise grow by a few threads per iteration.
    was_taut = tension_start > 0.0
    diag = band.diag + alpha
    mu_out = np.zeros((bsz, nt))
    taken_out = np.zeros(bsz, dtype=np.int64)
    residual_out = np.zeros(bsz)
    # The working set: the simulations still iterating (global indices ``sims``). Most
    # converge within a few iterations and a few take ten; the working arrays are narrowed to
    # the unfinished ones as they finish (every operation here is per simulation, so a
    # simulation's result does not depend on which others are in the set, bit for bit).
    sims = np.arange(bsz)
    grid = grid_all
    mu = np.zeros((bsz, nt))
    released = np.zeros((bsz, nt), dtype=bool)
    todo = np.ones(bsz, dtype=bool)
    taken = np.zeros(bsz, dtype=np.int64)
    # Per simulation: the factorisation of its taut threads' system, and those threads (in
    # band order) as the factorisation's rows.
    factors: list[tuple[np.ndarray, np.ndarray] | None] = [None] * bsz
    factored = np.zeros((bsz, nt), dtype=bool)
    chord = np.zeros(bsz, dtype=bool)
    last_residual = np.full(bsz, np.inf)
    coupling0: np.ndarray | None = None
    dirs = u0

    def finish(done: np.ndarray) -> None:
        """Write the working simulations ``done`` (bool) back to the outputs."""
        g = sims[done]
        if grid is not grid_all:
            grid_all[g] = grid[done]
        mu_out[g] = mu[done]
        taken_out[g] = taken[done]
        residual_out[g] = residual[done]

    for it in range(max_iterations + 1):
        d = _thread_vectors(grid)
        length = np.sqrt(np.einsum("...i,...i->...", d, d))
        stretch = length - l0
        active = (((stretch > -tol) | was_taut) & ~released) | (stretch > tol) | (mu > 0.0)
        target = stretch - alpha * mu
        residual = np.where(active, np.abs(target), np.maximum(stretch, 0.0)).max(axis=1)
        todo &= residual > tol
        if it == max_iterations or not todo.any():
            break
        if todo.sum() <= _NARROW * todo.size:
            finish(~todo)
            keep = np.flatnonzero(todo)
            sims, grid, u0 = sims[keep], grid[keep], u0[keep]
            implicit, was_taut = implicit[keep], was_taut[keep]
            mu, released, todo, taken = mu[keep], released[keep], todo[keep], taken[keep]
            factored, chord, last_residual = factored[keep], chord[keep], last_residual[keep]
            d, length, active, target = d[keep], length[keep], active[keep], target[keep]
            residual = residual[keep]
            factors = [factors[k] for k in keep]
            if coupling0 is not None:
                coupling0 = coupling0[keep]
        taken += todo
        # A thread that has turned by more than ~11 degrees since the start of the step (an
        # actuator sweeping past a light node) is corrected along its current direction too: a
        # correction along the old one would barely shorten it, and the Newton step diverges.
        turned = np.einsum("...i,...i->...", d, u0) < _SHAKE_MIN_COS * length
        if turned.any():
            implicit |= turned
        sim_implicit = np.asarray(implicit.any(axis=1))
        # Only the simulations with threads along their current directions have directions
        # and couplings of their own (the others' are u0's, bit for bit); most have none.
        own = np.flatnonzero(sim_implicit)
        if own.size == sims.size:
            dirs = np.where(implicit[..., None], d / length[..., None], u0)
        elif own.size:
            dirs = u0.copy()
            dirs[own] = np.where(implicit[own, :, None], d[own] / length[own, :, None], u0[own])
        else:
            dirs = u0
        # Reuse the last factorisation while the taut set is the one it was built with: with
        # SHAKE directions it is then exact. Threads corrected along their current directions
        # turn a little from one iteration to the next, which makes the old factorisation a
        # chord (simplified Newton) iteration; it is kept while it converges fast.
        slow = chord & (residual > _CHORD_RATE * last_residual)
        reuse = ~(active != factored).any(axis=1) & ~slow
        chord = sim_implicit.copy()  # a copy: chord is cleared below where a sim refactorises
        last_residual = residual
        pending = todo.copy()
        sol = np.zeros(mu.shape)
        for attempt in range(_RELEASE_ROUNDS + 1):
            sol[pending] = 0.0
            fresh = pending.copy()
            if attempt == 0:
                for b in np.flatnonzero(pending & reuse):
                    f = factors[b]
                    if f is None:
                        continue
                    # 25 us against 150 us for a factorisation.
                    x_c, _ = _dpbtrs(f[0], target[b, f[1]], lower=1, overwrite_b=1)
                    fresh[b] = False
                    sol[b, f[1]] = x_c  # info != 0 only for an invalid argument
            idx = np.flatnonzero(fresh)
            if idx.size:
                mine = sim_implicit[idx]
                if mine.all():
                    c_idx = band.pair_coef * _pair_dots(dirs[idx], n)
                else:
                    if coupling0 is None:
                        coupling0 = band.pair_coef * _pair_dots(u0, n)
                    c_idx = coupling0[idx]
                    if mine.any():
                        c_idx[mine] = band.pair_coef * _pair_dots(dirs[idx[mine]], n)
                for b, f, x_c, ok in zip(
                    idx,
                    *_factor_taut(band, active[idx], c_idx, diag, target[idx]),
                    strict=True,
                ):
                    # Not positive definite: only a non-finite state gets here, and it stays
                    # non-finite (``StepInfo.finite``); its step is zero.
                    factors[b] = f if ok else None
                    if ok:
                        sol[b, f[1]] = x_c
                factored[idx] = active[idx]
                chord[idx] = False
            # Threads that hold no tension yet and would have to push are slack. A few are
            # clamped after the solve, and the next iteration corrects the others; many are
            # taken out and the solve repeated before anything moves: clamping them leaves the
            # others holding what those were to push against (a flat net, all of it at its rest
            # length, pulled at one node went from 3.6e-2 to 5e2 strain that way).
            push = pending[:, None] & active & (mu == 0.0) & (sol < 0.0)
            pending = push.sum(axis=1) > _CLAMP_MAX
            if attempt == _RELEASE_ROUNDS or not pending.any():
                break
            push &= pending[:, None]
            active &= ~push
            released |= push
        dmu = np.where(todo[:, None], sol, 0.0)
        released |= mu + dmu < 0.0
        new_mu = np.maximum(mu + dmu, 0.0)
        corr = dirs * (new_mu - mu)[..., None]
        mu = new_mu
        ch = corr[:, :nh].reshape(-1, n, n - 1, 3)
        cv = corr[:, nh:].reshape(-1, n - 1, n, 3)
        grid[:, :, :-1] += w[:, :-1] * ch
        grid[:, :, 1:] -= w[:, 1:] * ch
        grid[:, :-1] += w[:-1] * cv
        grid[:, 1:] -= w[1:] * cv
    if todo.any():
        # Not converged (but close): the active set cycles (a thread clamped slack in one
        # iteration is stretched again in the next; seen where the net folds near an actuator).
        # Projected Gauss-Seidel sweeps, which treat each thread's inequality on its own, settle
        # it.
        stuck = todo[:, None, None]
        for _ in range(_CLEANUP_SWEEPS):
            _project_sweeps(model, grid, mu, dirs, alpha, stuck)
        d = _thread_vectors(grid)
        stretch = np.sqrt(np.einsum("...i,...i->...", d, d)) - l0
        left = np.where(mu > 0.0, np.abs(stretch - alpha * mu), np.maximum(stretch, 0.0))
        residual = np.where(todo, left.max(axis=1), residual)
    failed = sims[todo & (residual > _FALLBACK_STRAIN * l0)]
    finish(np.ones(sims.size, dtype=bool))
    if fallback and failed.size:
        # The Newton iterations failed: nodes whipped at metres per second (random 100 N
        # thrusts) move a quarter of a thread per step, beyond what a linearisation of the
        # threads follows, and a failed solve fed into the next steps diverged. These
        # simulations take the step with ThreadSolver.SWEEPS from the same start instead:
        # stable, with the stretch that it leaves reported as the residual.
        assert x_hat is not None
        xs = x_hat[failed].reshape(failed.size, n * n, 3)
        tension, strain = _sweep_threads(model, xs, x_start[failed], dt, 1)
        grid_all[failed] = xs.reshape(failed.size, n, n, 3)
        mu_out[failed] = tension * (dt * dt)
        residual_out[failed] = strain * l0
    return mu_out / (dt * dt), taken_out, residual_out / l0


def _factor_taut(
    band: ThreadBand,
    active: np.ndarray,
    coupling: np.ndarray,
    diag: np.ndarray,
    target: np.ndarray,
) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[np.ndarray], list[bool]]:
    """Factorise each simulation's system over its taut threads and solve it for ``target``.

    Only the taut threads' rows enter (slack ones have no coupling and a zero step): taking the
    others out of a band matrix keeps it banded, with the half-bandwidth of the taut threads
    alone, so the factorisation costs (taut threads) x (their half-bandwidth)^2, about half of
    the full band's on a capture (paper-a and paper-d at 25 ms: 0.57 and 0.41 of it). The
    bookkeeping is done for all the given simulations at once; each factorisation is its own
    LAPACK call on that simulation's own band (its own size and half-bandwidth), so that its
    result does not depend on the rest of the batch.

    The matrix is J M^-1 J^T with unit rows along the correction directions, plus alpha: positive
    definite. (The exact Newton matrix has u . dirs in place of dirs . dirs on one side,
    1 - O(1e-6) for a thread that turns by milliradians in a step; the next iteration takes up
    the difference.)

    Args:
        band: the model's thread band layout.
        active: taut threads, shape (S, T), bool, ``model.edges`` order.
        coupling: A_ef of every thread pair (``ThreadBand`` pair order) [1/kg], shape (S, P).
        diag: A_ee + alpha [1/kg], shape (T,).
        target: right-hand sides [m], shape (S, T).

    Returns:
        Per simulation: (the LAPACK factor, the threads it solves for, in band order), the
        solution for those threads [kg m], and whether the matrix was positive definite.
    """
    nsim = active.shape[0]
    act_band = active[:, band.inverse]
    count = act_band.sum(axis=1)
    rank = np.cumsum(act_band, axis=1)[:, band.order] - 1  # each taut thread's row
    both = active[:, band.pair_e] & active[:, band.pair_f]
    first = rank[:, band.pair_f]
    gap = rank[:, band.pair_e] - first
    kd = np.where(both, gap, 0).max(axis=1, initial=0)
    # One flat buffer for all, each simulation's band in LAPACK's own layout (count_j rows of
    # kd_j + 1, i.e. the Fortran (kd_j + 1, count_j) array) one after the other, so that LAPACK
    # factorises it in place: no padding to zero, no copy.
    width = kd + 1
    start = np.cumsum(count * width) - count * width
    size = int((count * width).sum())
    # Entries of slack threads go to one spare slot past the end (cheaper than selecting the
    # taut ones first).
    block = np.zeros(size + 1)
    at = start[:, None] + rank * width[:, None]  # each taut thread's diagonal in the buffer
    block[np.where(both, at[:, band.pair_f] + gap, size)] = coupling
    block[np.where(active, at, size)] = diag
    rows = int(count.max(initial=0))
    rhs = np.zeros(nsim * rows + 1)
    rhs[np.where(active, rank + (np.arange(nsim) * rows)[:, None], nsim * rows)] = target
    rhs = rhs[:-1].reshape(nsim, rows)
    # The taut threads of all simulations in band order, one after the other.
    taut = band.inverse[np.nonzero(act_band)[1]]
    first_row = np.cumsum(count) - count
    factors, solutions, ok = [], [], []
    for j in range(nsim):
        m, k, s0, r0 = int(count[j]), int(kd[j]), int(start[j]), int(first_row[j])
        ab = block[s0 : s0 + m * (k + 1)].reshape(m, k + 1).T
        factor, x_c, info = _dpbsv(ab, rhs[j, :m], lower=1, overwrite_ab=1, overwrite_b=1)
        factors.append((factor, taut[r0 : r0 + m]))
        solutions.append(x_c)
        ok.append(info == 0)
    return factors, solutions, ok


CONTACT_ITERATIONS = 4
"""Jacobi passes of the contact constraints per XPBD step, on the points found at the step's
start: as many position passes (the first also settles static friction) and as many velocity
passes (the first also applies dynamic friction). Why more than one: a point's correction is
shared among the points on its nodes (``Contacts.scale``: a node's own point and the three
points of each of its threads, up to 13), so one pass removes only part of the depth (89 % on a
flat patch, ``tests/test_physics_contact.py``; less where the normals differ), and at 25 ms the
threads, projected after the contacts, then pull the net into the debris. Measured over 32
random SMC captures at 25 ms (100 steps of 50 ms each, from 1 s on), the depth of each
simulation's deepest point: with one pass of each kind 0.69 mm at the 90th percentile, 3.8 mm at
the 99th, 7.3 % of the steps above 1 mm, 6.6 mm at most; with four 0, 1.75 mm, 2.1 % and
6.1 mm (at 1 ms nothing goes inside, with one pass or four). Seven or eleven position passes did
no better than four (measured before the velocity passes): what is left is the threads' pull,
not the contacts' convergence. The velocity passes match the position ones: with one, part of
the position passes' push-out stayed as outward velocity of light nodes, and over 60 env steps
of 64 SMC captures (dragging at 0.05 m/s) the thread solve diverged (``SPLIT_GROSS``) in 16
steps against none with one pass of each, and in 3 with four of each (2 with the default SMC).
A position pass costs one distance query of the contact points. Cost, the env at B = 64 with
the SMC, one pass against four alternately in one sitting: 281 against 271 env steps/s at the
default (three runs each, +-10 % from run to run), 28.2 against 28.5 at the 1 ms baseline."""
_CLEANUP_SWEEPS = 4
_NARROW = 0.75
"""The thread solve's working arrays are narrowed to the unfinished simulations once at most
this fraction of them is left (each narrowing copies them)."""
_CHORD_RATE = 0.25
"""A reused factorisation whose directions have changed (a chord iteration) is kept while each
iteration cuts the residual at least to this fraction of the last; slower, it is refactorised."""
_FALLBACK_STRAIN = 1e-4
"""A direct solve that ends with more residual than this (as strain: 1000 times the tolerance,
4 um) is not trusted; its simulation takes the step with the sweeps instead."""
_RELEASE_ROUNDS = 4
_CLAMP_MAX = 4
_SHAKE_MIN_COS = 0.98


def _project_sweeps(
    model: Model,
    grid: np.ndarray,
    mu: np.ndarray,
    dirs: np.ndarray,
    alpha: float,
    where: np.ndarray | None,
) -> None:
    """Four projected Gauss-Seidel sweeps over the threads, in place on grid and mu.

    Even and odd horizontal threads, then even and odd vertical ones: threads of one sweep share
    no node, so each is one vectorised slice update. Each thread's multiplier moves by
    (C - alpha mu) / (w_a + w_b + alpha) and stays >= 0. ``where`` (B, 1, 1) selects the
    simulations that take part (None: all).
    """
    bsz = grid.shape[0]
    n = model.n
    nh = n * (n - 1)
    l0 = model.rest_length
    w = model.inv_mass.reshape(n, n, 1)
    blocks = (
        (mu[:, :nh].reshape(bsz, n, n - 1), dirs[:, :nh].reshape(bsz, n, n - 1, 3), 2),
        (mu[:, nh:].reshape(bsz, n - 1, n), dirs[:, nh:].reshape(bsz, n - 1, n, 3), 1),
    )
    for mu_g, dir_g, axis in blocks:
        for first in (0, 1):
            ia: tuple[slice, ...]
            ib: tuple[slice, ...]
            if axis == 2:
                ia = (slice(None), slice(None), slice(first, n - 1, 2))
                ib = (slice(None), slice(None), slice(first + 1, n, 2))
            else:
                ia = (slice(None), slice(first, n - 1, 2))
                ib = (slice(None), slice(first + 1, n, 2))
            a, b = grid[ia], grid[ib]
            wa, wb = w[ia[1:]], w[ib[1:]]
            u = dir_g[ia]
            d = b - a
            stretch = np.sqrt(np.einsum("...i,...i->...", d, d)) - l0
            m = mu_g[ia]
            dmu = (stretch - alpha * m) / (wa[..., 0] + wb[..., 0] + alpha)
            dmu = np.maximum(dmu, -m)
            if where is not None:
                dmu = np.where(where, dmu, 0.0)
            m += dmu
            corr = u * dmu[..., None]
            a += wa * corr
            b -= wb * corr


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
        Tension of each edge [N], shape (B, 4), in ``_EDGE_PAIRS`` order.
    """
    act = model.actuators
    pairs = _EDGE_PAIRS
    rest = (model.n - 1) * model.rest_length
    alpha = (model.n - 1) / (model.stiffness * dt * dt)
    w = model.inv_mass[act]
    out = np.zeros((x.shape[0], 4))
    for colour in (slice(0, 2), slice(2, 4)):
        ia = act[pairs[colour, 0]]
        ib = act[pairs[colour, 1]]
        wsum = w[pairs[colour, 0]] + w[pairs[colour, 1]]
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


def _sweep_threads(
    model: Model, x: np.ndarray, x_start: np.ndarray, dt: float, passes: int
) -> tuple[np.ndarray, np.ndarray]:
    """``ThreadSolver.SWEEPS``: the edge constraints, then ``passes`` projected Gauss-Seidel
    passes over the threads (``_project_sweeps``) from zero tension, in place on x.

    Corrections act along each thread's direction at the start of the step (SHAKE, Ryckaert et
    al. 1977): a force along the segment between the old positions has no moment about them,
    which makes the free net conserve angular momentum exactly (to round-off), not only linear
    momentum.

    No warm start from the last step's tensions: with light nodes between 10 kg actuators a
    warm-started single sweep acts as an integrator on the chain's tension and winds up (it was
    tried: round-off grew to 1 N in 0.3 s of free flight).

    Returns:
        Tension of each thread [N], shape (B, T), the edge constraints' included; the largest
        thread strain left, shape (B,).
    """
    bsz = x.shape[0]
    n = model.n
    d0 = _thread_vectors(x_start.reshape(bsz, n, n, 3))
    u0 = d0 / np.sqrt(np.einsum("...i,...i->...", d0, d0))[..., None]
    edge = _solve_edges(model, x, x_start, dt)
    mu = np.zeros((bsz, model.num_threads))
    alpha = 1.0 / (model.stiffness * dt * dt)
    for _ in range(passes):
        _project_sweeps(model, x.reshape(bsz, n, n, 3), mu, u0, alpha, None)
    tension = mu / (dt * dt)
    tension[:, model.edge_threads.ravel()] += np.repeat(edge, n - 1, axis=1)
    return tension, metrics.thread_strain(model, x).max(axis=1)


SPLIT_STRAIN = 1e-5
"""A direct thread solve that ends with more residual than this (as strain: 100 times
``THREAD_TOLERANCE``, a tenth of the 1e-4 held as the limit of a physical strain) redoes its
simulation's step as two half steps."""
SPLIT_GROSS = 1e-2
"""A residual above this (as strain) means the Newton iterations diverged rather than fell
short: the step goes straight to its smallest halves (``_xpbd_adaptive``)."""
SPLIT_DEPTH = 2e-3
"""A step that ends with a point of the net deeper than this inside the debris [m] (twice the
thread's radius, 2.5 times within the 5 mm at which ``physics.simulate`` counts the net as
pierced; ``StepInfo.penetration``) is redone as two half steps. Why: the threads are projected
after the contacts and pull the points that the contacts pushed out back in by about
T dt^2 / m_node, which needs only millinewtons at 25 ms (0.3 g nodes move 5 mm under 2 mN). On
the five cells of ``netcapture robustness`` that failed by piercing alone (2.09 rad/s about x,
8.4-12.6 rad/s about z) the net sank 5.1-8.3 mm into the debris at 25 ms, step after step
(after the contact passes the deepest point was up to 2 mm inside, after the threads up to
6.4 mm), against at most 1.5-3.3 mm at 12.5 ms, 0.4-0.8 mm at 5 ms and nothing at 1 ms
(where nothing is split and the depth is not queried). With the split the deepest point
there is 2.0 mm and no cell fails by piercing (27 of 42 captured against 16). The depth is
measured on the new state by a distance query of the whole net (a point that the step did not
find in contact can be drawn in too: with only the step's contact points queried, and a 1 mm
limit, 4.8 mm were left). Why 2 mm and not the thread's radius: on the env (B = 64, the SMC,
the same states, alternating in one process) 2 mm costs x 0.91 env steps per second, 1 mm
x 0.85 (the query alone x 0.96), and 1 mm removed the piercing as well (23 of 42 captured)."""
SPLIT_MIN_DT = BASELINE_DT
"""A step is not halved below this [s] (25 ms: down to 1.6 ms, four halvings): a solve that
fails there (random 100 N thrusts whip the light nodes by a quarter of a thread per step) takes
the step with ``ThreadSolver.SWEEPS`` instead, as the 1 ms baseline does; halving on would cost
more than the whole step is worth and did not converge either."""


def _xpbd_adaptive(
    model: Model,
    state: State,
    thrust: np.ndarray,
    dt: float,
    threads: ThreadSolver,
    iterations: int,
    peak_forces: bool,
) -> tuple[State, StepInfo]:
    """One XPBD step, with the simulations whose thread solve failed, or whose net the threads
    pulled more than ``SPLIT_DEPTH`` into the debris, redone as two half steps.

    Why: at large steps a few configurations defeat the Newton iterations (a cell of the net
    folded flat makes the threads' matrix near-singular, and the active set cycles; about one
    step in 300 at 25 ms on paper-a with the SMC). Halving the step halves how far the nodes
    move before the projection, which is what the linearisation has to follow; at 1 ms these
    steps converge. Each simulation decides alone, so a batch still equals single runs bit for
    bit. The half steps' impulses are summed: the tensions and forces that ``StepInfo`` reports
    for the full step are their averages over it, and its contacts are those of the second half;
    the new state's ``tension`` is the second half's.
    """
    split = threads is ThreadSolver.DIRECT and 0.5 * dt >= SPLIT_MIN_DT * (1.0 - 1e-9)
    out, info = _xpbd_step(
        model, state, thrust, dt, threads, iterations, fallback=not split, peak_forces=peak_forces
    )
    if not split or info.thread_residual is None:
        return out, info
    # The threads, projected last, can pull the points that the contacts pushed out back in
    # (``SPLIT_DEPTH``): measured on the new state, as ``physics.simulate`` counts piercing.
    # Only where the step can be split: the 1 ms baseline would pay for a query it cannot use.
    depth = metrics.penetration(model, out)
    info.penetration = depth
    redo = (info.thread_residual > SPLIT_STRAIN) | (depth > SPLIT_DEPTH)
    if not redo.any():
        return out, info
    # A solve that failed outright (more than SPLIT_GROSS: the Newton iterations diverged, as
    # under random 100 N thrusts) fails at the intermediate halvings too: such a step goes
    # straight to the smallest ones (measured: 43 % of the steps under random thrust failed so,
    # each then paying for every level on the way down).
    smallest = 2 ** int(np.floor(np.log2(dt / SPLIT_MIN_DT) + 1e-9))
    gross = info.thread_residual > SPLIT_GROSS
    for group, parts in ((redo & ~gross, 2), (gross, smallest)):
        idx = np.flatnonzero(group)
        if idx.size == 0:
            continue
        sub, f_sub = state.select(idx), thrust[idx]
        infos = []
        for _ in range(parts):
            sub, one = _xpbd_adaptive(
                model, sub, f_sub, dt / parts, threads, iterations, peak_forces
            )
            infos.append(one)
        out.assign(idx, sub)  # its tension: the last part's, which its geometry satisfies
        info = _merge_info(info, idx, infos)
    # Only the redone simulations have new final states (a simulation's depth does not depend on
    # the rest of the batch).
    again = np.flatnonzero(redo)
    depth[again] = metrics.penetration(model, out.select(again))
    info.penetration = depth
    return out, info


def _merge_info(info: StepInfo, redo: np.ndarray, parts: list[StepInfo]) -> StepInfo:
    """``info`` with the simulations ``redo`` replaced by the consecutive steps ``parts`` that
    took their step instead (over sub-batches in ``redo`` order): averages over the full step
    for the tensions and the debris' force and torque, the largest peaks and residual, the
    iterations and steps added up, and the last part's contacts."""

    def stack(name: str) -> np.ndarray:
        values = [getattr(p, name) for p in parts]
        assert all(v is not None for v in values)
        return np.stack(values)

    def replaced(name: str, value: np.ndarray) -> np.ndarray:
        out = np.array(getattr(info, name), copy=True)
        out[redo] = value
        return out

    last = parts[-1]
    peaks = info.tension_peak is not None
    # Contacts: drop the redone simulations' own, add the last part's, and restore the order
    # of ``detect`` (node points before thread points, each by simulation).
    con, con2 = info.contacts, last.contacts
    keep = ~np.isin(con.env, redo)
    merged = {}
    for name in con.__dataclass_fields__:
        a, b = getattr(con, name), getattr(con2, name)
        if name == "env":
            b = redo[b]
        merged[name] = np.concatenate([a[keep], b])
    force = np.concatenate([info.contact_force[keep], last.contact_force])
    order = np.lexsort((merged["env"], ~merged["is_node"]))
    return StepInfo(
        tension=replaced("tension", stack("tension").mean(axis=0)),
        contacts=Contacts(**{k: v[order] for k, v in merged.items()}),
        contact_force=force[order],
        debris_force=replaced("debris_force", stack("debris_force").mean(axis=0)),
        debris_torque=replaced("debris_torque", stack("debris_torque").mean(axis=0)),
        thrust=info.thrust,
        finite=replaced("finite", last.finite),
        thread_iterations=replaced(
            "thread_iterations",
            np.asarray(info.thread_iterations)[redo] + stack("thread_iterations").sum(axis=0),
        ),
        thread_residual=replaced("thread_residual", stack("thread_residual").max(axis=0)),
        tension_peak=replaced("tension_peak", stack("tension_peak").max(axis=0)) if peaks else None,
        contact_peak=replaced("contact_peak", stack("contact_peak").max(axis=0)) if peaks else None,
        strike_speed=replaced("strike_speed", stack("strike_speed").max(axis=0)) if peaks else None,
        substeps=replaced("substeps", stack("substeps").sum(axis=0)),
    )


def _xpbd_step(
    model: Model,
    state: State,
    thrust: np.ndarray,
    dt: float,
    threads: ThreadSolver,
    iterations: int,
    *,
    fallback: bool = True,
    peak_forces: bool = False,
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

    solver: dict[str, np.ndarray] = {}

    def solve_net() -> np.ndarray:
        """The threads, in place on x: their tensions [N] (B, T)."""
        if threads is ThreadSolver.SWEEPS:
            tension, solver["residual"] = _sweep_threads(model, x, state.x, dt, iterations)
            solver["iterations"] = np.full(bsz, iterations)
            return tension
        tension, solver["iterations"], solver["residual"] = _solve_threads(
            model, x, state.x, state.tension, dt, iterations, fallback
        )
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
        tension=tension,
    )
    info = StepInfo(
        tension=tension,
        contacts=con,
        contact_force=contact_force,
        debris_force=debris_force,
        debris_torque=debris_torque,
        thrust=thrust,
        finite=out.finite(),
        thread_iterations=solver["iterations"],
        thread_residual=solver["residual"],
        substeps=np.ones(bsz, dtype=np.int64),
    )
    if peak_forces:
        # Imported here: physics.peaks reads StepInfo from this module.
        from physics import peaks

        info.tension_peak = peaks.thread_peak_tension(model, state, out, info, dt)
        peak_c, arrival = peaks.contact_strike(model, state, info, dt)
        info.contact_peak = _per_sim_max(peak_c, con.env, bsz)
        info.strike_speed = _per_sim_max(arrival, con.env, bsz)
    return out, info


def _reference_approach(model: Model, state: State, con: Contacts) -> np.ndarray:
    """Normal speed at which each of the reference step's contact points approaches the debris
    at the step's start [m/s], (C,); 0 at or below ``contact.restitution_threshold`` (resting
    contact) and where it recedes."""
    if con.count == 0:
        return np.zeros(0)
    bsz, nn, _ = state.x.shape
    vf = state.v.reshape(bsz * nn, 3)
    tc = con.t[:, None]
    v_pt = vf[con.env * nn + con.a] * (1.0 - tc) + vf[con.env * nn + con.b] * tc
    omega_w = body_to_world(state.debris_omega, quat_to_matrix(state.debris_quat))
    v_rel = v_pt - state.debris_vel[con.env] - _cross(omega_w[con.env], con.r)
    approach = -_dot(v_rel, con.normal)
    return np.where(approach > model.contact.restitution_threshold, approach, 0.0)


def _per_sim_max(values: np.ndarray, env: np.ndarray, bsz: int) -> np.ndarray:
    """Largest of ``values`` (C,) per simulation (B,), 0 where a simulation has none."""
    out = np.zeros(bsz)
    if values.size:
        np.maximum.at(out, env, values)
    return out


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
    multiplier, its tangential slip over the step is undone (static friction); then
    ``CONTACT_ITERATIONS - 1`` more normal-only passes on the same points at their new depths
    (the normal multipliers add up, and dynamic friction below uses their sum). Velocities follow
    from positions. Velocity pass: the relative normal velocity is set to -e times its value
    before the step (restitution; zero for approach speeds below the threshold), and dynamic
    friction removes tangential relative velocity up to mu_d |f_n| dt; then
    ``CONTACT_ITERATIONS - 1`` more normal-only velocity passes. The debris takes every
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
    sid_c = state.shape_id[env]

    def gen_mass(d: np.ndarray, lever: np.ndarray = r, rot_pt: np.ndarray = rot_c) -> np.ndarray:
        """Point plus debris inverse mass along unit directions d (C, 3) [1/kg], with the lever
        arm from the debris' centre [m] (C, 3) and its attitude (C, 3, 3) at each point."""
        rd = _cross(lever, d)
        return con.w + inv_md_c + _dot(rd, _inv_inertia_world(rd, rot_pt, inv_i_c))

    def apply(
        flat: np.ndarray, imp: np.ndarray, lever: np.ndarray = r
    ) -> tuple[np.ndarray, np.ndarray]:
        """Impulse on each point (C, 3) to its nodes; its sum and its moment about the debris'
        centre through ``lever`` [m] (C, 3) per simulation."""
        np.add.at(flat, ia, w_to_a * imp)
        np.add.at(flat, ib_in, w_to_b * imp[inner])
        total = np.zeros((bsz, 3))
        moment = np.zeros((bsz, 3))
        np.add.at(total, env, imp)
        np.add.at(moment, env, _cross(lever, imp))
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
    xf = x.reshape(bsz * nn, 3)
    # Only where there was contact: renormalising an untouched attitude would change its last
    # bit, and a simulation must not depend on what else is in the batch.
    touched = np.bincount(env, minlength=bsz) > 0
    inv_dt2 = 1.0 / (dt * dt)
    force = np.zeros((con.env.shape[0], 3))
    lever, rot_now = r, rot
    for it in range(CONTACT_ITERATIONS):
        if it:
            # Jacobi again on the same points, normal only (static friction was settled by
            # the first pass): each point's correction is shared among the points on its
            # nodes (``Contacts.scale``), so one pass leaves part of the depth.
            rot_now = quat_to_matrix(quat)
            rot_it = rot_now[env]
            lever = xf[ia] * (1.0 - tc) + xf[ib] * tc - dpos[env]
            phi, grad = model.debris.query(sid_c, world_to_body(lever, rot_it))
            nrm_it = body_to_world(grad, rot_it)
            w_it = gen_mass(nrm_it, lever, rot_it)
            depth = np.maximum(model.kappa - phi, 0.0)
            dlam = con.scale * depth / (w_it + con.w / (model.omega_contact * dt) ** 2)
            dlam_n = dlam_n + dlam
            imp = dlam[:, None] * nrm_it
        total, moment = apply(xf, imp, lever)
        # The debris takes the opposite impulse: its velocity is the free-flight prediction
        # plus the correction over the step.
        dpos = dpos - total * inv_m_deb[:, None]
        dvel = dvel - total * (inv_m_deb / dt)[:, None]
        dtheta = -_inv_inertia_world(moment, rot_now, inv_inertia)
        quat = np.where(touched[:, None], rotate_quat_world(quat, dtheta), quat)
        omega_b = omega_b + world_to_body(dtheta / dt, rot_now)
        force += imp * inv_dt2
        debris_force -= total * inv_dt2
        debris_torque -= moment * inv_dt2
    tension = solve_net()  # the net's projection sits between the two contact passes
    v = (x - state.x) / dt

    # Velocity pass: restitution and dynamic friction (the attitude change of the position pass
    # is far below a degree, so the predicted frame is kept for the lever arms).
    vf = v.reshape(bsz * nn, 3)
    target = np.where(vn0 < -cp.restitution_threshold, -cp.restitution * vn0, 0.0)
    for it in range(CONTACT_ITERATIONS):
        omega_w = body_to_world(omega_b, rot)
        v_rel = vf[ia] * (1.0 - tc) + vf[ib] * tc - dvel[env] - _cross(omega_w[env], r)
        vn = _dot(v_rel, nrm)
        jn = con.scale * (target - vn) / w_n
        if it == 0:
            vt = v_rel - vn[:, None] * nrm
            vt_len = np.sqrt(_dot(vt, vt))
            tang = vt / np.where(vt_len > 0.0, vt_len, 1.0)[:, None]
            fn = np.maximum(dlam_n * inv_dt2, 0.0)
            jt = np.minimum(cp.mu_dynamic * fn * dt, con.scale * vt_len / gen_mass(tang))
            imp = jn[:, None] * nrm - jt[:, None] * tang
        else:
            # As many normal passes as the position level had, for the same reason: one
            # shared pass leaves part of the normal velocity, here of the position passes'
            # own push-out, which then flings the light nodes off the debris.
            imp = jn[:, None] * nrm
        total, moment = apply(vf, imp)
        dvel -= total * inv_m_deb[:, None]
        omega_b -= world_to_body(_inv_inertia_world(moment, rot, inv_inertia), rot)
        # The velocity pass's impulses act over the step: reported as forces, with the same
        # sign.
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
        # The static branch is a damper c = mu_s |F_N| / eps on the point's slip, which explicit
        # Euler keeps stable only for c w dt < 2: a 0.27 g node pressed with 0.3 N is past it at
        # 2e-6 s (a 0.3 g node pressed with 1 N chattered at up to 9 eps), and the thread points
        # that paper-d's spinning debris carries round in its first wrap reach c w dt = 14-17
        # (up to 6 N, ``train.bench_despin``). It is taken implicitly
        # (backward Euler on the slip the other forces would leave, whose fixed point, the
        # creep F_t / c, is the explicit one's), bounded by mu_s |F_N|.
        vt = v_rel - vn[:, None] * nrm
        vt_len = np.sqrt(_dot(vt, vt))
        cp = model.contact
        eps = cp.slip_speed
        acc = (force * model.inv_mass[None, :, None]).reshape(bsz * nn, 3)  # of the other forces
        a_pt = acc[ia] * (1.0 - tc) + acc[ib] * tc
        vt_next = vt + dt * (a_pt - _dot(a_pt, nrm)[:, None] * nrm)
        c_stick = cp.mu_static * np.abs(fn) / eps
        f_stick = (c_stick / (1.0 + c_stick * con.w * dt))[:, None] * vt_next
        f_len = np.sqrt(_dot(f_stick, f_stick))
        limit = cp.mu_static * np.abs(fn)
        f_stick *= np.where(f_len > limit, limit / np.where(f_len > 0.0, f_len, 1.0), 1.0)[:, None]
        f_slip = (cp.mu_dynamic * np.abs(fn) / np.maximum(vt_len, eps))[:, None] * vt
        contact_force = fn[:, None] * nrm - np.where((vt_len <= eps)[:, None], f_stick, f_slip)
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
        tension=tension,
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
