"""NetCaptureVectorEnv's three autoreset modes (Gymnasium's): the same episodes in each, returned
at different calls, and what each mode lets a user's code do."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import netcapture_env  # noqa: F401  (registers NetCapture-v0)
from netcapture_env import NetCaptureVectorEnv

# A small net and 3-step episodes: several episode ends in a few steps.
KW: dict[str, Any] = {"net_nodes": 6, "max_episode_steps": 3, "n_shapes": 2}
B = 3


def _timelines(mode: AutoresetMode, calls: int, seed: int) -> list[list[tuple[Any, ...]]]:
    """Per env, what the env returned, as events: ("reset", obs, scenario) and ("step", obs,
    reward, terminated, truncated, reason). Each env takes its actions from its own stream, one
    per step it takes, so the envs' episodes do not depend on when the vector env resets them."""
    env = NetCaptureVectorEnv(num_envs=B, autoreset_mode=mode, **KW)
    streams = [np.random.default_rng(100 + i) for i in range(B)]
    obs, info = env.reset(seed=seed)
    events: list[list[tuple[Any, ...]]] = [
        [("reset", obs[i], info["scenario"][i])] for i in range(B)
    ]
    pending = np.zeros(B, dtype=bool)  # NEXT_STEP: envs this call resets instead of stepping
    for _ in range(calls):
        a = np.zeros((B, 12))
        for i in range(B):
            if not pending[i]:
                a[i] = streams[i].uniform(-3.0, 3.0, 12)
        obs, rew, term, trunc, info = env.step(a)
        for i in range(B):
            if pending[i]:
                assert rew[i] == 0.0 and not term[i] and not trunc[i]
                assert info["_scenario"][i] and not info["_termination_reason"][i]
                events[i].append(("reset", obs[i], info["scenario"][i]))
                continue
            done = term[i] or trunc[i]
            if mode is AutoresetMode.SAME_STEP and done:
                last, reason = info["final_obs"][i], info["final_info"]["termination_reason"][i]
            else:
                last, reason = obs[i], info["termination_reason"][i]
            events[i].append(("step", last, rew[i], term[i], trunc[i], reason))
            if done and mode is AutoresetMode.SAME_STEP:
                events[i].append(("reset", obs[i], info["scenario"][i]))
        pending = (term | trunc) if mode is AutoresetMode.NEXT_STEP else pending
    return events


def _same_events(a: tuple[Any, ...], b: tuple[Any, ...], where: str) -> None:
    assert a[0] == b[0] and len(a) == len(b), where
    np.testing.assert_array_equal(a[1], b[1], err_msg=where, strict=True)
    assert a[2:] == b[2:], where


def test_next_step_returns_the_same_episodes_one_call_later() -> None:
    # Bit for bit: the observations, rewards, flags and reasons of each env's episodes, and the
    # scenarios its resets drew, against SAME_STEP's; each episode end costs NEXT_STEP one call.
    calls = 10
    same = _timelines(AutoresetMode.SAME_STEP, calls, seed=5)
    later = _timelines(AutoresetMode.NEXT_STEP, calls, seed=5)
    for i in range(B):
        ends = sum(1 for e in same[i] if e[0] == "step" and (e[3] or e[4]))
        assert ends >= 3, i  # 3-step episodes over 10 calls
        # Each call adds one event in NEXT_STEP, and one more at each end in SAME_STEP.
        assert len(later[i]) == 1 + calls and len(same[i]) == 1 + calls + ends, i
        for k, (x, y) in enumerate(zip(same[i], later[i], strict=False)):
            _same_events(x, y, f"env {i}, event {k}")


def test_disabled_waits_for_a_reset_and_a_step_before_it_changes_nothing() -> None:
    env = NetCaptureVectorEnv(num_envs=2, autoreset_mode="Disabled", **KW)
    ref = NetCaptureVectorEnv(num_envs=2, **KW)  # SAME_STEP: the episodes to expect
    env.reset(seed=3)
    ref.reset(seed=3)
    a = np.full((2, 12), 0.5)
    for _ in range(3):
        obs, _, _, trunc, info = env.step(a)
        want = ref.step(a)
    assert trunc.all() and "final_obs" not in info
    np.testing.assert_array_equal(obs, np.stack(want[4]["final_obs"]))
    before = {k: np.array(v, copy=True) for k, v in env.core.state.__dict__.items()}
    with pytest.raises(RuntimeError, match=r"envs \[0, 1\] ended .* reset them first"):
        env.step(a)
    for k, v in env.core.state.__dict__.items():
        np.testing.assert_array_equal(v, before[k], err_msg=k)
    # A reset of one of them still leaves the other ended; the next episode is SAME_STEP's.
    first, _ = env.reset(options={"reset_mask": np.array([True, False])})
    np.testing.assert_array_equal(first[0], want[0][0])
    with pytest.raises(RuntimeError, match=r"envs \[1\] ended"):
        env.step(a)
    env.reset(options={"reset_mask": np.array([False, True])})
    got = env.step(a)
    np.testing.assert_array_equal(got[0], ref.step(a)[0])


def test_gymnasium_stateful_vector_wrappers_take_the_next_step_env() -> None:
    # Gymnasium's NormalizeObservation refuses a SAME_STEP vector env (it cannot normalise
    # final_obs); NEXT_STEP is what it, and SyncVectorEnv by default, use. RecordEpisodeStatistics
    # reads the mode from the metadata and reports each episode's return at its end.
    from gymnasium.wrappers.vector import NormalizeObservation, RecordEpisodeStatistics

    venv = gym.make_vec(
        "NetCapture-v0", num_envs=B, vectorization_mode="vector_entry_point",
        autoreset_mode="NextStep", **KW,
    )  # fmt: skip
    assert venv.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    env = NormalizeObservation(RecordEpisodeStatistics(venv))
    env.reset(seed=0)
    returns = np.zeros(B)
    reported = []
    for _ in range(8):
        _, rew, term, trunc, info = env.step(np.full((B, 12), 0.5))
        returns += rew
        if (term | trunc).any():
            done = term | trunc
            np.testing.assert_allclose(info["episode"]["r"][done], returns[done], rtol=1e-6)
            reported.append(int(done.sum()))
            returns[done] = 0.0
    assert sum(reported) >= 2 * B


def test_sb3_wrapper_gives_the_same_experience_in_either_mode() -> None:
    from agents import SB3NetCaptureVecEnv

    envs = [
        SB3NetCaptureVecEnv(NetCaptureVectorEnv(num_envs=B, autoreset_mode=m, **KW))
        for m in (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP)
    ]
    for e in envs:
        e.seed(7)
    np.testing.assert_array_equal(envs[0].reset(), envs[1].reset())
    rng = np.random.default_rng(1)
    ends = 0
    for _ in range(7):
        a = rng.uniform(-3.0, 3.0, (B, 12))
        got = []
        for e in envs:
            e.step_async(a)
            got.append(e.step_wait())
        (o0, r0, d0, i0), (o1, r1, d1, i1) = got
        np.testing.assert_array_equal(o0, o1)
        np.testing.assert_array_equal(r0, r1)
        np.testing.assert_array_equal(d0, d1)
        for i in np.flatnonzero(d0):
            np.testing.assert_array_equal(
                i0[i]["terminal_observation"], i1[i]["terminal_observation"]
            )
            assert i0[i]["TimeLimit.truncated"] == i1[i]["TimeLimit.truncated"]
        ends += int(d0.sum())
    assert ends >= 2 * B


def test_a_bad_autoreset_mode_is_named() -> None:
    with pytest.raises(
        ValueError,
        match=r"autoreset_mode: must be one of \[.*'NextStep'.*\] or a member of AutoresetMode",
    ):
        NetCaptureVectorEnv(num_envs=2, autoreset_mode="next", **KW)
    # gym.make_vec's sync mode hands its keyword arguments to each single env: the error says
    # where the vector env's argument goes instead.
    with pytest.raises(TypeError, match=r"vector_kwargs=\{'autoreset_mode': \.\.\.\}"):
        gym.make_vec(
            "NetCapture-v0", num_envs=2, vectorization_mode="sync", autoreset_mode="NextStep", **KW
        )
    sync = gym.make_vec(
        "NetCapture-v0", num_envs=2, vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": "NextStep"}, **KW,
    )  # fmt: skip
    assert sync.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    sync.close()
