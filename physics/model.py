"""Static model of the capture system and its changing state.

The model (topology, rest lengths, stiffness, masses, contact constants, debris shapes) never
changes during a simulation; the :class:`State` holds everything that does, batch first: B
independent simulations share one model and are stepped together.

Net layout: an n x n grid of nodes, node ``i = row * n + col`` at
``(col * l0 - side / 2, row * l0 - side / 2, 0)`` in the net's initial frame. Threads are stored by
direction: the ``n * (n - 1)`` horizontal threads (row, col)-(row, col + 1) first, then the
``(n - 1) * n`` vertical threads (row, col)-(row + 1, col), each block row-major. The four
actuators are the corners, counter-clockwise about +z seen from above:
``(0, 0), (0, n - 1), (n - 1, n - 1), (n - 1, 0)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from physics.debris import DebrisLibrary, DebrisShape
from physics.params import ContactParams, HookParams, NetParams

__all__ = ["Model", "State", "ThreadBand", "build_model"]


@dataclass(frozen=True, eq=False)
class Model:
    """Everything that stays fixed while the system moves.

    Build it with :func:`build_model`. Arrays are read-only.
    """

    net: NetParams
    contact: ContactParams
    hooks: HookParams
    debris: DebrisLibrary
    n: int
    """Nodes per side."""
    mass: np.ndarray
    """Node masses [kg], shape (N,), N = n * n; the corners hold the actuator mass."""
    inv_mass: np.ndarray
    """Inverse node masses [1/kg], shape (N,)."""
    actuators: np.ndarray
    """Node indices of the four actuators, shape (4,), counter-clockwise about +z."""
    edges: np.ndarray
    """Thread end nodes, shape (T, 2), T = 2 n (n - 1); horizontal block first."""
    rest_positions: np.ndarray
    """Flat deployed node positions [m], shape (N, 3), centred on the origin, z = 0."""
    node_stiffness: np.ndarray
    """Soft-sphere stiffness K_i of each node (eq. 5) [N/m], shape (N,)."""
    omega_contact: float
    """Contact frequency v_max / (0.01 kappa) [rad/s]: K = m omega^2 for any contact point."""
    zeta_contact: float
    """Contact damping ratio from the restitution (eq. 6): -ln e / sqrt(pi^2 + ln^2 e)."""
    sample_t: np.ndarray
    """Barycentric positions of the contact samples inside a thread, shape (S,), in (0, 1)."""
    edge_threads: np.ndarray = field(repr=False)
    """Thread indices along each boundary edge, shape (4, n - 1): bottom (actuators 0-1), top
    (3-2), right (1-2), left (0-3)."""
    band: ThreadBand = field(repr=False)
    """Sparsity of the threads' constraint matrix, for the XPBD direct solve."""

    @property
    def num_nodes(self) -> int:
        return self.n * self.n

    @property
    def num_threads(self) -> int:
        return 2 * self.n * (self.n - 1)

    @property
    def stiffness(self) -> float:
        """Thread stiffness k [N/m]."""
        return self.net.stiffness

    @property
    def damping(self) -> float:
        """Thread damping c [N s/m]."""
        return self.net.damping

    @property
    def rest_length(self) -> float:
        return self.net.rest_length

    @property
    def kappa(self) -> float:
        """Contact radius [m]."""
        return self.net.contact_radius

    def reference_dt_max(self) -> float:
        """Largest stable step of the explicit reference integrator [s].

        The stiffest mode is a light node between taut threads: omega^2 = 4 k / m_min plus the
        contact omega^2 (the threads of each direction act along one axis on an axis-aligned grid).
        Its damping ratio is zeta = 2 c / (m_min omega). Symplectic Euler on a damped oscillator is
        stable for h omega < 2 (sqrt(1 + zeta^2) - zeta) (Jury's criterion on its 2 x 2 map).
        Static friction, a damper mu_s |F_N| / eps on the slip whose stiffness grows with the
        load, sets no limit: the reference takes it implicitly.
        """
        m_min = float(self.mass.min())
        omega2 = 4.0 * self.stiffness / m_min + self.omega_contact**2
        omega = float(np.sqrt(omega2))
        zeta = 2.0 * self.damping / (m_min * omega)
        return 2.0 * (np.sqrt(1.0 + zeta * zeta) - zeta) / omega


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def build_model(
    debris: DebrisLibrary | Sequence[DebrisShape] | DebrisShape,
    *,
    net: NetParams | None = None,
    contact: ContactParams | None = None,
    hooks: HookParams | None = None,
) -> Model:
    """Build the static model from parameters and one or more debris shapes."""
    for key, value, cls in (("net", net, NetParams), ("contact", contact, ContactParams),
                            ("hooks", hooks, HookParams)):  # fmt: skip
        if value is not None and not isinstance(value, cls):
            raise ValueError(f"{key}: must be a physics.{cls.__name__} or None, got {value!r}")
    net = net or NetParams()
    contact = contact or ContactParams()
    hooks = hooks or HookParams()
    if isinstance(debris, DebrisShape):
        debris = [debris]
    lib = debris if isinstance(debris, DebrisLibrary) else DebrisLibrary(debris)
    n = net.nodes_per_side
    if n < 2:
        raise ValueError(f"net.side: the net needs at least 2 nodes per side, got {n}")
    idx = np.arange(n * n).reshape(n, n)
    h_edges = np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], axis=1)
    v_edges = np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], axis=1)
    edges = np.concatenate([h_edges, v_edges], axis=0)

    # Lumped masses: each thread gives half of its mass to each end.
    mass = np.zeros(n * n)
    np.add.at(mass, edges.ravel(), 0.5 * net.thread_mass)
    actuators = np.array([idx[0, 0], idx[0, n - 1], idx[n - 1, n - 1], idx[n - 1, 0]])
    mass[actuators] = net.actuator_mass
    inv_mass = 1.0 / mass

    l0 = net.rest_length
    cols, rows = np.meshgrid(np.arange(n), np.arange(n))
    rest = np.stack(
        [cols.ravel() * l0 - net.side / 2, rows.ravel() * l0 - net.side / 2, np.zeros(n * n)],
        axis=1,
    )
    omega_c = contact.v_max / (0.01 * net.contact_radius)
    ln_e = np.log(contact.restitution)
    zeta_c = float(-ln_e / np.sqrt(np.pi**2 + ln_e**2))
    s = contact.samples_per_thread
    sample_t = np.arange(1, s + 1, dtype=float) / (s + 1)
    return Model(
        net=net,
        contact=contact,
        hooks=hooks,
        debris=lib,
        n=n,
        mass=_readonly(mass),
        inv_mass=_readonly(inv_mass),
        actuators=_readonly(actuators),
        edges=_readonly(edges),
        rest_positions=_readonly(rest),
        node_stiffness=_readonly(mass * omega_c**2),
        omega_contact=float(omega_c),
        zeta_contact=zeta_c,
        sample_t=_readonly(sample_t),
        edge_threads=_readonly(_edge_threads(n)),
        band=_thread_band(n, edges, inv_mass),
    )


@dataclass(frozen=True, eq=False)
class ThreadBand:
    """Banded layout of the threads' constraint matrix A = J M^-1 J^T (T x T), fixed by topology.

    Entry (e, f) is nonzero only when threads e and f share a node. Ordered layer by layer (the
    horizontal threads of row r, then the vertical threads from row r to r + 1), two threads
    sharing a node are at most ``kd = 2 n - 1`` apart (a vertical thread and the next one up, a
    layer of 2 n - 1 threads between them), so A is banded: a Cholesky factorisation costs
    O(T kd^2) and its storage O(T kd), against O(T^3) dense. (A layered order cannot do better:
    each layer holds 2 n - 1 threads.)

    Storage: LAPACK's lower band form, transposed so that one simulation's (T, kd + 1) C-ordered
    block is the Fortran (kd + 1, T) array that ``dpbsv`` takes without a copy.
    """

    kd: int
    """Half-bandwidth."""
    order: np.ndarray
    """Band position of each thread (``model.edges`` order), shape (T,), a permutation."""
    inverse: np.ndarray
    """The thread at each band position, shape (T,): the inverse permutation of ``order``."""
    pair_e: np.ndarray
    """First thread of each pair of threads sharing a node, shape (P,); later in band order.
    Pairs are ordered as ``physics.solvers._pair_dots`` computes them."""
    pair_f: np.ndarray
    """Second thread of each pair, shape (P,)."""
    pair_coef: np.ndarray
    """sigma_e sigma_f / m of the shared node [1/kg], shape (P,): sigma is +1 at a thread's second
    end and -1 at its first, so A_ef = pair_coef (u_e . u_f)."""
    flat_pair: np.ndarray
    """Index of A_ef in the flattened (T, kd + 1) band block, shape (P,)."""
    flat_diag: np.ndarray
    """Index of A_ee in the flattened band block, shape (T,), in ``model.edges`` order."""
    diag: np.ndarray
    """A_ee = 1 / m_a + 1 / m_b [1/kg], shape (T,), in ``model.edges`` order."""


def _thread_band(n: int, edges: np.ndarray, inv_mass: np.ndarray) -> ThreadBand:
    nh = n * (n - 1)
    order = np.empty(len(edges), dtype=np.intp)
    k = 0
    for r in range(n):
        order[r * (n - 1) : (r + 1) * (n - 1)] = np.arange(k, k + n - 1)
        k += n - 1
        if r < n - 1:
            order[nh + r * n : nh + (r + 1) * n] = np.arange(k, k + n)
            k += n

    # Pairs of threads sharing a node, in the order of the six slice products of
    # ``physics.solvers._pair_dots`` (each block row-major over its slice): left-right
    # horizontal, down-up vertical, then (left, down), (left, up), (right, down), (right, up).
    # sigma is +1 at a thread's second end (the node is its b end) and -1 at its first.
    def h(r: int, c: int) -> int:
        return r * (n - 1) + c

    def v(r: int, c: int) -> int:
        return nh + r * n + c

    blocks = (
        ((range(n), range(1, n - 1)), lambda r, c: (h(r, c - 1), h(r, c)), -1.0),
        ((range(1, n - 1), range(n)), lambda r, c: (v(r - 1, c), v(r, c)), -1.0),
        ((range(1, n), range(1, n)), lambda r, c: (h(r, c - 1), v(r - 1, c)), 1.0),
        ((range(n - 1), range(1, n)), lambda r, c: (h(r, c - 1), v(r, c)), -1.0),
        ((range(1, n), range(n - 1)), lambda r, c: (h(r, c), v(r - 1, c)), -1.0),
        ((range(n - 1), range(n - 1)), lambda r, c: (h(r, c), v(r, c)), 1.0),
    )
    pe, pf, coef = [], [], []
    for (rows, cols), threads, sign in blocks:
        for r in rows:
            for c in cols:
                e, f = threads(r, c)
                first, second = (e, f) if order[e] > order[f] else (f, e)
                pe.append(first)
                pf.append(second)
                coef.append(sign * inv_mass[r * n + c])
    pair_e = np.array(pe, dtype=np.intp)
    pair_f = np.array(pf, dtype=np.intp)
    gap = order[pair_e] - order[pair_f]
    kd = max(int(gap.max()) if len(gap) else 0, 1)
    return ThreadBand(
        kd=kd,
        order=_readonly(order),
        inverse=_readonly(np.argsort(order)),
        pair_e=_readonly(pair_e),
        pair_f=_readonly(pair_f),
        pair_coef=_readonly(np.array(coef)),
        flat_pair=_readonly(order[pair_f] * (kd + 1) + gap),
        flat_diag=_readonly(order * (kd + 1)),
        diag=_readonly(inv_mass[edges[:, 0]] + inv_mass[edges[:, 1]]),
    )


def _edge_threads(n: int) -> np.ndarray:
    nh = n * (n - 1)
    c = np.arange(n - 1)
    bottom = c  # row 0, between actuators 0 and 1
    top = (n - 1) * (n - 1) + c  # row n - 1, actuators 3 and 2
    left = nh + c * n  # column 0, actuators 0 and 3
    right = nh + c * n + (n - 1)  # column n - 1, actuators 1 and 2
    return np.stack([bottom, top, right, left])


@dataclass
class State:
    """The changing part of B simulations, batch first.

    A solver never modifies its input state; it returns a new one.
    """

    x: np.ndarray
    """Node positions [m], shape (B, N, 3)."""
    v: np.ndarray
    """Node velocities [m/s], shape (B, N, 3)."""
    debris_pos: np.ndarray
    """Debris centre of mass [m], shape (B, 3)."""
    debris_vel: np.ndarray
    """Debris centre-of-mass velocity [m/s], shape (B, 3)."""
    debris_quat: np.ndarray
    """Debris attitude, unit quaternion (w, x, y, z) rotating body to world, shape (B, 4)."""
    debris_omega: np.ndarray
    """Debris angular velocity in the body (principal) frame [rad/s], shape (B, 3)."""
    shape_id: np.ndarray
    """Index of each simulation's debris in the model's library, shape (B,), int."""
    t: np.ndarray
    """Simulated time [s], shape (B,)."""
    tension: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    """Thread tensions [N] of the step that led to this state, shape (B, T); zeros when not
    given (a state at rest). XPBD reads them to choose how to linearise each thread."""

    def __post_init__(self) -> None:
        if self.tension.size == 0:
            n = math.isqrt(self.x.shape[1])
            self.tension = np.zeros((self.x.shape[0], 2 * n * (n - 1)))

    @property
    def batch_size(self) -> int:
        return int(self.x.shape[0])

    def copy(self) -> State:
        return State(**{k: np.array(v, copy=True) for k, v in self.__dict__.items()})

    def select(self, index: np.ndarray | slice | int) -> State:
        """Sub-batch of the given simulations (always keeps the batch dimension)."""
        if isinstance(index, int | np.integer):
            index = slice(int(index), int(index) + 1)
        return State(**{k: np.array(v[index], copy=True) for k, v in self.__dict__.items()})

    def assign(self, index: np.ndarray | slice | int, other: State) -> None:
        """Overwrite the simulations ``index`` with ``other`` (same sub-batch size), in place."""
        if isinstance(index, int | np.integer):
            index = slice(int(index), int(index) + 1)
        for k, v in self.__dict__.items():
            v[index] = getattr(other, k)

    @staticmethod
    def concatenate(states: Sequence[State]) -> State:
        keys = states[0].__dict__.keys()
        return State(**{k: np.concatenate([getattr(s, k) for s in states]) for k in keys})

    def finite(self) -> np.ndarray:
        """Per simulation: are all positions and velocities finite? shape (B,), bool."""
        ok = np.isfinite(self.x).all(axis=(1, 2)) & np.isfinite(self.v).all(axis=(1, 2))
        for a in (self.debris_pos, self.debris_vel, self.debris_quat, self.debris_omega):
            ok &= np.isfinite(a).all(axis=1)
        return ok
