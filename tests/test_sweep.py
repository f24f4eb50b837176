"""Sweeps on Optuna (issue 17): two workers share a study with nothing lost or run twice, a
SIGKILLed worker's trial is failed by heartbeat and re-run by a live worker, on the journal file
and on a real PostgreSQL; seed sweeps feed the seed table; the report; one-line errors.

PostgreSQL: a throwaway cluster (``initdb`` + ``pg_ctl``, unix socket only) per test session;
without the server binaries these tests skip, unless ``CVTGYM_REQUIRE_POSTGRES=1`` (``.ci/run``
sets it), where they fail."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna", reason="the sweep extra is not installed")

from cvtgym.agents.cli import main  # noqa: E402
from cvtgym.agents.sweep import close_storage, open_storage  # noqa: E402

pytestmark = pytest.mark.slow

TINY = """
default:
  n_envs: 4
  n_steps: 32
  batch_size: 64
  n_epochs: 1
  total_timesteps: 1024
  policy_kwargs: {net_arch: [16, 16], activation_fn: tanh}
  validation_cycles: [ECE]
  env: {randomize: false, train_cycles: [ECE], action_mode: ratio_rate}
"""
SPACE = """
learning_rate: {type: float, low: 1.0e-4, high: 1.0e-3, log: true}
policy_kwargs.net_arch: {type: categorical, choices: [[16, 16], [32, 32]]}
"""
PG_BIN_DIRS = ("/usr/lib/postgresql/15/bin", "/usr/lib/postgresql/16/bin", "/usr/local/bin", "/usr/bin")


def _pg_bin(name: str) -> str | None:
    for d in PG_BIN_DIRS:
        if (Path(d) / name).is_file():
            return str(Path(d) / name)
    return shutil.which(name)


@pytest.fixture(scope="session")
def pg_url():
    initdb, pg_ctl = _pg_bin("initdb"), _pg_bin("pg_ctl")
    if initdb is None or pg_ctl is None:
        if os.environ.get("CVTGYM_REQUIRE_POSTGRES") == "1":
            pytest.fail("PostgreSQL server binaries (initdb, pg_ctl) not found, and CVTGYM_REQUIRE_POSTGRES=1")
        pytest.skip("PostgreSQL server binaries (initdb, pg_ctl) not found")
    import tempfile

    base = Path(tempfile.mkdtemp(prefix="cvtgym-pg-"))  # under /tmp: pytest's own folders are root-only
    data, sock = base / "data", base / "sock"
    sock.mkdir()
    as_user: list[str] = []
    if os.geteuid() == 0:  # the server refuses to run as root: the cluster belongs to postgres
        shutil.chown(base, "postgres")
        shutil.chown(sock, "postgres")
        as_user = ["runuser", "-u", "postgres", "--"]
    subprocess.run([*as_user, initdb, "-D", str(data), "-A", "trust", "-U", "postgres", "--no-sync"], check=True,
                   capture_output=True)
    port = "55432"
    opts = f"-k {sock} -p {port} -c listen_addresses='' -c fsync=off"
    subprocess.run([*as_user, pg_ctl, "-D", str(data), "-o", opts, "-l", str(base / "log"), "-w", "start"],
                   check=True, capture_output=True)
    try:
        import sqlalchemy

        admin = sqlalchemy.create_engine(f"postgresql+psycopg://postgres@/postgres?host={sock}&port={port}",
                                         isolation_level="AUTOCOMMIT")
        with admin.connect() as conn:
            conn.execute(sqlalchemy.text("CREATE DATABASE sweeps"))
        admin.dispose()
        yield f"postgresql+psycopg://postgres@/sweeps?host={sock}&port={port}"
    finally:
        subprocess.run([*as_user, pg_ctl, "-D", str(data), "-m", "fast", "-w", "stop"], capture_output=True)
        shutil.rmtree(base, ignore_errors=True)


@pytest.fixture(params=["journal", "postgresql"])
def storage(request, tmp_path):
    if request.param == "journal":
        return None
    return request.getfixturevalue("pg_url")


def _files(tmp_path: Path) -> tuple[Path, Path]:
    cfg, space = tmp_path / "tiny.yaml", tmp_path / "space.yaml"
    cfg.write_text(TINY)
    space.write_text(SPACE)
    return cfg, space


def _worker(tmp_path: Path, study: str, storage: str | None, n_trials: int, *extra: str) -> subprocess.Popen:
    cfg, space = _files(tmp_path)
    argv = [sys.executable, "-m", "cvtgym.agents.cli", "sweep", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2",
            "--study", study, "--n-trials", str(n_trials), "--config", str(cfg), "--space", str(space),
            "--torch-threads", "1", "--heartbeat-interval", "1", "--grace-period", "5", *extra]
    if storage:
        argv += ["--storage", storage]
    return subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "CVTGYM_PROGRESS": "0"})


def _trials(tmp_path: Path, study: str, storage: str | None, best: bool = False):
    """The study's trials (and its best trial), read with a storage closed again afterwards."""
    cwd = os.getcwd()
    os.chdir(tmp_path)  # the journal file lives under ./runs/sweeps
    store = open_storage(storage, study)
    try:
        s = optuna.load_study(study_name=study, storage=store)
        return (s.get_trials(), s.best_trial) if best else s.get_trials()
    finally:
        close_storage(store)
        os.chdir(cwd)


def _wait(procs, timeout=400):
    outs = []
    for p in procs:
        out, err = p.communicate(timeout=timeout)
        outs.append((p.returncode, out, err))
    return outs


def test_two_workers_share_a_study_with_no_duplicate_and_no_loss(tmp_path, storage):
    study = "share"
    procs = [_worker(tmp_path, study, storage, 4), _worker(tmp_path, study, storage, 4)]
    for code, _, err in _wait(procs):
        assert code == 0, err[-2000:]
    trials = _trials(tmp_path, study, storage)
    states = [t.state.name for t in trials]
    assert len(trials) == 4 and set(states) <= {"COMPLETE", "PRUNED"}, states
    assert len({t.number for t in trials}) == 4
    dirs = {t.user_attrs["run_dir"] for t in trials}
    assert len(dirs) == 4
    workers = {t.user_attrs["worker"] for t in trials}
    assert len(workers) == 2  # both worked
    for t in trials:
        if t.state.name == "COMPLETE":
            assert (tmp_path / t.user_attrs["run_dir"] / "final" / "meta.json").is_file()


def test_a_killed_worker_trial_is_failed_by_heartbeat_and_rerun(tmp_path, storage):
    study = "kill"
    long = ("--n-timesteps", "8192")  # long enough to be killed inside
    victim = _worker(tmp_path, study, storage, 2, *long)
    deadline = time.time() + 240
    running = []
    while time.time() < deadline and not running:
        time.sleep(0.5)
        try:
            running = [t for t in _trials(tmp_path, study, storage) if t.state.name == "RUNNING"]
        except Exception:  # the study does not exist yet
            running = []
    assert running, "the victim never started a trial"
    time.sleep(1.0)  # mid-trial
    victim.send_signal(signal.SIGKILL)
    victim.communicate(timeout=60)
    killed = running[0].number
    survivor = _worker(tmp_path, study, storage, 2, *long)
    [(code, out, err)] = _wait([survivor])
    assert code == 0, err[-2000:]
    trials = {t.number: t for t in _trials(tmp_path, study, storage)}
    assert trials[killed].state.name == "FAIL" and trials[killed].user_attrs["fail_reason"] == "stale"
    retries = [t for t in trials.values() if t.user_attrs.get("retry_of") == killed]
    assert len(retries) == 1 and retries[0].state.name in ("COMPLETE", "PRUNED")
    assert retries[0].user_attrs["run_dir"] == trials[killed].user_attrs["run_dir"]  # resumed in place
    finished = [t for t in trials.values() if t.state.name in ("COMPLETE", "PRUNED")]
    assert len(finished) == 2
    assert not [t for t in trials.values() if t.state.name in ("RUNNING", "WAITING")]
    completed_params = [json.dumps(t.params, sort_keys=True) for t in finished]
    assert len(set(completed_params)) == len(completed_params)  # nothing ran twice to completion


def test_seed_sweep_feeds_the_seed_table_and_the_report(tmp_path, capsys):
    study = "seeds"
    [(code, out, err)] = _wait([_worker(tmp_path, study, None, 2, "--enqueue", "seeds=0-1")])
    assert code == 0, err[-2000:]
    trials = _trials(tmp_path, study, None)
    assert sorted(t.params["seed"] for t in trials) == [0, 1] and {t.state.name for t in trials} == {"COMPLETE"}
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        code = main(["seed-table", "--study", study, "--cycles", "ECE"])
        table = capsys.readouterr().out
        assert code == 0 and "2 seeds" in table and "optimum" in table
        code = main(["sweep-report", "--study", study, "--out", "report"])
        assert code == 0
    finally:
        os.chdir(cwd)
    report = tmp_path / "report"
    assert (report / "trials.md").read_text().count("| COMPLETE |") == 2
    assert (report / "history.png").stat().st_size > 10_000 and (report / "best.yaml").is_file()


def test_sweep_report_of_a_search_writes_the_best_config_and_the_figures(tmp_path, capsys):
    study = "report"
    [(code, out, err)] = _wait([_worker(tmp_path, study, None, 3, "--pruner", "none")])
    assert code == 0, err[-2000:]
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        assert main(["sweep-report", "--study", study, "--out", "rep"]) == 0
        from cvtgym.agents.sb3_config import load_agent_config

        cfg = load_agent_config("ppo", "cvtgym/CVT-TC-v2", "rep/best.yaml")
    finally:
        os.chdir(cwd)
    _, best = _trials(tmp_path, study, None, best=True)
    assert cfg["learning_rate"] == pytest.approx(best.params["learning_rate"])
    assert cfg["total_timesteps"] == 1024
    for name in ("history.png", "importances.png", "parallel.png", "trials.md", "trials.json"):
        assert (tmp_path / "rep" / name).stat().st_size > 100, name


@pytest.mark.parametrize("extra,needle", [
    (["--storage", "mongodb://localhost/x"], "--storage 'mongodb://localhost/x': expected postgresql+psycopg://"),
    (["--storage", "postgresql+psycopg://nobody@127.0.0.1:1/none"], "cannot open the database"),
    (["--space", "{space_bad}"], "unknown key 'learning_rat' for ppo (did you mean 'learning_rate'?)"),
    (["--space", "{space_type}"], "expected {type: float|int|categorical"),
    (["--enqueue", "seeds=5-1"], "runs backwards"),
    (["--trial-seeds", "0"], "--trial-seeds = 0: must be at least 1"),
    (["--trial-seeds", "2", "--enqueue", "seeds=0-1"], "a seed sweep runs one seed per trial"),
])
def test_sweep_bad_input_is_one_line_and_exit_2(tmp_path, capsys, extra, needle):
    cfg, _ = _files(tmp_path)
    bad = tmp_path / "bad.yaml"
    bad.write_text("learning_rat: {type: float, low: 1.0e-4, high: 1.0e-3}\n")
    typ = tmp_path / "typ.yaml"
    typ.write_text("gamma: {type: normal, mean: 0.9}\n")
    extra = [e.format(space_bad=bad, space_type=typ) for e in extra]
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        code = main(["sweep", "--algo", "ppo", "--env", "cvtgym/CVT-TC-v2", "--study", "bad", "--config", str(cfg),
                     *extra])
    finally:
        os.chdir(cwd)
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and needle in err, err


def test_seed_aware_search_scores_a_trial_by_its_worst_seed_and_a_retry_keeps_finished_seeds(tmp_path, capsys):
    """Issue 24 item 1: ``--trial-seeds 2 --seed-objective worst`` trains each trial's parameters on
    seeds 0 and 1 and its value is the larger of their best gaps; a retry of the trial (what a dead
    worker's trial becomes) re-trains no seed that finished."""
    study = "seedaware"
    [(code, _, err)] = _wait([_worker(tmp_path, study, None, 1, "--pruner", "none", "--trial-seeds", "2",
                                      "--seed-objective", "worst")])
    assert code == 0, err[-2000:]
    [trial] = _trials(tmp_path, study, None)
    gaps = trial.user_attrs["seed_gaps"]
    assert trial.state.name == "COMPLETE" and sorted(gaps) == ["0", "1"]
    assert trial.value == pytest.approx(max(gaps.values())) and gaps["0"] != gaps["1"]
    dirs = [tmp_path / d for d in trial.user_attrs["run_dirs"]]
    metas = [json.loads((d / "final" / "meta.json").read_text()) for d in dirs]
    assert [m["seed"] for m in metas] == [0, 1] and [d.name for d in dirs] == ["seed_0", "seed_1"]
    stamps = [(d / "final" / "meta.json").stat().st_mtime_ns for d in dirs]
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        assert main(["seed-table", "--study", study, "--cycles", "ECE"]) == 0
        assert "2 seeds" in capsys.readouterr().out
        store = open_storage(None, study)
        optuna.load_study(study_name=study, storage=store).enqueue_trial(trial.params, user_attrs={"retry_of": 0})
        close_storage(store)
    finally:
        os.chdir(cwd)
    [(code, _, err)] = _wait([_worker(tmp_path, study, None, 2, "--pruner", "none", "--trial-seeds", "2",
                                      "--seed-objective", "worst")])
    assert code == 0, err[-2000:]
    retry = _trials(tmp_path, study, None)[1]
    assert retry.state.name == "COMPLETE" and retry.value == pytest.approx(trial.value)
    assert [(d / "final" / "meta.json").stat().st_mtime_ns for d in dirs] == stamps
    # a worker asking the same study for another objective is refused in one line
    [(code, _, err)] = _wait([_worker(tmp_path, study, None, 3, "--trial-seeds", "2")])
    assert code == 2 and "seed_objective = 'worst'; this worker asked for 'mean'" in err, err[-2000:]


def test_a_new_study_of_the_same_name_never_resumes_the_old_runs(tmp_path):
    """Regression: trial run dirs are named by trial number, so a study deleted and started again
    under the same name met the old trial_0 with its checkpoints and "resumed" a finished run."""
    study = "again"
    [(code, _, err)] = _wait([_worker(tmp_path, study, None, 1, "--pruner", "none")])
    assert code == 0, err[-2000:]
    marker = tmp_path / "runs" / "sweeps" / study / "trial_0" / "sweep_trial.json"
    first = json.loads(marker.read_text())
    (tmp_path / "runs" / "sweeps" / f"{study}.journal").unlink()
    [(code, _, err)] = _wait([_worker(tmp_path, study, None, 1, "--pruner", "none")])
    assert code == 0, err[-2000:]
    second = json.loads(marker.read_text())
    assert first["trial"] == second["trial"] == 0 and first["study_uid"] != second["study_uid"]
    meta = json.loads((tmp_path / "runs" / "sweeps" / study / "trial_0" / "final" / "meta.json").read_text())
    assert meta["resumed_from"] is None and meta["num_timesteps"] >= 1024
