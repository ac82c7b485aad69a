"""Physical parameters of the capture system, validated on construction.

Defaults are the paper's (Ru et al., Aerospace 2022, Tables 2 and 3) with the choices it leaves open
stated where they are made. Every invalid value raises ``ValueError`` naming the field and the
allowed range, before anything is built.
"""

from __future__ import annotations

import difflib
import math
import numbers
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ContactParams",
    "HookParams",
    "NetParams",
    "check_int",
    "check_positive",
    "check_seed",
    "did_you_mean",
    "did_you_mean_each",
    "did_you_mean_suffix",
    "is_number",
    "key_values",
]


def did_you_mean(name: str, names: Iterable[str]) -> str:
    """For an error message about an unknown ``name``: ``did you mean 'a' or 'b'?`` naming
    the ``names`` that hold every word of it (``max_steps``: ``max_episode_steps``; at most
    three), else its nearest spellings (``n_shape``: ``n_shapes``; at most two), or "" if none is
    near. Why: a misspelt or shortened field is the usual cause of an unknown one, and a list of
    thirty fields does not show which was meant."""
    choices = sorted(set(names))
    words = set(name.split("_"))
    near = [n for n in choices if words <= set(n.split("_"))]
    near = near or difflib.get_close_matches(name, choices, n=2, cutoff=0.6)
    return f"did you mean {' or '.join(map(repr, near[:3]))}?" if near else ""


def did_you_mean_suffix(name: str, names: Iterable[str]) -> str:
    """`` (did you mean 'b'?)`` for an error message about one unknown ``name``
    (:func:`did_you_mean`), "" if nothing is near."""
    guess = did_you_mean(name, names)
    return f" ({guess})" if guess else ""


def key_values(spec: str, field: str, keys: Iterable[str]) -> dict[str, str]:
    """``"KEY=VALUE,KEY=VALUE"`` as ``{KEY: VALUE}`` (both stripped, in order), for a command-line
    option named ``field`` whose KEYs are ``keys`` (``--smc``, ``--net``); a ValueError naming
    ``field`` for an item that is not ``KEY=VALUE`` with a known KEY (with a guess,
    :func:`did_you_mean_suffix`) or a KEY given twice (the spec names the run in its reports: it
    must read one way). The VALUEs are the caller's to read."""
    names = sorted(keys)
    out: dict[str, str] = {}
    for item in spec.split(","):
        key, eq, text = (part.strip() for part in item.partition("="))
        if not eq or key not in names:
            raise ValueError(
                f"{field}: {item.strip()!r} is not KEY=VALUE with KEY one of {names}"
                + (did_you_mean_suffix(key, names) if eq else "")
            )
        if key in out:
            raise ValueError(f"{field}: {key} is given twice")
        out[key] = text
    return out


def did_you_mean_each(unknown: Iterable[str], names: Iterable[str]) -> str:
    """`` ('a': did you mean 'b'?)`` for each of several ``unknown`` names that has a guess
    (:func:`did_you_mean`), "" if none has."""
    choices = sorted(set(names))
    guesses = ((u, did_you_mean(u, choices)) for u in unknown)
    return "".join(f" ({u!r}: {g})" for u, g in guesses if g)


def is_number(value: object) -> bool:
    """Whether ``value`` is a real number (Python's or numpy's) and not a bool: True would read
    as 1, and YAML reads ``on`` and ``yes`` as True."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def check_positive(name: str, value: object, *, allow_zero: bool = False) -> None:
    """Raise ``ValueError`` unless ``value`` is a finite number > 0 (or >= 0); a bool is not
    one (True would read as 1)."""
    ok = False
    if is_number(value):
        x = float(value)  # type: ignore[arg-type]
        ok = math.isfinite(x) and (x >= 0.0 if allow_zero else x > 0.0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}: must be a finite number {bound}, got {value!r}")


def check_int(
    name: str, value: object, lo: int, hi: int | None = None, *, optional: bool = False
) -> None:
    """Raise ``ValueError`` unless ``value`` is an integer (Python's or numpy's; a bool is not
    one) in ``[lo, hi]`` (``hi=None``: no upper bound), or None where ``optional``."""
    if optional and value is None:
        return
    ok = isinstance(value, int | np.integer) and not isinstance(value, bool)
    if not (ok and value >= lo and (hi is None or value <= hi)):  # type: ignore[operator]
        limits = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        extra = " or None" if optional else ""
        raise ValueError(f"{name}: must be an integer {limits}{extra}, got {value!r}")


def check_seed(name: str, value: object, *, optional: bool = False) -> None:
    """Raise ``ValueError`` unless ``value`` is an integer >= 0 (numpy's seeds; a bool is not
    one), or None where ``optional``: named here rather than by numpy's "expected non-negative
    integer"."""
    check_int(name, value, 0, optional=optional)


def _check_range(name: str, value: float, lo: float, hi: float, *, lo_open: bool = False) -> None:
    ok = is_number(value) and math.isfinite(float(value))
    if ok:
        v = float(value)
        ok = (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        bracket = "(" if lo_open else "["
        raise ValueError(f"{name}: must be in {bracket}{lo}, {hi}], got {value!r}")


@dataclass(frozen=True)
class NetParams:
    """The square net (Table 3) and its four corner actuators."""

    side: float = 0.60
    """Side of the deployed square net [m] (3600 cm^2 maximum deployment area)."""
    rest_length: float = 0.04
    """Rest (initial) length l0 of one thread [m]; ``side / rest_length`` must be an integer."""
    density: float = 1440.0
    """Thread material density rho [kg/m^3] (Zylon)."""
    thread_diameter: float = 2e-3
    """Thread diameter d [m]; the contact radius kappa is d / 2."""
    youngs_modulus: float = 180e9
    """Young's modulus E [Pa] (Zylon)."""
    damping_ratio: float = 0.5
    """Kelvin-Voigt damping ratio zeta of a thread (eq. 1)."""
    actuator_mass: float = 10.0
    """Mass of each corner actuator [kg]; it replaces the corner node's lumped mass."""
    max_thrust: float = 100.0
    """Thrust limit per engine axis F_max [N] (eq. 16)."""
    allowable_tension: float = 395.84
    """Allowable thread tension [N]. The paper's figure; note it corresponds to 3.5 % strain only
    for E = 3.6 GPa, not for the 180 GPa it lists (EA x 3.5 % = 19.8 kN). Kept as a parameter."""

    def __post_init__(self) -> None:
        for name in ("side", "rest_length", "density", "thread_diameter", "youngs_modulus"):
            check_positive(f"net.{name}", getattr(self, name))
        check_positive("net.actuator_mass", self.actuator_mass)
        check_positive("net.max_thrust", self.max_thrust)
        check_positive("net.allowable_tension", self.allowable_tension)
        _check_range("net.damping_ratio", self.damping_ratio, 0.0, 10.0)
        segments = self.side / self.rest_length
        if abs(segments - round(segments)) > 1e-6 or round(segments) < 1:
            raise ValueError(
                "net.side: side / rest_length must be a positive integer number of threads, "
                f"got {self.side} / {self.rest_length} = {segments:.6g}"
            )
        if self.nodes_per_side > 201:
            raise ValueError(
                f"net.side: at most 200 threads per side, got {self.nodes_per_side - 1}"
            )

    @property
    def nodes_per_side(self) -> int:
        """Nodes along one side, ``side / rest_length + 1`` (16 for the defaults)."""
        return round(self.side / self.rest_length) + 1

    @property
    def area(self) -> float:
        """Thread cross-section A = pi (d/2)^2 [m^2]."""
        return math.pi * (0.5 * self.thread_diameter) ** 2

    @property
    def stiffness(self) -> float:
        """Axial thread stiffness k = E A / l0 [N/m] (1.414e7 for the defaults)."""
        return self.youngs_modulus * self.area / self.rest_length

    @property
    def thread_mass(self) -> float:
        """Mass of one thread rho A l0 [kg] (1.81e-4 for the defaults)."""
        return self.density * self.area * self.rest_length

    @property
    def damping(self) -> float:
        """Thread damping c = 2 zeta sqrt(l0 rho A k) [N s/m] (50.6 for the defaults)."""
        return 2.0 * self.damping_ratio * math.sqrt(self.thread_mass * self.stiffness)

    @property
    def contact_radius(self) -> float:
        """Contact radius kappa of a thread, half its diameter [m]."""
        return 0.5 * self.thread_diameter


@dataclass(frozen=True)
class ContactParams:
    """Soft-sphere contact (eqs. 4-6) and Coulomb friction (eq. 8) between net and debris.

    The paper gives restitution 0.5 and a friction angle of 45 degrees but no separate static and
    dynamic coefficients: ``mu_static = tan(45 deg) = 1.0`` and ``mu_dynamic = 0.8``, a dynamic
    coefficient 20 % below the static one, as is typical of fibre on metal. Both are exposed.
    """

    restitution: float = 0.5
    """Normal coefficient of restitution epsilon_n (eq. 6), in (0, 1]."""
    mu_static: float = 1.0
    """Static friction coefficient mu_s."""
    mu_dynamic: float = 0.8
    """Dynamic friction coefficient mu_d (<= mu_static)."""
    v_max: float = 0.5
    """Design impact speed v_max of eq. 5 [m/s]: at this speed the soft-sphere penetration is 1 % of
    the contact radius."""
    slip_speed: float = 1e-3
    """Static-to-dynamic transition speed epsilon of eq. 8 [m/s]."""
    samples_per_thread: int = 3
    """Contact points inside each thread besides its two end nodes (evenly spaced). They stop a
    sharp debris edge that would pass between nodes; the spacing l0 / (samples + 1) bounds how far
    an edge can enter a cell undetected (see ``physics.contact``)."""
    restitution_threshold: float = 1e-3
    """Approach speeds below this [m/s] are treated as resting contact (restitution 0), so that a
    node pressed on the debris does not jitter."""

    def __post_init__(self) -> None:
        _check_range("contact.restitution", self.restitution, 0.0, 1.0, lo_open=True)
        check_positive("contact.mu_static", self.mu_static, allow_zero=True)
        check_positive("contact.mu_dynamic", self.mu_dynamic, allow_zero=True)
        if self.mu_dynamic > self.mu_static:
            raise ValueError(
                f"contact.mu_dynamic: must be <= mu_static ({self.mu_static}), "
                f"got {self.mu_dynamic}"
            )
        check_positive("contact.v_max", self.v_max)
        check_positive("contact.slip_speed", self.slip_speed)
        check_positive("contact.restitution_threshold", self.restitution_threshold, allow_zero=True)
        if not isinstance(self.samples_per_thread, int | np.integer) or not (
            0 <= self.samples_per_thread <= 16
        ):
            raise ValueError(
                f"contact.samples_per_thread: must be an integer in [0, 16], got "
                f"{self.samples_per_thread!r}"
            )


AccelerationHook = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""``hook(positions [m] (..., 3), velocities [m/s] (..., 3), t [s] (B,)) -> acceleration [m/s^2]``
of the same shape as positions; the leading dimension is the batch."""


@dataclass(frozen=True)
class HookParams:
    """Optional external accelerations of eq. 2, all off by default (as in the paper's runs).

    The paper writes G(r) and F_per as forces; here they are accelerations (force per unit mass),
    so one hook serves the net nodes, the actuators and the debris alike: F = m a.
    """

    gravity: AccelerationHook | None = None
    """Gravity-gradient / microgravity G(r) / m: any callable of the form ``AccelerationHook``."""
    perturbation: AccelerationHook | None = None
    """Perturbations F_per / m (drag, solar pressure, ...): an ``AccelerationHook``."""
    cw_mean_motion: float | None = None
    """Mean motion n [rad/s] of a circular target orbit. When set, every body feels the
    Clohessy-Wiltshire (Hill) terms in the target's local frame: x radial, y along-track,
    z orbit normal: a = (3 n^2 x + 2 n vy, -2 n vx, -n^2 z). ``None`` switches it off."""

    def __post_init__(self) -> None:
        if self.cw_mean_motion is not None:
            check_positive("hooks.cw_mean_motion", self.cw_mean_motion)
        for name in ("gravity", "perturbation"):
            hook = getattr(self, name)
            if hook is not None and not callable(hook):
                raise ValueError(f"hooks.{name}: must be a callable or None, got {hook!r}")

    @property
    def active(self) -> bool:
        return (
            self.gravity is not None
            or self.perturbation is not None
            or self.cw_mean_motion is not None
        )

    def acceleration(self, x: np.ndarray, v: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Sum of the active hooks at positions x [m] (B, ..., 3), velocities v [m/s], t [s]."""
        a = np.zeros_like(x)
        if self.gravity is not None:
            a += self.gravity(x, v, t)
        if self.perturbation is not None:
            a += self.perturbation(x, v, t)
        if self.cw_mean_motion is not None:
            n = self.cw_mean_motion
            a[..., 0] += 3.0 * n * n * x[..., 0] + 2.0 * n * v[..., 1]
            a[..., 1] += -2.0 * n * v[..., 0]
            a[..., 2] += -n * n * x[..., 2]
        return a
