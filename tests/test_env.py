"""NetCapture-v0 and NetCaptureVectorEnv: API checks, determinism, batch equality, robustness."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import netcapture_env as ne
from netcapture_env import (
    OBS_DIM,
    OBS_SLICES,
    REWARD_TERMS,
    NetCaptureConfig,
    NetCaptureEnv,
    NetCaptureVectorEnv,
)
from physics import DEFAULT_DT, UntestedStepWarning

# Short, cheap episodes: the default physics (two 25 ms steps per 50 ms env step), a two-shape
# library.
FAST = {"n_shapes": 2, "max_episode_steps": 25}


def make(**kw):
    return gym.make("NetCapture-v0", **{**FAST, **kw})


def actions(seed: int, n: int, b: int | None = None) -> np.ndarray:
    rng = np.random.default_rng(seed)
    shape = (n, 12) if b is None else (n, b, 12)
    return rng.uniform(-1.0, 1.0, shape).astype(np.float32)


def state_arrays(env) -> dict[str, np.ndarray]:
    st = env.unwrapped.core.state
    return {k: np.array(v, copy=True) for k, v in st.__dict__.items()}


# --- registration and API checkers ---------------------------------------------------------


def test_make_and_make_vec_via_registered_id():
    env = make()
    assert isinstance(env.unwrapped, NetCaptureEnv)
    assert gym.spec("NetCapture-v0").max_episode_steps == ne.MAX_EPISODE_STEPS == 240
    assert env.spec.max_episode_steps == FAST["max_episode_steps"]  # make's TimeLimit
    obs, _ = env.reset(seed=0)
    assert obs.shape == (OBS_DIM,) and obs.dtype == np.float32
    env2 = gym.make("netcapture_env:NetCapture-v0", **FAST)
    assert isinstance(env2.unwrapped, NetCaptureEnv)
    venv = gym.make_vec(
        "NetCapture-v0", num_envs=3, vectorization_mode="vector_entry_point", **FAST
    )
    assert isinstance(venv, NetCaptureVectorEnv)
    assert venv.metadata["autoreset_mode"] is gym.vector.AutoresetMode.SAME_STEP
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (3, OBS_DIM)
    obs, rew, term, trunc, _ = venv.step(venv.action_space.sample())
    assert rew.shape == term.shape == trunc.shape == (3,)
    paper = gym.make("NetCapture-v0", scenario="paper-a", control_period=0.1, substeps=4)
    cfg = paper.unwrapped.config
    assert cfg.scenario == "paper-a" and cfg.n_shapes == 1 and cfg.control_period == 0.1
    assert paper.reset(seed=0)[1]["scenario"] == "paper-a"


# The one warning allowed: both checkers recommend a [-1, 1] action box. NetCapture-v0's is
# [-10, 10] by design (netcapture_env.actions: exploring with N(0, 1) actions clipped to [-1, 1]
# asks 100 N a third of the time and snaps the net); ``action_map="linear"`` has the [-1, 1] box
# and passes without it.
_BOX_WARNING = ".*symmetric and normalized"


@pytest.mark.parametrize("obs_mode", ["flat", "dict"])
def test_gymnasium_check_env_no_warnings(obs_mode):
    from gymnasium.utils.env_checker import check_env

    for kwargs in ({}, {"action_map": "linear"}):
        env = make(
            obs_mode=obs_mode, render_mode="rgb_array" if obs_mode == "flat" else None, **kwargs
        )
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            if not kwargs:
                warnings.filterwarnings("ignore", message=_BOX_WARNING)
            check_env(env.unwrapped, skip_render_check=obs_mode != "flat")


def test_sb3_check_env_no_warnings():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    for kwargs in ({}, {"action_map": "linear"}):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            if not kwargs:
                warnings.filterwarnings("ignore", message=_BOX_WARNING)
            sb3_checker.check_env(make(**kwargs).unwrapped)


def test_config_validation_and_kwargs():
    with pytest.raises(ValueError, match="control_period"):
        NetCaptureConfig(control_period=-1.0)
    with pytest.raises(ValueError, match="scenario"):
        NetCaptureConfig(scenario="paper-z")
    with pytest.raises(ValueError, match="obs_mode"):
        NetCaptureConfig(obs_mode="image")
    with pytest.raises(ValueError, match="thread_solver"):
        NetCaptureConfig(thread_solver="cg")
    with pytest.raises(TypeError, match="unknown argument") as err:
        NetCaptureEnv(not_a_field=1)
    assert "did you mean" not in str(err.value)  # nothing near: no guess
    # A misspelt or shortened field is named with the fields it may mean.
    for kwargs, hint in (
        ({"n_shape": 4}, "'n_shape': did you mean 'n_shapes'"),
        ({"max_steps": 4}, "'max_steps': did you mean 'max_episode_steps'"),
        ({"observation_mode": "dict"}, "'observation_mode': did you mean 'obs_mode'"),
    ):
        with pytest.raises(TypeError, match=f"{hint}\\?"):
            NetCaptureEnv(**kwargs)
    for bad in ({"substeps": 3}, "paper-a"):  # "replace() should be called on dataclass ..."
        with pytest.raises(ValueError, match="config: must be a NetCaptureConfig or None"):
            NetCaptureEnv(config=bad)  # type: ignore[arg-type]
    cfg = NetCaptureConfig.paper("paper-d", control_period=0.1)
    assert cfg.scenario == "paper-d" and cfg.num_substeps == 4 and cfg.episode_steps == 200
    default = NetCaptureConfig()
    assert default.episode_steps == 240 and default.dt == pytest.approx(DEFAULT_DT)
    assert default.thread_solver == "direct" and default.num_substeps == 2
    # Any control period: the fewest physics steps of at most DEFAULT_DT (a rounded count gave
    # one 30 ms step at 0.03 s).
    for period in (0.01, 0.025, 0.03, 0.0374, 0.05, 0.06, 0.1, 0.2):
        cfg = NetCaptureConfig(control_period=period)
        assert cfg.dt <= DEFAULT_DT * (1 + 1e-12), period
        assert (cfg.num_substeps - 1) * DEFAULT_DT < period, period
    assert NetCaptureConfig(control_period=0.03).num_substeps == 2
    with pytest.raises(ValueError, match="terminate_on_success: must be True or False"):
        NetCaptureConfig(terminate_on_success="yes")  # type: ignore[arg-type]
    # A frame is bounded: render_width=10**6 drew a 1.4 GB frame without a word.
    with pytest.raises(ValueError, match=r"render_width: must be an integer in \[16, 4096\]"):
        NetCaptureConfig(render_width=10**6)
    with pytest.raises(ValueError, match=r"render_height: must be an integer in \[16, 4096\]"):
        NetCaptureConfig(render_height=8)
    # A grid too coarse for the built-in debris fails at make, as a broken mesh does (it was
    # built at the first reset, and 1 m cells let the net through the debris).
    with pytest.raises(ValueError, match="sdf_spacing: no node of the signed-distance grid"):
        NetCaptureEnv(sdf_spacing=1.0, n_shapes=2, net_nodes=6)
    # gap_range is named whatever its shape (a 1-tuple raised "not enough values to unpack").
    for gaps in ((0.04,), (0.04, 0.06, 0.1), None, "0.1", (0.1, 0.04), (0.04, float("nan"))):
        with pytest.raises(ValueError, match=r"gap_range: must be \(lo, hi\) with 0 <= lo <= hi"):
            NetCaptureConfig(gap_range=gaps)  # type: ignore[arg-type]
    assert NetCaptureConfig(gap_range=[0.04, 0.04]).gap_range == [0.04, 0.04]  # YAML's list
    # So are drag_target_offset and enveloped_threshold of the wrong type (a TypeError of
    # len() or of '<' before).
    for off in (-1, None, "abc", (0, 0), (0, 0, float("inf")), {"z": -0.3}):
        with pytest.raises(ValueError, match=r"drag_target_offset: must be 3 finite numbers"):
            NetCaptureConfig(drag_target_offset=off)  # type: ignore[arg-type]
    NetCaptureConfig(drag_target_offset=np.array([0.0, 0.0, -0.3]))  # an array is 3 numbers
    for thr in ("0.7", None, [0.7], 0.0, 1.5, True):
        with pytest.raises(ValueError, match=r"enveloped_threshold: must be in \(0, 1\]"):
            NetCaptureConfig(enveloped_threshold=thr)  # type: ignore[arg-type]
    # A bool is not a number (YAML reads `on` and `yes` as True, which passed as 1 before), in
    # the positive fields and the non-negative ones alike; a numpy scalar is one.
    for field, bound in (("max_time", "> 0"), ("w_tension", ">= 0"), ("failure_penalty", ">= 0")):
        with pytest.raises(ValueError, match=f"{field}: must be a finite number {bound}, got True"):
            NetCaptureConfig(**{field: True})
    assert NetCaptureConfig(max_time=np.float32(6.0)).episode_steps == 120
    # Nor inside a tuple (gap_range=[on, 0.1] read as [1.0, 0.1] m), and a string there is not
    # its number; an integer field takes numpy's integers (a sweep's np.arange) but no bool.
    for gaps in ((True, 2.0), [0.0, "0.1"], np.array([False, True]), np.array(["0", "0.1"])):
        with pytest.raises(ValueError, match=r"gap_range: must be \(lo, hi\)"):
            NetCaptureConfig(gap_range=gaps)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"drag_target_offset: must be 3 finite numbers"):
        NetCaptureConfig(drag_target_offset=(0.0, 0.0, True))  # type: ignore[arg-type]
    assert NetCaptureConfig(gap_range=np.array([0.04, 0.1])).gap_range is not None
    assert NetCaptureConfig(net_nodes=np.int64(8)).net_nodes == 8
    for field in ("net_nodes", "n_shapes", "substeps"):
        with pytest.raises(ValueError, match=f"{field}: must be an integer >= .*, got True"):
            NetCaptureConfig(**{field: True})
    with pytest.raises(ValueError, match=r"n_shapes: must be an integer >= 1, got 2.0"):
        NetCaptureConfig(n_shapes=2.0)  # type: ignore[arg-type]


# --- observation layout --------------------------------------------------------------------


def test_observation_layout_at_reset():
    assert OBS_DIM == 120
    ends = [s.stop for s in OBS_SLICES.values()]
    starts = [s.start for s in OBS_SLICES.values()]
    assert starts[0] == 0 and ends[-1] == OBS_DIM and starts[1:] == ends[:-1]
    env = make()
    obs, _ = env.reset(seed=4)
    core = env.unwrapped.core
    model, st = core.model, core.state
    x = st.x[0]
    np.testing.assert_allclose(
        obs[OBS_SLICES["actuator_pos"]], x[model.actuators].ravel(), atol=1e-6
    )
    sc = core.scenarios[0]
    np.testing.assert_allclose(obs[OBS_SLICES["target"]], np.asarray(sc.targets).ravel(), atol=1e-6)
    np.testing.assert_allclose(obs[OBS_SLICES["actuator_vel"]], 0.04 * np.tile([0, 0, 1], 4))
    assert np.all(obs[OBS_SLICES["tether_force"]] == 0)
    assert obs[OBS_SLICES["time"]][0] == 0 and obs[OBS_SLICES["time_since_contact"]][0] == -1
    centroid = x.mean(axis=0)
    np.testing.assert_allclose(obs[OBS_SLICES["net_centroid"]], centroid, atol=1e-6)
    np.testing.assert_allclose(
        obs[OBS_SLICES["debris_rel_pos"]], st.debris_pos[0] - centroid, atol=1e-6
    )
    nodes = obs[OBS_SLICES["net_nodes"]].reshape(16, 3)
    np.testing.assert_allclose(nodes[0], x[0] - centroid, atol=1e-6)
    np.testing.assert_allclose(nodes[-1], x[15 * 16 + 15] - centroid, atol=1e-6)
    np.testing.assert_allclose(nodes[1], x[5] - centroid, atol=1e-6)
    np.testing.assert_allclose(obs[OBS_SLICES["open_area"]], 0.36, rtol=1e-5)
    q = obs[OBS_SLICES["debris_quat"]]
    assert abs(np.linalg.norm(q) - 1) < 1e-5


def test_tether_force_is_thread_load_on_actuators():
    env = make()
    env.reset(seed=1)
    # Pull the four corners apart: the threads at each corner pull it back toward the net.
    full = env.unwrapped.config.actions.high
    pull = full * np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32).ravel()
    obs, *_ = env.step(pull)
    f = obs[OBS_SLICES["tether_force"]].reshape(4, 3)
    assert np.all(np.sum(f * pull.reshape(4, 3), axis=1) < 0)
    assert obs[OBS_SLICES["max_tension"]][0] > 0


# --- determinism, batching, pickling -------------------------------------------------------


def _rollout(env, seed, acts, resets=0):
    out = []
    obs, _ = env.reset(seed=seed)
    out.append(obs)
    for r in range(resets + 1):
        if r:
            out.append(env.reset()[0])
        for a in acts:
            obs, rew, term, trunc, _ = env.step(a)
            out.append(np.append(obs, [rew, term, trunc]))
            if term or trunc:
                break
    return out


def test_seeded_determinism_100_steps():
    acts = 0.003 * actions(0, 100)  # the SMC's scale (0.35 N): gentle enough to last 100 steps
    kw = {"max_episode_steps": 100}
    a = _rollout(make(**kw), 7, acts)
    b = _rollout(make(**kw), 7, acts)
    assert len(a) == len(b) == 101
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    c = _rollout(make(**kw), 8, acts[:5])
    assert not np.array_equal(a[0], c[0])


def test_seeded_determinism_across_resets():
    acts = 0.003 * actions(1, 6)
    a = _rollout(make(), 3, acts, resets=3)
    b = _rollout(make(), 3, acts, resets=3)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    env = make()
    first = env.reset(seed=3)[0]
    second = env.reset()[0]
    again = env.reset(seed=3)[0]
    assert np.array_equal(first, again) and not np.array_equal(first, second)


def _compare_vector_to_singles(b: int, n_steps: int, seed: int):
    kw = {**FAST, "max_episode_steps": 12}
    venv = NetCaptureVectorEnv(num_envs=b, **kw)
    singles = [NetCaptureEnv(**kw) for _ in range(b)]
    vobs, vinfo = venv.reset(seed=seed)
    for i, s in enumerate(singles):
        o, info = s.reset(seed=seed + i)
        assert np.array_equal(vobs[i], o)
        assert vinfo["scenario"][i] == info["scenario"]
    # The SMC's scale: full random thrust snaps a thread within a step or two (and makes every
    # step the slow, split kind); the physics' own batch test covers split steps.
    acts = 0.003 * actions(seed, n_steps, b)
    resets = 0
    for t in range(n_steps):
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(acts[t])
        for i, s in enumerate(singles):
            o, r, term, trunc, info = s.step(acts[t, i])
            assert vrew[i] == r and vterm[i] == term and vtrunc[i] == trunc, (t, i)
            if term or trunc:
                resets += 1
                assert vinfo["_final_obs"][i]
                assert np.array_equal(vinfo["final_obs"][i], o)
                fi = vinfo["final_info"]
                assert fi["termination_reason"][i] == info["termination_reason"]
                for k in REWARD_TERMS:
                    assert fi["reward_terms"][k][i] == info["reward_terms"][k]
                o, info = s.reset()
                assert vinfo["scenario"][i] == info["scenario"]
            else:
                for k in REWARD_TERMS:
                    assert vinfo["reward_terms"][k][i] == info["reward_terms"][k]
            assert np.array_equal(vobs[i], o), (t, i)
    assert resets >= b  # autoreset exercised


def test_vector_num_envs_1_equals_single_env():
    _compare_vector_to_singles(1, 30, seed=11)


def test_vector_num_envs_is_an_integer():
    for bad in (0, True, 2.0, "2"):
        with pytest.raises(ValueError, match="num_envs: must be an integer >= 1"):
            NetCaptureVectorEnv(num_envs=bad, **FAST)  # type: ignore[arg-type]
    venv = NetCaptureVectorEnv(num_envs=np.int64(2), **FAST)  # numpy's, as from np.arange
    assert type(venv.num_envs) is int and venv.reset(seed=0)[0].shape[0] == 2
    venv.close()


def test_batch_equals_single_envs():
    _compare_vector_to_singles(3, 26, seed=20)


def test_pickle_round_trip():
    env = make()
    env.reset(seed=5)
    for a in 0.003 * actions(2, 3):  # the SMC's scale (full random thrust snaps the net)
        env.step(a)
    clone = pickle.loads(pickle.dumps(env))
    assert len(pickle.dumps(env)) < 1_000_000  # the model is rebuilt from the cache, not pickled
    for a in 0.003 * actions(3, 5):
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = clone.step(a)
        assert np.array_equal(o1, o2) and r1 == r2
    venv = NetCaptureVectorEnv(num_envs=2, **FAST)
    venv.reset(seed=0)
    vclone = pickle.loads(pickle.dumps(venv))
    a = 0.003 * actions(4, 1, 2)[0]
    assert np.array_equal(venv.step(a)[0], vclone.step(a)[0])


# --- reward, bad input, failures -----------------------------------------------------------


def test_reward_terms_sum_exactly_to_reward():
    env = make()
    env.reset(seed=2)
    for a in actions(5, 25):
        _, reward, term, trunc, info = env.step(a)
        terms = info["reward_terms"]
        assert tuple(terms) == REWARD_TERMS
        assert sum(terms.values()) == reward
        assert np.isfinite(reward)
        if term or trunc:
            break
    venv = NetCaptureVectorEnv(num_envs=3, **FAST)
    venv.reset(seed=0)
    _, rew, *_, info = venv.step(actions(6, 1, 3)[0])
    # An env that ended in this step (full random thrust can snap a thread at once) was reset
    # in the same step: its terms are in final_info.
    done = info.get("_final_info", np.zeros(3, dtype=bool))
    total = np.zeros(3)
    for k in REWARD_TERMS:
        terms = info["reward_terms"][k]
        if done.any():
            terms = np.where(done, info["final_info"]["reward_terms"][k], terms)
        total = total + terms
    assert np.array_equal(total, rew)


def test_a_step_after_the_episode_ended_warns_once_until_reset():
    # As Gymnasium's CartPole does: the steps after terminated or truncated belong to no episode.
    env = NetCaptureEnv(n_shapes=2, net_nodes=6, max_episode_steps=2)
    zero = np.zeros(12, np.float32)
    message = r"step\(\) after the episode ended \(terminated or truncated\) without reset"
    for _ in range(2):  # a second episode: reset clears it
        env.reset(seed=0)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no warning within the episode
            assert env.step(zero)[3] is False and env.step(zero)[3] is True
        with pytest.warns(UserWarning, match=message):
            env.step(zero)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # once per episode
            env.step(zero)


@pytest.mark.parametrize(
    "bad",
    [
        np.full(12, np.nan, np.float32),
        np.array([np.inf] + [0.0] * 11, np.float32),
        np.zeros(11, np.float32),
        np.zeros((4, 3), np.float32),
        np.zeros(13, np.float32),
    ],
    ids=["nan", "inf", "short", "4x3", "long"],
)
def test_bad_action_raises_and_changes_nothing(bad):
    env = make()
    env.reset(seed=0)
    env.step(np.zeros(12, np.float32))
    before = state_arrays(env)
    core = env.unwrapped.core
    steps_before, prev_env = core.steps.copy(), core.prev_envelopment.copy()
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    after = state_arrays(env)
    for k in before:
        assert np.array_equal(before[k], after[k], equal_nan=True), k
    assert np.array_equal(core.steps, steps_before)
    assert np.array_equal(core.prev_envelopment, prev_env)


def test_vector_bad_action_raises():
    venv = NetCaptureVectorEnv(num_envs=2, **FAST)
    venv.reset(seed=0)
    x = venv.core.state.x.copy()
    with pytest.raises(ValueError, match="action"):
        venv.step(np.zeros((3, 12), np.float32))
    bad = np.zeros((2, 12), np.float32)
    bad[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"1 entry is not, the first nan at env 1, component 4"):
        venv.step(bad)
    assert np.array_equal(venv.core.state.x, x)


def test_nan_state_ends_episode_with_finite_observation():
    env = make()
    env.reset(seed=0)
    obs1, *_ = env.step(np.zeros(12, np.float32))
    env.unwrapped.core.state.x[0, 37, 1] = np.nan
    obs, reward, term, trunc, info = env.step(np.zeros(12, np.float32))
    assert term and not trunc
    assert info["termination_reason"] == "nonfinite"
    assert np.isfinite(obs).all() and np.isfinite(reward)
    assert np.array_equal(obs, obs1)  # the last finite observation
    assert info["reward_terms"]["failure"] == -env.unwrapped.config.failure_penalty
    assert not info["is_success"]


def test_vector_nan_state_autoresets_only_that_env():
    venv = NetCaptureVectorEnv(num_envs=3, **FAST)
    venv.reset(seed=0)
    venv.core.state.v[1, 0, 2] = np.inf
    obs, _, term, _, info = venv.step(np.zeros((3, 12), np.float32))
    assert list(term) == [False, True, False]
    assert info["final_info"]["termination_reason"][1] == "nonfinite"
    assert np.isfinite(obs).all() and np.isfinite(info["final_obs"][1]).all()
    assert venv.core.state.finite().all()  # env 1 was reset in the same step
    assert obs[1][OBS_SLICES["time"]][0] == 0


def test_actuator_collision_terminates():
    env = make(max_episode_steps=60)
    env.reset(seed=0)
    full = env.unwrapped.config.actions.high  # 100 N per axis
    inward = full * np.array([[1, 1, 0], [-1, 1, 0], [-1, -1, 0], [1, -1, 0]], np.float32).ravel()
    for _ in range(60):
        _, _, term, trunc, info = env.step(inward)
        if term or trunc:
            break
    assert term and info["termination_reason"] == "actuator_collision"
    assert info["reward_terms"]["failure"] == -10.0


def test_thread_break_terminates():
    env = make(allowable_tension=0.5)
    env.reset(seed=0)
    full = env.unwrapped.config.actions.high
    pull = full * np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32).ravel()
    for _ in range(10):
        _, _, term, _, info = env.step(pull)
        if term:
            break
    assert term and info["termination_reason"] == "thread_broke"
    assert info["max_tension"] > 0.5


def test_escaped_debris_terminates():
    env = make()
    env.reset(seed=0)
    env.unwrapped.core.state.debris_pos[0] = [0.0, 0.0, 2.0]
    _, _, term, _, info = env.step(np.zeros(12, np.float32))
    assert term and info["termination_reason"] == "escaped"


def test_truncation_at_time_limit():
    env = NetCaptureEnv(**{**FAST, "max_episode_steps": 4})
    env.reset(seed=0)
    flags = [env.step(np.zeros(12, np.float32))[2:4] for _ in range(4)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def _steps_to_truncation(env) -> tuple[int, float]:
    env.reset(seed=0)
    for n in range(1, 1000):
        _, _, term, trunc, info = env.step(np.zeros(12, np.float32))
        assert not term, info["termination_reason"]
        if trunc:
            return n, info["time"]
    raise AssertionError("no truncation in 1000 steps")


def test_paper_scenarios_run_for_the_papers_run_length():
    # The preset's own length is the paper's run length (physics.Scenario.duration), which a
    # longer TimeLimit no longer cuts at 12 s. A 6 x 6 net at 0.5 s control periods keeps it
    # cheap (45 steps for 22.5 s); the escape margin keeps the passive net's episode from ending
    # by an escape before the limit.
    cheap = {"net_nodes": 6, "control_period": 0.5, "escape_margin": 5.0}
    assert _steps_to_truncation(NetCaptureEnv(scenario="paper-b", **cheap)) == (
        45,
        pytest.approx(22.5),
    )
    # Through gymnasium.make, make's max_episode_steps (it takes it for its TimeLimit, the env
    # never sees it) sets the length up to the preset's: 35 steps = 17.5 s, past the 12 s that
    # the preset had before, where the env cut it whatever make asked.
    made = gym.make("NetCapture-v0", scenario="paper-a", max_episode_steps=35, **cheap)
    assert _steps_to_truncation(made) == (35, pytest.approx(17.5))
    assert NetCaptureConfig.paper("paper-c").episode_steps == 450
    assert NetCaptureConfig.paper("paper-d").episode_steps == 400


def test_dict_observation_mode():
    env = make(obs_mode="dict")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["node_pos"].shape == (256, 3) and obs["tension"].shape == (480,)
    obs, *_ = env.step(np.zeros(12, np.float32))
    assert env.observation_space.contains(obs)


# --- rendering -----------------------------------------------------------------------------


def test_render_rgb_array_headless():
    pytest.importorskip("matplotlib")
    env = make(render_mode="rgb_array", render_width=160, render_height=120)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.min() < 200  # something was drawn
    env.close()
    venv = NetCaptureVectorEnv(num_envs=2, render_mode="rgb_array", **FAST, render_width=64)
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and frames[0].shape == (480, 64, 3)


def test_record_episode_gif(tmp_path):
    pytest.importorskip("imageio")
    env = make(render_mode="rgb_array", render_width=96, render_height=96)
    out = ne.record_episode(
        env, lambda obs: np.zeros(12, np.float32), tmp_path / "ep.gif", seed=0, max_steps=3
    )
    assert out["steps"] == 3 and out["frames"] == 4
    assert (tmp_path / "ep.gif").stat().st_size > 0

    # A bad path, rate or length is named before the episode runs (it failed only at the write,
    # and fps=0 fell back to the default in silence): the policy is never called.
    def never(obs):
        raise AssertionError("the episode ran")

    for path, kwargs, message in (
        ("ep.png", {}, "path: must end in .gif or one of .mp4"),
        ("nodir/ep.gif", {}, "path: the folder .*nodir does not exist"),
        ("ep.gif", {"fps": 0}, "fps: must be a finite number > 0"),
        ("ep.gif", {"fps": float("nan")}, "fps: must be a finite number > 0"),
        ("ep.gif", {"max_steps": 0}, "max_steps: must be an integer >= 1"),
    ):
        with pytest.raises(ValueError, match=message):
            ne.record_episode(env, never, tmp_path / path, seed=0, **kwargs)
    # The policy and the path the wrong way round (a TypeError from pathlib before).
    with pytest.raises(ValueError, match="policy_fn: must be a callable obs -> action"):
        ne.record_episode(env, str(tmp_path / "ep.gif"), never)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"path: must be a str or a path \(.gif"):
        ne.record_episode(env, never, never)  # type: ignore[arg-type]


# --- packaging -----------------------------------------------------------------------------


def test_import_pulls_no_torch_or_matplotlib():
    import subprocess
    import sys

    code = (
        "import sys, netcapture_env; "
        "bad = [m for m in ('torch', 'matplotlib', 'imageio', 'agents', 'train') "
        "if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_async_vector_env_with_spawn():
    # What SubprocVecEnv(start_method="spawn") relies on. A spawned worker has not imported
    # netcapture_env, so the factory names the id with its module prefix, which imports it.
    venv = gym.vector.AsyncVectorEnv(
        [lambda: gym.make("netcapture_env:NetCapture-v0", **FAST)] * 2, context="spawn"
    )
    try:
        obs, _ = venv.reset(seed=0)
        obs2, rew, *_ = venv.step(np.zeros((2, 12), np.float32))
        assert obs.shape == obs2.shape == (2, OBS_DIM) and np.isfinite(rew).all()
        single = NetCaptureEnv(**FAST)
        assert np.array_equal(single.reset(seed=1)[0], obs[1])
    finally:
        venv.close()


def test_thread_solver_option_reaches_the_physics():
    """``thread_solver="direct"`` (the default) leaves the threads at their physical strain; the
    sweeps stretch them by about T dt^2 / m_node (see ``physics.ThreadSolver``)."""
    from physics import metrics

    strain = {}
    for solver in ("direct", "sweeps"):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            env = gym.make("NetCapture-v0", scenario="paper-a", thread_solver=solver)
        untested = [w for w in caught if issubclass(w.category, UntestedStepWarning)]
        # The sweeps at the default 25 ms step: (25 ms / 1 ms)^2 their strain at 1 ms.
        assert len(untested) == (solver == "sweeps"), [str(w.message) for w in untested]
        if untested:
            assert "dt: 0.025 s with the sweeps" in str(untested[0].message)
            assert "625 times their strain" in str(untested[0].message)
        env.reset(seed=0)
        for _ in range(24):  # 1.2 s: first contact of paper-a comes at 1.0 s
            _, _, term, trunc, _ = env.step(np.zeros(12, np.float32))
            assert not (term or trunc)
        core = env.unwrapped.core
        strain[solver] = float(metrics.thread_strain(core.model, core.state.x).max())
    # Direct: each thread's T / EA (tensions here are below 1 N: below 1.8e-6) within the
    # solver's tolerance of 1e-7.
    assert strain["direct"] < 1.8e-6 + 1e-7
    assert strain["sweeps"] > 10 * strain["direct"]


def test_action_map_cubic_default_and_linear():
    # thrust = 100 N (a / 10)^3 on [-10, 10]: full thrust at the bound, clipped beyond, the SMC's
    # 0.62 N at a = 10 * 0.0062^(1/3) = 1.84; the inverse maps back; "linear" is 100 N a.
    cub = NetCaptureConfig().actions
    assert cub.kind == "cubic" and cub.high == 10.0
    a = np.array([10.0, -10.0, 25.0, 1.0])
    np.testing.assert_allclose(cub.thrust(a), [100, -100, 100, 0.1])
    assert float(cub.action(np.array(0.62))) == pytest.approx(1.837, abs=1e-3)
    f = np.linspace(-100, 100, 41)
    np.testing.assert_allclose(cub.thrust(cub.action(f)), f, rtol=1e-6, atol=1e-9)
    lin = NetCaptureConfig(action_map="linear").actions
    assert lin.high == 1.0
    np.testing.assert_allclose(lin.thrust(np.array([0.5, -2.0])), [50.0, -100.0])
    with pytest.raises(ValueError, match="action_map"):
        NetCaptureConfig(action_map="quadratic")
    with pytest.raises(ValueError, match="action_limit"):
        NetCaptureConfig(action_limit=0.0)
    for kwargs, field in (({"limit": True}, "action_limit"), ({"max_thrust": "100"}, "max_thrust")):
        with pytest.raises(ValueError, match=f"{field}: must be"):  # True read as 1; a TypeError
            ne.ActionMap(**kwargs)
    # The env applies it: info["thrust"] is the mapped action, and the box is [-10, 10].
    env = make()
    assert env.action_space.high.max() == 10.0 and env.action_space.low.min() == -10.0
    env.reset(seed=0)
    a = np.full(12, 2.0, np.float32)
    _, _, _, _, info = env.step(a)
    np.testing.assert_allclose(info["thrust"], np.full((4, 3), 100.0 * 0.2**3), rtol=1e-6)
    assert info["reward_terms"]["effort"] == pytest.approx(-0.01 * (0.2**3) ** 2)


def test_tiny_net_runs_with_the_same_spaces():
    # net_nodes=6: a 6 x 6 net of 12 cm threads (60 threads instead of 480), the same flat
    # observation layout and action box; the dict observation follows the net's size.
    env = make(net_nodes=6)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (120,) and env.unwrapped.core.model.num_threads == 60
    assert env.unwrapped.core.model.n == 6
    for _ in range(3):
        obs, _, term, _, _ = env.step(np.zeros(12, np.float32))
    assert np.isfinite(obs).all() and not term
    d = make(net_nodes=6, obs_mode="dict")
    o, _ = d.reset(seed=0)
    assert o["node_pos"].shape == (36, 3) and o["tension"].shape == (60,)
    assert d.observation_space.contains(o)
    with pytest.raises(ValueError, match="net_nodes"):
        NetCaptureConfig(net_nodes=3)


def test_softer_threads_are_a_keyword_and_reach_the_model():
    # youngs_modulus=3.6e9: the modulus of the paper's allowable tension (README); the model's
    # stiffness k = E A / l0 and damping c = 2 zeta sqrt(rho A l0 k) follow it, and models of
    # either modulus are cached apart.
    soft = make(net_nodes=6, youngs_modulus=3.6e9).unwrapped.core.model
    stiff = make(net_nodes=6).unwrapped.core.model
    assert soft.net.youngs_modulus == 3.6e9 and stiff.net.youngs_modulus == 180e9
    assert soft.stiffness == pytest.approx(stiff.stiffness / 50.0, rel=1e-12)
    assert soft.net.damping == pytest.approx(stiff.net.damping / 50.0**0.5, rel=1e-12)
    vec = NetCaptureVectorEnv(num_envs=2, net_nodes=6, n_shapes=2, youngs_modulus=3.6e9)
    assert vec.core.model.net.youngs_modulus == 3.6e9
    vec.close()
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="youngs_modulus: must be a finite number > 0"):
            NetCaptureConfig(youngs_modulus=bad)


def test_user_debris_mesh_in_single_and_vector_envs(tmp_path):
    import trimesh

    path = tmp_path / "box.stl"
    trimesh.creation.box(extents=(0.05, 0.13, 0.10)).export(path)
    env = make(debris_mesh=str(path), debris_mass=0.3)
    env.reset(seed=0)
    core = env.unwrapped.core
    assert len(core.model.debris.shapes) == 1
    assert core.model.debris.mass[0] == pytest.approx(0.3)
    env.step(np.zeros(12, np.float32))
    venv = gym.make_vec(
        "NetCapture-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        debris_mesh=str(path),
        debris_mass=0.3,
        n_shapes=2,
    )
    venv.reset(seed=1)
    assert set(venv.core.state.shape_id.tolist()) == {0}  # the one shape, whatever n_shapes
    venv.step(np.zeros((2, 12), np.float32))
    # Named errors, nothing built: a missing file, a missing mass, a broken file.
    with pytest.raises(ValueError, match="debris_mesh"):
        make(debris_mesh=str(tmp_path / "none.stl"), debris_mass=0.3)
    with pytest.raises(ValueError, match="debris_mass"):
        make(debris_mesh=str(path))
    broken = tmp_path / "broken.stl"
    broken.write_text("solid nothing\nendsolid nothing\n")
    with pytest.raises(ValueError):
        make(debris_mesh=str(broken), debris_mass=0.3)


def test_success_is_the_capture_and_a_radius_adds_a_towing_goal():
    """Paper-a with the SMC is wrapped with its mouth closed by 4.5 s (``netcapture paper``:
    enveloped at 3.8-3.9 s): that is a success. The same step is not with a 1 mm success radius
    (the debris centre is farther than that from the drag target), nor with ``area_max`` below
    its open area (the mouth counted as open)."""
    from agents import SMCPolicy

    runs = {}
    for name, kw in (("default", {}), ("radius", {"success_radius": 1e-3}), ("area", {})):
        if name == "area":
            kw = {"area_max": 0.5 * runs["default"]["open_area"]}
        env = make(scenario="paper-a", max_episode_steps=100, **kw)
        obs, _ = env.reset(seed=0)
        smc = SMCPolicy(action_map=env.unwrapped.config.actions)
        for _ in range(90):
            obs, _, term, trunc, info = env.step(smc.act(obs))
            assert not (term or trunc)
        runs[name] = info
    base = runs["default"]
    assert base["envelopment"] >= 0.7 and base["open_area"] <= 0.12
    assert base["distance_to_target"] > 1e-3
    assert base["is_success"]
    assert not runs["radius"]["is_success"] and not runs["area"]["is_success"]
    for other in ("radius", "area"):  # the same physics
        assert runs[other]["envelopment"] == base["envelopment"]
    with pytest.raises(ValueError, match="success_radius"):
        make(success_radius=0.0)


def test_fuel_term_charges_the_fuel_that_evaluate_reports():
    """``fuel`` = -w_fuel sum(|thrust|) control_period: over an episode its sum is -w_fuel times
    the fuel [N s] that ``netcapture evaluate`` reports; 0 by default (w_fuel = 0)."""
    from agents import SMCPolicy

    env = make(scenario="paper-a", w_fuel=0.5, max_episode_steps=60)
    obs, _ = env.reset(seed=0)
    smc = SMCPolicy(action_map=env.unwrapped.config.actions)
    period = env.unwrapped.config.control_period
    fuel = charged = 0.0
    for _ in range(60):
        obs, reward, term, trunc, info = env.step(smc.act(obs))
        step_fuel = float(np.abs(info["thrust"]).sum()) * period
        assert info["reward_terms"]["fuel"] == pytest.approx(-0.5 * step_fuel, rel=1e-12)
        assert sum(info["reward_terms"].values()) == reward
        fuel += step_fuel
        charged += info["reward_terms"]["fuel"]
        if term or trunc:
            break
    assert fuel > 1.0  # the SMC closes the net from first contact (about 1 s) on
    assert charged == pytest.approx(-0.5 * fuel, rel=1e-12)
    env = make(scenario="paper-a")
    obs, _ = env.reset(seed=0)
    _, _, _, _, info = env.step(np.full(12, 3.0, np.float32))
    assert info["reward_terms"]["fuel"] == 0.0
    with pytest.raises(ValueError, match="w_fuel"):
        make(w_fuel=-1.0)


def test_spin_term_rewards_the_despin_after_first_contact():
    """``spin`` = w_spin (w_{t-1} - w_t), w the debris' spin rate, from first contact on; 0
    before it and by default (w_spin = 0)."""
    from agents import SMCPolicy
    from netcapture_env import OBS_SLICES

    env = make(scenario="paper-d", w_spin=2.0, max_episode_steps=40)
    obs, _ = env.reset(seed=0)
    smc = SMCPolicy(action_map=env.unwrapped.config.actions)
    om = OBS_SLICES["debris_omega"]
    prev = float(np.linalg.norm(obs[om].astype(float)))
    seen = 0
    for _ in range(40):
        obs, _, term, trunc, info = env.step(smc.act(obs))
        spin = float(np.linalg.norm(obs[om].astype(float)))
        term_spin = info["reward_terms"]["spin"]
        if info["first_contact_time"] < 0:
            assert term_spin == 0.0
        else:
            seen += 1
            # The observation is float32: its rounding (6e-8 relative of ~6 rad/s) bounds the
            # difference.
            assert term_spin == pytest.approx(2.0 * (prev - spin), abs=2.0 * 2 * 6.3 * 2**-23)
        prev = spin
        if term or trunc:
            break
    assert seen > 5
    env = make(scenario="paper-d")
    obs, _ = env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(12, np.float32))
    assert info["reward_terms"]["spin"] == 0.0


def test_vector_reset_mask_resets_only_its_envs() -> None:
    """``reset(options={"reset_mask": m})`` starts new episodes in the envs of m only; an empty
    mask (a worker's share of a sharded reset) changes nothing."""
    from netcapture_env import NetCaptureVectorEnv

    env = NetCaptureVectorEnv(num_envs=3, net_nodes=6, n_shapes=2)
    env.reset(seed=4)
    obs1, _, _, _, _ = env.step(np.full((3, 12), 0.5))
    same, info = env.reset(options={"reset_mask": np.zeros(3, dtype=bool)})
    np.testing.assert_array_equal(same, obs1)
    assert not info["_scenario"].any()
    part, info = env.reset(options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(part[[0, 2]], obs1[[0, 2]])
    assert not np.array_equal(part[1], obs1[1])
    assert info["_scenario"].tolist() == [False, True, False]
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.ones(4, dtype=bool)})
    # env indices or floats are not a mask (Gymnasium's vector envs take bools only): [0, 1, 1]
    # cast to bool would reset envs 1 and 2, and a NaN would read as True
    for not_a_mask in ([0, 1, 1], np.array([0.0, np.nan, 0.0])):
        with pytest.raises(ValueError, match=r"reset_mask.*bool array.*got dtype"):
            env.reset(options={"reset_mask": not_a_mask})
    np.testing.assert_array_equal(env.reset(options={"reset_mask": [False] * 3})[0], part)


def test_reset_options_it_does_not_read_are_named_not_silently_dropped() -> None:
    # options={"scenario": ...} does not choose the episode (the scenario is an env argument):
    # the env says so and goes on; SyncVectorEnv's masked reset, which hands "reset_mask" to
    # every env, passes quietly.
    env = NetCaptureEnv(**FAST, net_nodes=6)
    plain, _ = env.reset(seed=2)
    with pytest.warns(UserWarning, match=r"options \['scenario'\] are not NetCapture-v0's"):
        obs, info = env.reset(seed=2, options={"scenario": "paper-a"})
    np.testing.assert_array_equal(obs, plain)
    assert info["scenario"].startswith("random")
    with pytest.raises(ValueError, match="options: must be a dict or None"):
        env.reset(options="paper-a")  # type: ignore[arg-type]
    venv = NetCaptureVectorEnv(num_envs=2, **FAST, net_nodes=6)
    venv.reset(seed=0)
    with pytest.warns(UserWarning, match=r"options \['bogus'\]"):
        venv.reset(options={"bogus": 1, "reset_mask": np.array([True, False])})
    sync = gym.vector.SyncVectorEnv([lambda: make(net_nodes=6) for _ in range(2)])
    sync.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sync.reset(options={"reset_mask": np.array([False, True])})


def test_a_large_debris_library_shows_its_build_progress(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """From ``LIBRARY_PROGRESS_MIN`` shapes on the library's build shows a bar on stderr (a
    hundred shapes take most of a minute); below it, nothing. The threshold is lowered here so
    that two coarse shapes stand for a large library; grids of their own keep the cache out."""
    from netcapture_env import core

    monkeypatch.setattr(core, "LIBRARY_PROGRESS_MIN", 2)
    keys = set(core._MODEL_CACHE)
    try:
        core.get_model(1, 0.0041)
        assert "debris library" not in capsys.readouterr().err
        model = core.get_model(2, 0.0042)
        assert "debris library" in capsys.readouterr().err
        assert model.debris.mass.shape == (2,)
    finally:
        for k in set(core._MODEL_CACHE) - keys:
            del core._MODEL_CACHE[k]
