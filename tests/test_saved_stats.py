"""A saved agent is never scored without the observation statistics it was trained with (issue 37,
item 1): copied without its vecnormalize.pkl, the shipped PPO's ECE gap went from +1.4 % to +17.1 %
without a word. The statistics are found in each layout (a bundle, a training checkpoint, an rl-zoo3
run) or given with --vecnormalize; a model whose meta.json says it was trained normalised is refused
without them."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import cvtgym  # noqa: F401
from cvtgym.agents.cli import main
from cvtgym.agents.evaluation import PRETRAINED_DIR, make_policy_env
from cvtgym.agents.saved_agent import RawObservationsWarning, SavedAgent

ENV = "cvtgym/CVT-TC-v2"
AGENT = PRETRAINED_DIR / "ppo-cvt-tc"


def _obs(env):
    obs, _ = env.reset(seed=0, options={"cycle": "ECE"})
    return obs


def test_every_shipped_agent_says_it_was_trained_normalised_and_has_its_statistics():
    for meta in sorted(PRETRAINED_DIR.glob("*/meta.json")):
        assert json.loads(meta.read_text())["normalized"] is True, meta
        assert (meta.parent / "vecnormalize.pkl").is_file(), meta


def test_a_normalised_agent_without_its_statistics_is_refused_and_takes_them_by_flag(tmp_path, capsys):
    bare = tmp_path / "copy"
    bare.mkdir()
    for name in ("model.zip", "meta.json"):
        shutil.copy(AGENT / name, bare / name)
    code = main(["evaluate", "--policy", str(bare / "model.zip"), "--env", ENV, "--cycles", "ECE", "--no-optimum"])
    err = capsys.readouterr().err
    assert code != 0 and "trained on normalised observations" in err and "--vecnormalize PATH" in err
    assert len(err.strip().splitlines()) == 1
    runs = []
    for args in (["--policy", str(bare / "model.zip"), "--vecnormalize", str(AGENT / "vecnormalize.pkl")],
                 ["--policy", str(AGENT / "model.zip")]):
        assert main(["evaluate", *args, "--env", ENV, "--cycles", "ECE", "--no-optimum", "--json"]) == 0
        runs.append(json.loads(capsys.readouterr().out)["ECE"]["fuel_g"])
    assert runs[0] == runs[1]
    assert main(["evaluate", "--policy", str(bare / "model.zip"), "--env", ENV, "--vecnormalize",
                 str(tmp_path / "nope.pkl"), "--cycles", "ECE", "--no-optimum"]) != 0
    assert "nope.pkl' does not exist" in capsys.readouterr().err
    assert main(["evaluate", "--policy", "baseline:ool-economy", "--env", ENV, "--vecnormalize",
                 str(AGENT / "vecnormalize.pkl"), "--cycles", "ECE", "--no-optimum"]) != 0
    assert "only a saved SB3 model" in capsys.readouterr().err


@pytest.mark.parametrize("layout", ["checkpoint", "rl-zoo3", "rl-zoo3 best"])
def test_the_statistics_are_found_in_a_checkpoint_and_an_rl_zoo3_run(tmp_path, layout):
    env = make_policy_env(ENV, str(AGENT / "model.zip"))
    want = SavedAgent(AGENT / "model.zip", env).predict(_obs(env))[0]
    if layout == "checkpoint":  # a training run's checkpoints/ (train.py), no meta.json beside it
        model, stats = tmp_path / "model_500000.zip", tmp_path / "vecnormalize_500000.pkl"
        # another step's statistics (another agent's): not taken
        shutil.copy(PRETRAINED_DIR / "sac-cvt-tc" / "vecnormalize.pkl", tmp_path / "vecnormalize_2.pkl")
    else:  # rl-zoo3: logs/ppo/ENV_1/ENV.zip (or best_model.zip) and ENV_1/ENV/{vecnormalize.pkl,args.yml}
        name = "cvtgym-CVT-TC-v2"
        model = tmp_path / (f"{name}.zip" if layout == "rl-zoo3" else "best_model.zip")
        (tmp_path / name).mkdir()
        (tmp_path / name / "args.yml").write_text("[]\n")
        stats = tmp_path / name / "vecnormalize.pkl"
    shutil.copy(AGENT / "model.zip", model)
    shutil.copy(AGENT / "vecnormalize.pkl", stats)
    got = SavedAgent(model, env).predict(_obs(env))[0]
    assert np.array_equal(got, want)


def test_a_model_without_meta_or_statistics_is_scored_raw_with_a_warning(tmp_path):
    env = make_policy_env(ENV, str(AGENT / "model.zip"))
    shutil.copy(AGENT / "model.zip", tmp_path / "model.zip")
    with pytest.warns(RawObservationsWarning, match="scored on raw observations"):
        agent = SavedAgent(tmp_path / "model.zip", env)
    assert agent.vecnorm is None


def test_a_meta_that_predates_the_normalized_key_without_statistics_is_scored_raw_with_a_warning(tmp_path):
    """A bundle written before meta.json said ``normalized`` (every cvtgym bundle was trained normalised)
    and copied without its statistics is not scored raw in silence."""
    env = make_policy_env(ENV, str(AGENT / "model.zip"))
    shutil.copy(AGENT / "model.zip", tmp_path / "model.zip")
    meta = json.loads((AGENT / "meta.json").read_text())
    del meta["normalized"]
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    with pytest.warns(RawObservationsWarning, match="no meta.json saying it was trained without one"):
        assert SavedAgent(tmp_path / "model.zip", env).vecnorm is None
