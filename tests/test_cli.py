"""The cvtgym command line: JSON contracts and one-line errors."""

from __future__ import annotations

import json

import pytest

from cvtgym.agents.benchmark import find_agents
from cvtgym.agents.cli import main
from cvtgym.agents.evaluation import TRANSMISSION_OF

EVENT_KEYS = {"energy_residual_frac", "shift_count", "downshift_count", "peak_accel_mps2"}
ACCEL_KEYS = {"t_0_100_s", "d_0_100_m", "v_max_kmh", "t_vmax_s", "d_vmax_m", "t_0_1000m_s",
              "v_at_1000m_kmh", "a_avg_0_35s_mps2", "a_avg_0_120s_mps2"} | EVENT_KEYS
SIM_KEYS = {"fuel_l_per_100km", "fuel_g", "distance_m", "trace_rmse_kmh", "trace_max_abs_error_kmh",
            "within_2kmh_frac", "transmission_efficiency", "losses_j"} | EVENT_KEYS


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
             "terminated", "dp_fuel_g", "gap_to_dp_frac"}


def test_evaluate_baseline_json_with_gap_to_dp(capsys):
    code, out, _ = run(capsys, "evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVPST-v1",
                       "--cycles", "ECE", "--json")
    assert code == 0
    data = json.loads(out)
    assert set(data) == {"ECE"} and set(data["ECE"]) == EVAL_KEYS
    assert data["ECE"]["gap_to_dp_frac"] >= 0.0
    assert data["ECE"]["within_2kmh_frac"] >= 0.99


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
    full = ["evaluate", "--env", "cvtgym/CVT-TC-v1", "--no-dp", *argv]
    code, _, err = run(capsys, *full)
    assert code == 2 and msg in err and len(err.strip().splitlines()) == 1


def test_evaluate_corrupt_model_and_stats_fail_with_one_line(capsys, tmp_path):
    bad = tmp_path / "model.zip"
    bad.write_bytes(b"not a zip")
    code, _, err = run(capsys, "evaluate", "--policy", str(bad), "--env", "cvtgym/CVT-TC-v1", "--no-dp")
    assert code == 2 and "is not an SB3 .zip archive" in err and len(err.strip().splitlines()) == 1
    import zipfile

    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("data", "{}")
    code, _, err = run(capsys, "evaluate", "--policy", str(bad), "--env", "cvtgym/CVT-TC-v1", "--no-dp")
    assert code == 2 and "could not be loaded" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_benchmark_quick_writes_the_scoreboard(tmp_path, capsys):
    code = main(["benchmark", "--quick", "--out", str(tmp_path)])
    assert code == 0
    n_agents = {drv: sum(TRANSMISSION_OF[e] == drv for _, e, _ in find_agents()) for drv in ("cvt-tc", "cvpst")}
    res = json.loads((tmp_path / "results.json").read_text())
    rows = res["rows"]
    for drv in ("cvt-tc", "cvpst"):
        for cycle in ("ECE", "EUDC"):
            floor = [r for r in rows if r["driveline"] == drv and r["cycle"] == cycle and r["policy"] == "dp-floor"]
            assert len(floor) == 1
            others = [r for r in rows if r["driveline"] == drv and r["cycle"] == cycle
                      and r["policy"] not in ("dp-floor", "dp-optimal") and not r["policy"].startswith("agent:")]
            assert len(others) == 5  # four rule-based baselines and ool-economy through the speed servo
            assert all(r["fuel_g"] >= floor[0]["fuel_g"] for r in others)
            agents = [r for r in rows if r["driveline"] == drv and r["cycle"] == cycle
                      and r["policy"].startswith("agent:")]
            assert len(agents) == n_agents[drv] >= 1
    assert {r["policy"] for r in rows} >= {"shift-map", "ideal"}
    md = (tmp_path / "scoreboard.md").read_text()
    assert "| cvt-tc | ool-economy |" in md and "| cvpst | dp-floor |" in md
    assert (tmp_path / "scoreboard.csv").read_text().startswith("driveline,policy,cycle,fuel_l_per_100km")
    assert (tmp_path / "scoreboard.png").stat().st_size > 10_000
    # operating points of ool-economy, dp-optimal and every agent, per driveline and cycle
    assert len(list(tmp_path.glob("ops_*.png"))) == 2 * (2 * 2 + sum(n_agents.values()))


def test_evaluate_on_a_trace_beyond_the_powertrain_scores_against_the_banded_floor(capsys):
    """US06 asks for more than the 1.9 L car can give: the floor there is the banded DP."""
    code, out, _ = run(capsys, "evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVPST-v1",
                       "--cycles", "US06", "--json")
    assert code == 0
    data = json.loads(out)["US06"]
    assert data["within_2kmh_frac"] < 0.99  # the car cannot follow every second
    assert data["dp_fuel_g"] < data["fuel_g"] and data["gap_to_dp_frac"] == pytest.approx(
        data["fuel_g"] / data["dp_fuel_g"] - 1.0)
    code, _, err = run(capsys, "evaluate", "--policy", "baseline:dp-optimal", "--env", "cvtgym/CVPST-v1",
                       "--cycles", "US06")
    assert code == 2 and "dp-optimal has no exact-following path on US06 to replay" in err


def test_scoreboard_marks_a_banded_floor_and_names_its_cycle():
    from cvtgym.agents.benchmark import _markdown

    def row(policy, cycle, fuel, gap, band=0.0):
        return {"driveline": "cvpst", "policy": policy, "cycle": cycle, "fuel_l_per_100km": fuel, "fuel_g": fuel * 100,
                "gap_to_dp_frac": gap, "within_2kmh_frac": 0.98, "band_kmh": band}

    rows = [row("ool-economy", "ECE", 8.14, 0.028), row("ool-economy", "US06", 7.73, 0.064),
            row("dp-floor", "ECE", 7.92, 0.0), row("dp-floor", "US06", 7.27, 0.0, band=2.0)]
    md = _markdown({"rows": rows, "cycles": ["ECE", "US06"], "agents": [], "wall_time_s": 1.0})
    assert "| cvpst | dp-floor | **7.92** | **7.27** *banded* |" in md
    assert "(US06 here)" in md and "+-2 km/h" in md
    plain = _markdown({"rows": rows[:1] + rows[2:3], "cycles": ["ECE"], "agents": [], "wall_time_s": 1.0})
    assert "banded" not in plain and "The DP floor follows the trace exactly. " in plain
