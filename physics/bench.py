"""Throughput of the physics core: ``python -m physics.bench [--quick] [--repeat N] [--json]``.

What it answers. How much faster per simulated second the *default* physics configuration is
than the *baseline* (the old one), measured in the same run, with the debris in contact:

* ``baseline``: ``Integrator.XPBD``, ``ThreadSolver.DIRECT``, dt = ``physics.BASELINE_DT`` (1 ms);
* ``default``: ``Integrator.XPBD``, ``ThreadSolver.DIRECT``, dt = ``physics.DEFAULT_DT`` (25 ms);
* context: ``sweeps`` (``ThreadSolver.SWEEPS`` at 1 ms, the env's old fast and stretchy option)
  and ``reference`` (``Integrator.REFERENCE`` at dt = 0.95 * ``model.reference_dt_max()``, about
  2e-6 s, the largest step it is stable at), at the default net only.

What is timed. The wall time of ``physics.step`` (everything a step does: threads, contact
detection against the debris SDF, contact response, debris rotation, the ``StepInfo``), with the
debris *in contact* with the net, since contact is the expensive part and the part a capture
spends its time in.

The contact state. One per net size: scenario ``paper-a`` on ``random_debris(0)``, stepped with
the baseline (direct threads at 1 ms) from t = 0 for at least 2 s of simulated time (first
contact comes at about 1 s and is intermittent until about 1.8 s) and until the debris has
touched the net without a break for 0.1 s, at B = 1, then replicated B times with
``State.concatenate``. *Every* configuration is timed from that same physical state, so the rows
of one net differ only in how they step. Nets too large for the baseline to pre-roll in
reasonable time (above 32 x 32 nodes) are pre-rolled with the default instead (column
"pre-roll"); the baseline is not timed on them.

Timed windows. Every timed run starts again from the contact state; the figure reported is the
median over ``--repeat`` runs. The runs of the configurations of one net and B are taken in turns
(run 1 of each, then run 2 of each, ...), so that a slow spell of a shared machine falls on all of
them alike and the speed-up, a ratio of two of them, holds. Steps are timed with
``time.perf_counter`` after a few warm-up steps; the step count of a run is chosen from the warm-up
so that a run lasts about ``--seconds``, bounded per configuration (column "steps"): the baseline
and the sweeps 20-200 steps (at most 0.2 s of simulated time), the default 5-20 steps (at most 0.5
s: at 25 ms a longer window would drift out of the contact state), the reference 20-2000 steps; a
row whose run is over 4x ``--seconds`` gets 3 runs. Column "in contact" is the fraction of timed
steps in which every simulation touched the debris. A row is skipped, and listed as such with the
reason, when its step would take over 4 s (predicted from its B = 1 row times B, or measured by its
first warm-up step), and a whole net when its pre-roll takes over 30 s of wall time: their runs
would take minutes (64 x 64 at B = 64 may be one of them, depending on the solver).

What it prints.

1. At the default net (16 x 16 nodes), B = 1 and B = 64: the step time and real-time factor of
   each configuration, and "speed-up", its RTF over the baseline's at the same B. The line
   under the table is the answer: the default's speed-up against the baseline per simulated
   second (the project's target is 20x).
2. The size sweep, 8 x 8 to 64 x 64 nodes (``NetParams(side=(n - 1) * 0.04)``, thread length
   unchanged), for the default at B = 1 and B = 64 and for the baseline where it is affordable
   (up to 32 x 32 at B = 1, 16 x 16 at B = 64: its banded factorisation costs O(T n^2)): the
   step time, the time per node, "linear?" (the time per node relative to the 16 x 16 net: 1.00
   is cost linear in the node count, below 1 a fixed per-step overhead spread over more nodes,
   above 1 worse than linear) and the speed-up where the baseline was timed. The line under it
   checks the target "cost per node at 32 x 32 no more than 1.5x that at 16 x 16" for the
   default.

How to read RTF. The real-time factor is simulated seconds per wall-clock second, dt / (wall time
of one step): RTF 1 is real time, RTF 10 simulates 10 s in 1 s, RTF 0.01 needs 100 s of wall
time per simulated second. B simulations are stepped together as one batch, so each of them
advances at "RTF/sim"; the aggregate "B x RTF" is the simulated seconds of all B simulations
together per wall second (the figure that matters for collecting experience for training).
"contacts/sim" is the mean number of active contact points per simulation over the timed steps.

How to read the figures. Absolute times depend on the machine and on what else runs on it, and
vary from run to run; compare *ratios within one run* (the speed-up, "linear?"), never a figure
of one run with a figure of another. The header prints the machine, the command, the CPU time /
wall time of the run (flagged below 0.9, when other work took the CPU from it) and the load
average before and after. numpy's BLAS threads play little part (the step is elementwise).

``--quick`` (a smoke test, not a measurement): nets 8 x 8 and 16 x 16, B = 1 and 4, a handful
of steps per run, one run per row.

``--json`` prints the same as a JSON list of rows instead, each
``{"config", "integrator", "threads", "B", "nodes", "rtf", "step_s", "speedup", ...}`` (plus
``net``, ``dt``, ``preroll``, ``rtf_aggregate``, ``step_s_per_node``, ``linear``, ``steps``,
``runs``, ``contacts_per_sim``, ``in_contact``, ``finite``, and the ``machine``, ``command``
and ``settings`` of the run). ``speedup`` is the row's RTF over the baseline's at the same net
and B (1.0 for the baseline itself; null where the baseline was not timed). Skipped rows have
``config`` ("all" with ``B`` null: the whole net), ``B``, ``nodes``, ``net`` and ``skipped``,
the reason, instead of figures.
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
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from physics import (
    BASELINE_DT,
    DEFAULT_DT,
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

SPEEDUP_TARGET = 20.0
"""The project's target: the default simulates this many times faster than the baseline."""
LINEAR_TARGET = 1.5
"""Target: the default's cost per node at 32 x 32 at most this times that at 16 x 16."""
REFERENCE_SAFETY = 0.95
"""The reference integrator runs at this fraction of ``model.reference_dt_max()``."""


@dataclass(frozen=True)
class Config:
    """A way of stepping the physics, and the bounds of its timed runs."""

    name: str
    integrator: Integrator
    threads: ThreadSolver | None
    dt: float | None
    """Step [s]; None: ``REFERENCE_SAFETY * model.reference_dt_max()``."""
    min_steps: int
    max_steps: int
    """Most steps of a timed run: keeps the run near the contact state it starts from."""
    quick_steps: int
    """Steps of a run with ``--quick``."""

    def step_of(self, model: Model) -> float:
        return self.dt if self.dt is not None else REFERENCE_SAFETY * model.reference_dt_max()

    @property
    def label(self) -> str:
        threads = "" if self.threads is None else f"/{self.threads.value}"
        return f"{self.integrator.value}{threads}"


BASELINE = Config("baseline", Integrator.XPBD, ThreadSolver.DIRECT, BASELINE_DT, 20, 200, 5)
DEFAULT = Config("default", Integrator.XPBD, ThreadSolver.DIRECT, DEFAULT_DT, 5, 20, 3)
SWEEPS = Config("sweeps", Integrator.XPBD, ThreadSolver.SWEEPS, BASELINE_DT, 20, 200, 5)
REFERENCE = Config("reference", Integrator.REFERENCE, None, None, 20, 2000, 5)
CONFIGS = (BASELINE, DEFAULT, SWEEPS, REFERENCE)
CONTEXT = (SWEEPS, REFERENCE)
"""Timed at the default net only."""

SIDES = (8, 16, 32, 64)
"""Nodes per side of the nets of the size sweep."""
QUICK_SIDES = (8, 16)
DEFAULT_SIDE = 16
BATCHES = (1, 64)
QUICK_BATCHES = (1, 4)
SCENARIO = "paper-a"
PREROLL_MIN_S = 2.0
"""Pre-roll at least this long [s]: first contact of paper-a is at ~1 s, sustained from ~1.8 s."""
PREROLL_HOLD_S = 0.1
"""Pre-roll until every simulation has been in contact without a break for this long [s]."""
PREROLL_MAX_S = 6.0
WARMUP_STEPS = 3
STEP_BUDGET_S = 4.0
"""A row whose step would take longer than this [s] is skipped (predicted from B = 1, at most
linear in B, or measured by the first warm-up step): its timed runs would take minutes."""
PREROLL_BUDGET_S = 30.0
"""A net whose pre-roll takes longer than this [s] of wall time is skipped."""
SLOW_REPEAT = 3
"""Runs of a row whose run is over 4x ``--seconds`` (the median of 3)."""
BASELINE_MAX_NODES = 32 * 32
BASELINE_MAX_NODES_BATCHED = 16 * 16
"""The baseline (``ThreadSolver.DIRECT`` at 1 ms) costs O(T n^2) per simulation (a banded
factorisation) for 40x the steps of the default: it is timed up to 32 x 32 at B = 1 and up to
16 x 16 at larger B; nets above 32 x 32 are pre-rolled with the default (a baseline pre-roll of
64 x 64 would take minutes)."""


@dataclass
class Row:
    config: str
    integrator: str
    threads: str | None
    B: int
    nodes: int
    net: str
    preroll: str
    dt: float
    steps: int
    runs: int
    step_s: float
    contacts_per_sim: float
    in_contact: float
    finite: bool

    @property
    def label(self) -> str:
        return self.integrator if self.threads is None else f"{self.integrator}/{self.threads}"

    @property
    def rtf(self) -> float:
        return self.dt / self.step_s

    def as_dict(self, linear: float | None, speedup: float | None) -> dict:
        return {
            "config": self.config,
            "integrator": self.integrator,
            "threads": self.threads,
            "B": self.B,
            "nodes": self.nodes,
            "rtf": self.rtf,
            "step_s": self.step_s,
            "speedup": speedup,
            "net": self.net,
            "preroll": self.preroll,
            "dt": self.dt,
            "rtf_aggregate": self.B * self.rtf,
            "step_s_per_node": self.step_s / self.nodes,
            "linear": linear,
            "steps": self.steps,
            "runs": self.runs,
            "contacts_per_sim": self.contacts_per_sim,
            "in_contact": self.in_contact,
            "finite": self.finite,
        }


def machine_info() -> dict:
    cpu = platform.processor() or platform.machine()
    fields: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip().lower()
                if not key and fields:
                    break  # the first processor's block is enough
                fields.setdefault(key, value.strip())
    except OSError:
        pass
    if "model name" in fields:
        cpu = fields["model name"]
        # A VM may show only the brand ("AMD EPYC"); family and model name the generation.
        if "cpu family" in fields and "model" in fields:
            cpu += f" (family {fields['cpu family']}, model {fields['model']})"
    usable: int | None
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count()
    import scipy

    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "simd": _numpy_simd(),
        "lapack": _lapack_kernels(),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "cores_usable": usable,
    }


def _numpy_simd() -> str:
    """The highest SIMD level numpy dispatches to on this CPU (e.g. ``X86_V3``: AVX2), or
    ``"unknown"``. Why it is recorded: numpy's loops take other code paths at other levels, and a
    capture amplifies any round-off difference (README, "Reproducing the figures"); measured on an
    AVX2 machine, its X86_V2 and X86_V3 loops gave the same captures bit for bit (AVX-512 was not
    tried), so the BLAS kernels (``_lapack_kernels``) are what is known to matter."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:  # numpy < 2 or another layout
        return "unknown"
    have = [k for k in __cpu_dispatch__ if __cpu_features__.get(k)]
    return have[-1] if have else "baseline"


def _lapack_kernels() -> str:
    """The BLAS under scipy's LAPACK (which factorises the threads' band) and the kernels it
    chose for this CPU, e.g. ``"OpenBLAS 0.3.30, Haswell kernels"``, or ``"unknown"``. Why it is
    recorded: OpenBLAS picks its kernels per CPU (``OPENBLAS_CORETYPE`` overrides the choice),
    and they round differently (README, "Reproducing the figures")."""
    import ctypes
    import glob

    import scipy

    here = os.path.dirname(scipy.__file__)
    for path in sorted(glob.glob(os.path.join(here, "..", "scipy.libs", "*openblas*"))):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for prefix in ("scipy_openblas", "openblas"):
            core = getattr(lib, f"{prefix}_get_corename", None)
            config = getattr(lib, f"{prefix}_get_config", None)
            if core is None or config is None:
                continue
            core.restype = config.restype = ctypes.c_char_p
            words = config().decode(errors="replace").split()
            version = " ".join(words[:2]) if len(words) >= 2 else "OpenBLAS"
            return f"{version}, {core().decode(errors='replace')} kernels"
    return "unknown"


def libraries(machine: dict) -> str:
    """numpy (and the SIMD level it runs) and scipy (and the kernels of its LAPACK) of a
    ``machine_info`` dict, e.g. ``"numpy 2.4.6 (X86_V3), scipy 1.17.1 (OpenBLAS 0.3.30, Haswell
    kernels)"``; ``?`` for a field that a saved report lacks."""
    m = machine
    return (
        f"numpy {m.get('numpy', '?')} ({m.get('simd', '?')}),"
        f" scipy {m.get('scipy', '?')} ({m.get('lapack', '?')})"
    )


def machine_summary() -> str:
    """One line naming what a figure was measured with: CPU, cores, Python and ``libraries``."""
    m = machine_info()
    return f"{m['cpu']}, {m['cores']} CPUs, Python {m['python']}, {libraries(m)}"


def load_average() -> list[float] | None:
    """The 1/5/15-minute load averages, or None where the platform has none."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def command_line() -> str:
    argv = getattr(sys, "orig_argv", None) or [sys.executable, *sys.argv]
    return shlex.join(argv)


def preroll_config(model: Model) -> Config:
    """The configuration that brings a net of this size into contact: the baseline where it is
    affordable, else the default."""
    return BASELINE if model.num_nodes <= BASELINE_MAX_NODES else DEFAULT


class Unaffordable(Exception):
    """A pre-roll or a timed run would take longer than its budget."""


def contact_state(model: Model, cfg: Config = BASELINE, budget_s: float | None = None) -> State:
    """B = 1 state of ``SCENARIO`` with the debris in sustained contact, stepped with ``cfg``;
    ``Unaffordable`` when that takes more than ``budget_s`` of wall time."""
    dt = cfg.step_of(model)
    state = initial_state(model, [paper_scenario(SCENARIO)], [0])
    hold = max(1, round(PREROLL_HOLD_S / dt))
    run = 0
    t0 = time.perf_counter()
    for k in range(1, round(PREROLL_MAX_S / dt) + 1):
        state, info = step(
            model,
            state,
            None,
            dt,
            integrator=cfg.integrator,
            threads=cfg.threads or ThreadSolver.DIRECT,
        )
        in_contact = np.bincount(info.contacts.env, minlength=state.batch_size) > 0
        run = run + 1 if in_contact.all() else 0
        if run >= hold and k * dt >= PREROLL_MIN_S - 1e-9:
            return state
        if budget_s is not None and time.perf_counter() - t0 > budget_s:
            raise Unaffordable(
                f"pre-roll with the {cfg.name} over its {budget_s:g} s budget at t = {k * dt:.2f} s"
            )
    raise RuntimeError(
        f"pre-roll ({cfg.name}): no sustained contact within {PREROLL_MAX_S} s "
        f"({model.num_nodes} nodes)"
    )


def time_steps(model: Model, state: State, cfg: Config, n: int) -> tuple[float, float, float, bool]:
    """Wall time of n steps of ``cfg`` from ``state`` [s], mean contacts per simulation, the
    fraction of steps in which every simulation was in contact, and whether all stayed finite."""
    dt = cfg.step_of(model)
    threads = cfg.threads or ThreadSolver.DIRECT
    s = state
    contacts = 0
    touching = 0
    t0 = time.perf_counter()
    for _ in range(n):
        s, info = step(model, s, None, dt, integrator=cfg.integrator, threads=threads)
        contacts += info.contacts.count
        touching += bool((np.bincount(info.contacts.env, minlength=s.batch_size) > 0).all())
    wall = time.perf_counter() - t0
    return wall, contacts / (n * state.batch_size), touching / n, bool(s.finite().all())


@dataclass
class Plan:
    """A configuration's timed runs at one net and B: steps per run and how many runs."""

    cfg: Config
    steps: int
    runs: int
    walls: list[float] = field(default_factory=list)
    contacts: float = 0.0
    touching: float = 0.0
    finite: bool = True


def plan(model: Model, state: State, cfg: Config, seconds: float, repeat: int, quick: bool) -> Plan:
    """Warm ``cfg`` up from ``state`` and choose its steps per run; ``Unaffordable`` when one
    step takes over ``STEP_BUDGET_S``."""
    first, _, _, _ = time_steps(model, state, cfg, 1)  # warm-up
    if first > STEP_BUDGET_S:
        raise Unaffordable(f"{first:.3g} s a step (budget {STEP_BUDGET_S:g} s)")
    if quick:
        return Plan(cfg, cfg.quick_steps, repeat)
    warm, _, _, _ = time_steps(model, state, cfg, WARMUP_STEPS)
    per_step = warm / WARMUP_STEPS
    n = int(np.clip(round(seconds / per_step), cfg.min_steps, cfg.max_steps))
    if n * per_step > 4 * seconds:
        repeat = min(repeat, SLOW_REPEAT)  # a slow row: a median of 3 still, not of 7
    return Plan(cfg, n, repeat)


def measure_interleaved(model: Model, state: State, plans: list[Plan]) -> None:
    """Time the runs of all ``plans`` in turns (run 1 of each, then run 2 of each, ...), so
    that a slow spell of the machine falls on every configuration alike and their ratios hold:
    on a shared VM the speed moves by tens of percent from one run to the next."""
    for r in range(max((p.runs for p in plans), default=0)):
        for p in plans:
            if r < p.runs:
                wall, p.contacts, p.touching, ok = time_steps(model, state, p.cfg, p.steps)
                p.walls.append(wall)
                p.finite = p.finite and ok


def row_of(model: Model, state: State, p: Plan, net: str, preroll: str) -> Row:
    """The table row of a timed plan (median run)."""
    return Row(
        config=p.cfg.name,
        integrator=p.cfg.integrator.value,
        threads=None if p.cfg.threads is None else p.cfg.threads.value,
        B=state.batch_size,
        nodes=model.num_nodes,
        net=net,
        preroll=preroll,
        dt=p.cfg.step_of(model),
        steps=p.steps,
        runs=p.runs,
        step_s=statistics.median(p.walls) / p.steps,
        contacts_per_sim=p.contacts,
        in_contact=p.touching,
        finite=p.finite,
    )


def planned(side: int, b: int) -> list[Config]:
    """The configurations timed on a ``side`` x ``side`` net at batch size b."""
    nodes = side * side
    limit = BASELINE_MAX_NODES if b == 1 else BASELINE_MAX_NODES_BATCHED
    cfgs = [BASELINE] if nodes <= limit else []
    cfgs.append(DEFAULT)
    if side == DEFAULT_SIDE:
        cfgs += CONTEXT
    return cfgs


@dataclass
class Skipped:
    config: str
    B: int | None
    """None: every B (the net's pre-roll was skipped)."""
    nodes: int
    net: str
    reason: str

    def as_dict(self) -> dict:
        return {
            "config": self.config,
            "B": self.B,
            "nodes": self.nodes,
            "net": self.net,
            "skipped": self.reason,
        }


def run(
    sides: tuple[int, ...],
    batches: tuple[int, ...],
    seconds: float,
    repeat: int,
    quick: bool,
    progress: bool,
) -> tuple[list[Row], list[Skipped]]:
    total = sum(1 + sum(len(planned(s, b)) for b in batches) for s in sides)
    rows: list[Row] = []
    skipped: list[Skipped] = []
    with tqdm(total=total, desc="bench", unit="task", disable=not progress) as bar:
        for side in sides:
            net = f"{side}x{side}"
            model = build_model(random_debris(0), net=NetParams(side=(side - 1) * 0.04))
            pre = preroll_config(model)
            bar.set_postfix_str(f"{net} pre-roll ({pre.name})")
            try:
                base = contact_state(model, pre, PREROLL_BUDGET_S)
            except Unaffordable as e:
                skipped.append(Skipped("all", None, model.num_nodes, net, str(e)))
                bar.update(1 + sum(len(planned(side, b)) for b in batches))
                continue
            bar.update()
            single: dict[str, float] = {}
            for b in batches:
                state = State.concatenate([base] * b)
                plans: list[Plan] = []
                for cfg in planned(side, b):
                    bar.set_postfix_str(f"{net} B={b} {cfg.name}")
                    # Predict from B = 1 (at most linear in B) before paying for a step.
                    guess = single.get(cfg.name, 0.0) * b
                    try:
                        if np.isinf(guess):
                            raise Unaffordable("over the step budget at a smaller B")
                        if guess > STEP_BUDGET_S:
                            raise Unaffordable(
                                f"about {guess:.3g} s a step from B = 1 x {b} "
                                f"(budget {STEP_BUDGET_S:g} s)"
                            )
                        plans.append(plan(model, state, cfg, seconds, repeat, quick))
                    except Unaffordable as e:
                        skipped.append(Skipped(cfg.name, b, model.num_nodes, net, str(e)))
                        # Over budget at this B is over it at every larger one: skip those
                        # unpaid (a 64 x 64 step at B = 64 took 464 s to find that out).
                        single[cfg.name] = np.inf
                        bar.update()
                bar.set_postfix_str(f"{net} B={b} timing {len(plans)} configs in turns")
                measure_interleaved(model, state, plans)
                for p in plans:
                    row = row_of(model, state, p, net, pre.name)
                    rows.append(row)
                    if b == 1:
                        single[p.cfg.name] = row.step_s
                    bar.update()
    return rows, skipped


def linear_ratios(rows: list[Row]) -> list[float | None]:
    """Time per node of each row relative to the same configuration and B at 16 x 16."""
    ref = {(r.config, r.B): r.step_s / r.nodes for r in rows if r.nodes == DEFAULT_SIDE**2}
    out: list[float | None] = []
    for r in rows:
        base = ref.get((r.config, r.B))
        out.append(None if base is None else (r.step_s / r.nodes) / base)
    return out


def speedups(rows: list[Row]) -> list[float | None]:
    """RTF of each row over the baseline's at the same net and B (None: baseline not timed)."""
    ref = {(r.nodes, r.B): r.rtf for r in rows if r.config == BASELINE.name}
    out: list[float | None] = []
    for r in rows:
        base = ref.get((r.nodes, r.B))
        out.append(None if base is None else r.rtf / base)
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


def _x(v: float | None) -> str:
    if v is None:
        return ""
    return f"{v:.1f}x" if v >= 10 else (f"{v:.2f}x" if v >= 0.1 else f"{v:.2g}x")


def speedup_summary(rows: list[Row]) -> list[str]:
    """The default's speed-up against the baseline per simulated second, per net and B."""
    ups = speedups(rows)
    lines = []
    for r, up in zip(rows, ups, strict=True):
        if r.config == DEFAULT.name and r.nodes == DEFAULT_SIDE**2 and up is not None:
            lines.append(
                f"  B = {r.B:>3d}: default RTF {r.rtf:.4g} / baseline RTF {r.rtf / up:.4g} "
                f"= {_x(up)}"
            )
    return lines


def linear_summary(rows: list[Row]) -> list[str]:
    """The default's cost per node at 32 x 32 against 16 x 16, per B, against the target."""
    lines = []
    for r, lin in zip(rows, linear_ratios(rows), strict=True):
        if r.config == DEFAULT.name and r.nodes == 32 * 32 and lin is not None:
            verdict = "meets" if lin <= LINEAR_TARGET else "misses"
            lines.append(
                f"  B = {r.B:>3d}: cost per node at 32 x 32 = {lin:.2f} x that at 16 x 16 "
                f"({verdict} the target <= {LINEAR_TARGET:g}x)"
            )
    return lines


def report(
    rows: list[Row], skipped: list[Skipped], machine: dict, command: str, settings: dict
) -> str:
    runs = (
        f"{settings['repeat']} run(s) of a few steps each (--quick: a smoke test, not a "
        "measurement)"
        if settings["quick"]
        else f"median of {settings['repeat']} runs of ~{settings['seconds']:g} s, the "
        "configurations of one net and B in turns "
        f"(baseline and sweeps {BASELINE.min_steps}-{BASELINE.max_steps} steps, default "
        f"{DEFAULT.min_steps}-{DEFAULT.max_steps}, reference "
        f"{REFERENCE.min_steps}-{REFERENCE.max_steps})"
    )
    lines = [
        "physics.bench: throughput of physics.step with the debris in contact",
        f"machine:  {machine['platform']}; Python {machine['python']}; {libraries(machine)}",
        f"cpu:      {machine['cpu']}; {machine['cores']} cores"
        + (
            f" ({machine['cores_usable']} usable)"
            if machine["cores_usable"] != machine["cores"]
            else ""
        ),
        f"run:      {_fmt_load(machine)}",
        f"command:  {command}",
        f"settings: scenario {settings['scenario']}, random_debris(0); one contact state per net "
        f"(pre-roll to t >= {PREROLL_MIN_S:g} s and {PREROLL_HOLD_S:g} s of unbroken contact), "
        f"every configuration timed from it; {runs}",
        "configs:  baseline = xpbd/direct at BASELINE_DT "
        f"{BASELINE_DT:g} s; default = xpbd/direct at DEFAULT_DT {DEFAULT_DT:g} s; "
        f"context: sweeps = xpbd/sweeps at {SWEEPS.dt:g} s, reference at "
        f"{REFERENCE_SAFETY} * reference_dt_max",
        "",
        f"Real-time factor, default net {DEFAULT_SIDE} x {DEFAULT_SIDE} ({DEFAULT_SIDE**2} nodes), "
        "debris in contact; speed-up = RTF / baseline RTF at the same B",
        f"{'config':<10} {'integrator':<13} {'dt [s]':>8} {'B':>4} {'steps':>6} "
        f"{'step [ms]':>10} {'RTF/sim':>10} {'B x RTF':>10} {'contacts/sim':>13} "
        f"{'in contact':>10} {'speed-up':>9}",
    ]
    ups = speedups(rows)
    for r, up in zip(rows, ups, strict=True):
        if r.nodes != DEFAULT_SIDE**2:
            continue
        lines.append(
            f"{r.config:<10} {r.label:<13} {r.dt:>8.2e} {r.B:>4d} {r.steps:>6d} "
            f"{r.step_s * 1e3:>10.3f} {r.rtf:>10.4g} {r.B * r.rtf:>10.4g} "
            f"{r.contacts_per_sim:>13.1f} {r.in_contact:>10.2f} {_x(up):>9}"
            + ("" if r.finite else "  NON-FINITE")
        )
    lines += [
        "",
        "Speed-up of the default against the baseline per simulated second (RTF ratio, this run; "
        f"target {SPEEDUP_TARGET:g}x):",
        *speedup_summary(rows),
        "",
        "Cost of a step against the net size (debris in contact); linear? = time per node "
        f"relative to {DEFAULT_SIDE} x {DEFAULT_SIDE} (same config and B)",
        f"{'config':<10} {'B':>4} {'net':>6} {'nodes':>6} {'pre-roll':>9} {'steps':>6} "
        f"{'step [ms]':>10} {'per node [us]':>14} {'linear?':>8} {'RTF/sim':>10} "
        f"{'speed-up':>9}",
    ]
    main_rows = [
        (r, lin, up)
        for r, lin, up in zip(rows, linear_ratios(rows), ups, strict=True)
        if r.config in (BASELINE.name, DEFAULT.name)
    ]
    order = sorted(main_rows, key=lambda p: (p[0].config != DEFAULT.name, p[0].B, p[0].nodes))
    for r, lin, up in order:
        lines.append(
            f"{r.config:<10} {r.B:>4d} {r.net:>6} {r.nodes:>6d} {r.preroll:>9} {r.steps:>6d} "
            f"{r.step_s * 1e3:>10.3f} {r.step_s / r.nodes * 1e6:>14.3f} "
            f"{'' if lin is None else f'{lin:.2f}':>8} {r.rtf:>10.4g} {_x(up):>9}"
            + ("" if r.finite else "  NON-FINITE")
        )
    for k in skipped:
        lines.append(
            f"{k.config:<10} {'all' if k.B is None else k.B:>4} {k.net:>6} {k.nodes:>6d}  "
            f"skipped: {k.reason}"
        )
    lin_lines = linear_summary(rows)
    if lin_lines:
        lines += ["", "Default, cost per node at 32 x 32 against 16 x 16:", *lin_lines]
    lines += [
        "",
        "RTF = simulated s per wall s (1 = real time); RTF/sim is each of the B simulations "
        "stepped together, B x RTF their aggregate. The baseline is timed up to "
        f"{BASELINE_MAX_NODES} nodes at B = 1 and {BASELINE_MAX_NODES_BATCHED} at larger B (its "
        "banded factorisation costs O(T n^2)); larger nets are pre-rolled with the default. "
        "Compare ratios within this run: absolute times vary with the machine and its load.",
    ]
    return "\n".join(lines)


def add_run_arguments(parser: argparse.ArgumentParser, *, quick: str, repeat: int) -> None:
    """The timing options the benchmarks share: ``--quick``, ``--repeat``, ``--seconds``,
    ``--json`` (``run_repeat`` checks them after parsing)."""
    parser.add_argument("--quick", action="store_true", help=quick)
    parser.add_argument(
        "--repeat",
        type=int,
        default=None,
        help=f"timed runs per case, median reported ({repeat}; 1 quick)",
    )
    parser.add_argument(
        "--seconds",
        type=float,
        default=0.5,
        help="target wall time of one timed run [s] (0.5; ignored with --quick)",
    )
    parser.add_argument("--json", action="store_true", help="print JSON instead of tables")


def run_repeat(parser: argparse.ArgumentParser, args: argparse.Namespace, repeat: int) -> int:
    """The runs per case that ``add_run_arguments``' options ask for (``repeat`` by default, 1
    with ``--quick``); a usage error for a count below 1 or a window that is not positive."""
    out = args.repeat if args.repeat is not None else (1 if args.quick else repeat)
    if out < 1:
        parser.error("--repeat: must be at least 1")
    if args.seconds <= 0:
        parser.error("--seconds: must be positive")
    return int(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m physics.bench",
        description="Speed-up of the default physics against the baseline, real-time factors and "
        "step cost against the net size, with the debris in contact (see the module docstring "
        "for how to read them).",
    )
    add_run_arguments(
        parser,
        quick="a smoke test: nets 8x8 and 16x16, B = 1 and 4, a few steps, one run per row",
        repeat=7,
    )
    parser.add_argument(
        "--sides",
        type=int,
        nargs="+",
        default=None,
        help=f"nodes per side of the nets to time ({' '.join(map(str, SIDES))}; "
        f"{' '.join(map(str, QUICK_SIDES))} quick); {DEFAULT_SIDE} is the default net",
    )
    args = parser.parse_args(argv)
    if args.sides is not None and min(args.sides) < 2:
        parser.error("--sides: at least 2 nodes per side")
    repeat = run_repeat(parser, args, 7)
    sides = tuple(args.sides) if args.sides else (QUICK_SIDES if args.quick else SIDES)
    batches = QUICK_BATCHES if args.quick else BATCHES

    machine = machine_info()
    command = command_line()
    settings = {
        "scenario": SCENARIO,
        "debris": "random_debris(0)",
        "repeat": repeat,
        "seconds": args.seconds,
        "quick": args.quick,
        "sides": list(sides),
        "batches": list(batches),
        "configs": {
            c.name: {
                "integrator": c.integrator.value,
                "threads": None if c.threads is None else c.threads.value,
                "dt": c.dt
                if c.dt is not None
                else f"{REFERENCE_SAFETY} * model.reference_dt_max()",
            }
            for c in CONFIGS
        },
        "speedup_target": SPEEDUP_TARGET,
    }
    load_before = load_average()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    rows, skipped = run(sides, batches, args.seconds, repeat, args.quick, progress=not args.json)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    machine["load_average"] = {"before": load_before, "after": load_average()}
    machine["cpu_share"] = round(cpu / wall, 3)
    machine["bench_wall_s"] = round(wall, 1)
    if args.json:
        # A list of rows; each row carries the machine and the command too, so that a row copied
        # elsewhere still says where it was measured.
        out = [
            {**r.as_dict(lin, up), "machine": machine, "command": command, "settings": settings}
            for r, lin, up in zip(rows, linear_ratios(rows), speedups(rows), strict=True)
        ] + [
            {**k.as_dict(), "machine": machine, "command": command, "settings": settings}
            for k in skipped
        ]
        print(json.dumps(out, indent=2))
    else:
        print(report(rows, skipped, machine, command, settings))
    return 0 if all(r.finite for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
