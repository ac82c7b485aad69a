"""Tests for physics.debris: shapes, mass properties, SDF precompute and batched queries."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
import trimesh

from physics.debris import (
    DEFAULT_BOX,
    DEFAULT_MASS,
    DebrisLibrary,
    DebrisShape,
    SDFGrid,
    box_debris,
    debris_from_mesh,
    random_debris,
)

BOX_SIZE = (0.06, 0.10, 0.08)  # [m], distinct edges so the principal axes are unambiguous
BOX_MASS = 2.0  # [kg]
SPACING = 0.0025  # [m]
# Trilinear interpolation of ANY 1-Lipschitz function f (a signed distance is one) errs by at
# most h*sqrt(3)/2: the interpolant is sum_k w_k f(c_k) with convex weights w_k, so
# |I - f(x)| <= sum_k w_k |c_k - x| <= sqrt(sum_k w_k |c_k - x|^2)  (Jensen)
#            = h * sqrt(sum_axes t(1-t)) <= h * sqrt(3/4).
INTERP_BOUND = SPACING * math.sqrt(3.0) / 2.0
ROUNDING = 1e-12  # [m]: where the SDF is linear over a whole cell, trilinear is exact


# --------------------------------------------------------------------------------------------
# fixtures and helpers
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def box_shape() -> DebrisShape:
    return box_debris(BOX_SIZE, mass=BOX_MASS, sdf_spacing=SPACING)


@pytest.fixture(scope="module")
def rand_shape() -> DebrisShape:
    return random_debris(7)


def box_sdf(p: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Analytic SDF [m], shape (N,), of the origin-centred box with half extents half [m]."""
    q = np.abs(p) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(np.max(q, axis=-1), 0.0)
    return outside + inside


def to_body(shape: DebrisShape, x_src: np.ndarray) -> np.ndarray:
    """Source-frame points [m], shape (N, 3) -> body frame [m], shape (N, 3)."""
    t = shape.source_transform
    assert t is not None
    return (x_src - t[:3, 3]) @ t[:3, :3]


def l_prism(a: float = 0.1, b: float = 0.05, h: float = 0.04) -> trimesh.Trimesh:
    """Watertight L-shaped prism: the square [0, a]^2 minus the notch [b, a]^2, z in [0, h]."""
    poly = np.array([(0, 0), (a, 0), (a, b), (b, b), (b, a), (0, a)], dtype=np.float64)
    n = len(poly)
    # Fan from the reflex vertex (index 3): every fan triangle lies inside the L.
    cap = [(3, 4, 5), (3, 5, 0), (3, 0, 1), (3, 1, 2)]
    verts = np.concatenate([np.c_[poly, np.zeros(n)], np.c_[poly, np.full(n, h)]])
    faces = [(i, k, j) for i, j, k in cap]  # bottom: reversed so the normal is -z
    faces += [(i + n, j + n, k + n) for i, j, k in cap]  # top: +z (polygon is CCW)
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j, j + n), (i, j + n, i + n)]
    mesh = trimesh.Trimesh(verts, np.array(faces), process=True)
    assert mesh.is_watertight and mesh.volume > 0
    return mesh


# --------------------------------------------------------------------------------------------
# random_debris
# --------------------------------------------------------------------------------------------


def test_random_debris_fits_box_and_mass(rand_shape: DebrisShape) -> None:
    src = rand_shape.vertices @ rand_shape.source_transform[:3, :3].T
    src = src + rand_shape.source_transform[:3, 3]
    np.testing.assert_allclose(src.min(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(src.max(axis=0), DEFAULT_BOX, atol=1e-9)
    assert rand_shape.mass == DEFAULT_MASS
    assert rand_shape.mesh.is_watertight and rand_shape.mesh.is_convex
    assert rand_shape.mesh.mass == pytest.approx(DEFAULT_MASS, rel=1e-12)
    # Keep the mass and box, let the density follow: a plausible solid, not a shell or a brick.
    assert 150e-6 < rand_shape.volume < 650e-6
    assert 400.0 < rand_shape.density < 2500.0
    r = np.linalg.norm(rand_shape.vertices, axis=1).max()
    assert rand_shape.bounding_radius == r
    assert r <= 0.5 * np.linalg.norm(DEFAULT_BOX) * 1.5


def test_random_debris_deterministic() -> None:
    a, b, c = random_debris(3), random_debris(3), random_debris(4)
    assert np.array_equal(a.vertices, b.vertices)
    assert np.array_equal(a.sdf.values, b.sdf.values)
    assert np.array_equal(a.inertia, b.inertia)
    assert a.vertices.shape != c.vertices.shape or not np.array_equal(a.vertices, c.vertices)
    assert not np.array_equal(a.inertia, c.inertia)


def test_random_debris_principal_frame(rand_shape: DebrisShape) -> None:
    s = rand_shape
    rot = s.source_transform[:3, :3]
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-12)
    # Independent mass properties of a fresh mesh built from the stored body-frame data.
    fresh = trimesh.Trimesh(s.vertices.copy(), s.mesh.faces.copy(), process=False)
    fresh.density = s.mass / fresh.volume
    np.testing.assert_allclose(fresh.center_mass, 0.0, atol=1e-12)
    tensor = fresh.moment_inertia
    scale = float(np.max(s.inertia))
    np.testing.assert_allclose(tensor, np.diag(s.inertia), atol=1e-10 * scale)
    assert np.all(s.inertia > 0.0)
    for i, j, k in itertools.permutations(range(3)):
        assert s.inertia[i] + s.inertia[j] >= s.inertia[k]


def test_random_debris_sdf_matches_trimesh(rand_shape: DebrisShape) -> None:
    """The convex fast path is exact: compare grid samples with trimesh's signed distance."""
    g = rand_shape.sdf
    rng = np.random.default_rng(0)
    idx = rng.integers(0, np.array(g.values.shape), size=(400, 3))
    pts = g.origin + g.spacing * idx
    # trimesh is POSITIVE inside; ours is negative inside.
    ref = -trimesh.proximity.signed_distance(rand_shape.mesh, pts)
    got = g.values[idx[:, 0], idx[:, 1], idx[:, 2]]
    np.testing.assert_allclose(got, ref, atol=1e-9)
    # Grid covers the body-frame bounds plus >= 3 cells + 5 mm on every side.
    margin = 3 * g.spacing + 0.005
    lo, hi = rand_shape.mesh.bounds
    assert np.all(g.lo <= lo - margin + 1e-12) and np.all(g.hi >= hi + margin - 1e-12)


def test_random_debris_rejects_bad_args() -> None:
    with pytest.raises(ValueError, match="debris_mass"):
        random_debris(0, mass=-1.0)
    with pytest.raises(ValueError, match="debris_box"):
        random_debris(0, box=(0.05, 0.0, 0.1))
    with pytest.raises(ValueError, match="debris_n_points"):
        random_debris(0, n_points=3)
    with pytest.raises(ValueError, match="sdf_spacing"):
        random_debris(0, sdf_spacing=float("nan"))
    for seed in (-1, 1.5, True):  # numpy's "expected non-negative integer" before
        with pytest.raises(ValueError, match="seed: must be an integer >= 0"):
            random_debris(seed)  # type: ignore[arg-type]


def test_build_model_names_parameters_of_the_wrong_type() -> None:
    from physics import build_model

    shape = random_debris(0)
    for key, value in (("net", "soft"), ("contact", {"mu_static": 0.3}), ("hooks", 1.0)):
        with pytest.raises(ValueError, match=f"{key}: must be a physics.[A-Za-z]+Params or None"):
            build_model(shape, **{key: value})  # an AttributeError from inside before


# --------------------------------------------------------------------------------------------
# box_debris and its SDF
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("size", [(0.1, 0.1, 0.1), BOX_SIZE])
def test_box_inertia_analytic(size: tuple[float, float, float]) -> None:
    s = box_debris(size, mass=BOX_MASS, sdf_spacing=0.005)
    a, b, c = size
    ref = BOX_MASS / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    np.testing.assert_allclose(s.inertia, ref, rtol=1e-12)
    np.testing.assert_allclose(s.mesh.extents, size, rtol=1e-12)  # axes kept, not permuted
    assert s.bounding_radius == pytest.approx(0.5 * math.hypot(a, b, c), rel=1e-12)


def _cell_corners(g: SDFGrid, p: np.ndarray) -> np.ndarray:
    """Body-frame corners [m], shape (N, 8, 3), of the grid cell containing each point."""
    i0 = np.floor((p - g.origin) / g.spacing)
    bits = np.array(list(itertools.product((0, 1), repeat=3)), dtype=np.float64)
    return g.origin + g.spacing * (i0[:, None, :] + bits[None])


def test_box_sdf_values_and_gradient(box_shape: DebrisShape) -> None:
    half = 0.5 * np.asarray(BOX_SIZE)
    lib = DebrisLibrary([box_shape])
    rng = np.random.default_rng(1)
    p = rng.uniform(-(half + 0.012), half + 0.012, size=(20000, 3))
    phi, grad = lib.query(np.zeros(len(p), dtype=int), p)
    ref = box_sdf(p, half)

    # Everywhere inside the grid: within the generic trilinear bound (derived above).
    assert np.max(np.abs(phi - ref)) <= INTERP_BOUND + ROUNDING
    # Sign is right wherever the bound cannot flip it.
    clear = np.abs(ref) > INTERP_BOUND
    assert np.all(np.sign(phi[clear]) == np.sign(ref[clear]))
    np.testing.assert_allclose(np.linalg.norm(grad, axis=1), 1.0, atol=1e-12)

    # Where the box SDF equals ONE face's linear function at all 8 cell corners (face slabs
    # outside; the region where that face is nearest inside), trilinear is exact up to
    # rounding and its gradient is the face normal.
    corners = _cell_corners(box_shape.sdf, p)
    sdf_c = box_sdf(corners, half)  # (N, 8)
    linear = np.zeros(len(p), dtype=bool)
    normal = np.zeros_like(p)
    for axis, sign in itertools.product(range(3), (-1.0, 1.0)):
        face = sign * corners[..., axis] - half[axis]
        hit = np.all(np.abs(sdf_c - face) <= 1e-15, axis=1) & ~linear
        linear |= hit
        normal[hit, axis] = sign
    assert linear.sum() > 5000 and (phi[linear] > 0).any() and (phi[linear] < 0).any()
    np.testing.assert_allclose(phi[linear], ref[linear], rtol=0, atol=ROUNDING)
    np.testing.assert_allclose(grad[linear], normal[linear], rtol=0, atol=1e-9)


def test_box_sdf_outside_grid_is_lower_bound(box_shape: DebrisShape) -> None:
    half = 0.5 * np.asarray(BOX_SIZE)
    lib = DebrisLibrary([box_shape])
    rng = np.random.default_rng(2)
    d = rng.normal(size=(3000, 3))
    p = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.07, 1.0, size=(3000, 1))
    lo, hi = lib.box_lo[0], lib.box_hi[0]
    beyond = np.any((p < lo) | (p > hi), axis=1)
    p = p[beyond]
    phi, grad = lib.query(np.zeros(len(p), dtype=int), p)
    ref = box_sdf(p, half)
    d_box = np.linalg.norm(p - np.clip(p, lo, hi), axis=1)
    assert np.all(phi > 0.0)
    assert np.all(phi >= d_box - ROUNDING)
    # A lower bound of the true distance (up to the interpolation error at the clamped point).
    assert np.all(phi <= ref + INTERP_BOUND)
    np.testing.assert_allclose(np.linalg.norm(grad, axis=1), 1.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", grad, p) > 0.0)  # points away from the body


# --------------------------------------------------------------------------------------------
# debris_from_mesh
# --------------------------------------------------------------------------------------------


def test_non_convex_notch_is_outside(tmp_path) -> None:
    mesh = l_prism()
    path = tmp_path / "l_prism.stl"
    mesh.export(path)
    s = debris_from_mesh(path, mass=0.5, sdf_spacing=0.005)
    assert s.name == "l_prism" and not s.mesh.is_convex
    assert s.mass == 0.5
    lib = DebrisLibrary([s])
    # (0.07, 0.07) is in the notch but inside the hull (x + y < 0.15); the nearest surfaces are
    # the notch walls x = 0.05 and y = 0.05, 2 cm away. (0.025, 0.025) is deep inside the L.
    p_src = np.array([[0.07, 0.07, 0.02], [0.025, 0.025, 0.02]])
    phi, _ = lib.query(np.zeros(2, dtype=int), to_body(s, p_src))
    h_bound = 0.005 * math.sqrt(3.0) / 2.0
    assert phi[0] > 0.0
    assert phi[0] == pytest.approx(0.02, abs=h_bound)
    assert phi[1] == pytest.approx(-0.02, abs=h_bound)
    hull_lib = DebrisLibrary([debris_from_mesh(mesh.convex_hull, mass=0.5, sdf_spacing=0.005)])
    assert hull_lib.query(np.zeros(1, dtype=int), to_body(hull_lib.shapes[0], p_src[:1]))[0] < 0
    # Grid samples equal trimesh's exact signed distance (positive inside there); the tolerance
    # admits either sign for samples within ~1e-9 m of the surface, where "inside" is rounding.
    g = s.sdf
    idx = np.random.default_rng(3).integers(0, np.array(g.values.shape), size=(300, 3))
    pts = g.origin + g.spacing * idx
    ref = -trimesh.proximity.signed_distance(s.mesh, pts)
    np.testing.assert_allclose(g.values[idx[:, 0], idx[:, 1], idx[:, 2]], ref, atol=1e-8)


def test_from_mesh_density_and_inverted_winding() -> None:
    mesh = trimesh.creation.box(extents=BOX_SIZE)
    mesh.invert()
    assert mesh.volume < 0
    s = debris_from_mesh(mesh, density=1000.0, sdf_spacing=0.005, name="inv")
    assert s.mass == pytest.approx(1000.0 * np.prod(BOX_SIZE), rel=1e-12)
    assert s.volume > 0 and s.name == "inv"
    assert s.sdf.values.min() < 0  # inside is negative after the fix
    assert mesh.volume < 0  # caller's mesh untouched


def test_from_mesh_validation(tmp_path) -> None:
    box = trimesh.creation.box(extents=BOX_SIZE)
    open_mesh = trimesh.Trimesh(box.vertices, box.faces[1:], process=False)
    with pytest.raises(ValueError, match=r"not watertight \(3 boundary edges, 0 edges of more"):
        debris_from_mesh(open_mesh, mass=1.0)
    # A box of zero height: its top and bottom merge, every side edge then has four faces.
    squashed = trimesh.creation.box(extents=(0.1, 0.1, 0.0))
    with pytest.raises(ValueError, match=r"0 boundary edges, 4 edges of more than two faces"):
        debris_from_mesh(squashed, mass=1.0)
    with pytest.raises(ValueError, match="a directory, not a file"):
        debris_from_mesh(tmp_path, mass=1.0)
    # Double-sided triangle: watertight, consistently wound, zero volume.
    flat = trimesh.Trimesh(np.eye(3) * 0.1, [[0, 1, 2], [0, 2, 1]], process=False)
    with pytest.raises(ValueError, match=r"debris_mesh: volume must be > 0 m\^3"):
        debris_from_mesh(flat, mass=1.0)
    for bad in (-1.0, 0.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="debris_mass: must be > 0 kg and finite"):
            debris_from_mesh(box, mass=bad)
    with pytest.raises(ValueError, match="debris_density: must be > 0"):
        debris_from_mesh(box, density=-5.0)
    with pytest.raises(ValueError, match="exactly one of mass"):
        debris_from_mesh(box, mass=1.0, density=1000.0)
    with pytest.raises(ValueError, match="exactly one of mass"):
        debris_from_mesh(box)
    with pytest.raises(ValueError, match="sdf_spacing"):
        debris_from_mesh(box, mass=1.0, sdf_spacing=0.0)
    with pytest.raises(ValueError, match="sdf_spacing: grid would have"):
        debris_from_mesh(box.copy().apply_scale(1000.0), mass=1.0)  # a mesh "in millimetres"
    # A grid with no node inside the body: interpolated, it reads as outside everywhere, and
    # the net went through the debris without a word (1 m cells on the 10 cm debris).
    coarse = r"sdf_spacing: no node of the signed-distance grid lies inside the debris at 1.0 m"
    with pytest.raises(ValueError, match=coarse):
        debris_from_mesh(box, mass=1.0, sdf_spacing=1.0)
    with pytest.raises(ValueError, match=coarse):
        random_debris(0, sdf_spacing=1.0)
    broken = tmp_path / "broken.stl"
    broken.write_bytes(np.random.default_rng(0).bytes(1000))
    with pytest.raises(ValueError, match="debris_mesh: cannot read file"):
        debris_from_mesh(broken, mass=1.0)
    with pytest.raises(ValueError, match=r"debris_mesh: cannot read file .*no such file"):
        debris_from_mesh(tmp_path / "missing.stl", mass=1.0)
    with pytest.raises(ValueError, match="debris_mesh"):
        debris_from_mesh(42, mass=1.0)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# DebrisLibrary
# --------------------------------------------------------------------------------------------


def test_library_layout(box_shape: DebrisShape, rand_shape: DebrisShape) -> None:
    lib = DebrisLibrary([rand_shape, box_shape])
    assert len(lib) == 2
    assert lib.mass.shape == (2,) and lib.inertia.shape == (2, 3)
    assert lib.bounding_radius.shape == (2,) and lib.box_lo.shape == lib.box_hi.shape == (2, 3)
    vmax = max(len(rand_shape.vertices), len(box_shape.vertices))
    assert lib.vertices.shape == (2, vmax, 3)
    assert list(lib.vertex_count) == [len(rand_shape.vertices), len(box_shape.vertices)]
    np.testing.assert_array_equal(
        lib.vertices[1, 8:], np.broadcast_to(box_shape.vertices[0], (vmax - 8, 3))
    )
    with pytest.raises(ValueError, match="debris_shapes"):
        DebrisLibrary([])


def test_library_query_empty(box_shape: DebrisShape) -> None:
    phi, grad = DebrisLibrary([box_shape]).query(np.zeros(0, dtype=int), np.zeros((0, 3)))
    assert phi.shape == (0,) and grad.shape == (0, 3)


def test_library_query_batched_equals_single(
    box_shape: DebrisShape, rand_shape: DebrisShape
) -> None:
    lib = DebrisLibrary([box_shape, rand_shape])
    rng = np.random.default_rng(4)
    n = 60
    p = rng.uniform(-0.12, 0.12, size=(n, 3))  # mixes inside, near-surface and beyond-grid
    sid = rng.integers(0, 2, size=n)
    phi, grad = lib.query(sid, p)
    for i in range(n):
        phi_i, grad_i = lib.query(sid[i : i + 1], p[i : i + 1])
        assert np.array_equal(phi_i, phi[i : i + 1]) and np.array_equal(grad_i, grad[i : i + 1])
    # Two different shapes in one call: same as each shape's own single-shape library.
    for k, shape in enumerate((box_shape, rand_shape)):
        sel = sid == k
        phi_k, grad_k = DebrisLibrary([shape]).query(np.zeros(sel.sum(), dtype=int), p[sel])
        assert np.array_equal(phi_k, phi[sel]) and np.array_equal(grad_k, grad[sel])
    assert not np.array_equal(lib.query(np.zeros(n, int), p)[0], lib.query(np.ones(n, int), p)[0])


def test_library_gradient_fallback(box_shape: DebrisShape) -> None:
    """A flat interpolant has no gradient: fall back to p/|p| (and +x at the origin)."""
    g = box_shape.sdf
    flat = SDFGrid(origin=g.origin, spacing=g.spacing, values=np.full(g.values.shape, -0.01))
    lib = DebrisLibrary([dataclasses.replace(box_shape, sdf=flat)])
    p = np.array([[0.01, 0.0, 0.0], [0.0, -0.02, 0.0], [0.0, 0.0, 0.0]])
    phi, grad = lib.query(np.zeros(3, dtype=int), p)
    np.testing.assert_array_equal(phi, -0.01)
    np.testing.assert_allclose(grad, [[1, 0, 0], [0, -1, 0], [1, 0, 0]], atol=1e-15)
