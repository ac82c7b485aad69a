"""``netcapture paper`` and ``netcapture robustness``: the paper's scenarios a-d, and beyond them.

``paper`` runs the four scenarios of section 4.3 with the sliding-mode controller and without
control, each for the paper's own run length from the start of its approach (20 s for a and d,
22.5 s for b and c), and writes the four-scenario table beside the paper's figures, the passive
table with the energy bound on actuator collision, and for each scenario the plots of the critical
variables (thread tension, opening area, actuator and node positions and velocities, debris spin
and velocity, contact forces and points, control forces).

``robustness`` runs the SMC over spin rates 0 to 12.57 rad/s (twice the paper's 6.28) about each
body axis of the debris, at the paper's 4 and 10 cm gaps, in one batch, and draws the success
heatmap with the largest spin captured.

Clock. The scenarios keep the paper's stated gaps at 4 cm/s, so first contact comes ~1 s (a, d) or
~2.5 s (b, c) after the start, where the paper reports 13.7-16.5 s; the paper's run then ends
6.3 s (a), 6.0 s (b) and 6.8 s (c) after its first contact, ours 19 s and 20 s after. Compare the
time from first contact to envelopment, and the final state after a longer capture.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from physics import PAPER_SCENARIOS

__all__ = [
    "CRITERIA",
    "ENSEMBLE_COPIES",
    "PAPER",
    "captured_spins",
    "ensemble_command",
    "net_params",
    "paper_command",
    "robustness_command",
    "success",
]

PAPER: dict[str, dict[str, Any]] = {
    "paper-a": {
        "duration_s": PAPER_SCENARIOS["paper-a"].duration,
        "first_contact_s": 13.7,
        "enveloped_s": 17.2,
        "residual_spin_rad_s": "~0",
        "max_tension_N": 0.87,
        "max_contact_force_N": "< 1",
        "final_open_area_cm2": 839.2552,
    },
    "paper-b": {
        "duration_s": PAPER_SCENARIOS["paper-b"].duration,
        "first_contact_s": 16.5,
        "enveloped_s": 22.5,
        "residual_spin_rad_s": "~0",
    },
    "paper-c": {
        "duration_s": PAPER_SCENARIOS["paper-c"].duration,
        "first_contact_s": 15.7,
        "enveloped_s": 22.5,
        "residual_spin_rad_s": "~0",
    },
    "paper-d": {
        "duration_s": PAPER_SCENARIOS["paper-d"].duration,
        "first_contact_s": None,
        "enveloped_s": 20.0,
        "residual_spin_rad_s": float(np.linalg.norm([0.014, 0.037, 0.086])),
    },
}
"""What the paper reports per scenario (section 4.3-4.4, paper-notes.md). a: enveloped at 17.2 s
(the rope-force peak, Fig. 6), max rope force 0.87 N with control, contact forces below 1 N, final
open area 839.2552 cm^2, spin "decreases to zero"; b, c: enveloped by 22.5 s, "nearly zero" spin;
d: enveloped at 20 s with residual spin [0.014, 0.037, 0.086] rad/s (norm 0.095)."""

CRITERIA: dict[str, str] = {
    "enveloped": "final envelopment >= 0.7",
    "no_escape": "debris never escaped",
    "no_collision": "actuators never within 10 cm",
    "no_piercing": "no node or thread 5 mm inside the debris",
    "net_intact": "max tension below the allowable (395.84 N unless --net changes it)",
    "spin": "residual spin <= 0.1 rad/s",
    "tension": "max thread tension <= 1 N",
    "contact": "max contact force <= 1 N",
    "area": "final opening area within 10 % of 839 cm^2 (a only)",
}
"""The issue's targets for a-d with the SMC, checked per scenario (``success``)."""

CAPTURE = ("enveloped", "no_escape", "no_collision", "no_piercing", "net_intact")
"""The criteria that make a capture: the robustness heatmap counts these."""

_FAIL_CODE = {
    "enveloped": "N",
    "no_escape": "E",
    "no_collision": "C",
    "no_piercing": "P",
    "net_intact": "B",
}
"""Letters for a failed capture in the robustness table: not enveloped at the end, escaped,
actuators collided, pierced, net broken (tension above the allowable)."""


def success(summary: dict[str, Any], *, scenario: str, allowable: float) -> dict[str, bool]:
    """Which of ``CRITERIA`` a run's summary meets (``physics.simulate.run``'s summary)."""
    spin = float(np.linalg.norm(summary["residual_spin_rad_s"]))
    ok = {
        "enveloped": summary["envelopment_final"] >= 0.7 and not summary["nonfinite"],
        "no_escape": not summary["escaped"],
        "no_collision": not summary["actuator_collision"],
        "no_piercing": not summary["pierced"],
        "net_intact": summary["max_tension_N"] < allowable,
        "spin": spin <= 0.1,
        "tension": summary["max_tension_N"] <= 1.0,
        "contact": summary["max_contact_force_N"] <= 1.0,
    }
    if scenario == "paper-a":
        ok["area"] = abs(summary["final_open_area_cm2"] / 839.2552 - 1.0) <= 0.10
    return ok


def _checked_run(scenarios: list[str], dt: float | None) -> float:
    """The XPBD step [s] of a ``paper`` or ``ensemble`` run (default ``physics.DEFAULT_DT``), after
    checking the scenarios and the step; a ValueError naming the field otherwise."""
    from physics import DEFAULT_DT

    for k, n in enumerate(scenarios):
        if n not in PAPER:
            raise ValueError(f"scenario: must be among {sorted(PAPER)}, got {n!r}")
        if n in scenarios[:k]:  # it would run twice and fill two rows of the table alike
            raise ValueError(f"scenario: {n} is given twice")
    if not scenarios:
        raise ValueError(f"scenario: give at least one of {sorted(PAPER)}")
    step = DEFAULT_DT if dt is None else float(dt)
    if not (1e-5 <= step <= DEFAULT_DT):
        raise ValueError(f"dt: must be in [1e-05, {DEFAULT_DT:g}] s, got {dt!r}")
    return step


def _lengths(scenarios: list[str], duration: float | None) -> dict[str, float]:
    """Each scenario's simulated time [s]: the paper's run length, or ``duration`` for all of
    them; a ValueError naming the field unless ``duration`` is a finite time > 0 s."""
    if duration is not None and not (
        isinstance(duration, int | float)
        and not isinstance(duration, bool)
        and np.isfinite(duration)
        and duration > 0
    ):
        raise ValueError(f"duration: must be a finite time > 0 s, got {duration!r}")
    return {n: PAPER[n]["duration_s"] if duration is None else float(duration) for n in scenarios}


NET_GEOMETRY = ("side", "rest_length")
"""``physics.NetParams`` fields that ``net_params`` does not change: they set the paper's net
(16 x 16 nodes over 60 cm), for which its scenarios' gaps, offsets and targets are stated."""


def net_params(spec: str = "") -> Any:
    """``physics.NetParams`` with the fields of ``spec``, ``"KEY=VALUE,KEY=VALUE"``, changed from
    the defaults (empty: the defaults), for the ``--net`` option of ``simulate``, ``demo``,
    ``paper``, ``ensemble`` and ``robustness``: e.g. ``youngs_modulus=3.6e9``, the modulus for
    which the paper's allowable tension (395.84 N) is its 3.5 % elongation. Every value is a
    number; ``NetParams`` checks each range. A ValueError names the field and what it accepts."""
    from physics import NetParams

    if not spec.strip():
        return NetParams()
    from physics.params import key_values

    fields = sorted(f.name for f in dataclasses.fields(NetParams) if f.name not in NET_GEOMETRY)
    for item in spec.split(","):
        key = item.partition("=")[0].strip()
        if key in NET_GEOMETRY:
            raise ValueError(
                f"net: {key} is the paper's net geometry (its scenarios are stated for it) and "
                f"cannot be changed here; KEY is one of {fields}"
            )
    changes: dict[str, float] = {}
    for key, text in key_values(spec, "net", fields).items():
        try:
            changes[key] = float(text)
        except ValueError:
            raise ValueError(f"net.{key}: must be a number, got {text!r}") from None
    return NetParams(**changes)  # NetParams checks each range ("net.<field>: ...")


def _net_words(spec: str) -> str:
    """How a report names its net: the default, or the fields that ``--net`` changed."""
    return f"net {spec.strip()}" if spec.strip() else "the default net"


def _run_group(  # type: ignore[no-untyped-def]
    scen: list[Any], duration: float, policy: str | None, progress: bool, dt: float, net=None
):
    """One batch of paper scenarios (``physics.Scenario``, sharing the paper's debris and
    targets) under one policy (None: no control), XPBD steps of dt [s], on the net ``net``
    (``physics.NetParams``; None: the default)."""
    from agents import PolicyController, make_policy
    from physics import build_model, initial_state
    from physics.simulate import run

    model = build_model(scen[0].debris(), net=net)  # a-d share the paper's debris (shape seed 0)
    state = initial_state(model, scen, [0] * len(scen))
    ctl = None
    if policy is not None:
        ctl = PolicyController(make_policy(policy), model, np.asarray(scen[0].targets))
    rec = run(model, state, duration=duration, dt=dt, controller=ctl, progress=progress)
    return model, state, rec


def _provenance(gains: Any, net: Any) -> tuple[str, dict[str, Any]]:
    """What produced a report: its footer line (machine and command) and the same as JSON
    fields, with the SMC gains it ran (``agents.SMCGains``, resolved) and the net
    (``physics.NetParams``, every field)."""
    from train.cli import _machine

    machine, command = _machine(), " ".join(sys.argv)
    fields = {
        "machine": machine,
        "command": command,
        "smc_gains": gains.to_dict(),
        "net": dataclasses.asdict(net),
    }
    return f"Machine: {machine}. Command: `{command}`", fields


def captured_spins(spins: np.ndarray, captured: np.ndarray) -> tuple[float | None, float | None]:
    """Two readings of "the largest spin it captures" over ascending rates [rad/s] (R,) and their
    outcomes (R,) bool: the rate up to which every rate is captured, and the fastest captured at
    all (outcomes are not monotonic in the rate); None where there is none."""
    run_ok = np.cumprod(captured).astype(bool)
    upto = float(spins[run_ok][-1]) if run_ok.any() else None
    fastest = float(spins[captured].max()) if captured.any() else None
    return upto, fastest


def _fmt(v: Any, nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if v != 0 and (abs(v) >= 1e4 or abs(v) < 10 ** (-nd)):
            return f"{v:.2g}"
        return f"{v:.{nd}f}"
    return str(v)


def _pair(ours: Any, paper: Any, nd: int = 2) -> str:
    return f"{_fmt(ours, nd)} ({_fmt(paper, nd)})" if paper is not None else _fmt(ours, nd)


def _table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def paper_command(
    out: Path,
    *,
    scenarios: list[str],
    plots: bool,
    progress: bool,
    dt: float | None = None,
    smc: str = "",
    net: str = "",
    duration: float | None = None,
) -> int:
    """Run ``scenarios`` (paper-a .. paper-d) with SMC and without control; write the tables,
    summary.json, and per scenario timeseries.npz and the plots into ``out``. ``dt`` [s] is the
    XPBD step (default ``physics.DEFAULT_DT``; between ``1e-5`` and ``DEFAULT_DT``). ``smc``:
    ``agents.SMCGains`` fields changed from their defaults, ``KEY=VALUE,...`` (as in
    ``netcapture evaluate smc:KEY=VALUE,...``; empty: the defaults). ``net``: ``physics.NetParams``
    fields changed from their defaults, as ``net_params`` reads them. ``duration`` [s], if given,
    replaces the paper's run lengths (a shorter look; the targets are the paper's at its own
    lengths, so the table says which was run)."""
    from agents import SMCGains, smc_gains
    from physics import metrics, paper_scenario
    from physics.simulate import CaptureThresholds
    from train.cli import _plots

    gains = smc_gains(smc, field="smc") if smc else None  # checked before anything is written
    net_p = net_params(net)
    policy_name = f"smc:{smc}" if smc else "smc"
    step = _checked_run(scenarios, dt)
    lengths = _lengths(scenarios, duration)
    out.mkdir(parents=True, exist_ok=True)
    thr = CaptureThresholds()
    summaries: dict[str, dict[str, dict[str, Any]]] = {n: {} for n in scenarios}
    series: dict[str, dict[str, dict[str, np.ndarray]]] = {n: {} for n in scenarios}
    points: dict[str, dict[str, np.ndarray]] = {n: {} for n in scenarios}
    bound: dict[str, float] = {}
    allowable = 0.0
    # One simulation per run: the recording keeps the contact points of simulation 0 only, and
    # a batch of one runs at 8x real time, so the eight runs take well under a minute.
    for n in scenarios:
        for key, policy in (("smc", policy_name), ("passive", None)):
            if progress:
                label = "SMC" if policy else "no control"
                print(f"paper: {n}, {label}, {lengths[n]:g} s", file=sys.stderr)
            model, state0, rec = _run_group(
                [paper_scenario(n)], lengths[n], policy, progress, step, net_p
            )
            allowable = model.net.allowable_tension
            if key == "passive":
                b = metrics.collision_time_bound(model, state0, distance=thr.actuator_collision)
                bound[n] = float(b[0])
            summaries[n][key] = rec.summary[0]
            series[n][key] = {k: v[0] for k, v in rec.series.items()}
            pts = [p for p in rec.contact_points if len(p)]
            points[n][key] = np.concatenate(pts) if pts else np.zeros((0, 3))

    # SMC table: ours (paper).
    head = [
        "scenario",
        "first contact [s]",
        "enveloped at [s]",
        "contact to envelopment [s]",
        "final envelopment",
        "escape / collision / piercing",
        "residual spin [rad/s]",
        "max tension [N]",
        "max contact force [N]",
        "final opening area [cm^2]",
        "fuel [N s]",
    ]
    rows, crit_rows, passive_rows = [], [], []
    checks: dict[str, dict[str, bool]] = {}
    for n in scenarios:
        s, p = summaries[n]["smc"], PAPER[n]
        fc, env = s["first_contact_s"], s["enveloped_s"]
        p_fc, p_env = p.get("first_contact_s"), p.get("enveloped_s")
        spin = float(np.linalg.norm(s["residual_spin_rad_s"]))
        rows.append(
            [
                n,
                _pair(fc, p_fc),
                _pair(env, p_env),
                _pair(
                    None if fc is None or env is None else env - fc,
                    None if p_fc is None else p_env - p_fc,
                ),
                _fmt(s["envelopment_final"]),
                " / ".join(_fmt(s[k]) for k in ("escaped", "actuator_collision", "pierced")),
                _pair(spin, p.get("residual_spin_rad_s"), 3),
                _pair(s["max_tension_N"], p.get("max_tension_N")),
                _pair(s["max_contact_force_N"], p.get("max_contact_force_N")),
                _pair(s["final_open_area_cm2"], p.get("final_open_area_cm2"), 0),
                _fmt(s["fuel_Ns"], 1),
            ]
        )
        checks[n] = success(s, scenario=n, allowable=allowable)
        crit_rows.append(
            [n]
            + [
                ("met" if checks[n][k] else "**not met**") if k in checks[n] else "-"
                for k in CRITERIA
            ]
        )
        q = summaries[n]["passive"]
        passive_rows.append(
            [
                n,
                _fmt(q["enveloped_s"]),
                _fmt(q["envelopment_final"]),
                _fmt(q["escaped"]),
                _fmt(q["actuator_collision"]),
                _fmt(float(np.min(series[n]["passive"]["actuator_min_distance_m"])) * 100, 1),
                _fmt(q["final_open_area_cm2"], 0),
                _fmt(float(np.linalg.norm(q["residual_spin_rad_s"])), 3),
                _fmt(q["max_tension_N"]),
                _fmt(bound[n], 1),
            ]
        )
    smc_table = _table(head, rows)
    crit_table = _table(["scenario", *list(CRITERIA)], crit_rows)
    passive_table = _table(
        [
            "scenario",
            "enveloped at [s]",
            "final envelopment",
            "escape",
            "collision",
            "closest actuators [cm]",
            "final opening area [cm^2]",
            "residual spin [rad/s]",
            "max tension [N]",
            "earliest collision possible [s]",
        ],
        passive_rows,
    )
    footer, provenance = _provenance(gains or SMCGains(), net_p)
    md = [
        "# netcapture paper: scenarios a-d",
        "",
        f"SMC (``agents.SMCPolicy``, {'gains ' + smc if smc else 'defaults'}) from first "
        f"contact; {_net_words(net)}; XPBD, direct threads, "
        f"dt = {step * 1e3:g} ms; "
        + (
            "runs of the paper's length from the start of the approach (a, d: 20 s; b, c: 22.5 s)"
            if duration is None
            else f"runs of {duration:g} s from the start of the approach (the paper's: a, d: "
            "20 s; b, c: 22.5 s)"
        )
        + ". Cells: ours (the paper's). Our first contact comes ~1-2.5 s "
        "after the start, the paper's 13.7-16.5 s: compare contact to envelopment.",
        "",
        "## With the SMC",
        "",
        smc_table,
        "",
        "## The targets, per scenario",
        "",
        crit_table,
        "",
        "## Without control",
        "",
        "Earliest collision possible: the energy bound (``physics.metrics.collision_time_bound``)"
        " on two actuators coming within 10 cm without thrust.",
        "",
        passive_table,
        "",
        footer,
        "",
    ]
    (out / "summary.md").write_text("\n".join(md))
    data = {
        **provenance,
        "dt_s": step,
        "duration_s": lengths,
        "paper": PAPER,
        "criteria": CRITERIA,
        "met": checks,
        "collision_time_bound_s": bound,
        "summaries": summaries,
    }
    (out / "summary.json").write_text(json.dumps(data, indent=2, default=float))
    written = ["summary.md", "summary.json"]
    for n in scenarios:
        d = out / n
        d.mkdir(exist_ok=True)
        arrays: dict[str, Any] = {f"{k}/{m}": v for k, s in series[n].items() for m, v in s.items()}
        np.savez_compressed(d / "timeseries.npz", **arrays)
        written.append(f"{n}/timeseries.npz")
        if plots:
            # a-d share the paper's debris (shape seed 0), the one shape of each run's model
            written += [f"{n}/{f}" for f in _plots(d, series[n], points[n], model.debris.shapes[0])]
    print(smc_table)
    print()
    print(crit_table)
    print()
    print(passive_table)
    print(f"paper: wrote {len(written)} files to {out}")
    return 0


ENSEMBLE_COPIES = 8
"""Members of an ensemble by default: the scenario and 7 copies (``physics.offset_copies``)."""


def ensemble_command(
    out: Path,
    *,
    scenarios: list[str],
    copies: int = ENSEMBLE_COPIES,
    progress: bool,
    dt: float | None = None,
    smc: str = "",
    duration: float | None = None,
    plots: bool = True,
    net: str = "",
) -> int:
    """Each of ``scenarios`` as an ensemble of ``copies`` SMC captures, one batch each: the
    scenario and copies with the net's offset moved by 0.5 mm (``physics.offset_copies``), each for
    the paper's run length. Writes ensemble.md / .json into ``out``: per scenario the captures
    (enveloped at the end, no escape, collision or piercing, net intact), the residual spin's median
    and range, the members at or below 0.1 rad/s, the medians of its components about the bag's
    axis (z) and across it (each member's final spin vector is in the JSON, world frame), and the
    medians of the resolved peak tension and contact force; with ``plots``, ensemble.png: every
    member's residual spin, about z and across it, per scenario, against the paper's 0.1 rad/s.
    Why: single runs are chaotic (a 1e-7 change of the actions moved one run's median peak by
    40 %), so a setting is compared on ensembles; a batch equals its single runs bit for bit, so
    member 0 is ``netcapture paper``'s run. ``smc`` and ``dt`` as in ``paper_command``;
    ``duration`` [s], if given, replaces the paper's run lengths; ``net`` as in
    ``paper_command``."""
    from agents import SMCGains, smc_gains
    from physics import offset_copies, paper_scenario

    gains = smc_gains(smc, field="smc") if smc else SMCGains()  # checked before anything runs
    net_p = net_params(net)
    step = _checked_run(scenarios, dt)
    if not (isinstance(copies, int) and copies >= 1):
        raise ValueError(f"copies: must be an integer >= 1, got {copies!r}")
    lengths = _lengths(scenarios, duration)
    out.mkdir(parents=True, exist_ok=True)
    policy = f"smc:{smc}" if smc else "smc"
    rows, results = [], {}
    for n in scenarios:
        members = offset_copies(paper_scenario(n), copies)
        length = lengths[n]
        if progress:
            print(f"ensemble: {n}, {copies} members of {length:g} s", file=sys.stderr)
        model, _, rec = _run_group(members, length, policy, progress, step, net_p)
        allowable = model.net.allowable_tension
        oks = [success(s, scenario=n, allowable=allowable) for s in rec.summary]
        failed = [[_FAIL_CODE[k] for k in CAPTURE if not ok[k]] for ok in oks]
        captured = [not f for f in failed]
        omega = np.array([s["residual_spin_rad_s"] for s in rec.summary], dtype=float)  # (B, 3)
        spin = np.array([float(np.linalg.norm(o)) for o in omega])  # as `netcapture paper`'s
        axial, transverse = _spin_split(omega)
        tension = np.array([s["max_tension_N"] for s in rec.summary])
        contact = np.array([s["max_contact_force_N"] for s in rec.summary])
        counts = Counter(code for f in failed for code in f)
        fail_counts = {code: counts[code] for code in _FAIL_CODE.values() if counts[code]}
        results[n] = {
            "copies": copies,
            "duration_s": length,
            "captured": int(sum(captured)),
            "failed": fail_counts,
            "spin_median_rad_s": float(np.median(spin)),
            "spin_min_rad_s": float(spin.min()),
            "spin_max_rad_s": float(spin.max()),
            "spin_at_most_0.1": int((spin <= 0.1).sum()),
            "spin_axial_median_rad_s": float(np.median(axial)),
            "spin_transverse_median_rad_s": float(np.median(transverse)),
            "max_tension_median_N": float(np.median(tension)),
            "max_contact_force_median_N": float(np.median(contact)),
            "members": [
                {
                    "offset_m": list(m.offset),
                    "captured": bool(c),
                    "failed": "".join(f),
                    "residual_spin_rad_s": float(w),
                    "residual_omega_rad_s": [float(v) for v in o],
                    "envelopment_final": s["envelopment_final"],
                    "max_tension_N": s["max_tension_N"],
                    "max_contact_force_N": s["max_contact_force_N"],
                }
                for m, c, f, w, o, s in zip(
                    members, captured, failed, spin, omega, rec.summary, strict=True
                )
            ],
        }
        r = results[n]
        rows.append(
            [
                n,
                f"{r['captured']} of {copies}",
                ", ".join(f"{k} {v}" for k, v in fail_counts.items()) or "-",
                f"{r['spin_median_rad_s']:.3f} "
                f"[{r['spin_min_rad_s']:.3f}, {r['spin_max_rad_s']:.3f}]",
                str(r["spin_at_most_0.1"]),
                f"{r['spin_axial_median_rad_s']:.3f} / {r['spin_transverse_median_rad_s']:.3f}",
                f"{spin[0]:.3f}",
                f"{r['max_tension_median_N']:.1f}",
                f"{r['max_contact_force_median_N']:.2f}",
            ]
        )
    head = [
        "scenario",
        "captured",
        "failed (members)",
        "residual spin, median [min, max] [rad/s]",
        "spin <= 0.1",
        "about z / x-y, medians [rad/s]",
        "member 0's spin",
        "peak tension, median [N]",
        "peak contact force, median [N]",
    ]
    footer, provenance = _provenance(gains, net_p)
    md = [
        "# netcapture ensemble: the paper's scenarios as ensembles of SMC captures",
        "",
        f"Each scenario and {copies - 1} cop{'y' if copies == 2 else 'ies'} with the net's offset "
        "moved by 0.5 mm, one batch; "
        f"SMC {'gains ' + smc if smc else 'defaults'}; {_net_words(net)}; "
        f"XPBD direct, dt = {step * 1e3:g} ms; "
        + ("the paper's run lengths" if duration is None else f"{duration:g} s each")
        + ". Captured: enveloped at the end (>= 0.7), no escape, collision or "
        "piercing, net intact; failed: how many members failed each (N not enveloped at the "
        "end, E escaped, C actuators collided, P pierced, B net broken; a member may fail "
        "several). About z / x-y: the medians of the residual spin's component about the bag's "
        "axis (z, the drag) and of the rest. Member 0 is the scenario itself (`netcapture "
        "paper`'s run).",
        "",
        _table(head, rows),
        "",
        footer,
        "",
    ]
    (out / "ensemble.md").write_text("\n".join(md))
    payload = {**provenance, "dt_s": step, "scenarios": results}
    (out / "ensemble.json").write_text(json.dumps(payload, indent=2, default=float))
    written = ["ensemble.md", "ensemble.json"]
    if plots:
        written.append(_ensemble_plot(out, results, policy))
    print("\n".join(md[4:5]))
    print(f"ensemble: wrote {', '.join(written)} to {out}", file=sys.stderr)
    return 0


def _spin_split(omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Spins [rad/s] (B, 3), world frame, split into |omega_z| and the rest's norm, (B,) each.
    The bag's axis is world z (the approach and the drag): the despin twist acts on the spin
    about it, and the take-up of the debris by the bag leaves a tumble about x or y."""
    return np.abs(omega[:, 2]), np.hypot(omega[:, 0], omega[:, 1])


def _ensemble_plot(out: Path, results: dict[str, Any], policy: str) -> str:
    """ensemble.png: per scenario, each member's residual spin [rad/s] (its norm, its component
    about the bag's axis z and the rest), filled where captured, open where not; log scale,
    with the paper's 0.1 rad/s."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, ax = plt.subplots(figsize=(2.2 + 2.0 * len(names), 4))
    kinds = (("|omega|", "C0", -0.25), ("about z", "C1", 0.0), ("across z", "C2", 0.25))
    floor = 1e-3  # [rad/s]: a spin below it is drawn on the axis, the log scale's bottom
    for i, n in enumerate(names):
        members = results[n]["members"]
        omega = np.array([m["residual_omega_rad_s"] for m in members], dtype=float)
        captured = np.array([m["captured"] for m in members], dtype=bool)
        spin = np.array([m["residual_spin_rad_s"] for m in members], dtype=float)
        parts = (spin, *_spin_split(omega))
        # A fixed jitter (not random: the plot of a run is the same at every call).
        jitter = 0.08 * (np.arange(len(members)) / max(len(members) - 1, 1) - 0.5)
        for (label, color, dx), v in zip(kinds, parts, strict=True):
            x = i + dx + jitter
            y = np.maximum(v, floor)
            ax.scatter(x[captured], y[captured], s=14, color=color, label=label if i == 0 else None)
            ax.scatter(x[~captured], y[~captured], s=14, facecolors="none", edgecolors=color)
            ax.plot([i + dx - 0.1, i + dx + 0.1], [np.median(v)] * 2, color=color, lw=2)
    ax.axhline(0.1, color="k", ls="--", lw=1, label="paper: 0.1 rad/s")
    ax.set_yscale("log")
    ax.set_ylim(bottom=floor)
    ax.set_xticks(range(len(names)), names)
    ax.set(
        ylabel="residual spin at the end [rad/s]",
        title=f"{policy}: each member (open: not captured), bars the medians",
    )
    # Beside the axes: inside, at the top, it hid the members of a debris still spinning fast.
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.savefig(out / "ensemble.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return "ensemble.png"


def robustness_command(
    out: Path,
    *,
    rates: int,
    max_spin: float,
    duration: float,
    plots: bool,
    progress: bool,
    trajectory: str | None = None,
    smc: str = "",
    net: str = "",
    copies: int = 1,
) -> int:
    """The SMC over ``rates`` spin rates in [0, max_spin] about each body axis, gaps 4 and 10 cm,
    in one batch of 6 x rates x ``copies``; writes robustness.md / .json and robustness.png into
    ``out``. ``smc``: ``agents.SMCGains`` fields changed from their defaults
    (``KEY=VALUE,...``); ``trajectory``, if given, sets its trajectory (not with ``trajectory``
    in ``smc`` too); ``net`` as in ``paper_command``. ``copies`` > 1 runs each cell as an
    ensemble, the cell and copies with the debris' offset moved by 0.5 mm
    (``physics.offset_copies``, as ``ensemble_command``): a single run is one sample of a
    chaotic capture, so a cell then shows how many of its copies were captured and their median
    residual spin, and it counts as captured when more than half of them are."""
    from agents import PolicyController, SMCGains, SMCPolicy, smc_gains
    from physics import DEFAULT_DT, build_model, initial_state, offset_copies, paper_scenario
    from physics.simulate import run

    given: dict[str, Any] = {} if trajectory is None else {"trajectory": trajectory}
    gains = smc_gains(smc, field="smc", **given) if smc else SMCGains(**given)
    net_p = net_params(net)
    if rates < 2:
        raise ValueError(f"rates: must be >= 2, got {rates}")
    if not (np.isfinite(max_spin) and max_spin > 0):
        raise ValueError(f"max_spin: must be a finite rate > 0 rad/s, got {max_spin!r}")
    if not (isinstance(copies, int) and not isinstance(copies, bool) and copies >= 1):
        raise ValueError(f"copies: must be an integer >= 1, got {copies!r}")
    out.mkdir(parents=True, exist_ok=True)
    base = paper_scenario("paper-a")
    spins = np.linspace(0.0, max_spin, rates)
    axes, gaps = "xyz", (0.04, 0.10)
    grid: list[tuple[int, int, int, int]] = []
    scen = []
    for gi, gap in enumerate(gaps):
        for ai in range(3):
            for ri, w in enumerate(spins):
                spin = (float(w) * (ai == 0), float(w) * (ai == 1), float(w) * (ai == 2))
                # The box attitude puts the principal body axes on x, y, z (5, 13, 10 cm).
                cell = replace(base, name=f"{axes[ai]}{w:.2f}@{gap}", spin=spin, gap=gap)
                for k, member in enumerate(offset_copies(cell, copies)):
                    scen.append(member)
                    grid.append((gi, ai, ri, k))
    model = build_model(base.debris(), net=net_p)
    state = initial_state(model, scen, [0] * len(scen))
    ctl = PolicyController(SMCPolicy(gains), model, np.asarray(base.targets))
    if progress:
        each = f" ({copies} copies of each of {len(scen) // copies} cells)" if copies > 1 else ""
        print(
            f"robustness: {len(scen)} captures of {duration:g} s in one batch{each}",
            file=sys.stderr,
        )
    rec = run(model, state, duration=duration, controller=ctl, progress=progress)
    allowable = model.net.allowable_tension
    n_ok = np.zeros((2, 3, rates), int)
    failed: dict[tuple[int, int, int], set[str]] = {}
    spins_ok: dict[tuple[int, int, int], list[float]] = {}
    results = []
    for (gi, ai, ri, k), member, s in zip(grid, scen, rec.summary, strict=True):
        c = success(s, scenario="", allowable=allowable)
        captured = all(c[key] for key in CAPTURE)
        code = "".join(_FAIL_CODE[key] for key in CAPTURE if not c[key])
        left = float(np.linalg.norm(s["residual_spin_rad_s"]))
        n_ok[gi, ai, ri] += captured
        failed.setdefault((gi, ai, ri), set()).update(code)
        if captured:
            spins_ok.setdefault((gi, ai, ri), []).append(left)
        results.append(
            {
                "gap_m": gaps[gi],
                "axis": axes[ai],
                "spin_rad_s": float(spins[ri]),
                **({"copy": k, "offset_m": list(member.offset)} if copies > 1 else {}),
                "captured": captured,
                "failed": code,
                **{key: bool(c[key]) for key in CAPTURE},
                "envelopment_final": s["envelopment_final"],
                "residual_spin_rad_s": left,
                "max_tension_N": s["max_tension_N"],
            }
        )
    ok = cell_captured(n_ok, copies)
    # What failed in any copy, in the table's order of letters.
    codes = np.full((2, 3, rates), "", dtype=object)
    spin_left = np.full((2, 3, rates), np.nan)  # the median over the captured copies
    for (gi, ai, ri), letters in failed.items():
        codes[gi, ai, ri] = "".join(c for c in _FAIL_CODE.values() if c in letters)
    for (gi, ai, ri), left_spins in spins_ok.items():
        spin_left[gi, ai, ri] = float(np.median(left_spins))
    head = ["gap", "axis", *(f"{w:.2f}" for w in spins)]
    head += ["captured up to [rad/s]", "fastest captured [rad/s]"]
    rows = []
    cells = []
    largest: dict[str, float | None] = {}
    fastest: dict[str, float | None] = {}
    for gi, gap in enumerate(gaps):
        for ai in range(3):
            top, fast = captured_spins(spins, ok[gi, ai])
            largest[f"{axes[ai]}@{gap}"] = top
            fastest[f"{axes[ai]}@{gap}"] = fast
            texts = [
                _robustness_cell(n_ok[gi, ai, ri], copies, spin_left[gi, ai, ri], codes[gi, ai, ri])
                for ri in range(rates)
            ]
            rows.append([f"{gap * 100:g} cm", axes[ai], *texts, _fmt(top), _fmt(fast)])
            cells += [
                {
                    "gap_m": gap,
                    "axis": axes[ai],
                    "spin_rad_s": float(spins[ri]),
                    "captured": bool(ok[gi, ai, ri]),
                    "captured_copies": int(n_ok[gi, ai, ri]),
                    "failed": codes[gi, ai, ri],
                    "residual_spin_median_rad_s": (
                        None if np.isnan(spin_left[gi, ai, ri]) else spin_left[gi, ai, ri]
                    ),
                }
                for ri in range(rates)
            ]
    table = _table(head, rows)
    footer, provenance = _provenance(gains, net_p)
    if copies > 1:
        cell_words = (
            f"Each cell is {copies} captures, the cell and copies with the debris' offset moved "
            "by 0.5 mm (a single run is one sample of a chaotic capture); it shows how many were "
            "captured and their median residual spin [rad/s], or what failed in them: N not "
            "enveloped at the end, E escaped, C actuators collided, P pierced (a point 5 mm "
            "inside the debris), B net broken. A capture ends enveloped (>= 0.7) with no escape, "
            "collision or piercing and the net intact; a cell counts as captured when more than "
            "half its copies are. "
        )
    else:
        cell_words = (
            "A cell is captured when the run ends enveloped (>= 0.7) with no escape, collision or "
            "piercing and the net intact; it shows the residual spin [rad/s], or what failed: N "
            "not enveloped at the end, E escaped, C actuators collided, P pierced (a point 5 mm "
            "inside the debris), B net broken. "
        )
    md = [
        "# netcapture robustness: SMC over spin rate, axis and gap",
        "",
        f"{len(scen)} captures of {duration:g} s (XPBD direct, dt = {DEFAULT_DT * 1e3:g} ms; "
        f"{_net_words(net)}), SMC "
        f"trajectory {gains.trajectory.value}{', gains ' + smc if smc else ''}, the paper's "
        "debris and targets. "
        + cell_words
        + "Captured up to: the largest rate up to which every rate is captured; fastest "
        "captured: the largest captured rate.",
        "",
        table,
        "",
        footer,
        "",
    ]
    (out / "robustness.md").write_text("\n".join(md))
    (out / "robustness.json").write_text(
        json.dumps(
            {
                **provenance,
                "trajectory": gains.trajectory.value,
                "copies": copies,
                "largest": largest,
                "fastest": fastest,
                **({"cells": cells} if copies > 1 else {}),
                "runs": results,
            },
            indent=2,
            default=float,
        )
    )
    written = ["robustness.md", "robustness.json"]
    if plots:
        written.append(_heatmap(out, spins, gaps, axes, n_ok, copies, codes, spin_left))
    print(table)
    print(f"robustness: wrote {', '.join(written)} to {out}")
    return 0


def cell_captured(n_ok: Any, copies: int) -> np.ndarray:
    """Whether a robustness cell counts as captured, from how many of its ``copies`` were
    (``n_ok``, any shape): when most of them were, more than half (with one copy: when it was).
    Half is not enough: a cell whose copies split evenly is a coin's toss, not a capture."""
    return np.asarray(2 * np.asarray(n_ok) > copies)


def _robustness_cell(n_ok: int, copies: int, spin: float, codes: str) -> str:
    """A robustness cell: one run's residual spin or failure letters; with copies, how many of
    them were captured and their median spin, or the letters of what failed in them."""
    if copies == 1:
        return f"{spin:.2f}" if n_ok else codes
    return f"{n_ok}/{copies} {spin:.2f}" if n_ok else f"0/{copies} {codes}"


def _heatmap(out: Path, spins, gaps, axes, n_ok, copies, codes, spin_left) -> str:  # type: ignore[no-untyped-def]
    """robustness.png: per gap, the cells over spin rate and axis. One copy: coloured by the
    residual spin of the captured cells (letters: what failed); with copies: coloured by the
    share of the copies captured, annotated with that count and their median residual spin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = cell_captured(n_ok, copies)
    fig, axs = plt.subplots(1, 2, figsize=(12, 3.6), sharey=True)
    for gi, ax in enumerate(axs):
        if copies == 1:
            im = ax.imshow(
                np.where(ok[gi], spin_left[gi], np.nan),
                cmap="viridis_r",
                vmin=0.0,
                vmax=max(0.5, float(np.nanmax(np.where(ok, spin_left, np.nan), initial=0.5))),
                aspect="auto",
            )
        else:
            im = ax.imshow(n_ok[gi] / copies, cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
        for ai in range(3):
            for ri in range(len(spins)):
                if copies == 1:
                    text = f"{spin_left[gi, ai, ri]:.2f}" if ok[gi, ai, ri] else codes[gi, ai, ri]
                    color = "k" if ok[gi, ai, ri] else "r"
                else:
                    n = n_ok[gi, ai, ri]
                    below = f"{spin_left[gi, ai, ri]:.2f}" if n else codes[gi, ai, ri]
                    text, color = f"{n}/{copies}\n{below}", "k"
                ax.text(ri, ai, text, ha="center", va="center", fontsize=7, color=color)
        ax.set_xticks(range(len(spins)), [f"{w:.1f}" for w in spins])
        ax.set_yticks(range(3), [f"about {a}" for a in axes])
        ax.set(xlabel="initial spin [rad/s]", title=f"SMC captures, gap {gaps[gi] * 100:g} cm")
    label = (
        "residual spin [rad/s] (letters: what failed)"
        if copies == 1
        else f"share of the {copies} copies captured\n(in a cell: their median residual spin "
        "[rad/s],\nor what failed)"
    )
    fig.colorbar(im, ax=axs, label=label)
    fig.savefig(out / "robustness.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return "robustness.png"
