"""Score any policy (rule-based, the optimum, or a saved SB3 model) on cycles in the cvtgym envs.

Every policy is driven through the same env loop with SB3's ``predict`` signature, so
baselines and trained agents are scored alike. ``gap_to_optimum_frac = fuel / fuel_optimum - 1``
on the same cycle and env (the optimum of :mod:`baselines.optimum`, solved on the env's own
dynamics; ``baseline:optimum`` replays it).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import warnings
from functools import lru_cache
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import cvtgym  # noqa: F401  (registers the ids)
from cvtgym.baselines.optimum import OptimumInfeasible, OptimumReplayPolicy, OptimumResult, solve_optimum
from cvtgym.baselines.rule_based import RULE_BASED, make_baseline
from cvtgym.envs.physics import Cycle, load_cycle

from .checks import check_env_id, unwrap_cvt_env
from .saved_agent import SavedAgent, make_policy_env

BASELINES = (*RULE_BASED, "optimum", "mpc")


def mpc_horizon_s(name: str) -> float | None:
    """The horizon of ``mpc@H`` (seconds), None for ``mpc`` (the env's preview); a one-line error
    for anything else after the ``@``."""
    if name == "mpc":
        return None
    text = name.split("@", 1)[1]
    try:
        h = float(text)
    except ValueError:
        h = float("nan")
    if not (np.isfinite(h) and h > 0.0):
        raise ValueError(f"baseline:{name}: the horizon after '@' must be a number of seconds > 0 (e.g. "
                         "baseline:mpc@10); baseline:mpc plans over the env's preview_s")
    return h


class NoOptimumWarning(UserWarning):
    """A run has no optimum to be measured against (its cycle or car is beyond the powertrain)."""
# env settings that change what an observation or an action means (a saved agent must match them)
PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"  # the shipped agents, NAME/model.zip + meta.json


def resolve_policy(spec: str) -> str:
    """A policy spec as :func:`make_policy` takes it: ``agent:NAME`` (a shipped agent, from any
    directory) becomes the path of its model; ``baseline:NAME`` and model paths are returned as
    they are."""
    if not spec.startswith("agent:"):
        return spec
    name = spec.split(":", 1)[1]
    model = PRETRAINED_DIR / name / "model.zip"
    if not model.is_file():
        from cvtgym.envs.config import suggest

        names = sorted(p.parent.name for p in PRETRAINED_DIR.glob("*/model.zip"))
        raise ValueError(f"no shipped agent {name!r}{suggest(name, names)}; shipped: "
                         f"{', '.join(f'agent:{n}' for n in names) or 'none'}")
    return str(model)


TRACKING_FLOOR = 0.99  # share of 1 Hz samples within 2 km/h that a scored run must keep


def finished_and_tracked(m: dict[str, Any]) -> bool:
    """Whether a run's fuel can be compared: it drove the whole trace (not ``terminated``: trace
    lost or engine stalled) within 2 km/h at least :data:`TRACKING_FLOOR` of the time."""
    return (not m["terminated"]) and m["within_2kmh_frac"] >= TRACKING_FLOOR


def gap_to_optimum(m: dict[str, Any], optimum_fuel_g: float) -> float:
    """``fuel / optimum - 1`` of a run that drove the whole trace (with the pedal task, its fuel plus
    its ``distance_charge_g``: the metres it drove short of or beyond the trace at the trace's
    distance price, envs/reward.py); NaN for one that ended early (``terminated``): its fuel covers
    only the part it drove."""
    return float("nan") if m["terminated"] else m.get("scored_fuel_g", m["fuel_g"]) / optimum_fuel_g - 1.0


# the env settings the optimum is solved for: everything that changes the physics or the task
_OPTIMUM_KEYS = ("vehicle", "control_period_s", "physics_dt_s", "lockup", "protection_low_speed_radps",
                 "tracking_band_kmh", "max_tracking_error_kmh")


@lru_cache(maxsize=16)
def _default_config(env_id: str) -> Any:
    """The registered id's env config (one env built per id and process)."""
    return unwrap_cvt_env(gym.make(env_id)).cfg


# the solver's settings (solve_optimum's defaults; part of the disk cache's key)
OPTIMUM_GRID: dict[str, Any] = {"n_bins": 120, "n_actions": 17, "beam": 1, "band_penalty_g": 5.0, "lag_g_per_j": None,
                                "speed_cell_mps": 0.25, "polish_off_band": True}


def _optimum_key(env_id: str, cycle: Any, settings: tuple[tuple[str, Any], ...]) -> str:
    """The disk cache's key: the physics' fingerprint, the id, every env setting that differs from
    its defaults, the vehicle file's content, the cycle's samples (speed and grade) and the solver's
    grid."""
    import hashlib

    from cvtgym.envs.config import read_yaml_config
    from cvtgym.envs.paths import physics_fingerprint

    vehicle = dict(settings).get("vehicle", _default_config(env_id).vehicle)
    h = hashlib.sha256()
    for part in (physics_fingerprint(), env_id, repr(settings), repr(sorted(OPTIMUM_GRID.items())),
                 json.dumps(read_yaml_config(vehicle, "vehicle", "vehicles")[0], sort_keys=True, default=str)):
        h.update(part.encode())
        h.update(b"\0")
    h.update(np.ascontiguousarray(cycle.time_s).tobytes())
    h.update(np.ascontiguousarray(cycle.speed_mps).tobytes())
    if cycle.has_grade:
        h.update(np.ascontiguousarray(cycle.grade_pct).tobytes())
    return h.hexdigest()[:24]


def _load_cached(file: Path) -> OptimumResult | None:
    try:
        with np.load(file, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            return OptimumResult(actions=z["actions"].copy(), ratio=z["ratio"].copy(), **meta)
    except Exception:  # none yet, or a corrupt or foreign cache file: solve again and overwrite it
        return None


def _store_cached(file: Path, res: OptimumResult) -> None:
    from .io import atomic_target

    meta = {k: v for k, v in dataclasses.asdict(res).items() if k not in ("actions", "ratio")}
    try:
        with atomic_target(file) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, actions=res.actions, ratio=res.ratio, meta=np.array(json.dumps(meta, default=str)))
    except OSError:
        pass  # a cache that cannot be written costs time, never a result


_memo: dict[tuple[str, str], OptimumResult] = {}


def _optimum_cached(env_id: str, cycle: Any, settings: tuple[tuple[str, Any], ...],
                    progress: bool = True) -> OptimumResult:
    """Solved once per process, and kept on disk under :func:`cvtgym.envs.paths.cache_dir`
    ``/optimum`` keyed by :func:`_optimum_key` (``CVTGYM_NO_CACHE=1`` turns the disk off).
    ``cycle``: a name, a CSV path or a :class:`~cvtgym.envs.physics.cycles.Cycle`."""
    from cvtgym.envs.paths import cache_dir

    from .progress import Progress

    cyc = load_cycle(cycle)
    key = _optimum_key(env_id, cyc, settings)
    if (env_id, key) in _memo:
        return _memo[env_id, key]
    use_disk = os.environ.get("CVTGYM_NO_CACHE", "") in ("", "0")
    file = cache_dir() / "optimum" / f"{key}.npz"
    hit = _load_cached(file) if use_disk else None
    if hit is None:
        with Progress(1, f"optimum {cyc.name} on {env_id}", "stages", enabled=progress) as bar:

            def tick(stage: int, stages: int) -> None:
                bar.set_total(stages)
                bar.update(stage - bar.done)

            hit = solve_optimum(env_id, cycle, **OPTIMUM_GRID, progress=tick, **dict(settings))
        if use_disk:
            _store_cached(file, hit)
    if len(_memo) >= 64:
        _memo.pop(next(iter(_memo)))
    _memo[env_id, key] = hit
    return hit


def optimum_solution(env_id: str, cycle: str | Cycle, env: gym.Env | None = None,
                     progress: bool = True) -> OptimumResult:
    """The optimum of ``cycle`` (a name or a CSV path) on the env ``env`` (default: the registered
    ``env_id``), solved once for each (id, cycle, physics settings) and cached in memory and on
    disk: :func:`baselines.optimum.solve_optimum`; at a sub-second period the better of it and the
    1 s optimum held over each second (:func:`_held_coarse_optimum`)."""
    default = _default_config(check_env_id(env_id))
    cfg = default if env is None else unwrap_cvt_env(env).cfg
    settings = tuple((k, getattr(cfg, k)) for k in _OPTIMUM_KEYS if getattr(cfg, k) != getattr(default, k))
    # a user file by its absolute path (its base name may not resolve from elsewhere), a registry cycle by name
    if isinstance(cycle, Cycle):
        name: Any = cycle
    else:
        name = str(Path(cycle).resolve()) if Path(cycle).suffix.lower() == ".csv" else load_cycle(cycle).name
    own = _optimum_cached(env_id, name, settings, progress)
    held = _held_coarse_optimum(env_id, name, settings, cfg, progress)
    return held if held is not None and held.fuel_g < own.fuel_g else own


def _held_coarse_optimum(env_id: str, cycle: Any, settings: tuple[tuple[str, Any], ...], cfg: Any,
                         progress: bool) -> OptimumResult | None:
    """At a control period ``P`` under a second (``1 / P`` whole, and the physics step dividing a
    second), the 1 s optimum with each action held for ``1 / P`` periods: a policy of the finer
    period with the same trajectory and fuel. Aggregating ten times the stages makes the DP at
    0.1 s weaker than at 1 s (+2.1 % on EUDC), so the better of the two bounds the finer period."""
    period = float(cfg.control_period_s)
    k = round(1.0 / period)
    dt = cfg.dt_for("cycle")
    if period >= 1.0 or abs(k * period - 1.0) > 1e-9 or abs(round(1.0 / dt) * dt - 1.0) > 1e-9:
        return None
    coarse = tuple((key, v) for key, v in settings if key != "control_period_s")
    one = _optimum_cached(env_id, cycle, coarse, progress)
    return dataclasses.replace(one, actions=np.repeat(one.actions, k, axis=0), ratio=np.repeat(one.ratio, k),
                               env_kwargs={**one.env_kwargs, "control_period_s": period})


def cycle_specific(spec: str) -> bool:
    """Whether :func:`make_policy` builds a different policy per cycle (the optimum's replay
    does; a rule-based controller or a saved model is built once and reused)."""
    return spec == "baseline:optimum"


def make_policy(spec: str, env: gym.Env, env_id: str, cycle: str, stats_path: str | Path | None = None) -> Any:
    """``baseline:NAME``, ``rllib:RUN_DIR`` (:mod:`cvtgym.agents.rllib`) or a path to a saved model
    (``stats_path``: its observation statistics, found beside it by default:
    :func:`~cvtgym.agents.saved_agent.find_stats`)."""
    if spec.startswith("baseline:"):
        name = spec.split(":", 1)[1]
        if name == "optimum":
            u = unwrap_cvt_env(env)
            if u.cfg.action_mode != "ratio_rate" or u.cfg.control != "ratio":
                raise ValueError(f"baseline:optimum replays ratio_rate actions; the env has action_mode="
                                 f"{u.cfg.action_mode!r}, control={u.cfg.control!r}")
            return OptimumReplayPolicy(optimum_solution(env_id, cycle, env))
        if name == "dp-optimal":
            raise ValueError("baseline:dp-optimal is gone: baseline:optimum is the optimum on the env's own dynamics "
                             "(the backward DP stays as cvtgym.baselines.dp.solve_dp)")
        if name == "mpc" or name.startswith("mpc@"):
            from cvtgym.baselines.mpc import MpcPolicy

            return MpcPolicy(env, horizon_s=mpc_horizon_s(name))
        if name not in RULE_BASED:
            raise ValueError(f"unknown baseline {name!r}; valid: {', '.join(BASELINES)} (mpc@H: the MPC over H s)")
        return make_baseline(name, env)
    if spec.startswith("rllib:"):
        from .rllib import RLlibPolicy

        return RLlibPolicy(spec.split(":", 1)[1], env)
    if spec.endswith(".zip") or Path(spec).exists():
        return SavedAgent(spec, env, stats_path=stats_path)
    raise ValueError(f"policy {spec!r}: expected baseline:NAME ({', '.join(BASELINES)}), agent:NAME (a shipped "
                     "agent), rllib:RUN_DIR (an RLlib run) or a model .zip path")


PHASES = ("stand", "accel", "cruise", "decel")
PHASE_ACCEL_MPS2 = 0.1  # the reference's change over a control step that makes it an acceleration or a braking
PHASE_STAND_MPS = 0.1  # the reference below this at both ends of a step: standing


def trace_phase(v0_mps: float, v1_mps: float, dt_s: float) -> str:
    """The phase of a control step from the reference speed at its start and end (``PHASES``):
    ``stand`` (both below 0.1 m/s), ``accel`` / ``decel`` (the reference changes by more than
    0.1 m/s² either way), else ``cruise``."""
    if v0_mps < PHASE_STAND_MPS and v1_mps < PHASE_STAND_MPS:
        return "stand"
    a = (v1_mps - v0_mps) / dt_s
    return "accel" if a > PHASE_ACCEL_MPS2 else "decel" if a < -PHASE_ACCEL_MPS2 else "cruise"


def run_episode(env: gym.Env, policy: Any, cycle: str, seed: int = 0,
                record: list[tuple[float, float]] | None = None, phases: bool = False) -> dict[str, Any]:
    """One deterministic episode on ``cycle``: the ``simulate`` metrics, the return and the tracking
    term's charge (``tracking_g``, grams: minus the sum of the reward's tracking term); ``record``
    collects (engine speed rad/s, engine torque N m) at every control step when given;
    ``phases`` adds ``fuel_by_phase_g``, the fuel burnt in each phase of the trace
    (:func:`trace_phase`: standing, accelerating, cruising, braking), and ``decel_cutoff_frac``, the
    share of the braking steps that burnt no fuel at all (the overrun fuel cut-off held for the
    whole step)."""
    obs, _ = env.reset(seed=seed, options={"cycle": cycle})
    state, start = None, True
    total = tracking = 0.0
    core = unwrap_cvt_env(env).core
    by_phase = dict.fromkeys(PHASES, 0.0)
    braking = cut = 0
    while True:
        if phases:
            t0, f0 = core.state.t_s.copy(), float(core.state.fuel_g[0])
        action, state = policy.predict(obs, state, np.array([start]), deterministic=True)
        start = False
        obs, reward, te, tr, info = env.step(action)
        total += float(reward)
        tracking -= float(info["reward_terms"]["tracking"])
        if record is not None and core.last is not None:
            record.append((float(core.state.engine_speed_radps[0]), float(core.last.engine_torque_nm[0])))
        if phases:
            t1 = core.state.t_s.copy()
            v0, v1 = float(core.ref_speed(t0)[0]), float(core.ref_speed(t1)[0])
            phase, burnt = trace_phase(v0, v1, float(t1[0] - t0[0])), float(core.state.fuel_g[0]) - f0
            by_phase[phase] += burnt
            if phase == "decel":
                braking += 1
                cut += burnt == 0.0
        if te or tr:
            break
    keys = ("fuel_l_per_100km", "fuel_g", "distance_m", "trace_rmse_kmh", "within_2kmh_frac", "trace_deviation_m")
    out: dict[str, Any] = {k: float(info[k]) for k in keys}
    if unwrap_cvt_env(env).cfg.control == "ratio+throttle":  # the pedal task's score charges the distance
        out["scored_fuel_g"] = out["fuel_g"] + float(info["distance_charge_g"])
    out["episode_return"] = total
    out["tracking_g"] = tracking
    out["terminated"] = bool(te)
    out["trace_lost"] = bool(info["trace_lost"])
    out["engine_stalled"] = bool(info["engine_stalled"])
    if phases:
        out["fuel_by_phase_g"] = by_phase
        out["decel_cutoff_frac"] = cut / braking if braking else math.nan
    return out


def evaluate(spec: str, env_id: str, cycles: list[str], with_optimum: bool = True,
             env_kwargs: dict[str, Any] | None = None, progress: bool = True,
             phases: bool = False, stats_path: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """Per-cycle metrics (the ``simulate`` fuel/tracking keys, the return, the tracking term's charge
    ``tracking_g``, ``trace_lost``, ``engine_stalled``)
    plus ``optimum_fuel_g`` and ``gap_to_optimum_frac`` (the optimum of the env the policy is
    scored in; NaN for a run that ended early, :func:`gap_to_optimum`; both ``None``, with a
    :class:`NoOptimumWarning`, where no action sequence finishes the cycle). ``env_kwargs``: env
    settings on top of the id's (a model without ``meta.json`` needs them, see
    :func:`agent_env_kwargs`). ``phases``: also ``fuel_by_phase_g`` (:func:`run_episode`) and,
    with the optimum, ``optimum_fuel_by_phase_g``: the optimum's replay split the same way, so
    the gap can be located (standing, accelerating, cruising or braking). ``stats_path``: a saved
    model's observation statistics where they are not beside it (:func:`~cvtgym.agents.saved_agent.find_stats`)."""
    check_env_id(env_id)
    spec = resolve_policy(spec)
    if (env_kwargs or {}).get("randomize"):
        raise ValueError("evaluate scores the nominal car against its optimum; a randomised car has no optimum here: "
                         "leave randomize out of --env-kwargs (training's randomisation never reaches evaluation)")
    results: dict[str, dict[str, Any]] = {}
    env = make_policy_env(env_id, spec, env_kwargs)
    names = [load_cycle(cycle).name for cycle in cycles]  # every name validated before any work
    policy = None
    from .progress import Progress

    with Progress(len(cycles), f"evaluate {spec}", "cycles", enabled=progress) as bar:
        for cycle, name in zip(cycles, names, strict=True):
            bar.set_note(name)
            if policy is None or cycle_specific(spec):
                policy = make_policy(spec, env, env_id, cycle, stats_path)
            m = run_episode(env, policy, cycle, phases=phases)
            if with_optimum:
                try:
                    opt = optimum_solution(env_id, cycle, env, progress)
                    opt_fuel: float | None = opt.fuel_g
                except OptimumInfeasible as exc:  # the policy's own result stands; there is nothing to compare with
                    warnings.warn(NoOptimumWarning(f"{exc}: gap_to_optimum_frac is null"), stacklevel=2)
                    opt_fuel = None
                m["optimum_fuel_g"] = opt_fuel
                m["gap_to_optimum_frac"] = None if opt_fuel is None else gap_to_optimum(m, opt_fuel)
                if phases and opt_fuel is not None:
                    opt_env = gym.make(opt.env_id, **opt.env_kwargs)
                    replay = run_episode(opt_env, OptimumReplayPolicy(opt), cycle, phases=True)
                    m["optimum_fuel_by_phase_g"] = replay["fuel_by_phase_g"]
                    m["optimum_decel_cutoff_frac"] = replay["decel_cutoff_frac"]
                    opt_env.close()
            results[name] = m
            bar.update()
    return results
