"""Throughput of the physics core: ``python -m physics.bench [--quick] [--repeat N] [--json]``.

What is measured. The wall time of ``physics.step`` (everything a step does: threads, contact
detection against the debris SDF, contact response, debris rotation, the ``StepInfo``), for both
integrators, with the debris *in contact* with the net, since contact is the expensive part and
the part a capture spends its time in:

* ``Integrator.XPBD`` at dt = 1e-3 s (the workhorse), with each ``ThreadSolver``: ``direct`` (the
  default: threads solved to a physical strain) and ``sweeps`` (one Gauss-Seidel pass);
* ``Integrator.REFERENCE`` at dt = 0.95 * ``model.reference_dt_max()`` (about 2e-6 s, the
  largest step it is stable at).

The contact state is made once per net size and thread solver: scenario ``paper-a`` on
``random_debris(0)``, stepped with XPBD (that thread solver) at 1e-3 s from t = 0 for at least 2 s
of simulated time (first contact comes at about 1 s and is intermittent until about 1.8 s) and
until the debris has touched the net without a break for 0.1 s, at B = 1, then replicated B times
with ``State.concatenate``. Every timed run of a solver starts from that same state; the
reference starts from the direct solver's.
``xpbd/direct`` is timed up to 32 x 32 nodes at B = 1 and 16 x 16 at B = 64 (its banded
factorisation costs O(T n^2) per simulation). Steps are timed with
``time.perf_counter`` after a few warm-up steps; the step count of a run is chosen from the
warm-up so that a run lasts about ``--seconds``, bounded to 20-200 XPBD steps (at most 0.2 s of
simulated time, so every run stays in contact) and 20-2000 reference steps, and the figure
reported is the median over ``--repeat`` runs.

Two tables:

1. Real-time factor of the default net (16 x 16 nodes) at B = 1 and B = 64.
2. Cost of one step against the net size, 8 x 8 to 64 x 64 nodes (``NetParams(side=(n - 1) *
   0.04)``, thread length unchanged), at the same B values: the step time, the time per node, and
   "linear?", the time per node relative to the 16 x 16 net (1.00: cost linear in the node
   count; below 1: a fixed per-step overhead is being spread over more nodes; above 1: worse
   than linear).

How to read RTF. The real-time factor is simulated seconds per wall-clock second, dt / (wall time
of one step): RTF 1 is real time, RTF 10 simulates 10 s in 1 s, RTF 0.01 needs 100 s of wall
time per simulated second. B simulations are stepped together as one batch, so each of them
advances at "RTF/sim"; the aggregate "B x RTF" is the simulated seconds of all B simulations
together per wall second (the figure that matters for collecting experience for training).
"contacts/sim" is the mean number of active contact points per simulation over the timed steps.

``--json`` prints the same as a JSON list of rows instead, each
``{"integrator", "B", "nodes", "rtf", "step_s", ...}`` (plus ``net``, ``dt``, ``rtf_aggregate``,
``step_s_per_node``, ``linear``, ``steps``, ``contacts_per_sim``, and the ``machine``,
``command`` and ``settings`` of the run). The numbers depend on the machine and on what else
runs on it (the header prints the CPU time / wall time of the run, flagged below 0.9 when other
work took the CPU from it, and the load average before and after); numpy's BLAS threads play
little part (the step is elementwise).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

from physics import (
    Integrator,
    Model,
    NetParams,
    State,
    ThreadSolver,
    build_model,
    initial_state,
    paper_scenario,
    random_debris,
    step,
)

XPBD_DT = 1e-3
"""Step of the XPBD integrator [s]."""
REFERENCE_SAFETY = 0.95
"""The reference integrator runs at this fraction of ``model.reference_dt_max()``."""
SIDES = (8, 16, 32, 64)
"""Nodes per side of the nets of the size sweep."""
DEFAULT_SIDE = 16
BATCHES = (1, 64)
SCENARIO = "paper-a"
PREROLL_MIN_S = 2.0
"""Pre-roll at least this long [s]: first contact of paper-a is at ~1 s, sustained from ~1.8 s."""
PREROLL_HOLD_S = 0.1
"""Pre-roll until every simulation has been in contact without a break for this long [s]."""
PREROLL_MAX_S = 6.0
WARMUP_STEPS = 5
MIN_STEPS = 20
MAX_STEPS = {Integrator.XPBD: 200, Integrator.REFERENCE: 2000}
"""Most steps of a timed run: 200 XPBD steps keep it within 0.2 s of the contact state."""
CASES: tuple[tuple[Integrator, ThreadSolver | None], ...] = (
    (Integrator.XPBD, ThreadSolver.DIRECT),
    (Integrator.XPBD, ThreadSolver.SWEEPS),
    (Integrator.REFERENCE, None),
)
DIRECT_MAX_NODES = 32 * 32
DIRECT_MAX_NODES_BATCHED = 16 * 16
"""``ThreadSolver.DIRECT`` costs O(T n^2) per simulation (a banded factorisation): it is timed up
to 32 x 32 at B = 1 and up to 16 x 16 at larger B (64 x 64 costs about 0.1 s a step at B = 1, and
its pre-roll alone would take minutes)."""


@dataclass
class Row:
    integrator: str
    threads: str | None
    B: int
    nodes: int
    net: str
    dt: float
    steps: int
    step_s: float
    contacts_per_sim: float
    finite: bool

    @property
    def label(self) -> str:
        return self.integrator if self.threads is None else f"{self.integrator}/{self.threads}"

    @property
    def rtf(self) -> float:
        return self.dt / self.step_s

    def as_dict(self, linear: float | None) -> dict:
        return {
            "integrator": self.integrator,
            "threads": self.threads,
            "B": self.B,
            "nodes": self.nodes,
            "rtf": self.rtf,
            "step_s": self.step_s,
            "net": self.net,
            "dt": self.dt,
            "rtf_aggregate": self.B * self.rtf,
            "step_s_per_node": self.step_s / self.nodes,
            "linear": linear,
            "steps": self.steps,
            "contacts_per_sim": self.contacts_per_sim,
            "finite": self.finite,
        }


def machine_info() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    usable: int | None
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count()
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "cpu": cpu,
        "cores": os.cpu_count(),
        "cores_usable": usable,
    }


def _loadavg() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def command_line() -> str:
    argv = getattr(sys, "orig_argv", None) or [sys.executable, *sys.argv]
    return shlex.join(argv)


def contact_state(model: Model, threads: ThreadSolver = ThreadSolver.DIRECT) -> State:
    """B = 1 state of ``SCENARIO`` with the debris in sustained contact (XPBD pre-roll).

    The pre-roll uses the thread solver that will be timed: a net stretched by the sweeps
    springs back under the direct solve and loses the contact.
    """
    state = initial_state(model, [paper_scenario(SCENARIO)], [0])
    hold = round(PREROLL_HOLD_S / XPBD_DT)
    run = 0
    for k in range(1, round(PREROLL_MAX_S / XPBD_DT) + 1):
        state, info = step(model, state, None, XPBD_DT, threads=threads)
        in_contact = np.bincount(info.contacts.env, minlength=state.batch_size) > 0
        run = run + 1 if in_contact.all() else 0
        if run >= hold and k * XPBD_DT >= PREROLL_MIN_S - 1e-9:
            return state
    raise RuntimeError(
        f"pre-roll: no sustained contact within {PREROLL_MAX_S} s ({model.num_nodes} nodes)"
    )


def time_steps(
    model: Model,
    state: State,
    integrator: Integrator,
    threads: ThreadSolver | None,
    dt: float,
    n: int,
) -> tuple[float, float, bool]:
    """Wall time of n steps from ``state`` [s], mean contacts per simulation, all finite?"""
    s = state
    contacts = 0
    t0 = time.perf_counter()
    for _ in range(n):
        s, info = step(
            model, s, None, dt, integrator=integrator, threads=threads or ThreadSolver.DIRECT
        )
        contacts += info.contacts.count
    wall = time.perf_counter() - t0
    return wall, contacts / (n * state.batch_size), bool(s.finite().all())


def measure(
    model: Model,
    state: State,
    integrator: Integrator,
    threads: ThreadSolver | None,
    dt: float,
    seconds: float,
    repeat: int,
    net: str,
) -> Row:
    warm, _, _ = time_steps(model, state, integrator, threads, dt, WARMUP_STEPS)
    n = int(np.clip(round(seconds / (warm / WARMUP_STEPS)), MIN_STEPS, MAX_STEPS[integrator]))
    walls, contacts, finite = [], 0.0, True
    for _ in range(repeat):
        wall, c, ok = time_steps(model, state, integrator, threads, dt, n)
        walls.append(wall)
        contacts, finite = c, finite and ok
    return Row(
        integrator=integrator.value,
        threads=None if threads is None else threads.value,
        B=state.batch_size,
        nodes=model.num_nodes,
        net=net,
        dt=dt,
        steps=n,
        step_s=statistics.median(walls) / n,
        contacts_per_sim=contacts,
        finite=finite,
    )


def run(seconds: float, repeat: int, batches: tuple[int, ...], progress: bool) -> list[Row]:
    total = len(SIDES) * (1 + len(batches) * len(CASES))
    rows: list[Row] = []
    with tqdm(total=total, desc="bench", unit="task", disable=not progress) as bar:
        for side in SIDES:
            net = f"{side}x{side}"
            bar.set_postfix_str(f"{net} pre-roll")
            model = build_model(random_debris(0), net=NetParams(side=(side - 1) * 0.04))
            bases = {ThreadSolver.SWEEPS: contact_state(model, ThreadSolver.SWEEPS)}
            if model.num_nodes <= DIRECT_MAX_NODES:
                bases[ThreadSolver.DIRECT] = contact_state(model, ThreadSolver.DIRECT)
            bar.update()
            for b in batches:
                for integ, threads in CASES:
                    bar.update()
                    limit = DIRECT_MAX_NODES if b == 1 else DIRECT_MAX_NODES_BATCHED
                    if threads is ThreadSolver.DIRECT and model.num_nodes > limit:
                        continue
                    # Each starts from a pre-roll with its own thread solver; the reference from
                    # the physical (direct) one where there is one.
                    base = bases.get(threads or ThreadSolver.DIRECT, bases[ThreadSolver.SWEEPS])
                    state = State.concatenate([base] * b)
                    bar.set_postfix_str(f"{net} B={b} {integ.value}")
                    dt = (
                        XPBD_DT
                        if integ is Integrator.XPBD
                        else (REFERENCE_SAFETY * model.reference_dt_max())
                    )
                    rows.append(measure(model, state, integ, threads, dt, seconds, repeat, net))
    return rows


def linear_ratios(rows: list[Row]) -> list[float | None]:
    ref = {(r.label, r.B): r.step_s / r.nodes for r in rows if r.nodes == DEFAULT_SIDE**2}
    out: list[float | None] = []
    for r in rows:
        base = ref.get((r.label, r.B))
        out.append(None if base is None else (r.step_s / r.nodes) / base)
    return out


def _fmt_load(machine: dict) -> str:
    load = machine.get("load_average") or {}
    before, after = load.get("before"), load.get("after")
    share = machine.get("cpu_share")
    text = f"bench took {machine.get('bench_wall_s')} s wall, CPU time / wall time {share}"
    if before is not None and after is not None:
        text += f"; 1/5/15-min load average {before} before, {after} after"
    if share is not None and share < 0.9:
        text += " (the process was preempted by other work: timings are inflated)"
    return text


def report(rows: list[Row], machine: dict, command: str, settings: dict) -> str:
    lines = [
        "physics.bench: throughput of physics.step with the debris in contact",
        f"machine:  {machine['platform']}; Python {machine['python']}; numpy {machine['numpy']}",
        f"cpu:      {machine['cpu']}; {machine['cores']} cores"
        + (
            f" ({machine['cores_usable']} usable)"
            if machine["cores_usable"] != machine["cores"]
            else ""
        ),
        f"run:      {_fmt_load(machine)}",
        f"command:  {command}",
        f"settings: scenario {settings['scenario']}, random_debris(0), contact pre-roll with XPBD "
        f"at 1e-3 s to t >= {PREROLL_MIN_S:g} s (per thread solver); "
        f"median of {settings['repeat']} runs of up to "
        f"~{settings['seconds']:g} s ({MIN_STEPS}-{MAX_STEPS[Integrator.XPBD]} XPBD, "
        f"{MIN_STEPS}-{MAX_STEPS[Integrator.REFERENCE]} reference steps)",
        "",
        f"Real-time factor, default net {DEFAULT_SIDE} x {DEFAULT_SIDE} ({DEFAULT_SIDE**2} nodes), "
        "debris in contact",
        f"{'integrator':<16} {'dt [s]':>8} {'B':>4} {'steps':>6} {'step [ms]':>10} "
        f"{'RTF/sim':>10} {'B x RTF':>10} {'contacts/sim':>13}",
    ]
    for r in rows:
        if r.nodes != DEFAULT_SIDE**2:
            continue
        lines.append(
            f"{r.label:<16} {r.dt:>8.2e} {r.B:>4d} {r.steps:>6d} {r.step_s * 1e3:>10.3f} "
            f"{r.rtf:>10.4g} {r.B * r.rtf:>10.4g} {r.contacts_per_sim:>13.1f}"
            + ("" if r.finite else "  NON-FINITE")
        )
    lines += [
        "",
        "Cost of a step against the net size (debris in contact); linear? = time per node "
        f"relative to {DEFAULT_SIDE} x {DEFAULT_SIDE}",
        f"{'integrator':<16} {'B':>4} {'net':>6} {'nodes':>6} {'step [ms]':>10} "
        f"{'per node [us]':>14} {'linear?':>8} {'RTF/sim':>10}",
    ]
    pairs = zip(rows, linear_ratios(rows), strict=True)
    order = sorted(pairs, key=lambda p: (p[0].label, p[0].B))
    for r, lin in order:
        lines.append(
            f"{r.label:<16} {r.B:>4d} {r.net:>6} {r.nodes:>6d} {r.step_s * 1e3:>10.3f} "
            f"{r.step_s / r.nodes * 1e6:>14.3f} {'' if lin is None else f'{lin:.2f}':>8} "
            f"{r.rtf:>10.4g}" + ("" if r.finite else "  NON-FINITE")
        )
    lines += [
        "",
        "RTF = simulated s per wall s (1 = real time); RTF/sim is each of the B simulations "
        "stepped together, B x RTF their aggregate. xpbd/direct is timed up to "
        f"{DIRECT_MAX_NODES} nodes at B = 1 and {DIRECT_MAX_NODES_BATCHED} at larger B (its "
        "banded factorisation costs O(T n^2)).",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m physics.bench",
        description="Real-time factor and step cost of both integrators with the debris in "
        "contact (see the module docstring for how to read them).",
    )
    parser.add_argument("--quick", action="store_true", help="short runs, for a smoke test")
    parser.add_argument(
        "--repeat", type=int, default=None, help="timed runs per case, median reported (7; 2 quick)"
    )
    parser.add_argument(
        "--seconds",
        type=float,
        default=None,
        help="target wall time of one timed run [s] (0.5; 0.05 quick)",
    )
    parser.add_argument("--json", action="store_true", help="print JSON instead of tables")
    args = parser.parse_args(argv)
    repeat = args.repeat if args.repeat is not None else (2 if args.quick else 7)
    seconds = args.seconds if args.seconds is not None else (0.05 if args.quick else 0.5)
    if repeat < 1:
        parser.error("--repeat: must be at least 1")
    if seconds <= 0:
        parser.error("--seconds: must be positive")

    machine = machine_info()
    command = command_line()
    settings = {
        "scenario": SCENARIO,
        "debris": "random_debris(0)",
        "repeat": repeat,
        "seconds": seconds,
        "quick": args.quick,
        "xpbd_dt": XPBD_DT,
        "reference_dt": f"{REFERENCE_SAFETY} * model.reference_dt_max()",
    }
    load_before = _loadavg()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    rows = run(seconds, repeat, BATCHES, progress=not args.json)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    machine["load_average"] = {"before": load_before, "after": _loadavg()}
    machine["cpu_share"] = round(cpu / wall, 3)
    machine["bench_wall_s"] = round(wall, 1)
    if args.json:
        # A list of rows, as the issue asks; each row carries the machine and the command too,
        # so that a row copied elsewhere still says where it was measured.
        out = [
            {**r.as_dict(lin), "machine": machine, "command": command, "settings": settings}
            for r, lin in zip(rows, linear_ratios(rows), strict=True)
        ]
        print(json.dumps(out, indent=2))
    else:
        print(report(rows, machine, command, settings))
    return 0 if all(r.finite for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
