"""Everything a user touches (issue 16): saved agents, user files, OS errors, Ctrl-C, train
configs, limits, progress, the optimum's disk cache and ecosystem conventions. Each case is
driven through ``main(argv)`` (one line on stderr, exit code 2 or 130, or a correct result);
a few run the installed command in a subprocess."""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import cvtgym  # noqa: F401
from cvtgym.agents import evaluation
from cvtgym.agents.checks import TRANSMISSION_OF
from cvtgym.agents.cli import main
from cvtgym.agents.sb3_config import load_agent_config
from cvtgym.envs.config import ConfigError
from cvtgym.envs.physics import cycles as cycles_mod
from cvtgym.envs.physics import load_cycle

ROOT = Path(__file__).resolve().parents[1]
AGENT = ROOT / "agents" / "pretrained" / "ppo-cvt-tc"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def one_line_error(code, err, *needles, exit_code=2):
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("cvtgym: ")]
    assert code == exit_code, err
    assert len(err.strip().splitlines()) == 1 and len(lines) == 1, err
    for n in needles:
        assert n in err, (n, err)


def _write(path: Path, text: str | bytes) -> Path:
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


# ----------------------------------------------------------------------------- saved agents
def test_agent_of_another_env_id_is_refused(capsys):
    code, _, err = run(capsys, "evaluate", "--policy", AGENT / "model.zip", "--env", "cvtgym/CVPST-v2",
                       "--cycles", "ECE", "--no-optimum")
    one_line_error(code, err, "trained on cvtgym/CVT-TC-v2, not cvtgym/CVPST-v2")


def test_agent_without_meta_is_refused_unless_its_settings_are_declared(capsys, tmp_path):
    for name in ("model.zip", "vecnormalize.pkl"):
        shutil.copy(AGENT / name, tmp_path / name)
    code, _, err = run(capsys, "evaluate", "--policy", tmp_path / "model.zip", "--env", "cvtgym/CVT-TC-v2",
                       "--cycles", "ECE", "--no-optimum")
    one_line_error(code, err, "has no meta.json", "--env-kwargs")
    code, out, _ = run(capsys, "evaluate", "--policy", tmp_path / "model.zip", "--env", "cvtgym/CVT-TC-v2",
                       "--cycles", "ECE", "--no-optimum", "--json", "--env-kwargs", '{"action_mode": "ratio_rate"}')
    declared = json.loads(out)["ECE"]["fuel_l_per_100km"]
    code2, out2, _ = run(capsys, "evaluate", "--policy", AGENT / "model.zip", "--env", "cvtgym/CVT-TC-v2",
                         "--cycles", "ECE", "--no-optimum", "--json")
    assert code == code2 == 0 and declared == json.loads(out2)["ECE"]["fuel_l_per_100km"]
    code, _, err = run(capsys, "evaluate", "--policy", tmp_path / "model.zip", "--env", "cvtgym/CVT-TC-v2",
                       "--no-optimum", "--env-kwargs", "{nope")
    one_line_error(code, err, "--env-kwargs", "not JSON")


def test_agent_whose_settings_differ_from_the_declared_env_is_refused(capsys):
    code, _, err = run(capsys, "evaluate", "--policy", AGENT / "model.zip", "--env", "cvtgym/CVT-TC-v2",
                       "--no-optimum", "--env-kwargs", '{"action_mode": "ool_residual"}')
    one_line_error(code, err, "trained in a different env", "action_mode='ool_residual'")


def _discrete_model(folder: Path, env_id: str = "cvtgym/CVT-TC-v2") -> Path:
    from stable_baselines3 import PPO

    folder.mkdir(parents=True, exist_ok=True)
    model = PPO("MlpPolicy", gym.make("Acrobot-v1"), n_steps=16, batch_size=16, device="cpu")  # Discrete(3)
    model.save(folder / "model.zip")
    _write(folder / "meta.json", json.dumps({"algo": "ppo", "env_id": env_id, "seed": 0, "env_kwargs": {}}))
    return folder / "model.zip"


def test_agent_with_another_action_space_is_refused(capsys, tmp_path):
    model = _discrete_model(tmp_path / "m")
    code, _, err = run(capsys, "evaluate", "--policy", model, "--env", "cvtgym/CVT-TC-v2", "--no-optimum")
    one_line_error(code, err, "has actions Discrete", "the env's are Box(1,)")


def test_seed_table_refuses_a_mismatched_run_in_one_line(capsys, tmp_path):
    run_dir = tmp_path / "run"
    _discrete_model(run_dir / "best")
    code, _, err = run(capsys, "seed-table", run_dir, "--cycles", "ECE")
    one_line_error(code, err, "has actions Discrete")


# ----------------------------------------------------------------------------- user cycles
CYCLE_1HZ = "time_s,speed_kmh\n" + "".join(f"{t},{v}\n" for t, v in enumerate(
    [0, 0, 4, 8, 12, 16, 20, 20, 20, 20, 16, 12, 8, 4, 0, 0, 0]))


def test_coarse_cycle_is_resampled_to_1hz_and_scores_like_its_1hz_twin(capsys, tmp_path):
    t2, v2 = np.arange(0, 17, 2), np.array([0, 4, 12, 20, 20, 16, 8, 0, 0])
    rows = "".join(f"{t},{v}\n" for t, v in zip(t2, v2, strict=True))
    coarse = _write(tmp_path / "coarse.csv", "time_s,speed_kmh\n" + rows)
    v1 = np.interp(np.arange(17), t2, v2)
    rows = "".join(f"{t},{float(v)!r}\n" for t, v in enumerate(v1))
    fine = _write(tmp_path / "fine.csv", "time_s,speed_kmh\n" + rows)
    env = gym.make("cvtgym/CVT-TC-v2")
    env.reset(options={"cycle": "ECE"})  # a wider trace first: the buffers must not depend on history
    for path in (coarse, fine, coarse):
        env.reset(options={"cycle": str(path)})
        for _ in range(3):
            env.step(np.zeros(1, dtype=np.float32))
    res = {}
    for path in (coarse, fine):
        code, out, err = run(capsys, "evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVT-TC-v2",
                             "--cycles", path, "--json")
        assert code == 0, err
        res[path.name] = json.loads(out)[path.name]
    assert res["coarse.csv"]["fuel_g"] == pytest.approx(res["fine.csv"]["fuel_g"], rel=1e-12)
    assert res["coarse.csv"]["gap_to_optimum_frac"] > -0.003  # the optimum of a user file is solved too


def test_bom_and_crlf_are_accepted_and_read_the_same(tmp_path):
    plain = load_cycle(_write(tmp_path / "plain.csv", CYCLE_1HZ))
    bom_crlf = load_cycle(_write(tmp_path / "excel.csv", b"\xef\xbb\xbf" + CYCLE_1HZ.replace("\n", "\r\n").encode()))
    old_mac = load_cycle(_write(tmp_path / "cr.csv", CYCLE_1HZ.replace("\n", "\r")))
    for c in (bom_crlf, old_mac):
        np.testing.assert_array_equal(c.speed_mps, plain.speed_mps)
        np.testing.assert_array_equal(c.time_s, plain.time_s)


@pytest.mark.parametrize("content,needle", [
    (bytes(range(256)), "not UTF-8 text"),
    (b"time_s,speed_kmh\x00\x01\x02", "is a binary file"),
    ("\ufefftime;speed\n0;0\n".encode("utf-16"), "not UTF-8 text"),
])
def test_binary_or_undecodable_cycle_file_is_refused_naming_it(capsys, tmp_path, content, needle):
    path = _write(tmp_path / "weird.csv", content)
    code, _, err = run(capsys, "simulate", "--transmission", "cvt-tc", "--cycle", path)
    one_line_error(code, err, needle, "weird.csv")


def test_a_trace_the_car_cannot_follow_is_flagged(capsys, tmp_path):
    path = _write(tmp_path / "fast_start.csv", "time_s,speed_kmh\n0,120\n1,120\n2,120\n3,120\n")
    code, out, err = run(capsys, "evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVT-TC-v2",
                         "--cycles", path, "--json", "--no-optimum")
    assert code == 0 and json.loads(out)["fast_start.csv"]["trace_lost"] is True
    assert "cvtgym: warning: fast_start.csv: the car lost the trace" in err
    code, out, err = run(capsys, "simulate", "--transmission", "cvt-tc", "--cycle", path, "--json")
    assert code == 0 and json.loads(out)["trace_lost"] is True and "lost the trace" in err
    code, out, err = run(capsys, "simulate", "--transmission", "cvt-tc", "--cycle", "ECE", "--json")
    assert json.loads(out)["trace_lost"] is False and err == ""


def test_a_car_that_cannot_move_is_an_error_not_nan(capsys, tmp_path):
    stuck = _write(tmp_path / "stuck.yaml", "name: stuck\nsource: a test car at its limits\nvehicle:\n"
                   "  mass_kg: 5000.0\n  grade_pct: 22.0\n  rolling_coeff_a: 0.1\n")
    code, _, err = run(capsys, "accel", "--transmission", "cvt-tc", "--vehicle", stuck, "--dt", "0.05")
    one_line_error(code, err, "the car does not move at wide-open throttle")


def test_cycle_longer_than_the_cap_is_refused_with_the_cap(capsys, tmp_path):
    path = _write(tmp_path / "long.csv", "time_s,speed_kmh\n0,0\n10000,50\n30000,0\n")
    code, _, err = run(capsys, "simulate", "--transmission", "cvt-tc", "--cycle", path)
    one_line_error(code, err, "long.csv", "row 4", "cap of 21600 s (6 h)")


def test_cycle_with_too_many_rows_fails_before_parsing_the_rest(monkeypatch, tmp_path):
    monkeypatch.setattr(cycles_mod, "MAX_CYCLE_ROWS", 1000)
    rows = "".join(f"{t * 0.001:.3f},10\n" for t in range(5000))
    with pytest.raises(ValueError, match="more than 1,000 samples"):
        load_cycle(_write(tmp_path / "dense.csv", "time_s,speed_kmh\n" + rows))


def test_dt_below_the_floor_is_refused_in_one_line(capsys):
    code, _, err = run(capsys, "accel", "--transmission", "cvt-tc", "--dt", "1e-5")
    one_line_error(code, err, "--dt = 1e-05", "[0.005, 0.05]")
    with pytest.raises(ValueError, match=r"dt = 1e-05 s: allowed \[0.005, 0.05\]"):
        from cvtgym.envs.config import load_vehicle
        from cvtgym.envs.physics import Powertrain
        from cvtgym.envs.physics.simulate import simulate_cycle

        simulate_cycle(Powertrain(load_vehicle("thesis"), "cvt-tc"), load_cycle("ECE"), dt=1e-5)


# ----------------------------------------------------------------------------- OS errors
@pytest.mark.parametrize("argv", [
    ["benchmark", "--quick", "--out", "{f}/out"],
    ["thesis", "--out", "{f}/out"],
    ["train", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--out", "{f}/run"],
    ["seed-table", str(ROOT / "nowhere"), "--out", "{f}/t.md"],
    ["simulate", "--transmission", "cvt-tc", "--cycle", "ECE", "--plot", "{f}/x.png"],
    ["accel", "--transmission", "cvt-tc", "--trace", "{f}/x.csv"],
    ["ship", str(ROOT / "nowhere"), "--name", "x", "--dest", "{f}/dest"],
    ["export-zoo", "--algo", "ppo", "--out", "{f}/ppo.yml"],
])
def test_output_under_a_file_is_one_line_before_any_work(capsys, tmp_path, argv):
    blocker = _write(tmp_path / "afile", "x")
    t0 = time.perf_counter()
    code, _, err = run(capsys, *[a.format(f=blocker) for a in argv])
    one_line_error(code, err, "afile", "Not a directory")
    assert time.perf_counter() - t0 < 20.0  # refused up front, not after the work (a generous bound)


def test_unwritable_place_and_full_disk_are_one_line(capsys, tmp_path, monkeypatch):
    import tempfile as tf

    def denied(*a, **k):
        raise PermissionError(errno.EACCES, "Permission denied")

    with monkeypatch.context() as m:
        m.setattr(tf, "mkstemp", denied)
        code, _, err = run(capsys, "thesis", "--out", tmp_path / "ro")
    one_line_error(code, err, "--out", "cannot write there (Permission denied)")

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "t.csv"))

    # the same run once first, so that nothing compiles (and numba saves no cache) under the patch
    assert run(capsys, "accel", "--transmission", "cvt-tc", "--dt", "0.05", "--trace", tmp_path / "warm.csv")[0] == 0
    monkeypatch.setattr(os, "replace", full)
    code, _, err = run(capsys, "accel", "--transmission", "cvt-tc", "--dt", "0.05", "--trace", tmp_path / "t.csv")
    one_line_error(code, err, "t.csv: No space left on device")
    assert not list(tmp_path.glob(".t.*"))  # the temporary file is cleaned up


def test_ctrl_c_is_one_line_and_exit_130(capsys, monkeypatch):
    from cvtgym.agents import thesis

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(thesis, "run_thesis", interrupted)
    code, _, err = run(capsys, "thesis", "--out", "/tmp/cvtgym-never-written")
    one_line_error(code, err, "cvtgym: interrupted", exit_code=130)


def _sigint_child(argv: list[str], **kw):
    """The CLI in a child whose SIGINT is Python's default (a background shell may ignore it)."""
    code = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
            "from cvtgym.agents.cli import main; sys.exit(main(sys.argv[1:]))")
    return subprocess.Popen([sys.executable, "-c", code, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


@pytest.mark.slow
def test_sigint_in_train_saves_a_checkpoint_exits_130_and_resumes(tmp_path):
    cfg = _write(tmp_path / "tiny.yaml", "default:\n  n_envs: 8\n  n_steps: 32\n  batch_size: 256\n  n_epochs: 1\n"
                 "  checkpoint_every: 100000000\n  eval_every: 100000000\n  validation_cycles: [ECE]\n")
    run_dir = tmp_path / "run"
    proc = _sigint_child(["train", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--out", str(run_dir), "--config",
                          str(cfg), "--total-timesteps", "100000000", "--no-progress"])
    deadline = time.time() + 240
    while not list((run_dir / "tb").glob("session_0/progress.csv")) and time.time() < deadline:
        time.sleep(0.5)
    time.sleep(3.0)  # inside learn()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert len(err.strip().splitlines()) == 1 and "checkpoint saved at" in err and "--resume" in err, err
    ckpts = list((run_dir / "checkpoints").glob("model_*.zip"))
    assert len(ckpts) == 1
    steps = int(ckpts[0].stem.split("_")[1])
    assert steps > 0
    code = main(["train", "--resume", str(run_dir), "--total-timesteps", str(steps + 512), "--no-progress"])
    assert code == 0
    meta = json.loads((run_dir / "final" / "meta.json").read_text())
    assert meta["resumed_from"] == steps and meta["num_timesteps"] >= steps + 512


@pytest.mark.slow
def test_sigint_in_a_pooled_command_is_one_line(tmp_path):
    proc = _sigint_child(["thesis", "--out", str(tmp_path / "t")])
    time.sleep(4.0)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    if proc.returncode == 0:  # finished before the signal (a fast machine): nothing to check
        pytest.skip("thesis finished before SIGINT")
    assert proc.returncode == 130 and err.strip().splitlines()[-1] == "cvtgym: interrupted", err
    assert "Traceback" not in err, err


# ----------------------------------------------------------------------------- train --config
def test_user_config_is_merged_over_the_shipped_defaults(tmp_path):
    user = _write(tmp_path / "mine.yaml", "default:\n  gamma: 0.95\ncvtgym/CVT-TC-v2:\n  normalize: {clip_obs: 5.0}\n")
    cfg = load_agent_config("ppo", "cvtgym/CVT-TC-v2", user)
    shipped = load_agent_config("ppo", "cvtgym/CVT-TC-v2")
    assert cfg["gamma"] == 0.95 and cfg["policy"] == shipped["policy"] == "MlpPolicy"
    assert cfg["normalize"] == {**shipped["normalize"], "clip_obs": 5.0}
    assert {k: v for k, v in cfg.items() if k not in ("gamma", "normalize")} == \
        {k: v for k, v in shipped.items() if k not in ("gamma", "normalize")}


@pytest.mark.parametrize("body", ["", "# nothing yet\n", "cvtgym/CVPST-v2:\n  gamma: 0.95\n"])
def test_a_user_config_that_sets_nothing_for_the_env_is_refused(tmp_path, capsys, body):
    """An empty --config (or one with entries for other ids alone) once started the full 3M-step
    default run without a word; now one line, for train (SB3 and RLlib) as for distill."""
    user = _write(tmp_path / "mine.yaml", body)
    with pytest.raises(ConfigError, match="mine.yaml: sets nothing for cvtgym/CVT-TC-v2"):
        load_agent_config("ppo", "cvtgym/CVT-TC-v2", user)
    from cvtgym.agents.rllib import load_rllib_config

    with pytest.raises(ConfigError, match="sets nothing"):
        load_rllib_config("cvtgym/CVT-TC-v2", user)
    code = main(["train", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--config", str(user),
                 "--out", str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err
    assert code != 0 and "sets nothing" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run" / "checkpoints").exists()


@pytest.mark.parametrize("body,needle", [
    ("checkpoint_every: 0", "checkpoint_every = 0; expected an integer in [1,"),
    ("learning_rate: fast", "learning_rate = 'fast'"),
    ("learning_rate: {schedule: cosine, initial: 1.0e-3}", "learning_rate = {'schedule': 'cosine'"),
    ("normalize: {bogus: 1}", "unknown key normalize.bogus"),
    ("policy: CnnPolicy", "policy = 'CnnPolicy'; valid: MlpPolicy"),
    ("gamma: 1.5", "gamma = 1.5; expected a number in (0, 1]"),
    ("n_steps: 3.5", "n_steps = 3.5; expected an integer"),
    ("policy_kwargs: {net_arch: [64, -1]}", "policy_kwargs.net_arch"),
    ("policy_kwargs: {activation: relu}", "unknown key policy_kwargs.activation (did you mean 'activation_fn'?)"),
    ("n_epoch: 3", "unknown key 'n_epoch' for ppo (did you mean 'n_epochs'?)"),
    ("verbose: 1", "verbose cannot be set from a config file"),
    ("normalize_advantage: 3", "normalize_advantage = 3; expected true or false"),
    ("env: {action_mode: warp}", "env: <env config>: action_mode = 'warp'"),
    ("validation_cycles: [NOPE]", "validation_cycles: unknown cycle 'NOPE'"),
    ("validation_cycles: [UDDS]", "share UDDS with the env's test_cycles"),
])
def test_bad_train_config_is_one_line_before_training(capsys, tmp_path, body, needle):
    user = _write(tmp_path / "bad.yaml", f"default:\n  {body}\n")
    out = tmp_path / "run"
    code, _, err = run(capsys, "train", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--out", out, "--config", user)
    one_line_error(code, err, "bad.yaml", needle)
    assert not (out / "config.yaml").exists()  # nothing was started


def test_train_bad_numbers_on_the_command_line(capsys, tmp_path):
    code, _, err = run(capsys, "train", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--out", tmp_path / "r",
                       "--total-timesteps", "0")
    one_line_error(code, err, "--total-timesteps = 0: must be at least 1")
    with pytest.raises(ConfigError, match="action_noise"):
        _write(tmp_path / "n.yaml", "default:\n  action_noise: {type: pink, sigma: 0.1}\n")
        load_agent_config("td3", "cvtgym/CVT-TC-v2", tmp_path / "n.yaml")


def test_existing_run_needs_resume_or_force(capsys, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    _write(out / "config.yaml", "n_envs: 1\n")
    code, _, err = run(capsys, "train", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--out", out)
    one_line_error(code, err, "is not empty", "--resume", "--force")
    code, _, err = run(capsys, "train", "--resume", out, "--force")
    one_line_error(code, err, "give one")


def test_ship_refuses_an_empty_or_existing_name(capsys, tmp_path):
    code, _, err = run(capsys, "ship", tmp_path, "--name", "", "--dest", tmp_path / "dest")
    one_line_error(code, err, "--name ''")
    code, _, err = run(capsys, "ship", tmp_path, "--name", "../up", "--dest", tmp_path / "dest")
    one_line_error(code, err, "--name '../up'")
    (tmp_path / "dest" / "taken").mkdir(parents=True)
    code, _, err = run(capsys, "ship", tmp_path, "--name", "taken", "--dest", tmp_path / "dest")
    one_line_error(code, err, "exists", "--force")


# ----------------------------------------------------------------------------- progress and cache
def test_progress_lines_on_stderr_and_the_optimum_is_cached_on_disk(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("CVTGYM_CACHE_DIR", str(tmp_path / "cache"))
    evaluation._memo.clear()
    cyc = _write(tmp_path / "short.csv", CYCLE_1HZ)
    code, out, err = run(capsys, "evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVT-TC-v2",
                         "--cycles", f"ECE,{cyc}", "--json")
    assert code == 0
    assert "evaluate baseline:ool-economy: 2/2 cycles" in err and "stages" in err  # a solve shows its stages
    first = json.loads(out)
    files = sorted((tmp_path / "cache" / "optimum").glob("*.npz"))
    assert len(files) == 2
    # a second run in a fresh process state reads the disk: the solver is never called
    evaluation._memo.clear()

    def no_solve(*a, **k):
        raise AssertionError("solved again despite the cache")

    with monkeypatch.context() as m:
        m.setattr(evaluation, "solve_optimum", no_solve)
        code, out, err = run(capsys, "evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVT-TC-v2",
                             "--cycles", f"ECE,{cyc}", "--json")
    assert code == 0 and json.loads(out) == first and "stages" not in err
    # other physics (another fingerprint) never reads that cache
    evaluation._memo.clear()
    from cvtgym.envs import paths

    calls = []
    real = evaluation.solve_optimum
    monkeypatch.setattr(paths, "physics_fingerprint", lambda: "other-physics")
    monkeypatch.setattr(evaluation, "solve_optimum", lambda *a, **k: calls.append(a) or real(*a, **k))
    evaluation.optimum_solution("cvtgym/CVT-TC-v2", str(cyc))
    assert len(calls) == 1 and len(list((tmp_path / "cache" / "optimum").glob("*.npz"))) == 3
    # a corrupt cache file is solved again, not trusted
    evaluation._memo.clear()
    for f in (tmp_path / "cache" / "optimum").glob("*.npz"):
        f.write_bytes(b"garbage")
    evaluation.optimum_solution("cvtgym/CVT-TC-v2", str(cyc))
    assert len(calls) == 2
    evaluation._memo.clear()


# ----------------------------------------------------------------------------- conventions
def test_version_and_list(capsys):
    code, out, _ = run(capsys, "list", "envs")
    assert code == 0 and "cvtgym/CVT-TC-LockUp-v2" in out
    code, out, _ = run(capsys, "list", "cycles")
    assert "WLTC" in out and "1800 s" in out and "synthetic" in out
    code, out, _ = run(capsys, "list", "baselines")
    assert "baseline:optimum" in out and "baseline:ool-economy+lockup" in out
    code, out, _ = run(capsys, "list", "vehicles")
    assert out.split() == ["thesis", "thesis_v6"]
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.startswith(f"cvtgym {cvtgym.__version__}")


def test_dependency_floors_and_extras_match_the_code():
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = {d.split(">")[0].split("=")[0].split("<")[0].strip(): d for d in project["dependencies"]}
    assert set(core) == {"numpy", "numba", "gymnasium", "pyyaml", "matplotlib"}
    assert core["numpy"].startswith("numpy>=2")  # np.trapezoid
    assert core["gymnasium"].startswith("gymnasium>=1.1")  # gymnasium.vector.AutoresetMode
    train = " ".join(project["optional-dependencies"]["train"])
    assert "stable-baselines3" in train and "torch" in train
    assert hasattr(np, "trapezoid") and hasattr(gym.vector, "AutoresetMode")


BLOCKER = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name.split(".")[0] in ("torch", "stable_baselines3", "tqdm", "rich", "tensorboard"):
            raise ImportError(f"{name} is blocked (not installed)")
sys.meta_path.insert(0, Block())
import importlib.util
_find = importlib.util.find_spec
def find_spec(name, package=None):
    if name.split(".")[0] in ("torch", "stable_baselines3"):
        return None
    return _find(name, package)
importlib.util.find_spec = find_spec
"""


@pytest.mark.slow
def test_the_env_works_without_the_train_extra(tmp_path):
    """``pip install cvtgym`` without ``[train]``: the envs, the simulator, baselines, the optimum
    and the board work; training and saved agents say which extra they need."""
    script = BLOCKER + f"""
import gymnasium as gym, numpy as np, cvtgym
from cvtgym.agents.cli import main
env = gym.make("cvtgym/CVT-TC-v2"); env.reset(seed=0)
for _ in range(5): env.step(env.action_space.sample())
vec = gym.make_vec("cvtgym/CVPST-v2", num_envs=3, vectorization_mode="vector_entry_point"); vec.reset(seed=0)
vec.step(np.zeros((3, 1), dtype=np.float32))
assert main(["simulate", "--transmission", "cvt-tc", "--cycle", "ECE", "--json"]) == 0
assert main(["evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVT-TC-v2", "--cycles", "ECE"]) == 0
assert main(["list", "envs"]) == 0
assert main(["export-zoo", "--algo", "sac", "--out", r"{tmp_path / 'sac.yml'}"]) == 0  # a YAML file needs no torch
assert main(["train", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--out", r"{tmp_path / 'r'}"]) == 2
assert main(["evaluate", "--policy", r"{AGENT / 'model.zip'}", "--env", "cvtgym/CVT-TC-v2", "--no-optimum"]) == 2
assert not any(m.split(".")[0] in ("torch", "stable_baselines3") for m in sys.modules)
print("OK")
"""
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600,
                         env={**os.environ, "CVTGYM_PROGRESS": "0"})
    assert res.returncode == 0 and res.stdout.strip().endswith("OK"), res.stderr[-2000:]
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("cvtgym: error")]
    assert len(errors) == 2 and all("pip install 'cvtgym[train]'" in e for e in errors), res.stderr


def test_export_zoo_writes_rl_zoo3_hyperparameters(capsys, tmp_path):
    import yaml

    out = tmp_path / "td3.yml"
    code, _, _ = run(capsys, "export-zoo", "--algo", "td3", "--out", out)
    data = yaml.safe_load(out.read_text())
    assert code == 0 and set(data) == set(TRANSMISSION_OF)
    hp = data["cvtgym/CVPST-v2"]
    assert hp["n_timesteps"] == 300000 and hp["noise_type"] == "normal" and hp["noise_std"] == 0.1
    assert hp["policy_kwargs"] == "dict(net_arch=[128, 128], activation_fn=nn.ReLU)"
    assert hp["normalize"] == "dict(norm_obs=True, norm_reward=False, clip_obs=10.0)"
    assert "checkpoint_every" not in hp and "env" not in hp and hp["env_kwargs"] == {"randomize": True}
    tc = data["cvtgym/CVT-TC-v2"]  # td3.yaml's own entry for the CVT-TC: the engine speed, its recipe
    assert tc["env_kwargs"] == {"randomize": True, "action_mode": "engine_speed"}
    assert tc["noise_std"] == 0.26425626654434287 and tc["learning_rate"] == "lin_0.00031487308989917515"
    code, _, _ = run(capsys, "export-zoo", "--algo", "ppo", "--config", ROOT / "configs/agents/ppo_scratch.yaml",
                     "--out", tmp_path / "ppo.yml")
    ppo = yaml.safe_load((tmp_path / "ppo.yml").read_text())["cvtgym/CVPST-v2"]
    assert ppo["learning_rate"] == "lin_0.0003" and ppo["env_kwargs"]["action_mode"] == "ratio_rate"


@pytest.mark.slow
def test_rl_zoo3_trains_on_the_exported_file(tmp_path):
    pytest.importorskip("rl_zoo3", reason="rl-zoo3 is installed by .ci/run when it installs cleanly")
    assert main(["export-zoo", "--algo", "ppo", "--config", str(ROOT / "configs/agents/ppo_scratch.yaml"),
                 "--out", str(tmp_path / "ppo.yml")]) == 0
    res = subprocess.run([sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2",
                          "--gym-packages", "cvtgym", "--conf-file", str(tmp_path / "ppo.yml"), "-n", "512",
                          "--hyperparams", "n_envs:2", "n_steps:64", "batch_size:64", "--eval-freq", "-1",
                          "-f", str(tmp_path / "logs"), "--seed", "0"],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    saved = list((tmp_path / "logs" / "ppo").glob("cvtgym-CVT-TC-v2_*/cvtgym-CVT-TC-v2.zip"))
    assert len(saved) == 1


# ----------------------------------------------------------------------------- plots
def test_scoreboard_chart_shows_gaps_per_cycle_and_the_bsfc_map_has_a_colour_bar(tmp_path):
    from cvtgym.agents.plots import plot_operating_points, plot_scoreboard
    from cvtgym.envs.config import load_vehicle
    from cvtgym.envs.physics import Powertrain
    from cvtgym.envs.physics.simulate import History

    rows = [{"driveline": d, "policy": p, "cycle": c, "fuel_l_per_100km": f, "gap_to_optimum_frac": g}
            for c in ("ECE", "EUDC")
            for d, p, f, g in (("cvt-tc", "optimum", 9.13, 0.0), ("cvt-tc", "ool-economy", 9.40, 0.029),
                               ("cvpst", "ool-performance", 9.22, 0.27), ("ideal car", "ideal", 4.9, -0.46))]
    fig = plot_scoreboard(rows, ["ECE", "EUDC"], tmp_path / "board.png")
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in panels] == ["ECE", "EUDC"]
    ece = panels[0]
    labels = [t.get_text() for t in ece.get_yticklabels()]
    assert labels == ["cvpst: ool-performance", "cvt-tc: ool-economy", "cvt-tc: optimum"]  # sorted, no ideal
    widths = [p.get_width() for p in ece.patches]
    assert widths[0] == 10.0 and widths[1] == pytest.approx(2.9) and widths[2] == 0.0  # capped at 10 %
    texts = [t.get_text() for t in ece.texts]
    assert "9.22 L/100 km, +27.0 %" in texts and "9.40 L/100 km, +2.9 %" in texts
    assert "gap to the optimum (%)" in ece.get_xlabel()
    assert (tmp_path / "board.png").stat().st_size > 20_000
    pt = Powertrain(load_vehicle("thesis"), "cvt-tc")
    hist = History({"engine_speed_radps": [150.0, 200.0], "engine_torque_nm": [50.0, 80.0]})
    fig = plot_operating_points(pt, hist, "ops", tmp_path / "ops.png", stride=1)
    bars = [ax for ax in fig.axes if ax.get_ylabel() == "BSFC (g/kWh)"]
    assert len(bars) == 1
    assert any(t.get_text().endswith("g/kWh") for t in fig.axes[0].texts)


# ----------------------------------------------------------------------------- quitting is never scored
def test_a_run_that_ends_early_has_no_gap_and_never_selects_a_checkpoint():
    """Regression: a SAC seed on the CVPST lost the trace on US06 (terminated) and seed-table read
    its fuel, burnt over the part it drove, as -93 % to the optimum. A run that ends early has no
    gap, does not count as tracked (train's best checkpoint, the sweep's objective), and the tables
    say it lost the trace."""
    import math

    from cvtgym.agents.evaluation import finished_and_tracked, gap_to_optimum, run_episode
    from cvtgym.agents.results import seed_table_markdown
    from cvtgym.agents.sweep import _gap

    env = gym.make("cvtgym/CVT-TC-v2", control="ratio+throttle")

    class Coast:  # hold the ratio, no throttle: the car falls behind the trace
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.array([0.0, 0.0], dtype=np.float32), state

    m = run_episode(env, Coast(), "EUDC")
    # env v2: a lost trace is driven to the end of the cycle (only a stall terminates) and the
    # pedal task's score charges the metres never driven at the trace's distance price
    assert m["trace_lost"] and not m["terminated"]
    opt = evaluation.optimum_solution("cvtgym/CVT-TC-v2", "EUDC")
    assert m["fuel_g"] < opt.fuel_g  # what a plain fuel ratio would have scored below the optimum
    assert gap_to_optimum(m, opt.fuel_g) > 1.0 and not finished_and_tracked(m)
    stalled = {**m, "terminated": True, "engine_stalled": True}  # a run that ended early
    assert math.isnan(gap_to_optimum(stalled, opt.fuel_g)) and not finished_and_tracked(stalled)
    within_but_quit = {**stalled, "within_2kmh_frac": 1.0}  # even a run that stalls while on the trace
    assert not finished_and_tracked(within_but_quit)
    assert _gap({"EUDC": within_but_quit}, {"EUDC": opt.fuel_g})[1] is False
    table = {"cycles": ["EUDC"], "envs": {"cvtgym/CVT-TC-v2": {"seeds": {"SAC": [0, 1]}, "agents": {"SAC": {"EUDC": {
        "fuel_l_per_100km": (6.5, 0.1), "within_2kmh_frac": (0.9, 0.1), "gap_to_optimum_frac": (0.02, 0.0),
        "lost_seeds": 1}}}, "baselines": {}}}}
    assert "(+2.0 ± 0.0 %; 1 seed lost the trace)" in seed_table_markdown(table)


def test_the_physics_fingerprint_ignores_the_training_side(tmp_path):
    """The solved optima are cached under the physics' fingerprint: an env, vehicle, baseline or
    physics file changes it; the agents' hyperparameters and the sweeps' search spaces do not."""
    from cvtgym.envs.paths import fingerprint_of

    for rel in ("envs/physics/engine.py", "envs/data/map.csv", "baselines/optimum.py", "configs/envs/default.yaml",
                "configs/vehicles/thesis.yaml", "configs/agents/ppo.yaml", "configs/sweeps/ppo.yaml"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("x: 1\n")
    base = fingerprint_of(tmp_path)
    for rel, changes in (("configs/agents/ppo.yaml", False), ("configs/sweeps/ppo.yaml", False),
                         ("configs/envs/default.yaml", True), ("configs/vehicles/thesis.yaml", True),
                         ("envs/physics/engine.py", True), ("envs/data/map.csv", True), ("baselines/optimum.py", True)):
        (tmp_path / rel).write_text("x: 2\n")
        assert (fingerprint_of(tmp_path) != base) == changes, rel
        (tmp_path / rel).write_text("x: 1\n")
    (tmp_path / "configs/agents/new.yaml").write_text("y: 1\n")
    assert fingerprint_of(tmp_path) == base
