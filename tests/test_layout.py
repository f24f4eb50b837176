"""The shape of the code (issue 13): one room per component, named records, one observation
table, one import name."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import cvtgym
from cvtgym.envs.cvt_env import CvtRatioEnv
from cvtgym.envs.observation import (
    OBSERVATION,
    ObservationDecoder,
    observation_bounds,
    observation_columns,
    observation_layout,
    observation_names,
    observation_size,
    observation_table_markdown,
    observe,
)
from cvtgym.envs.physics import Powertrain
from cvtgym.envs.physics.automatic import AutomaticParams, SteppedTab
from cvtgym.envs.physics.belt_cvt import BeltTab, CvtParams
from cvtgym.envs.physics.driver import DriverParams, DriverTab
from cvtgym.envs.physics.engine import EngineParams, EngineTab
from cvtgym.envs.physics.launch_clutch import LaunchClutchTab
from cvtgym.envs.physics.power_split import CvpstParams, SplitTab
from cvtgym.envs.physics.road import VehicleParams, VehicleTab
from cvtgym.envs.physics.torque_converter import TcTab, TorqueConverterParams
from cvtgym.envs.reward import RewardTab, RewardWeights

ROOT = Path(cvtgym.__file__).resolve().parent


# ---------------------------------------------------------------------- rooms and tables
_DERIVED = {  # table fields that are not parameters of the room's dataclass (data and derived inputs)
    (VehicleTab, VehicleParams): set(),
    (EngineTab, EngineParams): {
        "speed_grid_radps", "speed_grid_uniform", "torque_grid_nm", "torque_grid_uniform", "fuel_map_gps",
        "fuel_at_min_torque_gps", "willans_slope_gpspnm", "wot_torque_nm", "ct_torque_nm", "fuel_at_min_torque_slopes",
        "willans_slope_slopes", "wot_torque_slopes", "ct_torque_slopes", "max_speed_radps", "curve_speed_grid_radps"},
    (TcTab, TorqueConverterParams): {
        "speed_ratio", "capacity", "torque_ratio", "capacity_slopes", "torque_ratio_slopes", "coast_speed_ratio",
        "coast_capacity", "coast_torque_ratio"},
    (BeltTab, CvtParams): {
        "efficiency_ratio", "efficiency_ratio_uniform", "efficiency_speed_radps", "efficiency_speed_uniform",
        "efficiency_torque_nm", "efficiency_torque_uniform", "efficiency", "loss_extrapolation", "torque_loss_coeff"},
    (SplitTab, CvpstParams): {"efficiency_tangent"},
    (LaunchClutchTab, CvpstParams): {"engine_peak_torque_nm"},
    (SteppedTab, AutomaticParams): set(),
    (DriverTab, DriverParams): set(),
    (RewardTab, RewardWeights): set(),
}


@pytest.mark.parametrize(("tab", "params"), list(_DERIVED), ids=[t.__name__ for t, _ in _DERIVED])
def test_table_fields_carry_their_parameters_names(tab, params):
    names = {f.name for f in dataclasses.fields(params)}
    assert set(tab._fields) - names == _DERIVED[(tab, params)]


def test_a_parameter_reaches_the_compiled_tables_under_its_own_name(thesis):
    cvpst = dataclasses.replace(thesis.cvpst, clutch_release_speed_radps=95.0, stepup_min_dwell_s=2.5)
    tc = dataclasses.replace(thesis.torque_converter, lockup_capacity_nm=321.0)
    engine = dataclasses.replace(thesis.engine, rev_limiter_band_frac=0.03)
    params = dataclasses.replace(thesis, cvpst=cvpst, torque_converter=tc, engine=engine)
    rec = Powertrain(params, "cvpst").tab[0]
    assert rec["clutch"]["clutch_release_speed_radps"] == 95.0
    assert rec["unit"]["split"]["stepup_min_dwell_s"] == 2.5
    assert rec["engine"]["rev_limiter_band_frac"] == 0.03
    assert Powertrain(params, "cvt-tc").tab[0]["tc"]["lockup_capacity_nm"] == 321.0


def test_state_outputs_and_ledger_are_named_records(thesis):
    pt = Powertrain(thesis, "cvpst")
    s = pt.initial_state(3, v_mps=np.array([0.0, 5.0, 10.0]))
    assert s.data.dtype.names[:3] == ("t_s", "v_mps", "x_m")
    s.v_mps = [1.0, 2.0, 3.0]  # fields are views of the records the compiled step writes
    assert s.data["v_mps"].tolist() == [1.0, 2.0, 3.0]
    from cvtgym.envs.physics.driveline import LOSS_TERMS, StepInputs

    new, out = pt.step(s, StepInputs(np.ones(3), np.zeros(3), np.zeros(3)), 0.05)
    assert set(LOSS_TERMS) <= set(new.energy_j) and np.all(new.t_s == 0.05)
    assert out.data.dtype.names[0] == "engine_torque_nm" and out.engine_torque_nm.shape == (3,)


def _compiles(tree: ast.Module) -> bool:
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") in ("njit", "numpy_face"):
            return True
    return False


def _package_files() -> list[Path]:
    return sorted(p for folder in ("envs", "baselines", "agents") for p in (ROOT / folder).rglob("*.py"))


@pytest.mark.parametrize("path", [p for p in _package_files() if _compiles(ast.parse(p.read_text()))],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_every_module_with_compiled_code_guards_its_cache(path):
    """A module whose functions inline other files' kernels must drop its cache when they change."""
    last = ast.parse(path.read_text()).body[-1]
    assert ast.unparse(last) == "drop_stale_caches(globals())"


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = "." * node.level + (node.module or "")
            out.add(base)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
    return out


def test_layering_envs_never_imports_agents_and_physics_stays_light():
    for path in (ROOT / "envs").rglob("*.py"):
        bad = {m for m in _imports(path) if "agents" in m.split(".")}
        assert not bad, (path, bad)
    heavy_packages = ("gymnasium", "torch", "matplotlib", "stable_baselines3", "yaml")
    for path in (ROOT / "envs" / "physics").glob("*.py"):
        heavy = {m for m in _imports(path) if m.split(".")[0] in heavy_packages}
        assert not heavy, (path, heavy)


# ---------------------------------------------------------------------- the observation table
def test_the_env_docstring_carries_the_observation_table():
    assert observation_table_markdown() in inspect.cleandoc(CvtRatioEnv.__doc__ or "")


@pytest.mark.parametrize("preview_s", [0, 5, 12])
def test_names_bounds_layout_and_size_come_from_one_table(preview_s):
    names = observation_names(preview_s)
    low, high = observation_bounds(preview_s)
    layout = observation_layout(preview_s)
    assert len(names) == low.size == high.size == observation_size(preview_s)
    for e in OBSERVATION:
        c = getattr(layout, e.name)
        assert names[c] == (f"{e.name}_now" if e.repeats else e.name)
        assert (low[c], high[c]) == (np.float32(e.low), np.float32(e.high))
    env = gym.make("cvtgym/CVPST-v2", preview_s=preview_s)
    assert env.unwrapped.observation_names == names
    assert env.observation_space.shape == (len(names),)


def test_the_compiled_writer_fills_every_column_and_the_decoder_reads_them_back(thesis):
    env = gym.make("cvtgym/CVT-TC-v2", preview_s=3)
    env.reset(seed=0, options={"cycle": "EUDC"})
    for _ in range(60):
        env.step(np.array([0.1], dtype=np.float32))
    core = env.unwrapped.core
    obs = np.full((1, observation_size(3)), np.nan, dtype=np.float32)
    observe(core.pt.tab, False, core._task["obs"], observation_columns(core.pt, 3), core.state.data,
            core._last.data, True, core.ref, core.slots, obs)
    assert np.all(np.isfinite(obs))
    np.testing.assert_array_equal(obs, core.observe())
    s, extra = ObservationDecoder(core.pt, 3).state(obs)
    np.testing.assert_allclose(s.v_mps, core.state.v_mps, rtol=1e-6)
    np.testing.assert_allclose(s.engine_speed_radps, core.state.engine_speed_radps, rtol=1e-6)
    np.testing.assert_allclose(core.pt.overall_ratio(s), core.pt.overall_ratio(core.state), rtol=1e-6)
    np.testing.assert_allclose(extra["v_ref_mps"], core.ref_speed(core.state.t_s), rtol=1e-6)


# ---------------------------------------------------------------------- one import name
def test_a_users_own_envs_package_does_not_hide_cvtgym(tmp_path):
    """Common in RL projects: the user's own ``envs/`` beside their script."""
    (tmp_path / "envs").mkdir()
    (tmp_path / "envs" / "__init__.py").write_text("MINE = True\n")
    code = ("import importlib.util as u, gymnasium as gym, envs\n"
            "assert envs.MINE\n"
            "assert all(u.find_spec(n) is None for n in ('agents', 'baselines', 'configs'))\n"
            "env = gym.make('cvtgym:cvtgym/CVT-TC-v2')\n"
            "obs, _ = env.reset(seed=0)\n"
            "print(obs.shape)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "(18,)"


def test_the_wheel_installs_one_package(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(tmp_path), str(ROOT)], check=True, capture_output=True, timeout=300)
    (wheel,) = tmp_path.glob("cvtgym-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names} == {"cvtgym", wheel.name.split("-py3")[0] + ".dist-info"}
    for needed in ("cvtgym/envs/data/engine_fc_si95.json", "cvtgym/envs/data/cycle_ece15_advisor.csv",
                   "cvtgym/configs/envs/default.yaml", "cvtgym/configs/vehicles/thesis.yaml",
                   "cvtgym/agents/pretrained/ppo-cvt-tc/model.zip", "cvtgym/py.typed"):
        assert needed in names
    assert not [n for n in names if n.startswith(("cvtgym/tests", "cvtgym/bench", "cvtgym/.ci"))]
