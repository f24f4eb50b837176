"""Shipped agents (agents/pretrained/): they load, reproduce the numbers recorded when they were
shipped, and meet issue 6's targets against ool-economy."""

from __future__ import annotations

import json

import gymnasium as gym
import pytest

from cvtgym.agents.benchmark import PRETRAINED_DIR, find_agents
from cvtgym.agents.checks import TRANSMISSION_OF
from cvtgym.agents.evaluation import evaluate, run_episode
from cvtgym.baselines.rule_based import make_baseline

AGENTS = find_agents()
# The recorded fuel is replayed within this relative tolerance, not bit for bit: the policy network
# runs in float32 and its matrix kernels differ between CPUs (MKL, oneDNN and ATen pick code paths by
# instruction set), so an action moves by float32 rounding (~1e-7) from one machine to another.
# Measured: the shipped agents' ECE and EUDC fuel on an AMD EPYC (AVX2) against the values recorded on
# the machine that trained them (AVX-512): at most 4.3e-10 relative. An agent that changed (other
# weights, other statistics, another env) moves it by far more than 1e-6 (the agents' gaps to the
# optimum are 1e-2).
AGENT_REL_TOL = 1e-6


def test_every_cvt_env_has_a_shipped_agent():
    assert sorted({env_id for _, env_id, _ in AGENTS}) == sorted(TRANSMISSION_OF)


@pytest.mark.stored
@pytest.mark.parametrize(("name", "env_id", "model"), AGENTS, ids=[a[0] for a in AGENTS])
def test_shipped_agent_reproduces_its_recorded_numbers_and_beats_ool_economy(name, env_id, model):
    meta = json.loads((model.parent / "meta.json").read_text())
    assert {"algo", "seed", "command", "env_kwargs", "scored"} <= set(meta)
    assert (model.parent / "vecnormalize.pkl").is_file()
    cycles = ["ECE", "EUDC"]
    res = evaluate(str(model), env_id, cycles, with_optimum=False)
    ool = evaluate("baseline:ool-economy", env_id, cycles, with_optimum=False)
    own = gym.make(env_id, **meta["env_kwargs"])  # ool-economy through the agent's own servo too
    for c in cycles:
        assert res[c]["fuel_g"] == pytest.approx(meta["scored"][c]["fuel_g"], rel=AGENT_REL_TOL), c
        assert res[c]["within_2kmh_frac"] >= 0.99, c
        names = ["ool-economy"] + (["ool-economy+lockup"] if own.unwrapped.cfg.lockup == "agent" else [])
        best_ool = min([ool[c]["fuel_g"]] + [run_episode(own, make_baseline(n, own), c)["fuel_g"] for n in names])
        assert res[c]["fuel_g"] < best_ool, (c, res[c]["fuel_g"], best_ool)


def test_pretrained_readme_lists_every_agent():
    text = (PRETRAINED_DIR / "README.md").read_text()
    for name, _, _ in AGENTS:
        assert name.split(":", 1)[1] in text


def test_the_braking_move_probe_forks_the_agents_own_episode_and_finds_ece_s_cut_off():
    """bench/braking_move.py (README "Why ECE, measured: braking"): unforced, its episode is the
    agent's own; forced, one large ratio move at ECE's brakings from 32 and 35 km/h pays (the engine
    reaches the overrun cut-off) and at the braking from 50 km/h costs fuel."""
    import importlib.util
    from pathlib import Path

    from cvtgym.agents.evaluation import make_policy, make_policy_env, resolve_policy, unwrap_cvt_env

    path = Path(__file__).resolve().parents[1] / "bench" / "braking_move.py"
    spec = importlib.util.spec_from_file_location("braking_move", path)
    assert spec is not None and spec.loader is not None
    probe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probe)
    model = resolve_policy("agent:ppo-cvt-tc")
    env = make_policy_env("cvtgym/CVT-TC-v2", model)
    policy = make_policy(model, env, "cvtgym/CVT-TC-v2", "ECE")
    own = run_episode(env, policy, "ECE")["episode_return"]
    assert run_episode(env, probe._Forced(policy, unwrap_cvt_env(env).core), "ECE")["episode_return"] == own
    gains = {round(kmh): g for _, kmh, g in probe.onset_gains(env, model, "cvtgym/CVT-TC-v2", "ECE", 0, 0.55)}
    assert sorted(gains) == [15, 32, 35, 50]
    assert gains[32] > 0.03 and gains[35] > 0.05 and gains[50] < -0.05


def test_the_board_names_each_agents_kind_and_training_cycles():
    from cvtgym.agents.benchmark import AGENT_KINDS, agent_info

    for name, _, model in AGENTS:
        info = agent_info(model)
        assert info["kind"] in AGENT_KINDS, name
        assert info["train_cycles"] and "ECE" in info["train_cycles"], name
        meta = json.loads((model.parent / "meta.json").read_text())
        assert (info["kind"] == "from scratch") == ("kind" not in meta), name


def test_the_generalisation_table_gives_the_share_of_the_ools_gap_captured():
    from cvtgym.agents.benchmark import _generalisation, gap_share

    assert gap_share(101.0, 110.0, 100.0) == pytest.approx(0.9)
    assert gap_share(112.0, 110.0, 100.0) == pytest.approx(-0.2)

    def row(policy, fuel, kind="rule-based"):
        return {"driveline": "cvt-tc", "env_id": "cvtgym/CVT-TC-v2", "policy": policy, "kind": kind, "cycle": "US06",
                "fuel_g": fuel, "gap_to_optimum_frac": fuel / 100.0 - 1.0}

    lines = _generalisation([row("ool-economy", 110.0), row("agent:x", 103.0, "distilled"), row("optimum", 100.0)],
                            ["US06"])
    assert "| cvt-tc | agent:x | distilled | 70 % (+3.00 %) |" in lines
    assert not any("| optimum |" in line for line in lines)
