"""Vector faces: parity with the single env over a whole cycle, autoreset contracts, fresh arrays."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import cvtgym  # noqa: F401
from cvtgym.envs.sb3_vec import CvtSb3VecEnv, make_sb3_vec_env

METRICS = ("fuel_l_per_100km", "fuel_g", "distance_m", "trace_rmse_kmh", "within_2kmh_frac")


def _actions(n, k, rng):
    return rng.uniform(-1, 1, (n, 1)).astype(np.float32)


@pytest.mark.parametrize("env_id,cycle", [("cvtgym/CVT-TC-v2", "ECE"), ("cvtgym/CVPST-v2", "ECE"),
                                          ("cvtgym/CVPST-Launch-v2", None)])
def test_vector_slot_equals_single_env_over_a_whole_episode(env_id, cycle):
    opts = {"cycle": cycle} if cycle else None
    n, seeds = 3, [11, 22, 33]
    vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", randomize=True,
                       autoreset_mode=AutoresetMode.SAME_STEP)
    obs, _ = vec.reset(seed=seeds, options=opts)
    singles = [gym.make(env_id, randomize=True) for _ in range(n)]
    s_obs = [e.reset(seed=s, options=opts)[0] for e, s in zip(singles, seeds, strict=True)]
    for i in range(n):
        np.testing.assert_array_equal(obs[i], s_obs[i])
    rng = np.random.default_rng(0)
    for _ in range(400):
        a = _actions(n, 1, rng)
        obs, r, te, tr, info = vec.step(a)
        for i, e in enumerate(singles):
            so, sr, ste, strr, sinf = e.step(a[i])
            assert (te[i], tr[i]) == (ste, strr)
            assert r[i] == pytest.approx(sr, rel=1e-12, abs=1e-12)
            if ste or strr:
                np.testing.assert_array_equal(info["final_obs"][i], so)
                for k in METRICS:
                    assert info["final_info"][k][i] == pytest.approx(sinf[k], rel=1e-12)
            else:
                np.testing.assert_array_equal(obs[i], so)
        if (te | tr).all():
            break
    assert (te | tr).all()


def test_sb3_adapter_equals_single_env():
    venv = CvtSb3VecEnv(2, "cvtgym/CVT-TC-v2")
    venv.seed(5)
    venv.set_options({"cycle": "ECE"})
    obs = venv.reset()
    single = gym.make("cvtgym/CVT-TC-v2")
    so, _ = single.reset(seed=6, options={"cycle": "ECE"})
    np.testing.assert_array_equal(obs[1], so)
    rng = np.random.default_rng(1)
    for _ in range(300):
        a = _actions(2, 1, rng)
        obs, r, d, infos = venv.step(a)
        so, sr, ste, strr, sinf = single.step(a[1])
        assert d[1] == (ste or strr)
        assert r[1] == pytest.approx(sr, rel=1e-6)
        if d[1]:
            np.testing.assert_array_equal(infos[1]["terminal_observation"], so)
            assert infos[1]["TimeLimit.truncated"] is (strr and not ste)
            assert infos[1]["fuel_g"] == pytest.approx(sinf["fuel_g"])
            break
        np.testing.assert_array_equal(obs[1], so)
    assert d[1]


FULL_PEDAL = np.ones((2, 1), dtype=np.float32)


def _launch_to_its_end(mode=None):
    """Two launch cars at full pedal through their whole 20-step episode, in autoreset ``mode``
    (the default when None): the vector env and its last step's returns."""
    kw = {} if mode is None else {"autoreset_mode": mode}
    vec = gym.make_vec("cvtgym/CVT-TC-Launch-v2", num_envs=2, vectorization_mode="vector_entry_point", **kw)
    assert vec.metadata["autoreset_mode"] == AutoresetMode[mode or "NEXT_STEP"]
    vec.reset(seed=0)
    for _ in range(20):
        last = vec.step(FULL_PEDAL)
    return vec, last


def test_same_step_autoreset_contract():
    vec, (obs, r, te, tr, info) = _launch_to_its_end("SAME_STEP")
    assert tr.all() and not te.any()
    assert info["_final_obs"].all() and info["final_obs"].shape == obs.shape
    # the returned observation is the new episode's first: the car stands still again
    assert np.all(obs[:, 0] == 0.0) and np.all(info["final_obs"][:, 0] > 0.5)
    obs2, r2, te2, tr2, _ = vec.step(FULL_PEDAL)
    assert not (te2 | tr2).any() and np.all(r2 > 0)


def test_next_step_autoreset_contract_is_the_default():
    vec, (obs, r, te, tr, info) = _launch_to_its_end()
    assert tr.all() and obs[0, 0] > 0.5 and "final_obs" not in info
    obs2, r2, te2, tr2, _ = vec.step(FULL_PEDAL)  # the reset step: action ignored
    assert np.all(r2 == 0.0) and not (te2 | tr2).any() and np.all(obs2[:, 0] == 0.0)


def test_disabled_autoreset_contract_resets_only_what_the_caller_asks():
    """DISABLED (TorchRL's preferred mode): step never resets; ``reset(options={"reset_mask": m})``
    starts the masked slots over and leaves the others where they are; an ended slot stepped again
    without that reset is refused in one line."""
    vec, (obs, r, te, tr, info) = _launch_to_its_end("DISABLED")
    a = FULL_PEDAL
    assert tr.all() and "final_obs" not in info and np.all(obs[:, 0] > 0.5)  # the last observation, not a reset
    with pytest.raises(ValueError, match=r"slot\(s\) \[0, 1\] ended and were not reset: with autoreset_mode "
                                         r"DISABLED, call reset\(options=\{'reset_mask': mask\}\) first"):
        vec.step(a)
    obs2, info2 = vec.reset(options={"reset_mask": np.array([True, False])})
    assert obs2[0, 0] == 0.0 and obs2[1, 0] == obs[1, 0] and list(info2["_cycle"]) == [True, False]
    with pytest.raises(ValueError, match=r"slot\(s\) \[1\] ended"):
        vec.step(a)
    vec.reset(options={"reset_mask": np.array([False, True])})
    _, r3, te3, tr3, _ = vec.step(a)
    assert not (te3 | tr3).any() and np.all(r3 > 0)


def test_vector_returns_fresh_arrays_and_batched_infos():
    vec = gym.make_vec("cvtgym/CVPST-v2", num_envs=3, vectorization_mode="vector_entry_point")
    o1, info0 = vec.reset(seed=1, options={"cycle": "EUDC"})
    assert info0["_cycle"].all() and list(info0["cycle"]) == ["EUDC"] * 3
    a = np.zeros((3, 1), dtype=np.float32)
    o2, r2, te2, tr2, i2 = vec.step(a)
    o3, r3, te3, tr3, i3 = vec.step(a)
    for x, y in ((o1, o2), (o2, o3), (r2, r3), (te2, te3), (tr2, tr3)):
        assert not np.shares_memory(x, y)
    assert i2["reward_terms"]["fuel"].shape == (3,) and i2["_reward_terms"].all()


def test_vector_bad_input():
    vec = gym.make_vec("cvtgym/CVT-TC-v2", num_envs=2, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or inf"):
        vec.step(np.array([[0.0], [np.nan]], dtype=np.float32))
    with pytest.raises(ValueError, match=r"shape \(3, 1\); expected \(2, 1\)"):
        vec.step(np.zeros((3, 1), dtype=np.float32))
    with pytest.raises(ValueError, match="got 3 seeds for 2 envs"):
        vec.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="num_envs = 0"):
        gym.make_vec("cvtgym/CVT-TC-v2", num_envs=0, vectorization_mode="vector_entry_point")


def test_max_episode_steps_is_enforced_by_the_vector_env():
    vec = gym.make_vec("cvtgym/CVT-TC-v2", num_envs=2, vectorization_mode="vector_entry_point",
                       max_episode_steps=5)
    vec.reset(seed=0, options={"cycle": "EUDC"})
    for _ in range(5):
        _, _, te, tr, _ = vec.step(np.zeros((2, 1), dtype=np.float32))
    assert tr.all() and not te.any()


def test_sb3_vec_env_api_and_monitor():
    from stable_baselines3.common.env_checker import check_env  # noqa: F401
    from stable_baselines3.common.vec_env import VecMonitor

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        venv = make_sb3_vec_env("cvtgym/CVT-TC-Launch-v2", n_envs=2, seed=3)
    assert isinstance(venv, VecMonitor)
    assert venv.get_attr("render_mode") == [None, None]
    assert venv.env_is_wrapped(gym.Wrapper) == [False, False]
    assert venv.env_method("render") == [None, None]
    assert venv.get_attr("cfg")[0].control_period_s == 1.0
    with pytest.raises(AttributeError, match="valid: cycle"):
        venv.get_attr("mass")
    venv.reset()
    for _ in range(20):
        _, _, dones, infos = venv.step(np.ones((2, 1), dtype=np.float32))
    assert dones.all() and "episode" in infos[0] and infos[0]["episode"]["l"] == 20


def test_sb3_ppo_learns_a_few_steps_on_the_native_vec_env():
    from stable_baselines3 import PPO

    venv = make_sb3_vec_env("cvtgym/CVT-TC-Launch-v2", n_envs=4, seed=0)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(128)
    assert model.num_timesteps >= 128


def test_gymnasium_vector_wrappers_accept_the_default_vector_env():
    """Gymnasium's stateful vector wrappers refuse anything but NEXT_STEP autoreset; ours is the
    default. Episodes end and restart through the wrappers (a 20 s launch: 20 steps, then the
    reset step)."""
    from gymnasium.wrappers.vector import NormalizeObservation, NormalizeReward, RecordEpisodeStatistics

    vec = gym.make_vec("cvtgym/CVT-TC-Launch-v2", num_envs=2, vectorization_mode="vector_entry_point")
    env = RecordEpisodeStatistics(NormalizeReward(NormalizeObservation(vec)))
    obs, _ = env.reset(seed=0)
    ends = 0
    for _ in range(450):
        obs, r, te, tr, info = env.step(np.ones((2, 1), dtype=np.float32))
        assert np.isfinite(obs).all() and np.isfinite(r).all()
        ends += int((te | tr).sum())
    assert ends == 2 * (450 // 21) and len(env.return_queue) == ends
