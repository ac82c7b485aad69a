"""Small builders shared by the tests: physics states and models, and the CLI in a subprocess."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from physics import NetParams, State, box_debris, build_model
from physics.model import Model

ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """``python -m train.cli ARGS`` from the repository root, as a user runs ``netcapture``."""
    return subprocess.run(
        [sys.executable, "-m", "train.cli", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


FAR = np.array([10.0, 10.0, 10.0])  # a debris position that no node can reach [m]


def state_for(
    model: Model,
    x: np.ndarray,
    v: np.ndarray | None = None,
    *,
    debris_pos: np.ndarray = FAR,
    debris_vel: np.ndarray | None = None,
    debris_omega: np.ndarray | None = None,
    quat: np.ndarray | None = None,
) -> State:
    """A batch-of-one state with the given node positions [m] (N, 3) and velocities."""
    nn = model.num_nodes
    x = np.asarray(x, float).reshape(1, nn, 3)
    v = np.zeros_like(x) if v is None else np.asarray(v, float).reshape(1, nn, 3)
    return State(
        x=x.copy(),
        v=v.copy(),
        debris_pos=np.asarray(debris_pos, float).reshape(1, 3).copy(),
        debris_vel=np.zeros((1, 3)) if debris_vel is None else np.reshape(debris_vel, (1, 3)),
        debris_quat=np.array([[1.0, 0, 0, 0]]) if quat is None else np.reshape(quat, (1, 4)),
        debris_omega=np.zeros((1, 3)) if debris_omega is None else np.reshape(debris_omega, (1, 3)),
        shape_id=np.zeros(1, dtype=np.intp),
        t=np.zeros(1),
    )


def four_node_model(*, node_mass: float, damping_ratio: float = 0.5, debris=None, **contact):
    """A 2 x 2 net (four corner nodes of ``node_mass``) and a heavy box debris by default."""
    from physics import ContactParams

    net = NetParams(side=0.04, actuator_mass=node_mass, damping_ratio=damping_ratio)
    shape = debris if debris is not None else box_debris((0.2, 0.2, 0.2), mass=100.0)
    return build_model(shape, net=net, contact=ContactParams(**contact))


def net_energy(model: Model, state: State) -> float:
    """Kinetic energy of the nodes plus elastic energy of the taut threads [J]."""
    from physics import metrics

    ke = 0.5 * np.sum(model.mass[None, :, None] * state.v**2)
    stretch = np.maximum(metrics.thread_lengths(model, state.x) - model.rest_length, 0.0)
    return float(ke + 0.5 * model.stiffness * np.sum(stretch**2))
