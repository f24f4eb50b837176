"""RLlib (Ray) on the ids (issue 26): ``cvtgym train --engine rllib`` with 2 EnvRunner processes on a
local Ray, resumed, and its policy scored by ``evaluate`` as ``rllib:RUN_DIR``.

Ray pins its own gymnasium, so ``.ci/run`` runs the tests marked ``rllib`` in a venv of their own
(``pip install -e ".[train,rllib,dev]"``) with ``CVTGYM_REQUIRE_RLLIB=1``, where a missing Ray
fails instead of skipping. The one-line refusals run in every venv.
"""

from __future__ import annotations

import importlib.util
import json
import os

import pytest

from cvtgym.agents.cli import main

HAVE_RAY = importlib.util.find_spec("ray") is not None
TINY = ("default:\n  num_envs_per_env_runner: 4\n  train_batch_size_per_learner: 800\n  minibatch_size: 200\n"
        "  num_epochs: 2\n  env: {train_cycles: [ECE]}\n")


def _need_ray():
    if not HAVE_RAY:
        if os.environ.get("CVTGYM_REQUIRE_RLLIB") == "1":
            pytest.fail("CVTGYM_REQUIRE_RLLIB=1 but Ray is not installed")
        pytest.skip("Ray's RLlib is not installed (the [rllib] extra; .ci/run runs this in its own venv)")


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize(("argv", "needle"), [
    (["train", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--out", "{tmp}/r", "--env-runners", "2"],
     "--env-runners is an RLlib setting: add --engine rllib"),
    (["train", "--engine", "rllib", "--algo", "sac", "--env", "cvtgym/CVT-TC-v2", "--out", "{tmp}/r"],
     "--algo sac with --engine rllib: valid: ppo"),
    (["train", "--engine", "rllib", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--out", "{tmp}/r",
      "--torch-threads", "1"], "--torch-threads is an SB3 setting"),
])
def test_rllib_flags_are_refused_in_one_line_where_they_do_not_belong(tmp_path, capsys, argv, needle):
    code, _, err = run(capsys, *[a.replace("{tmp}", str(tmp_path)) for a in argv])
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err


@pytest.mark.skipif(HAVE_RAY, reason="Ray is installed here")
def test_without_ray_train_and_evaluate_name_the_extra(tmp_path, capsys):
    code, _, err = run(capsys, "train", "--engine", "rllib", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2",
                       "--out", tmp_path / "r")
    assert code == 2 and "needs Ray's RLlib: pip install 'cvtgym[rllib]'" in err and len(err.strip().splitlines()) == 1


def test_a_bad_rllib_config_is_one_line_before_ray_starts(tmp_path):
    from cvtgym.agents.rllib import load_rllib_config
    from cvtgym.envs.config import ConfigError

    bad = tmp_path / "bad.yaml"
    for body, needle in (("default: {lr_: 0.1}", "unknown key 'lr_' for rllib ppo (did you mean 'lr'?)"),
                         ("default: {minibatch_size: 9000}", "minibatch_size 9000 is above train_batch_size"),
                         ("default: {gamma: 2}", "gamma = 2; expected a number in [0, 1]"),
                         ("default: {env: {preveiw_s: 3}}", "preveiw_s")):
        bad.write_text(body + "\n")
        with pytest.raises(ConfigError, match=None) as e:
            load_rllib_config("cvtgym/CVT-TC-v2", bad)
        assert needle in str(e.value) and "\n" not in str(e.value), str(e.value)


@pytest.mark.rllib
def test_rllib_trains_with_two_env_runners_resumes_and_is_scored_by_evaluate(tmp_path, capsys):
    _need_ray()
    import ray

    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    run_dir = tmp_path / "run"
    try:
        code, out, err = run(capsys, "train", "--engine", "rllib", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2",
                             "--out", run_dir, "--config", cfg, "--total-timesteps", 1600, "--env-runners", 2)
        assert code == 0, err
        res = json.loads(out)
        assert (res["iterations"], res["env_steps"], res["num_env_runners"]) == (2, 1600, 2)
        meta = json.loads((run_dir / "meta.json").read_text())
        assert meta["engine"] == "rllib" and meta["env_id"] == "cvtgym/CVT-TC-v2" and len(meta["history"]) == 2
        assert (run_dir / "checkpoint" / "learner_group").is_dir() and not (run_dir / ".checkpoint.new").exists()
        # resumed: one more iteration from the checkpoint, the history kept
        code, out, err = run(capsys, "train", "--engine", "rllib", "--resume", run_dir, "--total-timesteps", 2400)
        assert code == 0, err
        meta = json.loads((run_dir / "meta.json").read_text())
        assert meta["iterations"] == 3 and [h["iteration"] for h in meta["history"]] == [1, 2, 3]
        code, _, err = run(capsys, "train", "--engine", "rllib", "--resume", run_dir, "--total-timesteps", 800)
        assert code == 2 and "--total-timesteps 800 is below the 2,400 steps" in err
    finally:
        ray.shutdown()
    # scored as any agent is: the env's own loop, its return minus the fuel while it tracks
    code, out, err = run(capsys, "evaluate", "--policy", f"rllib:{run_dir}", "--env", "cvtgym/CVT-TC-v2",
                         "--cycles", "ECE", "--json", "--no-optimum")
    assert code == 0, err
    m = json.loads(out)["ECE"]
    assert m["fuel_g"] > 0 and m["within_2kmh_frac"] >= 0.99
    assert m["episode_return"] == pytest.approx(-m["fuel_g"] - m["tracking_g"], abs=1e-6)
    # the policy is the module's distribution mean, clipped to the box
    import gymnasium as gym
    import numpy as np
    import torch

    from cvtgym.agents.rllib import RLlibPolicy

    env = gym.make("cvtgym/CVT-TC-v2")
    pol = RLlibPolicy(run_dir, env)
    obs, _ = env.reset(seed=0, options={"cycle": "ECE"})
    with torch.no_grad():
        mean = pol.module.forward_inference({"obs": torch.from_numpy(obs[None])})["action_dist_inputs"][0, :1]
    np.testing.assert_array_equal(pol.predict(obs)[0], np.clip(mean.numpy(), -1, 1))
    code, _, err = run(capsys, "evaluate", "--policy", f"rllib:{run_dir}", "--env", "cvtgym/CVPST-v2",
                       "--cycles", "ECE", "--no-optimum")
    assert code == 2 and "was trained on cvtgym/CVT-TC-v2, not cvtgym/CVPST-v2" in err
