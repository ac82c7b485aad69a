"""Batching is a dimension: B simulations stepped together equal B single runs, bit for bit."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from physics import (
    DEFAULT_DT,
    Integrator,
    build_model,
    initial_state,
    random_debris,
    random_scenario,
    step,
)

FIELDS = ("x", "v", "debris_pos", "debris_vel", "debris_quat", "debris_omega", "t")


def _scenarios():
    # Random captures over a library of three shapes, started 1 mm from contact and faster than
    # the paper's 4 cm/s, so that every simulation is in contact within the run.
    out = []
    for seed in (11, 12, 13):
        sc = random_scenario(seed, n_shapes=3)
        out.append(replace(sc, gap=0.001, net_velocity=(0.01, -0.02, 0.2)))
    return out


@pytest.fixture(scope="module")
def model():
    return build_model([random_debris(i) for i in range(3)])


def test_a_batch_equals_single_runs_bit_for_bit(model):
    integrator, dt, n = Integrator.XPBD, 1e-3, 150
    scenarios = _scenarios()
    ids = [sc.shape_seed for sc in scenarios]
    batch = initial_state(model, scenarios, ids)
    singles = [initial_state(model, [sc], [i]) for sc, i in zip(scenarios, ids, strict=True)]
    rng = np.random.default_rng(0)
    touched = np.zeros(3, dtype=bool)
    for _ in range(n):
        thrust = rng.uniform(-5, 5, size=(3, 4, 3))
        batch, info = step(model, batch, thrust, dt, integrator=integrator)
        touched |= np.bincount(info.contacts.env, minlength=3) > 0
        for b in range(3):
            singles[b], _ = step(model, singles[b], thrust[b : b + 1], dt, integrator=integrator)
    assert touched.all(), "every simulation must have been in contact"
    for b in range(3):
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(batch, f)[b], getattr(singles[b], f)[0], f)
    # The reference integrator from there, in contact.
    dt_ref = 0.9 * model.reference_dt_max()
    contacts = 0
    for _ in range(200):
        batch, info = step(model, batch, None, dt_ref, integrator=Integrator.REFERENCE)
        contacts += info.contacts.count
        for b in range(3):
            singles[b], _ = step(model, singles[b], None, dt_ref, integrator=Integrator.REFERENCE)
    assert contacts > 0
    for b in range(3):
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(batch, f)[b], getattr(singles[b], f)[0], f)


def test_a_batch_equals_single_runs_at_the_default_step_with_split_steps(model):
    """At ``DEFAULT_DT`` a simulation whose thread solve fails redoes its step in halves (here
    the first, under random 100 N thrusts) while the others do not: each still gets what it
    gets alone, peaks included."""
    scenarios = _scenarios()
    ids = [sc.shape_seed for sc in scenarios]
    batch = initial_state(model, scenarios, ids)
    singles = [initial_state(model, [sc], [i]) for sc, i in zip(scenarios, ids, strict=True)]
    rng = np.random.default_rng(1)
    scale = np.array([100.0, 0.5, 0.5])[:, None, None]
    split = np.zeros(3, dtype=int)
    for _ in range(6):
        thrust = scale * rng.uniform(-1, 1, size=(3, 4, 3))
        batch, info = step(model, batch, thrust, DEFAULT_DT, peak_forces=True)
        split += info.substeps > 1
        for b in range(3):
            singles[b], one = step(
                model, singles[b], thrust[b : b + 1], DEFAULT_DT, peak_forces=True
            )
            np.testing.assert_array_equal(info.tension[b], one.tension[0])
            np.testing.assert_array_equal(info.tension_peak[b], one.tension_peak[0])
            np.testing.assert_array_equal(info.contact_peak[b], one.contact_peak[0])
            np.testing.assert_array_equal(info.strike_speed[b], one.strike_speed[0])
            assert info.substeps[b] == one.substeps[0]
    assert split[0] > 0, "the violent simulation must split some steps"
    for b in range(3):
        for f in (*FIELDS, "tension"):
            np.testing.assert_array_equal(getattr(batch, f)[b], getattr(singles[b], f)[0], f)


def test_the_same_seed_gives_the_same_run():
    def run(seed):
        sc = replace(random_scenario(seed), gap=0.001, net_velocity=(0.0, 0.0, 0.2))
        model = build_model(random_debris(sc.shape_seed))
        state = initial_state(model, [sc], [0])
        for _ in range(120):
            state, _ = step(model, state, None, 1e-3)
        return state

    a, b, c = run(5), run(5), run(6)
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert not np.array_equal(a.debris_omega, c.debris_omega)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"spin": (float("nan"), 0.0, 0.0)}, "scenario.spin: must be finite"),
        ({"spin": (1.0, 2.0)}, r"scenario.spin: expected shape \(3,\), got \(2,\)"),
        ({"gap": -0.01}, "scenario.gap: must be a finite number >= 0"),
        ({"offset": (0.0, float("inf"))}, "scenario.offset: must be finite"),
        ({"net_velocity": "up"}, "scenario.net_velocity: "),
        ({"debris_velocity": (0.0, 0.0, float("nan"))}, "scenario.debris_velocity: must be finite"),
        ({"attitude": (0.0, 0.0, 0.0, 0.0)}, "scenario.attitude: must be a non-zero quaternion"),
        ({"attitude": (1.0, 0.0, 0.0)}, r"scenario.attitude: expected shape \(4,\)"),
        ({"shape_seed": -2}, "scenario.shape_seed: must be an integer >= 0"),
        ({"duration": 0.0}, "scenario.duration: must be a finite number > 0"),
        ({"targets": ((0.0, 0.0, 0.45),) * 3}, r"scenario.targets: expected shape \(4, 3\)"),
    ],
)
def test_a_scenario_names_its_bad_field(changes, message):
    """A bad initial condition is named where it is set: a NaN spin or an all-zero attitude used
    to pass into the state and come out as NaN positions."""
    with pytest.raises(ValueError, match=message):
        replace(random_scenario(11), **changes)


def test_initial_state_and_random_scenario_refuse_what_has_no_batch_or_seed(model):
    with pytest.raises(ValueError, match="scenarios: give at least one"):
        initial_state(model, [], [])
    for seed in (-1, 1.5, True):
        with pytest.raises(ValueError, match="seed: must be an integer >= 0"):
            random_scenario(seed)  # type: ignore[arg-type]
