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
import zipfile
from functools import lru_cache
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import cvtgym  # noqa: F401  (registers the ids)
from cvtgym.baselines.optimum import OptimumInfeasible, OptimumReplayPolicy, OptimumResult, solve_optimum
from cvtgym.baselines.rule_based import RULE_BASED, make_baseline
from cvtgym.envs.cvt_env import CvtRatioEnv
from cvtgym.envs.physics import Cycle, load_cycle

from .checks import check_env_id, read_meta, require_sb3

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
ACTING_KEYS = ("vehicle", "control_period_s", "physics_dt_s", "preview_s", "action_mode", "lockup", "control",
               "protection_low_speed_radps")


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


def unwrap_cvt_env(env: gym.Env) -> CvtRatioEnv:
    """The cvtgym env under any wrappers (a clear error for foreign envs)."""
    base = env.unwrapped
    if not isinstance(base, CvtRatioEnv):
        raise ValueError(f"{type(base).__name__} is not a cvtgym ratio-control env")
    return base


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


def agent_env_kwargs(spec: str, declared: dict[str, Any] | None = None) -> dict[str, Any]:
    """Env settings a saved agent was trained with (``env_kwargs`` in the ``meta.json`` beside
    the model; domain randomisation excluded), so it is scored in the env it learnt; ``{}`` for
    baselines. A model without a meta file must have its settings ``declared`` (the CLI's
    ``--env-kwargs``; ``{}`` for the id's defaults), or it is refused: scoring it in the default
    env when it learnt another action mode gives a wrong number silently."""
    if spec.startswith("baseline:"):
        return dict(declared or {})
    if spec.startswith("rllib:"):
        from .rllib import _read_run_meta

        run = Path(spec.split(":", 1)[1])
        return {**_env_kwargs_of(_read_run_meta(run), run / "meta.json"), **(declared or {})}
    check_model_file(Path(spec))
    meta = read_meta(Path(spec).parent / "meta.json")
    if meta is None:
        if declared is None:
            raise ValueError(f"model {spec!r} has no meta.json beside it, so the env it was trained in is unknown; "
                             "state its settings with --env-kwargs JSON ('{}' for the id's defaults)")
        return dict(declared)
    return {**_env_kwargs_of(meta, Path(spec).parent / "meta.json"), **(declared or {})}


def _env_kwargs_of(meta: dict[str, Any], where: Path) -> dict[str, Any]:
    """The validated ``env_kwargs`` of a parsed ``meta.json`` (domain randomisation excluded)."""
    kwargs = meta.get("env_kwargs") or {}
    if not isinstance(kwargs, dict):
        raise ValueError(f"{where}: env_kwargs = {kwargs!r}; expected a mapping of env settings")
    return {k: v for k, v in kwargs.items() if k != "randomize"}


def make_policy_env(env_id: str, spec: str, declared: dict[str, Any] | None = None) -> gym.Env:
    """The env ``spec`` is scored in: the registered defaults plus a saved agent's settings."""
    return gym.make(check_env_id(env_id), **agent_env_kwargs(spec, declared))


def check_model_file(path: Path) -> None:
    if not path.is_file():
        raise ValueError(f"model file {str(path)!r} does not exist")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"model file {str(path)!r} is not an SB3 .zip archive (corrupt or wrong file)")


def _space_text(space: Any) -> str:
    return f"{type(space).__name__}{getattr(space, 'shape', '')}"


class SavedAgent:
    """A saved SB3 model (``.zip``) with its optional ``vecnormalize.pkl`` beside it.

    The model is refused (one line naming both sides) when its ``meta.json`` names another env
    id, when its action or observation space differs from the env's, or when the env differs on
    a setting that changes what an observation or an action means (``ACTING_KEYS``: vehicle,
    periods, preview, action mode, lock-up, control, protection); training-only settings (cycles,
    randomisation, reward weights) may differ. Without ``meta.json`` the caller vouches for the
    env (:func:`agent_env_kwargs` asks the user to declare its settings).
    """

    def __init__(self, path: str | Path, env: gym.Env, stats_path: str | Path | None = None,
                 meta_path: str | Path | None = None) -> None:
        """``stats_path`` / ``meta_path``: the normalisation statistics and meta file (default:
        ``vecnormalize.pkl`` and ``meta.json`` beside the model; a training checkpoint names its
        statistics by step and has its run's meta elsewhere)."""
        path = Path(path)
        check_model_file(path)
        meta_path = path.parent / "meta.json" if meta_path is None else Path(meta_path)
        self.meta_file = meta_path
        meta = read_meta(meta_path)
        self.meta: dict[str, Any] = meta or {}
        # the SB3 class: ``sb3_class`` where the method is not an SB3 algorithm (a distilled agent is a
        # PPO policy network, agents/distill.py), else the training algorithm
        algo = str(self.meta.get("sb3_class", self.meta.get("algo", "ppo"))).lower()
        if meta is not None:  # before torch loads (seconds): a model of another env is refused at once
            self._check_env_settings(path, env)
        require_sb3("loading a saved agent")
        from stable_baselines3 import PPO, SAC, TD3

        classes: dict[str, Any] = {"ppo": PPO, "sac": SAC, "td3": TD3}
        if algo not in classes:
            raise ValueError(f"{meta_path}: sb3_class/algo = {algo!r}; valid: {', '.join(classes)}")
        try:
            self.model = classes[algo].load(str(path), device="cpu")
        except Exception as exc:  # SB3 raises many types on a broken archive
            raise ValueError(f"model file {str(path)!r} could not be loaded ({type(exc).__name__}: {exc})") from None
        self.vecnorm: Any = None  # the training VecNormalize (statistics only, no venv)
        self.obs_rms = None
        stats = path.parent / "vecnormalize.pkl" if stats_path is None else Path(stats_path)
        if stats.is_file():
            import pickle

            try:
                with stats.open("rb") as fh:
                    self.vecnorm = pickle.load(fh)
                self.obs_rms, self.epsilon = self.vecnorm.obs_rms, self.vecnorm.epsilon
            except Exception as exc:
                raise ValueError(f"normalisation file {str(stats)!r} is corrupt ({type(exc).__name__})") from None
        for what, mine, theirs in (("actions", self.model.action_space, env.action_space),
                                   ("observations", self.model.observation_space, env.observation_space)):
            if type(mine) is not type(theirs) or getattr(mine, "shape", None) != getattr(theirs, "shape", None):
                raise ValueError(f"model {str(path)!r} has {what} {_space_text(mine)}; the env's are "
                                 f"{_space_text(theirs)}")
        box, theirs_box = self.model.action_space, env.action_space
        if isinstance(box, gym.spaces.Box) and isinstance(theirs_box, gym.spaces.Box) and not (
                np.array_equal(box.low, theirs_box.low) and np.array_equal(box.high, theirs_box.high)):
            raise ValueError(f"model {str(path)!r} acts in [{box.low.tolist()}, {box.high.tolist()}]; the env's "
                             f"action bounds differ")

    def _check_env_settings(self, path: Path, env: gym.Env) -> None:
        from cvtgym.envs.env_config import env_config_for

        env_id = str(self.meta.get("env_id", ""))
        asked = env.spec.id if env.spec is not None else None
        if env_id and asked is not None and env_id != asked:
            raise ValueError(f"model {str(path)!r} was trained on {env_id}, not {asked} (meta.json env_id)")
        kwargs = _env_kwargs_of(self.meta, Path(self.meta_file))
        want = dataclasses.asdict(env_config_for(env_id, kwargs))
        have = dataclasses.asdict(unwrap_cvt_env(env).cfg)
        diff = [f"{k}={have[k]!r} (trained with {want[k]!r})" for k in ACTING_KEYS if want[k] != have[k]]
        if diff:
            raise ValueError(f"model {str(path)!r} was trained in a different env: {'; '.join(diff)}")

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        if self.vecnorm is not None:  # SB3's own normalisation (honours norm_obs and clip_obs)
            obs = np.asarray(self.vecnorm.normalize_obs(obs), dtype=np.float32)
        return self.model.predict(obs, state, episode_start, deterministic)


def cycle_specific(spec: str) -> bool:
    """Whether :func:`make_policy` builds a different policy per cycle (the optimum's replay
    does; a rule-based controller or a saved model is built once and reused)."""
    return spec == "baseline:optimum"


def make_policy(spec: str, env: gym.Env, env_id: str, cycle: str) -> Any:
    """``baseline:NAME``, ``rllib:RUN_DIR`` (:mod:`cvtgym.agents.rllib`) or a path to a saved model."""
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
        return SavedAgent(spec, env)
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
             phases: bool = False) -> dict[str, dict[str, Any]]:
    """Per-cycle metrics (the ``simulate`` fuel/tracking keys, the return, the tracking term's charge
    ``tracking_g``, ``trace_lost``, ``engine_stalled``)
    plus ``optimum_fuel_g`` and ``gap_to_optimum_frac`` (the optimum of the env the policy is
    scored in; NaN for a run that ended early, :func:`gap_to_optimum`; both ``None``, with a
    :class:`NoOptimumWarning`, where no action sequence finishes the cycle). ``env_kwargs``: env
    settings on top of the id's (a model without ``meta.json`` needs them, see
    :func:`agent_env_kwargs`). ``phases``: also ``fuel_by_phase_g`` (:func:`run_episode`) and,
    with the optimum, ``optimum_fuel_by_phase_g``: the optimum's replay split the same way, so
    the gap can be located (standing, accelerating, cruising or braking)."""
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
                policy = make_policy(spec, env, env_id, cycle)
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
