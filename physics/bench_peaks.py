"""Resolved peak forces against the reference: ``python -m physics.bench_peaks [--json]``.

Each case starts one simulation (B = 1) an instant before a thread snaps taut or a node strikes
the debris, and runs it twice from that same state:

* ``Integrator.REFERENCE`` at 0.95 * ``model.reference_dt_max()`` (about 2e-6 s) for the case's
  window, which holds the event (each pulse lasts 16-60 us, about 7 times longer on the
  "-soft" cases' 3.6 GPa threads): its resolved peak is the largest
  thread tension (``kind="thread"``) or contact-point normal force (``kind="contact"``) of any
  step of the window;
* ``Integrator.XPBD`` at 1, 5 and 25 ms for as many steps as cover the window (one at 5 and
  25 ms): the largest step average (``info.tension``, ``info.contact_force`` along the normal)
  and the largest estimate of ``physics.peaks`` over those steps.

The table prints, per case, the reference peak, and for each dt the step average, the estimate and
the ratio estimate / reference. ``--json`` prints a list of rows instead, each
``{"case", "kind", "reference_n", "dt", "average_n", "estimate_n", "ratio"}`` plus the machine
and the command.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

from physics import (
    ContactParams,
    Integrator,
    NetParams,
    State,
    box_debris,
    build_model,
    step,
)
from physics.bench import command_line, machine_info
from physics.model import Model
from physics.peaks import contact_peak_force, thread_peak_tension

__all__ = ["CASES", "DTS", "SOFT_MODULUS", "Case", "CaseResult", "main", "run_case"]

DTS = (1e-3, 5e-3, 25e-3)
"""XPBD steps compared [s]: the baseline, an intermediate one and ``physics.DEFAULT_DT``."""
REFERENCE_SAFETY = 0.95
"""The reference runs at this fraction of ``model.reference_dt_max()``."""
FAR = np.array([10.0, 10.0, 10.0])
"""A debris position that no node reaches [m]."""
KAPPA = 1e-3
"""Thread radius of the default net [m]."""


@dataclass(frozen=True)
class Case:
    """One event: a model, a start state, a constant thrust and the window that holds it."""

    name: str
    kind: str
    """``"thread"``: compare thread tensions; ``"contact"``: contact-point normal forces."""
    build: Callable[[], tuple[Model, State, np.ndarray]]
    """Returns the model, the start state (B = 1) and the thrust [N] (1, 4, 3)."""
    window: float
    """Simulated time of the reference run [s]: past the arrival (20 us or less) and the pulse
    (a snap's peak comes at arrival, a contact's 10 us after it, see ``physics.peaks``)."""
    description: str
    refine: int = 1
    """The reference runs at ``REFERENCE_SAFETY * reference_dt_max() / refine``. Why: where the
    peak is the damper's jump at the instant of arrival (zeta >= 1/2), the first step that
    sees the thread taut has a stretch anywhere in [0, v0 h], which adds up to k v0 h to the
    sampled peak: k h / c = 0.53 of it at h = 1.9e-6 s. ``refine = 10`` brings that to 5 %; for
    the contact (peak at omega_c t = 0.5, sampled error up to omega_c h / G = 0.12) 4 gives 3 %."""


@dataclass
class CaseResult:
    name: str
    kind: str
    reference: float
    """Resolved peak of the reference over the window [N]."""
    average: dict[float, float]
    """Largest XPBD step average per dt [N]."""
    estimate: dict[float, float]
    """Largest ``physics.peaks`` estimate per dt [N]."""

    def ratio(self, dt: float) -> float:
        return self.estimate[dt] / self.reference


def _state(model: Model, x: np.ndarray, v: np.ndarray, **debris: np.ndarray) -> State:
    nn = model.num_nodes
    return State(
        x=np.asarray(x, float).reshape(1, nn, 3).copy(),
        v=np.asarray(v, float).reshape(1, nn, 3).copy(),
        debris_pos=np.reshape(debris.get("pos", FAR), (1, 3)).astype(float),
        debris_vel=np.reshape(debris.get("vel", np.zeros(3)), (1, 3)).astype(float),
        debris_quat=np.array([[1.0, 0.0, 0.0, 0.0]]),
        debris_omega=np.zeros((1, 3)),
        shape_id=np.zeros(1, dtype=np.intp),
        t=np.zeros(1),
    )


def _far_box() -> object:
    return box_debris((0.2, 0.2, 0.2), mass=100.0)


SOFT_MODULUS = 3.6e9
"""The Young's modulus [Pa] for which the paper's allowable tension, 395.84 N, is its 3.5 %
elongation (``physics.NetParams.allowable_tension``): the "-soft" cases check the estimate on
threads 50 times softer than the default's 180 GPa (``netcapture paper --net
youngs_modulus=3.6e9``)."""


def _light_snap(youngs_modulus: float = NetParams.youngs_modulus) -> Callable[[], tuple]:
    """A 2 x 2 net of four 3.6e-4 kg nodes (an interior node's mass): thread 0-1 is 1 um slack
    and node 1 leaves node 0 along it at 0.05 m/s; the other threads are slack by 1-2 cm.
    m_eff = 1.8e-4 kg, zeta = 0.50 at any modulus: the analytic peak is c v (2.53 N at 180 GPa,
    0.358 N at 3.6 GPa, c growing as the root of the stiffness)."""

    def build() -> tuple[Model, State, np.ndarray]:
        net = NetParams(side=0.04, actuator_mass=3.6e-4, youngs_modulus=youngs_modulus)
        model = build_model(_far_box(), net=net)  # type: ignore[arg-type]
        l0 = model.rest_length
        x = np.array([[0.0, 0, 0], [l0 - 1e-6, 0, 0], [0.0, 0.5 * l0, 0], [0.3 * l0, 0.5 * l0, 0]])
        v = np.zeros((4, 3))
        v[1, 0] = 0.05
        return model, _state(model, x, v), np.zeros((1, 4, 3))

    return build


def _tiny_net(
    compress: float, youngs_modulus: float = NetParams.youngs_modulus
) -> tuple[Model, np.ndarray]:
    """A 3 x 3 net (10 kg corners, light edge and centre nodes), its rest layout scaled by
    ``compress`` (every thread slack by (1 - compress) l0)."""
    net = NetParams(side=0.08, youngs_modulus=youngs_modulus)
    model = build_model(_far_box(), net=net)  # type: ignore[arg-type]
    return model, model.rest_positions * compress


def _actuator_snap(
    v0: float, thrust: float, gap: float, youngs_modulus: float = NetParams.youngs_modulus
) -> Callable[[], tuple]:
    def build() -> tuple[Model, State, np.ndarray]:
        model, x = _tiny_net(0.7, youngs_modulus)
        l0 = model.rest_length
        # Actuator 0 (node 0) a gap short of l0 from the edge node 1, moving away from it along
        # -x; node 1's other threads and actuator 0's other thread are slack by >= 1 cm.
        x[0] = x[1] - np.array([l0 - gap, 0.0, 0.0])
        v = np.zeros_like(x)
        v[0, 0] = -v0
        f = np.zeros((1, 4, 3))
        f[0, 0, 0] = -thrust
        return model, _state(model, x, v), f

    return build


def _node_strike(mass: float, v: float, offset: tuple[float, float]) -> Callable[[], tuple]:
    """Node 0 of a 2 x 2 net of 3.6e-4 kg nodes 1 um above the top face of a 2 cm box of
    ``mass`` [kg] at ``offset`` [m] from the face's centre, approaching at v [m/s]; the other
    nodes 3 cm higher (their threads slack and off the box)."""

    def build() -> tuple[Model, State, np.ndarray]:
        shape = box_debris((0.02, 0.02, 0.02), mass=mass, sdf_spacing=0.001)
        net = NetParams(side=0.04, actuator_mass=3.6e-4)
        model = build_model(shape, net=net, contact=ContactParams())
        top = 0.01
        ox, oy = offset
        x = np.array(
            [
                [ox, oy, top + KAPPA + 1e-6],
                [ox + 0.018, oy, top + 0.03],
                [ox + 0.018, oy + 0.01, top + 0.03],
                [ox + 0.028, oy + 0.01, top + 0.03],
            ]
        )
        vel = np.zeros((4, 3))
        vel[0, 2] = -v
        return model, _state(model, x, vel, pos=np.zeros(3)), np.zeros((1, 4, 3))

    return build


def _node_lands(gap: float) -> Callable[[], tuple]:
    """Node 0 of the 2 x 2 net ``gap`` [m] above the top face of a 100 kg, 20 cm box, falling at
    0.1 m/s: it touches inside a step at every dt (2.5 ms for 0.25 mm), so the estimate's
    arrival speed is carried from the start of the step to the touch."""

    def build() -> tuple[Model, State, np.ndarray]:
        shape = box_debris((0.2, 0.2, 0.02), mass=100.0, sdf_spacing=0.002)
        net = NetParams(side=0.04, actuator_mass=3.6e-4)
        model = build_model(shape, net=net, contact=ContactParams())
        l0 = model.rest_length
        z = 0.01 + KAPPA + gap
        x = np.array(
            [
                [0.0, 0.0, z],
                [0.5 * l0, 0.0, z + 0.03],
                [0.0, 0.5 * l0, z + 0.01],
                [0.5 * l0, 0.5 * l0, z + 0.04],
            ]
        )
        vel = np.zeros((4, 3))
        vel[0, 2] = -0.1
        return model, _state(model, x, vel, pos=np.zeros(3)), np.zeros((1, 4, 3))

    return build


def _thread_strike(rise: float) -> Callable[[], tuple]:
    """Thread 0-1 of the 2 x 2 net over the top face of a 100 kg, 20 cm box, both ends falling at
    0.1 m/s, node 0 1 um above the face and node 1 ``rise`` [m] higher (the thread 1 % slack):
    tilted, the node strikes alone and its thread points follow (after 4-11 ms for 1.5 mm, when
    the node has rebounded), but a 25 ms step ends with them all inside the debris; flat (rise
    0), the node and the thread's points touch together and share the pulse. Nodes 2 and 3 are
    3 cm higher."""

    def build() -> tuple[Model, State, np.ndarray]:
        shape = box_debris((0.2, 0.2, 0.02), mass=100.0, sdf_spacing=0.002)
        net = NetParams(side=0.04, actuator_mass=3.6e-4)
        model = build_model(shape, net=net, contact=ContactParams())
        l0 = model.rest_length
        z = 0.01 + KAPPA + 1e-6
        x = np.array(
            [
                [-0.5 * l0, 0.0, z],
                [0.49 * l0, 0.0, z + rise],
                [-0.5 * l0, 0.5 * l0, z + 0.03],
                [0.49 * l0, 0.5 * l0, z + 0.03],
            ]
        )
        vel = np.zeros((4, 3))
        vel[:2, 2] = -0.1
        return model, _state(model, x, vel, pos=np.zeros(3)), np.zeros((1, 4, 3))

    return build


def _spin_face(alpha0_deg: float) -> Callable[[], tuple]:
    """A resting node of the 2 x 2 net in the mid-plane of a 5 cm, 0.3 kg box spinning at
    6.28 rad/s (paper-d's rate) about z, 3 cm from the axis at ``alpha0_deg`` from the +x face's
    normal: the face sweeps into it (at 29.9 degrees, after 1 ms for -29.5) at the normal speed
    r omega sin(alpha), 0.094 m/s. In a 25 ms step the box turns 9 degrees past the touch, so
    the approach must be read in the start-of-step geometry; the other nodes 2-3 cm further out
    and up, their threads slack and off the box."""

    def build() -> tuple[Model, State, np.ndarray]:
        h, r = 0.025, 0.03
        shape = box_debris((2 * h, 2 * h, 2 * h), mass=0.3, sdf_spacing=0.001)
        net = NetParams(side=0.04, actuator_mass=3.6e-4)
        model = build_model(shape, net=net, contact=ContactParams())
        a = np.radians(alpha0_deg)
        p0 = np.array([r * np.cos(a), r * np.sin(a), 0.0])
        out = p0 / r
        up = np.array([0.0, 0.0, 1.0])
        x = np.array(
            [p0, p0 + 0.02 * (out + up), p0 + 0.02 * out + 0.03 * up, p0 + 0.03 * (out + up)]
        )
        state = _state(model, x, np.zeros((4, 3)), pos=np.zeros(3))
        state.debris_omega[:] = [0.0, 0.0, 6.28]
        return model, state, np.zeros((1, 4, 3))

    return build


def _corners_pull() -> tuple[Model, State, np.ndarray]:
    """The 3 x 3 net, every thread 4 um slack (layout scaled by 1 - 1e-4), its four 10 kg
    corners leaving the centre diagonally at 0.05 m/s: the boundary threads snap first, their
    light nodes are flung inward and outward, and the threads to the centre follow."""
    model, x = _tiny_net(1.0 - 1e-4)
    v = np.zeros_like(x)
    act = model.actuators
    v[act] = 0.05 * x[act] / np.linalg.norm(x[act], axis=1, keepdims=True)
    return model, _state(model, x, v), np.zeros((1, 4, 3))


CASES: tuple[Case, ...] = (
    Case(
        "light-snap",
        "thread",
        _light_snap(),
        6e-5,
        "a thread between two 0.36 g nodes snaps taut at 0.05 m/s",
        refine=10,
    ),
    Case(
        "actuator-snap",
        "thread",
        _actuator_snap(0.05, 0.0, 1e-6),
        6e-5,
        "a 10 kg corner snaps its edge thread to a 0.27 g node at 0.05 m/s",
        refine=10,
    ),
    Case(
        "actuator-thrust",
        "thread",
        _actuator_snap(0.02, 50.0, 1.29e-5),
        1e-3,
        "the corner at 0.02 m/s under 50 N thrust snaps it 0.6 ms later (at 0.023 m/s)",
        refine=10,
    ),
    Case(
        "node-face",
        "contact",
        _node_strike(100.0, 0.1, (0.0, 0.0)),
        6e-5,
        "a 0.36 g node strikes the face of a 100 kg box at 0.1 m/s",
        refine=4,
    ),
    Case(
        "node-light-box",
        "contact",
        _node_strike(2e-3, 0.1, (0.007, 0.005)),
        6e-5,
        "the node strikes a 2 g, 2 cm box off centre at 0.1 m/s (the box's mass matters)",
        refine=4,
    ),
    Case(
        "node-lands",
        "contact",
        _node_lands(2.5e-4),
        3.5e-3,
        "a node falling at 0.1 m/s lands on a 100 kg box 2.5 ms later, inside a step",
        refine=4,
    ),
    Case(
        "thread-tilted",
        "contact",
        _thread_strike(1.5e-3),
        6e-5,
        "a thread tilted by 2 degrees falls on a 100 kg box at 0.1 m/s: its node strikes alone",
        refine=4,
    ),
    Case(
        "spin-face",
        "contact",
        _spin_face(-29.5),
        3e-3,
        "the face of a 0.3 kg box spinning at 6.28 rad/s sweeps into a resting node at 0.094 m/s",
        refine=4,
    ),
    Case(
        "corners-pull",
        "thread",
        _corners_pull,
        3e-3,
        "a 3 x 3 net, slack by 4 um, pulled by its corners at 0.05 m/s (a cascade of snaps)",
    ),
    # The pulses of threads 50 times softer last 7 times longer (1 / omega ~ k^-1/2): so do
    # the windows. Their reference step is 6 times longer too (its limit goes as k^-1/2), and
    # the damper's sampled jump, k h / c, with it (c ~ k^1/2): refine = 40 brings it to 1.5 %.
    Case(
        "light-snap-soft",
        "thread",
        _light_snap(SOFT_MODULUS),
        4.2e-4,
        "light-snap with threads of 3.6 GPa (the paper's allowable tension's modulus)",
        refine=40,
    ),
    Case(
        "actuator-snap-soft",
        "thread",
        _actuator_snap(0.05, 0.0, 1e-6, SOFT_MODULUS),
        4.2e-4,
        "actuator-snap with threads of 3.6 GPa",
        refine=40,
    ),
)


def _event_force(
    kind: str, model: Model, state: State, new: State, info, dt: float
) -> tuple[float, float]:
    """(step average, estimate) of one XPBD step, the largest over threads or contact points."""
    if kind == "thread":
        avg = float(info.tension.max())
        est = float(thread_peak_tension(model, state, new, info, dt).max())
        return avg, est
    if info.contacts.count == 0:
        return 0.0, 0.0
    avg = float(np.einsum("ci,ci->c", info.contact_force, info.contacts.normal).max())
    est = float(contact_peak_force(model, state, info, dt).max())
    return avg, est


def _reference_peak(case: Case, model: Model, state: State, thrust: np.ndarray) -> float:
    dt = REFERENCE_SAFETY * model.reference_dt_max() / case.refine
    peak = 0.0
    for _ in range(math.ceil(case.window / dt)):
        state, info = step(model, state, thrust, dt, integrator=Integrator.REFERENCE)
        if case.kind == "thread":
            peak = max(peak, float(info.tension.max()))
        elif info.contacts.count:
            fn = np.einsum("ci,ci->c", info.contact_force, info.contacts.normal)
            peak = max(peak, float(fn.max()))
    return peak


def run_case(case: Case, dts: tuple[float, ...] = DTS) -> CaseResult:
    """The reference peak and, per XPBD step dt [s], the largest step average and estimate."""
    model, start, thrust = case.build()
    reference = _reference_peak(case, model, start, thrust)
    average: dict[float, float] = {}
    estimate: dict[float, float] = {}
    for dt in dts:
        state = start
        avg = est = 0.0
        for _ in range(max(1, math.ceil(case.window / dt - 1e-9))):
            new, info = step(model, state, thrust, dt, integrator=Integrator.XPBD)
            a, e = _event_force(case.kind, model, state, new, info, dt)
            avg, est = max(avg, a), max(est, e)
            state = new
        average[dt], estimate[dt] = avg, est
    return CaseResult(case.name, case.kind, reference, average, estimate)


def report(results: list[CaseResult], machine: dict, command: str) -> str:
    lines = [
        "Resolved peak forces: physics.peaks estimate from XPBD steps vs the reference",
        f"command: {command}",
        f"machine: {machine['cpu']} ({machine['cores_usable']} of {machine['cores']} cores), "
        f"{machine['platform']}, python {machine['python']}, numpy {machine['numpy']}",
        "",
    ]
    head = f"{'case':<18} {'kind':<8} {'ref [N]':>9}"
    for dt in DTS:
        ms = f"{dt * 1e3:g}ms"
        head += f" | {'avg ' + ms:>10} {'est ' + ms:>10} {'ratio':>6}"
    lines += [head, "-" * len(head)]
    for r in results:
        row = f"{r.name:<18} {r.kind:<8} {r.reference:9.4f}"
        for dt in DTS:
            row += f" | {r.average[dt]:10.4g} {r.estimate[dt]:10.4f} {r.ratio(dt):6.3f}"
        lines.append(row)
    lines.append("")
    lines += [f"{c.name}: {c.description}" for c in CASES]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m physics.bench_peaks",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--json", action="store_true", help="print JSON rows instead of a table")
    args = parser.parse_args(argv)
    machine, command = machine_info(), command_line()
    results = [run_case(c) for c in tqdm(CASES, desc="bench_peaks", unit="case")]
    if args.json:
        rows = [
            {
                "case": r.name,
                "kind": r.kind,
                "reference_n": r.reference,
                "dt": dt,
                "average_n": r.average[dt],
                "estimate_n": r.estimate[dt],
                "ratio": r.ratio(dt),
                "machine": machine,
                "command": command,
            }
            for r in results
            for dt in DTS
        ]
        print(json.dumps(rows, indent=2))
    else:
        print(report(results, machine, command))
    return 0


if __name__ == "__main__":
    sys.exit(main())
