"""Inputs that once gave a silently wrong result or a raw Python error (issue 37), each now a
one-line refusal: reset options checked as the constructor checks its keywords, stepping refused
before a reset and after an episode ended, actions and reset masks named by what they should be."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cvtgym  # noqa: F401

ENV = "cvtgym/CVT-TC-v2"


@pytest.mark.parametrize("value", ["no", "false", "0", 0, 1, None, "True"])
def test_reset_refuses_a_randomize_option_that_is_not_a_bool(value):
    """bool("no") is True: ``reset(options={"randomize": "no"})`` turned randomisation on (mass 1,174.7
    kg, grade 0.32 %) while the constructor refuses ``randomize="yes"``."""
    env = gym.make(ENV)
    with pytest.raises(ValueError, match=r"reset option randomize = .*expected True or False"):
        env.reset(seed=0, options={"cycle": "ECE", "randomize": value})
    _, info = env.reset(seed=0, options={"cycle": "ECE", "randomize": np.False_})
    assert info["mass_kg"] == env.unwrapped.pt.params.vehicle.mass_kg and info["grade_pct"] == 0.0
    _, info = env.reset(seed=0, options={"cycle": "ECE", "randomize": True})
    assert info["mass_kg"] != env.unwrapped.pt.params.vehicle.mass_kg


@pytest.mark.parametrize("options", ["ECE", ["cycle", "ECE"], 3])
def test_reset_options_that_are_not_a_mapping_are_named(options):
    with pytest.raises(ValueError, match=r"reset options = .*expected a dict, e.g. \{'cycle': 'ECE'"):
        gym.make(ENV).reset(options=options)


def test_the_unwrapped_env_refuses_to_step_before_reset_and_after_the_episode_ended():
    """gym.make's order wrapper refused a step before reset, the unwrapped env stepped (and charged
    fuel), also after truncation."""
    env = gym.make(ENV).unwrapped
    with pytest.raises(gym.error.ResetNeeded, match="before reset"):
        env.step(np.zeros(1, dtype=np.float32))
    env.reset(seed=0, options={"cycle": "ECE"})
    trunc = term = False
    steps = 0
    while not (trunc or term):
        _, _, term, trunc, _ = env.step(np.zeros(1, dtype=np.float32))
        steps += 1
    assert trunc and steps == 195
    with pytest.raises(gym.error.ResetNeeded, match="after the episode ended"):
        env.step(np.zeros(1, dtype=np.float32))
    env.reset(seed=0, options={"cycle": "ECE"})
    env.step(np.zeros(1, dtype=np.float32))  # a reset lifts it


def test_the_native_vector_env_refuses_to_step_before_reset():
    venv = gym.make_vec(ENV, num_envs=3, vectorization_mode="vector_entry_point")
    with pytest.raises(gym.error.ResetNeeded, match="before reset"):
        venv.step(np.zeros((3, 1), dtype=np.float32))
    venv.reset(seed=0)
    venv.step(np.zeros((3, 1), dtype=np.float32))
    venv.close()


@pytest.mark.parametrize(("action", "message"), [
    (None, r"action is None; expected shape \(1,\)"),
    (np.zeros(2, dtype=np.float32), r"action has shape \(2,\); expected \(1,\)"),
    ("fast", r"action 'fast' is not numeric; expected shape \(1,\)"),
])
def test_a_bad_action_is_named_by_the_action_space_shape(action, message):
    env = gym.make(ENV).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


@pytest.mark.parametrize("mask", [[True, False], [True, False, True, False], np.ones((3, 1), dtype=bool)])
def test_a_reset_mask_of_the_wrong_length_is_named(mask):
    venv = gym.make_vec(ENV, num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"reset_mask: expected 3 booleans \(one per env\), got shape"):
        venv.reset(options={"reset_mask": mask})
    venv.close()


def _csv(path, rows, header="time_s,speed_kmh"):
    path.write_text(header + "\n" + "\n".join(f"{t},{v}" for t, v in rows) + "\n")
    return path


def test_speeds_in_m_s_under_a_km_h_header_are_named_and_real_cycles_are_not(tmp_path):
    """m/s under ``speed_kmh`` were read as km/h without a hint (13.2 L/100 km over 154 m)."""
    import warnings

    from cvtgym.envs.physics import load_cycle
    from cvtgym.envs.physics.cycles import CYCLE_FILES, CycleUnitWarning

    ece = load_cycle("ECE")
    rows = list(zip(ece.time_s.tolist(), (ece.speed_mps * 1.0).tolist(), strict=True))  # m/s written as km/h
    with pytest.warns(CycleUnitWarning, match=r"never exceeds 13.9 km/h in 195 s; if the column is in m/s"):
        load_cycle(_csv(tmp_path / "ece_mps.csv", rows))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in CYCLE_FILES:  # every shipped cycle peaks above 50 km/h
            load_cycle(name)
        load_cycle(_csv(tmp_path / "short.csv", [(0, 0), (10, 20), (20, 0)]))  # a short slow trace is fine


def test_a_negative_start_time_and_a_directory_as_cycle_file_are_named(tmp_path):
    from cvtgym.envs.physics import load_cycle

    with pytest.raises(ValueError, match=r"row 2: time_s = -5.0 is negative"):
        load_cycle(_csv(tmp_path / "neg.csv", [(-5, 0), (0, 10), (5, 0)]))
    later = load_cycle(_csv(tmp_path / "late.csv", [(100, 0), (110, 20), (120, 0)]))
    assert later.time_s.tolist() == [0.0, 10.0, 20.0]  # a later start is shifted to 0
    (tmp_path / "trips.csv").mkdir()
    with pytest.raises(ValueError, match=r"is a directory; give a CSV file"):
        load_cycle(tmp_path / "trips.csv")


def test_an_interruption_while_the_cli_builds_its_parser_is_one_line(monkeypatch, capsys):
    """Ctrl-C in the first moments of a command (the parser imports each subcommand's module) printed
    a KeyboardInterrupt traceback; now the one line every later interruption prints."""
    from cvtgym.agents import cli

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["list", "envs"]) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["cvtgym: interrupted"]
