"""Training pipeline: smoke runs per algorithm, normalisation round trip, kill-and-resume."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pytest

import cvtgym  # noqa: F401
from cvtgym.agents.cli import main
from cvtgym.agents.evaluation import SavedAgent, evaluate
from cvtgym.agents.sb3_config import load_agent_config
from cvtgym.agents.train import train
from cvtgym.envs.config import ConfigError

SMOKE = """
default:
  n_envs: {n_envs}
  total_timesteps: {total}
  policy: MlpPolicy
  {algo_keys}
  policy_kwargs: {{net_arch: [32, 32], activation_fn: tanh}}
  normalize: {{norm_obs: true, norm_reward: {norm_reward}}}
  checkpoint_every: {ckpt}
  eval_every: 100000
  validation_cycles: [ECE]
  env: {{randomize: true, train_cycles: [ECE]}}
"""
ALGO_KEYS = {
    "ppo": "n_steps: 32\n  batch_size: 128\n  n_epochs: 1",
    "sac": "learning_starts: 64\n  batch_size: 64\n  buffer_size: 5000",
    "td3": "learning_starts: 64\n  batch_size: 64\n  buffer_size: 5000",
}


def _config(tmp_path, algo, total=512, ckpt=256, n_envs=4):
    path = tmp_path / f"{algo}.yaml"
    path.write_text(SMOKE.format(n_envs=n_envs, total=total, algo_keys=ALGO_KEYS[algo], ckpt=ckpt,
                                 norm_reward="true" if algo == "ppo" else "false"))
    return path


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_smoke_train_each_algorithm(tmp_path, algo):
    res = train(algo, "cvtgym/CVT-TC-v2", tmp_path / "run", config=_config(tmp_path, algo), progress_bar=False)
    assert res["num_timesteps"] >= 512
    run = tmp_path / "run"
    for name in ("config.yaml", "command.txt", "versions.json", "final/model.zip", "final/vecnormalize.pkl",
                 "final/meta.json", "checkpoints/model_256.zip", "checkpoints/vecnormalize_256.pkl"):
        assert (run / name).is_file(), name
    versions = json.loads((run / "versions.json").read_text())
    assert versions["algo"] == algo and len(versions["env_config_hash"]) == 12
    assert list(run.glob("tb/session_0/events.out.tfevents.*"))


def test_saved_agent_round_trip_and_recorded_metrics(tmp_path):
    train("ppo", "cvtgym/CVT-TC-v2", tmp_path / "run", config=_config(tmp_path, "ppo"), progress_bar=False)
    final = tmp_path / "run" / "final"
    meta = json.loads((final / "meta.json").read_text())
    # evaluating the saved bundle reproduces the metrics recorded at save time
    res = evaluate(str(final / "model.zip"), "cvtgym/CVT-TC-v2", ["ECE"], with_optimum=False)
    assert res["ECE"]["fuel_g"] == pytest.approx(meta["metrics"]["ECE"]["fuel_g"], rel=1e-9)
    # the normalisation statistics are applied on load (in the env the run trained in: the smoke
    # config's env settings are merged over ppo.yaml's, whose action mode is ool_residual)
    env = gym.make("cvtgym/CVT-TC-v2", **meta["env_kwargs"])
    agent = SavedAgent(final / "model.zip", env)
    assert agent.obs_rms is not None and np.any(agent.obs_rms.var != 1.0)
    obs, _ = env.reset(seed=0, options={"cycle": "ECE"})
    normed = np.clip((obs - agent.obs_rms.mean) / np.sqrt(agent.obs_rms.var + agent.epsilon), -10, 10)
    a1, _ = agent.predict(obs)
    a2, _ = agent.model.predict(normed.astype(np.float32), deterministic=True)
    np.testing.assert_allclose(a1, a2)


def test_corrupt_stats_and_model_fail_with_one_line(tmp_path, capsys):
    train("ppo", "cvtgym/CVT-TC-v2", tmp_path / "run", config=_config(tmp_path, "ppo", total=256, ckpt=256),
          progress_bar=False)
    final = tmp_path / "run" / "final"
    (final / "vecnormalize.pkl").write_bytes(b"\x80\x04garbage")
    code = main(["evaluate", "--policy", str(final / "model.zip"), "--env", "cvtgym/CVT-TC-v2", "--no-optimum"])
    err = capsys.readouterr().err
    assert code == 2 and "normalisation file" in err and "is corrupt" in err and len(err.strip().splitlines()) == 1
    (final / "meta.json").write_text("{broken")
    code = main(["evaluate", "--policy", str(final / "model.zip"), "--env", "cvtgym/CVT-TC-v2", "--no-optimum"])
    err = capsys.readouterr().err
    assert code == 2 and "corrupt JSON" in err


def test_bad_agent_config_is_refused(tmp_path):
    bad = tmp_path / "ppo.yaml"
    bad.write_text("default:\n  n_step: 64\n")
    with pytest.raises(ConfigError, match=r"unknown key 'n_step' for ppo \(did you mean 'n_steps'\?\)"):
        load_agent_config("ppo", "cvtgym/CVT-TC-v2", bad)
    bad.write_text("default:\n  policy_kwargs: {activation_fn: swish}\n")
    with pytest.raises(ConfigError, match="activation_fn = 'swish'; valid: tanh, relu"):
        load_agent_config("ppo", "cvtgym/CVT-TC-v2", bad)
    with pytest.raises(ConfigError, match="unknown algo 'a2c'"):
        load_agent_config("a2c", "cvtgym/CVT-TC-v2")
    for algo in ("ppo", "sac", "td3"):
        assert load_agent_config(algo, "cvtgym/CVPST-v2")["total_timesteps"] > 0


def test_an_env_entry_adds_to_its_files_default_mappings(tmp_path):
    """Regression: inside one config file an env id's ``env:`` (or ``policy_kwargs:``) replaced the
    file's own ``default`` mapping, so ``cvtgym/CVT-TC-v2: {env: {train_cycles: [ECE]}}`` under a
    default of ``action_mode: ratio_rate`` trained the shipped ``ppo.yaml``'s ``ool_residual``."""
    user = tmp_path / "mine.yaml"
    user.write_text("default:\n  env: {action_mode: ratio_rate}\n  policy_kwargs: {net_arch: [32, 32]}\n"
                    "cvtgym/CVT-TC-v2:\n  env: {train_cycles: [ECE]}\n  policy_kwargs: {log_std_init: -1.0}\n")
    cfg = load_agent_config("ppo", "cvtgym/CVT-TC-v2", user)
    assert cfg["env"]["action_mode"] == "ratio_rate" and cfg["env"]["train_cycles"] == ["ECE"]
    assert cfg["env"]["randomize"] is True  # from the shipped ppo.yaml beneath
    assert cfg["policy_kwargs"]["net_arch"] == [32, 32] and cfg["policy_kwargs"]["log_std_init"] == -1.0
    assert load_agent_config("ppo", "cvtgym/CVPST-v2", user)["env"] == {"randomize": True, "action_mode": "ratio_rate"}


@pytest.mark.slow
def test_sigkill_then_resume_continues_the_step_count(tmp_path):
    cfg = _config(tmp_path, "ppo", total=6144, ckpt=512, n_envs=8)
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "agents.cli", "train", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2",
           "--config", str(cfg), "--out", str(run), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline and not list(run.glob("checkpoints/vecnormalize_1024.pkl")):
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    # a checkpoint is a model with its normalisation stats (the kill may fall between the two files)
    done = sorted(int(p.stem.split("_")[1]) for p in run.glob("checkpoints/model_*.zip")
                  if (run / "checkpoints" / f"vecnormalize_{p.stem.split('_')[1]}.pkl").is_file())
    assert done and max(done) < 6144, "the run must be killed before it finishes"
    res = train("", "", run, resume=True, progress_bar=False)
    assert res["resumed_from"] == max(done)
    assert res["num_timesteps"] >= 6144
    meta = json.loads((run / "final" / "meta.json").read_text())
    assert meta["num_timesteps"] == res["num_timesteps"]


def test_a_resumed_run_keeps_its_best_until_a_later_evaluation_beats_it(tmp_path):
    """Regression: a resumed run started its best score afresh, so its first evaluation after the
    restart replaced ``best/`` even when it was worse than the best before (a TD3 run resumed at
    250k of 300k steps swapped its 150k best, 6.568 L/100 km, for 6.606 at 300k)."""
    cfg = _config(tmp_path, "td3", total=512, ckpt=256)
    cfg.write_text(cfg.read_text().replace("eval_every: 100000", "eval_every: 256"))
    run = tmp_path / "run"
    train("td3", "cvtgym/CVT-TC-v2", run, config=cfg, progress_bar=False)
    meta_file = run / "best" / "meta.json"

    def record_best(fuel: float) -> int:  # as if the best so far had burnt ``fuel`` on ECE
        meta = json.loads(meta_file.read_text())
        meta["metrics"]["ECE"]["fuel_l_per_100km"] = fuel
        meta_file.write_text(json.dumps(meta))
        return int(meta["num_timesteps"])

    steps = record_best(0.5)  # no evaluation of the resumed run can beat it
    train("", "", run, resume=True, total_timesteps=768, progress_bar=False)
    meta = json.loads(meta_file.read_text())
    assert meta["num_timesteps"] == steps and meta["metrics"]["ECE"]["fuel_l_per_100km"] == 0.5
    record_best(1e6)  # any tracked evaluation beats it
    train("", "", run, resume=True, total_timesteps=1024, progress_bar=False)
    meta = json.loads(meta_file.read_text())
    assert meta["num_timesteps"] > 512 and meta["metrics"]["ECE"]["fuel_l_per_100km"] < 1e6
    meta["metrics"]["ECE"]["fuel_l_per_100km"] = "fast"  # a hand-broken best: one line, nothing replaced
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"meta.json: metrics\['ECE'\] is malformed"):
        train("", "", run, resume=True, total_timesteps=1280, progress_bar=False)


def test_agent_env_settings_travel_with_the_model(tmp_path, capsys):
    """An agent trained with env overrides is scored in that env; a different env is refused."""
    cfg = _config(tmp_path, "ppo", total=256, ckpt=256)
    text = cfg.read_text().replace("env: {randomize: true,", "env: {randomize: true, action_mode: engine_speed,")
    cfg.write_text(text)
    train("ppo", "cvtgym/CVT-TC-v2", tmp_path / "run", config=cfg, progress_bar=False)
    final = tmp_path / "run" / "final"
    meta = json.loads((final / "meta.json").read_text())
    assert meta["env_kwargs"] == {"action_mode": "engine_speed", "train_cycles": ["ECE"]}
    res = evaluate(str(final / "model.zip"), "cvtgym/CVT-TC-v2", ["ECE"], with_optimum=False)
    assert res["ECE"]["fuel_g"] == pytest.approx(meta["metrics"]["ECE"]["fuel_g"], rel=1e-9)
    with pytest.raises(ValueError, match=r"trained in a different env: action_mode='ratio_rate' \(trained with "
                                         r"'engine_speed'\)"):
        SavedAgent(final / "model.zip", gym.make("cvtgym/CVT-TC-v2"))


def test_ship_records_scores_that_loading_reproduces(tmp_path):
    from cvtgym.agents.results import ship_agent

    train("ppo", "cvtgym/CVPST-v2", tmp_path / "run", config=_config(tmp_path, "ppo", total=256, ckpt=256),
          progress_bar=False)
    import shutil

    shutil.copytree(tmp_path / "run" / "final", tmp_path / "run" / "best", dirs_exist_ok=True)
    meta = ship_agent(tmp_path / "run", "smoke", tmp_path / "pretrained", cycles=("ECE",))
    shipped = tmp_path / "pretrained" / "smoke"
    assert sorted(p.name for p in shipped.iterdir()) == ["meta.json", "model.zip", "vecnormalize.pkl"]
    assert json.loads((shipped / "meta.json").read_text())["scored"] == meta["scored"]
    res = evaluate(str(shipped / "model.zip"), "cvtgym/CVPST-v2", ["ECE"])
    assert res["ECE"]["fuel_g"] == pytest.approx(meta["scored"]["ECE"]["fuel_g"], rel=1e-9)
    with pytest.raises(ValueError, match="has no best/meta.json"):
        ship_agent(tmp_path / "nowhere", "x", tmp_path / "pretrained")


def test_a_test_cycle_never_selects_a_checkpoint(tmp_path):
    path = _config(tmp_path, "ppo")
    path.write_text(path.read_text().replace("validation_cycles: [ECE]", "validation_cycles: [FTP-75]"))
    with pytest.raises(ValueError, match="share UDDS with the env's test_cycles"):
        train("ppo", "cvtgym/CVT-TC-v2", tmp_path / "run", config=path, progress_bar=False)


def test_learning_curve_and_time_to_solution_from_checkpoints(tmp_path, monkeypatch):
    """Every checkpoint of a run is scored on the validation cycles against the optimum; time to
    solution is the first tracked checkpoint below each gap; the plot is written."""
    from cvtgym.agents.curves import learning_curve, plot_learning_curves, time_to_solution

    train("ppo", "cvtgym/CVT-TC-v2", tmp_path / "run", config=_config(tmp_path, "ppo"), progress_bar=False)
    curve = learning_curve(tmp_path / "run", ["ECE"])
    assert [p["steps"] for p in curve["points"]] == [256, 512]
    assert all(p["gap"] > 0.0 and np.isfinite(p["wall_s"]) for p in curve["points"])
    # the scores are kept beside the run: read back while the checkpoint is the same, else re-scored
    import cvtgym.agents.curves as curves

    episodes = []
    real = curves.run_episode
    monkeypatch.setattr(curves, "run_episode", lambda *a, **k: episodes.append(1) or real(*a, **k))
    assert learning_curve(tmp_path / "run", ["ECE"]) == curve and episodes == []
    ckpt = tmp_path / "run" / "checkpoints"
    shutil.copy(ckpt / "model_512.zip", ckpt / "model_256.zip")
    shutil.copy(ckpt / "vecnormalize_512.pkl", ckpt / "vecnormalize_256.pkl")
    again = learning_curve(tmp_path / "run", ["ECE"])
    assert len(episodes) == 1 and again["points"][0]["gap"] == pytest.approx(curve["points"][1]["gap"], rel=1e-12)
    learning_curve(tmp_path / "run", ["EUDC"])  # other cycles: scored afresh
    assert len(episodes) == 3
    (tmp_path / "run" / "learning_curve.json").write_text("{not json")
    assert learning_curve(tmp_path / "run", ["ECE"])["points"] == again["points"] and len(episodes) == 5
    fake = {"points": [{"steps": 1, "wall_s": 1.0, "gap": 0.05, "tracked": True},
                       {"steps": 2, "wall_s": 2.0, "gap": 0.015, "tracked": False},
                       {"steps": 3, "wall_s": 3.0, "gap": 0.015, "tracked": True}]}
    assert time_to_solution(fake) == {"2%": {"steps": 3, "wall_s": 3.0}, "1%": None}
    plot_learning_curves([curve], tmp_path / "curves.png")
    assert (tmp_path / "curves.png").stat().st_size > 5_000


def test_the_config_checker_knows_sb3s_own_parameters():
    """sb3_config.SB3_PARAMS lets configs be checked (and exported for rl-zoo3) without SB3 installed; it
    must be SB3's own constructor signature wherever SB3 is installed."""
    import inspect

    from stable_baselines3 import PPO, SAC, TD3

    from cvtgym.agents.sb3_config import SB3_BOOL_PARAMS, SB3_PARAMS

    for algo, cls in (("ppo", PPO), ("sac", SAC), ("td3", TD3)):
        params = {k: v for k, v in inspect.signature(cls.__init__).parameters.items() if k != "self"}
        assert SB3_PARAMS[algo] == tuple(params), algo
        assert SB3_BOOL_PARAMS[algo] == tuple(k for k, v in params.items() if isinstance(v.default, bool)), algo


def test_a_search_space_can_decay_the_learning_rate(tmp_path):
    """The shipped spaces search the learning rate's initial value and whether it decays
    (learning_rate.initial / learning_rate.schedule); each trial's config is a valid schedule, and
    a space giving both the number and the schedule's fields is refused in one line."""
    optuna = pytest.importorskip("optuna", reason="the sweep extra is not installed")

    from cvtgym.agents.sb3_config import ConfigError, _sb3_kwargs, check_agent_config, load_agent_config
    from cvtgym.agents.sweep import apply_params, load_space, sample

    for algo in ("ppo", "sac", "td3"):
        base = load_agent_config(algo, "cvtgym/CVT-TC-v2")
        space = load_space(algo, "cvtgym/CVT-TC-v2", None, base)
        assert space["learning_rate.schedule"]["choices"] == ["constant", "linear"], algo
        fixed = {k: _fixed(v) for k, v in space.items() if not k.startswith("learning_rate")}
        fixed.update({"learning_rate.initial": 2e-4, "learning_rate.schedule": json.dumps("linear")})
        trial = optuna.trial.FixedTrial(fixed)
        cfg = apply_params(base, sample(trial, space))
        assert cfg["learning_rate"] == {"schedule": "linear", "initial": 2e-4}, algo
        check_agent_config(algo, "cvtgym/CVT-TC-v2", cfg, "trial")
        lr = _sb3_kwargs(cfg)["learning_rate"]
        assert lr(1.0) == pytest.approx(2e-4) and lr(0.5) == pytest.approx(1e-4), algo
    # one field over a plain number keeps the number as the constant schedule's initial value (PPO's
    # clip_range is a schedule too)
    assert apply_params({"learning_rate": 3e-4}, {"learning_rate.schedule": "linear"})["learning_rate"] == {
        "schedule": "linear", "initial": 3e-4}
    assert apply_params({"clip_range": 0.2}, {"clip_range.schedule": "linear"})["clip_range"] == {
        "schedule": "linear", "initial": 0.2}
    bad = tmp_path / "both.yaml"
    bad.write_text("learning_rate: {type: float, low: 1.0e-4, high: 1.0e-3}\n"
                   "learning_rate.schedule: {type: categorical, choices: [constant, linear]}\n")
    with pytest.raises(ConfigError, match="learning_rate and learning_rate.\\* both given"):
        load_space("ppo", "cvtgym/CVT-TC-v2", bad, load_agent_config("ppo", "cvtgym/CVT-TC-v2"))


def _fixed(spec):
    """A value of a search-space entry as Optuna's FixedTrial takes it (categoricals as JSON text)."""
    if spec["type"] == "categorical":
        return json.dumps(spec["choices"][0])
    return spec["low"]
