"""Hand-written policies for NetCapture-v0: the paper's sliding-mode controller and two baselines.

Every policy maps observations to actions with one interface::

    action = policy.act(obs)   # obs (120,) -> (12,), or obs (B, 120) -> (B, 12); float32
    policy.reset(mask=None)    # forget per-env state (all envs, or those where mask is True)
    policy.predict(obs, episode_start=dones)  # stable-baselines3's form: (action, None)

An action is what NetCapture-v0 takes: the thrust of the four actuators, (4, 3) row-major in
actuator order, in the net's initial frame, through the env's action map
(``netcapture_env.ActionMap``: by default thrust = 100 N (a / 10)^3 on [-10, 10]). Each policy
holds the map it acts for (``action_map``, the env's default unless given; pass the env's
``config.actions`` for another) and ``policy.action_map.thrust(action)`` gives its thrust [N].
Policies read only the observation (layout ``netcapture_env.OBS_SLICES``), so they work the same
on the Gymnasium env, its batched vector env and the ``netcapture simulate`` loop
(``agents.observation``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from enum import Enum
from typing import Any

import numpy as np

from agents.observation import obs_slices

__all__ = ["PassivePolicy", "Policy", "RandomPolicy", "SMCGains", "SMCPolicy", "SMCTrajectory"]

ACTION_DIM = 12


def _as_batch(obs: np.ndarray, dim: int | None = None) -> tuple[np.ndarray, bool]:
    """``obs`` as a (B, D) float array and whether it was one observation; with ``dim``, D must
    be it (the policy reads the env's flat layout)."""
    if isinstance(obs, dict):
        raise ValueError(
            "obs: expected the env's flat observation array (obs_mode='flat'), got a dict"
        )
    o = np.asarray(obs, dtype=np.float64)
    if o.ndim not in (1, 2) or (dim is not None and o.shape[-1] != dim):
        d = "D" if dim is None else str(dim)
        raise ValueError(f"obs: expected shape ({d},) or (B, {d}), got {o.shape}")
    return (o[None], True) if o.ndim == 1 else (o, False)


def _action_map(action_map: Any) -> Any:
    """The given ``netcapture_env.ActionMap``, or the env's default one (imported here so that
    ``agents`` imports without the env)."""
    if action_map is not None:
        # Duck-typed, so that a map of the user's own passes; a string or a config used to pass
        # here and fail at the first act.
        if not all(hasattr(action_map, name) for name in ("thrust", "action", "high")):
            raise ValueError(
                "action_map: must be a netcapture_env.ActionMap (e.g. the env's config.actions) "
                f"or None, got {action_map!r}"
            )
        return action_map
    from netcapture_env.actions import ActionMap

    return ActionMap()


class Policy:
    """Base class: ``act(obs) -> action`` for one observation or a batch; ``reset(mask)``;
    ``action_map``, the env's map from action to thrust that the actions are for."""

    action_map: Any = None

    def act(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the per-env state of the envs where ``mask`` is True (all when None)."""

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.act(obs)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """stable-baselines3's policy interface, so that its tools take a scripted policy as
        they take a trained model (``evaluate_policy(SMCPolicy(), SB3NetCaptureVecEnv(...))``):
        ``(actions, None)``. The envs where ``episode_start`` is True (shape (B,), SB3's
        ``dones`` of the step before) are reset first, as an SB3 VecEnv resets them itself (the
        SMC would also notice the new episode from its clock going back; a subclass's own
        per-env state need not). ``state`` must be None (no recurrent state) and
        ``deterministic`` changes nothing (only ``RandomPolicy`` draws, from its own seed)."""
        if state is not None:
            raise ValueError(f"state: must be None (no recurrent state), got {type(state)}")
        o, single = _as_batch(observation)
        if episode_start is not None:
            start = np.asarray(episode_start)
            if start.shape not in ((o.shape[0],), ()) or start.dtype.kind not in "biuf":
                raise ValueError(
                    f"episode_start: expected a ({o.shape[0]},) bool array, got {start!r}"
                )
            start = np.broadcast_to(start.astype(bool), (o.shape[0],))
            if start.all():
                self.reset()
            elif start.any():
                self.reset(start)
        a = self.act(o)
        return (a[0] if single else a), None


class PassivePolicy(Policy):
    """Zero thrust: the net flies on passively (the paper's "without control" runs)."""

    def __init__(self, action_map: Any = None) -> None:
        self.action_map = _action_map(action_map)

    def act(self, obs: np.ndarray) -> np.ndarray:
        o, single = _as_batch(obs)
        a = np.zeros((o.shape[0], ACTION_DIM), dtype=np.float32)
        return a[0] if single else a


class RandomPolicy(Policy):
    """Random actions, reproducible from ``seed``: uniform over the action map's box ([-10, 10]^12
    by default: thrusts of up to 100 N), or with ``sigma`` normal with that standard deviation
    [action units] about zero, clipped to the box.

    Why the normal form: it is what an untrained SB3 policy sends. PPO's Gaussian policy starts
    at a standard deviation of exp(log_std_init) = 1 action unit (SB3's default), about zero, and
    SB3 clips its actions to the box; on the default cubic map 1 unit is 0.1 N and 3 units
    2.7 N. ``make_policy("random:sigma=1")`` builds it."""

    def __init__(
        self, seed: int | None = 0, action_map: Any = None, *, sigma: float | None = None
    ) -> None:
        from physics.params import check_positive  # here: agents imports without the physics

        self.action_map = _action_map(action_map)
        if sigma is not None:
            check_positive("sigma", sigma)
        self.sigma = None if sigma is None else float(sigma)
        self.seed(seed)

    def seed(self, seed: int | None) -> None:
        """Restart the actions from ``seed`` (an integer >= 0; None: fresh entropy)."""
        from physics.params import check_seed  # here: agents imports without the physics

        check_seed("seed", seed, optional=True)
        self._seed = seed
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray) -> np.ndarray:
        o, single = _as_batch(obs)
        h = self.action_map.high
        size = (o.shape[0], ACTION_DIM)
        if self.sigma is None:
            a = self.rng.uniform(-h, h, size=size).astype(np.float32)
        else:
            a = np.clip(self.rng.normal(0.0, self.sigma, size=size), -h, h).astype(np.float32)
        return a[0] if single else a


class SMCTrajectory(str, Enum):
    """Desired trajectory of the actuators once control starts (first contact)."""

    CLOSE_AND_DRAG = "close_and_drag"
    """Close, then drag (the default): each actuator's (x, y) moves on a straight line to its
    target's (x, y) over ``close_time`` with a minimum-jerk profile, while z keeps moving along
    the approach direction (+z) at ``drag_speed``; the target's z is a waypoint passed on the way
    (10.25 s after first contact in paper-a), and the drag goes on at ``drag_speed``."""
    LINE = "line"
    """A straight line from the actuator's position at first contact to its target at ``v_traj``
    (or over ``traj_duration``), decelerating at ``decel``, then hold the target."""


class DespinAxes(str, Enum):
    """About which axes the despin twist (``SMCGains.despin_gain``) turns the corners."""

    AXIAL = "axial"
    """About the bag's axis (world z, the approach direction) only: the formation stays level.
    The default: it brakes the spin about the axis that a-d keep (paper-d's 6.28 rad/s)."""
    ALL = "all"
    """About all three: the formation also tilts against a tumble about x and y (b and c), and
    may then swing a corner into the debris (contact peaks above 1 kN, up to 54 kN, in 7 of
    the 68 episodes of ``netcapture evaluate --episodes 64 --seed 2000``, measured), unless
    ``SMCGains.despin_max_tilt`` caps the tilt (0.35 rad: 11.0 N at most there)."""


@dataclass(frozen=True)
class SMCGains:
    """Gains of the sliding-mode controller (the paper gives none; these are our choices).

    Per actuator and axis, with e = x - x_d(t) and e' = v - v_d(t) (m/s):

        s   = alpha e + e'                                          (eq. 12)
        F/m = -rho1 |s|^lam sgn(s) - rho2 s - alpha e' - xi e' - W + a_d   (eqs. 13-15)

    so that s' = -rho1 |s|^lam sgn(s) - rho2 s - xi e' (the fast power reaching law, eq. 14),
    then |F| <= max_thrust per axis (eq. 16). W, the other forces per unit mass, is the measured
    thread force on the actuator divided by its mass (obs "tether_force" / m), so the controller
    cancels the net's pull: -W m = -tether_force.

    Why these defaults. The actuator is a 10 kg double integrator; the net pulls on it with well
    under 1 N. Without the power term the loop is linear with poles at -alpha and -rho2, so
    alpha = rho2 = 1 rad/s gives a critically damped response with a time constant of 1 s: an
    error decays in ~4-5 s, inside the paper's 6.3 s from first contact to envelopment, and
    control ticks every 0.05 s are 20x faster than the loop (omega dt = 0.05, far from the
    zero-order-hold limit). Force scale: F = m (alpha rho2 e + (alpha + rho2) e'), so even a 0.4 m
    step (the whole way to a target) would ask 4 N, and tracking errors of a few mm on a 4 cm/s
    straight line ask ~0.1-0.5 N: far below the 100 N limit, as the paper reports. Slow, smooth
    actuators mean small accelerations of the 0.4 kg net + debris, hence low thread tension.
    The power term (lam = 0.5, rho1 = 0.05 (m/s)^0.5 / s) takes over for |s| below
    (rho1 / rho2)^(1 / (1 - lam)) = 2.5 mm/s and brings s to zero in finite time; its
    discrete-time chattering band at 0.05 s ticks, (rho1 dt / 2)^(1 / (1 - lam)), is 2e-6 m/s.
    xi is the paper's extra damping on the actuator velocity (eq. 15); here it acts on e', which
    is the paper's R' once the target is held; 0 by default (the linear part is already damped).

    Desired trajectory (``trajectory``, see ``SMCTrajectory``). The paper drives each actuator on
    "a straight line towards its target" and then drags the debris away ("after 17 s the debris
    moves at about 3 cm/s, similar to the velocity of the actuator"; its Fig. 8 has the actuator's
    x and y velocities, not z, going to zero). Two readings are implemented:

    * ``LINE``: the line to the target at ``v_traj`` (4 cm/s), decelerating at ``decel``, then
      hold. Measured (``netcapture paper``'s runs, 20 s, default physics): the held corners stop
      the bag while the debris keeps the momentum it took from the net, so it drifts to the mouth:
      final envelopment 0.77 / 0.36 / 0.73 in a / b / c, and in d the debris, thrown out of the
      wide-open bag when the net winds round it (at 4 s, area still 2700 cm^2), escapes.
    * ``CLOSE_AND_DRAG`` (default; in what follows, up to the paragraph on following with a
      floor, "the default" is the drag-only SMC, ``bag_depth=None, despin_gain=None``, the
      default of the time, and from there up to the last paragraph it is the SMC that follows
      without the twist, ``despin_gain=None``): the corners
      close in (x, y) to the targets over
      ``close_time`` while z keeps the approach speed as the drag speed, so the bag's bottom keeps
      pushing the debris and the mouth is small (1500 cm^2 at 4 s, 798 cm^2 from 5 s) before the
      debris, despun by the wrap, is thrown. A first sweep, on single runs of paper a-d (20 s,
      25 ms steps, close_time in {4, 6, 8, 10.25} s, drag_speed in {0.03, 0.04, 0.05} m/s): a drag
      slower than the approach (0.03) lets the bag's bottom fall back from the debris in b (final
      envelopment 0 at all four close times). Single runs are chaotic, though, so the choice
      was checked on ensembles of 8 per scenario (the scenario and 7 copies with the net's offset
      moved by 0.5 mm: ``netcapture ensemble``), counting captures at the end
      of the paper's run length (enveloped, no escape, collision or piercing, net intact), with
      the contact passes of ``physics.solvers.CONTACT_ITERATIONS``:

      ==================  ===  ===  ===  ===
      close, drag          a    b    c    d
      ==================  ===  ===  ===  ===
      4 s, 0.04 m/s        8    8    8    6
      4 s, 0.05 m/s        8    8    8    3
      ==================  ===  ===  ===  ===

      d's rate is a coin toss that moves with every detail: with the position passes alone (no
      velocity passes yet) the same two settings gave 1 and 7 of 8, and 4 s at 0.045, 0.055 and
      0.06 m/s, 3 s and 5 s at 0.05 m/s gave 2, 2, 0, 2 and 3. So the drag stays at the approach
      speed, which keeps the desired velocity continuous at the start of control, rather than at
      whichever speed won the last sweep. No setting brought the residual spin to the paper's
      ~0.1 rad/s in all four scenarios (medians over the ensembles at the default: 0.36 / 0.18 /
      0.34 / 0.59 rad/s in a / b / c / d): see the README.

      Fuel is the price of the close: the SMC spends 12.1 N s (per-axis |thrust|, summed) in
      paper-a, 12.0 of it in the 4 s close (four 10 kg actuators, 0.2-0.3 m each on a
      minimum-jerk profile: about 2 m v_peak per axis and actuator, v_peak = 1.875 d / T), and
      0.01 N s/s while it drags. A slower close spends less: on the 64 random episodes of
      ``netcapture evaluate --seed 2000`` the close over 4 / 6 / 8 s captured 36 / 36 / 37 with
      12.1 / 8.0 / 6.0 N s, but the 8 s close held paper-d in 4 of 8 copies (6 of 8 at 4 s) and
      left paper-a's spin where it was (median 0.37 against 0.36 rad/s), so 4 s stays.

      The drag speed is a trade between the paper's d and everything else. On the random suites
      of ``netcapture evaluate`` (``smc:drag_speed=V`` evaluates another speed) a faster drag
      captures more and leaves less spin: 0.04 / 0.06 m/s captured 36 / 48 of the 64 episodes of
      ``--seed 2000`` (0.05: 42), 8 / 12 of the 16 of ``--seed 0`` and 6 / 12 of ``--seed 1000``,
      with the mean residual spin 1.48 / 1.15, 1.43 / 1.03 and 1.84 / 1.22 rad/s, for 13.1
      against 12.1 N s and harder snaps (mean peak tension 46 against 27 N on ``--seed 2000``,
      where one thread broke at 0.06 m/s). On the paper's scenarios (ensembles of 8, 20 s)
      0.06 m/s held a, b and c in 8 of 8 each, as 0.04 does (median spin 0.47 / 0.13 / 0.095
      against 0.36 / 0.18 / 0.34 rad/s), but paper-d in 3 of 8 against 6 of 8, the scenario
      itself not among them, with its median peak tension at 34 against 23 N; over the evaluate
      suite's 12 s episodes the four scenarios kept more spin (mean 0.76 against 0.43 rad/s).
      The default stays at the approach speed for the paper's d; for random debris
      ``SMCGains(bag_depth=None, drag_speed=0.06)`` is the stronger baseline.

      ``bag_depth`` (opt-in) limits how far the corners lead the debris along +z. Without it a
      debris that the wrap has left nearly at rest (paper-a: 0.2-1.4 cm/s along z from 3 to
      12 s) lets the 4 cm/s drag deepen the bag until it snaps taut on it (at 15 s), and the
      yank spins it up again (0.29 rad/s at 12 s, 0.46 at 20 s). Over the ensembles of 8 above,
      ``bag_depth=0.33`` keeps every capture and lowers the median residual spin of a and c
      from 0.36 and 0.34 to 0.14 and 0.16 rad/s (b: 0.18 either way; d, whose debris outruns
      the corners, 0.59 either way); 0.25 and 0.30 m captured fewer of a and b, 0.36 m left
      more spin, and limits at or past the taut depth (0.38-0.6 m, bag_gain 0.05-0.2) left
      a / c at 0.14-0.38 rad/s or lost b (docs/history.md, the bag-depth limit). It is off by
      default because the env's 12 s episodes end before it acts, and the trained residual
      policies use the default SMC.

      ``bag_max_speed`` (opt-in, with ``bag_depth``) lets the limit hold from both sides: the
      corners drag faster than ``drag_speed`` when the debris gains on them. Why: the ensembles of 8
      above cannot measure d, whose capture is a coin toss; over 32 copies the default holds it in
      14 (44 %: the 6 of 8 above was a lucky draw; on another CPU, whose BLAS kernels round
      differently, the same 8 gave 3), and 17 of the 18 failures are its debris, thrown forward by
      the wrap, leaving through the mouth (final envelopment 0.33-0.69; the other pierced the net).
      Other BLAS kernels on the same CPU gave 14 of 32 again, failing the same ways (17 N, 1 P).
      Over 32-copy ensembles of each scenario (captures of a / b / c / d, of 32):

      ====================================  ===  ===  ===  ===
      setting                                a    b    c    d
      ====================================  ===  ===  ===  ===
      default                                32   32   32   14
      bag_depth=0.27, bag_max_speed=0.2      0    32   32   29
      bag_depth=0.30, bag_max_speed=0.2      32   32   32   31
      bag_depth=0.33, bag_max_speed=0.2      32   32   32   26
      ====================================  ===  ===  ===  ===

      with median residual spins of 0.15 / 0.14 / 0.054 / 0.60 rad/s at 0.30 m against 0.34 /
      0.18 / 0.23 / 0.58 by default: the bag that keeps pushing the debris presses it, and
      friction needs that normal force (c: 29 of 32 copies at or below 0.1 rad/s). The depth is
      bounded by a's envelopment, which falls smoothly with it (0.72-0.78 at 0.30 m, 0.62-0.67 at
      0.27 m, where a is lost); bag_gain 0.4 1/s brought b and c below 0.1 rad/s in 31 and 30 of
      32 but left a at 0.27 and pierced d in 9, and 0.1 lost a and b. The price is fuel
      (15.1-16.8 against 12.1-12.2 N s on the paper's runs) and a drag that speeds up with the
      debris (d: 9.9 cm/s at 20 s). On the 64 random episodes of ``netcapture evaluate --seed
      2000`` it captured 45 against 38.

      But its captures of a hold at the end of the paper's 20 s run and not before it: the
      shallower bag leaves the debris nearer the mouth, and a's envelopment dips below the 0.7
      threshold in mid-run (the scenario itself: 0.97-0.98 from 6 to 10 s, 0.92 at 12 s, 0.63
      at 14 s, 0.55 at 16 s, 0.67 at 18 s, 0.75 at 20 s; the drag-only SMC over the same run
      0.92-1.0 except 0.78 at 14 s). The same 32 copies of a run for 14 and 16 s (``netcapture
      ensemble --scenario paper-a --copies 32 --duration T --smc
      bag_depth=0.30,bag_max_speed=0.2,bag_min_speed=0``) were enveloped in 0 of 32, all failing
      on envelopment: no capture a user can rely on.

      **The default: following with a floor** (bag_depth 0.30 m, bag_max_speed 0.2 m/s,
      ``bag_min_speed`` None, i.e. ``drag_speed``). The corners follow a debris that gains on
      them, as above, but never drag slower than the drag-only SMC, so a's debris, which the
      wrap leaves nearly at rest, gets the drag-only SMC's deep bag. Over the same 32-copy
      ensembles it captured 32 / 32 / 32 / 32 of a / b / c / d at the paper's run length
      (median spin 0.34 / 0.13 / 0.24 / 0.58 rad/s; final envelopment at least 0.98 / 0.91 /
      0.81 / 0.80), and a in 32 of 32 at 14, 16 and 18 s too (envelopment 0.77-0.86,
      0.84-0.94 and 0.92-0.98). Against the drag-only SMC: the same a and c, b's spin 0.13
      against 0.18 rad/s, d held in 32 of 32 against 14; on the 64 random episodes of
      ``netcapture evaluate --seed 2000`` 46 captures against 38 (mean residual spin 1.25
      against 1.47 rad/s); ``netcapture robustness`` 16 of 42 cells against 13 (27 of 42 since
      ``physics.solvers.SPLIT_DEPTH``). The price:
      fuel 14.2-16.7 N s on the paper's runs against 12.1-12.2, and harder snaps in d (peak
      tension 42 against 22 N on its single run). With it ``drag_speed`` is the floor of the
      following (``smc:drag_speed=0.06`` still drags faster). The drag-only SMC is
      ``smc:bag_depth=none``; residual policies trained on it record it in their run config
      (``train.rl.residual_gains``).

      ``despin_gain`` (opt-in then; the default now, last paragraph): the despin twist. Why: what
      the SMC leaves is spin inside a closed bag (paper-d: 0.2 rad/s at 10 s, then back to 1.3
      rad/s by 14 s about the bag's axis while the bag drags it), and the paper's friction can only
      brake it if the bag does not turn with the debris. First an open-loop turn of the
      post-capture targets about their centroid after the close (8 copies each of a and d): 90
      degrees over 4 s against the spin left a / d at 0.26 / 0.42 rad/s (default 0.34 / 0.60), 180
      degrees 0.21 / 0.23, but 180 over 8 s and 270 over 6 s spun a to 0.83-0.91 the other way, and
      90 degrees with the spin left d at 0.90: the right turn depends on the spin left, so the
      twist is fed back, Omega = -k omega_debris (about the bag's axis, from the end of the close:
      k = 1 at 1 rad/s made the corners chase a tumbling signal, 51-119 N s of fuel, and left 0.36
      / 0.39; k = 0.2 too little, 0.31 / 0.51; k = 0.5 at 0.5 rad/s 0.12 / 0.48; k = 0.75 lost a in
      1 of 16). Over 16 copies of d (twisting about all three axes) the cap set d's median: 0.48
      rad/s at a cap of 0.5 rad/s, 0.37 at 0.75, 0.21 at 1, 0.31 at 1.25 (2 not captured), 0.48 at
      2. The start (16 copies of a and d, the twist then turning the closing formation's
      increments, not yet the whole formation): 1 s after contact lost d in 5 of 16, 2 s left a / d
      at 0.089 / 0.28 rad/s, 3 s 0.11 / 0.24 (1 lost), 4 s (the end of the close) 0.12 / 0.31. Over
      32-copy ensembles (``netcapture ensemble --copies 32 --smc despin_gain=0.5,...``), captures
      and median residual spin [rad/s]:

      ===============================  ==========  ==========  ==========  ==========
      SMC                               a           b           c           d
      ===============================  ==========  ==========  ==========  ==========
      no twist (the default then)       32, 0.337   32, 0.125   32, 0.244   32, 0.563
      despin_gain=0.5 (axial, 2 s)      32, 0.081   32, 0.124   32, 0.230   30, 0.241
      ... despin_start=4                32, 0.136   32, 0.124   32, 0.239   32, 0.240
      ... despin_axes=all               32, 0.141   32, 0.148   30, 0.090   31, 0.210
      ... all, despin_max_tilt=0.35     32, 0.123   32, 0.094   32, 0.051   32, 0.213
      ... all, despin_max_tilt=0.44     32, 0.123   32, 0.096   32, 0.061   30, 0.231
      ... yield 3000 (the default now)  32, 0.061   32, 0.087   32, 0.048   32, 0.220
      ===============================  ==========  ==========  ==========  ==========

      The axial twist brakes a and d, whose spin is about the bag's axis (a: 24 of 32 copies
      at or below 0.1 rad/s); b and c keep a tumble about x or y (|omega_z| 0.006 and 0.035
      rad/s of their 0.12 and 0.24), which only the tilt of ``ALL`` reaches, at the price of
      captures, and tilting the formation swings corners into the debris: contact peaks
      above 1 kN (up to 54 kN) in 7 of the 68 12 s episodes of ``netcapture evaluate
      --episodes 64 --seed 2000`` (in 2, 13 and 21 kN, with the twist starting at the end of
      the close), so the tilt is not the option's default. Why the option is opt-in: it costs
      fuel (the paper's single runs 23.8 / 15.0 / 15.2 / 70.0 N s against 14.2 / 14.5 / 14.2 /
      17.7), d's captures may drop (30 of 32),
      and the env's 12 s episodes end before it pays: on the 64 random episodes of
      ``--seed 2000`` 49 captures against 51, the same mean residual spin (1.02 against
      1.03 rad/s) for 36.7 against 15.3 N s, and paper-a not yet enveloped at 12 s.

      ``despin_max_tilt`` (with ``despin_axes=all``) keeps the tilt and not the swing: the part
      of Omega that would tilt the formation further is scaled by 1 - tilt / cap. On 8-copy
      ensembles a scratch form of it (the whole x-y part scaled while the tilt grows) left
      a / b / c / d at 0.078 / 0.093 / 0.116 / 0.257 rad/s with a cap of 10 degrees, 0.075 /
      0.100 / 0.069 / 0.273 (d 7 of 8) at 15, 0.110 / 0.095 / 0.057 / 0.199 at 20, 0.073 /
      0.095 / 0.071 / 0.191 at 25 and 0.112 / 0.093 / 0.070 / 0.242 at 30, against 0.130 /
      0.135 / 0.082 / 0.210 without the cap and 0.060 / 0.124 / 0.222 / 0.231 for the axial
      twist. The option as built, over 32 copies (table above): 0.35 rad (20 degrees) captured
      all 128, with b and c below the paper's 0.1 rad/s at the median (22 and 31 of 32 copies
      at or below it) and a / d at 0.123 / 0.213; 0.44 rad lost 2 of d. On the 64 random 12 s
      episodes of ``netcapture evaluate --seed 2000`` (0.35 rad): 55 captures against the
      default's 51 (the axial twist 49, uncapped 53), mean residual spin 0.78 against
      1.03 rad/s, and the largest contact force of the 68 episodes 11.0 N (the default's
      11.6 N; uncapped 54 kN), for 40.7 against 15.3 N s of fuel. It stays opt-in for a's
      sake: its 32 copies of a are enveloped in 32 at 14, 16 and 20 s (residual spin 0.085 /
      0.225 / 0.123 rad/s) but in 1 of 32 at 12 s (the default 31; starting the twist at 3 or
      4 s gave 0 and 20, a 3 s ramp 0, k = 0.3 13; the axial twist 0: the dip is the twist's),
      and the paper's single runs cost 25.0 / 17.6 / 20.1 / 71.2 N s. In d what it leaves
      grows back while the following speeds the corners up (the single run's tumble about x
      from 0.03 to 0.46 rad/s over 14-18 s, the corners from 0.072 to 0.085 m/s); capping the
      following at 0.06 / 0.08 m/s (8 copies) left d at 0.167 (7 of 8) / 0.211 rad/s, against
      0.164 at the default 0.2, and a shallower bag (``bag_depth`` 0.27 / 0.24 m, which d's
      bag, at a lead of 0.29 m by 20 s, would reach sooner) 0.317 / 0.199 (7 of 8).

      ``despin_yield`` (with the twist) turns the formation about z at c tau_z besides, tau the
      torque that the net exerts on the corners (from their tether forces). Why: the twist winds the
      bag up, and the wound-up bag gives the spin back once the debris is braked. On paper-a with
      the capped tilt (four copies) the formation had turned by -1.8 to -1.9 rad by 12 s, the spin
      fell to 0.05-0.14 rad/s at 13 s and rose again to 0.20-0.27 at 16 s. Yielding to the net's
      torque is a rotary damper on that torsion: the net does work c tau_z^2 >= 0 on the corners,
      which the SMC absorbs. On 8-copy ensembles with the capped tilt (a / b / c / d, median
      residual spin [rad/s], against 0.134 / 0.092 / 0.041 / 0.164 without the yield): c = 300
      rad/(s N m) 0.072 / 0.087 / 0.030 / 0.200, 1000 0.074 / 0.087 / 0.041 / 0.231, 3000 0.058 /
      0.092 / 0.037 / 0.202, 10000 0.065 / 0.078 / 0.047 / 0.395; yielding about all three axes at
      1000 0.066 / 0.107 / 0.034 / 0.171 and at 3000 0.075 / 0.132 / 0.053 / 0.340; the opposite
      sign (c = -3000), an anti-damper, left 1.666 / 0.599 / 0.826 / 1.433 rad/s and lost one b, one
      c and half of d; with the axial twist 3000 gave 0.065 (a 7 of 8) / 0.135 / 0.221 / 0.254. Over
      32 copies (table above) 3000 brought all three of a, b and c below the paper's 0.1 rad/s at
      the median (a in 32 of 32 copies, b 23, c 25) and d to 0.220 (2), all 128 captured; 300 left
      0.094 / 0.090 / 0.062 / 0.200. Opt-in, as the capped tilt it acts with: a's envelopment still
      dips at 12 s (32 copies run for 12 s: 1 of 32 enveloped, as without the yield, and its spin
      there 0.193 against 0.069 rad/s: the yield lets the spin fall later and end lower). On the 64
      random 12 s episodes of ``netcapture evaluate --seed 2000``: 57 captures (the capped tilt 55,
      the default 51), mean residual spin 0.71 rad/s (0.78, 1.03), the largest contact force of the
      68 episodes 14.2 N (11.0, 11.6) and 49.4 N s of fuel (40.7, 15.3).

      What the axial twist leaves (and the capped tilt above reaches at the median): the
      tumble that b and c keep about x or y comes from the
      take-up, not from the wrap. Measured on their single runs (with and without the twist
      alike): the wrap brakes b's tumble from 0.82 rad/s at 6 s to 0.06 at 10.5 s, but while
      the bag's bottom takes the debris up to the drag speed (its z speed 0.008 m/s at 8 s,
      0.033 at 12.5 s; the corners at 0.04) the spin passes through zero and reverses, to
      -0.13 rad/s by 13 s; then it stays (0.12 at 22 s): the carried debris rests in the bag
      on 7-8 contact points in every 50 ms window after 13 s, but with forces below 1 mN in
      three quarters of them (median 0.05 mN). c's goes from +0.70 to -0.57 rad/s
      over 11-13.3 s while its z speed rises from 0.014 to 0.030 m/s. Combining the options
      (16 copies each, all 16 captured in every cell; median residual spin of a / b / c / d):
      ``despin_gain=0.5,bag_gain=0.4`` 0.511 / 0.065 / 0.120 / 0.257 rad/s;
      ``despin_gain=0.5,bag_min_speed=0`` (the corners hold the lead, so no take-up)
      0.172 / 0.133 / 0.059 / 0.191; ``despin_gain=0.5,bag_min_speed=0.03`` 0.221 / 0.128 /
      0.180 / 0.191; ``bag_min_speed=0.03`` 0.232 / 0.133 / 0.188 / 0.673. A push gated on
      the spin (a scratch change, not kept: the floor of the following falls from
      ``drag_speed`` to 0 as |omega| falls from 0.2 rad/s to 0, so the take-up stops once the
      debris is despun; 8 copies each) left b at 0.074 rad/s (6 of 8 at or below 0.1; with the
      twist 0.073, 8 of 8), but a, c and d where they were without the twist (0.337 / 0.269 /
      0.598) and a at 0.148 with it (its axial spin, which the twist brakes only in the deep
      bag; 0.168 when the gate acts only once the debris moves at half the drag speed): c's
      tumble had reversed past the gate before the corners slowed, and its debris
      then rolls on the bag's bottom (omega_y -0.35 rad/s with a 6 mm/s drift along x, a
      rolling radius of 1.7 cm), which friction does not brake. Pressing the debris harder
      does not help either (a scratch change, with the twist: the floor of the following rising
      at 1, 2 or 5 mm/s^2 from the end of the close, 8 copies each): b's median went from 0.124
      to 0.146-0.226 rad/s, a's from 0.060 to 0.135-0.276, d's from 0.231 to 0.212-0.409, and
      only c's fell (0.222 to 0.097-0.159); on b's single run the pressed debris' tumble grew
      from 0.13 to 0.44 rad/s, driven by the push off its centre of mass. Each setting lowers
      one scenario's spin and raises another's.

      **The default: the capped tilt with the yield** (``despin_gain=0.5``, ``despin_axes=all``,
      ``despin_max_tilt=0.35``, ``despin_yield=3000``; the SMC without the twist, the default
      before it, is ``despin_gain=None``). Why it is no longer opt-in: it is ahead of the SMC
      without the twist on every measure of capture and spin, and what kept it opt-in does not hold
      up. Over 32 copies (table above) it captured all 128 and left a / b / c / d at 0.061 / 0.087
      / 0.048 / 0.220 rad/s (median) against 0.337 / 0.125 / 0.244 / 0.563; on the 64 random 12 s
      episodes of ``netcapture evaluate --seed 2000`` 57 captures against 51; ``netcapture
      robustness`` 28 of 42 cells against 27. a's dip at 12 s is a dip below the 0.7 threshold, not
      a loss: on four copies of a its envelopment went from 0.97 at 9 s to 0.64-0.66 at 12 s and
      back to 0.98-1.00 by 17 s, where the SMC without the twist (two copies) dips to 0.70-0.73 at
      13-14 s. Where an episode ends at 12 s (the env's registered limit), though, a is not
      captured, so ``netcapture evaluate`` runs the paper's four for the paper's run lengths
      (``train.rl._paper_suite_kwargs``): 4 of 4 captured (at 12 s 3 of 4), and 15 of its 16 random
      12 s episodes of ``--seed 0`` against 12. What it costs: fuel (the paper's single runs 39.9 /
      29.1 / 35.1 / 111.6 N s against 14.2 / 14.5 / 14.2 / 17.7; the random suite 49.4 against 15.3
      N s), at thrusts far below the 100 N limit (at most 2.7 / 1.5 / 2.5 / 6.9 N in a (14 s) / b /
      c / d), and the corners end on the targets' formation turned about its centroid rather than
      on the targets (a at 14 s: their distances within 2.4 mm of the targets', the mouth's area
      807 cm^2), the reading of the targets as the mouth's shape and size, which is what the paper
      reports of them (its 839 cm^2), not as points.
    """

    alpha: float = 1.0
    """Slope of the sliding surface [1/s]: on s = 0 the error decays as exp(-alpha t)."""
    rho1: float = 0.05
    """Gain of the power term [(m/s)^(1 - lam) / s]."""
    rho2: float = 1.0
    """Gain of the linear reaching term [1/s]."""
    lam: float = 0.5
    """Exponent of the power term, in (0, 1)."""
    xi: float = 0.0
    """Extra velocity damping [1/s] (the paper's xi, eq. 15)."""
    v_traj: float = 0.04
    """Speed along the straight line to the target [m/s]."""
    traj_duration: float | None = None
    """If set, the cruise speed is (distance to the target) / traj_duration [s] instead of v_traj
    (with ``decel`` the arrival is ``speed / (2 decel)`` later)."""
    decel: float | None = 0.02
    """Deceleration at the end of the line [m/s^2] (2 s from 4 cm/s, over the last 4 cm), so the
    desired velocity goes to zero continuously; None: stop abruptly at the target."""
    actuator_mass: float = 10.0
    """Actuator mass [kg] (``physics.NetParams.actuator_mass``)."""
    max_thrust: float = 100.0
    """Engine limit per axis [N] (eq. 16): the thrust is clipped to it before the action map."""
    cancel_tether: bool = True
    """Cancel the measured thread force on the actuator (the -W term)."""
    trajectory: SMCTrajectory = SMCTrajectory.CLOSE_AND_DRAG
    """Which desired trajectory (``SMCTrajectory``); v_traj, traj_duration and decel are LINE's,
    close_time and drag_speed CLOSE_AND_DRAG's."""
    close_time: float = 4.0
    """CLOSE_AND_DRAG: time to close each actuator's (x, y) onto its target's [s]."""
    drag_speed: float = 0.04
    """CLOSE_AND_DRAG: speed along +z from first contact on [m/s] (the approach speed)."""
    bag_depth: float | None = 0.30
    """CLOSE_AND_DRAG: if set, the lead [m] (mean actuator z less the debris' z) that the
    corners keep on the debris along +z. With ``bag_max_speed`` (the default) they drag faster
    than ``drag_speed`` to keep it when the debris gains on them; without it the desired z speed
    is min(drag_speed, v_debris + bag_gain (bag_depth - lead)), so past ``bag_depth -
    (drag_speed - v_debris) / bag_gain`` the drag slows towards the debris' own speed and the
    bag deepens onto the debris without snapping taut on it (see the class docstring). None:
    drag on at ``drag_speed`` whatever the debris does (the drag-only SMC, the default before
    following; ``smc:bag_depth=none``)."""
    bag_gain: float = 0.2
    """CLOSE_AND_DRAG with ``bag_depth``: rate [1/s] at which the lead closes onto bag_depth."""
    bag_max_speed: float | None = 0.2
    """CLOSE_AND_DRAG with ``bag_depth``: the fastest [m/s] the corners may drag along +z to
    keep their lead when the debris gains on them: the desired z speed is then
    min(bag_max_speed, max(bag_min_speed, v_debris + bag_gain (bag_depth - lead))), so the
    corners follow a debris thrown forward by the wrap. None: the limit only slows the drag
    below ``drag_speed`` (and a debris thrown forward faster than the corners leaves through
    the mouth). Unused without ``bag_depth``."""
    bag_min_speed: float | None = None
    """CLOSE_AND_DRAG with ``bag_depth`` and ``bag_max_speed``: the slowest [m/s] the corners
    drag along +z while following. None (the default): ``drag_speed``, so they follow a debris
    that gains on them but never drag slower than without the limit, and a debris the wrap
    leaves at rest gets the deep bag of the drag-only SMC. 0: they may stop for it, which holds
    the lead at ``bag_depth`` from both sides (lower spin in a and c, but a's envelopment dips
    below the threshold in mid-run; see the class docstring)."""
    despin_gain: float | None = 0.5
    """CLOSE_AND_DRAG: if set, k [-] of the despin twist: from ``despin_start`` on the desired
    positions of the four corners turn rigidly about their centroid at Omega = -k omega_debris
    (world frame; at most ``despin_max_rate``, ramped in over ``despin_ramp``), so the bag turns
    against the debris' spin and its friction brakes it (see the class docstring). None: no
    twist, and none of the other ``despin_*`` fields acts (the SMC that only follows the debris,
    the default before the twist)."""
    despin_max_rate: float = 1.0
    """CLOSE_AND_DRAG with ``despin_gain``: the fastest the corners' formation turns [rad/s]
    (0.2 m/s at a corner 0.2 m from the centroid). It binds only in d, whose debris still spins
    at 4-5 rad/s when the twist starts (see the class docstring for the measured choice)."""
    despin_axes: DespinAxes = DespinAxes.ALL
    """CLOSE_AND_DRAG with ``despin_gain``: which components of the debris' spin the twist
    acts on (``DespinAxes``): all three by default (the formation also tilts against a tumble
    across the bag's axis, within ``despin_max_tilt``)."""
    despin_max_tilt: float | None = 0.35
    """CLOSE_AND_DRAG with ``despin_gain`` and ``despin_axes=all`` (it acts only with both): the
    largest tilt [rad] of the formation (the angle between world z and z turned by the twist so
    far) that the twist builds up, 20 degrees by default. The part of Omega that would tilt it
    further is scaled by 1 - tilt / despin_max_tilt (none of it beyond), the rest is kept, so
    the formation tilts against a tumble across the bag's axis but cannot swing a corner over
    into the debris. None: no limit (see the class docstring for the measured choice)."""
    despin_yield: float | None = 3000.0
    """CLOSE_AND_DRAG with ``despin_gain`` (it acts only with the twist): if set, c
    [rad/(s N m)] of the twist's yield: the formation also turns about z at c tau_z, tau the
    torque that the net exerts on the four corners about their centroid, read from their tether
    forces (the load cells of the observation), so the formation gives way to the bag's torsion
    as a rotary damper would. Why: the twist winds the bag up (paper-a: the formation turned by
    -1.8 to -1.9 rad by 12 s), and the wound-up bag gives the spin back once the debris is
    braked (a's spin from 0.05-0.14 rad/s at 13 s back to 0.20-0.27 at 16 s); yielding lets it
    unwind through the corners. None: no yield (see the class docstring for the measured
    choice)."""
    despin_start: float = 2.0
    """CLOSE_AND_DRAG with ``despin_gain``: when the twist starts [s after first contact]:
    halfway through the default 4 s close (measured against 0, 1, 3 and 4 s in the class
    docstring)."""
    despin_ramp: float = 1.0
    """CLOSE_AND_DRAG with ``despin_gain``: the twist's rate rises linearly from zero over this
    time [s] from ``despin_start``, so the desired velocity stays continuous."""

    def __post_init__(self) -> None:
        from physics.params import is_number  # here: agents imports without the physics

        # Types first, so that a string from a config ("abc") is named here and not as numpy's
        # "ufunc 'isfinite' not supported" in the range checks below.
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "bool":
                if not isinstance(value, bool | np.bool_):
                    raise ValueError(f"{f.name}: must be true or false, got {value!r}")
            elif f.type in ("float", "float | None"):
                optional = f.type == "float | None"
                if not ((optional and value is None) or is_number(value)):
                    extra = " (or None)" if optional else ""
                    raise ValueError(f"{f.name}: must be a number{extra}, got {value!r}")
        for name, kind in (("trajectory", SMCTrajectory), ("despin_axes", DespinAxes)):
            value = getattr(self, name)
            if isinstance(value, kind):
                continue
            try:  # an enum field given by its value (a config, a command line)
                object.__setattr__(self, name, kind(value))
            except ValueError:
                raise ValueError(
                    f"{name}: must be one of {[k.value for k in kind]}, got {value!r}"
                ) from None
        for name in (
            "alpha",
            "rho1",
            "rho2",
            "v_traj",
            "actuator_mass",
            "max_thrust",
            "close_time",
        ):
            val = getattr(self, name)
            if not (np.isfinite(val) and val > 0):
                raise ValueError(f"{name}: must be finite and > 0, got {val!r}")
        if not (np.isfinite(self.drag_speed) and self.drag_speed >= 0):
            raise ValueError(f"drag_speed: must be finite and >= 0 m/s, got {self.drag_speed!r}")
        if self.bag_depth is not None and not (np.isfinite(self.bag_depth) and self.bag_depth > 0):
            raise ValueError(
                f"bag_depth: must be finite and > 0 m (or None), got {self.bag_depth!r}"
            )
        if not (np.isfinite(self.bag_gain) and self.bag_gain > 0):
            raise ValueError(f"bag_gain: must be finite and > 0 1/s, got {self.bag_gain!r}")
        # Checked against drag_speed only where it is used (with bag_depth).
        if self.bag_max_speed is not None and not (
            np.isfinite(self.bag_max_speed)
            and (self.bag_depth is None or self.bag_max_speed >= self.drag_speed)
        ):
            raise ValueError(
                "bag_max_speed: must be finite and >= drag_speed "
                f"({self.drag_speed!r} m/s), or None, got {self.bag_max_speed!r}"
            )
        top = np.inf if self.bag_max_speed is None else self.bag_max_speed
        if self.bag_min_speed is not None and not (
            np.isfinite(self.bag_min_speed) and 0.0 <= self.bag_min_speed <= top
        ):
            raise ValueError(
                f"bag_min_speed: must be finite and in [0, bag_max_speed] m/s (or None: "
                f"drag_speed), got {self.bag_min_speed!r}"
            )
        if self.despin_gain is not None and not (
            np.isfinite(self.despin_gain) and self.despin_gain > 0
        ):
            raise ValueError(
                f"despin_gain: must be finite and > 0 (or None), got {self.despin_gain!r}"
            )
        if not (np.isfinite(self.despin_max_rate) and self.despin_max_rate > 0):
            raise ValueError(
                f"despin_max_rate: must be finite and > 0 rad/s, got {self.despin_max_rate!r}"
            )
        if self.despin_max_tilt is not None and not (
            np.isfinite(self.despin_max_tilt) and 0.0 < self.despin_max_tilt <= np.pi
        ):
            raise ValueError(
                f"despin_max_tilt: must be in (0, pi] rad (or None), got {self.despin_max_tilt!r}"
            )
        if self.despin_yield is not None and not (
            np.isfinite(self.despin_yield) and self.despin_yield > 0
        ):
            raise ValueError(
                f"despin_yield: must be finite and > 0 rad/(s N m) (or None), got "
                f"{self.despin_yield!r}"
            )
        if not (np.isfinite(self.despin_start) and self.despin_start >= 0):
            raise ValueError(f"despin_start: must be finite and >= 0 s, got {self.despin_start!r}")
        if not (np.isfinite(self.despin_ramp) and self.despin_ramp >= 0):
            raise ValueError(f"despin_ramp: must be finite and >= 0 s, got {self.despin_ramp!r}")
        if not (np.isfinite(self.xi) and self.xi >= 0):
            raise ValueError(f"xi: must be finite and >= 0, got {self.xi!r}")
        if not 0.0 < self.lam < 1.0:
            raise ValueError(f"lam: must be in (0, 1), got {self.lam!r}")
        if self.decel is not None and not (np.isfinite(self.decel) and self.decel > 0):
            raise ValueError(f"decel: must be finite and > 0 m/s^2 (or None), got {self.decel!r}")
        if self.traj_duration is not None and not (
            np.isfinite(self.traj_duration) and self.traj_duration > 0
        ):
            raise ValueError(f"traj_duration: must be finite and > 0 s, got {self.traj_duration!r}")

    def to_dict(self) -> dict[str, Any]:
        """Every field as a JSON / YAML value (the trajectory by its value); ``SMCGains(**d)``
        gives these gains back."""
        return {k: getattr(v, "value", v) for k, v in asdict(self).items()}


@dataclass
class _SMCMemory:
    started: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    p0: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 3)))
    t0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    last_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    offset: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 3)))
    """Integral of the reference velocities given to ``act`` [m], (B, 4, 3)."""
    last_dv: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 3)))
    """The reference velocity of the last ``act`` [m/s], (B, 4, 3)."""
    rot: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    """The despin twist's rotation of the formation so far, (B, 3, 3)."""
    rot_offset: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 3)))
    """The despin twist's part of ``offset`` [m], (B, 4, 3)."""
    last_rot_dv: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 3)))
    """The despin twist's part of ``last_dv`` [m/s], (B, 4, 3)."""

    def resize(self, b: int) -> None:
        self.started = np.zeros(b, bool)
        self.p0 = np.zeros((b, 4, 3))
        self.t0 = np.zeros(b)
        self.last_t = np.full(b, -np.inf)
        self.offset = np.zeros((b, 4, 3))
        self.last_dv = np.zeros((b, 4, 3))
        self.rot = np.tile(np.eye(3), (b, 1, 1))
        self.rot_offset = np.zeros((b, 4, 3))
        self.last_rot_dv = np.zeros((b, 4, 3))


class SMCPolicy(Policy):
    """The paper's sliding-mode controller (eqs. 12-16) on a close-then-drag trajectory.

    Zero thrust until the observation reports first contact (``time_since_contact >= 0``); then,
    per env, it remembers where each actuator is and when, and tracks the desired trajectory from
    there (``gains.trajectory``): by default it closes (x, y) onto the actuator's target (obs
    "target") over ``gains.close_time`` while dragging along +z at ``gains.drag_speed`` or
    faster, to keep ``gains.bag_depth`` of lead on a debris that gains on the corners; with
    ``gains.despin_gain`` (by default) the corners' formation then turns against the debris'
    spin, its tilt capped and yielding to the net's torque.

    ``act(obs, reference_velocity=dv)`` moves the desired trajectory: dv [m/s], (B, 4, 3) or
    (B, 12), is added to the desired velocity and its integral over the control ticks (dv held
    from one ``act`` to the next) to the desired position, from the start of control on; before
    contact it does nothing (the thrust is zero). A learned policy that acts this way
    (``residual: trajectory`` in ``netcapture train``) can change the drag speed or the close,
    which a correction added to the SMC's thrust cannot: the feedback cancels a constant thrust
    offset with a constant tracking error (1 cm per 0.1 N at the default gains).

    Per-env memory is sized by the first batch it sees; it is forgotten for an env when
    ``reset(mask)`` says so, when the env's time goes backwards (a new episode) or when its
    ``time_since_contact`` falls back below 0. A batch of another size starts afresh.
    """

    def __init__(self, gains: SMCGains | None = None, action_map: Any = None) -> None:
        self.gains = gains or SMCGains()
        self.action_map = _action_map(action_map)
        self._mem = _SMCMemory()
        self._sl = obs_slices()
        self._obs_dim = max(s.stop for s in self._sl.values())

    def reset(self, mask: np.ndarray | None = None) -> None:
        if mask is None:
            self._mem = _SMCMemory()
            return
        m = np.asarray(mask, dtype=bool).reshape(-1)
        if m.shape[0] != self._mem.started.shape[0]:
            self._mem = _SMCMemory()
            return
        self._mem.started[m] = False
        self._mem.last_t[m] = -np.inf

    def desired(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired position, velocity, acceleration (B, 4, 3) for a batch, after ``act``'s
        bookkeeping (for inspection and plots), with the reference velocities ``act`` was given
        (their integral up to the last ``act``, and the last one)."""
        o, _ = _as_batch(obs)
        xd, vd, ad = self._desired(o)
        mem = self._mem
        if mem.offset.shape[0] == xd.shape[0]:
            xd, vd = xd + mem.offset, vd + mem.last_dv
        return xd, vd, ad

    def _desired(self, o: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        g = self.gains
        sl = self._sl
        b = o.shape[0]
        target = o[:, sl["target"]].reshape(b, 4, 3)
        t = o[:, sl["time"]][:, 0]
        p0 = self._mem.p0
        if g.trajectory is SMCTrajectory.CLOSE_AND_DRAG:
            return _close_and_drag(p0, target, np.maximum(t - self._mem.t0, 0.0), g)
        d = target - p0
        dist = np.sqrt(np.sum(d * d, axis=2, keepdims=True))  # (B, 4, 1)
        u = np.divide(d, dist, out=np.zeros_like(d), where=dist > 1e-12)
        if g.traj_duration is not None:
            speed = dist / g.traj_duration
        else:
            speed = np.full_like(dist, g.v_traj)
        tau = np.maximum(t - self._mem.t0, 0.0)[:, None, None]
        if g.decel is None:
            moving = speed * tau < dist
            s = np.where(moving, speed * tau, dist)
            sd = np.where(moving, speed, 0.0)
            sdd = np.zeros_like(s)
        else:
            # Cruise at `speed`, then stop at `decel` so the desired velocity reaches zero
            # continuously at the target (no velocity step, no overshoot from it).
            a = g.decel
            ve = np.minimum(speed, np.sqrt(2.0 * a * dist))
            d_dec = ve * ve / (2.0 * a)
            t1 = np.divide(dist - d_dec, ve, out=np.zeros_like(dist), where=ve > 0)
            t_end = t1 + ve / a
            r = tau - t1
            s = np.where(
                tau < t1,
                ve * tau,
                np.where(tau < t_end, dist - d_dec + ve * r - 0.5 * a * r * r, dist),
            )
            sd = np.where(tau < t1, ve, np.where(tau < t_end, ve - a * r, 0.0))
            sdd = np.where((tau >= t1) & (tau < t_end), -a, 0.0)
        xd = p0 + u * s
        vd = u * sd
        ad = u * sdd
        return xd, vd, ad

    def act(self, obs: np.ndarray, reference_velocity: np.ndarray | None = None) -> np.ndarray:
        o, single = _as_batch(obs, self._obs_dim)
        g = self.gains
        sl = self._sl
        b = o.shape[0]
        mem = self._mem
        if mem.started.shape[0] != b:
            mem.resize(b)
        dv = None
        if reference_velocity is not None:
            dv = np.asarray(reference_velocity, dtype=np.float64)
            if dv.size != b * ACTION_DIM or not np.all(np.isfinite(dv)):
                raise ValueError(
                    f"reference_velocity: must be {b * ACTION_DIM} finite values [m/s] "
                    f"(batch {b} x 4 actuators x 3 axes), got shape {dv.shape}"
                )
            dv = dv.reshape(b, 4, 3)
        t = o[:, sl["time"]][:, 0]
        tsc = o[:, sl["time_since_contact"]][:, 0]
        pos = o[:, sl["actuator_pos"]].reshape(b, 4, 3)
        vel = o[:, sl["actuator_vel"]].reshape(b, 4, 3)
        # A new episode in an env: time went backwards, or the contact clock was reset.
        new_ep = (t < mem.last_t) | (mem.started & (tsc < 0))
        mem.started[new_ep] = False
        # The reference moved at the last tick's velocity until this one.
        tick = np.where(mem.started, t - mem.last_t, 0.0)
        mem.offset += mem.last_dv * tick[:, None, None]
        mem.rot_offset += mem.last_rot_dv * tick[:, None, None]
        mem.last_t = t.copy()
        start = ~mem.started & (tsc >= 0)
        if start.any():
            mem.started[start] = True
            mem.p0[start] = pos[start]
            mem.t0[start] = t[start]
            mem.offset[start] = 0.0
            mem.rot[start] = np.eye(3)
            mem.rot_offset[start] = 0.0
        thrust = np.zeros((b, 4, 3))
        on = mem.started
        bag = self._bag_depth_dv(o, pos)
        if bag is not None:
            dv = bag if dv is None else dv + bag
        despin = self._despin_dv(o, tick, dv)
        if despin is not None:
            dv = despin if dv is None else dv + despin
        mem.last_dv = np.zeros((b, 4, 3)) if dv is None else np.where(on[:, None, None], dv, 0.0)
        if on.any():
            xd, vd, ad = self._desired(o)
            if dv is not None:
                xd = xd + mem.offset
                vd = vd + mem.last_dv
            e = pos - xd
            ed = vel - vd
            s = g.alpha * e + ed
            acc = (
                -g.rho1 * np.abs(s) ** g.lam * np.sign(s) - g.rho2 * s - (g.alpha + g.xi) * ed + ad
            )
            f = g.actuator_mass * acc
            if g.cancel_tether:
                f = f - o[:, sl["tether_force"]].reshape(b, 4, 3)
            thrust = np.where(on[:, None, None], f, 0.0)
        thrust = np.clip(thrust, -g.max_thrust, g.max_thrust)
        a = self.action_map.action(thrust.reshape(b, ACTION_DIM))
        return a[0] if single else a

    def _despin_dv(
        self, o: np.ndarray, tick: np.ndarray, dv: np.ndarray | None
    ) -> np.ndarray | None:
        """The change of the desired velocity [m/s] (B, 4, 3) that ``gains.despin_gain`` asks
        for, or None without it.

        The twist turns each env's whole desired formation rigidly about its centroid: the
        corners are asked to be at c + Q (x_u - c), x_u the desired positions without the twist
        (the close, the drag and the other reference velocities ``dv``), c their centroid and Q
        the rotation accumulated at Omega = -despin_gain omega_debris [rad/s] (at most
        ``despin_max_rate``, ramped in over ``despin_ramp`` from ``despin_start``). Returned is
        the velocity that brings the twist's offset, (Q - I)(x_u - c), to its value at the next
        tick, taken as long as the last one (the control period), with x_u there known exactly
        (it is a function of time); so a formation still closing turns as a whole, and a closed
        one turns on a chord, not on Omega x r (whose tangent would widen it by (Omega tau)^2 / 2
        a tick: 9 % over 15 s at 0.5 rad/s and 0.05 s ticks)."""
        g = self.gains
        if g.despin_gain is None or g.trajectory is not SMCTrajectory.CLOSE_AND_DRAG:
            return None
        mem = self._mem
        b = o.shape[0]
        mem.last_rot_dv = np.zeros((b, 4, 3))
        tau = np.where(mem.started, o[:, self._sl["time"]][:, 0] - mem.t0, -np.inf)
        step = np.where(mem.started, tick, 0.0)
        on = (tau > g.despin_start) & (step > 0)
        if not on.any():
            return mem.last_rot_dv.copy()
        after = tau - g.despin_start
        if g.despin_ramp > 0:
            gate = np.clip(after / g.despin_ramp, 0.0, 1.0)
        else:
            gate = np.ones(b)
        omega = -g.despin_gain * o[:, self._sl["debris_omega"]]
        if g.despin_axes is DespinAxes.AXIAL:
            omega[:, :2] = 0.0
        elif g.despin_max_tilt is not None:
            omega = self._limit_tilt(omega, g.despin_max_tilt)
        if g.despin_yield is not None:
            omega[:, 2] += g.despin_yield * self._net_torque(o)[:, 2]
        rate = np.sqrt(np.sum(omega * omega, axis=1))
        scale = np.minimum(1.0, g.despin_max_rate / np.maximum(rate, 1e-300)) * gate
        omega = omega * np.where(on, scale, 0.0)[:, None]
        rot = np.einsum("bij,bjk->bik", _rotation(omega * step[:, None]), mem.rot)
        mem.rot = np.where(on[:, None, None], rot, mem.rot)
        # The desired positions without the twist at the next tick.
        target = o[:, self._sl["target"]].reshape(b, 4, 3)
        x_next, _, _ = _close_and_drag(mem.p0, target, np.maximum(tau, 0.0) + step, g)
        x_next = x_next + mem.offset - mem.rot_offset
        if dv is not None:
            x_next = x_next + dv * step[:, None, None]
        r = x_next - x_next.mean(axis=1, keepdims=True)
        want = np.einsum("bij,bkj->bki", mem.rot, r) - r
        safe = np.where(on, step, 1.0)[:, None, None]
        out = np.where(on[:, None, None], (want - mem.rot_offset) / safe, 0.0)
        mem.last_rot_dv = out
        return out.copy()

    def _net_torque(self, o: np.ndarray) -> np.ndarray:
        """The torque [N m] (B, 3) that the net exerts on the four corners about their centroid:
        sum of (x_i - c) x W_i, W_i the tether force on corner i (observed) and c the corners'
        mean position."""
        b = o.shape[0]
        pos = o[:, self._sl["actuator_pos"]].reshape(b, 4, 3)
        force = o[:, self._sl["tether_force"]].reshape(b, 4, 3)
        r = pos - pos.mean(axis=1, keepdims=True)
        return np.cross(r, force).sum(axis=1)

    def _limit_tilt(self, omega: np.ndarray, max_tilt: float) -> np.ndarray:
        """The twist's rate Omega [rad/s] (B, 3) with the part that would tilt the formation
        further scaled by 1 - tilt / max_tilt (clipped to [0, 1]).

        The formation's axis is zr = Q z, Q the rotation accumulated so far, and Omega turns it
        at Omega x zr; its tilt, arccos(zr_z), grows at Omega . a with a = (z x zr) / |z x zr|,
        so only the component along a is limited (turning the tilt's direction about z, or
        spinning about zr, leaves the tilt as it is). A level formation (zr = z) has no a: the
        first tick's tilt is free, |Omega| dt."""
        zr = self._mem.rot[:, :, 2]
        tilt = np.arccos(np.clip(zr[:, 2], -1.0, 1.0))
        a = np.stack([-zr[:, 1], zr[:, 0], np.zeros(zr.shape[0])], axis=1)  # z x zr
        norm = np.sqrt(np.sum(a * a, axis=1, keepdims=True))
        a = np.divide(a, norm, out=np.zeros_like(a), where=norm > 0.0)
        grow = np.sum(omega * a, axis=1)
        # 1 - (1 - tilt / max_tilt), as measured: not always tilt / max_tilt to the last bit.
        cut = (1.0 - np.clip(1.0 - tilt / max_tilt, 0.0, 1.0)) * np.maximum(grow, 0.0)
        return omega - cut[:, None] * a

    def _bag_depth_dv(self, o: np.ndarray, pos: np.ndarray) -> np.ndarray | None:
        """The change of the desired velocity [m/s] (B, 4, 3) that ``gains.bag_depth`` asks for
        (along z only, the same for the four corners), or None without it."""
        g = self.gains
        if g.bag_depth is None or g.trajectory is not SMCTrajectory.CLOSE_AND_DRAG:
            return None
        sl = self._sl
        debris_z = o[:, sl["net_centroid"]][:, 2] + o[:, sl["debris_rel_pos"]][:, 2]
        debris_vz = o[:, sl["net_centroid_vel"]][:, 2] + o[:, sl["debris_rel_vel"]][:, 2]
        lead = pos[:, :, 2].mean(axis=1) - debris_z
        if g.bag_max_speed is None:
            follow = debris_vz + np.maximum(g.bag_gain * (g.bag_depth - lead), 0.0)
            speed = np.minimum(g.drag_speed, follow)
        else:
            floor = g.drag_speed if g.bag_min_speed is None else g.bag_min_speed
            follow = debris_vz + g.bag_gain * (g.bag_depth - lead)
            speed = np.minimum(g.bag_max_speed, np.maximum(follow, floor))
        out = np.zeros(pos.shape)
        out[:, :, 2] = (speed - g.drag_speed)[:, None]
        return out


def _rotation(phi: np.ndarray) -> np.ndarray:
    """Rotation matrices (B, 3, 3) of rotation vectors phi [rad] (B, 3): the exact rotation by
    |phi| about phi, through its unit quaternion (cos(|phi| / 2), sin(|phi| / 2) phi / |phi|)."""
    from physics.rigid import quat_to_matrix

    angle = np.sqrt(np.sum(phi * phi, axis=1, keepdims=True))
    # sin(a / 2) / a, with its limit 1 / 2 at a = 0.
    half = np.divide(np.sin(0.5 * angle), angle, out=np.full_like(angle, 0.5), where=angle > 0)
    return quat_to_matrix(np.concatenate([np.cos(0.5 * angle), half * phi], axis=1))


def _close_and_drag(
    p0: np.ndarray, target: np.ndarray, tau: np.ndarray, g: SMCGains
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CLOSE_AND_DRAG's desired position [m], velocity [m/s], acceleration [m/s^2], (B, 4, 3).

    p0 [m] (B, 4, 3): positions at the start of control; target [m] (B, 4, 3); tau [s] (B,): time
    since the start. (x, y): p0 + (target - p0) f(tau / close_time) with the minimum-jerk profile
    f(s) = 10 s^3 - 15 s^4 + 6 s^5, whose velocity and acceleration are zero at both ends (no step
    in the demanded thrust); z: p0 + drag_speed tau.
    """
    T = g.close_time
    s = np.clip(tau / T, 0.0, 1.0)[:, None, None]
    closing = (tau < T)[:, None, None]
    f = s**3 * (10.0 - 15.0 * s + 6.0 * s * s)
    fd = np.where(closing, 30.0 * s * s * (1.0 - s) ** 2 / T, 0.0)
    fdd = np.where(closing, 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / (T * T), 0.0)
    d = target - p0
    xd = p0 + d * f
    vd = d * fd
    ad = d * fdd
    xd[:, :, 2] = p0[:, :, 2] + g.drag_speed * tau[:, None]
    vd[:, :, 2] = g.drag_speed
    ad[:, :, 2] = 0.0
    return xd, vd, ad
