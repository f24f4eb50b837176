"""Distillation (cvtgym distill, DAgger from the MPC) and RL fine-tuning from a distilled policy
(cvtgym train --init): a tiny run end to end, its files, resume, loading and refusals."""

from __future__ import annotations

import json
import os
import pickle

import gymnasium as gym
import numpy as np
import pytest

import cvtgym  # noqa: F401
from cvtgym.agents.cli import main
from cvtgym.agents.dagger import round_episodes, student_net
from cvtgym.agents.distill import distill, load_distill_config
from cvtgym.agents.evaluation import SavedAgent, evaluate
from cvtgym.agents.train import train
from cvtgym.envs.config import ConfigError

ENV = "cvtgym/CVT-TC-v2"
# a coarse, short-horizon MPC on ECE alone: seconds, not minutes
TINY = """
default:
  teacher: baseline:mpc@2
  teacher_kwargs: {n_bins: 12, n_actions: 5, late_actions: 3}
  rounds: 2
  episodes: {ECE: 1}
  policy_kwargs: {net_arch: [16, 16], activation_fn: tanh, log_std_init: -1.61}
  fit: {epochs: 3, batch_size: 64, learning_rate: 1.0e-3}
  validation_cycles: [EUDC]
  workers: 1
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("distill")
    cfg = root / "tiny.yaml"
    cfg.write_text(TINY)
    before = os.environ.get("CVTGYM_PROGRESS")
    res = distill(ENV, root / "run", config=cfg, command="test")
    # labels collected in this process (one worker) leave the caller's progress setting as it was
    # (they once set CVTGYM_PROGRESS=0 for good, and every later progress line in the process vanished)
    assert os.environ.get("CVTGYM_PROGRESS") == before
    return root, cfg, res


def test_a_run_writes_its_rounds_and_a_bundle_any_loader_takes(tiny):
    root, _, res = tiny
    run = root / "run"
    assert res["rounds"] == 2 and len(res["validation_fuel"]) == 2
    for name in ("config.yaml", "command.txt", "versions.json", "rounds.json", "data/round_0.npz", "data/round_1.npz",
                 "checkpoints/model_round_1.zip", "checkpoints/vecnormalize_round_1.pkl", "final/model.zip",
                 "final/vecnormalize.pkl", "final/meta.json"):
        assert (run / name).is_file(), name
    meta = json.loads((run / "final" / "meta.json").read_text())
    assert meta["kind"] == "distilled" and meta["algo"] == "dagger" and meta["sb3_class"] == "ppo"
    assert meta["teacher"] == "baseline:mpc@2" and meta["teacher_horizon_s"] == 2.0 and meta["rounds"] == 2
    assert meta["train_cycles"] == ["ECE"] and meta["data"]["samples"] == 2 * 195
    # evaluate takes it like any saved agent and reproduces the validation recorded at save time
    out = evaluate(str(run / "final" / "model.zip"), ENV, ["EUDC"], with_optimum=False, progress=False)
    assert out["EUDC"]["fuel_g"] == pytest.approx(meta["metrics"]["EUDC"]["fuel_g"], rel=1e-9)
    # and so does SB3's own loader
    from stable_baselines3 import PPO

    assert isinstance(PPO.load(str(run / "final" / "model.zip"), device="cpu"), PPO)


def test_the_numpy_student_is_the_saved_models_deterministic_action(tiny):
    root, _, _ = tiny
    run = root / "run"
    env = gym.make(ENV, action_mode="ratio_rate")
    agent = SavedAgent(run / "final" / "model.zip", env)
    net = student_net(agent.model, agent.vecnorm, "tanh")
    with np.load(run / "data" / "round_1.npz") as z:
        obs = z["obs"]
    a_sb3, _ = agent.predict(obs)
    np.testing.assert_allclose(net(obs), a_sb3, atol=2e-6)


def test_round_0_is_the_teacher_driving_and_round_1_the_student_of_round_0(tiny):
    root, _, _ = tiny
    run = root / "run"
    with np.load(run / "data" / "round_0.npz") as z:
        np.testing.assert_array_equal(z["actions"], z["labels"])
    with np.load(run / "data" / "round_1.npz") as z:
        obs, actions, labels = z["obs"], z["actions"], z["labels"]
    with open(run / "checkpoints" / "vecnormalize_round_0.pkl", "rb") as fh:
        vecnorm = pickle.load(fh)
    from stable_baselines3 import PPO

    net = student_net(PPO.load(str(run / "checkpoints" / "model_round_0.zip"), device="cpu"), vecnorm, "tanh")
    np.testing.assert_array_equal(actions, net(obs))
    assert not np.array_equal(actions, labels)  # the student is not (yet) the teacher


def test_a_resumed_run_equals_an_uninterrupted_one(tiny, tmp_path):
    root, cfg, _ = tiny
    distill(ENV, tmp_path / "run", config=cfg, rounds=1, command="test")
    assert not (tmp_path / "run" / "data" / "round_1.npz").exists()
    distill(ENV, tmp_path / "run", resume=True, rounds=2)
    for k in (0, 1):
        with np.load(root / "run" / "data" / f"round_{k}.npz") as a, np.load(tmp_path / "run" / "data" /
                                                                              f"round_{k}.npz") as b:
            np.testing.assert_array_equal(a["obs"], b["obs"])
            np.testing.assert_array_equal(a["actions"], b["actions"])
    one = json.loads((root / "run" / "final" / "meta.json").read_text())["metrics"]
    two = json.loads((tmp_path / "run" / "final" / "meta.json").read_text())["metrics"]
    assert one == two


def test_episodes_of_a_round_nominal_first_then_randomised_and_seeded():
    cfg = {"episodes": {"ECE": 3, "synthetic": 2}, "randomize": True}
    eps = round_episodes(cfg, 0, 1)
    assert [(e.cycle, e.randomize) for e in eps] == [("ECE", False), ("ECE", True), ("ECE", True),
                                                    ("synthetic", True), ("synthetic", True)]
    assert len({e.seed for e in eps}) == 5 and eps == round_episodes(cfg, 0, 1) and eps != round_episodes(cfg, 0, 2)
    assert not any(e.randomize for e in round_episodes({**cfg, "randomize": False}, 0, 0))


@pytest.mark.parametrize("text, message", [
    ("default: {rounds: 2, teacherr: baseline:mpc}", "unknown key 'teacherr'"),
    ("default: {teacher: baseline:optimum}", "cannot label the states a student visits"),
    ("default: {teacher: baseline:mpc@x}", "the horizon after '@'"),
    ("default: {episodes: {ECEE: 1}}", "unknown cycle 'ECEE'"),
    ("default: {episodes: {ECE: 0}}", "every count is 0"),
    ("default: {fit: {loss: huber}}", "fit.loss = 'huber'"),
    ("default: {teacher: baseline:ool-economy, teacher_kwargs: {n_bins: 30}}", "has none"),
    ("default: {env: {randomize: true}}", "set randomize at the top level"),
    ("default: {validation_cycles: [US06]}", "a test cycle must never select a checkpoint"),
    ("", "sets nothing"),
])
def test_a_bad_config_is_refused_in_one_line_before_any_label(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as err:
        load_distill_config(ENV, path)
    assert "\n" not in str(err.value)


def test_the_cli_needs_an_env_and_an_out_and_names_the_flag(tmp_path, capsys):
    assert main(["distill", "--out", str(tmp_path / "r")]) == 2
    assert "distill needs --env and --out" in capsys.readouterr().err
    assert main(["distill", "--resume", str(tmp_path / "r"), "--force"]) == 2
    assert "give one" in capsys.readouterr().err
    assert main(["distill", "--env", ENV, "--out", str(tmp_path / "r"), "--rounds", "0"]) == 2
    assert "--rounds 0" in capsys.readouterr().err


FINE = """
default:
  n_envs: 4
  total_timesteps: {total}
  learning_rate: 1.0e-3
  n_steps: 16
  batch_size: 32
  n_epochs: 1
  policy_kwargs: {{net_arch: [16, 16], activation_fn: tanh, log_std_init: -2.3}}
  critic_warmup_steps: 64
  anchor_coef: 1.0
  checkpoint_every: 64
  eval_every: 64
  validation_cycles: [EUDC]
  env: {{randomize: true, action_mode: ratio_rate, train_cycles: [ECE]}}
"""


def _fine_config(tmp_path, total):
    path = tmp_path / "fine.yaml"
    path.write_text(FINE.format(total=total))
    return path


def _actor_state(model):
    pol = model.policy
    return {k: v.clone() for k, v in pol.state_dict().items() if "policy_net" in k or "action_net" in k}


def test_fine_tuning_warms_the_critic_first_keeps_the_statistics_and_says_what_it_is(tiny, tmp_path):
    import torch
    from stable_baselines3 import PPO

    root, _, _ = tiny
    init = str(root / "run" / "final" / "model.zip")
    start = PPO.load(init, device="cpu")
    train("ppo", ENV, tmp_path / "warm", config=_fine_config(tmp_path, 64), progress_bar=False, init=init)
    warm = PPO.load(str(tmp_path / "warm" / "final" / "model.zip"), device="cpu")
    for k, v in _actor_state(start).items():  # the warm-up: the actor as it was, the critic learnt
        torch.testing.assert_close(warm.policy.state_dict()[k], v)
    assert not torch.equal(warm.policy.value_net.weight, start.policy.value_net.weight)
    assert float(warm.policy.log_std.detach()[0]) == pytest.approx(-2.3)
    assert not (tmp_path / "warm" / "best").exists()  # no best/ of a policy that is still the init's
    train("ppo", ENV, tmp_path / "on", config=_fine_config(tmp_path, 192), progress_bar=False, init=init)
    on = PPO.load(str(tmp_path / "on" / "final" / "model.zip"), device="cpu")
    assert any(not torch.equal(on.policy.state_dict()[k], v) for k, v in _actor_state(start).items())
    # the init's observation statistics, frozen through training
    with open(root / "run" / "final" / "vecnormalize.pkl", "rb") as fh:
        before = pickle.load(fh).obs_rms
    with open(tmp_path / "on" / "final" / "vecnormalize.pkl", "rb") as fh:
        after = pickle.load(fh).obs_rms
    np.testing.assert_array_equal(before.mean, after.mean)
    np.testing.assert_array_equal(before.var, after.var)
    meta = json.loads((tmp_path / "on" / "final" / "meta.json").read_text())
    assert meta["kind"] == "fine-tuned" and meta["init"] == init and meta["init_kind"] == "distilled"
    assert meta["init_teacher"] == "baseline:mpc@2" and meta["anchor_coef"] == 1.0


def test_fine_tuning_refuses_another_network_another_algorithm_and_init_on_resume(tiny, tmp_path, capsys):
    root, _, _ = tiny
    init = str(root / "run" / "final" / "model.zip")
    cfg = _fine_config(tmp_path, 64)
    cfg.write_text(cfg.read_text().replace("[16, 16]", "[32, 32]"))
    with pytest.raises(ValueError, match="its policy network differs"):
        train("ppo", ENV, tmp_path / "a", config=cfg, progress_bar=False, init=init)
    assert main(["train", "--algo", "sac", "--env", ENV, "--out", str(tmp_path / "b"), "--init", init]) == 2
    assert "fine-tuning setting of PPO" in capsys.readouterr().err
    assert main(["train", "--resume", str(tmp_path / "b"), "--init", init]) == 2
    assert "leave --init out" in capsys.readouterr().err
