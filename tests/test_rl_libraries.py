"""Other RL libraries on the ids, unmodified (issue 26): TorchRL by id, single and batched, and
CleanRL's Gymnasium 1.x env pipeline.

TorchRL 0.15 probes ``gym.make`` with ``frameskip=`` and drops it when the constructor raises
Python's ``TypeError``, which our unknown keywords are; over a vector env it asks for autoreset mode
SAME_STEP or DISABLED (it prefers DISABLED and resets ended slots itself through ``reset_mask``).
Each rollout is replayed on the single Gymnasium env with the same actions: the library sees the
env's own numbers, not just data of the right shape.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cvtgym  # noqa: F401

torch = pytest.importorskip("torch")
torchrl_envs = pytest.importorskip("torchrl.envs")  # requirements.txt installs it (the [torchrl] extra)
from torchrl.envs.utils import check_env_specs  # noqa: E402

# ECE at a 5 s period: 39 steps an episode, so a 100-step rollout crosses two episode ends
SHORT = {"train_cycles": ["ECE"], "control_period_s": 5.0}


def _replay(env_id, actions, seed, **kw):
    """The single Gymnasium env driven by ``actions`` from ``reset(seed=seed)``: rewards and dones."""
    env = gym.make(env_id, **kw)
    env.reset(seed=seed)
    rewards, dones = [], []
    for a in actions:
        _, r, te, tr, _ = env.step(a)
        rewards.append(r)
        dones.append(te or tr)
        if te or tr:
            env.reset()
    return np.array(rewards), np.array(dones)


@pytest.fixture(autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize("env_id", ["cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2", "cvtgym/CVT-TC-LockUp-v2"])
def test_torchrl_gymenv_by_id_passes_its_checks_and_replays_the_env(env_id):
    env = torchrl_envs.GymEnv(f"cvtgym:{env_id}", **SHORT)
    check_env_specs(env)
    env.set_seed(0)
    td = env.rollout(100, break_when_any_done=False)
    assert td.batch_size == (100,) and int(td["next", "done"].sum()) == 2  # two whole ECE episodes ended
    actions = td["action"].numpy()
    assert actions.shape == (100, gym.make(env_id).action_space.shape[0])
    rewards, dones = _replay(env_id, actions, 0, **SHORT)
    np.testing.assert_array_equal(td["next", "done"].numpy()[:, 0], dones)
    np.testing.assert_allclose(td["next", "reward"].numpy()[:, 0], rewards, rtol=1e-6, atol=1e-6)  # float32


def test_torchrl_over_the_native_vector_env_in_disabled_mode():
    """One compiled batch for TorchRL: ``GymWrapper`` over ``make_vec(..., autoreset_mode="DISABLED")``;
    slot i seeded 0 + i replays the single env seeded i, across TorchRL's own resets."""
    n = 3
    venv = gym.make_vec("cvtgym/CVT-TC-v2", num_envs=n, vectorization_mode="vector_entry_point",
                        autoreset_mode="DISABLED", **SHORT)
    env = torchrl_envs.GymWrapper(venv)
    assert env.batch_size == (n,)
    check_env_specs(env)
    env.set_seed(0)
    td = env.rollout(100, break_when_any_done=False)
    assert td.batch_size == (n, 100) and int(td["next", "done"].sum()) == 2 * n
    for i in range(n):
        rewards, dones = _replay("cvtgym/CVT-TC-v2", td["action"][i].numpy(), i, **SHORT)
        np.testing.assert_array_equal(td["next", "done"][i].numpy()[:, 0], dones)
        np.testing.assert_allclose(td["next", "reward"][i].numpy()[:, 0], rewards, rtol=1e-6, atol=1e-6)


def test_torchrl_refuses_next_step_autoreset_and_the_readme_says_what_to_ask_for():
    venv = gym.make_vec("cvtgym/CVT-TC-v2", num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(RuntimeError, match="SAME_STEP or DISABLED"):
        torchrl_envs.GymWrapper(venv)
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert 'autoreset_mode="DISABLED"' in readme and "GymWrapper" in readme


@pytest.mark.slow
def test_torchrl_parallel_env_of_gymenv_by_id():
    """Several processes: TorchRL's own ParallelEnv over GymEnv by id (the README's multi-process form)."""
    from functools import partial

    env = torchrl_envs.ParallelEnv(2, partial(torchrl_envs.GymEnv, "cvtgym:cvtgym/CVT-TC-v2", **SHORT))
    try:
        check_env_specs(env)
        td = env.rollout(50, break_when_any_done=False)
        assert td.batch_size == (2, 50) and int(td["next", "done"].sum()) == 2
        assert torch.isfinite(td["next", "reward"]).all()
    finally:
        env.close()


def test_cleanrl_style_pipeline_on_the_id_with_the_gymnasium_1_fix():
    """CleanRL's ``ppo_continuous_action.py`` builds each env as ``gym.make(env_id)`` under
    FlattenObservation, RecordEpisodeStatistics, ClipAction, NormalizeObservation, an observation
    clip, NormalizeReward and a reward clip, in a SyncVectorEnv with SAME_STEP autoreset, and reads
    ``infos["final_info"]["episode"]``. On Gymnasium 1.x its observation clip needs the space as a
    third argument (the one change the README names); with it the id runs through the whole chain."""
    def make():
        env = gym.make("cvtgym:cvtgym/CVT-TC-v2", **SHORT)
        env = gym.wrappers.FlattenObservation(env)
        env = gym.wrappers.RecordEpisodeStatistics(env)
        env = gym.wrappers.ClipAction(env)
        env = gym.wrappers.NormalizeObservation(env)
        with pytest.raises(TypeError, match="observation_space"):  # CleanRL's two-argument call
            gym.wrappers.TransformObservation(env, lambda o: np.clip(o, -10, 10))  # type: ignore[call-arg]
        env = gym.wrappers.TransformObservation(env, lambda o: np.clip(o, -10, 10), env.observation_space)
        env = gym.wrappers.NormalizeReward(env, gamma=0.99)
        return gym.wrappers.TransformReward(env, lambda r: np.clip(r, -10, 10))

    envs = gym.vector.SyncVectorEnv([make, make], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    envs.reset(seed=1)
    returns = []
    for _ in range(80):
        _, r, _, _, infos = envs.step(envs.action_space.sample())
        assert np.isfinite(r).all() and np.all(np.abs(r) <= 10)
        if "final_info" in infos:
            over = np.nonzero(infos["final_info"]["_episode"])[0]
            returns += list(infos["final_info"]["episode"]["r"][over])
            assert list(infos["final_info"]["episode"]["l"][over]) == [39] * len(over)
    assert len(returns) == 4 and all(np.isfinite(returns))
    envs.close()
