"""The paper's scenario d with the SMC at the default physics, and the ``paper`` / ``robustness``
commands.

Issue 8's targets for a-d (``train.paper.CRITERIA``): enveloped, no escape, no actuator collision,
no piercing, net intact, residual spin <= 0.1 rad/s, max tension <= 1 N, max contact force <= 1 N
(and a's final opening area within 10 % of 839 cm^2). ``OPEN`` lists those the SMC does not reach
yet (README, "The paper's scenarios"); the test asserts that they still fail, so that reaching
one shows up here and the list gets shorter.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from physics_helpers import run_cli

from agents import PolicyController, SMCGains, SMCPolicy
from physics import build_model, initial_state, paper_scenario
from physics.simulate import run
from train.paper import CRITERIA, PAPER, captured_spins, success

OPEN = {"spin", "tension", "contact"}
"""Targets not reached in paper-d (20 s, default physics) with the default SMC: residual spin
0.18 rad/s, peak thread tension 26 N and peak contact force 7.6 N when the net winds round the
6.28 rad/s debris."""

SMC = SMCGains()
"""The default SMC, which follows a debris that gains on the corners (docs/smc.md, "Following the
debris") and twists its formation against the spin, its tilt capped and yielding to the net's
torque (docs/smc.md, "The default: the capped tilt with the yield"): it captured 32 of 32 copies
of d with the net's offset moved by 0.5 mm. The drag-only SMC that was the default before the
following captured 14 of 32, so whether its single run of d was captured depended on the CPU
(the BLAS kernels) the test ran on."""


def test_smc_captures_paper_d_at_the_default_physics() -> None:
    sc = paper_scenario("paper-d")
    model = build_model(sc.debris())
    state = initial_state(model, [sc], [0])
    ctl = PolicyController(SMCPolicy(SMC), model, np.asarray(sc.targets))
    rec = run(model, state, duration=PAPER["paper-d"]["duration_s"], controller=ctl, progress=False)
    s = rec.summary[0]
    met = success(s, scenario="paper-d", allowable=model.net.allowable_tension)
    assert set(met) == set(CRITERIA) - {"area"}
    reached = {k for k, v in met.items() if v}
    assert reached == set(met) - OPEN, f"met: {sorted(reached)}; OPEN lists {sorted(OPEN)}"
    # The capture itself: enveloped early, the mouth closed onto the targets, threads at strain.
    assert s["enveloped_s"] is not None and s["enveloped_s"] < 5.0
    assert abs(s["final_open_area_cm2"] - 798.0) < 5.0  # the targets' quadrilateral
    assert s["max_strain"] < 1e-4
    assert np.abs(rec.series["thrust_N"]).max() < 100.0


@pytest.mark.slow  # 8 captures of 20 s in one batch (about 30 s)
def test_the_smc_captures_an_ensemble_of_paper_d(tmp_path: Path) -> None:
    # Over 32 copies the default SMC captured 32; at a rate of 31 of 32, 8 copies give 7 or 8
    # captures with probability 0.976, at the drag-only SMC's 14 of 32 with 0.015.
    from train.paper import ensemble_command

    assert SMC == SMCGains()  # the default, run with no --smc
    assert ensemble_command(tmp_path, scenarios=["paper-d"], copies=8, progress=False) == 0
    data = json.loads((tmp_path / "ensemble.json").read_text())["scenarios"]["paper-d"]
    assert data["captured"] >= 7, data["failed"]


def _captured_medians(tmp_path: Path, scenario: str, smcs: list[str]) -> list[float]:
    """The median residual spin [rad/s] of an 8-copy ensemble of ``scenario`` under each SMC of
    ``smcs`` (``--smc`` strings, "" the default), each asserted captured in all 8."""
    from train.paper import ensemble_command

    medians = []
    for smc in smcs:
        out = tmp_path / (smc.replace(",", "_").replace("=", "") or "default")
        assert ensemble_command(out, scenarios=[scenario], copies=8, progress=False, smc=smc) == 0
        data = json.loads((out / "ensemble.json").read_text())["scenarios"][scenario]
        assert data["captured"] == 8, (smc, data["failed"])
        medians.append(data["spin_median_rad_s"])
    return medians


@pytest.mark.slow  # two ensembles of 8 captures of 20 s (about 50 s)
def test_the_despin_twist_lowers_the_residual_spin_of_paper_a(tmp_path: Path) -> None:
    # SMCGains.despin_gain turns the corners' formation against the debris' spin, here about the
    # bag's axis alone (the twist of the default SMC without its tilt and its yield), against the
    # SMC without the twist. On paper-a (whose spin is left about that axis) it kept every capture
    # and lowered the median residual spin from 0.337 to 0.060 rad/s over these 8 copies (x 0.18),
    # and from 0.337 to 0.081 over 32 (x 0.24), the two ranges apart (8 copies: 0.30-0.37 against
    # 0.02-0.13 rad/s). The bound x 0.6 lies midway between no effect (x 1, what the test would see
    # without the twist) and the 32-copy figure (x 0.24), so another CPU's rounding, which changes
    # the chaotic runs, may move either median by that much before it fails (docs/smc.md, "The
    # despin twist").
    default, twist = _captured_medians(
        tmp_path, "paper-a", ["despin_gain=none", "despin_axes=axial,despin_yield=none"]
    )
    assert twist <= 0.6 * default, (default, twist)


@pytest.mark.slow  # two ensembles of 8 captures of 22.5 s (about 60 s)
def test_the_capped_tilt_lowers_the_tumble_of_paper_c(tmp_path: Path) -> None:
    # c keeps a tumble across the bag's axis, which the axial twist does not reach; the twist
    # about all axes with its tilt capped at 0.35 rad (SMCGains.despin_max_tilt) reaches it
    # without swinging a corner into the debris. Over these 8 copies the median residual spin
    # went from 0.222 rad/s (axial twist) to 0.041 (x 0.18), over 32 from 0.230 to 0.051
    # (x 0.22), every copy captured. The bound x 0.6, as in the test above, lies between no
    # effect (x 1) and the 32-copy figure (README, "The paper's scenarios").
    axial, capped = _captured_medians(
        tmp_path,
        "paper-c",
        ["despin_axes=axial,despin_yield=none", "despin_yield=none"],
    )
    assert capped <= 0.6 * axial, (axial, capped)


@pytest.mark.slow  # two ensembles of 8 captures of 20 s (about 60 s)
def test_the_yield_lowers_the_spin_of_paper_a(tmp_path: Path) -> None:
    # The twist winds a's bag up, and the wound-up bag gives the spin back once the debris is
    # braked; with the formation yielding to the net's torque (SMCGains.despin_yield, 3000 in the
    # default SMC) it unwinds through the corners instead. Over these 8 copies the median residual
    # spin went from 0.134 rad/s (the capped tilt) to 0.058 (x 0.43), over 32 from 0.123 to 0.061
    # (x 0.50), every copy captured; the opposite sign (-3000) left 1.67 rad/s. The bound x 0.6, as
    # in the tests above, lies between no effect (x 1) and the measured figures.
    without, with_yield = _captured_medians(tmp_path, "paper-a", ["despin_yield=none", ""])
    assert with_yield <= 0.6 * without, (without, with_yield)


_cli = run_cli


@pytest.mark.slow  # two 20 s captures (about 15 s)
def test_paper_command_writes_the_tables_and_time_series(tmp_path: Path) -> None:
    out = tmp_path / "paper"
    r = _cli("paper", "--scenario", "paper-a", "--no-plots", "--no-progress", "--out", str(out))
    assert r.returncode == 0, r.stderr
    md = (out / "summary.md").read_text()
    assert "| paper-a | 1.0" in md and "(13.70)" in md  # ours (the paper's) first contact
    assert "earliest collision possible" in md
    data = json.loads((out / "summary.json").read_text())
    assert set(data["met"]["paper-a"]) == set(CRITERIA)
    assert data["collision_time_bound_s"]["paper-a"] > 20.0
    assert set(data["summaries"]["paper-a"]) == {"smc", "passive"}
    with np.load(out / "paper-a" / "timeseries.npz") as z:
        assert "smc/envelopment" in z.files and "passive/envelopment" in z.files
    bad = _cli("paper", "--scenario", "paper-e", "--out", str(out))
    assert bad.returncode != 0 and "paper-e" in bad.stderr
    assert data["dt_s"] == 0.025 and "dt = 25 ms" in md
    assert data["smc_gains"] == SMCGains().to_dict() and "defaults" in md


def test_paper_command_takes_a_finer_step_and_rejects_one_out_of_range(tmp_path: Path) -> None:
    from train.paper import paper_command

    for dt in (0.0, 0.05, float("nan")):
        with pytest.raises(ValueError, match=r"dt: must be in \[1e-05, 0.025\] s"):
            paper_command(tmp_path, scenarios=["paper-a"], plots=False, progress=False, dt=dt)
    with pytest.raises(ValueError, match="bag_depth: must be finite and > 0"):
        paper_command(
            tmp_path, scenarios=["paper-a"], plots=False, progress=False, smc="bag_depth=0"
        )
    assert not any(tmp_path.iterdir())  # nothing written
    bad = _cli("paper", "--dt", "1", "--out", str(tmp_path / "x"))
    assert bad.returncode != 0 and "dt: must be in" in bad.stderr


def test_paper_command_runs_a_shorter_look_and_says_so(tmp_path: Path) -> None:
    # --duration replaces the paper's run lengths for a quick look; the SMC run is the one
    # `physics.run` gives for that length, and the table says which length it ran.
    from train.paper import paper_command

    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=r"duration: must be a finite time > 0 s"):
            paper_command(
                tmp_path, scenarios=["paper-a"], plots=False, progress=False, duration=bad
            )
    assert not any(tmp_path.iterdir())  # nothing written
    out = tmp_path / "short"
    r = _cli(
        "paper", "--scenario", "paper-a", "--duration", "1.5", "--no-plots", "--no-progress",
        "--out", str(out),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "summary.json").read_text())
    assert data["duration_s"] == {"paper-a": 1.5}
    assert "runs of 1.5 s from the start of the approach" in (out / "summary.md").read_text()
    sc = paper_scenario("paper-a")
    model = build_model(sc.debris())
    ctl = PolicyController(SMCPolicy(), model, np.asarray(sc.targets))
    alone = run(model, initial_state(model, [sc], [0]), duration=1.5, controller=ctl,
                progress=False).summary[0]  # fmt: skip
    ours = data["summaries"]["paper-a"]["smc"]
    assert ours["residual_spin_rad_s"] == list(alone["residual_spin_rad_s"])
    assert ours["max_tension_N"] == alone["max_tension_N"]
    with np.load(out / "paper-a" / "timeseries.npz") as z:
        assert z["smc/t"][-1] == pytest.approx(1.5)
    bad = _cli("paper", "--duration", "0", "--out", str(tmp_path / "x"))
    assert bad.returncode != 0 and "duration" in bad.stderr and not (tmp_path / "x").exists()


def test_robustness_command_covers_axes_gaps_and_rates(tmp_path: Path) -> None:
    out = tmp_path / "rob"
    r = _cli(
        "robustness", "--rates", "2", "--duration", "1.5", "--no-plots", "--no-progress",
        "--smc", "bag_depth=0.33", "--out", str(out)
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "robustness.json").read_text())
    assert data["smc_gains"]["bag_depth"] == 0.33 and data["trajectory"] == "close_and_drag"
    runs = data["runs"]
    assert len(runs) == 2 * 3 * 2
    assert {(x["gap_m"], x["axis"], x["spin_rad_s"]) for x in runs} == {
        (g, a, w) for g in (0.04, 0.10) for a in "xyz" for w in (0.0, 4 * np.pi)
    }
    assert set(data["largest"]) == {f"{a}@{g}" for a in "xyz" for g in (0.04, 0.1)}
    assert set(data["fastest"]) == set(data["largest"])
    bad = _cli("robustness", "--rates", "1", "--out", str(out))
    assert bad.returncode == 2 and "rates" in bad.stderr


def test_robustness_copies_sample_each_cell_and_copy_0_is_the_single_run(tmp_path: Path) -> None:
    """``--copies 2``: each cell is the cell and one copy with the debris' offset moved by
    0.5 mm; a batch equals its single runs bit for bit, so copy 0 of every cell is the run of
    ``--copies 1``. The cells aggregate their copies (1.5 s: none is enveloped yet, so every
    copy fails with N and every cell reads 0/2 N)."""
    from physics import offset_copies

    common = ["--rates", "2", "--duration", "1.5", "--no-progress"]
    one, two = tmp_path / "one", tmp_path / "two"
    r = _cli("robustness", *common, "--no-plots", "--out", str(one))
    assert r.returncode == 0, r.stderr
    r = _cli("robustness", *common, "--copies", "2", "--out", str(two))
    assert r.returncode == 0, r.stderr
    single, ens = (json.loads((p / "robustness.json").read_text()) for p in (one, two))
    assert single["copies"] == 1 and "cells" not in single and "copy" not in single["runs"][0]
    assert ens["copies"] == 2 and len(ens["runs"]) == 2 * len(single["runs"]) == 24
    base = paper_scenario("paper-a")
    for k, run_ in enumerate(ens["runs"]):
        assert run_["copy"] == k % 2
        assert run_["offset_m"] == list(offset_copies(base, 2)[k % 2].offset)
        if k % 2 == 0:
            assert {**run_, "copy": None, "offset_m": None} == {
                **single["runs"][k // 2], "copy": None, "offset_m": None
            }  # fmt: skip
    assert len(ens["cells"]) == 12
    for cell in ens["cells"]:
        assert cell["captured_copies"] == 0 and cell["failed"] == "N" and not cell["captured"]
        assert cell["residual_spin_median_rad_s"] is None
    md = (two / "robustness.md").read_text()
    assert "| 4 cm | x | 0/2 N | 0/2 N | - | - |" in md and "Each cell is 2 captures" in md
    assert (two / "robustness.png").stat().st_size > 0
    bad = _cli("robustness", "--copies", "0", "--out", str(tmp_path / "bad"))
    assert bad.returncode == 2 and "copies: must be an integer >= 1, got 0" in bad.stderr


def test_a_robustness_cell_reads_its_copies() -> None:
    from train.paper import _robustness_cell, cell_captured

    assert cell_captured(np.arange(5), 4).tolist() == [False, False, False, True, True]
    assert cell_captured(np.arange(2), 1).tolist() == [False, True]
    assert cell_captured(np.arange(4), 3).tolist() == [False, False, True, True]

    assert _robustness_cell(1, 1, 0.1234, "") == "0.12"
    assert _robustness_cell(0, 1, float("nan"), "NE") == "NE"
    assert _robustness_cell(3, 4, 0.0567, "E") == "3/4 0.06"  # the median of the captured
    assert _robustness_cell(0, 4, float("nan"), "NEP") == "0/4 NEP"


def test_captured_spins_reads_up_to_and_fastest() -> None:
    spins = np.array([0.0, 2.0, 4.0, 6.0])
    assert captured_spins(spins, np.array([True, False, True, False])) == (0.0, 4.0)
    assert captured_spins(spins, np.array([True, True, False, False])) == (2.0, 2.0)
    assert captured_spins(spins, np.array([False, True, True, True])) == (None, 6.0)
    assert captured_spins(spins, np.zeros(4, bool)) == (None, None)


def test_the_papers_figures_agree_between_the_scenarios_and_the_tables() -> None:
    # One set of the paper's figures: the scenarios (``netcapture simulate``'s summary), the
    # ``paper`` table and the demo's table (which reads PAPER) must not disagree.
    for name, ours in PAPER.items():
        for key, value in paper_scenario(name).paper.items():
            assert ours[key] == value, (name, key)
    assert PAPER["paper-a"]["enveloped_s"] == 17.2  # "fully enveloped ... at 17.2 s", sec. 4.3


def test_ensemble_members_are_the_scenario_and_its_offset_copies(tmp_path: Path) -> None:
    # Member 0 is the scenario's own run, bit for bit (a batch equals its single runs); the
    # others start with the debris 0.5 mm away from it.
    from physics import offset_copies
    from train.paper import ensemble_command

    assert ensemble_command(
        tmp_path, scenarios=["paper-a"], copies=3, progress=False, duration=1.5
    ) == 0  # fmt: skip
    report = json.loads((tmp_path / "ensemble.json").read_text())
    # The gains it ran, resolved (the defaults here), as paper's and robustness' reports have.
    assert report["smc_gains"] == dataclasses.asdict(SMCGains()) | {"trajectory": "close_and_drag"}
    data = report["scenarios"]["paper-a"]
    members = data["members"]
    assert len(members) == 3 and data["copies"] == 3 and data["duration_s"] == 1.5
    sc = paper_scenario("paper-a")
    model = build_model(sc.debris())
    ctl = PolicyController(SMCPolicy(), model, np.asarray(sc.targets))
    alone = run(model, initial_state(model, [sc], [0]), duration=1.5, controller=ctl,
                progress=False).summary[0]  # fmt: skip
    assert members[0]["offset_m"] == list(sc.offset)
    assert members[0]["residual_spin_rad_s"] == float(np.linalg.norm(alone["residual_spin_rad_s"]))
    assert members[0]["max_tension_N"] == alone["max_tension_N"]
    # Each member's spin vector, and the split of the scenario's spins about the bag's axis (z).
    assert members[0]["residual_omega_rad_s"] == list(alone["residual_spin_rad_s"])
    omega = np.array([m["residual_omega_rad_s"] for m in members])
    assert [m["residual_spin_rad_s"] for m in members] == [float(np.linalg.norm(o)) for o in omega]
    assert data["spin_axial_median_rad_s"] == np.median(np.abs(omega[:, 2]))
    assert data["spin_transverse_median_rad_s"] == np.median(np.hypot(omega[:, 0], omega[:, 1]))
    assert data["spin_transverse_median_rad_s"] > 0 < data["spin_axial_median_rad_s"]
    for m, copy in zip(members[1:], offset_copies(sc, 3)[1:], strict=True):
        assert m["offset_m"] == list(copy.offset)
        assert np.hypot(*(np.subtract(copy.offset, sc.offset))) == pytest.approx(5e-4, rel=1e-12)
    assert len({tuple(m["offset_m"]) for m in members}) == 3
    # Each member names the capture criteria it failed, in the robustness table's letters, and
    # the scenario counts them: member 0's are those of the single run's summary.
    from train.paper import _FAIL_CODE, CAPTURE, success

    ok = success(alone, scenario="paper-a", allowable=model.net.allowable_tension)
    assert members[0]["failed"] == "".join(_FAIL_CODE[k] for k in CAPTURE if not ok[k])
    assert data["captured"] == sum(m["failed"] == "" for m in members)
    for code in _FAIL_CODE.values():
        assert data["failed"].get(code, 0) == sum(code in m["failed"] for m in members)
    assert "| paper-a | " in (tmp_path / "ensemble.md").read_text()
    assert (tmp_path / "ensemble.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="copies: must be an integer >= 1"):
        ensemble_command(tmp_path, scenarios=["paper-a"], copies=0, progress=False)
    with pytest.raises(ValueError, match="members: must be an integer >= 1"):
        offset_copies(sc, 0)
    bad = _cli("ensemble", "--copies", "2", "--scenario", "paper-e", "--out", str(tmp_path))
    assert bad.returncode == 2 and "scenario" in bad.stderr


def test_the_net_option_changes_the_threads_and_names_what_it_rejects(tmp_path: Path) -> None:
    from physics import NetParams
    from train.paper import ensemble_command, net_params, paper_command, robustness_command

    assert net_params("") == NetParams()
    assert net_params(" youngs_modulus=3.6e9, damping_ratio=0.5 ") == NetParams(
        youngs_modulus=3.6e9
    )
    for spec, match in (
        ("side=1", "net: side is the paper's net geometry"),
        ("rest_length=0.02", "net: rest_length is the paper's net geometry"),
        ("foo=1", "'foo=1' is not KEY=VALUE with KEY one of"),
        ("youngs=3.6e9", r"\(did you mean 'youngs_modulus'\?\)"),
        ("youngs_modulus", "is not KEY=VALUE"),
        ("youngs_modulus=abc", "net.youngs_modulus: must be a number, got 'abc'"),
        ("youngs_modulus=0", "net.youngs_modulus: must be a finite number > 0"),
        ("damping_ratio=nan", r"net.damping_ratio: must be in \[0.0, 10.0\]"),
        ("youngs_modulus=3.6e9,youngs_modulus=1e9", "net: youngs_modulus is given twice"),
    ):
        with pytest.raises(ValueError, match=match):
            net_params(spec)
    # Checked before anything runs or is written.
    common = {"plots": False, "progress": False, "net": "side=1"}
    with pytest.raises(ValueError, match="net: side"):
        paper_command(tmp_path / "p", scenarios=["paper-a"], **common)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="net: side"):
        ensemble_command(tmp_path / "e", scenarios=["paper-a"], **common)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="net: side"):
        robustness_command(tmp_path / "r", rates=2, max_spin=1.0, duration=1.0, **common)  # type: ignore[arg-type]
    assert not any(tmp_path.iterdir())
    bad = _cli("ensemble", "--net", "youngs_modulus=-1", "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "net.youngs_modulus: must be a finite number > 0" in bad.stderr
    # The net reaches the model and the report: paper-a's first contact, at 3.6 GPa and at the
    # default 180 GPa.
    peak = {}
    for spec in ("", "youngs_modulus=3.6e9"):
        out = tmp_path / (spec or "default")
        assert ensemble_command(
            out, scenarios=["paper-a"], copies=1, progress=False, duration=1.5, plots=False,
            net=spec,
        ) == 0  # fmt: skip
        report = json.loads((out / "ensemble.json").read_text())
        assert report["net"] == dataclasses.asdict(net_params(spec))
        assert (f"net {spec}" if spec else "the default net") in (out / "ensemble.md").read_text()
        peak[spec] = report["scenarios"]["paper-a"]["max_tension_median_N"]
    # A thread snapping taut at v peaks at G(zeta_e) sqrt(k m_e) v, with zeta_e = zeta
    # sqrt(rho A l0 / m_e) independent of k (``physics.peaks``): the first contact's peak scales
    # as sqrt(E) where the nodes arrive at the same speed, as they do here (the net flies slack
    # until it meets the debris). 1 % is left for the rest, as in ``tests/test_physics_peaks.py``.
    assert peak["youngs_modulus=3.6e9"] / peak[""] == pytest.approx((3.6 / 180) ** 0.5, rel=0.01)
