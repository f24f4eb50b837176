"""Road grade in cycles: the loader reads ``grade_pct`` or ``grade_frac``, names unused columns, and
the simulator, the envs (state, observation, vector faces) and the optimum drive on it."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import cvtgym  # noqa: F401
from cvtgym.agents.cli import main
from cvtgym.baselines.dp import solve_dp
from cvtgym.envs.physics import Powertrain, load_cycle
from cvtgym.envs.physics.cycles import UnusedColumnWarning, parse_cycle_csv, synthetic_hilly_cycle
from cvtgym.envs.physics.simulate import simulate_cycle
from cvtgym.envs.physics.units import GRAVITY_MPS2, KMH_TO_MPS
from cvtgym.envs.task import draw_setup


def _write(path, rows, grade_col="grade_pct", extra=""):
    head = "time_s,speed_kmh" + (f",{grade_col}" if grade_col else "") + (f",{extra}" if extra else "")
    lines = [head] + [",".join(f"{x:g}" for x in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _eudc_on(tmp_path, grade_of_t, name="hill.csv"):
    """EUDC with the grade ``grade_of_t(t)`` (percent) in a grade_pct column."""
    c = load_cycle("EUDC")
    rows = [(t, v * 3.6, grade_of_t(t)) for t, v in zip(c.time_s, c.speed_mps, strict=True)]
    return _write(tmp_path / name, rows)


def test_grade_columns_in_percent_or_as_a_fraction():
    pct = parse_cycle_csv("time_s,speed_kmh,grade_pct\n0,0,0\n1,10,3\n2,10,-4.5\n", "a.csv")
    frac = parse_cycle_csv("time_s,speed_kmh,grade_frac\n0,0,0\n1,10,0.03\n2,10,-0.045\n", "b.csv")
    np.testing.assert_allclose(frac.grade_pct, pct.grade_pct)
    assert pct.has_grade and pct.grade_at(1.5) == pytest.approx(-0.75)
    flat = parse_cycle_csv("time_s,speed_kmh\n0,0\n1,10\n", "c.csv")
    assert flat.grade_pct is None and not flat.has_grade and flat.grade_at(0.5) == 0.0


@pytest.mark.parametrize(("body", "msg"), [
    ("time_s,speed_kmh,grade_pct,grade_frac\n0,0,0,0\n", "both grade_pct and grade_frac"),
    ("time_s,speed_kmh,grade_pct\n0,0,0\n1,5,25\n", r"row 3: grade_pct = 25.0 outside \[-22, 22\]"),
    ("time_s,speed_kmh,grade_frac\n0,0,0\n1,5,-0.3\n", r"row 3: grade_frac = -0.3 outside \[-0.22, 0.22\]"),
    ("time_s,speed_kmh,grade_pct\n0,0,0\n1,5,up\n", r"row 3: grade_pct = 'up' is not a number"),
])
def test_a_bad_grade_column_is_refused_in_one_line(body, msg):
    with pytest.raises(ValueError, match=msg) as exc:
        parse_cycle_csv(body, "bad.csv")
    assert "\n" not in str(exc.value)


def test_a_column_the_loader_does_not_read_is_named_never_dropped_silently():
    with pytest.warns(UnusedColumnWarning, match=r"u\.csv: column\(s\) 'altitude_m', 'road_type' not used"):
        parse_cycle_csv("time_s,speed_kmh,altitude_m,road_type\n0,0,1,1\n1,5,2,1\n", "u.csv")


def test_the_cli_prints_a_warning_as_one_line(tmp_path, capsys):
    import warnings

    path = _write(tmp_path / "extra.csv", [(0, 0, 0, 0), (1, 10, 1, 1), (2, 0, 1, 2)], extra="altitude_m")
    with warnings.catch_warnings():
        warnings.simplefilter("default")  # as outside pytest, where warnings are not errors
        code = main(["simulate", "--transmission", "cvt-tc", "--cycle", str(path), "--json"])
    err = capsys.readouterr().err
    assert code == 0
    assert err.strip().splitlines() == ["cvtgym: warning: extra.csv: column(s) 'altitude_m' not used (the loader "
                                        "reads time_s, speed_kmh and one of grade_pct, grade_frac)"]


def test_the_simulator_climbs_the_hill_and_books_its_work(tmp_path, thesis):
    pt = Powertrain(thesis, "cvt-tc")
    flat = simulate_cycle(pt, load_cycle("EUDC"))
    up = simulate_cycle(pt, load_cycle(str(_eudc_on(tmp_path, lambda t: 3.0))))
    m, ex = up.metrics, flat.metrics
    assert m["fuel_g"] > 1.2 * ex["fuel_g"] and not m["trace_lost"]
    assert abs(m["energy_residual_frac"]) < 1e-9
    # the grade term is the climb's potential energy: m g sin(theta) over the distance driven
    theta = np.arctan(0.03)
    assert m["losses_j"]["grade"] == pytest.approx(thesis.vehicle.mass_kg * GRAVITY_MPS2 * np.sin(theta)
                                                   * m["distance_m"], rel=1e-9)
    assert ex["losses_j"]["grade"] == 0.0
    assert up.history.array("grade_pct").max() == pytest.approx(3.0)


def test_the_env_drives_on_the_cycles_grade_and_observes_it_now(tmp_path):
    hill = str(_eudc_on(tmp_path, lambda t: 4.0 if 100 <= t < 200 else 0.0))
    env = gym.make("cvtgym/CVT-TC-v2")
    col = env.unwrapped.observation_names.index("grade")
    obs, info = env.reset(seed=0, options={"cycle": hill})
    assert info["grade_pct"] == 0.0 and obs[col] == 0.0  # the car's own grade; the road at t = 0 is flat
    seen = []
    while True:
        obs, r, te, tr, info = env.step(np.zeros(1, dtype=np.float32))
        seen.append((env.unwrapped.core.state.t_s[0], obs[col]))
        if te or tr:
            break
    t, g = np.array(seen).T
    np.testing.assert_allclose(g[(t >= 101) & (t <= 199)], 4.0 / 25.0, rtol=1e-6)  # / 25: the entry's scale
    assert np.all(g[(t < 99) | (t > 201)] == 0.0)
    flat = gym.make("cvtgym/CVT-TC-v2")
    flat.reset(seed=0, options={"cycle": "EUDC"})
    while True:
        _, _, te2, tr2, flat_info = flat.step(np.zeros(1, dtype=np.float32))
        if te2 or tr2:
            break
    assert info["fuel_g"] > flat_info["fuel_g"] * 1.05  # the same actions, 100 s up a 4 % hill


def test_the_cars_own_grade_adds_to_the_cycles(tmp_path, thesis):
    import dataclasses

    from cvtgym.envs.env_config import load_env_config
    from cvtgym.envs.task import TaskCore

    hill = load_cycle(str(_eudc_on(tmp_path, lambda t: 2.0)))
    cfg = load_env_config()
    pt = Powertrain(dataclasses.replace(thesis, vehicle=dataclasses.replace(thesis.vehicle, grade_pct=1.5)), "cvt-tc")
    core = TaskCore(pt, cfg, "cycle", 2)
    setups = [draw_setup(cfg, pt, "cycle", np.random.default_rng(0), {"cycle": c}) for c in (hill, "EUDC")]
    core.reset_slots(np.ones(2, dtype=bool), setups)
    core.step(np.zeros((2, 1)))
    np.testing.assert_allclose(core.state.grade_pct, [3.5, 1.5])


def test_vector_slots_on_hilly_and_flat_cycles_equal_single_envs(tmp_path):
    hill = str(_eudc_on(tmp_path, lambda t: 5.0 * np.sin(t / 30.0)))
    vec = gym.make_vec("cvtgym/CVPST-v2", num_envs=2, vectorization_mode="vector_entry_point",
                       autoreset_mode="SAME_STEP")
    vec.reset(seed=[3, 4], options={"cycle": hill})
    singles = [gym.make("cvtgym/CVPST-v2") for _ in range(2)]
    for i, e in enumerate(singles):
        e.reset(seed=3 + i, options={"cycle": hill})
    rng = np.random.default_rng(0)
    for _ in range(120):
        a = rng.uniform(-1, 1, (2, 1)).astype(np.float32)
        obs, r, *_ = vec.step(a)
        for i, e in enumerate(singles):
            o, ri, *_ = e.step(a[i])
            np.testing.assert_array_equal(o, obs[i])
            assert ri == r[i]


def test_the_optimum_solves_the_hilly_cycle_and_its_replay_books_its_fuel(tmp_path):
    from cvtgym.baselines.optimum import OptimumReplayPolicy, solve_optimum

    hill = str(_eudc_on(tmp_path, lambda t: 3.0 * np.sin(t / 40.0)))
    res = solve_optimum("cvtgym/CVT-TC-v2", hill, n_bins=40, n_actions=9)
    flat = solve_optimum("cvtgym/CVT-TC-v2", "EUDC", n_bins=40, n_actions=9)
    assert res.fuel_g != pytest.approx(flat.fuel_g, rel=1e-3)
    env = gym.make("cvtgym/CVT-TC-v2")
    pol = OptimumReplayPolicy(res)
    obs, _ = env.reset(seed=0, options={"cycle": hill})
    state = None
    while True:
        a, state = pol.predict(obs, state)
        obs, _, te, tr, info = env.step(a)
        if te or tr:
            break
    assert info["fuel_g"] == pytest.approx(res.fuel_g, rel=1e-12)


def test_the_optimum_cache_keys_the_grade(tmp_path):
    from cvtgym.agents.evaluation import _optimum_key

    flat = load_cycle(str(_eudc_on(tmp_path, lambda t: 0.0, "flat.csv")))
    hill = load_cycle(str(_eudc_on(tmp_path, lambda t: 1.0, "hill.csv")))
    assert _optimum_key("cvtgym/CVT-TC-v2", flat, ()) != _optimum_key("cvtgym/CVT-TC-v2", hill, ())


def test_the_backward_dp_refuses_a_hilly_cycle(tmp_path, thesis):
    hill = load_cycle(str(_eudc_on(tmp_path, lambda t: 1.0)))
    with pytest.raises(ValueError, match="backward DP models a road of constant grade"):
        solve_dp(Powertrain(thesis, "cvt-tc"), hill)


def test_synthetic_hilly_cycles_are_seeded_bounded_and_trainable():
    a = synthetic_hilly_cycle(np.random.default_rng(5), 600)
    b = synthetic_hilly_cycle(np.random.default_rng(5), 600)
    np.testing.assert_array_equal(a.grade_pct, b.grade_pct)
    assert a.has_grade and np.max(np.abs(a.grade_pct)) <= 5.0 + 1e-12 and np.ptp(a.grade_pct) > 2.0
    env = gym.make("cvtgym/CVT-TC-v2", train_cycles=["synthetic-hilly"])
    _, info = env.reset(seed=1)
    assert info["cycle"] == "synthetic-hilly"
    core = env.unwrapped.core
    assert bool(core.slots["hilly"][0]) and np.ptp(core.grade[0, : int(core.slots["ref_len"][0])]) > 1.0


def test_evaluate_on_a_hilly_user_cycle_against_its_own_optimum(tmp_path, capsys):
    hill = str(_eudc_on(tmp_path, lambda t: 2.0 * np.sin(t / 50.0)))
    code = main(["evaluate", "--policy", "baseline:ool-economy", "--env", "cvtgym/CVT-TC-v2", "--cycles", hill,
                 "--json"])
    assert code == 0
    m = json.loads(capsys.readouterr().out)["hill.csv"]
    assert m["optimum_fuel_g"] < m["fuel_g"] and 0.0 < m["gap_to_optimum_frac"] < 0.05


def test_a_car_behind_its_trace_sees_the_grade_of_the_traces_time(tmp_path):
    """The documented choice (cycles.py): grade is a function of the cycle's time."""
    path = _write(tmp_path / "ramp.csv", [(0, 0, 0), (10, 36, 0), (20, 36, 6), (40, 36, 6)])
    c = load_cycle(str(path))
    assert c.grade_at(15.0) == pytest.approx(3.0) and c.speed_at(15.0) == pytest.approx(36 * KMH_TO_MPS)
