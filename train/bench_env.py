"""Env steps per second of NetCapture-v0, default physics against the baseline, in one run.

    python -m train.bench_env            # B = 1, 16, 64
    python -m train.bench_env --quick    # B = 1, 2, a few steps: a smoke test, not a measurement
    python -m train.bench_env --json     # machine-readable

What it answers. How many env steps per second the env's *default* physics gives against the
*baseline* (the old configuration), at the same batch sizes and from the same seeds, and the
speed-up ``default / baseline`` at each B (the figure to read is B = 64, where training
collects its experience). The two configurations:

* ``baseline``: ``NetCapture-v0`` with ``thread_solver="direct", substeps=50``, i.e. XPBD with
  the direct thread solve at 50 x 1 ms per 50 ms control period;
* ``default``: ``NetCapture-v0`` built from its registered defaults (no keyword arguments), so
  that it measures whatever the env does by default; the physics it resolved to (integrator,
  thread solver, dt, substeps) is printed with the figures. ``--default-kwargs '{...}'`` overrides
  fields of it (for trying a configuration before it is the default; the header then says so).

Both control periods are the registered 0.05 s, so the ratio of env steps per second is also the
ratio of simulated seconds per wall second.

Actions. The main rows run the paper's sliding-mode controller, ``agents.make_policy("smc")``,
on the batched observations (``act`` on the (B, 120) array; its time is kept out of the env's,
and shown separately). Why the controller itself and not random actions of its scale: the cost
of a step depends on the thread tensions and the contacts, and those depend on *how* the net is
driven, not only on the size of the thrust. The SMC is zero until first contact, then asks
0.1-0.6 N of the 100 N per axis that the env's action box reaches, smoothly, so that the net closes
gently around the debris; uniform noise of that scale would have no structure
(it would not close the net, and it is white, so it shakes the light nodes at every control
tick). A trained policy ought to drive the net like the SMC; random 100 N thrusts (what SB3's
SAC sends in its uniform warm-up) load the threads with hundreds of newtons and are another
workload: the ``random`` rows (actions uniform over the env's box, [-10, 10] through the cubic
map: 25 N mean thrust per axis, up to 100 N) show it, as context, and no speed-up is read
from them as the headline. ``--policies random:sigma=S`` adds rows of normal actions of
standard deviation S action units, clipped to the box (``agents.RandomPolicy``), timed as the
random rows are: at S = 1 what an untrained SB3 PPO policy sends (SB3's ``log_std_init`` 0),
0.1 N per unit of action, 2.7 N at three units, white from one control tick to the next.

Scenarios and timing. Random scenarios (the env's default ``scenario="random"``), seeded with
``reset(seed=--seed)`` (env i gets seed + i), the same for both configurations. With the SMC,
``--warmup`` env steps (default 50, i.e. 2.5 s of simulated time: a random scenario's first contact
comes after 1-2.5 s) are stepped untimed, so that the timed window is spent in contact, as most of a
12 s episode is; then ``--steps`` env steps (default 10) are timed, the same number for both
configurations, so that both time the same stretch of simulated time, and taken in turns (a step of
the baseline, a step of the default, ...; each env has its own policy), so that a slow spell of a
shared machine falls on both alike and their ratio holds. The random rows time ``--random-steps``
(default 3) env steps after one untimed step (so they are mostly free flight under 100 N thrusts).
Episodes end and autoreset as in training. Over the timed env steps x envs, column "touched" is the
fraction past first contact (obs ``time_since_contact`` >= 0) and "touching" the fraction whose last
physics step had the debris touching the net (obs ``contact_count`` > 0; a net bouncing on the
debris touches it intermittently). The two configurations are different physics, so their episodes
are not identical: read the speed-up together with these columns.

Context. ``gymnasium.vector.SyncVectorEnv`` over B ``NetCapture-v0`` envs (a Python loop) and
Stable-Baselines3's ``SubprocVecEnv`` over B single envs, one process each (``fork``, so the
workers inherit the parent's debris library; capped at ``--subproc-max`` processes, because a
process per env on a small machine only measures oversubscription), both with the default
physics and the SMC, timed the same way: what the native batched env gains over them. And
``agents.ShardedVecEnv``, the batched env split over ``--workers`` processes (B / W envs each,
the same episodes bit for bit): what the cores of the machine add to one process. It is not a
faster solver, and the baseline is not sharded, so it does not enter the speed-up.

How to read the figures. Env steps per second (all B envs together) depend on the machine and
on what else runs on it, and vary from run to run: compare the ratios within one run (the
speed-up, batched / sync), never figures of two runs. The header prints the machine, the
command and the load average before and after. ``--json`` gives ``machine``, ``command``,
``configs`` (each with the kwargs it was made with and its resolved ``physics``), ``settings``,
``results`` (one row per measurement: ``config``, ``policy``, ``backend``, ``B``,
``env_steps_per_s``, ``ms_per_batch_step``, ``steps``, ``wall_s``, ``policy_ms_per_step``,
``touched``, ``touching``, ``speedup`` (against the baseline's row with the same policy, backend
and B, or null), and ``startup_s`` for ``subproc``) and ``speedups`` (default / baseline per
policy and B).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from physics.bench import command_line, libraries, load_average, machine_info

__all__ = ["bench", "main"]

FULL = (1, 16, 64)
QUICK = (1, 2)
BASELINE_KWARGS: dict[str, Any] = {"thread_solver": "direct", "substeps": 50}
"""The baseline: the direct thread solve at 50 x 1 ms per 50 ms control period."""
POLICIES = ("smc", "random")
"""The default ``--policies``; ``random:sigma=S`` (normal actions, ``agents.RandomPolicy``) may
be added, timed as the random rows are."""
SPEEDUP_TARGET = 20.0
"""The project's target: the default simulates this many times faster than the baseline."""

Step = Callable[[np.ndarray], tuple[Any, ...]]


def _policy(text: str) -> str:
    """``--policies``: smc, random or random:sigma=S (checked by ``agents.make_policy``)."""
    from agents import make_policy

    if text not in POLICIES and not text.startswith("random:"):
        raise argparse.ArgumentTypeError(
            f"must be one of {list(POLICIES)} or random:sigma=S, got {text!r}"
        )
    try:
        make_policy(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def _config_kwargs(name: str, args: argparse.Namespace) -> dict[str, Any]:
    """Keyword arguments of NetCapture-v0 for a configuration (``{}``: the registered defaults)."""
    kw: dict[str, Any] = {}
    if args.scenario is not None:
        kw["scenario"] = args.scenario
    if args.n_shapes is not None:
        kw["n_shapes"] = args.n_shapes
    if name == "baseline":
        kw.update(BASELINE_KWARGS)
    else:
        kw.update(args.default_kwargs)
    return kw


def _physics(config: Any) -> dict[str, Any]:
    """The physics a ``NetCaptureConfig`` resolved to."""
    return {
        "integrator": config.integrator,
        "thread_solver": config.thread_solver,
        "dt": config.dt,
        "substeps": config.num_substeps,
        "control_period": config.control_period,
    }


def _actions(policy: str, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    from agents import make_policy

    return make_policy(policy, seed=seed).act


def _measure(
    envs: list[tuple[Callable[[], Any], Step]],
    b: int,
    policy: str,
    warmup: int,
    steps: int,
    seed: int,
) -> list[dict[str, float]]:
    """For each (reset, step) of ``envs``: reset, step ``warmup`` env steps untimed; then time
    ``steps`` env steps of each (env only), the envs in turns (step 1 of each, then step 2 of
    each, ...), so that a slow spell of a shared machine falls on all of them alike and their
    ratio holds. Each env has its own policy, made with the same seed."""
    from netcapture_env import OBS_SLICES

    acts = [_actions(policy, seed) for _ in envs]
    obs = []
    for (reset, step), act in zip(envs, acts, strict=True):
        o = np.asarray(reset())
        for _ in range(warmup):
            o = np.asarray(step(act(o))[0])
        obs.append(o)
    env_s = [0.0] * len(envs)
    policy_s = [0.0] * len(envs)
    touched = [0] * len(envs)
    touching = [0] * len(envs)
    for _ in range(steps):
        for i, ((_, step), act) in enumerate(zip(envs, acts, strict=True)):
            t0 = time.perf_counter()
            a = act(obs[i])
            t1 = time.perf_counter()
            obs[i] = o = np.asarray(step(a)[0])
            t2 = time.perf_counter()
            policy_s[i] += t1 - t0
            env_s[i] += t2 - t1
            touched[i] += int((o[:, OBS_SLICES["time_since_contact"]] >= 0).sum())
            touching[i] += int((o[:, OBS_SLICES["contact_count"]] > 0).sum())
    return [
        {
            "steps": steps,
            "wall_s": env_s[i],
            "env_steps_per_s": b * steps / env_s[i],
            "ms_per_batch_step": 1e3 * env_s[i] / steps,
            "policy_ms_per_step": 1e3 * policy_s[i] / steps,
            "touched": touched[i] / (b * steps),
            "touching": touching[i] / (b * steps),
        }
        for i in range(len(envs))
    ]


def _batched_turns(b: int, kws: list[dict[str, Any]], run: dict[str, Any]) -> list[dict[str, Any]]:
    """The native batched env of each configuration in ``kws``, timed in turns."""
    import gymnasium as gym

    import netcapture_env  # noqa: F401  (registers NetCapture-v0)

    envs = [
        gym.make_vec("NetCapture-v0", num_envs=b, vectorization_mode="vector_entry_point", **kw)
        for kw in kws
    ]

    def resetter(e: Any) -> Callable[[], Any]:
        return lambda: e.reset(seed=run["seed"])[0]

    try:
        return _measure([(resetter(e), e.step) for e in envs], b, **_m(run))
    finally:
        for e in envs:
            e.close()


def _sync(b: int, kw: dict[str, Any], run: dict[str, Any]) -> dict[str, Any]:
    import gymnasium as gym

    import netcapture_env  # noqa: F401  (registers NetCapture-v0)

    env = gym.vector.SyncVectorEnv(
        [lambda: gym.make("NetCapture-v0", **kw) for _ in range(b)],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
    )
    try:
        out: dict[str, Any] = _measure(
            [(lambda: env.reset(seed=run["seed"])[0], env.step)], b, **_m(run)
        )[0]
    finally:
        env.close()
    return out


def _make_single(kw: dict[str, Any]) -> Callable[[], Any]:
    def make() -> Any:
        import gymnasium as gym

        import netcapture_env  # noqa: F401

        return gym.make("NetCapture-v0", **kw)

    return make


def _subproc(b: int, kw: dict[str, Any], run: dict[str, Any]) -> dict[str, Any]:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from netcapture_env import NetCaptureConfig, get_model

    cfg = NetCaptureConfig.from_kwargs(**kw)
    get_model(cfg.n_shapes, cfg.sdf_spacing)  # build once; forked workers inherit it
    t0 = time.perf_counter()
    env = SubprocVecEnv([_make_single(kw) for _ in range(b)], start_method="fork")
    return _time_sb3(env, b, run, time.perf_counter() - t0)


def _time_sb3(env: Any, b: int, run: dict[str, Any], startup: float) -> dict[str, Any]:
    """``_measure`` on an SB3 VecEnv (seeded as SB3 seeds), which is closed after; with its
    startup time [s]."""

    def reset() -> Any:
        env.seed(run["seed"])
        return env.reset()

    try:
        out: dict[str, Any] = _measure([(reset, env.step)], b, **_m(run))[0]
    finally:
        env.close()
    out["startup_s"] = startup
    return out


def _sharded(b: int, kw: dict[str, Any], run: dict[str, Any]) -> dict[str, Any]:
    from agents import ShardedVecEnv

    workers = min(run["workers"], b)
    if workers < 2:
        return {"skipped": "one worker: the batched row"}
    t0 = time.perf_counter()
    env = ShardedVecEnv(b, workers, env_kwargs=kw)
    return {**_time_sb3(env, b, run, time.perf_counter() - t0), "workers": workers}


def _m(run: dict[str, Any]) -> dict[str, Any]:
    return {k: run[k] for k in ("policy", "warmup", "steps", "seed")}


BACKENDS: dict[str, Callable[[int, dict[str, Any], dict[str, Any]], dict[str, Any]]] = {
    "sync": _sync,
    "subproc": _subproc,
    "sharded": _sharded,
}
"""The context backends; the batched env's rows go through :func:`_batched_turns`."""
CONTEXT_BACKENDS = tuple(BACKENDS)


def resolved_configs(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """Each configuration's kwargs and the physics the env resolved them to."""
    from netcapture_env import NetCaptureConfig

    out = {}
    for name in ("baseline", "default"):
        kw = _config_kwargs(name, args)
        # NetCaptureConfig(**{}) is what gym.make("NetCapture-v0") builds: the registration
        # passes no kwargs (checked against the env that is built, in bench()).
        out[name] = {"kwargs": kw, "physics": _physics(NetCaptureConfig.from_kwargs(**kw))}
    return out


def jobs(args: argparse.Namespace, sizes: list[int]) -> list[dict[str, Any]]:
    """The measurements: (config, policy, backend, B), main rows first."""
    out = []
    for b in sizes:
        for policy in args.policies:
            for name in ("baseline", "default"):
                out.append({"config": name, "policy": policy, "backend": "batched", "B": b})
        if "smc" in args.policies:
            for backend in args.context:
                out.append({"config": "default", "policy": "smc", "backend": backend, "B": b})
    return out


def bench(args: argparse.Namespace) -> dict[str, Any]:
    from tqdm.auto import tqdm

    sizes = [int(s) for s in args.sizes] if args.sizes else list(QUICK if args.quick else FULL)
    warmup = args.warmup if args.warmup is not None else (2 if args.quick else 50)
    steps = args.steps if args.steps is not None else (2 if args.quick else 10)
    rsteps = args.random_steps if args.random_steps is not None else (1 if args.quick else 3)
    configs = resolved_configs(args)
    load_before = load_average()
    t_start = time.perf_counter()
    rows: list[dict[str, Any]] = []
    todo = jobs(args, sizes)
    # The batched baseline and default of one B and policy are timed together, in turns.
    units: list[list[dict[str, Any]]] = []
    for job in todo:
        last = units[-1][-1] if units else None
        if (
            last is not None
            and job["backend"] == "batched" == last["backend"]
            and (job["B"], job["policy"]) == (last["B"], last["policy"])
        ):
            units[-1].append(job)
        else:
            units.append([job])
    with tqdm(total=len(todo), desc="bench", disable=args.no_progress or args.json) as bar:
        for unit in units:
            job = unit[0]
            b, backend = job["B"], job["backend"]
            smc = job["policy"] == "smc"
            run = {
                "policy": job["policy"],
                "warmup": warmup if smc else 1,
                "steps": steps if smc else rsteps,
                "seed": args.seed,
                "workers": args.workers,
            }
            kws = [configs[j["config"]]["kwargs"] for j in unit]
            if backend == "subproc" and b > args.subproc_max:
                outs = [{"skipped": f"B > --subproc-max {args.subproc_max}"}]
            elif backend == "batched":
                outs = _batched_turns(b, kws, run)
            else:
                outs = [BACKENDS[backend](b, kws[0], run)]
            for j, out in zip(unit, outs, strict=True):
                rows.append({**j, **out})
            bar.update(len(unit))
    wall = time.perf_counter() - t_start
    by_key = {(r["config"], r["policy"], r["backend"], r["B"]): r for r in rows}
    speedups: list[dict[str, Any]] = []
    for r in rows:
        base = by_key.get(("baseline", r["policy"], r["backend"], r["B"]), {})
        num, den = r.get("env_steps_per_s"), base.get("env_steps_per_s")
        r["speedup"] = num / den if num and den else None
        if r["config"] == "default" and r["speedup"] is not None:
            speedups.append({"policy": r["policy"], "B": r["B"], "speedup": r["speedup"]})
    return {
        "machine": {
            **machine_info(),
            "load_average": {"before": load_before, "after": load_average()},
            "bench_wall_s": round(wall, 1),
        },
        "command": command_line(),
        "configs": configs,
        "settings": {
            "quick": args.quick,
            "sizes": sizes,
            "warmup": warmup,
            "steps": steps,
            "random_steps": rsteps,
            "seed": args.seed,
            "scenario": args.scenario or "the env's default",
            "speedup_target": SPEEDUP_TARGET,
        },
        "results": rows,
        "speedups": speedups,
    }


def _x(v: float | None) -> str:
    if v is None:
        return ""
    return f"{v:.1f}x" if v >= 10 else (f"{v:.2f}x" if v >= 0.1 else f"{v:.2g}x")


def _table(res: dict[str, Any]) -> str:
    pw = max([7] + [len(r["policy"]) for r in res["results"]])
    head = (
        f"{'policy':<{pw}} {'config':<9} {'backend':<8} {'B':>4} {'steps':>5} {'env steps/s':>12} "
        f"{'ms/batch step':>14} {'policy ms':>10} {'touched':>8} {'touching':>9} {'speed-up':>9}"
    )
    lines = [head]
    for r in res["results"]:
        if "skipped" in r:
            lines.append(
                f"{r['policy']:<{pw}} {r['config']:<9} {r['backend']:<8} {r['B']:>4d}  "
                f"skipped ({r['skipped']})"
            )
            continue
        up = r.get("speedup")
        lines.append(
            f"{r['policy']:<{pw}} {r['config']:<9} {r['backend']:<8} {r['B']:>4d} {r['steps']:>5d} "
            f"{r['env_steps_per_s']:>12.1f} {r['ms_per_batch_step']:>14.1f} "
            f"{r['policy_ms_per_step']:>10.2f} {r['touched']:>8.2f} {r['touching']:>9.2f} "
            f"{_x(up):>9}"
        )
    return "\n".join(lines)


def _context(res: dict[str, Any]) -> list[str]:
    """Batched against sync / subproc, and sharded against batched (default physics, SMC), at
    each B."""
    by = {
        (r["backend"], r["B"]): r.get("env_steps_per_s")
        for r in res["results"]
        if r["config"] == "default" and r["policy"] == "smc"
    }
    workers = {r["B"]: r.get("workers") for r in res["results"] if r["backend"] == "sharded"}
    lines = []
    for b in res["settings"]["sizes"]:
        base = by.get(("batched", b))
        parts = []
        for backend in CONTEXT_BACKENDS:
            other = by.get((backend, b))
            if base and other and backend == "sharded":
                # The other way round: what the workers add to the one process.
                lines.append(
                    f"  B = {b:>3d}: sharded over {workers[b]} workers = {_x(other / base)} batched"
                )
            elif base and other:
                parts.append(f"{_x(base / other)} {backend}")
        if parts:
            lines.append(f"  B = {b:>3d}: batched = " + ", ".join(parts))
    return lines


def report(res: dict[str, Any]) -> str:
    m = res["machine"]
    load = m["load_average"]
    s = res["settings"]
    lines = [
        "train.bench_env: env steps per second of NetCapture-v0, default physics vs baseline",
        f"machine: {m['platform']}; {m['cpu']}; {m['cores']} CPUs; "
        f"Python {m['python']}; {libraries(m)}",
        f"run:     bench took {m['bench_wall_s']} s wall; 1/5/15-min load average "
        f"{load['before']} before, {load['after']} after",
        f"command: {res['command']}",
    ]
    for name, c in res["configs"].items():
        p = c["physics"]
        kwargs = ", ".join(f"{k}={v!r}" for k, v in c["kwargs"].items())
        lines.append(
            f"{name + ':':<9} NetCapture-v0({kwargs})"
            f" -> {p['integrator']}/{p['thread_solver']}, dt = {p['dt']:g} s x {p['substeps']} "
            f"substeps per {p['control_period']:g} s env step"
            + (" (registered defaults)" if name == "default" and not c["kwargs"] else "")
        )
    lines += [
        f"settings: random scenarios, reset(seed={s['seed']}); smc: {s['warmup']} untimed env "
        f"steps then {s['steps']} timed; random (uniform over the action box) and "
        f"random:sigma=S (normal): 1 untimed then "
        f"{s['random_steps']} timed; env time only (the policy's is the 'policy ms' column)"
        + ("; --quick: a smoke test, not a measurement" if s["quick"] else ""),
        "",
        _table(res),
        "",
        "Speed-up of the default against the baseline (env steps/s ratio = simulated s per wall "
        f"s ratio, this run; target {SPEEDUP_TARGET:g}x):",
    ]
    for sp in res["speedups"]:
        label = {"smc": "SMC actions", "random": "random actions (context)"}.get(
            sp["policy"], f"{sp['policy']} (context)"
        )
        lines.append(f"  B = {sp['B']:>3d}, {label}: {_x(sp['speedup'])}")
    ctx = _context(res)
    if ctx:
        lines += [
            "",
            "Native batched env against the vector wrappers (default physics, SMC):",
            *ctx,
        ]
    for r in res["results"]:
        if "startup_s" in r:
            lines.append(f"  {r['backend']} B = {r['B']}: startup {r['startup_s']:.1f} s")
    lines += [
        "",
        "Compare ratios within this run: absolute rates vary with the machine and its load.",
    ]
    return "\n".join(lines)


def _kwargs_json(text: str) -> dict[str, Any]:
    try:
        val = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not JSON: {e}") from e
    if not isinstance(val, dict):
        raise argparse.ArgumentTypeError("must be a JSON object")
    return val


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m train.bench_env", description=__doc__.splitlines()[0]
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"B = {', '.join(map(str, QUICK))}, 2 warm-up and 2 timed steps (a smoke test)",
    )
    p.add_argument("--sizes", type=int, nargs="+", default=None, help="batch sizes to run")
    p.add_argument(
        "--policies",
        nargs="+",
        type=_policy,
        default=list(POLICIES),
        help="actions: smc (the main rows), random (uniform over the box: context) and "
        "random:sigma=S (normal actions of standard deviation S action units, what an untrained "
        "SB3 policy sends at S = 1; timed as random is)",
    )
    p.add_argument(
        "--context",
        nargs="*",
        choices=list(CONTEXT_BACKENDS),
        default=list(CONTEXT_BACKENDS),
        help="vector wrappers to compare the batched env with (default physics, SMC); none: "
        "--context with no value",
    )
    p.add_argument("--warmup", type=int, default=None, help="untimed SMC env steps (50; 2 quick)")
    p.add_argument("--steps", type=int, default=None, help="timed SMC env steps (10; 2 quick)")
    p.add_argument(
        "--random-steps", type=int, default=None, help="timed random-action env steps (3; 1 quick)"
    )
    p.add_argument(
        "--subproc-max", type=int, default=64, help="largest B for SubprocVecEnv (default 64)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        help="processes of the sharded context row (agents.ShardedVecEnv; default 2, at most B)",
    )
    p.add_argument(
        "--scenario", default=None, help="NetCapture-v0 scenario (default: the env's, random)"
    )
    p.add_argument(
        "--n-shapes", type=int, default=None, help="debris shape library size (default: the env's)"
    )
    p.add_argument(
        "--default-kwargs",
        type=_kwargs_json,
        default={},
        help="JSON object of NetCapture-v0 kwargs overriding the registered defaults in the "
        '\'default\' configuration, e.g. \'{"thread_solver": "direct", "substeps": 2}\'',
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    for name in ("warmup", "steps", "random_steps"):
        val = getattr(args, name)
        if val is not None and val < (0 if name == "warmup" else 1):
            parser.error(f"--{name.replace('_', '-')}: must be >= {0 if name == 'warmup' else 1}")
    if args.workers < 1:
        parser.error("--workers: must be >= 1")
    if any(b < 1 for b in args.sizes or []):
        parser.error("--sizes: each batch size must be at least 1")
    from train.rl import SEED_MAX

    if not 0 <= args.seed <= SEED_MAX:
        parser.error(f"--seed: must be in [0, {SEED_MAX}], got {args.seed}")
    # Each configuration's env arguments are checked before the first timing, not minutes in.
    from netcapture_env import NetCaptureConfig

    for name in ("baseline", "default"):
        try:
            NetCaptureConfig.from_kwargs(**_config_kwargs(name, args))
        except (TypeError, ValueError) as exc:
            parser.error(f"the {name} configuration: {exc}")
    res = bench(args)
    print(json.dumps(res, indent=2) if args.json else report(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
