"""The ``netcapture`` command.

Subcommands:
    simulate   run one capture scenario with the physics core and write summary.json + a time series
    demo       paper scenario a with and without the sliding-mode controller: table, plots, GIF
    paper      the paper's scenarios a-d with SMC and without control: tables beside the paper's,
               the energy bound on passive collision, plots of the critical variables
    robustness the SMC over spin rates 0-12.57 rad/s about each body axis at 4 and 10 cm gaps
    ensemble   the paper's scenarios as ensembles of SMC captures (copies 0.5 mm apart)
    train      PPO or SAC (stable-baselines3) on the batched env: YAML config, TensorBoard,
               checkpoints, --resume, residual option
    evaluate   SMC, passive, random and saved models on one seeded suite: table, CSV, JSON, plots
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["build_parser", "check_out_folder", "main"]

POLICIES = ("smc", "passive", "random")

DESCRIPTION = (
    "Net capture of tumbling space debris (Ru et al., Aerospace 2022): simulate the paper's "
    "scenarios, compare the sliding-mode controller with learned policies, train PPO or SAC. "
    "The README says what each command writes."
)
"""``netcapture --help``'s description (the module docstring is RST)."""


# --- shared --------------------------------------------------------------------------------------
def _policy_spec(text: str) -> str:
    """``--policy``: one of ``POLICIES`` or ``smc:KEY=VALUE,...``, checked by
    ``agents.make_policy`` when the arguments are parsed."""
    from agents import make_policy

    try:
        make_policy(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def _positive(name: str) -> Any:
    def parse(text: str) -> float:
        try:
            val = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a number, got {text!r}") from None
        if not (math.isfinite(val) and val > 0):
            raise argparse.ArgumentTypeError(f"{name}: must be a finite number > 0, got {text!r}")
        return val

    parse.__name__ = name
    return parse


def _seed_arg(text: str) -> int:
    from train.rl import SEED_MAX

    try:
        val = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed: expected an integer, got {text!r}") from None
    if not 0 <= val <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"seed: must be in [0, {SEED_MAX}], got {text!r}")
    return val


_seed_arg.__name__ = "seed"


def _frames_arg(text: str) -> int:
    try:
        val = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"frames: expected an integer, got {text!r}") from None
    if val < 1:
        raise argparse.ArgumentTypeError(f"frames: must be >= 1, got {text!r}")
    return val


def _machine() -> str:
    from physics.bench import machine_summary

    return machine_summary()


def _replace(scenario, **kw):  # type: ignore[no-untyped-def]
    from dataclasses import replace

    return replace(scenario, **kw)


def _setup(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    """(scenario, model, state) from --scenario / --debris-mesh / --debris-mass / --seed."""
    from physics import (
        PAPER_SCENARIOS,
        build_model,
        debris_from_mesh,
        initial_state,
        paper_scenario,
        random_scenario,
    )

    name, _, seed_text = args.scenario.partition(":")
    if name == "random" and (not seed_text or seed_text.isdigit()):
        scenario = random_scenario(int(seed_text) if seed_text else (args.seed or 0))
    elif args.scenario in PAPER_SCENARIOS:
        scenario = paper_scenario(args.scenario)
    else:
        raise ValueError(
            f"scenario: must be one of {sorted(PAPER_SCENARIOS)}, 'random' or 'random:SEED' "
            f"(SEED an integer >= 0), got {args.scenario!r}"
        )
    if args.debris_mesh is not None:
        if args.debris_mass is None:
            raise ValueError("debris_mass: --debris-mass KG (> 0) is required with --debris-mesh")
        spacing = {} if args.sdf_spacing is None else {"sdf_spacing": args.sdf_spacing}
        shape = debris_from_mesh(args.debris_mesh, mass=args.debris_mass, **spacing)
        scenario = _replace(scenario, attitude=(1.0, 0.0, 0.0, 0.0))
    elif args.debris_mass is not None:
        raise ValueError(
            "debris_mass: only with --debris-mesh (the default debris has 0.3087747 kg)"
        )
    elif args.sdf_spacing is not None:
        raise ValueError(
            "sdf_spacing: only with --debris-mesh (the built-in debris have their own grid)"
        )
    else:
        shape = scenario.debris()
    from train.paper import net_params

    model = build_model(shape, net=net_params(args.net))
    state = initial_state(model, [scenario], [0])
    return scenario, model, state


def _controller(policy: str, model, scenario, *, seed: int = 0):  # type: ignore[no-untyped-def]
    """Thrust callback for the simulate loop: the policy fed with observations computed from the
    physics state (``agents.PolicyController``), targets from the scenario."""
    from agents import PolicyController, make_policy

    return PolicyController(make_policy(policy, seed=seed), model, np.asarray(scenario.targets))


# --- simulate ------------------------------------------------------------------------------------
def _simulate(args: argparse.Namespace) -> int:
    from physics import BASELINE_DT, DEFAULT_DT, Integrator, ThreadSolver
    from physics.simulate import run

    integrator = Integrator(args.integrator)
    # An option this run would not read is refused, not silently ignored.
    if args.threads is not None and integrator is not Integrator.XPBD:
        raise ValueError("threads: only with --integrator xpbd (the reference has no projection)")
    if args.policy is not None and args.no_control:
        raise ValueError("policy: not with --no-control (a passive run has no controller)")
    policy = "passive" if args.no_control else (args.policy or "smc")
    # Only --scenario random and the random policy draw from the seed; a seed that nothing reads
    # (or that random:SEED overrides) would leave the user thinking the run was reseeded.
    if args.seed is not None:
        name, _, own_seed = args.scenario.partition(":")
        if name == "random" and own_seed:
            raise ValueError(
                f"seed: --scenario {args.scenario} carries its own seed; give one of the two"
            )
        if name != "random" and policy.partition(":")[0] != "random":
            raise ValueError(
                f"seed: only with --scenario random or --policy random (--scenario "
                f"{args.scenario} with the {policy} policy is deterministic)"
            )
    scenario, model, state = _setup(args)
    threads = ThreadSolver(args.threads or ThreadSolver.DIRECT.value)
    # The sweeps stretch a thread by T dt^2 / m_node: they are meant for 1 ms, not 25 ms.
    xpbd_dt = BASELINE_DT if threads is ThreadSolver.SWEEPS else DEFAULT_DT
    dt = args.dt if args.dt is not None else (xpbd_dt if integrator is Integrator.XPBD else None)
    if dt is None:
        dt = 0.95 * model.reference_dt_max()
    duration = args.duration if args.duration is not None else scenario.duration
    controller = None
    if not args.no_control:
        controller = _controller(policy, model, scenario, seed=args.seed or 0)
    rec = run(
        model,
        state,
        duration=duration,
        dt=dt,
        integrator=integrator,
        threads=threads,
        controller=controller,
        progress=not args.no_progress,
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = dict(rec.summary[0])
    summary.update(
        scenario=scenario.name,
        control="none" if controller is None else policy,
        paper=scenario.paper,
        net=asdict(model.net),
        machine=_machine(),
        command=" ".join(sys.argv),
    )
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    arrays = {k: v[0] for k, v in rec.series.items()}
    counts = np.array([len(p) for p in rec.contact_points])
    pts = np.concatenate(rec.contact_points) if counts.sum() else np.zeros((0, 3))
    np.savez_compressed(
        out / "timeseries.npz", contact_points_body_m=pts, contact_counts=counts, **arrays
    )
    if args.plots:
        label = "no control" if controller is None else ("SMC" if policy == "smc" else policy)
        _plots(
            out,
            {"run": arrays},
            {"run": pts},
            model.debris.shapes[int(state.shape_id[0])],
            runs={"run": label},
            paper_area=scenario.name == "paper-a",
        )
    print(json.dumps(summary, indent=2))
    return 0


# --- demo ----------------------------------------------------------------------------------------
@dataclass
class _Frames:
    """Snapshots of simulation 0 taken by a controller wrapper every ``every`` control ticks."""

    inner: Any
    every: int
    t: list[float] = field(default_factory=list)
    x: list[np.ndarray] = field(default_factory=list)
    debris_pos: list[np.ndarray] = field(default_factory=list)
    debris_quat: list[np.ndarray] = field(default_factory=list)
    calls: int = 0

    def snap(self, state) -> None:  # type: ignore[no-untyped-def]
        self.t.append(float(state.t[0]))
        self.x.append(state.x[0].copy())
        self.debris_pos.append(state.debris_pos[0].copy())
        self.debris_quat.append(state.debris_quat[0].copy())

    def __call__(self, state, info, first_contact):  # type: ignore[no-untyped-def]
        if self.calls % self.every == 0:
            self.snap(state)
        self.calls += 1
        if self.inner is None:
            return np.zeros((state.batch_size, 4, 3))
        return self.inner(state, info, first_contact)


def _demo_run(
    model, scenario, state, policy: str | None, duration: float, frames: int, progress: bool
):  # type: ignore[no-untyped-def]
    from physics.simulate import run

    control_period = 0.05
    ticks = max(1, round(duration / control_period))
    inner = None if policy is None else _controller(policy, model, scenario)
    # Snapshots at the control ticks, then the final state: the animation ends where the run
    # and its table do (it stopped up to a snapshot interval short), within ``frames`` in all.
    every = max(1, math.ceil(ticks / max(frames - 1, 1)))
    rec_frames = _Frames(inner, every=every)
    rec = run(
        model,
        state.copy(),
        duration=duration,
        controller=rec_frames,
        control_period=control_period,
        progress=progress,
    )
    end = rec.final_state
    if frames > 1 and end is not None and float(end.t[0]) > rec_frames.t[-1] + 1e-9:
        rec_frames.snap(end)
    return rec, rec_frames


def _fmt(v: Any, nd: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def _demo_rows(summaries: dict[str, dict[str, Any]], series: dict[str, dict[str, np.ndarray]]):  # type: ignore[no-untyped-def]
    """(rows for the table, json dict): metric, paper (control), paper (none), ours per run."""
    ours: dict[str, dict[str, Any]] = {}
    for name, s in summaries.items():
        fc, env = s["first_contact_s"], s["enveloped_s"]
        spin = s["residual_spin_rad_s"]
        ours[name] = {
            "first_contact_s": fc,
            "enveloped_s": env,
            "contact_to_envelopment_s": None if fc is None or env is None else env - fc,
            "envelopment_final": s["envelopment_final"],
            "max_tension_N": s["max_tension_N"],
            "max_contact_force_N": s["max_contact_force_N"],
            "final_open_area_cm2": s["final_open_area_cm2"],
            "residual_spin_rad_s": float(np.linalg.norm(spin)),
            "residual_spin_vec_rad_s": spin,
            "fuel_Ns": s["fuel_Ns"],
            "max_thrust_N": float(np.abs(series[name]["thrust_N"]).max()),
            "actuator_collision": s["actuator_collision"],
            "escaped": s["escaped"],
            "pierced": s["pierced"],
            "min_actuator_distance_m": float(series[name]["actuator_min_distance_m"].min()),
            "final_debris_speed_m_s": float(np.linalg.norm(series[name]["debris_vel_m_s"][-1])),
        }
    from train.paper import PAPER

    # The paper's figures for a, from the one table that ``netcapture paper`` uses too.
    pa = PAPER["paper-a"]
    contact, enveloped = pa["first_contact_s"], pa["enveloped_s"]
    paper = {
        "first_contact_s": (f"{contact:g}", f"{contact:g}"),
        "contact_to_envelopment_s": (f"{enveloped - contact:.1f}", "-"),
        "enveloped_s": (f"{enveloped:g}", "-"),
        "envelopment_final": ("enveloped", "-"),
        "max_tension_N": ("0.87", "< 0.3"),
        "max_contact_force_N": ("< 1", "-"),
        "final_open_area_cm2": ("839.2552", "falls to 0"),
        "residual_spin_rad_s": ("~0", "-"),
        "fuel_Ns": ("-", "0"),
        "max_thrust_N": ("far below 100", "0"),
        "actuator_collision": ("no", "yes"),
        "escaped": ("no", "-"),
        "pierced": ("no", "-"),
        "min_actuator_distance_m": ("-", "-"),
        "final_debris_speed_m_s": ("~0.03", "-"),
    }
    labels = {
        "first_contact_s": "first contact [s]",
        "contact_to_envelopment_s": "first contact -> enveloped [s]",
        "enveloped_s": "enveloped [s]",
        "envelopment_final": "final envelopment [-]",
        "max_tension_N": "max thread tension (resolved peak) [N]",
        "max_contact_force_N": "max contact force (resolved peak) [N]",
        "final_open_area_cm2": "final opening area [cm^2]",
        "residual_spin_rad_s": "residual spin norm(omega) [rad/s]",
        "fuel_Ns": "fuel (sum of abs(F) dt) [N s]",
        "max_thrust_N": "max thrust per axis [N]",
        "actuator_collision": "actuators collide",
        "escaped": "debris escapes",
        "pierced": "net pierced",
        "min_actuator_distance_m": "min actuator distance [m]",
        "final_debris_speed_m_s": "final debris speed [m/s]",
    }
    rows = []
    for key, label in labels.items():
        rows.append(
            [
                label,
                paper[key][0],
                _fmt(ours["smc"][key]),
                paper[key][1],
                _fmt(ours["passive"][key]),
            ]
        )
    data = {
        "scenario": "paper-a",
        "paper": {k: {"control": v[0], "no_control": v[1]} for k, v in paper.items()},
        "ours": ours,
    }
    return rows, data


def _markdown_table(rows: list[list[str]]) -> str:
    head = ["quantity", "paper, SMC", "ours, SMC", "paper, no control", "ours, no control"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _plots(
    out: Path,
    series: dict[str, dict[str, np.ndarray]],
    points: dict[str, np.ndarray],
    debris: Any = None,
    *,
    runs: dict[str, str] | None = None,
    paper_area: bool = True,
) -> list[str]:
    """The critical variables' plots of one scenario in ``out``: ``runs`` maps the keys of
    ``series`` and ``points`` to their labels (default: SMC and no control; the first is drawn
    solid, its thrust in control_forces.png). ``debris`` (a ``physics.DebrisShape``) is drawn
    under the contact points, in its body frame; ``paper_area`` adds the paper's final opening
    area (scenario a, SMC)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[str] = []
    runs = runs or {"smc": "SMC", "passive": "no control"}
    styles = {k: "-" if i == 0 else "--" for i, k in enumerate(runs)}
    first, first_label = next(iter(runs.items()))
    act_names = ["A1 (-x,-y)", "A2 (+x,-y)", "A3 (+x,+y)", "A4 (-x,+y)"]
    axis_names = "xyz"

    def save(fig, name: str) -> None:  # type: ignore[no-untyped-def]
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        written.append(name)

    def two_panels(panels):  # type: ignore[no-untyped-def]
        """One scalar series per run in each of two panels: (key, ylabel, title) each."""
        fig, axs = plt.subplots(1, 2, figsize=(11, 4))
        for ax, (key, ylabel, title) in zip(axs, panels, strict=True):
            for k, lab in runs.items():
                ax.plot(series[k]["t"], series[k][key], styles[k], label=lab)
            ax.set(xlabel="t [s]", ylabel=ylabel, title=title)
        return fig, axs

    def finish(fig, axs, name: str, **legend) -> None:  # type: ignore[no-untyped-def]
        for a in axs:
            a.legend(**legend)
            a.grid(alpha=0.3)
        save(fig, name)

    # 1-2. tension and opening area
    fig, axs = two_panels(
        [
            ("max_tension_N", "max thread tension [N]", "Thread tension"),
            ("open_area_cm2", "opening area [cm$^2$]", "Opening area"),
        ]
    )
    if paper_area:
        axs[1].axhline(839.2552, color="gray", lw=0.8, ls=":", label="paper final (SMC)")
    finish(fig, axs, "tension_area.png")

    # 3-4. actuator and node position / velocity
    for key, title, labels, fname in (
        ("actuator", "Actuator", act_names, "actuators.png"),
        ("node", "Net node (sampled)", [f"node {i + 1}" for i in range(4)], "nodes.png"),
    ):
        fig, axs = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
        for k, lab in runs.items():
            s = series[k]
            pos, vel = s[f"{key}_pos_m"], s[f"{key}_vel_m_s"]
            for j in range(3):
                for i in range(4):
                    color = f"C{i}"
                    axs[0, j].plot(
                        s["t"],
                        pos[:, i, j],
                        styles[k],
                        color=color,
                        label=f"{labels[i]}, {lab}" if j == 0 else None,
                    )
                    axs[1, j].plot(s["t"], vel[:, i, j], styles[k], color=color)
        for j in range(3):
            axs[0, j].set(title=f"{title} position {axis_names[j]}", ylabel="[m]")
            axs[1, j].set(title=f"{title} velocity {axis_names[j]}", ylabel="[m/s]", xlabel="t [s]")
            axs[0, j].grid(alpha=0.3)
            axs[1, j].grid(alpha=0.3)
        axs[0, 0].legend(fontsize=6, ncol=2)
        save(fig, fname)

    # 5. debris spin and velocity
    fig, axs = plt.subplots(1, 2, figsize=(11, 4))
    for k, lab in runs.items():
        s = series[k]
        for j in range(3):
            axs[0].plot(
                s["t"],
                s["debris_omega_rad_s"][:, j],
                styles[k],
                color=f"C{j}",
                label=f"$\\omega_{axis_names[j]}$, {lab}",
            )
            axs[1].plot(
                s["t"],
                s["debris_vel_m_s"][:, j],
                styles[k],
                color=f"C{j}",
                label=f"$v_{axis_names[j]}$, {lab}",
            )
    axs[0].set(xlabel="t [s]", ylabel="[rad/s]", title="Debris angular velocity (world)")
    axs[1].set(xlabel="t [s]", ylabel="[m/s]", title="Debris velocity")
    finish(fig, axs, "debris_motion.png", fontsize=7, ncol=2)

    # 6. contact forces and count
    fig, axs = two_panels(
        [
            ("max_contact_force_N", "[N]", "Largest contact force"),
            ("contact_count", "active contact points", "Contacts"),
        ]
    )
    finish(fig, axs, "contact_forces.png")

    # 7. contact points on the debris, body frame
    fig = plt.figure(figsize=(5.5 * len(runs), 5))
    for n, (k, lab) in enumerate(runs.items()):
        ax = fig.add_subplot(1, len(runs), n + 1, projection="3d")
        p = points[k]
        if debris is not None:
            # The debris itself, faint, on its own scale: a few contact points alone drew
            # 1-pixel dots on axes a few millimetres wide, with nothing to place them on.
            v, f = np.asarray(debris.vertices), np.asarray(debris.mesh.faces)
            ax.plot_trisurf(v[:, 0], v[:, 1], v[:, 2], triangles=f, color="0.7", alpha=0.15)
            lo, hi = v.min(axis=0), v.max(axis=0)
            ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]))
            ax.set_box_aspect(tuple(hi - lo))
            ax.locator_params(nbins=4)  # the thin axis of a flat shape crowded its ticks
        if len(p):
            step = max(1, len(p) // 20000)
            q = p[::step]
            ax.scatter(q[:, 0], q[:, 1], q[:, 2], s=1 if len(q) > 2000 else 6, alpha=0.4, c="C3")
        else:  # a run too short to reach the debris: say so, not an empty 1 m cube
            ax.text2D(0.5, 0.5, "no contact in this run", transform=ax.transAxes, ha="center")
        ax.set(
            title=f"Contact points on the debris (body frame), {lab}",
            xlabel="x [m]",
            ylabel="y [m]",
            zlabel="z [m]",
        )
    save(fig, "contact_points.png")

    # 8. control forces
    fig, axs = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    s = series[first]
    for j in range(3):
        for i in range(4):
            axs[j].plot(s["t"], s["thrust_N"][:, i, j], color=f"C{i}", label=act_names[i])
        axs[j].set(xlabel="t [s]", title=f"{first_label} thrust {axis_names[j]}", ylabel="[N]")
        axs[j].grid(alpha=0.3)
    axs[0].legend(fontsize=7)
    save(fig, "control_forces.png")
    return written


def _animation(out: Path, model, frames: dict[str, _Frames], progress: bool) -> str:  # type: ignore[no-untyped-def]
    import imageio.v2 as imageio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection
    from tqdm.auto import tqdm

    from physics.rigid import quat_to_matrix

    shape = model.debris.shapes[0]
    verts, faces = np.asarray(shape.mesh.vertices), np.asarray(shape.mesh.faces)
    n = model.n
    act = np.asarray(model.actuators)
    runs = {"smc": "SMC", "passive": "no control"}
    count = min(len(f.t) for f in frames.values())
    allx = np.concatenate([np.stack(f.x[:count]).reshape(-1, 3) for f in frames.values()])
    lo, hi = allx.min(axis=0) - 0.05, allx.max(axis=0) + 0.05
    images: list[Any] = []
    fig = plt.figure(figsize=(9, 4.6), dpi=80)
    for k in tqdm(range(count), desc="animation", unit="frame", disable=not progress):
        fig.clf()
        for m, (name, lab) in enumerate(runs.items()):
            f = frames[name]
            ax = fig.add_subplot(1, 2, m + 1, projection="3d")
            x = f.x[k].reshape(n, n, 3)
            segs = [x[r] for r in range(n)] + [x[:, c] for c in range(n)]
            ax.add_collection3d(Line3DCollection(segs, colors="tab:blue", linewidths=0.5))
            pa = f.x[k][act]
            ax.scatter(pa[:, 0], pa[:, 1], pa[:, 2], color="tab:red", s=25, depthshade=False)
            rot = quat_to_matrix(f.debris_quat[k][None])[0]
            w = verts @ rot.T + f.debris_pos[k]
            ax.add_collection3d(
                Poly3DCollection(
                    w[faces], facecolor="0.6", edgecolor="0.3", linewidths=0.1, alpha=0.9
                )
            )
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_zlim(lo[2], hi[2])
            ax.set_box_aspect(hi - lo)
            ax.view_init(elev=18, azim=-60)
            ax.set_title(f"{lab}, t = {f.t[k]:.1f} s", fontsize=9)
            ax.tick_params(labelsize=6)
            ax.locator_params(axis="z", nbins=3)  # a short axis (the bag): labels ran together
        fig.subplots_adjust(left=0.0, right=0.95, bottom=0.02, top=0.95, wspace=0.12)
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())  # type: ignore[attr-defined]
    plt.close(fig)
    name = "capture.gif"
    imageio.mimsave(out / name, images, duration=0.1, loop=0)
    return name


def _demo(args: argparse.Namespace) -> int:
    from physics import DEFAULT_DT, build_model, initial_state, paper_scenario
    from train.paper import _net_words, net_params

    if not args.no_plots:  # before the runs: the GIF is written last
        _need("imageio")

    scenario = paper_scenario("paper-a")
    model = build_model(scenario.debris(), net=net_params(args.net))  # checked before any output
    state = initial_state(model, [scenario], [0])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    progress = not args.no_progress
    recs: dict[str, Any] = {}
    frames: dict[str, _Frames] = {}
    for name, policy in (("smc", "smc"), ("passive", None)):
        if progress:
            print(f"demo: paper-a, {'SMC' if policy else 'no control'}", file=sys.stderr)
        recs[name], frames[name] = _demo_run(
            model, scenario, state, policy, args.duration, args.frames, progress
        )
    series = {k: {n: v[0] for n, v in r.series.items()} for k, r in recs.items()}
    summaries = {k: r.summary[0] for k, r in recs.items()}
    points = {
        k: (
            np.concatenate(r.contact_points)
            if any(len(p) for p in r.contact_points)
            else np.zeros((0, 3))
        )
        for k, r in recs.items()
    }
    rows, data = _demo_rows(summaries, series)
    data.update(
        duration_s=args.duration,
        machine=_machine(),
        command=" ".join(sys.argv),
        net=asdict(model.net),
        note=(
            "Our paper-a keeps the paper's stated 4 cm gap at 4 cm/s, so first contact comes ~1 s "
            "after the start (the paper: 13.7 s); compare the time from first contact to "
            "envelopment (paper 6.3 s). Targets are the consistent reading of the paper's "
            "(physics.scenarios.PAPER_TARGETS)."
        ),
        summaries=summaries,
    )
    table = _markdown_table(rows)
    md = [
        "# netcapture demo: paper scenario a",
        "",
        f"Duration {args.duration:g} s, XPBD dt = {DEFAULT_DT * 1e3:g} ms, control every 0.05 s, "
        f"{_net_words(args.net)}. {data['note']}",
        "",
        table,
        "",
        f"Machine: {data['machine']}. Command: `{data['command']}`",
        "",
    ]
    (out / "summary.md").write_text("\n".join(md))
    (out / "summary.json").write_text(json.dumps(data, indent=2, default=float))
    np.savez_compressed(
        out / "timeseries.npz",
        **{f"{k}/{n}": v for k, s in series.items() for n, v in s.items()},
    )
    written = ["summary.md", "summary.json", "timeseries.npz"]
    if not args.no_plots:
        written += _plots(out, series, points, model.debris.shapes[0])
        written.append(_animation(out, model, frames, progress))
    print(table)
    print(f"demo: wrote {', '.join(written)} to {out}")
    return 0


# --- parser --------------------------------------------------------------------------------------
def _add_scenario_args(s: argparse.ArgumentParser) -> None:
    s.add_argument(
        "--scenario",
        default="paper-a",
        help="paper-a .. paper-d, or random[:SEED] (default paper-a)",
    )
    s.add_argument(
        "--debris-mesh", type=Path, default=None, help="watertight STL/OBJ/PLY of the debris [m]"
    )
    s.add_argument(
        "--debris-mass", type=float, default=None, help="debris mass [kg] with --debris-mesh"
    )
    s.add_argument(
        "--sdf-spacing",
        type=float,
        default=None,
        help="cell of the mesh's signed-distance grid [m] with --debris-mesh (default 0.0025; "
        "a cube over 0.65 m across needs a coarser one)",
    )
    s.add_argument(
        "--seed",
        type=_seed_arg,
        default=None,
        help="seed of --scenario random and of --policy random (default 0; refused where "
        "nothing reads it)",
    )


def _add_paper_scenarios(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario",
        dest="scenarios",
        action="append",
        choices=["paper-a", "paper-b", "paper-c", "paper-d"],
        default=None,
        help="run only this scenario (repeatable; default all four)",
    )


def _add_smc(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--smc",
        default="",
        metavar="KEY=VALUE,...",
        help="agents.SMCGains fields changed from their defaults, as in evaluate's "
        "smc:KEY=VALUE,... (e.g. --smc bag_depth=0.33)",
    )


def _add_net(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--net",
        default="",
        metavar="KEY=VALUE,...",
        help="physics.NetParams fields changed from their defaults, side and rest_length "
        "excepted (e.g. --net youngs_modulus=3.6e9: the modulus that the paper's allowable "
        "tension implies)",
    )


def _version() -> str:
    """The installed distribution's version (pyproject.toml's), or a note that it is not
    installed (run from a checkout without ``pip install``)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("netcapture")
    except PackageNotFoundError:
        return "(not installed)"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="netcapture", description=DESCRIPTION)
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("simulate", help="run one capture scenario")
    _add_scenario_args(s)
    s.add_argument(
        "--out", type=Path, required=True, help="output folder for summary.json and timeseries.npz"
    )
    s.add_argument("--integrator", choices=["xpbd", "reference"], default="xpbd")
    s.add_argument(
        "--threads",
        choices=["direct", "sweeps"],
        default=None,
        help="xpbd: how the threads are projected (direct: physical strain, the default; "
        "sweeps: one Gauss-Seidel pass at 1 ms, strain T dt^2 / m_node, for comparison)",
    )
    s.add_argument(
        "--dt",
        type=_positive("dt"),
        default=None,
        help="physics step [s] (default physics.DEFAULT_DT, 0.025, for xpbd, the largest "
        "measured to hold the step-independence tolerances; 1e-3 with --threads sweeps; 0.95 "
        "of the stable limit for reference); a larger xpbd step runs with a warning",
    )
    s.add_argument(
        "--duration",
        type=_positive("duration"),
        default=None,
        help="simulated time [s] (default: the scenario's: the paper's run lengths, 20 s for "
        "paper-a and paper-d, 22.5 s for paper-b and paper-c; 12 s for random ones)",
    )
    s.add_argument("--no-control", action="store_true", help="passive run: no controller at all")
    _add_net(s)
    s.add_argument(
        "--policy",
        type=_policy_spec,
        default=None,
        help="controller when control is on: smc, the paper's sliding-mode controller (default), "
        "passive (zero thrust), random (uniform random thrust), random:sigma=S (normal actions "
        "of standard deviation S action units, as an untrained SB3 policy sends), or "
        "smc:KEY=VALUE,... (the SMC with those agents.SMCGains fields changed, e.g. "
        "smc:drag_speed=0.06)",
    )
    s.add_argument(
        "--plots",
        action="store_true",
        help="also plot the run's critical variables into --out (thread tension, opening area, "
        "actuator and node motion, debris spin and velocity, contact forces and points, thrust), "
        "as netcapture paper does",
    )
    s.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    s.set_defaults(func=_simulate)

    d = sub.add_parser(
        "demo", help="paper scenario a with and without SMC: table vs the paper, plots, GIF"
    )
    d.add_argument("--out", type=Path, default=Path("demo"), help="output folder (default demo)")
    d.add_argument(
        "--duration",
        type=_positive("duration"),
        default=20.0,
        help="simulated time of each run [s] (default 20)",
    )
    d.add_argument(
        "--frames", type=_frames_arg, default=60, help="frames of the animation (default 60)"
    )
    _add_net(d)
    d.add_argument("--no-plots", action="store_true", help="only the table (no PNG, no GIF)")
    d.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    d.set_defaults(func=_demo)

    pp = sub.add_parser(
        "paper",
        help="the paper's scenarios a-d with SMC and without control: tables vs the paper, plots",
    )
    pp.add_argument("--out", type=Path, default=Path("paper"), help="output folder (default paper)")
    _add_paper_scenarios(pp)
    pp.add_argument(
        "--dt",
        type=float,
        default=None,
        help="XPBD step [s] (default physics.DEFAULT_DT, 0.025; down to 1e-5): a finer step "
        "resolves more of the wrap's despin (python -m train.bench_despin)",
    )
    _add_smc(pp)
    _add_net(pp)
    pp.add_argument(
        "--duration",
        type=_positive("duration"),
        default=None,
        help="simulated time of each run [s] (default: the paper's run lengths, 20 s for a and "
        "d, 22.5 s for b and c)",
    )
    pp.add_argument("--no-plots", action="store_true", help="only the tables and time series")
    pp.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    pp.set_defaults(func=_paper)

    r = sub.add_parser(
        "robustness", help="SMC success over spin rate, spin axis and gap: table and heatmap"
    )
    r.add_argument(
        "--out", type=Path, default=Path("robustness"), help="output folder (default robustness)"
    )
    r.add_argument(
        "--rates", type=int, default=7, help="spin rates from 0 to --max-spin (default 7)"
    )
    r.add_argument(
        "--max-spin",
        type=_positive("max_spin"),
        default=4 * math.pi,
        help="largest spin rate [rad/s] (default 4 pi = 12.57, twice the paper's)",
    )
    r.add_argument(
        "--duration",
        type=_positive("duration"),
        default=20.0,
        help="simulated time of each capture [s] (default 20)",
    )
    r.add_argument(
        "--trajectory",
        choices=["close_and_drag", "line"],
        default=None,
        help="the SMC's desired trajectory (agents.SMCTrajectory; default close_and_drag; not "
        "with trajectory= in --smc as well)",
    )
    r.add_argument(
        "--copies",
        type=int,
        default=1,
        help="captures per cell, the cell and copies with the debris' offset moved by 0.5 mm "
        "(default 1): a cell then shows how many were captured and their median residual spin, "
        "and counts as captured when more than half are",
    )
    _add_smc(r)
    _add_net(r)
    r.add_argument("--no-plots", action="store_true", help="only the table")
    r.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    r.set_defaults(func=_robustness)

    en = sub.add_parser(
        "ensemble",
        help="the paper's scenarios as ensembles of SMC captures (copies 0.5 mm apart): "
        "captures, residual spin and peaks per scenario",
    )
    en.add_argument(
        "--out", type=Path, default=Path("ensemble"), help="output folder (default ensemble)"
    )
    _add_paper_scenarios(en)
    en.add_argument(
        "--copies",
        type=int,
        default=8,
        help="members per scenario, the scenario itself included (default 8)",
    )
    en.add_argument(
        "--dt", type=float, default=None, help="XPBD step [s] (default physics.DEFAULT_DT)"
    )
    _add_smc(en)
    _add_net(en)
    en.add_argument(
        "--duration",
        type=_positive("duration"),
        default=None,
        help="simulated time of each capture [s] (default: the paper's run length)",
    )
    en.add_argument("--no-plots", action="store_true", help="skip ensemble.png")
    en.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    en.set_defaults(func=_ensemble)

    t = sub.add_parser("train", help="train PPO or SAC on NetCapture-v0 (stable-baselines3)")
    t.add_argument("algo", choices=["ppo", "sac"])
    t.add_argument(
        "--seed",
        type=_seed_arg,
        default=None,
        help="seed of the run (default 0; with --resume, its own)",
    )
    t.add_argument("--runs", type=Path, default=Path("runs"), help="parent of run folders")
    t.add_argument("--exp", default=None, help="experiment name in the run folder (default algo)")
    t.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override the shipped YAML (train/configs/ALGO.yaml); dotted keys for nested ones, "
        "e.g. --set total_timesteps=50000 --set hyperparams.learning_rate=1e-4 "
        "--set env.scenario=paper-a --set residual=true (a correction to the SMC's thrust) or "
        "--set residual=trajectory (to its desired trajectory)",
    )
    t.add_argument(
        "--resume", type=Path, default=None, help="run folder to continue (its config, its steps)"
    )
    t.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    t.set_defaults(func=_train)

    e = sub.add_parser("evaluate", help="compare policies on one seeded suite")
    e.add_argument(
        "policies",
        nargs="+",
        help="smc, passive, random, random:sigma=S (normal actions of standard deviation S), "
        "shipped (the packaged PPO trajectory-residual policy), a run folder / model .zip "
        "(trained with netcapture train), or smc:KEY=VALUE,... (the SMC with those "
        "agents.SMCGains fields changed, e.g. smc:drag_speed=0.06)",
    )
    e.add_argument(
        "--episodes", type=int, default=16, help="random episodes besides the paper's four"
    )
    e.add_argument("--seed", type=_seed_arg, default=0, help="seed of the suite (default 0)")
    e.add_argument("--out", type=Path, default=Path("evaluation"), help="output folder")
    e.add_argument(
        "--env",
        dest="env_kwargs",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="NetCapture-v0 keyword argument for every episode (e.g. max_episode_steps=40)",
    )
    e.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes the random episodes are split over (the same episodes, on that many "
        "cores; default 1)",
    )
    e.add_argument("--json", action="store_true", help="print the JSON instead of the table")
    e.add_argument("--no-plots", action="store_true", help="no evaluation.png")
    e.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    e.set_defaults(func=_evaluate)
    return p


def _train(args: argparse.Namespace) -> int:
    from train.rl import train_command

    return train_command(
        args.algo,
        runs=args.runs,
        exp=args.exp,
        seed=args.seed,
        overrides=args.overrides,
        resume=args.resume,
        progress=not args.no_progress,
    )


def _evaluate(args: argparse.Namespace) -> int:
    from train.rl import evaluate_command

    return evaluate_command(
        args.policies,
        episodes=args.episodes,
        seed=args.seed,
        out=args.out,
        as_json=args.json,
        plots=not args.no_plots,
        progress=not args.no_progress,
        env_kwargs=_key_values(args.env_kwargs),
        workers=args.workers,
    )


def _key_values(items: list[str]) -> dict[str, Any]:
    from train.rl import load_yaml

    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--env: expected KEY=VALUE, got {item!r}")
        key, text = item.split("=", 1)
        out[key] = load_yaml(text)  # 3.6e9 a number, as in --set
    return out


def _paper(args: argparse.Namespace) -> int:
    from train.paper import PAPER, paper_command

    return paper_command(
        Path(args.out),
        scenarios=args.scenarios or list(PAPER),
        plots=not args.no_plots,
        progress=not args.no_progress,
        dt=args.dt,
        smc=args.smc,
        net=args.net,
        duration=args.duration,
    )


def _ensemble(args: argparse.Namespace) -> int:
    from train.paper import PAPER, ensemble_command

    return ensemble_command(
        Path(args.out),
        scenarios=args.scenarios or list(PAPER),
        copies=args.copies,
        progress=not args.no_progress,
        dt=args.dt,
        smc=args.smc,
        duration=args.duration,
        plots=not args.no_plots,
        net=args.net,
    )


def _robustness(args: argparse.Namespace) -> int:
    from train.paper import robustness_command

    return robustness_command(
        Path(args.out),
        rates=args.rates,
        max_spin=args.max_spin,
        duration=args.duration,
        plots=not args.no_plots,
        progress=not args.no_progress,
        trajectory=args.trajectory,
        smc=args.smc,
        net=args.net,
        copies=args.copies,
    )


# The optional modules a command may import, and the extra of pyproject.toml that installs each.
_EXTRAS = {
    "yaml": "train",
    "torch": "train",
    "stable_baselines3": "train",
    "tensorboard": "train",
    "imageio": "render",
}


def _need(module: str) -> None:
    """A ModuleNotFoundError (which ``main`` turns into the extra to install) unless ``module``
    is installed."""
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise ModuleNotFoundError(f"No module named {module!r}", name=module)


def check_out_folder(path: Path, *, field: str = "out") -> None:
    """A ValueError naming ``field`` unless the folder ``path`` exists or can be made, checked
    before a command runs: a run of minutes used to end in a traceback from ``mkdir`` (a file of
    that name, a parent that is a file, a read-only place) and lose what it had computed. Folders
    it makes to find out are removed again, so a command that fails later leaves nothing."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise ValueError(f"{field}: {path} is a file, not a folder")
        return
    made: list[Path] = []
    for missing in reversed([path, *path.parents]):
        if missing.exists():
            continue
        try:
            missing.mkdir()
        except OSError as exc:
            for folder in reversed(made):
                folder.rmdir()
            raise ValueError(
                f"{field}: cannot create the folder {path} ({exc.strerror or exc})"
            ) from None
        made.append(missing)
    for folder in reversed(made):
        folder.rmdir()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        for name in ("out", "runs"):  # every command's output folder, before anything runs
            if getattr(args, name, None) is not None and not (
                name == "runs" and args.resume is not None  # a resumed run writes to its own
            ):
                check_out_folder(getattr(args, name), field=name)
        return int(args.func(args))
    except ValueError as exc:
        print(f"netcapture: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # writing the results failed all the same (a full disk, say)
        print(f"netcapture: error: {exc}", file=sys.stderr)
        return 1
    except ModuleNotFoundError as exc:
        # A bare install (pip install netcapture) has the env and the physics; the training
        # and the GIF need an extra, which is named rather than a traceback from `import yaml`.
        extra = _EXTRAS.get((exc.name or "").split(".")[0])
        if extra is None:
            raise
        # The train extra pulls torch, whose default wheel on Linux is a CUDA build of
        # gigabytes: say how to take the CPU one first, as scripts/test does with its pin.
        torch = (
            " (it pulls torch; for a CPU-only build install it first: pip install torch "
            "--index-url https://download.pytorch.org/whl/cpu)"
            if extra == "train"
            else ""
        )
        print(
            f"netcapture {args.command}: needs the {extra} extra (no module named {exc.name!r}): "
            f'pip install "netcapture[{extra}]"{torch}',
            file=sys.stderr,
        )
        return 1
    except KeyboardInterrupt:  # Ctrl-C: a line and the shell's 128 + SIGINT, not a traceback
        print(f"netcapture {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
