from __future__ import annotations

import numpy as np
import pytest

from cvtgym.envs.physics.cycles import cycle_names, load_cycle, parse_cycle_csv, synthetic_cycle


@pytest.mark.parametrize(
    "name,duration,km",
    [("ECE", 195, 0.994), ("EUDC", 400, 6.955), ("WLTC", 1800, 23.27)],
)
def test_cycle_duration_and_distance(name, duration, km):
    c = load_cycle(name)
    assert c.duration_s == pytest.approx(duration, rel=1e-3)
    assert c.distance_m / 1000 == pytest.approx(km, rel=1e-3)


def test_every_registry_cycle_loads_and_names_are_lenient():
    for name in cycle_names():
        c = load_cycle(name)
        assert c.speed_mps.min() >= 0 and np.all(np.diff(c.time_s) > 0)
    assert load_cycle("ftp75").name == "FTP-75"
    assert load_cycle("wltc").name == "WLTC"


def test_unknown_cycle_lists_valid_names():
    with pytest.raises(ValueError, match=r"unknown cycle 'NEDX'; valid: ECE, EUDC"):
        load_cycle("NEDX")


@pytest.mark.parametrize(
    "body,msg",
    [
        ("time_s,speed_kmh\n0,0\n2,10\n1,5\n", r"row 4: time_s = 1.0 not after 2.0"),
        ("time_s,speed_kmh\n0,0\n1,nan\n", r"row 3: speed_kmh = 'nan' is not finite"),
        ("time_s,speed_kmh\n0,0\n1,-3\n", r"row 3: speed_kmh = -3.0 outside \[0, 250.0\]"),
        ("time_s,speed_kmh\n0,0\n1,abc\n", r"row 3: speed_kmh = 'abc' is not a number"),
        ("t,v\n0,0\n", r"missing column 'time_s'"),
    ],
)
def test_malformed_cycle_csv_is_refused_with_one_line(tmp_path, body, msg):
    path = tmp_path / "bad.csv"
    path.write_text(body)
    with pytest.raises(ValueError, match=msg) as exc:
        load_cycle(str(path))
    assert "\n" not in str(exc.value)


def test_user_csv_loads():
    c = parse_cycle_csv("time_s,speed_kmh\n0,0\n1,3.6\n2,0\n", "mine.csv")
    assert c.distance_m == pytest.approx(1.0)


def test_synthetic_cycle_is_seeded_and_plausible():
    a = synthetic_cycle(np.random.default_rng(7), 600)
    b = synthetic_cycle(np.random.default_rng(7), 600)
    c = synthetic_cycle(np.random.default_rng(8), 600)
    np.testing.assert_array_equal(a.speed_mps, b.speed_mps)
    assert not np.array_equal(a.speed_mps, c.speed_mps)
    assert a.duration_s == 600 and a.speed_mps[0] == 0 and a.speed_mps[-1] == 0
    assert np.max(np.abs(np.diff(a.speed_mps))) <= 1.6
    assert a.distance_m > 1000


def test_shipped_cycles_are_parsed_once_and_shared_read_only():
    a, b = load_cycle("ECE"), load_cycle("ece")
    assert a is b
    with pytest.raises(ValueError, match="read-only"):
        a.speed_mps[0] = 1.0


def test_the_generated_trips_are_seeded_graded_end_at_rest_and_match_the_shipped_files():
    """envs/physics/trips.py: the shipped TRIP-* files are what bench/make_trips.py writes from their
    seeds (to the files' rounding), graded within their steepest grade (motorways within two thirds),
    ending at rest, with stops on urban roads."""
    import importlib.util
    from pathlib import Path

    from cvtgym.envs.physics.trips import realistic_trip

    path = Path(__file__).resolve().parents[1] / "bench" / "make_trips.py"
    spec = importlib.util.spec_from_file_location("make_trips", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for name, (_, seed, sections, grade) in mod.TRIPS.items():
        made = realistic_trip(np.random.default_rng(seed), 1500.0, grade, sections, name)
        shipped = load_cycle(name)
        assert shipped.has_grade and shipped.duration_s == 1500.0
        np.testing.assert_allclose(shipped.speed_mps, made.speed_mps, atol=0.006 / 3.6)
        np.testing.assert_allclose(shipped.grade_pct, made.grade_pct, atol=6e-4)
        assert np.abs(shipped.grade_pct).max() <= grade + 1e-3 and shipped.speed_mps[-1] == 0.0
    urban = load_cycle("TRIP-URBAN")
    assert (urban.speed_mps < 0.1).mean() > 0.1 and urban.speed_mps.max() * 3.6 < 60.0
    a = realistic_trip(np.random.default_rng(7), 600.0, 4.0, ("rural", "motorway"))
    b = realistic_trip(np.random.default_rng(7), 600.0, 4.0, ("rural", "motorway"))
    np.testing.assert_array_equal(a.speed_mps, b.speed_mps)
    with pytest.raises(ValueError, match="sections: 'city'"):
        realistic_trip(np.random.default_rng(0), sections=("city",))
