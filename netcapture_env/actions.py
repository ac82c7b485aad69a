"""How an action of NetCapture-v0 maps to the actuators' thrust.

An action is 12 numbers, the thrust of the four actuators (row-major (4, 3), actuator order, the
net's initial frame), each mapped per axis by the env's :class:`ActionMap`:

* ``"cubic"`` (default): ``thrust = F_max (a / L)^3`` for ``a`` in ``[-L, L]``, ``L`` =
  ``action_limit`` = 10 by default, F_max = 100 N (eq. 16's limit). Full thrust stays reachable
  (at ``|a| = L``, clipped beyond), and the thrusts a capture needs are fine-grained: the SMC's
  largest, 0.62 N, is ``a`` = 1.84; 0.1 N is ``a`` = 1.0.
* ``"linear"``: ``thrust = F_max a`` for ``a`` in ``[-1, 1]`` (the env's first action map).

Why cubic and a wide box (measured, ``netcapture_env`` docstring): an untrained SB3 PPO policy
explores with actions ~ N(0, 1) per axis, clipped to the box. On ``[-1, 1]`` with the linear map
a third of them sit at +-1 = 100 N, and 16 random envs ended by ``thread_broke`` after 3.3 steps on
average (570 of 590 episodes in 120 steps). With the cubic map on ``[-10, 10]`` the same N(0, 1)
actions ask 0.39 N r.m.s. (100 sqrt(15) / 1000) and 14 of 16 episodes ran their 240 steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from physics.params import check_positive

__all__ = ["ACTION_MAPS", "DEFAULT_ACTION_LIMIT", "ActionMap"]

ACTION_MAPS = ("cubic", "linear")
DEFAULT_ACTION_LIMIT = {"cubic": 10.0, "linear": 1.0}
"""The action box's half-width per map when ``action_limit`` is not given."""


@dataclass(frozen=True)
class ActionMap:
    """Per-axis map between an action and thrust [N] (see the module docstring)."""

    kind: str = "cubic"
    """``"cubic"`` or ``"linear"``."""
    limit: float | None = None
    """Half-width L of the action box; None: ``DEFAULT_ACTION_LIMIT[kind]``."""
    max_thrust: float = 100.0
    """Engine limit per axis [N] (eq. 16): the thrust at ``|a| = L``."""

    def __post_init__(self) -> None:
        if self.kind not in ACTION_MAPS:
            raise ValueError(f"action_map: must be one of {list(ACTION_MAPS)}, got {self.kind!r}")
        if self.limit is None:
            object.__setattr__(self, "limit", DEFAULT_ACTION_LIMIT[self.kind])
        check_positive("action_limit", self.limit)
        check_positive("max_thrust", self.max_thrust)  # [N]

    @property
    def high(self) -> float:
        """Upper bound of every action entry (the box is [-high, high])."""
        assert self.limit is not None
        return float(self.limit)

    def thrust(self, action: np.ndarray) -> np.ndarray:
        """Thrust [N] of actions (any shape), clipped to the box first: |thrust| <= max_thrust."""
        s = np.clip(np.asarray(action, dtype=np.float64), -self.high, self.high) / self.high
        if self.kind == "cubic":
            s = s * s * s
        return self.max_thrust * s

    def action(self, thrust: np.ndarray) -> np.ndarray:
        """The action that asks for ``thrust`` [N] (any shape), clipped to +-max_thrust first:
        the inverse of :meth:`thrust`, float32."""
        s = np.clip(np.asarray(thrust, dtype=np.float64), -self.max_thrust, self.max_thrust)
        s = s / self.max_thrust
        if self.kind == "cubic":
            s = np.cbrt(s)
        return (self.high * s).astype(np.float32)
