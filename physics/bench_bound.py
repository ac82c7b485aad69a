"""How far a faster thread solve could lift the speed-up: ``python -m physics.bench_bound``.

What it answers. ``python -m physics.bench`` gives the default's speed-up over the 1 ms baseline
(the project's target is 20x). This script splits each configuration's step, on the same contact
state, into

* the thread solve (``physics.solvers._solve_threads``: the Newton iterations that hold the
  threads at their physical strain, one call a step unless the step is redone in halves),
* the LAPACK calls inside it (``dpbsv``, a banded Cholesky factorisation and solve, and
  ``dpbtrs``, a solve with a kept factor), and
* the rest of the step (contact detection, the contact passes, the depth query of
  ``SPLIT_DEPTH``, the debris' rotation, the step's info),

and prints the speed-up that would follow if a part cost nothing in both configurations:
``(baseline step - part) / (default step - part)`` times the ratio of their steps (25). The "thread
solve free" column bounds every change of the thread solve that speeds up both configurations
alike or the default's less: no such change can take the speed-up past it. It also prints the
factorisations and the kept-factor solves per simulation and step. With ``--sides 16 32`` it
also times the default configuration on the larger net and prints its cost per node against
the 16 x 16 net's (the project's target is 1.5x at B = 64), measured and with each part free.

How. Timers wrap those three functions of ``physics.solvers`` for the duration of the run and
call the originals with the same arguments (``instrumented``), so the steps are those of
``physics.bench`` bit for bit (``tests/test_bench_cli.py`` checks it); their overhead is a
``time.perf_counter`` pair per call. The contact states, the configurations and the steps per
run are ``physics.bench``'s (``contact_state``, ``BASELINE``, ``DEFAULT``, ``plan``), one
contact state per net; the runs of the configurations at one net and B are taken in turns and
each figure is the median over ``--repeat`` runs. Compare figures within one run only.

``--json`` prints ``{"machine", "command", "settings", "rows", "bounds", "per_node"}``: one row
per configuration, net and B (``config``, ``B``, ``nodes``, ``dt``, ``steps``, ``runs``,
``step_s``, ``solve_s``, ``lapack_s``, ``rest_s``, ``factorisations``, ``kept_factor_solves``),
one bound per B at the default net (``B``, ``speedup``, ``lapack_free``, ``solve_free``) and one
cost-per-node ratio per other net and B (``B``, ``nodes``, ``measured``, ``lapack_free``,
``solve_free``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import Any

from tqdm.auto import tqdm

from physics import NetParams, State, build_model, random_debris
from physics import solvers as _solvers
from physics.bench import (
    BASELINE,
    DEFAULT,
    DEFAULT_SIDE,
    SPEEDUP_TARGET,
    Config,
    add_run_arguments,
    command_line,
    contact_state,
    machine_info,
    machine_summary,
    plan,
    preroll_config,
    run_repeat,
    time_steps,
)
from physics.model import Model

__all__ = ["Bound", "PartRow", "PerNode", "Timers", "instrumented", "main", "measure"]

BATCHES = (1, 64)
QUICK_BATCHES = (1, 2)


@dataclass
class Timers:
    """Wall time [s] and calls of the wrapped parts since the last ``reset``."""

    solve_s: float = 0.0
    lapack_s: float = 0.0
    solves: int = 0
    factorisations: int = 0
    kept_factor_solves: int = 0

    def reset(self) -> None:
        self.solve_s = self.lapack_s = 0.0
        self.solves = self.factorisations = self.kept_factor_solves = 0


@contextmanager
def instrumented() -> Iterator[Timers]:
    """Time ``physics.solvers``' thread solve and its LAPACK calls while the block runs.

    The wrappers call the originals with the same arguments and return their results, so the
    physics is unchanged; the originals are put back on exit, also after an error."""
    timers = Timers()
    names = ("_solve_threads", "_dpbsv", "_dpbtrs")
    originals = {name: getattr(_solvers, name) for name in names}

    def timed(fn: Callable[..., Any], part: str, count: str) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                setattr(timers, part, getattr(timers, part) + time.perf_counter() - t0)
                setattr(timers, count, getattr(timers, count) + 1)

        return wrapper

    try:
        _solvers._solve_threads = timed(originals["_solve_threads"], "solve_s", "solves")
        _solvers._dpbsv = timed(originals["_dpbsv"], "lapack_s", "factorisations")
        _solvers._dpbtrs = timed(originals["_dpbtrs"], "lapack_s", "kept_factor_solves")
        yield timers
    finally:
        for name, fn in originals.items():
            setattr(_solvers, name, fn)


@dataclass
class PartRow:
    """One configuration at one B: medians over the runs, per step [s] and per simulation."""

    config: str
    B: int
    nodes: int
    dt: float
    steps: int
    runs: int
    step_s: float
    solve_s: float
    lapack_s: float
    factorisations: float
    """``dpbsv`` calls per simulation and step."""
    kept_factor_solves: float
    """``dpbtrs`` calls per simulation and step."""

    @property
    def rest_s(self) -> float:
        return self.step_s - self.solve_s


@dataclass
class Bound:
    """The default's speed-up at one B, measured and with a part of both steps free."""

    B: int
    speedup: float
    lapack_free: float
    solve_free: float


@dataclass
class PerNode:
    """The default's cost per node on a larger net against the 16 x 16 net's, at one B,
    measured and with a part of both steps free (the project's target is 1.5x at B = 64)."""

    B: int
    nodes: int
    measured: float
    lapack_free: float
    solve_free: float


def _ratios(num: PartRow, den: PartRow, scale: float) -> tuple[float, float, float]:
    """``scale`` x num's step over den's: as measured, with LAPACK free, with the solve free."""

    def ratio(part: float, other: float) -> float:
        return (num.step_s - part) / (den.step_s - other) * scale

    return (
        ratio(0.0, 0.0),
        ratio(num.lapack_s, den.lapack_s),
        ratio(num.solve_s, den.solve_s),
    )


def measure(
    model: Model,
    state: State,
    configs: tuple[Config, ...],
    *,
    seconds: float,
    repeat: int,
    quick: bool,
) -> list[PartRow]:
    """Time ``configs`` from ``state`` in turns, ``repeat`` runs each, with the parts timed."""
    plans = [plan(model, state, cfg, seconds, repeat, quick) for cfg in configs]
    samples: dict[str, list[tuple[float, ...]]] = {p.cfg.name: [] for p in plans}
    bsz = state.batch_size
    with instrumented() as timers:
        for r in range(max(p.runs for p in plans)):
            for p in plans:
                if r >= p.runs:
                    continue
                timers.reset()
                wall, _, _, _ = time_steps(model, state, p.cfg, p.steps)
                n = p.steps
                samples[p.cfg.name].append(
                    (
                        wall / n,
                        timers.solve_s / n,
                        timers.lapack_s / n,
                        timers.factorisations / (n * bsz),
                        timers.kept_factor_solves / (n * bsz),
                    )
                )
    rows = []
    for p in plans:
        cols = list(zip(*samples[p.cfg.name], strict=True))
        med = [statistics.median(c) for c in cols]
        rows.append(
            PartRow(
                config=p.cfg.name,
                B=bsz,
                nodes=model.num_nodes,
                dt=p.cfg.step_of(model),
                steps=p.steps,
                runs=len(samples[p.cfg.name]),
                step_s=med[0],
                solve_s=med[1],
                lapack_s=med[2],
                factorisations=med[3],
                kept_factor_solves=med[4],
            )
        )
    return rows


def bounds(rows: list[PartRow]) -> list[Bound]:
    """The speed-ups at the default net, one per B."""
    out = []
    home = [r for r in rows if r.nodes == DEFAULT_SIDE**2]
    for b in sorted({r.B for r in home}):
        (base,) = [r for r in home if r.B == b and r.config == BASELINE.name]
        (default,) = [r for r in home if r.B == b and r.config == DEFAULT.name]
        # Per simulated second: the baseline's step cost over the default's, times dt's ratio.
        out.append(Bound(b, *_ratios(base, default, default.dt / base.dt)))
    return out


def per_node(rows: list[PartRow]) -> list[PerNode]:
    """The default's cost per node on each other net against the default net's, per B."""
    ref = {r.B: r for r in rows if r.config == DEFAULT.name and r.nodes == DEFAULT_SIDE**2}
    out = []
    for r in rows:
        home = ref.get(r.B)
        if r.config != DEFAULT.name or home is None or r.nodes == home.nodes:
            continue
        out.append(PerNode(r.B, r.nodes, *_ratios(r, home, home.nodes / r.nodes)))
    return out


def report(
    rows: list[PartRow],
    found: list[Bound],
    nodes: list[PerNode],
    command: str,
    wall_s: float,
) -> str:
    lines = [
        "physics.bench_bound: the step split into the thread solve, its LAPACK calls and the rest",
        f"machine:  {machine_summary()}",
        f"command:  {command}  ({wall_s:.0f} s)",
        "physics.bench's contact state of each net; medians of the runs, taken in turns",
        "",
        "| config | net | dt | B | steps x runs | step [ms] | thread solve [ms] | "
        "its LAPACK [ms] | rest [ms] | factorisations / sim / step | "
        "kept-factor solves / sim / step |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.config} | {_net(r.nodes)} | {r.dt * 1e3:g} ms | {r.B} | {r.steps} x {r.runs} | "
            f"{r.step_s * 1e3:.2f} | {r.solve_s * 1e3:.2f} | {r.lapack_s * 1e3:.2f} | "
            f"{r.rest_s * 1e3:.2f} | {r.factorisations:.2f} | {r.kept_factor_solves:.2f} |"
        )
    lines += [
        "",
        f"| B | speed-up (target {SPEEDUP_TARGET:g}x) | with LAPACK free | "
        "with the thread solve free |",
        "|---|---|---|---|",
    ]
    for b in found:
        lines.append(f"| {b.B} | {b.speedup:.2f}x | {b.lapack_free:.2f}x | {b.solve_free:.2f}x |")
    if nodes:
        lines += [
            "",
            f"| B | net | default's cost per node against {_net(DEFAULT_SIDE**2)}'s "
            "(target 1.5x at B = 64) | with LAPACK free | with the thread solve free |",
            "|---|---|---|---|---|",
        ]
        for n in nodes:
            lines.append(
                f"| {n.B} | {_net(n.nodes)} | {n.measured:.2f}x | {n.lapack_free:.2f}x | "
                f"{n.solve_free:.2f}x |"
            )
    lines += [
        "",
        "A part 'free' costs nothing in both configurations. No change that speeds the thread",
        "solve up in both alike (or the default's less) can take the speed-up past the last",
        "column: the rest of the default's step would have to get cheaper too.",
    ]
    return "\n".join(lines)


def _net(nodes: int) -> str:
    side = round(nodes**0.5)
    return f"{side}x{side}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m physics.bench_bound",
        description="The default's and the baseline's step split into the thread solve, its "
        "LAPACK calls and the rest, and the speed-up with each part free (see the module "
        "docstring).",
    )
    add_run_arguments(
        parser, quick="a smoke test: B = 1 and 2, a few steps, one run per row", repeat=5
    )
    parser.add_argument(
        "--sizes",
        type=int,
        nargs="+",
        default=None,
        help=f"batch sizes B ({' '.join(map(str, BATCHES))}; "
        f"{' '.join(map(str, QUICK_BATCHES))} quick)",
    )
    parser.add_argument(
        "--sides",
        type=int,
        nargs="+",
        default=[DEFAULT_SIDE],
        help=f"nodes per side of the nets ({DEFAULT_SIDE}, the default net, which is always "
        "timed; the others time the default configuration only, for its cost per node)",
    )
    args = parser.parse_args(argv)
    repeat = run_repeat(parser, args, 5)
    if min(args.sides) < 2:
        parser.error("--sides: at least 2 nodes per side")
    sides = sorted({DEFAULT_SIDE, *args.sides})
    sizes = tuple(args.sizes) if args.sizes else (QUICK_BATCHES if args.quick else BATCHES)
    if min(sizes) < 1:
        parser.error("--sizes: each batch size must be at least 1")

    command = command_line()
    wall0 = time.perf_counter()
    rows: list[PartRow] = []
    with tqdm(total=len(sides) * (1 + len(sizes)), desc="bench_bound", disable=args.json) as bar:
        for side in sides:
            model = build_model(random_debris(0), net=NetParams(side=(side - 1) * 0.04))
            bar.set_postfix_str(f"{side}x{side} pre-roll")
            base = contact_state(model, preroll_config(model))
            bar.update()
            configs = (BASELINE, DEFAULT) if side == DEFAULT_SIDE else (DEFAULT,)
            for b in sizes:
                bar.set_postfix_str(f"{side}x{side} B={b}")
                state = State.concatenate([base] * b)
                rows += measure(
                    model,
                    state,
                    configs,
                    seconds=args.seconds,
                    repeat=repeat,
                    quick=args.quick,
                )
                bar.update()
    wall = time.perf_counter() - wall0
    found, nodes = bounds(rows), per_node(rows)
    if args.json:
        out = {
            "machine": machine_info(),
            "command": command,
            "settings": {
                "repeat": repeat,
                "seconds": args.seconds,
                "quick": args.quick,
                "sizes": list(sizes),
                "sides": sides,
            },
            "rows": [{**asdict(r), "rest_s": r.rest_s} for r in rows],
            "bounds": [asdict(b) for b in found],
            "per_node": [asdict(n) for n in nodes],
        }
        print(json.dumps(out, indent=2))
    else:
        print(report(rows, found, nodes, command, wall))
    return 0


if __name__ == "__main__":
    sys.exit(main())
