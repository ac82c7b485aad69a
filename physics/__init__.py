"""netcapture physics core: a vectorised numpy model of a thruster-driven flexible net capturing a
tumbling rigid debris (Ru et al., Aerospace 2022). Batch first, no Gymnasium here.

    model = build_model(random_debris(0))
    state = initial_state(model, [paper_scenario("paper-a")], [0])
    state, info = step(model, state, thrust, 1e-3, integrator=Integrator.XPBD)
"""

from physics.contact import Contacts, detect
from physics.debris import (
    DebrisLibrary,
    DebrisShape,
    SDFGrid,
    box_debris,
    debris_from_mesh,
    random_debris,
)
from physics.model import Model, State, build_model
from physics.params import ContactParams, HookParams, NetParams
from physics.scenarios import (
    PAPER_SCENARIOS,
    PAPER_TARGETS,
    Scenario,
    initial_state,
    offset_copies,
    paper_scenario,
    random_scenario,
)
from physics.solvers import (
    BASELINE_DT,
    CONTACT_ITERATIONS,
    DEFAULT_DT,
    Integrator,
    StepInfo,
    ThreadSolver,
    UntestedStepWarning,
    clip_thrust,
    step,
    untested_step,
)

__all__ = [
    "BASELINE_DT",
    "CONTACT_ITERATIONS",
    "DEFAULT_DT",
    "PAPER_SCENARIOS",
    "PAPER_TARGETS",
    "ContactParams",
    "Contacts",
    "DebrisLibrary",
    "DebrisShape",
    "HookParams",
    "Integrator",
    "Model",
    "NetParams",
    "SDFGrid",
    "Scenario",
    "State",
    "StepInfo",
    "ThreadSolver",
    "UntestedStepWarning",
    "box_debris",
    "build_model",
    "clip_thrust",
    "debris_from_mesh",
    "detect",
    "initial_state",
    "offset_copies",
    "paper_scenario",
    "random_debris",
    "random_scenario",
    "step",
    "untested_step",
]
