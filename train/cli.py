"""The ``netcapture`` command.

Subcommands:
    simulate   run one capture scenario with the physics core and write summary.json + a time series
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import numpy as np

__all__ = ["main"]


def _simulate(args: argparse.Namespace) -> int:
    from physics import (
        Integrator,
        build_model,
        debris_from_mesh,
        initial_state,
        paper_scenario,
        random_scenario,
    )
    from physics.simulate import run

    if args.scenario.startswith("random"):
        seed = int(args.scenario.split(":", 1)[1]) if ":" in args.scenario else args.seed
        scenario = random_scenario(seed)
    else:
        scenario = paper_scenario(args.scenario)
    if args.debris_mesh is not None:
        if args.debris_mass is None:
            raise ValueError("debris_mass: --debris-mass KG (> 0) is required with --debris-mesh")
        shape = debris_from_mesh(args.debris_mesh, mass=args.debris_mass)
        scenario = _replace(scenario, attitude=(1.0, 0.0, 0.0, 0.0))
    elif args.debris_mass is not None:
        raise ValueError(
            "debris_mass: only with --debris-mesh (the default debris has 0.3087747 kg)"
        )
    else:
        shape = scenario.debris()
    model = build_model(shape)
    state = initial_state(model, [scenario], [0])
    integrator = Integrator(args.integrator)
    dt = args.dt if args.dt is not None else (1e-3 if integrator is Integrator.XPBD else None)
    if dt is None:
        dt = 0.95 * model.reference_dt_max()
    duration = args.duration if args.duration is not None else scenario.duration
    controller = None
    if not args.no_control:
        controller = _controller(args.policy, model, scenario)
    rec = run(
        model,
        state,
        duration=duration,
        dt=dt,
        integrator=integrator,
        controller=controller,
        progress=not args.no_progress,
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = dict(rec.summary[0])
    summary.update(
        scenario=scenario.name,
        control="none" if controller is None else args.policy,
        paper=scenario.paper,
        machine=f"{platform.node()} {platform.machine()} {platform.processor() or ''}".strip(),
        command=" ".join(sys.argv),
    )
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    arrays = {k: v[0] for k, v in rec.series.items()}
    counts = np.array([len(p) for p in rec.contact_points])
    pts = np.concatenate(rec.contact_points) if counts.sum() else np.zeros((0, 3))
    np.savez_compressed(
        out / "timeseries.npz", contact_points_body_m=pts, contact_counts=counts, **arrays
    )
    print(json.dumps(summary, indent=2))
    return 0


def _replace(scenario, **kw):  # type: ignore[no-untyped-def]
    from dataclasses import replace

    return replace(scenario, **kw)


def _controller(policy: str, model, scenario):  # type: ignore[no-untyped-def]
    """Thrust callback for the simulate loop; control policies arrive with the env issue."""
    raise ValueError(
        f"policy: {policy!r} is not available yet; use --no-control for the passive run"
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="netcapture", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("simulate", help="run one capture scenario")
    s.add_argument(
        "--scenario",
        default="paper-a",
        help="paper-a .. paper-d, or random[:SEED] (default paper-a)",
    )
    s.add_argument("--out", required=True, help="output folder for summary.json and timeseries.npz")
    s.add_argument("--integrator", choices=["xpbd", "reference"], default="xpbd")
    s.add_argument(
        "--dt",
        type=float,
        default=None,
        help="physics step [s] (default 1e-3 for xpbd, 0.95 of the stable limit for reference)",
    )
    s.add_argument(
        "--duration", type=float, default=None, help="simulated time [s] (default: the scenario's)"
    )
    s.add_argument("--no-control", action="store_true", help="passive run: zero thrust")
    s.add_argument("--policy", default="smc", help="controller when control is on (default smc)")
    s.add_argument("--debris-mesh", default=None, help="watertight STL/OBJ/PLY of the debris [m]")
    s.add_argument(
        "--debris-mass", type=float, default=None, help="debris mass [kg] with --debris-mesh"
    )
    s.add_argument("--seed", type=int, default=0, help="seed of a random scenario")
    s.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    s.set_defaults(func=_simulate)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ValueError as exc:
        print(f"netcapture: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
