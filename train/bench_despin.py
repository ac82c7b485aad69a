"""The first half second of a capture against the reference: ``python -m train.bench_despin``.

What it answers. Whether XPBD's contacts pass the net's load to the debris as the model's
equations do (eqs. 4-9: the soft-sphere normal force and Coulomb friction on every point in
contact), measured where it matters for the paper's headline: the despin of the debris while
the SMC wraps the net round it. Paper scenarios a (1 rad/s) and d (6.28 rad/s), one batch, fly
freely with 1 ms XPBD steps to ``--start`` (0.95 s, before first contact at 0.99-1.03 s), and
from that same state run ``--duration`` seconds (0.55 s) under the SMC (``agents.SMCPolicy``,
50 ms control period) with:

* ``Integrator.REFERENCE`` at ``physics.bench.REFERENCE_SAFETY`` (0.95) times
  ``model.reference_dt_max()`` (about 2e-6 s): the explicit integration of the paper's
  equations, which resolves every contact and snap;
* ``Integrator.XPBD`` with the direct thread solve at 1, 5 and 25 ms (``physics.DEFAULT_DT``).

Per scenario and integrator it prints the debris' spin rate at the start of the window and at
its end, the despin (their difference) and its ratio to the reference's, and the impulses the
net's contacts gave the debris over the window: normal, integral of F_n dt [N s], and
tangential, integral of |F_t| dt [N s] (friction), from each step's contact forces (the step
averages, ``StepInfo.contact_force``, times the step); and the thread tension's resolved peak
(``StepInfo.tension_peak``; the reference's own tension): the median over the window's 50 ms
records in contact of each record's largest, and the window's largest. The reference takes most
of the time
(2 min 14 s for the default window on the 2-core machine of the README's figures); ``--json``
prints the rows instead of the table, with the machine and the command.

How to read it. The window holds paper-d's first wrap (1.25-1.45 s), where the reference loses
2 of its 6.28 rad/s. A despin ratio well below 1 means the contacts pass too little of the net's
load: Coulomb friction is bounded by the normal force, so the normal impulse column says
whether the friction law or the normal force is short. A peak tension ratio well below 1 means
the step does not build the load that the reference's threads carry, which no estimate of a
snap's peak can recover.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

from agents import PolicyController, make_policy
from physics import Integrator, build_model, initial_state, paper_scenario, step
from physics.bench import REFERENCE_SAFETY, command_line, machine_info

__all__ = ["SCENARIOS", "DespinRow", "main", "run_window"]

SCENARIOS = ("paper-a", "paper-d")
"""Run as one batch (they share the paper's debris)."""
XPBD_DTS = (1e-3, 5e-3, 25e-3)
"""XPBD steps compared [s]: the baseline, an intermediate one and ``physics.DEFAULT_DT``."""
CONTROL_PERIOD = 0.05
"""The SMC acts every 50 ms [s], as in the env and ``netcapture simulate``."""
RECORD_PERIOD = 0.05
"""The records over which the peak tension is taken [s], as ``netcapture simulate`` keeps them."""


@dataclass(frozen=True)
class DespinRow:
    scenario: str
    integrator: str
    dt: float
    """Step [s]."""
    spin_start: float
    """Spin rate at the window's start [rad/s]."""
    spin_end: float
    """Spin rate at the window's end [rad/s]."""
    normal_impulse: float
    """Integral of the contacts' normal force on the debris over the window [N s]."""
    friction_impulse: float
    """Integral of the magnitude of their tangential force [N s]."""
    peak_tension_median: float | None
    """Median over the window's 50 ms records in contact (any step touched) of each record's
    largest thread tension [N]: the resolved peak (``StepInfo.tension_peak``, the reference's
    own tension), as ``netcapture simulate`` records it; None if no record touched."""
    peak_tension_max: float
    """The window's largest thread tension [N], the same estimate."""

    @property
    def despin(self) -> float:
        return self.spin_start - self.spin_end


def _free_flight(start: float):  # type: ignore[no-untyped-def]
    scen = [paper_scenario(n) for n in SCENARIOS]
    model = build_model(scen[0].debris())
    state = initial_state(model, scen, [0] * len(scen))
    for _ in range(round(start / 1e-3)):
        state, _ = step(model, state, None, 1e-3)
    return model, state, np.asarray(scen[0].targets)


def run_window(
    model,
    start_state,
    targets: np.ndarray,
    integrator: Integrator,
    dt: float,
    duration: float,
    *,
    progress: bool = True,
) -> list[DespinRow]:  # type: ignore[no-untyped-def]
    """One integrator over the window from ``start_state``: a row per scenario."""
    state = start_state
    bsz = state.batch_size
    ctrl = PolicyController(make_policy("smc"), model, targets)
    first = np.full(bsz, np.nan)
    per = max(1, round(CONTROL_PERIOD / dt))
    normal = np.zeros(bsz)
    friction = np.zeros(bsz)
    spin0 = np.linalg.norm(state.debris_omega, axis=1)
    info = None
    thrust = np.zeros((bsz, 4, 3))
    n = round(duration / dt)
    # Per 50 ms record (as ``netcapture simulate`` keeps them): the largest peak tension, and
    # whether any step touched.
    records = max(1, round(duration / RECORD_PERIOD))
    rec_tension = np.zeros((records, bsz))
    rec_touched = np.zeros((records, bsz), dtype=bool)
    label = f"{integrator.value} {dt * 1e3:.3g} ms"
    for k in tqdm(range(n), desc=label, unit="step", disable=not progress, mininterval=1.0):
        if k % per == 0:
            thrust = ctrl(state, info, first)
        state, info = step(model, state, thrust, dt, integrator=integrator, peak_forces=True)
        r = min(int(k * dt / RECORD_PERIOD + 1e-9), records - 1)
        assert info.tension_peak is not None  # peak_forces=True: both integrators set it
        rec_tension[r] = np.maximum(rec_tension[r], info.tension_peak.max(axis=1))
        con = info.contacts
        if con.count:
            touched = np.unique(con.env)
            rec_touched[r, touched] = True
            first[touched] = np.where(np.isnan(first[touched]), state.t[touched], first[touched])
            f = np.asarray(info.contact_force, dtype=float)
            fn = np.einsum("ci,ci->c", f, con.normal)
            ft = np.linalg.norm(f - fn[:, None] * con.normal, axis=1)
            np.add.at(normal, con.env, fn * dt)
            np.add.at(friction, con.env, ft * dt)
    spin1 = np.linalg.norm(state.debris_omega, axis=1)
    return [
        DespinRow(
            SCENARIOS[b],
            integrator.value,
            dt,
            float(spin0[b]),
            float(spin1[b]),
            float(normal[b]),
            float(friction[b]),
            _median_or_none(rec_tension[rec_touched[:, b], b]),
            float(rec_tension[:, b].max()),
        )
        for b in range(bsz)
    ]


def _median_or_none(values: np.ndarray) -> float | None:
    return float(np.median(values)) if values.size else None


def report(rows: list[DespinRow], args: argparse.Namespace, machine: dict, command: str) -> str:
    lines = [
        "Despin and contact impulses over a capture window: XPBD against the reference",
        f"command: {command}",
        f"machine: {machine['cpu']} ({machine['cores_usable']} of {machine['cores']} cores), "
        f"{machine['platform']}, python {machine['python']}, numpy {machine['numpy']}",
        f"window: {args.start:g} s to {args.start + args.duration:g} s, SMC from first contact",
        "",
    ]
    head = (
        f"{'scenario':<9} {'integrator':<10} {'dt [ms]':>8} {'spin0':>7} {'spin1':>7} "
        f"{'despin':>7} {'x ref':>6} {'normal [N s]':>12} {'x ref':>6} {'friction [N s]':>14} "
        f"{'x ref':>6} {'peak T median [N]':>17} {'x ref':>6} {'peak T max [N]':>14}"
    )
    lines += [head, "-" * len(head)]

    def x(a: float, b: float) -> str:
        return f"{a / b:6.3f}" if b > 0 else f"{'-':>6}"

    def med(v: float | None) -> str:
        return "-" if v is None else f"{v:.4g}"

    for name in SCENARIOS:
        mine = [r for r in rows if r.scenario == name]
        ref = next(r for r in mine if r.integrator == Integrator.REFERENCE.value)
        for r in mine:
            lines.append(
                f"{r.scenario:<9} {r.integrator:<10} {r.dt * 1e3:8.3g} {r.spin_start:7.3f} "
                f"{r.spin_end:7.3f} {r.despin:7.3f} {x(r.despin, ref.despin)} "
                f"{r.normal_impulse:12.4g} {x(r.normal_impulse, ref.normal_impulse)} "
                f"{r.friction_impulse:14.4g} {x(r.friction_impulse, ref.friction_impulse)} "
                f"{med(r.peak_tension_median):>17} "
                f"{x(r.peak_tension_median or 0.0, ref.peak_tension_median or 0.0)} "
                f"{r.peak_tension_max:14.4g}"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m train.bench_despin",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--start", type=float, default=0.95, help="free flight before [s]")
    parser.add_argument(
        "--duration", type=float, default=0.55, help="window [s], a multiple of 0.025"
    )
    parser.add_argument("--json", action="store_true", help="print JSON rows instead of a table")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if not (0.0 <= args.start <= 0.95):
        parser.error(f"--start: must be in [0, 0.95] s (before first contact), got {args.start}")
    if not (0.0 < args.duration <= 5.0):
        parser.error(f"--duration: must be in (0, 5] s, got {args.duration}")
    # Every integrator must end the window together: a whole number of the coarsest step.
    coarse = max(XPBD_DTS)
    if abs(args.duration / coarse - round(args.duration / coarse)) > 1e-9:
        parser.error(f"--duration: must be a multiple of {coarse:g} s, got {args.duration}")
    machine, command = machine_info(), command_line()
    model, start, targets = _free_flight(args.start)
    progress = not args.no_progress
    rows = run_window(
        model,
        start,
        targets,
        Integrator.REFERENCE,
        REFERENCE_SAFETY * model.reference_dt_max(),
        args.duration,
        progress=progress,
    )
    for dt in XPBD_DTS:
        rows += run_window(
            model, start, targets, Integrator.XPBD, dt, args.duration, progress=progress
        )
    if args.json:
        out = [dict(r.__dict__, despin=r.despin, machine=machine, command=command) for r in rows]
        print(json.dumps(out, indent=2))
    else:
        print(report(rows, args, machine, command))
    return 0


if __name__ == "__main__":
    sys.exit(main())
