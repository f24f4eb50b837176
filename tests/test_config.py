from __future__ import annotations

import dataclasses
import re

import pytest

from cvtgym.envs.config import ConfigError, load_vehicle, params_from_mapping, vehicle_names
from cvtgym.envs.physics import params as P

SUFFIXES = ("_s", "_m", "_mps", "_mps2", "_radps", "_nm", "_n", "_w", "_j", "_kg", "_kgm2",
            "_gps", "_g", "_frac", "_pct", "_ps", "_kgpm3", "_jpg", "_gpl", "_spm", "_nmpradps", "_m2")
UNITLESS = {"rotating_mass_factor", "final_drive_ratio", "final_drive_eff", "drag_coeff", "rolling_coeff_a",
            "map", "lockup", "lockup_speed_ratio", "stall_drop_speed_ratio", "ratio_min", "ratio_max",
            "efficiency_map", "efficiency_map_final_drive_eff", "sun_ring_ratio", "countershaft_ratio",
            "variator_ratio_min", "variator_ratio_max", "stepup_ratios", "stepup_eff", "overall_ratio_min",
            "overall_ratio_max", "clutch_capacity_factor", "gear_ratios", "gearbox_eff", "shift_schedule",
            "idle_governor_gain_per_radps", "name", "source", "vehicle", "engine", "torque_converter",
            "cvt", "cvpst", "automatic", "rev_limiter_band_frac",
            # model choices (names, no unit)
            "full_load_low_speed", "efficiency_extrapolation", "efficiency_continuation", "shift_logic"}


def test_every_vehicle_config_loads():
    names = vehicle_names()
    assert {"thesis", "thesis_v6"} <= set(names)
    for n in names:
        p = load_vehicle(n)
        assert p.source


def test_thesis_config_equals_spec_values():
    p = load_vehicle("thesis")
    v = p.vehicle
    assert (v.mass_kg, v.wheel_radius_m, v.final_drive_ratio, v.final_drive_eff) == (1300, 0.3273, 4.125, 0.98)
    assert (v.frontal_area_m2, v.drag_coeff, v.air_density_kgpm3) == (1.9, 0.30, 1.227)
    assert v.wind_mps == pytest.approx(5 / 3.6)
    assert (p.cvt.ratio_min, p.cvt.ratio_max) == (0.434, 2.326)
    assert p.automatic.gear_ratios == (2.77, 1.54, 1.00, 0.69)


def test_every_parameter_field_carries_a_unit_suffix_or_is_dimensionless():
    for cls in (*P.COMPONENTS.values(), P.PowertrainParams):
        for f in dataclasses.fields(cls):
            assert f.name in UNITLESS or f.name.endswith(SUFFIXES), f"{cls.__name__}.{f.name}"


@pytest.mark.parametrize(
    "mapping,msg",
    [
        ({"source": "x", "vehicle": {"mas_kg": 3}}, r"unknown key vehicle\.mas_kg \(did you mean 'mass_kg'\?\)"),
        ({"source": "x", "vehicle": {"mass_kg": -3}},
         r"vehicle\.mass_kg = -3\.0: allowed range is \[300\.0, 5000\.0\]"),
        ({"source": "x", "cvt": {"ratio_min": 1.4, "ratio_max": 1.2}},
         r"cvt\.ratio_min = 1\.4 must be below cvt\.ratio_max = 1\.2"),
        ({"source": "x", "vehicle": {"mass_kg": "heavy"}}, r"vehicle\.mass_kg = 'heavy': expected a number"),
        ({"source": "x", "engine": {"map": "v8"}}, r"engine\.map = 'v8'; valid: fc_si102_v6, fc_si95"),
        ({"vehicle": {}}, r"key 'source' is required"),
        ({"source": "x", "vehicles": {}}, r"unknown key 'vehicles' \(did you mean 'vehicle'\?\)"),
        ({"source": "x", "torque_converter": {"lockup": "sometimes"}},
         r"lockup = 'sometimes'; valid: never, schedule, agent"),
    ],
)
def test_bad_config_is_refused_with_one_clear_line(mapping, msg):
    with pytest.raises(ConfigError, match=msg) as exc:
        params_from_mapping(mapping, "bad.yaml")
    assert "\n" not in str(exc.value)


def test_unknown_vehicle_lists_valid_names():
    msg = "unknown vehicle 'thesus' (did you mean 'thesis'?); valid: thesis, thesis_v6"
    with pytest.raises(ConfigError, match=re.escape(msg)):
        load_vehicle("thesus")


def test_broken_yaml_file_is_refused(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("source: x\nvehicle: [1, 2\n")
    with pytest.raises(ConfigError, match=r"broken\.yaml: line \d+ is not valid YAML"):
        load_vehicle(str(path))


def test_the_default_env_file_is_the_documented_defaults():
    """configs/envs/default.yaml spells out EnvConfig's defaults; the two must not drift apart."""
    from cvtgym.envs.env_config import EnvConfig, load_env_config

    assert load_env_config("default") == EnvConfig()


def test_the_cycle_split_is_disjoint_in_content():
    """Training, validation and test cycles share no cycle, counting what a cycle is made of."""
    from cvtgym.envs.env_config import load_env_config
    from cvtgym.envs.physics.cycles import cycle_content

    cfg = load_env_config()
    sets = [set().union(*map(cycle_content, s)) for s in (cfg.train_cycles, cfg.validation_cycles, cfg.test_cycles)]
    assert not (sets[0] & sets[1]) and not (sets[0] & sets[2]) and not (sets[1] & sets[2])
    assert {"ARTEMIS-URBAN", "ARTEMIS-RURAL", "JAPAN-10-15", "UDDS", "US06"} <= set(cfg.test_cycles)
    assert cycle_content("NEDC") == {"ECE", "EUDC"} and cycle_content("ftp75") == {"UDDS"}
    for bad, shared in ((dict(train_cycles=["NEDC"], validation_cycles=["ECE"]), "ECE"),
                        (dict(test_cycles=["FTP-75"], train_cycles=["UDDS"]), "UDDS"),
                        (dict(validation_cycles=["ARTEMIS-MOTORWAY-150"]), "ARTEMIS-MOTORWAY")):
        with pytest.raises(ConfigError, match=f"share {shared}"):
            load_env_config(**bad)
