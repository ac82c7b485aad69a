"""Rigid debris shapes: mass properties, principal body frame and a signed distance field.

The captured object of the net-capture problem (after Ru et al., Aerospace 2022) is an
irregular rigid body that fits a 5 cm x 13 cm x 10 cm box and has mass 308.7747 g. The paper
does not give the shape, so :func:`random_debris` draws one: the convex hull of ``n_points``
uniform random points in the box, rescaled per axis so that the hull spans the box exactly.
We *keep the mass and the box and let the density follow*: with the default 30 points the
rescaled hull has a volume of about 255-470 cm^3 (median ~330 cm^3 over seeds 0-39), so the
uniform density comes out at about 650-1200 kg/m^3 (median ~930 kg/m^3); the inertia then
follows from the shape. (Without the rescaling a 30-point hull spans only ~94 % of each edge and
has ~270-310 cm^3; spanning the box is what "fits 5 x 13 x 10 cm" asks for.)

Every shape is expressed in its principal body frame: origin at the centre of mass, axes along
the principal axes of inertia, so the body inertia tensor is ``diag(inertia)``.

Contact detection queries a signed distance field (SDF) of each shape in its body frame at up to
a few thousand points per physics step. The SDF is sampled once per shape on a regular grid
(:class:`SDFGrid`, negative inside) and :class:`DebrisLibrary` stacks K grids into one flat array
so that :meth:`DebrisLibrary.query` is a fixed handful of elementwise numpy calls (trilinear
interpolation plus its analytic gradient) with no Python loop over points or shapes.

Units are SI throughout: metres, kilograms, seconds. Mesh files must be in metres.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from physics.params import check_seed

__all__ = [
    "DEFAULT_BOX",
    "DEFAULT_MASS",
    "DebrisLibrary",
    "DebrisShape",
    "SDFGrid",
    "box_debris",
    "debris_from_mesh",
    "random_debris",
]

DEFAULT_BOX: tuple[float, float, float] = (0.05, 0.13, 0.10)
"""Edge lengths [m] of the box the paper's debris fits in (5 cm x 13 cm x 10 cm)."""

DEFAULT_MASS: float = 0.3087747
"""Mass [kg] of the paper's debris (308.7747 g)."""

# Grid margin beyond the mesh's bounding box on every side: a fixed 5 mm (so points up to ~5 mm
# outside the surface, i.e. well beyond the 1 mm thread radius, get interpolated values) plus 3
# cells (so the 8-corner stencil of such points never touches the grid boundary).
_MARGIN_CELLS = 3
_MARGIN_ABS = 0.005  # [m]

# Refuse grids larger than this many samples: a mesh given in millimetres (a 50 mm part read as
# 50 m) would otherwise try to allocate gigabytes before anything could tell the user.
_MAX_GRID_POINTS = 20_000_000

# Working-set size (number of point-feature pairs) per chunk of the vectorised distance code:
# ~16 MB per float64 temporary keeps the precompute cache- and memory-friendly.
_CHUNK_PAIRS = 2_000_000

# Gradients of the interpolant with a norm below this (dimensionless slope; a true SDF has slope
# 1) are considered undefined (medial axis, e.g. the centre of a box) and replaced by p/|p|.
_GRAD_EPS = 1e-6


@dataclass(frozen=True)
class SDFGrid:
    """Signed distance samples of one shape on a regular body-frame grid.

    Attributes:
        origin: body-frame position of ``values[0, 0, 0]`` [m], shape (3,).
        spacing: cell size [m] (equal along all axes).
        values: signed distance [m], NEGATIVE inside, shape (nx, ny, nz), float64; sample
            ``values[i, j, k]`` is at ``origin + spacing * (i, j, k)``.
    """

    origin: np.ndarray
    spacing: float
    values: np.ndarray

    @property
    def lo(self) -> np.ndarray:
        """Lower corner of the grid box [m], shape (3,)."""
        return self.origin

    @property
    def hi(self) -> np.ndarray:
        """Upper corner of the grid box [m], shape (3,)."""
        return self.origin + self.spacing * (np.asarray(self.values.shape, dtype=np.float64) - 1.0)


@dataclass(frozen=True)
class DebrisShape:
    """A rigid debris shape in its principal body frame.

    Attributes:
        mesh: watertight triangle mesh in the principal body frame (origin at the centre of
            mass, axes = principal axes); ``mesh.density`` is set so that ``mesh.mass == mass``.
        mass: mass [kg].
        inertia: principal moments of inertia [kg m^2], shape (3,); the body inertia tensor is
            ``diag(inertia)``. ``inertia[i]`` is the moment about body axis i.
        vertices: mesh vertices in the body frame [m], shape (V, 3), read-only.
        bounding_radius: max vertex distance from the centre of mass [m].
        sdf: signed distance grid of the mesh in the body frame.
        name: human-readable label.
        source_transform: homogeneous transform, shape (4, 4), mapping body-frame coordinates
            [m] to the frame the shape was given/generated in: ``x_src = R @ x_body + c``. Extra
            field (not needed by the physics); lets callers map results back to the input mesh.
    """

    mesh: trimesh.Trimesh
    mass: float
    inertia: np.ndarray
    vertices: np.ndarray
    bounding_radius: float
    sdf: SDFGrid
    name: str
    source_transform: np.ndarray | None = None

    @property
    def volume(self) -> float:
        """Volume [m^3]."""
        return float(self.mesh.volume)

    @property
    def density(self) -> float:
        """Uniform density [kg/m^3] implied by mass and volume."""
        return self.mass / self.volume


# --------------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------------


def _positive_finite(value: object, field: str, unit: str) -> float:
    """Return ``value`` as a float, or raise ValueError naming ``field`` unless it is > 0."""
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{field}: must be > 0 {unit} and finite, got {value!r}") from None
    if not (math.isfinite(x) and x > 0.0):
        raise ValueError(f"{field}: must be > 0 {unit} and finite, got {value!r}")
    return x


def _load_mesh(mesh_or_path: object) -> tuple[trimesh.Trimesh, str]:
    """Load/copy the input into a fresh Trimesh; return it with a default name."""
    if isinstance(mesh_or_path, trimesh.Trimesh):
        # Copy: we translate/rotate the mesh and must not mutate the caller's object.
        return mesh_or_path.copy(), "mesh"
    if not isinstance(mesh_or_path, (str, os.PathLike)):
        raise ValueError(
            "debris_mesh: must be a trimesh.Trimesh or a path (str | os.PathLike) to an "
            f"STL/OBJ/PLY file, got {type(mesh_or_path).__name__}"
        )
    path = os.fspath(mesh_or_path)
    stem = os.path.splitext(os.path.basename(path))[0] or "mesh"
    if not os.path.isfile(path):
        what = "a directory, not a file" if os.path.isdir(path) else "no such file"
        raise ValueError(f"debris_mesh: cannot read file {path!r}: {what}")
    try:
        # force="mesh" concatenates scenes into one Trimesh; anything trimesh raises on a garbage
        # file (struct errors, KeyError, index errors, ...) is an input problem, not a bug here.
        loaded = trimesh.load(path, force="mesh")
    except Exception as exc:
        raise ValueError(
            f"debris_mesh: cannot read file {path!r}: {type(exc).__name__}: {exc}"
        ) from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"debris_mesh: cannot read file {path!r}: no triangles found")
    return loaded, stem


def _validate_mesh(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Check that the mesh bounds a positive volume; fix an inverted winding in place."""
    if len(mesh.faces) == 0:
        raise ValueError("debris_mesh: mesh has no faces")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError("debris_mesh: vertices must be finite")
    # Meshes built with process=False (or from unindexed soups) need coincident vertices merged
    # before the watertight test means anything.
    mesh.merge_vertices()
    if not mesh.is_watertight:
        # Count what breaks it: edges of one face (holes) and edges of more than two faces (a
        # flat or self-touching surface, whose coincident vertices the merge above joined).
        _, uses = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
        n_open, n_shared = int(np.sum(uses == 1)), int(np.sum(uses > 2))
        raise ValueError(
            f"debris_mesh: mesh is not watertight ({n_open} boundary edges, {n_shared} edges of "
            f"more than two faces, {len(mesh.faces)} faces); a closed 2-manifold surface is "
            "required"
        )
    if not mesh.is_winding_consistent:
        raise ValueError("debris_mesh: face winding is inconsistent; orient the faces coherently")
    with np.errstate(invalid="ignore", divide="ignore"):
        # trimesh divides by the volume for the centre of mass; a flat mesh is reported below.
        volume = float(mesh.volume)
    if volume < 0.0:
        # Watertight and consistent but inside-out: flipping every face is the exact fix.
        mesh.invert()
        volume = -volume
    scale = float(np.max(mesh.extents))
    # Relative threshold: a flat (double-sided) surface yields |volume| ~ rounding, not 0.0.
    if not (math.isfinite(volume) and volume > 1e-9 * scale**3):
        raise ValueError(f"debris_mesh: volume must be > 0 m^3, got {volume:.6g} m^3")
    return mesh


# --------------------------------------------------------------------------------------------
# Principal frame
# --------------------------------------------------------------------------------------------


def _principal_frame(mesh: trimesh.Trimesh, mass: float) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Move ``mesh`` (in place) to its principal frame; return it and the body->source transform."""
    mesh.density = mass / float(mesh.volume)
    com = np.array(mesh.center_mass, dtype=np.float64)
    inertia = np.array(mesh.moment_inertia, dtype=np.float64)  # about the centre of mass
    off_diag = inertia - np.diag(np.diag(inertia))
    if np.max(np.abs(off_diag)) <= 1e-12 * np.max(np.abs(np.diag(inertia))):
        # Already principal (e.g. an axis-aligned box): keep the input axes. eigh on a
        # (near-)degenerate tensor such as a cube's would return an arbitrary rotation.
        rot = np.eye(3)
    else:
        _, rot = np.linalg.eigh(inertia)  # columns = principal axes, ascending moments
        # Canonical signs (largest component of each axis positive) so the frame does not depend
        # on LAPACK's arbitrary eigenvector signs; then force a proper rotation (det +1).
        big = np.argmax(np.abs(rot), axis=0)
        rot = rot * np.sign(rot[big, np.arange(3)])
        if np.linalg.det(rot) < 0.0:
            rot[:, 2] = -rot[:, 2]
    to_body = np.eye(4)
    to_body[:3, :3] = rot.T
    to_body[:3, 3] = -rot.T @ com
    mesh.apply_transform(to_body)
    to_source = np.eye(4)
    to_source[:3, :3] = rot
    to_source[:3, 3] = com
    return mesh, to_source


# --------------------------------------------------------------------------------------------
# Signed distance precompute
# --------------------------------------------------------------------------------------------


def _grid_for(lo: np.ndarray, hi: np.ndarray, spacing: float) -> tuple[np.ndarray, tuple[int, ...]]:
    """Grid origin [m], shape (3,), and dims covering [lo, hi] plus the margin on each side."""
    margin = _MARGIN_CELLS * spacing + _MARGIN_ABS
    origin = lo - margin
    # The tiny slack keeps an exact multiple from gaining a spurious extra cell through rounding.
    dims = tuple(int(n) + 1 for n in np.ceil((hi - lo + 2.0 * margin) / spacing - 1e-9))
    n_total = dims[0] * dims[1] * dims[2]
    if n_total > _MAX_GRID_POINTS:
        raise ValueError(
            f"sdf_spacing: grid would have {n_total} points (> {_MAX_GRID_POINTS}) for a mesh "
            f"of extent {np.round(hi - lo, 6).tolist()} m; increase sdf_spacing or check the mesh "
            "is in metres"
        )
    return origin, dims


def _unsigned_distance(points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """Exact distance [m], shape (N,), from points [m], shape (N, 3), to the mesh surface.

    The closest point on a triangle lies in its interior (then the distance is the plane
    distance and the projection is inside the triangle) or on one of its edges, so the distance
    to the surface is the min over unique edges and over faces whose interior contains the
    projection. Both are evaluated for all point-feature pairs with matmuls (expanded squares),
    then the chosen edge is re-evaluated with explicit differences: the expansion loses about
    sqrt(eps) * size (~1e-9 m) to cancellation near the surface, the re-evaluation does not.
    """
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    edges = np.asarray(mesh.edges_unique)
    ea = verts[edges[:, 0]]  # edge start [m], (E, 3)
    ev = verts[edges[:, 1]] - ea  # edge vector [m], (E, 3)
    ee = np.einsum("ij,ij->i", ev, ev)
    ae = np.einsum("ij,ij->i", ea, ev)
    aa = np.einsum("ij,ij->i", ea, ea)

    tri = np.asarray(mesh.triangles, dtype=np.float64)  # (F, 3, 3)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    # In-plane inward normals of the 3 edges (counter-clockwise seen from outside): a point
    # projects inside the triangle iff it is on the non-negative side of all three.
    inward = np.cross(normal[:, None, :], np.roll(tri, -1, axis=1) - tri)  # (F, 3, 3)
    n_faces = len(tri)
    # One matmul gives the plane distance and the three edge tests: columns (F, 4).
    face_dirs = np.concatenate([normal[:, None, :], inward], axis=1).reshape(-1, 3)  # (4F, 3)
    face_offs = np.concatenate(
        [np.einsum("ij,ij->i", normal, tri[:, 0])[:, None], np.einsum("fij,fij->fi", inward, tri)],
        axis=1,
    ).reshape(-1)  # (4F,)

    out = np.empty(len(points))
    chunk = max(1, _CHUNK_PAIRS // (len(edges) + 4 * n_faces))
    for start in range(0, len(points), chunk):
        p = points[start : start + chunk]
        pe = p @ ev.T
        t = np.clip((pe - ae) / ee, 0.0, 1.0)
        pp = np.einsum("ij,ij->i", p, p)[:, None]
        d2e = pp - 2.0 * (p @ ea.T) + aa - 2.0 * t * (pe - ae) + t * t * ee
        best = np.argmin(d2e, axis=1)
        rows = np.arange(len(p))
        tb = t[rows, best][:, None]
        diff = p - (ea[best] + tb * ev[best])
        d2_edge = np.einsum("ij,ij->i", diff, diff)

        w = (p @ face_dirs.T - face_offs).reshape(len(p), n_faces, 4)
        inside = np.all(w[:, :, 1:] >= 0.0, axis=2)
        d2_face = np.min(np.where(inside, w[:, :, 0] ** 2, np.inf), axis=1)
        out[start : start + chunk] = np.sqrt(np.minimum(d2_edge, d2_face))
    return out


def _convex_sdf(points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """Exact signed distance [m], shape (N,), of a CONVEX mesh at points [m], shape (N, 3)."""
    normal = np.asarray(mesh.face_normals, dtype=np.float64)
    offset = np.einsum("ij,ij->i", normal, mesh.triangles[:, 0])
    # Inside a convex polytope the distance to the boundary is the distance to the nearest face
    # plane, so max over planes of (n.x - d) is the exact (negative) SDF there. Outside it is only
    # a lower bound, so exterior points get the exact surface distance instead.
    phi = np.empty(len(points))
    chunk = max(1, _CHUNK_PAIRS // len(normal))
    for start in range(0, len(points), chunk):
        phi[start : start + chunk] = np.max(points[start : start + chunk] @ normal.T - offset, 1)
    outside = phi > 0.0
    phi[outside] = _unsigned_distance(points[outside], mesh)
    return phi


def _general_sdf(points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """Exact signed distance [m], shape (N,), of any watertight mesh at points [m], (N, 3)."""
    # Our vectorised distance costs O(N * (E + F)); for big meshes trimesh's rtree-accelerated
    # closest-point search wins.
    if len(mesh.faces) <= 2000:
        dist = _unsigned_distance(points, mesh)
    else:
        _, dist, _ = trimesh.proximity.closest_point(mesh, points)
        dist = np.asarray(dist, dtype=np.float64)
    inside = np.asarray(mesh.contains(points), dtype=bool)
    return np.where(inside, -dist, dist)


def _compute_sdf(mesh: trimesh.Trimesh, spacing: float, *, convex: bool) -> SDFGrid:
    lo, hi = (np.asarray(b, dtype=np.float64) for b in mesh.bounds)
    origin, dims = _grid_for(lo, hi, spacing)
    axes = [origin[i] + spacing * np.arange(dims[i]) for i in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    phi = _convex_sdf(points, mesh) if convex else _general_sdf(points, mesh)
    if not (phi < 0.0).any():
        # Trilinear interpolation between nodes that are all outside is positive everywhere:
        # the debris would read as outside and the net would pass through it without a word.
        raise ValueError(
            f"sdf_spacing: no node of the signed-distance grid lies inside the debris at "
            f"{spacing} m (its extent {np.round(hi - lo, 6).tolist()} m): it would read as "
            f"outside everywhere; use a spacing below its thinnest part (the grid's default is "
            "0.0025 m)"
        )
    values = phi.reshape(dims)
    values.setflags(write=False)
    origin.setflags(write=False)
    return SDFGrid(origin=origin, spacing=float(spacing), values=values)


def _build_shape(
    mesh: trimesh.Trimesh, mass: float, spacing: float, name: str, *, convex: bool | None = None
) -> DebrisShape:
    """Principal frame, mass properties and SDF of a validated watertight mesh (mutated)."""
    mesh, to_source = _principal_frame(mesh, mass)
    inertia_tensor = np.array(mesh.moment_inertia, dtype=np.float64)
    inertia = np.diag(inertia_tensor).copy()
    vertices = np.array(mesh.vertices, dtype=np.float64)
    vertices.setflags(write=False)
    inertia.setflags(write=False)
    to_source.setflags(write=False)
    if convex is None:
        convex = bool(mesh.is_convex)
    sdf = _compute_sdf(mesh, spacing, convex=convex)
    radius = float(np.sqrt(np.max(np.einsum("ij,ij->i", vertices, vertices))))
    return DebrisShape(
        mesh=mesh,
        mass=float(mass),
        inertia=inertia,
        vertices=vertices,
        bounding_radius=radius,
        sdf=sdf,
        name=name,
        source_transform=to_source,
    )


# --------------------------------------------------------------------------------------------
# Public constructors
# --------------------------------------------------------------------------------------------


def random_debris(
    seed: int,
    *,
    box: Sequence[float] = DEFAULT_BOX,
    mass: float = DEFAULT_MASS,
    n_points: int = 30,
    sdf_spacing: float = 0.0025,
) -> DebrisShape:
    """Random convex debris that exactly spans ``box``; deterministic for a seed.

    Draws ``n_points`` uniform points in the unit cube (``numpy.random.default_rng(seed)``),
    rescales them per axis so that min -> 0 and max -> box edge (so the hull's extent is exactly
    the box, in the generation frame given by ``source_transform``), and takes their convex hull.
    Mass is kept, density follows (see the module docstring).

    Args:
        seed: seed of the numpy Generator.
        box: box edge lengths [m], shape (3,).
        mass: mass [kg].
        n_points: number of random points (>= 4).
        sdf_spacing: SDF grid cell size [m].
    """
    box_arr = np.asarray(box, dtype=np.float64)
    if box_arr.shape != (3,) or not np.all(np.isfinite(box_arr)) or np.any(box_arr <= 0.0):
        raise ValueError(f"debris_box: must be 3 edge lengths > 0 m and finite, got {box!r}")
    mass_f = _positive_finite(mass, "debris_mass", "kg")
    spacing = _positive_finite(sdf_spacing, "sdf_spacing", "m")
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or n_points < 4:
        raise ValueError(f"debris_n_points: must be an integer >= 4, got {n_points!r}")
    check_seed("seed", seed)
    rng = np.random.default_rng(seed)
    raw = rng.random((int(n_points), 3))
    lo, hi = raw.min(axis=0), raw.max(axis=0)
    # (x - min) / (max - min) maps the extremes to exactly 0 and 1, so the extent is exactly box.
    points = (raw - lo) / (hi - lo) * box_arr
    hull = trimesh.convex.convex_hull(points)
    mesh = _validate_mesh(hull)
    return _build_shape(mesh, mass_f, spacing, f"random-{seed}", convex=True)


def debris_from_mesh(
    mesh_or_path: trimesh.Trimesh | str | os.PathLike,
    *,
    mass: float | None = None,
    density: float | None = None,
    sdf_spacing: float = 0.0025,
    name: str | None = None,
) -> DebrisShape:
    """Debris from a watertight mesh (a trimesh.Trimesh or an STL/OBJ/PLY path, in metres).

    Non-convex meshes are supported: the SDF is the exact signed distance of the mesh itself
    (not of its hull). An inside-out (negative-volume) watertight mesh is inverted. Exactly one
    of ``mass`` [kg] or ``density`` [kg/m^3] must be given.

    Raises:
        ValueError: the message starts with the offending field (``debris_mesh``,
            ``debris_mass``, ``debris_density``, ``sdf_spacing``) and states the requirement.
    """
    if (mass is None) == (density is None):
        raise ValueError(
            "debris_mass/debris_density: give exactly one of mass [kg] or density [kg/m^3], "
            f"got mass={mass!r}, density={density!r}"
        )
    mass_f = None if mass is None else _positive_finite(mass, "debris_mass", "kg")
    dens_f = None if density is None else _positive_finite(density, "debris_density", "kg/m^3")
    spacing = _positive_finite(sdf_spacing, "sdf_spacing", "m")
    mesh, default_name = _load_mesh(mesh_or_path)
    mesh = _validate_mesh(mesh)
    if mass_f is None:
        assert dens_f is not None
        mass_f = dens_f * float(mesh.volume)
    return _build_shape(mesh, mass_f, spacing, name if name is not None else default_name)


def box_debris(
    size: Sequence[float] = (0.1, 0.1, 0.1), *, mass: float, sdf_spacing: float = 0.0025
) -> DebrisShape:
    """Axis-aligned solid box centred at the origin (flat faces; analytic checks in tests).

    Args:
        size: edge lengths [m], shape (3,), along body x, y, z.
        mass: mass [kg].
        sdf_spacing: SDF grid cell size [m].
    """
    size_arr = np.asarray(size, dtype=np.float64)
    if size_arr.shape != (3,) or not np.all(np.isfinite(size_arr)) or np.any(size_arr <= 0.0):
        raise ValueError(f"debris_box: must be 3 edge lengths > 0 m and finite, got {size!r}")
    mass_f = _positive_finite(mass, "debris_mass", "kg")
    spacing = _positive_finite(sdf_spacing, "sdf_spacing", "m")
    mesh = _validate_mesh(trimesh.creation.box(extents=size_arr))
    name = "box-" + "x".join(f"{s:g}" for s in size_arr)
    return _build_shape(mesh, mass_f, spacing, name, convex=True)


# --------------------------------------------------------------------------------------------
# Batched library
# --------------------------------------------------------------------------------------------


class DebrisLibrary:
    """K shapes stacked for batched queries.

    A simulation state holds a shape index per batch element; :meth:`query` takes one per point.

    Attributes:
        shapes: the K shapes.
        mass: masses [kg], shape (K,).
        inertia: principal moments [kg m^2], shape (K, 3).
        bounding_radius: bounding radii about the centre of mass [m], shape (K,).
        box_lo, box_hi: body-frame corners of each shape's SDF grid [m], shape (K, 3); the region
            where :meth:`query` interpolates (outside it returns a lower bound).
        vertices: body-frame vertices [m], shape (K, Vmax, 3), padded with each shape's first
            vertex (so padded rows are harmless duplicates for min/max/contact tests).
        vertex_count: number of real vertices per shape, shape (K,), int.
        mesh_lo, mesh_hi: body-frame corners of each mesh's bounding box [m], shape (K, 3).
    """

    def __init__(self, shapes: Sequence[DebrisShape]):
        shapes = tuple(shapes)
        if len(shapes) == 0:
            raise ValueError("debris_shapes: need at least one DebrisShape, got 0")
        for s in shapes:
            if not isinstance(s, DebrisShape):
                raise ValueError(f"debris_shapes: expected DebrisShape, got {type(s).__name__}")
        k = len(shapes)
        self.shapes: tuple[DebrisShape, ...] = shapes
        self.mass = np.array([s.mass for s in shapes], dtype=np.float64)
        self.inertia = np.array([s.inertia for s in shapes], dtype=np.float64).reshape(k, 3)
        self.bounding_radius = np.array([s.bounding_radius for s in shapes], dtype=np.float64)
        self.box_lo = np.array([s.sdf.lo for s in shapes], dtype=np.float64)
        self.box_hi = np.array([s.sdf.hi for s in shapes], dtype=np.float64)

        self.vertex_count = np.array([len(s.vertices) for s in shapes], dtype=np.int64)
        vmax = int(self.vertex_count.max())
        self.vertices = np.empty((k, vmax, 3))
        for i, s in enumerate(shapes):
            self.vertices[i] = s.vertices[0]
            self.vertices[i, : len(s.vertices)] = s.vertices
        self.mesh_lo = self.vertices.min(axis=1)
        self.mesh_hi = self.vertices.max(axis=1)

        # All grids in one flat C-ordered array; per-shape parameter rows are gathered once per
        # query with a single fancy index each (no per-shape Python loop in the hot path).
        dims = np.array([s.sdf.values.shape for s in shapes], dtype=np.int64)  # (K, 3)
        if dims.shape != (k, 3) or np.any(dims < 2):
            # The 8-corner stencil needs at least one full cell along every axis.
            raise ValueError("debris_shapes: every SDF grid must be 3-D with >= 2 samples per axis")
        sizes = dims.prod(axis=1)
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        self._flat = np.concatenate([s.sdf.values.reshape(-1) for s in shapes]).astype(np.float64)
        sx = dims[:, 1] * dims[:, 2]
        sy = dims[:, 2]
        # Corner k = 4*dx + 2*dy + dz, so even/odd rows of the gathered (8, M) block are z-pairs.
        bits = np.array([[(c >> 2) & 1, (c >> 1) & 1, c & 1] for c in range(8)], dtype=np.int64)
        corners = (
            offsets[:, None] + bits[:, 0] * sx[:, None] + bits[:, 1] * sy[:, None] + bits[:, 2]
        )
        # Int rows: [sx, sy, max cell index (3), corner flat offsets (8)], shape (13, K).
        self._iparams_t = np.ascontiguousarray(
            np.concatenate([sx[:, None], sy[:, None], dims - 2, corners], axis=1).T
        )
        spacing = np.array([s.sdf.spacing for s in shapes], dtype=np.float64)
        # Float rows: [origin (3), 1/h, max grid coordinate (3), h], shape (8, K).
        self._fparams_t = np.ascontiguousarray(
            np.concatenate(
                [
                    self.box_lo,
                    1.0 / spacing[:, None],
                    (dims - 1).astype(np.float64),
                    spacing[:, None],
                ],
                axis=1,
            ).T
        )
        for arr in (
            self.mass,
            self.inertia,
            self.bounding_radius,
            self.box_lo,
            self.box_hi,
            self.vertices,
            self.vertex_count,
            self.mesh_lo,
            self.mesh_hi,
            self._flat,
            self._iparams_t,
            self._fparams_t,
        ):
            arr.setflags(write=False)

    def __len__(self) -> int:
        return len(self.shapes)

    def query(self, shape_id: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance and outward normal of body-frame points.

        Args:
            shape_id: shape index per point, int, shape (M,), in [0, K) (not range-checked:
                this is the hot path; negative ids would wrap like numpy indexing).
            p: body-frame points [m], shape (M, 3). M may be 0.

        Returns:
            phi: signed distance [m], shape (M,), negative inside: trilinear interpolation of
                the grid. Outside the grid box it is ``sqrt(d^2 + max(phi_c, 0)^2)`` with d the
                distance to the grid box and phi_c the value at the clamped point: a true lower
                bound of the distance (the shape lies inside the box, so the angle at the clamped
                point is obtuse), continuous at the box boundary and >= d.
            grad: unit outward normal, shape (M, 3): the normalised analytic gradient of the
                trilinear interpolant (p/|p| where that gradient is ~0, +x if p is 0 too); outside
                the grid the normalised gradient of the lower bound above.

        Every operation is elementwise over points (no matmul/BLAS over M), so a point's result
        is bit-identical whether it is queried alone or in a batch.
        """
        sid = np.asarray(shape_id, dtype=np.intp)
        p = np.asarray(p, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or sid.shape != (p.shape[0],):
            raise ValueError(
                f"query: need shape_id (M,) and p (M, 3), got {sid.shape} and {p.shape}"
            )
        # Work on (rows, M) arrays: every row is contiguous, so each elementwise op below is one
        # fast 1-D loop (strided (M, 8) column slices cost ~3x more).
        fp = np.take(self._fparams_t, sid, axis=1)  # (8, M)
        ip = np.take(self._iparams_t, sid, axis=1)  # (13, M)
        u = (p.T - fp[0:3]) * fp[3]  # grid coordinates [cells], (3, M)
        uc = np.minimum(np.maximum(u, 0.0), fp[4:7])  # clamped into the grid box
        # uc >= 0, so truncation is floor; the top face uses the last cell with f = 1.
        i0 = np.minimum(uc.astype(np.intp), ip[2:5])
        f = uc - i0
        fx, fy, fz = f[0], f[1], f[2]
        c = np.take(self._flat, i0[0] * ip[0] + i0[1] * ip[1] + i0[2] + ip[5:13])  # (8, M) [m]

        # Lerp along z, then y, then x; the gradient reuses the differences of each stage.
        c0 = c[0::2]
        dz = c[1::2] - c0  # (4, M): d/dfz at (dx, dy) = 00, 01, 10, 11
        cz = c0 + fz * dz
        cz0 = cz[0::2]
        dy = cz[1::2] - cz0  # (2, M): d/dfy at dx = 0, 1
        cy = cz0 + fy * dy
        gx = cy[1] - cy[0]
        phi = cy[0] + fx * gx
        gy = dy[0] + fx * (dy[1] - dy[0])
        dzy = dz[0::2] + fy * (dz[1::2] - dz[0::2])  # (2, M)
        gz = dzy[0] + fx * (dzy[1] - dzy[0])
        grad = np.stack([gx, gy, gz]) * fp[3]  # (3, M) [m/m], physical slope

        out = u - uc
        if np.any(out):
            # Points beyond the grid box. The branch only skips work: for points inside the grid
            # the np.where below returns exactly the values computed above, so results do not
            # depend on which other points share the call.
            dvec = out * fp[7]  # [m], from the clamped point to p, (3, M)
            d2 = dvec[0] * dvec[0] + dvec[1] * dvec[1] + dvec[2] * dvec[2]
            is_out = d2 > 0.0
            phic = np.maximum(phi, 0.0)
            gn = np.sqrt(grad[0] * grad[0] + grad[1] * grad[1] + grad[2] * grad[2])
            g_out = dvec + phic / np.where(gn > 0.0, gn, 1.0) * grad
            phi = np.where(is_out, np.sqrt(d2 + phic * phic), phi)
            grad = np.where(is_out, g_out, grad)

        gn = np.sqrt(grad[0] * grad[0] + grad[1] * grad[1] + grad[2] * grad[2])
        ok = gn > _GRAD_EPS
        grad = grad / np.where(ok, gn, 1.0)
        if not np.all(ok):
            # Medial-axis points (flat interpolant): fall back to the direction from the centre
            # of mass. Same skip-only branch argument as above.
            pn = np.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2 + p[:, 2] ** 2)
            radial = np.where(pn > 0.0, p.T / np.where(pn > 0.0, pn, 1.0), [[1.0], [0.0], [0.0]])
            grad = np.where(ok, grad, radial)
        return phi, grad.T.copy()
