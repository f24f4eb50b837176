"""Gymnasium faces: checkers on every registered id, determinism, pickling, bounds, bad actions,
episode-end flags."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import cvtgym
from cvtgym.envs.config import ConfigError, load_vehicle
from cvtgym.envs.env_config import load_env_config
from cvtgym.envs.physics import Powertrain
from cvtgym.envs.task import SlotSetup, TaskCore

CVTGYM_IDS = sorted(i for i in gym.registry if i.startswith("cvtgym/"))


def test_registry_has_the_five_ids():
    assert CVTGYM_IDS == sorted(cvtgym.ENV_IDS)
    assert set(CVTGYM_IDS) == {"cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2", "cvtgym/CVT-TC-LockUp-v2",
                               "cvtgym/CVT-TC-Launch-v2", "cvtgym/CVPST-Launch-v2"}


def test_the_lockup_id_has_the_clutch_as_a_second_action_on_every_face():
    from cvtgym.envs.sb3_vec import make_sb3_vec_env

    env = gym.make("cvtgym/CVT-TC-LockUp-v2")
    assert env.action_space.shape == (2,) and env.unwrapped.cfg.lockup == "agent"
    vec = gym.make_vec("cvtgym/CVT-TC-LockUp-v2", num_envs=2, vectorization_mode="vector_entry_point")
    assert vec.single_action_space.shape == (2,)
    venv = make_sb3_vec_env("cvtgym/CVT-TC-LockUp-v2", n_envs=2, seed=0)
    assert venv.action_space.shape == (2,)
    # closing the clutch at speed locks the converter: the same in the single env and the vector env
    obs, _ = env.reset(seed=0, options={"cycle": "EUDC"})
    for _ in range(60):
        obs, *_ = env.step(np.array([0.0, 1.0], dtype=np.float32))
    assert bool(env.unwrapped.core.state.locked[0])
    vec.close()
    venv.close()


@pytest.mark.parametrize("env_id", CVTGYM_IDS)
def test_gymnasium_check_env(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", CVTGYM_IDS)
def test_sb3_check_env(env_id):
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, warn=True)
    env.close()


def test_module_prefixed_id_works():
    env = gym.make("cvtgym:cvtgym/CVT-TC-v2")
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape


def _rollout(env_id, seed, steps=40, **kw):
    env = gym.make(env_id, **kw)
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed)
    out = [obs]
    rewards = []
    for _ in range(steps):
        obs, r, te, tr, inf = env.step(env.action_space.sample())
        out.append(obs)
        rewards.append(r)
        if te or tr:
            break
    return np.array(out), np.array(rewards), info


@pytest.mark.parametrize("env_id", ["cvtgym/CVT-TC-v2", "cvtgym/CVPST-Launch-v2"])
def test_same_seed_same_rollout(env_id):
    a_obs, a_r, a_info = _rollout(env_id, 123, randomize=True)
    b_obs, b_r, b_info = _rollout(env_id, 123, randomize=True)
    c_obs, _, c_info = _rollout(env_id, 124, randomize=True)
    np.testing.assert_array_equal(a_obs, b_obs)
    np.testing.assert_array_equal(a_r, b_r)
    assert a_info == b_info
    assert a_info != c_info


def test_pickle_round_trip_continues_identically():
    env = gym.make("cvtgym/CVPST-v2")
    env.reset(seed=5, options={"cycle": "ECE"})
    for _ in range(30):
        env.step(np.array([0.3], dtype=np.float32))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(10):
        a = env.step(np.array([-0.5], dtype=np.float32))
        b = clone.step(np.array([-0.5], dtype=np.float32))
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4]


def test_hundred_thousand_random_steps_stay_finite_and_in_bounds():
    """100,000 env-steps of uniformly random actions through the core the single env uses
    (1,000 slots x 100 control steps, both drivelines, random cycles, randomised cars)."""
    rng = np.random.default_rng(0)
    for tx, cycles in (("cvt-tc", ["US06", "WLTC", "ECE"]), ("cvpst", ["ARTEMIS-MOTORWAY-150", "UDDS", "EUDC"])):
        cfg = load_env_config("default", randomize=True, lockup="agent" if tx == "cvt-tc" else "never",
                              control="ratio+throttle" if tx == "cvpst" else "ratio")
        pt = Powertrain(load_vehicle(cfg.vehicle), tx)
        n = 500
        core = TaskCore(pt, cfg, "cycle", n)
        from cvtgym.envs.physics import load_cycle
        from cvtgym.envs.task import draw_setup

        loaded = {c: load_cycle(c) for c in cycles}
        setups = [draw_setup(cfg, pt, "cycle", rng, {"cycle": loaded[cycles[i % 3]]}) for i in range(n)]
        core.reset_slots(np.ones(n, dtype=bool), setups)
        for _ in range(100):
            obs, reward, term, trunc, info = core.step(rng.uniform(-1, 1, (n, core.action_dim)))
            assert obs.dtype == np.float32
            assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
            assert np.all(obs >= core.obs_low) and np.all(obs <= core.obs_high)
            assert not np.any(term & trunc)
            done = term | trunc
            if done.any():
                core.reset_slots(done, [draw_setup(cfg, pt, "cycle", rng, {"cycle": loaded[cycles[2]]})
                                        for _ in range(int(done.sum()))])


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.floats(-1.0, 1.0, width=32), min_size=5, max_size=25), st.integers(0, 2**16))
def test_single_env_observations_in_bounds_for_any_actions(actions, seed):
    env = gym.make("cvtgym/CVPST-v2")
    obs, _ = env.reset(seed=seed)
    assert env.observation_space.contains(obs)
    for a in actions:
        obs, r, te, tr, _ = env.step(np.array([a], dtype=np.float32))
        assert env.observation_space.contains(obs)
        assert np.isfinite(r)
        if te or tr:
            break


@pytest.mark.parametrize(
    "action,msg",
    [
        (np.array([np.nan], dtype=np.float32), "NaN or inf"),
        (np.array([np.inf], dtype=np.float32), "NaN or inf"),
        (np.array([0.1, 0.2], dtype=np.float32), r"shape \(2,\); expected \(1,\) in"),
        ("fast", "not numeric"),
    ],
)
def test_bad_actions_raise_value_error(action, msg):
    env = gym.make("cvtgym/CVT-TC-v2").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=msg):
        env.step(action)


def test_cycle_end_is_truncated_not_terminated():
    env = gym.make("cvtgym/CVT-TC-v2")
    env.reset(seed=0, options={"cycle": "ECE"})
    flags = []
    for _ in range(400):
        _, _, te, tr, info = env.step(np.zeros(1, dtype=np.float32))
        flags.append((te, tr))
        if te or tr:
            break
    assert flags[-1] == (False, True)
    assert len(flags) == 195
    assert info["within_2kmh_frac"] >= 0.99
    assert 5.0 < info["fuel_l_per_100km"] < 15.0
    assert set(info) >= {"fuel_l_per_100km", "fuel_g", "distance_m", "trace_rmse_kmh", "within_2kmh_frac"}


def test_launch_end_is_truncated_after_its_duration():
    env = gym.make("cvtgym/CVT-TC-Launch-v2")
    env.reset(seed=0)
    steps = 0
    while True:
        _, r, te, tr, info = env.step(np.ones(1, dtype=np.float32))
        steps += 1
        assert r > -1.0
        if te or tr:
            break
    assert (te, tr) == (False, True) and steps == 20
    assert info["distance_m"] > 300.0


def test_a_lost_trace_is_flagged_and_charged_not_ended():
    """v2: braking off the trace with the pedals ends no episode; every second off it is charged (O(1)
    per step), and the episode is truncated at the cycle's end."""
    env = gym.make("cvtgym/CVPST-v2", control="ratio+throttle")
    env.reset(seed=0, options={"cycle": "EUDC"})
    steps, worst = 0, 0.0
    while True:
        _, r, te, tr, info = env.step(np.array([0.0, -1.0], dtype=np.float32))  # full brake
        steps += 1
        worst = min(worst, r)
        if te or tr:
            break
    assert (te, tr) == (False, True) and steps == 400
    assert info["trace_lost"] is True and info["within_2kmh_frac"] < 0.2  # (the trace stands still 20 s at each end)
    assert -100.0 < worst < -10.0  # the tracking and distance terms per step: O(10) g, no lump
    assert info["distance_charge_g"] > 0.5 * 3.0 * 0.036 * 6900  # about the trace's 6.9 km at its distance price


def test_protection_layer_bounds_the_rate_and_charges_nothing():
    """Always toward overdrive: the input-shaft floor takes over once the car moves (EUDC, 1 s
    periods); at 100 km/h (step 300) always toward low: the rev ceiling takes over and keeps the
    engine at the limiter's onset (v1 switched at 1.01 x the limit and let it sit in the limiter)."""
    env = gym.make("cvtgym/CVT-TC-v2")
    env.reset(seed=0, options={"cycle": "EUDC"})
    core = env.unwrapped.core
    floor, rev = [], []
    for k in range(330):
        _, r, _, _, info = env.step(np.full(1, -1.0 if k < 300 else 1.0, dtype=np.float32))
        assert r == pytest.approx(info["reward_terms"]["fuel"] + info["reward_terms"]["tracking"])
        (floor if k < 300 else rev).append(info["protection_frac"])
        if k >= 305:
            assert core.state.engine_speed_radps[0] < 1.005 * core.pt.engine.max_speed_radps
    assert max(floor) > 0.0 and min(rev[2:]) > 0.0


def test_lockup_agent_and_ratio_target_modes():
    env = gym.make("cvtgym/CVT-TC-v2", lockup="agent", action_mode="ratio_target")
    assert env.action_space.shape == (2,)
    env.reset(seed=0, options={"cycle": "EUDC"})
    locked = []
    for _ in range(150):
        obs, *_ = env.step(np.array([-1.0, 1.0], dtype=np.float32))
        locked.append(obs[env.unwrapped.observation_names.index("coupling_locked")])
    assert max(locked) == 1.0


@pytest.mark.parametrize("make", [
    lambda kw: gym.make("cvtgym/CVT-TC-v2", **kw),
    lambda kw: gym.make("cvtgym:cvtgym/CVPST-v2", **kw),
    lambda kw: gym.make_vec("cvtgym/CVT-TC-v2", num_envs=2, vectorization_mode="vector_entry_point", **kw),
    lambda kw: __import__("cvtgym.envs.sb3_vec", fromlist=["x"]).make_sb3_vec_env("cvtgym/CVT-TC-v2", 2, **kw),
], ids=["single", "module-prefixed", "vector", "sb3"])
def test_an_unknown_constructor_keyword_is_a_type_error_as_python_raises(make):
    """Tools probe ``gym.make`` with optional keywords and drop the ones that raise ``TypeError``
    (TorchRL's GymEnv passes ``frameskip``); ours says so as Python does, with a suggestion, and is
    still a ConfigError for the CLI's one line. A config file's unknown key stays a ConfigError."""
    with pytest.raises(TypeError, match=r"__init__\(\) got an unexpected keyword argument 'frameskip'; valid: ") as e:
        make({"frameskip": 4})
    assert isinstance(e.value, ConfigError) and "\n" not in str(e.value)
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'preveiw_s' \(did you mean 'preview_s'\?\)"):
        make({"preveiw_s": 3})


def test_a_config_files_unknown_key_is_a_config_error_not_a_type_error(tmp_path):
    bad = tmp_path / "env.yaml"
    bad.write_text("frameskip: 4\n")
    with pytest.raises(ConfigError, match=r"env\.yaml: unknown key 'frameskip'") as e:
        gym.make("cvtgym/CVT-TC-v2", config=str(bad))
    assert not isinstance(e.value, TypeError)


def test_preview_horizon_changes_the_observation():
    env = gym.make("cvtgym/CVT-TC-v2", preview_s=10)
    assert env.observation_space.shape == (23,)
    assert len(env.unwrapped.observation_names) == 23


def test_bad_env_config_is_refused_with_a_suggestion():
    with pytest.raises(ConfigError, match=r"unexpected keyword argument 'contol_period_s' "
                                          r"\(did you mean 'control_period_s'\?\)"):
        gym.make("cvtgym/CVT-TC-v2", contol_period_s=0.5)
    with pytest.raises(ConfigError, match=r"reward\.fule \(did you mean 'fuel'\?\)"):
        gym.make("cvtgym/CVT-TC-v2", reward={"fule": 2.0})
    with pytest.raises(ConfigError, match=r"control_period_s = 0\.15 must be a whole number of physics_dt_s = 0\.02"):
        gym.make("cvtgym/CVT-TC-v2", control_period_s=0.15, physics_dt_s=0.02)
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['cycel'\]"):
        gym.make("cvtgym/CVT-TC-v2").reset(options={"cycel": "ECE"})


def test_control_period_is_configurable():
    env = gym.make("cvtgym/CVT-TC-v2", control_period_s=0.1)
    env.reset(seed=0, options={"cycle": "ECE"})
    for _ in range(10):
        env.step(np.zeros(1, dtype=np.float32))
    assert env.unwrapped.core.state.t_s[0] == pytest.approx(1.0)


def test_training_cycles_sampled_and_synthetic_option():
    env = gym.make("cvtgym/CVT-TC-v2")
    names = {env.reset(seed=s)[1]["cycle"] for s in range(12)}
    assert len(names) >= 3
    _, info = env.reset(seed=1, options={"cycle": "synthetic"})
    assert info["cycle"] == "synthetic"


def test_rgb_array_render():
    env = gym.make("cvtgym/CVT-TC-v2", render_mode="rgb_array")
    env.reset(seed=0, options={"cycle": "ECE"})
    for _ in range(20):
        env.step(np.zeros(1, dtype=np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5.0


def test_task_core_rejects_automatic():
    with pytest.raises(ValueError, match="needs a CVT"):
        TaskCore(Powertrain(load_vehicle("thesis"), "automatic"), load_env_config(), "cycle", 1)


def test_slot_setup_count_checked():
    core = TaskCore(Powertrain(load_vehicle("thesis"), "cvt-tc"), load_env_config(), "launch", 2)
    with pytest.raises(ValueError, match="2 slots but 1 setups"):
        core.reset_slots(np.ones(2, dtype=bool), [SlotSetup(None, 1300.0, 0.0, 0.0, 0.3)])
