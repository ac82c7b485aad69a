"""The default physics (``DEFAULT_DT``, 25 ms) reports what the 1 ms baseline reports.

Paper scenarios a (1 rad/s) and d (6.28 rad/s) with the SMC, run for 2.5 s (first contact at
about 1 s, so 1.5 s of capture) at the default step and at ``BASELINE_DT`` with the same
thread solver. Every figure that ``netcapture simulate`` reports is compared:

* within 10 % (the issue's bound): envelopment, opening area, the debris' spin rate, fuel, the
  time of first contact (relative to the time since the start);
* the events exactly: actuator collision, escape, piercing, a thread break (a peak above the
  allowable tension);
* the threads' strain below 1e-4 at both steps;
* the resolved peak forces (``physics.peaks``): the median over 50 ms windows of the largest
  estimated peak tension in each window, during contact, and of the largest contact force in
  each window with a strike (below). The estimate at each
  step is within [1 / (1 + e), 1] of the resolved peak in a cascade of light-node snaps (it
  drops the threads' rebound, e = ``thread_restitution(0.5)`` = 0.30; exact for single snaps,
  ``tests/test_physics_peaks.py``), so two steps' estimates agree within a factor 1 + e.
  The largest single window (the run's maximum, an extreme of the snaps' random arrival
  speeds) is not held to this: it is reported in the README's accuracy table;
* the contact's two kinds of windows: the share of the windows in contact with a strike
  within 10 %, and the load of the points resting on the debris (the windows without one)
  within an absolute floor of 0.01 N.

Why the contact force is compared over the windows with a strike. A window's contact force is
one of two things: a strike's pulse (a point arriving faster than
``contact.restitution_threshold``, 1 mm/s: 0.01-3 N) or, where every point rested, their load
(0.6-1.1 mN here). The estimate's bound above is the pulse's; the median over all the windows
in contact mixes the two and, where about a quarter of the windows only rest, falls among the
weakest strikes, where a small change of the share moves it a lot. That is what held paper-a
under the default SMC at x 0.68 (0.0897 N against 0.132 N): 74 % of the 1 ms windows in contact
have a strike and 69 % of the 25 ms ones, and the median over the strikes is x 0.89 (0.279
against 0.315 N). Measured on the four pairs (1 ms, then 25 ms; ``StepInfo.strike_speed``),
over the windows with a strike / over all in contact / the share with a strike:

| pair | strikes | all windows | share |
|---|---|---|---|
| paper-a, drag-only SMC | x 0.80 | x 0.93 | 0.70 / 0.69 |
| paper-d, drag-only SMC | x 0.91 | x 0.79 | 0.96 / 0.95 |
| paper-a, default SMC | x 0.89 | x 0.68 | 0.74 / 0.69 |
| paper-d, default SMC | x 0.83 | x 0.83 | 0.95 / 0.95 |

Why an ensemble for the peaks: the snaps' arrival speeds are chaotic (a change of the SMC's
actions by 1e-7 relative moved one 1 ms run's median by 40 %), so one run per step cannot test a
factor 1.3. Each scenario runs as a batch of ``MEMBERS`` captures: the scenario itself (member 0,
which the other figures use: a batch equals single runs bit for bit) and copies with the net's
offset moved by 0.5 mm, below every figure's resolution; the peaks are compared as medians over
all members' windows in contact (any step of the window touched). All four agree within the
estimate's error: paper-d's contact force did so only once a strike's pulse was shared among the
points touching before its peak rather than all the points a 25 ms step ends with
(``physics.peaks._share_at_touch``; x 0.63 before, x 0.80 after).

Which SMC: the drag-only one (``smc:bag_depth=none,despin_gain=none``, the default SMC until the
following default of ``agents.SMCGains``), on which the bounds above were derived and hold. Under
the default SMC, whose corners start the drag faster (6.5 cm/s at contact against 4) and follow the
debris (its despin twist starts 2 s after first contact, after these 2.5 s, so these runs are the
same with it or without), the other figures agree as well, and so do the peaks (slow tests):
paper-d's since ``physics.solvers.SPLIT_DEPTH`` (a step whose threads pull the net more than 2 mm
into the debris is redone in halves): the 25 ms step's medians are x 0.84 (tension) and x 0.83
(contact force) of the 1 ms step's, where the tension's was x 0.74 before; paper-a's x 1.08
(tension) and x 0.89 (contact force over the strikes; x 0.68 over all the windows in contact, which
held it as a strict xfail until the strikes were told apart, above).

What agreement between the two steps cannot show: that both are right. Paper-d's spin at 2.5 s
agrees within 10 % (5.55 against 5.75 rad/s), but both steps miss most of the despin of the first
wrap, which the reference integrator resolves and XPBD reaches only as its step falls to 0.1 ms
(``python -m train.bench_despin``: over 0.95-1.5 s a 1 ms step despins d by 0.17 of the
reference's 2.23 rad/s, a 25 ms step by 0.017).
"""

from __future__ import annotations

import numpy as np
import pytest

from agents import PolicyController, make_policy
from physics import (
    BASELINE_DT,
    DEFAULT_DT,
    build_model,
    initial_state,
    offset_copies,
    paper_scenario,
)
from physics.peaks import thread_restitution
from physics.simulate import run

DURATION = 2.5
REL = 0.10
MEMBERS = 8
OFFSET = 5e-4  # [m], the perturbation of the ensemble's members 1..7


SMC = "smc:bag_depth=none,despin_gain=none"
"""The drag-only SMC (see the module docstring for why, and for the default SMC's figures)."""


def _run(name: str, dt: float, smc: str = SMC):
    sc = paper_scenario(name)
    model = build_model(sc.debris())
    members = offset_copies(sc, MEMBERS, OFFSET)  # as `netcapture ensemble` makes them
    state = initial_state(model, members, [0] * MEMBERS)
    ctrl = PolicyController(make_policy(smc), model, np.asarray(sc.targets))
    rec = run(model, state, duration=DURATION, dt=dt, controller=ctrl, progress=False)
    return model, rec.summary[0], rec.series


# Paper-d (the 6.28 rad/s debris, the hard case) in the default run; paper-a behind ``slow``.
@pytest.fixture(scope="module", params=[pytest.param("paper-a", marks=pytest.mark.slow), "paper-d"])
def pair(request):
    model, base, base_series = _run(request.param, BASELINE_DT)
    _, default, default_series = _run(request.param, DEFAULT_DT)
    return request.param, model, (base, base_series), (default, default_series)


def _close(name: str, a: float, b: float, rel: float = REL) -> None:
    assert abs(b - a) <= rel * abs(a), f"{name}: baseline {a:.6g}, default {b:.6g}"


def test_figures_agree_within_ten_percent(pair):
    _, model, (base, _), (default, _) = pair
    _close("envelopment_final", base["envelopment_final"], default["envelopment_final"])
    _close("final_open_area_cm2", base["final_open_area_cm2"], default["final_open_area_cm2"])
    spin_a = float(np.linalg.norm(base["residual_spin_rad_s"]))
    spin_b = float(np.linalg.norm(default["residual_spin_rad_s"]))
    _close("spin", spin_a, spin_b)
    _close("fuel_Ns", base["fuel_Ns"], default["fuel_Ns"])
    _close("first_contact_s", base["first_contact_s"], default["first_contact_s"])
    assert base["enveloped_s"] is None and default["enveloped_s"] is None  # not within 2.5 s
    for event in ("actuator_collision", "escaped", "pierced", "nonfinite"):
        assert base[event] == default[event], event
    allowable = model.net.allowable_tension
    assert (base["max_tension_N"] > allowable) == (default["max_tension_N"] > allowable)
    for s in (base, default):
        assert s["max_strain"] <= 1e-4


def _peak_ratio(pair, key: str) -> tuple[float, float]:
    """Median of the 50 ms window peaks in contact, over all members: (baseline, default); for
    the contact force, over the windows in which a point struck the debris (``_struck``).

    Each run's own windows in contact: the members' trajectories diverge, so the windows in
    which a baseline member and its default twin both touch are a chance subset of either.
    A window is in contact when any of its steps touched (``contact_fraction > 0``), which means
    the same at both steps. (Until this version it was the window's last step, a 1 ms step at
    the baseline and a 25 ms one at the default: on paper-d, where the net bounces on the
    debris, that kept 52 of the baseline's 186 windows in contact and 125 of the default's 173,
    the baseline's being those of sustained contact, with larger peaks.)"""
    _, _, (_, sa), (_, sb) = pair
    if key == "max_contact_force_N":
        a, b = (float(np.median(s[key][_struck(s)])) for s in (sa, sb))
    else:
        a = float(np.median(sa[key][sa["contact_fraction"] > 0]))
        b = float(np.median(sb[key][sb["contact_fraction"] > 0]))
    assert a > 0 and b > 0, key
    return a, b


def _struck(series) -> np.ndarray:
    """The windows in contact in which a point struck the debris (approached it faster than
    ``contact.restitution_threshold``), per member and window, bool."""
    return (series["contact_fraction"] > 0) & (series["max_strike_speed_m_s"] > 0)


RESTING_FLOOR = 0.01
"""[N] The absolute floor for the load of the points resting on the debris (windows without a
strike: 0.6-1.1 mN at both steps), a figure near zero: the README's contact forces are given to
0.01 N."""


def test_strikes_and_resting_loads_agree(pair):
    """The share of the windows in contact that hold a strike agrees within 10 %, and the
    resting windows' median contact force within ``RESTING_FLOOR``."""
    _, _, (_, sa), (_, sb) = pair
    share = [float(_struck(s).sum() / (s["contact_fraction"] > 0).sum()) for s in (sa, sb)]
    _close("share of contact windows with a strike", *share)
    rest = [s["max_contact_force_N"][(s["contact_fraction"] > 0) & ~_struck(s)] for s in (sa, sb)]
    assert all(r.size for r in rest), "both steps have windows of resting contact"
    a, b = (float(np.median(r)) for r in rest)
    assert abs(b - a) <= RESTING_FLOOR, f"resting load: baseline {a:.3g} N, default {b:.3g} N"


PEAKS = ("max_tension_N", "max_contact_force_N")


@pytest.mark.parametrize("key", PEAKS)
def test_resolved_peaks_agree_within_the_estimates_error(pair, key):
    factor = 1.0 + float(thread_restitution(0.5))
    a, b = _peak_ratio(pair, key)
    agree = 1.0 / factor <= b / a <= factor
    assert agree, f"{pair[0]} {key}: baseline {a:.4g}, default {b:.4g} (x {b / a:.3g})"


@pytest.fixture(scope="module", params=["paper-a", "paper-d"])
def pair_default_smc(request):
    model, base, base_series = _run(request.param, BASELINE_DT, "smc")
    _, default, default_series = _run(request.param, DEFAULT_DT, "smc")
    return request.param, model, (base, base_series), (default, default_series)


@pytest.mark.slow
def test_figures_under_the_default_smc_agree(pair_default_smc):
    test_figures_agree_within_ten_percent(pair_default_smc)


@pytest.mark.slow
def test_strikes_under_the_default_smc_agree(pair_default_smc):
    test_strikes_and_resting_loads_agree(pair_default_smc)


@pytest.mark.slow
def test_peaks_under_the_default_smc_agree(pair_default_smc):
    factor = 1.0 + float(thread_restitution(0.5))
    ratios = [np.divide(*_peak_ratio(pair_default_smc, k)[::-1]) for k in PEAKS]
    assert all(1.0 / factor <= r <= factor for r in ratios), ratios
