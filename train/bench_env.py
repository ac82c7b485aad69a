"""Env steps per second of NetCapture-v0 three ways, at the same batch sizes, in the same run.

    python -m train.bench_env            # B = 1, 16, 64, 256
    python -m train.bench_env --quick    # B = 1, 16
    python -m train.bench_env --json     # machine-readable

Backends, each stepping B envs with the same seeded uniform random actions (episodes end and
autoreset as they do in training):

* ``batched``: ``netcapture_env.NetCaptureVectorEnv(num_envs=B)``, one numpy physics call per
  substep for the whole batch;
* ``sync``: ``gymnasium.vector.SyncVectorEnv`` over B ``NetCapture-v0`` envs (a Python loop);
* ``subproc``: Stable-Baselines3's ``SubprocVecEnv`` over B single envs, one process each
  (``fork``, so the workers inherit the parent's debris library); capped at ``--subproc-max``
  processes, because a process per env on a small machine only measures oversubscription.

An env step is one control period (0.05 s of simulated time, 50 physics steps of 1 ms). Each
measurement runs one warm-up step, then steps until ``--seconds`` of wall time have passed.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["bench", "main"]

FULL = (1, 16, 64, 256)
QUICK = (1, 16)


def _env_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "scenario": args.scenario,
        "n_shapes": args.n_shapes,
        "thread_solver": args.thread_solver,
    }


def _measure(
    step: Callable[[np.ndarray], Any], b: int, seconds: float, seed: int
) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    step(rng.uniform(-1, 1, (b, 12)).astype(np.float32))  # warm-up
    n = 0
    t0 = time.perf_counter()
    while True:
        step(rng.uniform(-1, 1, (b, 12)).astype(np.float32))
        n += 1
        el = time.perf_counter() - t0
        if n >= 2 and el >= seconds:
            break
    return {
        "steps": n,
        "wall_s": el,
        "env_steps_per_s": b * n / el,
        "ms_per_batch_step": 1e3 * el / n,
    }


def _batched(b: int, args: argparse.Namespace) -> dict[str, float]:
    from netcapture_env import NetCaptureVectorEnv

    env = NetCaptureVectorEnv(num_envs=b, **_env_kwargs(args))
    env.reset(seed=args.seed)
    try:
        return _measure(env.step, b, args.seconds, args.seed)
    finally:
        env.close()


def _sync(b: int, args: argparse.Namespace) -> dict[str, float]:
    import gymnasium as gym

    import netcapture_env  # noqa: F401  (registers NetCapture-v0)

    kw = _env_kwargs(args)
    env = gym.vector.SyncVectorEnv(
        [lambda: gym.make("NetCapture-v0", **kw) for _ in range(b)],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
    )
    env.reset(seed=args.seed)
    try:
        return _measure(env.step, b, args.seconds, args.seed)
    finally:
        env.close()


def _make_single(kw: dict[str, Any]) -> Callable[[], Any]:
    def make() -> Any:
        import gymnasium as gym

        import netcapture_env  # noqa: F401

        return gym.make("NetCapture-v0", **kw)

    return make


def _subproc(b: int, args: argparse.Namespace) -> dict[str, float]:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from netcapture_env import NetCaptureConfig, get_model

    kw = _env_kwargs(args)
    cfg = NetCaptureConfig.from_kwargs(**kw)
    get_model(cfg.n_shapes, cfg.sdf_spacing)  # build once; forked workers inherit it
    t0 = time.perf_counter()
    env = SubprocVecEnv([_make_single(kw) for _ in range(b)], start_method="fork")
    env.seed(args.seed)
    env.reset()
    startup = time.perf_counter() - t0
    try:
        out = _measure(lambda a: env.step(a), b, args.seconds, args.seed)
    finally:
        env.close()
    out["startup_s"] = startup
    return out


BACKENDS: dict[str, Callable[[int, argparse.Namespace], dict[str, float]]] = {
    "batched": _batched,
    "sync": _sync,
    "subproc": _subproc,
}


def machine() -> dict[str, Any]:
    import numpy

    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
    }


def bench(args: argparse.Namespace) -> dict[str, Any]:
    sizes = [int(s) for s in args.sizes] if args.sizes else list(QUICK if args.quick else FULL)
    rows: list[dict[str, Any]] = []
    from tqdm.auto import tqdm

    jobs = [(b, name) for b in sizes for name in args.backends]
    for b, name in tqdm(jobs, desc="bench", disable=args.no_progress or args.json):
        row: dict[str, Any] = {"B": b, "backend": name}
        if name == "subproc" and b > args.subproc_max:
            row["skipped"] = f"B > --subproc-max {args.subproc_max}"
        else:
            row.update(BACKENDS[name](b, args))
        rows.append(row)
    return {
        "machine": machine(),
        "command": " ".join(
            [os.path.basename(sys.executable), "-m", "train.bench_env", *sys.argv[1:]]
        ),
        "env": _env_kwargs(args),
        "seconds_per_measurement": args.seconds,
        "results": rows,
    }


def _table(res: dict[str, Any]) -> str:
    by: dict[int, dict[str, Any]] = {}
    for r in res["results"]:
        by.setdefault(r["B"], {})[r["backend"]] = r
    names = list(dict.fromkeys(r["backend"] for r in res["results"]))
    head = ["B", *[f"{n} [steps/s]" for n in names]]
    if "batched" in names:
        head += [f"batched / {n}" for n in names if n != "batched"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for b, row in by.items():
        cells = [str(b)]
        for n in names:
            r = row.get(n, {})
            cells.append(
                "skipped" if "skipped" in r else f"{r.get('env_steps_per_s', float('nan')):.1f}"
            )
        if "batched" in names:
            base = row.get("batched", {}).get("env_steps_per_s")
            for n in names:
                if n == "batched":
                    continue
                other = row.get(n, {}).get("env_steps_per_s")
                cells.append(f"{base / other:.1f}x" if base and other else "-")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m train.bench_env", description=__doc__.splitlines()[0]
    )
    p.add_argument("--quick", action="store_true", help=f"B = {', '.join(map(str, QUICK))} only")
    p.add_argument("--sizes", type=int, nargs="+", default=None, help="batch sizes to run")
    p.add_argument(
        "--backends", nargs="+", choices=list(BACKENDS), default=list(BACKENDS), help="what to run"
    )
    p.add_argument("--seconds", type=float, default=2.0, help="wall time per measurement [s]")
    p.add_argument(
        "--subproc-max", type=int, default=64, help="largest B for SubprocVecEnv (default 64)"
    )
    p.add_argument("--scenario", default="random", help="NetCapture-v0 scenario (default random)")
    p.add_argument("--n-shapes", type=int, default=8, help="debris shape library size (default 8)")
    p.add_argument(
        "--thread-solver",
        choices=["direct", "sweeps"],
        default="sweeps",
        help="XPBD thread solver of the env (physics.ThreadSolver; default: the env's, sweeps)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.seconds <= 0:
        print("bench_env: error: seconds: must be > 0", file=sys.stderr)
        return 2
    res = bench(args)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    m = res["machine"]
    print(
        f"machine: {m['platform']}, {m['processor']}, {m['cpu_count']} CPUs, "
        f"Python {m['python']}, numpy {m['numpy']}"
    )
    print(f"command: {res['command']}")
    print(f"env: NetCapture-v0 {res['env']}; random actions; env step = 0.05 s (50 x 1 ms)")
    print(_table(res))
    for r in res["results"]:
        if "startup_s" in r:
            print(f"subproc B={r['B']}: startup {r['startup_s']:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
