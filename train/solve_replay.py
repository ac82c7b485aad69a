"""Record the env's thread solves and replay them: a bit-for-bit check of a change to the solver.

    python -m train.solve_replay record solves.npz                # B = 64 / 16 / 1, see below
    python -m train.solve_replay check solves.npz                 # the current physics.solvers
    python -m train.solve_replay check solves.npz --against old_solvers.py --repeat 9

What it is for. A change to ``physics.solvers._solve_threads`` that is meant to be a pure speed-up
(a cheaper bookkeeping, an in-place factorisation) must give the same tensions, positions,
iteration counts and residuals, bit for bit, or every chaotic capture downstream changes. The
tests cannot see all such slips: a wrong coupling in a release round or a reused factorisation
only slows the Newton iterations down and still meets the tolerance, so the physics tests pass.
(One did: in the session of 2026-12-17 an aliased mask cleared ``sim_implicit`` in place, and
only a replay like this one showed it, as changed iteration counts.) So, before the change:
``record`` runs the env and stores the inputs and outputs of every ``_solve_threads`` call over a
stretch of steps; after it: ``check`` feeds the same inputs to the current code and compares
every output with ``np.array_equal`` (exit status 1 on any difference). ``--against PATH`` also
loads another version of ``physics/solvers.py`` (e.g. ``git show HEAD~1:physics/solvers.py >
old_solvers.py``), compares the two and times them in turns on the same calls (best of
``--repeat`` each), so that their ratio comes from one sitting.

What is recorded (defaults): the batched env (``NetCaptureVectorEnv``, default physics, random
scenarios from ``--seed``) at B = 64 with the SMC (50 untimed env steps into contact, then 6
recorded), B = 16 with actions uniform over the box (2, then 3: violent steps, splits and
fallbacks) and B = 1 with the SMC (60, then 10): 316 calls with their split steps' sub-batches,
44 MB, 20 s. The net's parameters are
stored with them; ``check`` rebuilds the model from them (the solve depends on the net only).
Bit-identity holds on one machine and numpy / LAPACK build; a file recorded elsewhere may differ
in the last bits for reasons that are not the change.

A developer's tool, not a test or a benchmark: the timing it prints compares two versions of the
solver on recorded inputs only (``python -m train.bench_env`` measures the env).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

__all__ = ["Call", "check", "load", "main", "record", "replay"]

OUTPUTS = ("x", "tension", "iterations", "residual")
"""What a call gives: positions after the projection [m] (B, N, 3), tensions [N] (B, T), Newton
iterations (B,) and the residual strain left (B,)."""

DEFAULT_PLAN = ((64, "smc", 50, 6), (16, "random", 2, 3), (1, "smc", 60, 10))
"""(B, policy, untimed env steps, recorded env steps) of ``record``'s runs."""


@dataclasses.dataclass
class Call:
    """One ``_solve_threads`` call: its inputs and what it returned."""

    x: np.ndarray
    """Predicted positions [m], shape (B, N, 3) (the solve works on a copy)."""
    x_start: np.ndarray
    """Start-of-step positions [m], shape (B, N, 3)."""
    tension_start: np.ndarray
    """Tensions of the last step [N], shape (B, T)."""
    dt: float
    max_iterations: int
    fallback: bool
    out: dict[str, np.ndarray]
    """``OUTPUTS`` as returned."""


def _run(solver: ModuleType, model: Any, c: Call) -> dict[str, np.ndarray]:
    x = c.x.copy()
    tension, iterations, residual = solver._solve_threads(
        model, x, c.x_start, c.tension_start, c.dt, c.max_iterations, c.fallback
    )
    return {"x": x, "tension": tension, "iterations": iterations, "residual": residual}


def _actions(policy: str, env: Any, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """The actions of a recorded run: the SMC's, or uniform over the env's box."""
    from agents import make_policy

    if policy == "smc":
        return make_policy("smc").act
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    return lambda obs: rng.uniform(low, high).astype(np.float32)


def record(
    plan: Sequence[Sequence[Any]] = DEFAULT_PLAN, *, seed: int = 1
) -> tuple[Any, list[Call]]:
    """Run the env per ``plan`` and return its model and every thread solve of the recorded
    steps."""
    import physics.solvers as solvers
    from netcapture_env.vector import NetCaptureVectorEnv

    calls: list[Call] = []
    original = solvers._solve_threads

    def recording(
        model: Any,
        x: np.ndarray,
        x_start: np.ndarray,
        tension_start: np.ndarray,
        dt: float,
        max_iterations: int,
        fallback: bool = True,
    ) -> Any:
        inputs = (x.copy(), x_start.copy(), tension_start.copy())
        result = original(model, x, x_start, tension_start, dt, max_iterations, fallback)
        out = dict(zip(OUTPUTS, (x.copy(), *(np.copy(r) for r in result)), strict=True))
        calls.append(Call(*inputs, float(dt), int(max_iterations), bool(fallback), out))
        return result

    model = None
    for bsz, policy, warmup, steps in plan:
        env = NetCaptureVectorEnv(num_envs=bsz)
        obs, _ = env.reset(seed=seed)
        act = _actions(policy, env, seed)
        for _ in range(warmup):
            obs, *_ = env.step(act(obs))
        solvers._solve_threads = recording
        try:
            for _ in range(steps):
                obs, *_ = env.step(act(obs))
        finally:
            solvers._solve_threads = original
        model = env.core.model
        env.close()
    return model, calls


def save(path: Path, model: Any, calls: Sequence[Call]) -> None:
    arrays: dict[str, Any] = {}
    meta = []
    for i, c in enumerate(calls):
        arrays[f"{i}/x"], arrays[f"{i}/x_start"] = c.x, c.x_start
        arrays[f"{i}/tension_start"] = c.tension_start
        for k, v in c.out.items():
            arrays[f"{i}/out/{k}"] = v
        meta.append({"dt": c.dt, "max_iterations": c.max_iterations, "fallback": c.fallback})
    net = dataclasses.asdict(model.net)
    arrays["meta"] = np.array(json.dumps({"net": net, "calls": meta}))
    np.savez_compressed(path, **arrays)


def load(path: Path) -> tuple[Any, list[Call]]:
    """The model (rebuilt from the stored net parameters) and the calls of a ``record`` file."""
    from physics import NetParams, build_model, paper_scenario

    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
        net = NetParams(**meta["net"])  # floats only
        model = build_model(paper_scenario("paper-a").debris(), net=net)
        calls = [
            Call(
                z[f"{i}/x"],
                z[f"{i}/x_start"],
                z[f"{i}/tension_start"],
                m["dt"],
                m["max_iterations"],
                m["fallback"],
                {k: z[f"{i}/out/{k}"] for k in OUTPUTS},
            )
            for i, m in enumerate(meta["calls"])
        ]
    return model, calls


def replay(solver: ModuleType, model: Any, calls: Sequence[Call]) -> list[dict[str, np.ndarray]]:
    return [_run(solver, model, c) for c in calls]


def differences(
    expected: Sequence[dict[str, np.ndarray]], got: Sequence[dict[str, np.ndarray]]
) -> list[str]:
    """One line per call and output that is not bit for bit the same."""
    lines = []
    for i, (a, b) in enumerate(zip(expected, got, strict=True)):
        for k in OUTPUTS:
            if not np.array_equal(a[k], b[k]):
                d = np.abs(np.asarray(a[k], float) - np.asarray(b[k], float))
                lines.append(
                    f"call {i} (B = {a[k].shape[0]}): {k} differs in {int((d > 0).sum())} of "
                    f"{d.size} values, by up to {d.max():.3g}"
                )
    return lines


def _load_module(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location("_solvers_against", path)
    if spec is None or spec.loader is None:
        raise ValueError(f"--against: cannot load {path} as a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    if not hasattr(module, "_solve_threads"):
        raise ValueError(f"--against: {path} has no _solve_threads")
    return module


def _best_times(runs: Sequence[Callable[[], object]], repeat: int) -> list[float]:
    """Best wall time [s] of each of ``runs``, taken in turns ``repeat`` times."""
    best = [np.inf] * len(runs)
    for _ in range(repeat):
        for j, fn in enumerate(runs):
            t = time.perf_counter()
            fn()
            best[j] = min(best[j], time.perf_counter() - t)
    return best


def check(path: Path, *, against: Path | None = None, repeat: int = 1) -> int:
    """Replay ``path`` with the current solver (and ``against``); print the differences and
    timings; 0 if every output is bit for bit the recorded one (and the other version's)."""
    import physics.solvers as solvers

    model, calls = load(path)
    recorded = [c.out for c in calls]
    sizes = sorted({c.x.shape[0] for c in calls})
    print(f"{len(calls)} recorded calls, B in {sizes}, from {path}")
    bad = differences(recorded, replay(solvers, model, calls))
    print(f"current physics.solvers against the recording: {len(bad)} differences")
    for line in bad[:20]:
        print("  " + line)
    runs: list[Callable[[], object]] = [lambda: replay(solvers, model, calls)]
    names = ["current"]
    if against is not None:
        other = _load_module(against)
        other_bad = differences(recorded, replay(other, model, calls))
        print(f"{against} against the recording: {len(other_bad)} differences")
        for line in other_bad[:20]:
            print("  " + line)
        bad += other_bad
        runs.append(lambda: replay(other, model, calls))
        names.append(str(against))
    if repeat > 0:
        best = _best_times(runs, repeat)
        for name, t in zip(names, best, strict=True):
            print(f"replay time, best of {repeat} in turns: {t:.3f} s  {name}")
        if against is not None:
            print(f"current / {against}: {best[0] / best[1]:.3f}")
    return 1 if bad else 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m train.solve_replay", description=__doc__.split("\n")[0]
    )
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("record", help="run the env and store its thread solves")
    r.add_argument("file", type=Path)
    r.add_argument("--seed", type=int, default=1, help="reset seed of the env (env i: seed + i)")
    r.add_argument(
        "--plan",
        type=str,
        default=None,
        help='runs as JSON [[B, "smc"|"random", untimed steps, recorded steps], ...] '
        f"(default {json.dumps(DEFAULT_PLAN)})",
    )
    c = sub.add_parser("check", help="replay a recording with the current solver")
    c.add_argument("file", type=Path)
    c.add_argument("--against", type=Path, default=None, help="another physics/solvers.py")
    c.add_argument("--repeat", type=int, default=1, help="timed replays of each (0: none)")
    args = p.parse_args(argv)
    if args.command == "record":
        plan: Sequence[Sequence[Any]] = DEFAULT_PLAN
        if args.plan is not None:
            plan = [tuple(run) for run in json.loads(args.plan)]
            for run in plan:
                ok = len(run) == 4 and run[1] in ("smc", "random")
                ok = ok and all(isinstance(v, int) and v >= 0 for v in (run[0], run[2], run[3]))
                if not ok or run[0] < 1:
                    p.error(
                        f'--plan: each run is [B >= 1, "smc" or "random", steps >= 0, steps >= 0], '
                        f"got {run}"
                    )
        model, calls = record(plan, seed=args.seed)
        save(args.file, model, calls)
        print(f"{len(calls)} calls recorded to {args.file}")
        return 0
    if args.repeat < 0:
        p.error(f"--repeat: must be >= 0, got {args.repeat}")
    return check(args.file, against=args.against, repeat=args.repeat)


if __name__ == "__main__":
    raise SystemExit(main())
