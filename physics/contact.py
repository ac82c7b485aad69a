"""Contact detection between the net and the debris, shared by both integrators.

Geometry. The debris is represented by a signed distance field (SDF) precomputed once per shape in
its principal body frame (``physics.debris``) and read by trilinear interpolation, the gradient of
the interpolant giving the normal. An SDF was chosen over mesh queries (closest triangle, ray
casts) because its per-step cost is a fixed handful of numpy calls per point whatever the mesh, it
gives a depth and not only a sign (a node that moved 1 mm into a 4 mm plate is pushed back out of
the side it entered, so nothing tunnels at the default step), and it handles non-convex meshes as
well as convex ones. Its error is bounded by the cell size (2.5 mm by default) at sharp edges,
where the interpolant rounds the edge; on faces it is exact to round-off.

Contact points. Every node is a contact point, and so are ``S`` points evenly spaced inside each
thread (``ContactParams.samples_per_thread``). A point inside a thread at barycentric position t
between end nodes a and b, ``p = (1 - t) x_a + t x_b``, hands its correction or force to a and b
with weights (1 - t) and t, and moves with effective inverse mass ``(1 - t)^2 w_a + t^2 w_b``. Node
contact alone lets a debris corner slip through a 4 cm cell while every node stays outside; with
thread points, an edge crossing a cell meets a thread within ``l0 / (S + 1)`` (1 cm by default) of
a contact point, so a wedge of half-angle theta enters at most ``l0 / (2 (S + 1) tan theta)``
before it is pushed back (5 mm for a right-angled edge; the threads then carry it).

Averaging. Where several contact points share a node (its own point and the thread points next to
it), each point's correction is scaled by ``1 / max(count_a, count_b)``, the number of active
points on its most shared node. Without it the corrections on that node add up and overshoot
(positions) or stiffen the contact (forces: n springs on one node raise both the contact frequency
and the damping ratio by sqrt(n), changing the restitution).

A thin broad phase (distance of each node to the debris centre against the shape's bounding
radius) keeps the narrow phase to the points that can touch: before contact it costs a few calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from physics.model import Model

__all__ = ["Contacts", "body_to_world", "detect", "world_to_body"]


@dataclass
class Contacts:
    """Active contact points of a batch, flattened over the batch (C contacts in all)."""

    env: np.ndarray
    """Simulation index of each contact, shape (C,), int."""
    a: np.ndarray
    """First owner node, shape (C,), int."""
    b: np.ndarray
    """Second owner node (equal to ``a`` for a node point), shape (C,), int."""
    t: np.ndarray
    """Barycentric weight of ``b`` (0 for a node point), shape (C,)."""
    p: np.ndarray
    """Contact point on the net, world frame [m], shape (C, 3)."""
    p_body: np.ndarray
    """The same point in the debris body frame [m], shape (C, 3)."""
    r: np.ndarray
    """Lever arm from the debris centre of mass to the point, world frame [m], shape (C, 3)."""
    normal: np.ndarray
    """Outward unit normal of the debris surface, world frame, shape (C, 3)."""
    depth: np.ndarray
    """Penetration kappa - phi [m] (> 0), shape (C,)."""
    w: np.ndarray
    """Effective inverse mass of the point (1 - t)^2 w_a + t^2 w_b [1/kg], shape (C,)."""
    scale: np.ndarray
    """Averaging factor 1 / max(count_a, count_b), shape (C,)."""
    is_node: np.ndarray
    """True for node points, False for points inside threads, shape (C,)."""

    @property
    def count(self) -> int:
        return int(self.env.shape[0])


# Row-wise products by einsum: one call instead of a dozen (the cost at small sizes is the call
# count), and each row's sum is computed alike whatever the number of rows, which keeps a
# simulation's result independent of the rest of the batch (no BLAS, whose blocking varies).


def world_to_body(d: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """R^T d for d (M, 3) and per-row rotations rot (M, 3, 3)."""
    return np.einsum("mji,mj->mi", rot, d)


def body_to_world(d: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """R d for d (M, 3) and per-row rotations rot (M, 3, 3)."""
    return np.einsum("mij,mj->mi", rot, d)


def detect(
    model: Model,
    x: np.ndarray,
    debris_pos: np.ndarray,
    rot: np.ndarray,
    shape_id: np.ndarray,
) -> Contacts:
    """Find the active contact points.

    Args:
        model: the static model.
        x: node positions [m], shape (B, N, 3).
        debris_pos: debris centre of mass [m], shape (B, 3).
        rot: debris rotation matrices body -> world, shape (B, 3, 3).
        shape_id: debris shape index per simulation, shape (B,).

    Returns:
        The contacts with phi < kappa, in a fixed order (by kind, then simulation, then point), so
        that a simulation's contacts come out the same whatever else is in the batch.
    """
    bsz, nn, _ = x.shape
    n = model.n
    kappa = model.kappa
    lib = model.debris
    radius = lib.bounding_radius[shape_id] + kappa  # (B,)
    rel = x - debris_pos[:, None, :]
    dist2 = np.einsum("bni,bni->bn", rel, rel)
    # A thread point is within reach only if one of its ends is within radius + half a thread
    # (1 % slack covers the residual strain).
    reach = radius + 0.505 * model.rest_length
    near = (dist2 < (reach * reach)[:, None]).reshape(bsz, n, n)
    node_hit = dist2 < (radius * radius)[:, None]
    env_n, node = np.nonzero(node_hit)
    s = model.sample_t.shape[0]
    if s:
        th = np.concatenate(
            [
                (near[:, :, :-1] | near[:, :, 1:]).reshape(bsz, -1),
                (near[:, :-1] | near[:, 1:]).reshape(bsz, -1),
            ],
            axis=1,
        )
        env_t, thread = np.nonzero(th)
        env_t = np.repeat(env_t, s)
        ea = np.repeat(model.edges[thread], s, axis=0)
        tt = np.tile(model.sample_t, thread.shape[0])
        env = np.concatenate([env_n, env_t])
        a = np.concatenate([node, ea[:, 0]])
        b = np.concatenate([node, ea[:, 1]])
        t = np.concatenate([np.zeros(node.shape[0]), tt])
    else:
        env, a, b, t = env_n, node, node, np.zeros(node.shape[0])
    if env.shape[0] == 0:
        return _empty()
    xf = x.reshape(bsz * nn, 3)
    ia, ib = env * nn + a, env * nn + b
    tc = t[:, None]
    p = xf[ia] * (1.0 - tc) + xf[ib] * tc
    rot_c = rot[env]
    rel_c = p - debris_pos[env]
    pb = world_to_body(rel_c, rot_c)
    sid = shape_id[env]
    # Second broad phase: only points within the mesh's own box (plus kappa) can touch. The
    # bounding sphere above passes about 35 candidates per contact; at large batches the
    # SDF query over all of them costs more than this filter.
    inbox = ((pb >= lib.mesh_lo[sid] - kappa) & (pb <= lib.mesh_hi[sid] + kappa)).all(axis=1)
    if not inbox.any():
        return _empty()
    env, a, b, t, ia, ib = env[inbox], a[inbox], b[inbox], t[inbox], ia[inbox], ib[inbox]
    p, pb, rel_c, rot_c, sid = p[inbox], pb[inbox], rel_c[inbox], rot_c[inbox], sid[inbox]
    phi, grad = lib.query(sid, pb)
    act = phi < kappa
    if not act.any():
        return _empty()
    env, a, b, t, ia, ib = env[act], a[act], b[act], t[act], ia[act], ib[act]
    p, pb, rel_c, rot_c, phi, grad = p[act], pb[act], rel_c[act], rot_c[act], phi[act], grad[act]
    normal = body_to_world(grad, rot_c)
    is_node = t == 0.0
    w_inv = model.inv_mass
    w = (1.0 - t) ** 2 * w_inv[a] + t**2 * w_inv[b]
    # Count active points per node; a node point counts once, a thread point on both ends.
    count = np.bincount(ia, minlength=bsz * nn) + np.bincount(ib[~is_node], minlength=bsz * nn)
    scale = 1.0 / np.maximum(count[ia], np.where(is_node, 0, count[ib]))
    return Contacts(
        env=env,
        a=a,
        b=b,
        t=t,
        p=p,
        p_body=pb,
        r=rel_c,
        normal=normal,
        depth=kappa - phi,
        w=w,
        scale=scale,
        is_node=is_node,
    )


def _empty() -> Contacts:
    z = np.zeros(0)
    zi = np.zeros(0, dtype=np.intp)
    z3 = np.zeros((0, 3))
    return Contacts(
        env=zi,
        a=zi,
        b=zi,
        t=z,
        p=z3,
        p_body=z3,
        r=z3,
        normal=z3,
        depth=z,
        w=z,
        scale=z,
        is_node=np.zeros(0, dtype=bool),
    )
