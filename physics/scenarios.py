"""Capture scenarios as data: the paper's four (section 4.3) and a seeded random generator.

Geometry shared by all scenarios: the net starts flat and deployed (60 x 60 cm, threads at rest
length) in the plane z = 0, centred on the origin, every node and actuator moving at
``net_velocity`` (the paper's [0, 0, 4 cm/s]). The debris sits above it: its lowest point is
``gap`` above the net plane and its centre of mass is offset by ``offset`` (x, y) from the net's
centre. Its attitude starts with the principal body axes aligned to the paper's box
(5 cm along x, 13 cm along y, 10 cm along z) and it spins at ``spin`` (world frame) from t = 0.

Timing against the paper. The paper states the initial distance (4 cm in a and d, 10 cm in b and c)
and the net speed (4 cm/s) but reports first contact at 13.7-16.5 s, which a 4 cm gap at 4 cm/s
cannot give (it would take 1 s); its initial geometry is not fully given. These scenarios keep the
stated gaps, so first contact comes about 1 s (a, d) or 2.5 s (b, c) after the start, and the
comparable figure is the time from first contact to envelopment: in the paper 3.5 s in a
(13.7 to 17.2 s), and at most 6.0 s in b and 6.8 s in c (enveloped by the end of their runs);
d states no contact time, only envelopment by its 20 s end.

Post-capture (section 4.4): control starts at first contact and drives each actuator along a
straight line to its target. The paper prints targets [-15, 14, 60], [-14, -14, -45], [14, 14, 45],
[15, 13, 45] cm, which puts two in the same +x +y quadrant and mixes the signs of z; the consistent
reading, one per corner at z = 45 cm (about 800 cm^2, close to the reported final 839 cm^2), is used
here, assigned to the actuator of the same quadrant: (-15, -14), (14, -14), (14, 14), (-15, 13) cm.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from physics.debris import DEFAULT_BOX, DebrisShape, random_debris
from physics.model import Model, State
from physics.params import check_positive, check_seed
from physics.rigid import quat_to_matrix

__all__ = [
    "PAPER_SCENARIOS",
    "PAPER_TARGETS",
    "Scenario",
    "box_attitude",
    "initial_state",
    "offset_copies",
    "paper_scenario",
    "random_scenario",
    "uniform_quaternion",
]

PAPER_TARGETS = np.array(
    [[-0.15, -0.14, 0.45], [0.14, -0.14, 0.45], [0.14, 0.14, 0.45], [-0.15, 0.13, 0.45]]
)
"""Post-capture targets of the four actuators [m], shape (4, 3), in actuator order."""


@dataclass(frozen=True)
class Scenario:
    """Initial conditions of one capture and what the paper reports for it."""

    name: str
    spin: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Debris angular velocity at t = 0, world frame [rad/s]."""
    gap: float = 0.04
    """Distance from the net plane to the debris' lowest point [m]."""
    offset: tuple[float, float] = (0.0, 0.0)
    """Debris centre offset from the net centre in x, y [m]."""
    net_velocity: tuple[float, float, float] = (0.0, 0.0, 0.04)
    """Initial velocity of every node and actuator [m/s]."""
    debris_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Initial debris centre-of-mass velocity [m/s]."""
    attitude: tuple[float, float, float, float] | None = None
    """Initial attitude (w, x, y, z) body -> world; None aligns the body to the paper's box."""
    shape_seed: int = 0
    """Seed of the random debris shape (``physics.debris.random_debris``)."""
    duration: float = 12.0
    """Simulated time [s]: the run length of ``netcapture simulate`` and of the env's episodes
    (``NetCaptureConfig.paper``, ``max_time``). The paper's scenarios carry the paper's own run
    lengths (20 s for a and d, 22.5 s for b and c); random ones 12 s."""
    targets: tuple[tuple[float, float, float], ...] = tuple(map(tuple, PAPER_TARGETS))
    """Post-capture actuator targets [m], one per actuator."""
    paper: dict[str, float | None] = field(default_factory=dict)
    """What the paper reports: first_contact_s, enveloped_s (its own clock; a: "fully enveloped
    ... at the time of 17.2 s", section 4.3; b-d: by the end of their runs)."""

    def __post_init__(self) -> None:
        # Checked here, once, so that a bad field is named where it is set: a NaN spin or an
        # all-zero attitude used to pass into the state and come out as NaN positions.
        if not isinstance(self.name, str):
            raise ValueError(f"scenario.name: must be a str, got {self.name!r}")
        for key, size in (("spin", 3), ("offset", 2), ("net_velocity", 3), ("debris_velocity", 3)):
            _check_vector(key, getattr(self, key), (size,))
        check_positive("scenario.gap", self.gap, allow_zero=True)  # [m]
        if self.attitude is not None:
            q = _check_vector("attitude", self.attitude, (4,))
            if not np.linalg.norm(q) > 0:
                raise ValueError("scenario.attitude: must be a non-zero quaternion (w, x, y, z)")
        check_seed("scenario.shape_seed", self.shape_seed)
        check_positive("scenario.duration", self.duration)  # [s]
        _check_vector("targets", self.targets, (4, 3))  # one per actuator

    def debris(self) -> DebrisShape:
        return random_debris(self.shape_seed)


def _check_vector(key: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float array of ``shape`` with finite entries; a ValueError naming
    ``scenario.<key>`` otherwise."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"scenario.{key}: must be {shape} numbers, got {value!r}") from None
    if arr.shape != shape:
        raise ValueError(f"scenario.{key}: expected shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"scenario.{key}: must be finite (no NaN or inf), got {value!r}")
    return arr


PAPER_SCENARIOS: dict[str, Scenario] = {
    "paper-a": Scenario(
        "paper-a",
        duration=20.0,
        spin=(0.0, 0.0, 1.0),
        gap=0.04,
        paper={"first_contact_s": 13.7, "enveloped_s": 17.2},
    ),
    "paper-b": Scenario(
        "paper-b",
        duration=22.5,
        spin=(1.0, 0.0, 0.0),
        gap=0.10,
        paper={"first_contact_s": 16.5, "enveloped_s": 22.5},
    ),
    "paper-c": Scenario(
        "paper-c",
        duration=22.5,
        spin=(0.0, 1.0, 0.0),
        gap=0.10,
        paper={"first_contact_s": 15.7, "enveloped_s": 22.5},
    ),
    "paper-d": Scenario(
        "paper-d",
        duration=20.0,
        spin=(0.0, 0.0, 6.28),
        gap=0.04,
        paper={"first_contact_s": None, "enveloped_s": 20.0},
    ),
}


def paper_scenario(name: str) -> Scenario:
    """One of ``paper-a`` ... ``paper-d``; ValueError names the choices otherwise."""
    try:
        return PAPER_SCENARIOS[name]
    except KeyError:
        raise ValueError(
            f"scenario: must be one of {sorted(PAPER_SCENARIOS)}, got {name!r}"
        ) from None


def uniform_quaternion(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random unit quaternion (Shoemake), shape (4,)."""
    u1, u2, u3 = rng.random(3)
    a, b = np.sqrt(1.0 - u1), np.sqrt(u1)
    q = np.array(
        [
            b * np.cos(2 * np.pi * u3),
            a * np.sin(2 * np.pi * u2),
            a * np.cos(2 * np.pi * u2),
            b * np.sin(2 * np.pi * u3),
        ]
    )
    return q if q[0] >= 0 else -q


def random_scenario(
    seed: int,
    *,
    max_spin: float = 6.28,
    gap_range: tuple[float, float] = (0.04, 0.10),
    max_offset: float = 0.05,
    n_shapes: int | None = None,
    duration: float = 12.0,
) -> Scenario:
    """A seeded random capture: spin axis uniform on the sphere, rate uniform in [0, max_spin]
    rad/s, gap uniform in ``gap_range`` [m] (the paper's 4 and 10 cm), centre offset uniform in a
    disc of radius ``max_offset`` [m], random attitude, and a random shape seed (in
    ``range(n_shapes)`` when given, so that a precomputed library covers it)."""
    check_seed("seed", seed)
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    rate = rng.uniform(0.0, max_spin)
    gap = rng.uniform(*gap_range)
    rad = max_offset * np.sqrt(rng.random())
    ang = rng.uniform(0.0, 2 * np.pi)
    q = uniform_quaternion(rng)
    shape_seed = int(rng.integers(n_shapes)) if n_shapes else int(rng.integers(2**31))
    return Scenario(
        name=f"random-{seed}",
        spin=tuple(float(v) for v in rate * axis),  # type: ignore[arg-type]
        gap=float(gap),
        offset=(float(rad * np.cos(ang)), float(rad * np.sin(ang))),
        attitude=tuple(float(v) for v in q),  # type: ignore[arg-type]
        shape_seed=shape_seed,
        duration=duration,
    )


def box_attitude(shape: DebrisShape, box: tuple[float, float, float] = DEFAULT_BOX) -> np.ndarray:
    """Attitude (w, x, y, z) that turns the principal body axes onto the box axes.

    The principal frame orders axes by moment of inertia, not by the box; this finds the signed
    permutation (a proper rotation) that matches each body axis's extent to the box dimension it
    is closest to.
    """
    ext = shape.vertices.max(axis=0) - shape.vertices.min(axis=0)
    order_body = np.argsort(ext)
    order_box = np.argsort(np.asarray(box))
    perm = np.zeros((3, 3))
    for ib, iw in zip(order_body, order_box, strict=True):
        perm[iw, ib] = 1.0  # world axis iw <- body axis ib
    if np.linalg.det(perm) < 0:
        perm[:, order_body[0]] *= -1.0
    return _matrix_to_quat(perm)


def _matrix_to_quat(r: np.ndarray) -> np.ndarray:
    tr = np.trace(r)
    if tr > 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = np.array(
            [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
        )
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = np.empty(4)
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def offset_copies(scenario: Scenario, members: int, offset: float = 5e-4) -> list[Scenario]:
    """``scenario`` and ``members - 1`` copies of it with the debris' offset from the net's centre
    moved by ``offset`` [m] (default 0.5 mm) in the (x, y) plane, at evenly spaced angles: an
    ensemble that samples a chaotic capture. 0.5 mm is below every figure's resolution, and single
    runs of one scenario move under far less (see ``agents.SMCGains``)."""
    if not (isinstance(members, int | np.integer) and members >= 1):
        raise ValueError(f"members: must be an integer >= 1, got {members!r}")
    if not (np.isfinite(offset) and offset > 0):
        raise ValueError(f"offset: must be finite and > 0 m, got {offset!r}")
    # One copy at a time, in scalars: the same operations, bit for bit, as the ensembles of the
    # README and tests/test_step_independence.py were made with.
    x0, y0 = scenario.offset
    return [scenario] + [
        replace(
            scenario,
            offset=(
                x0 + offset * np.cos(2 * np.pi * k / (members - 1)),
                y0 + offset * np.sin(2 * np.pi * k / (members - 1)),
            ),
        )
        for k in range(members - 1)
    ]


def initial_state(model: Model, scenarios: list[Scenario], shape_ids: list[int]) -> State:
    """Batch state at t = 0 for the scenarios; ``shape_ids[i]`` indexes ``model.debris``."""
    bsz = len(scenarios)
    if bsz == 0:
        raise ValueError("scenarios: give at least one (the batch size is their number)")
    if len(shape_ids) != bsz:
        raise ValueError(f"shape_ids: expected {bsz} entries, got {len(shape_ids)}")
    nn = model.num_nodes
    x = np.broadcast_to(model.rest_positions, (bsz, nn, 3)).copy()
    v = np.empty((bsz, nn, 3))
    pos = np.empty((bsz, 3))
    vel = np.empty((bsz, 3))
    quat = np.empty((bsz, 4))
    omega = np.empty((bsz, 3))
    lib = model.debris
    for i, (sc, sid) in enumerate(zip(scenarios, shape_ids, strict=True)):
        if not 0 <= sid < len(lib.shapes):
            raise ValueError(f"shape_ids: must be in [0, {len(lib.shapes) - 1}], got {sid}")
        shape = lib.shapes[sid]
        q = np.asarray(sc.attitude, float) if sc.attitude is not None else box_attitude(shape)
        q = q / np.linalg.norm(q)
        rot = quat_to_matrix(q)
        world_verts = shape.vertices @ rot.T
        v[i] = sc.net_velocity
        pos[i] = [sc.offset[0], sc.offset[1], sc.gap - world_verts[:, 2].min()]
        vel[i] = sc.debris_velocity
        quat[i] = q
        omega[i] = rot.T @ np.asarray(sc.spin, float)
    return State(
        x=x,
        v=v,
        debris_pos=pos,
        debris_vel=vel,
        debris_quat=quat,
        debris_omega=omega,
        shape_id=np.asarray(shape_ids, dtype=np.intp),
        t=np.zeros(bsz),
    )
