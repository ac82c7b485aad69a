"""The fast integrator against the reference on a 0.5 s contact benchmark.

Benchmark: a 6 x 6 net (20 cm, the paper's threads and 10 kg corners) approaching the default
debris (spinning at 1 rad/s) at 4 cm/s from a 1 mm gap: the net strikes the debris at once, the
debris rebounds (restitution 0.5) and both fly on for the rest of the 0.5 s. The soft-sphere
design speed v_max (eq. 5: the largest impact speed) is 0.1 m/s here, as the relative speeds stay
below 0.06 m/s; the paper's 0.5 m/s would make the contact five times stiffer than this impact
needs and the reference's own contact error (below) five times larger. The reference runs
explicit symplectic Euler at 95 % of its stability limit (about 2e-6 s, 250 000 steps); XPBD runs
at 25 ms (the default), 10, 5, 1 and 0.5 ms, steps that divide the 0.5 s exactly so that every run
ends when the reference does (8 ms, used before, ended 4 ms early and showed that mismatch, 4 ms
at the 4 cm/s drift = 1.6e-4 m, as an integration error).

Tolerance, derived before running, from two parts:
* XPBD is first order in dt: a contact event is resolved within one step, and a body whose
  velocity changes by dv over it is displaced by at most dv * dt at its start and at its end.
  The largest change is a rebound from the approach speed, dv = (1 + e) v = 0.06 m/s, so the
  heavy bodies (actuators, debris) and the net's centroid agree within 2 (1 + e) v dt.
* The reference is not exact either: its penalty contact (omega_c = v_max / (0.01 kappa) =
  1e4 rad/s here) is resolved in steps of 2e-6 s, and each end of a contact misses the exact
  rebound by up to one step, which is worth (1 + 2 zeta) omega_c dt_ref of the restitution
  (``test_physics_contact``); over the time T after the rebound that velocity error becomes a
  position error of that times v T.
The sum is the tolerance. The light nodes (0.3 g) of slack parts of the net flutter between taut
and slack and are compared through the centroid.

What it does not show: the order. Measured (ending together), the actuators differ from the
reference by 1.3-2.8e-5 m and the debris by 1.7-4.4e-5 m at every step from 25 ms to 0.5 ms:
the floor of the two contact models' difference (a rebound that differs by 0.2 %, from how the
penalty forces and the restitution pass share an impact among a node's contact points) is above
XPBD's own first-order error here, so the error does not shrink with the step; it is bounded.

Slow set only (``./scripts/test -m slow``): the reference run is 250 000 steps, about 2 min on a
desktop core. It has no short form in the default set because a shorter window cannot fail: over
the first 50 ms the debris holds the net's centroid back by 3.4e-5 m, below the tolerance at the
finest step (1.1e-4 m at 0.5 ms), and the reference's step is fixed by its stability limit. The
contact laws themselves are checked on both integrators in the default set
(``test_physics_contact``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from physics import (
    ContactParams,
    Integrator,
    NetParams,
    build_model,
    initial_state,
    paper_scenario,
    random_debris,
    step,
)

DURATION = 0.5
APPROACH = 0.04  # [m/s]


def _setup():
    scenario = replace(paper_scenario("paper-a"), gap=0.001)
    model = build_model(
        random_debris(0), net=NetParams(side=0.20), contact=ContactParams(v_max=0.1)
    )
    return model, initial_state(model, [scenario], [0])


def _run(model, state, integrator, dt):
    contacts = 0
    for _ in range(round(DURATION / dt)):
        state, info = step(model, state, None, dt, integrator=integrator)
        contacts += info.contacts.count > 0
    return state, contacts


@pytest.fixture(scope="module")
def reference():
    model, state = _setup()
    dt = 0.95 * model.reference_dt_max()
    out, contacts = _run(model, state, Integrator.REFERENCE, dt)
    assert contacts > 0, "the benchmark must make contact"
    return out, dt


def _errors(model, s, ref):
    act = model.actuators
    return {
        "actuators": float(np.linalg.norm(s.x[0, act] - ref.x[0, act], axis=1).max()),
        "debris": float(np.linalg.norm(s.debris_pos[0] - ref.debris_pos[0])),
        "centroid": float(np.linalg.norm(s.x[0].mean(axis=0) - ref.x[0].mean(axis=0))),
    }


@pytest.mark.slow
def test_xpbd_converges_to_the_reference_as_its_step_shrinks(reference):
    ref, dt_ref = reference
    model, state = _setup()
    e = model.contact.restitution
    ref_err = (1 + 2 * model.zeta_contact) * model.omega_contact * dt_ref * APPROACH * DURATION
    errors = {}
    steps = (25e-3, 1e-2, 5e-3, 1e-3, 5e-4)
    for dt in steps:
        assert abs(round(DURATION / dt) * dt - DURATION) < 1e-12, "runs must end together"
        out, _ = _run(model, state, Integrator.XPBD, dt)
        errors[dt] = _errors(model, out, ref)
        tol = 2 * (1 + e) * APPROACH * dt + ref_err
        for key, err in errors[dt].items():
            assert err < tol, f"{key} differs by {err:.2e} m at dt = {dt:g} s (tolerance {tol:.2e})"
    # No step may do worse than the finest by more than the first-order term it adds: the error
    # is bounded at the floor, not growing with dt beyond what XPBD's order allows.
    fine = errors[steps[-1]]
    for dt in steps[:-1]:
        for key, err in errors[dt].items():
            allowed = fine[key] + 2 * (1 + e) * APPROACH * dt
            assert err < allowed, f"{key}: {err:.2e} m at dt = {dt:g} s, finest {fine[key]:.2e}"
