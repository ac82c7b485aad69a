"""Batch-wise measures of a capture: the paper's critical variables and a few of our own.

All functions take batch-first arrays and return one value (or row) per simulation.

Envelopment (our definition, the paper gives none): the fraction of ``n_dirs`` directions, evenly
spread on the sphere around the debris centre of mass, whose ray meets the net within
``bounding_radius + reach`` of the centre. A direction counts only if the net is close along it,
so a flat net far below the debris scores 0 even though it fills half the sky, a net draped over one
face scores about the solid angle of that face, and a net closed around the debris scores near 1.
The net is tested as the triangles of a coarse sub-grid (every ``stride``-th node, default 2:
8 x 8 quads for the 16 x 16 net), which costs (B, 128, 64) sign tests instead of (B, 900, 64); a
coarse triangle lies within a few millimetres of the threads it replaces when the net is wrapped.

Piercing is judged from the contact depths (``physics.simulate``): a corner of the debris may
poke into a 4 cm cell, as it would into a real net with 4 cm mesh, but a thread must never end up
inside the debris.
"""

from __future__ import annotations

import numpy as np

from physics.contact import detect
from physics.model import Model, State
from physics.rigid import quat_to_matrix

__all__ = [
    "actuator_min_distance",
    "collision_time_bound",
    "envelopment",
    "fibonacci_directions",
    "net_triangles",
    "opening_area",
    "penetration",
    "ray_hits",
    "relative_kinetic_energy",
    "thread_lengths",
    "thread_strain",
    "thread_stress",
]


def thread_lengths(model: Model, x: np.ndarray) -> np.ndarray:
    """Thread lengths [m], shape (B, T), from node positions x [m] (B, N, 3)."""
    d = x[:, model.edges[:, 1]] - x[:, model.edges[:, 0]]
    return np.sqrt(np.einsum("bti,bti->bt", d, d))


def thread_strain(model: Model, x: np.ndarray) -> np.ndarray:
    """Thread strain (L - l0) / l0 [-], shape (B, T); negative for slack threads."""
    return thread_lengths(model, x) / model.rest_length - 1.0


def thread_stress(model: Model, tension: np.ndarray) -> np.ndarray:
    """Axial stress of the threads [Pa] from their tensions [N], same shape: T / A."""
    return tension / model.net.area


def opening_area(model: Model, x: np.ndarray, *, axis: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Area of the quadrilateral of the four actuators [m^2], 3-D and projected.

    The 3-D area is the magnitude of the quadrilateral's vector area, half the cross product of its
    diagonals (exact for a planar quadrilateral, the area of its best projection otherwise); the
    projected area is its component along ``axis`` (z: the approach direction), unsigned.

    Returns:
        (area_3d, area_projected), shape (B,) each.
    """
    p = x[:, model.actuators]
    d1 = p[:, 2] - p[:, 0]
    d2 = p[:, 3] - p[:, 1]
    vec = 0.5 * np.cross(d1, d2)
    return np.sqrt(np.sum(vec * vec, axis=1)), np.abs(vec[:, axis])


def actuator_min_distance(model: Model, x: np.ndarray) -> np.ndarray:
    """Smallest distance between two actuators [m], shape (B,)."""
    p = x[:, model.actuators]
    d = p[:, :, None, :] - p[:, None, :, :]
    dist = np.sqrt(np.sum(d * d, axis=-1))
    iu = np.triu_indices(4, 1)
    return dist[:, iu[0], iu[1]].min(axis=1)


def fibonacci_directions(n: int) -> np.ndarray:
    """n unit vectors spread evenly on the sphere (Fibonacci lattice), shape (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def net_triangles(n: int, stride: int = 1) -> np.ndarray:
    """Node indices of the triangles of a (sub-)grid of the n x n net, shape (F, 3)."""
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    g = idx[:, None] * n + idx[None, :]
    a, b = g[:-1, :-1].ravel(), g[:-1, 1:].ravel()
    c, d = g[1:, 1:].ravel(), g[1:, :-1].ravel()
    return np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def ray_hits(
    tri: np.ndarray, origin: np.ndarray, dirs: np.ndarray, max_dist: np.ndarray
) -> np.ndarray:
    """Whether rays meet any triangle within a distance.

    Args:
        tri: triangle vertices [m], shape (B, F, 3, 3).
        origin: ray origins [m], shape (B, 3).
        dirs: unit ray directions, shape (D, 3) (shared) or (B, D, 3).
        max_dist: farthest hit that counts [m], shape (B,) or (B, D).

    Returns:
        hit, shape (B, D), bool.
    """
    a = tri[:, :, 0] - origin[:, None]
    b = tri[:, :, 1] - origin[:, None]
    c = tri[:, :, 2] - origin[:, None]
    # d is inside the cone of (a, b, c) iff its barycentric weights d.(b x c), d.(c x a),
    # d.(a x b) all share the sign of a.(b x c).
    bc, ca, ab = np.cross(b, c), np.cross(c, a), np.cross(a, b)
    det = np.einsum("bfi,bfi->bf", a, bc)
    # Distance along d to the triangle's plane: (a . m) / (d . m), m the plane normal.
    m = np.cross(b - a, c - a)
    # The four projections of every ray onto (b x c, c x a, a x b, m) in one matrix product
    # (four einsums over (B, F, D) took most of this function's time).
    vecs = np.stack([bc, ca, ab, m], axis=2)  # (B, F, 4, 3)
    if dirs.ndim == 2:
        proj = vecs @ dirs.T  # (B, F, 4, D)
    else:
        proj = vecs @ dirs.transpose(0, 2, 1)[:, None]
    det_d = det[..., None]
    wa, wb, wc, den = (proj[:, :, k] for k in range(4))
    inside = (wa * det_d >= 0) & (wb * det_d >= 0) & (wc * det_d >= 0) & (det_d != 0)
    num = np.einsum("bfi,bfi->bf", a, m)[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = num / den
    md = max_dist[:, None, None] if max_dist.ndim == 1 else max_dist[:, None, :]
    return (inside & (s >= 0) & (s <= md)).any(axis=1)


_DIRS_CACHE: dict[int, np.ndarray] = {}
_TRI_CACHE: dict[tuple[int, int], np.ndarray] = {}


def envelopment(
    model: Model,
    x: np.ndarray,
    debris_pos: np.ndarray,
    shape_id: np.ndarray,
    *,
    n_dirs: int = 64,
    stride: int = 2,
    reach: float = 0.02,
) -> np.ndarray:
    """Envelopment in [0, 1], shape (B,) (definition in the module docstring).

    Args:
        model: static model.
        x: node positions [m], shape (B, N, 3).
        debris_pos: debris centre of mass [m], shape (B, 3).
        shape_id: debris shape per simulation, shape (B,).
        n_dirs: number of sampled directions.
        stride: node stride of the coarse sub-grid.
        reach: how far beyond the debris' bounding radius the net still counts [m].
    """
    dirs = _DIRS_CACHE.setdefault(n_dirs, fibonacci_directions(n_dirs))
    tri_idx = _TRI_CACHE.setdefault((model.n, stride), net_triangles(model.n, stride))
    tri = x[:, tri_idx]
    max_dist = model.debris.bounding_radius[shape_id] + reach
    return ray_hits(tri, debris_pos, dirs, max_dist).mean(axis=1)


def penetration(model: Model, state: State) -> np.ndarray:
    """Deepest penetration of a net point (node or thread sample) into the debris [m], (B,).

    Measured on the state itself (after a step's contact correction), not on the step's
    prediction: a 25 ms step predicts a node up to v dt (1 cm at 0.4 m/s) inside a spinning
    debris before it pushes it out, which is no piercing. Zero where nothing penetrates.
    """
    con = detect(
        model, state.x, state.debris_pos, quat_to_matrix(state.debris_quat), state.shape_id
    )
    out = np.zeros(state.batch_size)
    if con.count:
        np.maximum.at(out, con.env, con.depth - model.kappa)
    return np.maximum(out, 0.0)


def relative_kinetic_energy(model: Model, state: State) -> np.ndarray:
    """Kinetic energy in the centre-of-mass frame of net, actuators and debris [J], shape (B,).

    sum_i m_i |v_i - v_c|^2 / 2 over the nodes (actuators included) and the debris centre, plus the
    debris' spin energy omega . I omega / 2 (body frame). Without thrust and external forces this
    is the energy available to any internal motion: threads (Kelvin-Voigt, tension only) and
    contacts (damped soft spheres, Coulomb friction) only dissipate it, and their stored elastic
    energy is negligible (T^2 / 2k: 4e-8 J per thread at 1 N).
    """
    m = model.mass
    md = model.debris.mass[state.shape_id]
    total = m.sum() + md
    p = np.einsum("n,bni->bi", m, state.v) + md[:, None] * state.debris_vel
    vc = p / total[:, None]
    dv = state.v - vc[:, None]
    ddv = state.debris_vel - vc
    ke_nodes = 0.5 * np.einsum("n,bni,bni->b", m, dv, dv)
    ke_debris = 0.5 * md * np.einsum("bi,bi->b", ddv, ddv)
    inertia = model.debris.inertia[state.shape_id]
    ke_spin = 0.5 * np.einsum("bi,bi,bi->b", inertia, state.debris_omega, state.debris_omega)
    return ke_nodes + ke_debris + ke_spin


def collision_time_bound(model: Model, state: State, *, distance: float) -> np.ndarray:
    """Earliest time [s], shape (B,), at which two actuators could come within ``distance`` [m]
    of each other without thrust, from energy alone.

    Without thrust the centre-of-mass kinetic energy E (``relative_kinetic_energy``) can only
    fall, so two actuators of mass m_i, m_j close at most at v_i + v_j with
    m_i v_i^2 / 2 + m_j v_j^2 / 2 <= E, i.e. sqrt(2 E (1 / m_i + 1 / m_j)); the pair that starts
    closest needs at least (d_ij - distance) / that speed. A lower bound: the actual closing is
    slower, since the threads hand only part of the energy to the actuators and not at once.
    """
    if not (np.isfinite(distance) and distance > 0):
        raise ValueError(f"distance: must be a finite length > 0 m, got {distance!r}")
    e = relative_kinetic_energy(model, state)
    p = state.x[:, model.actuators]
    m = model.mass[model.actuators]
    iu = np.triu_indices(4, 1)
    gap = np.sqrt(np.sum((p[:, iu[0]] - p[:, iu[1]]) ** 2, axis=-1)) - distance  # (B, 6)
    speed = np.sqrt(2.0 * e[:, None] * (1.0 / m[iu[0]] + 1.0 / m[iu[1]]))
    t = np.divide(gap, speed, out=np.full_like(gap, np.inf), where=speed > 0)
    return np.where(gap.min(axis=1) <= 0.0, 0.0, t.min(axis=1))
