"""The rough edges a new user hit (issue 21): each one ends in one line or a correct result."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import pytest

import cvtgym  # noqa: F401
from cvtgym.agents.cli import main

ROOT = Path(__file__).resolve().parents[1]
AGENT = ROOT / "agents" / "pretrained" / "ppo-cvt-tc"
TINY = ("default:\n  n_envs: 8\n  n_steps: 32\n  batch_size: 256\n  n_epochs: 1\n  checkpoint_every: 512\n"
        "  eval_every: 100000000\n  validation_cycles: [ECE]\n")


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def one_line_error(code, err, *needles, exit_code=2):
    assert code == exit_code, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("cvtgym: "), err
    for n in needles:
        assert n in err, (n, err)


# ----------------------------------------------------------------------------- evaluate without an optimum
def test_evaluate_on_a_trace_beyond_the_car_keeps_the_policys_result(tmp_path, capsys):
    import warnings

    trace = tmp_path / "rocket.csv"
    trace.write_text("time_s,speed_kmh\n0,0\n1,100\n20,100\n30,0\n")  # 0-100 km/h in 1 s
    with warnings.catch_warnings():
        warnings.simplefilter("default")
        code, out, err = run(capsys, "evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVT-TC-v2",
                             "--cycles", trace, "--json")
    assert code == 0, err
    m = json.loads(out)["rocket.csv"]
    assert m["trace_lost"] and not m["terminated"] and m["fuel_g"] > 0  # v2: charged, not ended
    assert m["optimum_fuel_g"] is None and m["gap_to_optimum_frac"] is None
    warned = [ln for ln in err.strip().splitlines() if ln.startswith("cvtgym: warning:")]
    assert any("optimum on rocket.csv: every branch ended" in ln and "gap_to_optimum_frac is null" in ln
               for ln in warned), err
    assert "Traceback" not in err


def test_a_cycle_that_never_moves_has_no_litres_per_100km(tmp_path, capsys):
    still = tmp_path / "still.csv"
    still.write_text("time_s,speed_kmh\n0,0\n30,0\n")
    code, out, err = run(capsys, "evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVT-TC-v2",
                         "--cycles", still, "--json", "--no-optimum")
    m = json.loads(out)["still.csv"]
    assert code == 0 and m["fuel_l_per_100km"] is None and m["distance_m"] == 0.0 and m["fuel_g"] > 0
    warned = [ln for ln in err.splitlines() if ln.startswith("cvtgym: warning:")]
    assert len(warned) == 1 and "still.csv: the car drove 0 m, so there is no L/100 km" in warned[0], err
    code, out, err = run(capsys, "simulate", "--transmission", "cvpst", "--cycle", still, "--json")
    assert code == 0 and json.loads(out)["fuel_l_per_100km"] is None and "drove 0 m" in err


# ----------------------------------------------------------------------------- lock-up where there is none
def test_lock_up_on_the_cvpst_is_refused_in_one_line(capsys):
    with pytest.raises(ValueError, match="the CVPST has no torque converter"):
        gym.make("cvtgym/CVPST-v2", lockup="agent")
    with pytest.raises(ValueError, match="the CVPST has no torque converter"):
        gym.make_vec("cvtgym/CVPST-v2", num_envs=2, vectorization_mode="vector_entry_point", lockup="schedule")
    code, _, err = run(capsys, "evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVPST-v2",
                       "--env-kwargs", '{"lockup": "agent"}', "--no-optimum")
    one_line_error(code, err, "lockup = 'agent': the CVPST has no torque converter")


@pytest.mark.parametrize("env_id", ["cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2"])
def test_the_lockup_baseline_is_refused_where_lock_up_is_no_action(capsys, env_id):
    code, _, err = run(capsys, "evaluate", "--policy", "baseline:ool-economy+lockup", "--env", env_id, "--no-optimum")
    one_line_error(code, err, "is an action only with lockup='agent'")


# ----------------------------------------------------------------------------- flags checked before the work
@pytest.mark.parametrize(("argv", "needle"), [
    (["benchmark", "--quick", "--out", ""], "--out '': empty"),
    (["simulate", "--transmission", "cvt-tc", "--cycle", "ECE", "--trace", ""], "--trace '': empty"),
    (["simulate", "--transmission", "cvt-tc", "--cycle", "ECE", "--plot", "out/ece.txt"],
     "--plot 'out/ece.txt': .txt file type; a figure is one of"),
    (["simulate", "--transmission", "cvt-tc", "--cycle", "ECE", "--plot", "ece"], "--plot 'ece': no file type"),
    (["thesis", "--out", "{tmp}/t", "--workers", "-1"], "--workers -1: need at least 1 process"),
    (["benchmark", "--out", "{tmp}/b", "--workers", "0"], "--workers 0: need at least 1 process"),
    (["sweep", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--study", "s", "--timeout", "-5"],
     "--timeout -5: need a number of seconds > 0"),
    (["evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVT-TC-v2", "--cycles", " "],
     "--cycles ' ': empty"),
])
def test_bad_flags_are_refused_before_any_work(tmp_path, capsys, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)
    t0 = time.perf_counter()
    code, _, err = run(capsys, *[a.replace("{tmp}", str(tmp_path)) for a in argv])
    one_line_error(code, err, needle)
    assert time.perf_counter() - t0 < 5.0  # refused, not run
    assert not list(tmp_path.iterdir())  # nothing written (the board's --out '' used to write here)


def test_a_model_of_another_env_is_refused_before_torch_loads():
    code = ("import sys; from cvtgym.agents.cli import main; rc = main(sys.argv[1:]); "
            "print('torch' in sys.modules, rc)")
    res = subprocess.run([sys.executable, "-c", code, "evaluate", "--policy", str(AGENT / "model.zip"), "--env",
                          "cvtgym/CVPST-v2", "--no-optimum"], capture_output=True, text=True, timeout=300)
    assert res.stdout.split() == ["False", "2"], res.stderr
    assert "trained on cvtgym/CVT-TC-v2, not cvtgym/CVPST-v2" in res.stderr


# ----------------------------------------------------------------------------- train configs and resume
@pytest.mark.parametrize(("body", "needle"), [
    ("defualt:\n  gamma: 0.95\n", "unknown top-level key 'defualt' (did you mean 'default'?)"),
    ("cvtgym/CVT-TC-v9:\n  gamma: 0.95\n", "unknown top-level key 'cvtgym/CVT-TC-v9'"),
])
def test_a_misspelt_top_level_key_is_refused_not_ignored(tmp_path, capsys, body, needle):
    cfg = tmp_path / "mine.yaml"
    cfg.write_text(body)
    code, _, err = run(capsys, "train", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--config", cfg,
                       "--out", tmp_path / "run")
    one_line_error(code, err, needle)
    assert not (tmp_path / "run" / "config.yaml").exists()


def test_resume_with_fewer_steps_than_done_is_refused_and_the_run_is_kept(tmp_path, capsys):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    run_dir = tmp_path / "run"
    assert main(["train", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--out", str(run_dir), "--config", str(cfg),
                 "--total-timesteps", "1024", "--no-progress"]) == 0
    capsys.readouterr()
    before = (run_dir / "config.yaml").read_text()
    code, _, err = run(capsys, "train", "--resume", run_dir, "--total-timesteps", "100", "--no-progress")
    one_line_error(code, err, "--total-timesteps 100 is below the 1,024 steps", "give at least 1,024")
    assert (run_dir / "config.yaml").read_text() == before
    # the same total as done: nothing left to learn, the run validates and ends
    code, out, err = run(capsys, "train", "--resume", run_dir, "--total-timesteps", "1024", "--no-progress")
    assert code == 0, err
    assert json.loads(out)["num_timesteps"] == 1024


def _child(argv):
    code = "import sys; from cvtgym.agents.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.Popen([sys.executable, "-c", code, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


@pytest.mark.slow
def test_sigterm_in_train_saves_a_checkpoint_and_exits_143(tmp_path):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY.replace("checkpoint_every: 512", "checkpoint_every: 100000000"))
    run_dir = tmp_path / "run"
    proc = _child(["train", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--out", str(run_dir), "--config", str(cfg),
                   "--total-timesteps", "100000000", "--no-progress"])
    deadline = time.time() + 240
    while not list((run_dir / "tb").glob("session_0/progress.csv")) and time.time() < deadline:
        time.sleep(0.5)
    time.sleep(3.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == [ln for ln in err.strip().splitlines() if ln.startswith("cvtgym: terminated")]
    assert "checkpoint saved at" in err and "--resume" in err
    assert len(list((run_dir / "checkpoints").glob("model_*.zip"))) == 1


def test_sigterm_is_handled_as_ctrl_c_with_its_own_exit_code(tmp_path):
    """The CLI's handler: SIGTERM raises the interruption train and sweep already handle."""
    from cvtgym.agents import cli

    with pytest.raises(KeyboardInterrupt) as exc:
        cli._on_sigterm(signal.SIGTERM, None)
    assert isinstance(exc.value, cli.Terminated)


# ----------------------------------------------------------------------------- cold start
def test_the_first_compilation_says_so_in_one_line(capsys, monkeypatch):
    from numba import njit

    from cvtgym.agents.progress import COMPILE_NOTICE, CompileNotice

    def fresh(x):
        return x * 2.0 + 1.0

    with CompileNotice():
        njit(fresh)(1.0)  # a function never compiled in this process
        njit(fresh)(2.0)
    assert capsys.readouterr().err.splitlines() == [COMPILE_NOTICE]
    monkeypatch.setenv("CVTGYM_PROGRESS", "0")
    with CompileNotice():
        njit(fresh)(3.0)
    assert capsys.readouterr().err == ""


# ----------------------------------------------------------------------------- any directory, any install
def test_shipped_agents_and_configs_by_name_from_any_directory(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, "evaluate", "--policy", "agent:ppo-cvpst", "--env", "cvtgym/CVPST-v2", "--cycles",
                         "ECE", "--no-optimum", "--json")
    assert code == 0, err
    shipped = json.loads((ROOT / "agents/pretrained/ppo-cvpst/meta.json").read_text())["scored"]["ECE"]["fuel_g"]
    assert json.loads(out)["ECE"]["fuel_g"] == pytest.approx(shipped, rel=1e-6)
    code, _, err = run(capsys, "evaluate", "--policy", "agent:ppo-cvpts", "--env", "cvtgym/CVPST-v2", "--no-optimum")
    one_line_error(code, err, "no shipped agent 'ppo-cvpts' (did you mean 'ppo-cvpst'?); shipped: agent:distilled")
    code, _, err = run(capsys, "export-zoo", "--algo", "ppo", "--config", "ppo_tuned", "--out", tmp_path / "z.yml")
    assert code == 0 and "ppo_tuned" in (tmp_path / "z.yml").read_text(), err
    code, _, err = run(capsys, "export-zoo", "--algo", "ppo", "--config", "ppo_tunde", "--out", tmp_path / "y.yml")
    one_line_error(code, err, "unknown agent config 'ppo_tunde' (did you mean 'ppo_tuned'?)")


def test_ship_never_writes_into_an_installed_package(tmp_path, capsys, monkeypatch):
    from cvtgym.agents import evaluation

    site = tmp_path / "site-packages" / "cvtgym"  # an installed package: no pyproject.toml at its root
    monkeypatch.setattr(evaluation, "PRETRAINED_DIR", site / "agents" / "pretrained")
    code, _, err = run(capsys, "ship", tmp_path / "run", "--name", "mine")
    one_line_error(code, err, "this cvtgym is an installed package", "give --dest DIR")
    assert not site.exists()


def test_every_help_lists_every_id_and_baseline(capsys):
    from cvtgym.agents import cli
    from cvtgym.agents.checks import TRANSMISSION_OF
    from cvtgym.agents.evaluation import BASELINES

    assert cli.SCORED_ENV_IDS == tuple(TRANSMISSION_OF) and cli.BASELINE_NAMES == BASELINES
    for command in ("evaluate", "train", "sweep"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split()).replace("- ", "-")  # argparse wraps at hyphens
        for env_id in TRANSMISSION_OF:
            assert env_id in text, (command, env_id)
        if command == "evaluate":
            assert all(b in text for b in BASELINES) and "agent:NAME" in text
    assert main(["list", "agents"]) == 0 and "agent:ppo-cvt-tc " in capsys.readouterr().out
    assert main(["list", "configs"]) == 0 and "ppo_tuned" in capsys.readouterr().out
