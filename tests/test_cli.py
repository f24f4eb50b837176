"""The cvtgym command line: JSON contracts and one-line errors."""

from __future__ import annotations

import json

import pytest

from cvtgym.agents.benchmark import KINDS, MPC_HORIZONS_S, baselines_for, find_agents
from cvtgym.agents.checks import TRANSMISSION_OF
from cvtgym.agents.cli import main
from cvtgym.agents.evaluation import PRETRAINED_DIR
from cvtgym.agents.exploit import OPTIMUM_TOLERANCE

EVENT_KEYS = {"energy_residual_frac", "shift_count", "downshift_count", "peak_accel_mps2"}
ACCEL_KEYS = {"t_0_100_s", "d_0_100_m", "v_max_kmh", "t_vmax_s", "d_vmax_m", "t_0_1000m_s",
              "v_at_1000m_kmh", "a_avg_0_35s_mps2", "a_avg_0_120s_mps2"} | EVENT_KEYS
SIM_KEYS = {"fuel_l_per_100km", "fuel_g", "distance_m", "trace_rmse_kmh", "trace_max_abs_error_kmh",
            "within_2kmh_frac", "trace_lost", "transmission_efficiency", "losses_j"} | EVENT_KEYS


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_simulate_json_has_exactly_the_contract_keys(capsys, tmp_path):
    plot = tmp_path / "ece.png"
    code, out, _ = run(capsys, "simulate", "--transmission", "cvt-tc", "--cycle", "ECE",
                       "--controller", "ool-economy", "--json", "--plot", str(plot))
    assert code == 0
    data = json.loads(out)
    assert set(data) == SIM_KEYS
    assert 5.0 < data["fuel_l_per_100km"] < 15.0
    assert set(data["losses_j"]) >= {"torque_converter", "transmission", "final_drive", "brakes", "aero", "rolling"}
    assert plot.stat().st_size > 10_000


def test_accel_json_has_exactly_the_contract_keys(capsys):
    code, out, _ = run(capsys, "accel", "--transmission", "automatic", "--json", "--dt", "0.05")
    assert code == 0
    data = json.loads(out)
    assert set(data) == ACCEL_KEYS
    assert 9.0 < data["t_0_100_s"] < 14.0
    assert 170.0 < data["v_max_kmh"] < 220.0


def test_the_automatic_downshifts_on_nedc_and_the_trace_has_every_step(capsys, tmp_path):
    trace = tmp_path / "nedc.csv"
    code, out, _ = run(capsys, "simulate", "--transmission", "automatic", "--cycle", "NEDC", "--json",
                       "--trace", str(trace))
    assert code == 0
    data = json.loads(out)
    assert data["downshift_count"] >= 8 and data["shift_count"] > data["downshift_count"]
    assert abs(data["energy_residual_frac"]) < 1e-3 and data["peak_accel_mps2"] < 5.0
    rows = trace.read_text().splitlines()
    header = rows[0].split(",")
    assert {"t_s", "v_mps", "v_ref_mps", "gear", "locked", "fuel_rate_gps", "energy_clutch_j"} <= set(header)
    t = [float(r.split(",")[0]) for r in rows[1:]]
    assert max(b - a for a, b in zip(t, t[1:], strict=False)) <= 0.1 + 1e-9 and t[-1] > 1170.0
    gears = [float(r.split(",")[header.index("gear")]) for r in rows[1:]]
    assert gears[-1] == 0.0  # it stops in first


def test_accel_trace_and_a_v6_fuel_run_is_refused_in_one_line(capsys, tmp_path):
    trace = tmp_path / "wot.csv"
    code, _, _ = run(capsys, "accel", "--transmission", "cvpst", "--trace", str(trace))
    assert code == 0 and len(trace.read_text().splitlines()) > 1000
    code, out, err = run(capsys, "simulate", "--transmission", "cvt-tc", "--cycle", "ECE", "--vehicle", "thesis_v6")
    assert code != 0 and out == ""
    assert len(err.strip().splitlines()) == 1 and "acceleration runs only" in err


@pytest.mark.parametrize(
    "argv,msg",
    [
        (["simulate", "--transmission", "cvt-tc", "--cycle", "MARS"], "unknown cycle 'MARS'; valid: ECE, EUDC"),
        (["simulate", "--transmission", "cvt-tc", "--cycle", "ECE", "--vehicle", "tank"],
         "unknown vehicle 'tank'; valid: thesis, thesis_v6"),
        (["simulate", "--transmission", "automatic", "--cycle", "ECE", "--controller", "ool-economy"],
         "does not drive transmission 'automatic'; valid: shift-map"),
        (["simulate", "--transmission", "cvt-tc", "--cycle", "ECE", "--controller", "magic"],
         "unknown controller 'magic'; valid: ool-economy, ool-performance, shift-map"),
    ],
)
def test_bad_names_fail_with_one_line(capsys, argv, msg):
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert msg in err
    assert len(err.strip().splitlines()) == 1


def test_unknown_transmission_lists_valid_ones(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["accel", "--transmission", "dct"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'dct'" in err and all(t in err for t in ("cvt-tc", "cvpst", "automatic"))


def test_every_subcommand_has_help(capsys):
    for cmd in ("accel", "simulate", "thesis"):
        with pytest.raises(SystemExit) as exc:
            main([cmd, "--help"])
        assert exc.value.code == 0
        assert "usage: cvtgym" in capsys.readouterr().out


@pytest.mark.slow
def test_thesis_report_end_to_end(tmp_path, capsys):
    code = main(["thesis", "--out", str(tmp_path)])
    assert code == 0
    res = json.loads((tmp_path / "results.json").read_text())
    acc = res["acceleration"]["results"]
    fuel = res["fuel"]["results"]
    for tx in ("cvt-tc", "cvpst", "automatic"):
        assert 7.0 < acc[tx]["t_0_100_s"] < 16.0
        assert 170.0 < acc[tx]["v_max_kmh"] < 220.0
        assert fuel[tx]["ECE"]["fuel_l_per_100km"] > fuel[tx]["EUDC"]["fuel_l_per_100km"]
        assert 3.0 < fuel[tx]["EUDC"]["fuel_l_per_100km"] < 15.0
    for c in ("ECE", "EUDC"):
        assert res["fuel"]["ideal"][c]["fuel_l_per_100km"] < min(fuel[t][c]["fuel_l_per_100km"] for t in fuel)
    report = (tmp_path / "report.md").read_text()
    assert "| 0-100 km/h time (s) |" in report
    assert len(list(tmp_path.glob("*.png"))) == 9


EVAL_KEYS = {"fuel_l_per_100km", "fuel_g", "distance_m", "trace_rmse_kmh", "within_2kmh_frac", "episode_return",
             "trace_deviation_m", "tracking_g",
             "terminated", "optimum_fuel_g", "gap_to_optimum_frac", "trace_lost", "engine_stalled"}


def test_evaluate_baseline_json_with_gap_to_the_optimum(capsys):
    code, out, _ = run(capsys, "evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVPST-v2",
                       "--cycles", "ECE", "--json")
    assert code == 0
    data = json.loads(out)
    assert set(data) == {"ECE"} and set(data["ECE"]) == EVAL_KEYS
    assert data["ECE"]["gap_to_optimum_frac"] > 0.0
    assert data["ECE"]["within_2kmh_frac"] >= 0.99


def test_evaluate_phases_split_the_fuel_and_locate_the_ece_gap_in_braking(capsys):
    """``--phases`` splits every gram of the run and of the optimum's replay into standing,
    accelerating, cruising and braking. The finding it was built for (issue 24): on ECE the economy
    OOL never holds the overrun fuel cut-off while braking and the optimum does, so braking is
    where ECE's gap is (ool-economy on the CVT-TC: +1.0 of its +1.8 g)."""
    code, out, _ = run(capsys, "evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVT-TC-v2",
                       "--cycles", "ECE", "--phases", "--json")
    assert code == 0
    m = json.loads(out)["ECE"]
    assert set(m) == EVAL_KEYS | {"fuel_by_phase_g", "decel_cutoff_frac", "optimum_fuel_by_phase_g",
                                  "optimum_decel_cutoff_frac"}
    mine, best = m["fuel_by_phase_g"], m["optimum_fuel_by_phase_g"]
    assert list(mine) == list(best) == ["stand", "accel", "cruise", "decel"]
    assert sum(mine.values()) == pytest.approx(m["fuel_g"], rel=1e-9)
    assert sum(best.values()) == pytest.approx(m["optimum_fuel_g"], rel=1e-9)
    assert all(g >= 0.0 for g in (*mine.values(), *best.values()))
    excess = {k: mine[k] - best[k] for k in mine}
    assert max(excess, key=excess.__getitem__) == "decel", excess
    assert m["decel_cutoff_frac"] < 0.05 < 0.3 < m["optimum_decel_cutoff_frac"] <= 1.0
    code, text, _ = run(capsys, "evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVT-TC-v2",
                        "--cycles", "ECE", "--phases")
    assert code == 0 and "fuel by phase (g)" in text
    assert [line.split()[0] for line in text.splitlines()[-4:]] == ["stand", "accel", "cruise", "decel"]


def test_trace_phase_classifies_a_step_by_the_reference():
    from cvtgym.agents.evaluation import trace_phase

    assert trace_phase(0.0, 0.05, 1.0) == "stand"
    assert trace_phase(0.0, 0.5, 1.0) == "accel"
    assert trace_phase(10.0, 10.05, 1.0) == "cruise"
    assert trace_phase(10.0, 9.5, 1.0) == "decel"
    assert trace_phase(10.0, 9.95, 0.1) == "decel"  # -0.5 m/s2 over a short period


@pytest.mark.parametrize(
    "argv,msg",
    [
        (["--policy", "baseline:magic"], "unknown baseline 'magic'; valid: ool-economy"),
        (["--policy", "missing/model.zip"], "model file 'missing/model.zip' does not exist"),
        (["--policy", "baseline:ool-economy", "--env", "cvtgym/Car-v9"], "unknown env 'cvtgym/Car-v9' for evaluation"),
        (["--policy", "baseline:ool-economy", "--cycles", "MOON"], "unknown cycle 'MOON'"),
    ],
)
def test_evaluate_bad_input_one_line(capsys, argv, msg):
    full = ["evaluate", "--env", "cvtgym/CVT-TC-v2", "--no-optimum", *argv]
    code, _, err = run(capsys, *full)
    assert code == 2 and msg in err and len(err.strip().splitlines()) == 1


def test_evaluate_corrupt_model_and_stats_fail_with_one_line(capsys, tmp_path):
    bad = tmp_path / "model.zip"
    bad.write_bytes(b"not a zip")
    code, _, err = run(capsys, "evaluate", "--policy", str(bad), "--env", "cvtgym/CVT-TC-v2", "--no-optimum")
    assert code == 2 and "is not an SB3 .zip archive" in err and len(err.strip().splitlines()) == 1
    import zipfile

    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("data", "{}")
    code, _, err = run(capsys, "evaluate", "--policy", str(bad), "--env", "cvtgym/CVT-TC-v2", "--no-optimum",
                       "--env-kwargs", "{}")
    assert code == 2 and "could not be loaded" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_benchmark_quick_writes_the_scoreboard(tmp_path, capsys):
    code = main(["benchmark", "--quick", "--out", str(tmp_path)])
    assert code == 0
    n_agents = {e: sum(env_id == e for _, env_id, _ in find_agents()) for e in TRANSMISSION_OF}
    res = json.loads((tmp_path / "results.json").read_text())
    rows = res["rows"]
    for env_id in TRANSMISSION_OF:
        for cycle in ("ECE", "EUDC"):
            mine = [r for r in rows if r["env_id"] == env_id and r["cycle"] == cycle]
            opt = [r for r in mine if r["policy"] == "optimum"]
            assert len(opt) == 1
            # the optimum's row is its replay in the env, and equals what the solver booked
            assert opt[0]["fuel_g"] == pytest.approx(opt[0]["optimum_fuel_g"], rel=1e-3)
            others = [r for r in mine if r["policy"] != "optimum"]
            servo = int(env_id != "cvtgym/CVT-TC-LockUp-v2")  # ool-economy through the agents' servo
            assert len(others) == len(baselines_for(env_id)) + servo + n_agents[env_id] + len(MPC_HORIZONS_S)
            # the MPC rows, on the trace; the rows grouped by kind in the board's order
            mpc = [r for r in mine if r["policy"].startswith("mpc H=")]
            assert [r["policy"] for r in mpc] == [f"mpc H={h} s" for h in MPC_HORIZONS_S]
            assert all(r["within_2kmh_frac"] >= 0.99 for r in mpc)
            order = [KINDS.index(r["kind"]) for r in mine]
            assert order == sorted(order) and {r["kind"] for r in mine} >= {"rule-based", "mpc", "optimum"}
            assert all(r["trained_on"] for r in mine if r["policy"].startswith("agent:"))
            # no row of the board below the optimum beyond its tolerance
            assert all(r["fuel_g"] >= opt[0]["fuel_g"] * (1 - OPTIMUM_TOLERANCE) for r in others), \
                [(r["policy"], r["gap_to_optimum_frac"]) for r in others]
    assert {r["policy"] for r in rows} >= {"shift-map", "ideal"}
    md = (tmp_path / "scoreboard.md").read_text()
    assert "| cvt-tc | ool-economy |" in md and "| cvpst | optimum |" in md
    assert "| cvt-tc lock-up | ool-economy+lockup |" in md
    assert (tmp_path / "scoreboard.csv").read_text().startswith("driveline,policy,kind,cycle,fuel_l_per_100km")
    assert (tmp_path / "scoreboard.png").stat().st_size > 10_000
    # operating points of ool-economy, the optimum and every agent, per env and cycle
    assert len(list(tmp_path.glob("ops_*.png"))) == 2 * (2 * len(TRANSMISSION_OF) + sum(n_agents.values()))


def test_evaluate_on_a_trace_beyond_the_powertrain_scores_against_its_optimum(capsys):
    """US06 asks for more than the 1.9 L car can give at a few seconds: the optimum there is the
    best the env's own dynamics allow (the driver falls behind as every policy's does)."""
    code, out, _ = run(capsys, "evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVPST-v2",
                       "--cycles", "US06", "--json")
    assert code == 0
    data = json.loads(out)["US06"]
    assert data["within_2kmh_frac"] < 0.99  # the car cannot follow every second
    assert data["optimum_fuel_g"] < data["fuel_g"] and data["gap_to_optimum_frac"] == pytest.approx(
        data["fuel_g"] / data["optimum_fuel_g"] - 1.0)
    code, _, err = run(capsys, "evaluate", "--policy", "baseline:dp-optimal", "--env", "cvtgym/CVPST-v2")
    assert code == 2 and "baseline:dp-optimal is gone: baseline:optimum" in err and len(err.strip().splitlines()) == 1


def test_scoreboard_markdown_bolds_the_optimum_and_splits_the_lockup_env():
    from cvtgym.agents.benchmark import _markdown

    def row(env_id, drv, policy, kind, cycle, fuel, gap, trained=None):
        return {"driveline": drv, "env_id": env_id, "policy": policy, "kind": kind, "trained_on": trained,
                "cycle": cycle, "fuel_l_per_100km": fuel, "fuel_g": fuel * 100, "gap_to_optimum_frac": gap,
                "within_2kmh_frac": 0.98}

    rows = [row("cvtgym/CVPST-v2", "cvpst", "ool-economy", "rule-based", "ECE", 7.65, 0.053),
            row("cvtgym/CVPST-v2", "cvpst", "agent:x", "distilled", "ECE", 7.28, 0.0028, ["ECE", "synthetic"]),
            row("cvtgym/CVPST-v2", "cvpst", "optimum", "optimum", "ECE", 7.26, 0.0),
            row("cvtgym/CVT-TC-LockUp-v2", "cvt-tc lock-up", "optimum", "optimum", "ECE", 8.21, 0.0)]
    md = _markdown({"rows": rows, "cycles": ["ECE"], "agents": ["agent:x"], "wall_time_s": 1.0})
    assert "| cvpst | ool-economy | rule-based | 7.65 (+5.30 %) | 0.980 |  |" in md
    assert "| cvpst | agent:x | distilled | 7.28 (+0.28 %) | 0.980 | ECE, synthetic |" in md
    assert "| cvpst | optimum | optimum | **7.26** | 0.980 |" in md
    assert "| cvt-tc lock-up | optimum | optimum | **8.21** |" in md
    assert "†" not in md
    # below the optimum's fuel at a lower share within 2 km/h: marked and explained (the CVPST MPC at H = 5 s on
    # TRIP-URBAN, -0.46 % at 0.9947 against the optimum's 0.9973); at the optimum's share it would be a floor bug
    rows.append({**row("cvtgym/CVPST-v2", "cvpst", "mpc H=5 s", "mpc", "ECE", 7.22, -0.0055), "within_2kmh_frac": 0.97})
    md = _markdown({"rows": rows, "cycles": ["ECE"], "agents": ["agent:x"], "wall_time_s": 1.0})
    assert "| cvpst | mpc H=5 s | mpc | 7.22 (-0.55 %†) | 0.970 |" in md
    assert md.count("†: below the optimum's fuel") == 1




def test_seed_table_markdown_groups_agents_and_lists_every_baseline():
    from cvtgym.agents.results import _agent_label, seed_table_markdown

    assert _agent_label({"algo": "ppo", "env_kwargs": {"action_mode": "ool_residual"}}) == "PPO (residual on the OOL)"
    assert _agent_label({"algo": "sac", "env_kwargs": {}}) == "SAC (from scratch, ratio_rate)"
    agent = {"fuel_l_per_100km": (9.32, 0.02), "within_2kmh_frac": (0.995, 0.0), "gap_to_optimum_frac": (0.02, 0.002)}
    base = {"fuel_l_per_100km": 9.40, "within_2kmh_frac": 0.99, "gap_to_optimum_frac": 0.029}
    opt = {"fuel_l_per_100km": 9.13, "within_2kmh_frac": 1.0, "gap_to_optimum_frac": 0.0}
    table = {"cycles": ["ECE"], "envs": {"cvtgym/CVT-TC-v2": {
        "seeds": {"PPO (residual on the OOL)": [0, 1, 2]}, "agents": {"PPO (residual on the OOL)": {"ECE": agent}},
        "baselines": {"ool-economy": {"ECE": base}, "optimum": {"ECE": opt}}}}}
    md = seed_table_markdown(table)
    assert "| cvtgym/CVT-TC-v2 | PPO (residual on the OOL), 3 seeds | 9.32 ± 0.02 (+2.0 ± 0.2 %) | 0.995 |" in md
    assert "| cvtgym/CVT-TC-v2 | ool-economy | 9.40 (+2.9 %) | 0.990 |" in md
    assert "| cvtgym/CVT-TC-v2 | optimum | **9.13** | 1.000 |" in md
    # a seed whose checkpoints never all tracked the validation cycles is scored on its final model, and named
    table["envs"]["cvtgym/CVT-TC-v2"]["untracked_seeds"] = {"PPO (residual on the OOL)": [2]}
    assert ("| PPO (residual on the OOL), 3 seeds (seed 2: no checkpoint tracked the validation cycles, the final "
            "model scored) |") in seed_table_markdown(table)


def test_runs_with_a_decaying_learning_rate_are_a_group_of_their_own(tmp_path):
    """Two recipes of one algorithm and action mode (a constant and a linearly decaying learning
    rate) are never pooled as seeds of one group, in the seed table nor the learning curves."""
    from cvtgym.agents.curves import curve_group
    from cvtgym.agents.results import _agent_label, learning_rate_schedule

    const, lin, bare = tmp_path / "const", tmp_path / "lin", tmp_path / "bare"
    for d, text in ((const, "learning_rate: 0.0003\n"), (lin, "learning_rate: {schedule: linear, initial: 0.001}\n")):
        d.mkdir()
        (d / "config.yaml").write_text(text)
    bare.mkdir()
    assert [learning_rate_schedule(d) for d in (const, lin, bare)] == ["constant", "linear", "constant"]
    meta = {"algo": "td3", "env_kwargs": {}}
    assert _agent_label(meta, const) == "TD3 (from scratch, ratio_rate)"
    assert _agent_label(meta, lin) == "TD3 (from scratch, ratio_rate, linear learning rate)"
    curve = {"env_id": "cvtgym/CVT-TC-v2", "algo": "td3", "action_mode": "ratio_rate"}
    assert curve_group(curve) == "cvtgym/CVT-TC-v2 TD3 ratio_rate"
    lin_curve = {**curve, "learning_rate_schedule": "linear"}
    assert curve_group(lin_curve, short=True) == "CVT-TC-v2 TD3 ratio_rate lr linear"


def test_two_recipes_with_one_label_are_two_groups(tmp_path):
    """Regression: TD3 with SAC's recipe and TD3 with its sweep's trial 2 (both a linear learning rate
    on the ratio rate) were pooled as six seeds of one group in the seed table and the time to
    solution. Runs of one label but different configs get their recipe's digest in the name; the
    seeds of one recipe stay one group, under the plain label."""
    from cvtgym.agents.curves import curve_groups
    from cvtgym.agents.results import distinct_labels, recipe_digest

    runs = {}
    for name, text in (("a0", "gamma: 0.9\nbatch_size: 128\n"), ("a1", "batch_size: 128\ngamma: 0.9  # same\n"),
                       ("b0", "gamma: 0.8\nbatch_size: 128\n")):
        runs[name] = tmp_path / name
        runs[name].mkdir()
        (runs[name] / "config.yaml").write_text(text)
    da, da1, db = (recipe_digest(runs[n]) for n in ("a0", "a1", "b0"))
    assert da == da1 != db and len(da) == 6 and recipe_digest(tmp_path) == ""
    names = distinct_labels([("TD3", da), ("TD3", da1), ("TD3", db), ("SAC", da)])
    assert names == [f"TD3, recipe {da}", f"TD3, recipe {da}", f"TD3, recipe {db}", "SAC"]
    curve = {"env_id": "cvtgym/CVT-TC-v2", "algo": "td3", "action_mode": "ratio_rate"}
    assert curve_groups([{**curve, "recipe": da}, {**curve, "recipe": da1}]) == ["cvtgym/CVT-TC-v2 TD3 ratio_rate"] * 2
    assert len(set(curve_groups([{**curve, "recipe": da}, {**curve, "recipe": db}], short=True))) == 2


def test_seed_table_scores_a_finished_run_without_a_tracked_checkpoint_on_its_final_model(tmp_path):
    import shutil

    from cvtgym.agents.results import _run_meta, seed_table

    run = tmp_path / "run"
    (run / "final").mkdir(parents=True)
    src = PRETRAINED_DIR / "ppo-cvt-tc"
    for f in ("model.zip", "vecnormalize.pkl", "meta.json"):
        shutil.copy(src / f, run / "final" / f)
    with pytest.raises(ValueError, match="has no best/meta.json"):
        _run_meta(run)  # shipping still needs a tracked best
    table = seed_table([run], ("ECE",))
    entry = table["envs"]["cvtgym/CVT-TC-v2"]
    meta = json.loads((src / "meta.json").read_text())
    seed, scored = meta["seed"], meta["scored"]["ECE"]
    assert entry["untracked_seeds"] == {"PPO (from scratch, ratio_rate)": [seed]}
    mean, _ = entry["agents"]["PPO (from scratch, ratio_rate)"]["ECE"]["fuel_l_per_100km"]
    assert mean == pytest.approx(scored["fuel_l_per_100km"], rel=1e-6)
    assert entry["agents"]["PPO (from scratch, ratio_rate)"]["ECE"]["per_seed_within_2kmh_frac"] == [
        scored["within_2kmh_frac"]]
    # the command too, with its operating-point figure of the run
    assert main(["seed-table", str(run), "--cycles", "ECE", "--out", str(tmp_path / "t.md")]) == 0
    assert f"seed {seed}: no checkpoint tracked" in (tmp_path / "t.md").read_text()
    assert (tmp_path / "t_ops_CVT-TC-v2_ratio_rate_ECE.png").is_file()


def test_seed_table_refuses_an_empty_cycle_list(capsys):
    code, _, err = run(capsys, "seed-table", "runs/none", "--cycles", " ,")
    assert code == 2 and "give at least one cycle name" in err
