"""The ``cvtgym`` command line. ``main(argv=None)`` so tests call it in-process.

Bad input (unknown names, malformed files, impossible configs) ends with one line on stderr,
``cvtgym: error: ...``, and exit code 2; never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cvtgym.envs.physics.driveline import TRANSMISSIONS
from cvtgym.envs.physics.simulate import ACCEL_DT_S, DEFAULT_DT_S, TRACE_LOST_KMH, check_dt

from .io import check_figure_name, jsonable, writable_dir, writable_file

# what --help lists (checks.TRANSMISSION_OF and evaluation.BASELINES, not imported for a light --help;
# tests/test_cli.py checks they are the same)
SCORED_ENV_IDS = ("cvtgym/CVT-TC-v2", "cvtgym/CVPST-v2", "cvtgym/CVT-TC-LockUp-v2")
BASELINE_NAMES = ("ool-economy", "ool-economy-engine", "ool-performance", "speed-envelope", "off-the-beaten-track",
                  "ool-economy+lockup", "optimum", "mpc")
ENV_HELP = f"env id: {', '.join(SCORED_ENV_IDS)}"
POLICY_HELP = (f"baseline:NAME ({', '.join(BASELINE_NAMES)}; ool-economy+lockup on cvtgym/CVT-TC-LockUp-v2 only; "
               "mpc: model-predictive control over the env's preview, mpc@H over H s, or --horizon-s), "
               "agent:NAME (a shipped agent: cvtgym list agents), PATH.zip (an SB3 model; vecnormalize.pkl and "
               "meta.json beside it) or rllib:RUN_DIR (a run of train --engine rllib)")

EPILOG = "Units: SI inside; JSON keys carry their unit in the suffix (_s, _m, _kmh, _mps2, _g, _j)."


class Terminated(KeyboardInterrupt):
    """SIGTERM (what ``kill`` and batch schedulers send before SIGKILL), handled as Ctrl-C is:
    ``train`` and sweep workers save a checkpoint first; one line, exit code 143 (128 + 15)."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise Terminated()


def check_workers(workers: int | None) -> int | None:
    """``--workers``: None (up to 2) or a whole number of processes >= 1."""
    if workers is not None and workers < 1:
        raise ValueError(f"--workers {workers}: need at least 1 process (or leave it out: up to 2)")
    return workers


def parse_env_kwargs(text: str | None) -> dict[str, Any] | None:
    """``--env-kwargs`` JSON -> a mapping of env settings (validated by the env itself)."""
    if text is None:
        return None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--env-kwargs {text!r}: not JSON ({exc.msg} at column {exc.colno})") from None
    if not isinstance(data, dict):
        raise ValueError(f"--env-kwargs {text!r}: expected a JSON object of env settings, e.g. "
                         "'{\"action_mode\": \"ratio_rate\"}'")
    return data


def _warn_run(cycle: str, m: dict[str, Any]) -> None:
    """One warning line for a run whose fuel figures do not compare: it lost the trace, or it never
    moved (no L/100 km; ``fuel_l_per_100km`` is null)."""
    dist = m.get("distance_m")
    if dist is not None and float(dist) <= 0.0:
        print(f"cvtgym: warning: {cycle}: the car drove 0 m, so there is no L/100 km (fuel_l_per_100km is null; "
              f"fuel_g {float(m.get('fuel_g', 0.0)):.3g} g is what the engine burnt standing)", file=sys.stderr)
    if m.get("trace_lost"):
        print(f"cvtgym: warning: {cycle}: the car lost the trace (more than {TRACE_LOST_KMH:g} km/h off it; within "
              f"2 km/h {100 * float(m.get('within_2kmh_frac', 0.0)):.0f} % of the time): its fuel is not comparable",
              file=sys.stderr)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("cvtgym")
    except PackageNotFoundError:
        return "unknown (not installed)"


def _emit(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(jsonable(result), indent=2))
        return
    width = max(len(k) for k in result)
    for k, v in result.items():
        if isinstance(v, dict):
            print(f"{k}:")
            for kk, vv in v.items():
                print(f"  {kk:<{width}}  {vv:,.1f}")
        elif isinstance(v, float):
            print(f"{k:<{width}}  {v:,.1f}" if abs(v) >= 1000 else f"{k:<{width}}  {v:.4g}")
        else:
            print(f"{k:<{width}}  {v}")


def cmd_accel(args: argparse.Namespace) -> int:
    from cvtgym.envs.config import load_vehicle
    from cvtgym.envs.physics import Powertrain
    from cvtgym.envs.physics.simulate import acceleration_test

    if args.trace is not None:
        writable_file(args.trace, "--trace")
    pt = Powertrain(load_vehicle(args.vehicle), args.transmission)
    res = acceleration_test(pt, dt=args.dt)
    if args.trace is not None:
        from .io import write_trace

        write_trace(res.history, Path(args.trace))
    _emit(res.metrics, args.json)
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from cvtgym.envs.config import load_vehicle
    from cvtgym.envs.physics import Powertrain, load_cycle
    from cvtgym.envs.physics.simulate import check_controller, simulate_cycle

    from .thesis import default_controller

    controller = args.controller or default_controller(args.transmission)
    check_controller(controller, args.transmission)
    if args.plot is not None:
        check_figure_name(args.plot, "--plot")
    for flag, value in (("--trace", args.trace), ("--plot", args.plot)):
        if value is not None:
            writable_file(value, flag)
    pt = Powertrain(load_vehicle(args.vehicle), args.transmission)
    cycle = load_cycle(args.cycle)
    res = simulate_cycle(pt, cycle, controller, dt=args.dt)
    metrics = res.metrics
    if args.trace is not None:
        from .io import write_trace

        write_trace(res.history, Path(args.trace))
    if args.plot is not None:
        from .plots import plot_cycle

        plot_cycle(res.history, f"{args.transmission} on {cycle.name} ({controller})", Path(args.plot))
    _warn_run(cycle.name, metrics)
    _emit(metrics, args.json)
    return 0


def cmd_thesis(args: argparse.Namespace) -> int:
    from .thesis import run_thesis

    workers = check_workers(args.workers)
    writable_dir(args.out, "--out")
    res = run_thesis(args.out, workers=workers)
    print(f"report written to {Path(args.out) / 'report.md'} in {res['wall_time_s']:.1f} s")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from .evaluation import evaluate

    cycles = [c.strip() for c in args.cycles.split(",") if c.strip()]
    if not cycles:
        raise ValueError(f"--cycles {args.cycles!r}: give at least one cycle name")
    policy = args.policy
    if args.horizon_s is not None:
        if policy != "baseline:mpc":
            raise ValueError(f"--horizon-s {args.horizon_s:g}: only baseline:mpc plans over a horizon; the policy is "
                             f"{policy!r}")
        if not (math.isfinite(args.horizon_s) and args.horizon_s > 0.0):
            raise ValueError(f"--horizon-s {args.horizon_s:g}: need a number of seconds > 0 (or leave it out: the "
                             "env's preview_s)")
        policy = f"baseline:mpc@{args.horizon_s!r}"
    if args.vecnormalize is not None and (policy.startswith(("baseline:", "rllib:"))):
        raise ValueError(f"--vecnormalize {args.vecnormalize!r}: only a saved SB3 model has observation statistics; "
                         f"the policy is {policy!r}")
    res = evaluate(policy, args.env, cycles, with_optimum=not args.no_optimum,
                   env_kwargs=parse_env_kwargs(args.env_kwargs), phases=args.phases, stats_path=args.vecnormalize)
    for cycle, m in res.items():
        _warn_run(cycle, m)
    if args.json:
        print(json.dumps(jsonable(res), indent=2))
    else:
        for cycle, m in res.items():
            print(f"[{cycle}]")
            mine, best = m.pop("fuel_by_phase_g", None), m.pop("optimum_fuel_by_phase_g", None)
            _emit(m, False)
            if mine is not None:
                print("fuel by phase (g)    policy   optimum    excess")
                for phase, g in mine.items():
                    o = "" if best is None else f"{best[phase]:9.2f} {g - best[phase]:+9.2f}"
                    print(f"  {phase:<16} {g:9.2f} {o}")
    return 0


def cmd_benchmark(args: argparse.Namespace) -> int:
    from .benchmark import run_benchmark

    workers = check_workers(args.workers)
    writable_dir(args.out, "--out")
    res = run_benchmark(args.out, quick=args.quick, workers=workers)
    print((Path(args.out) / "scoreboard.md").read_text())
    print(f"scoreboard written to {Path(args.out) / 'scoreboard.md'} in {res['wall_time_s']:.1f} s")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import run_sweep

    if args.timeout is not None and not args.timeout > 0:
        raise ValueError(f"--timeout {args.timeout:g}: need a number of seconds > 0 (or leave it out: no limit)")

    res = run_sweep(args.algo, args.env, args.study, storage_url=args.storage, n_trials=args.n_trials,
                    n_timesteps=args.n_timesteps, timeout_s=args.timeout, space_path=args.space, config=args.config,
                    enqueue=args.enqueue, pruner=args.pruner, seed=args.seed, heartbeat_s=args.heartbeat_interval,
                    grace_s=args.grace_period, torch_threads=args.torch_threads, trial_seeds=args.trial_seeds,
                    seed_objective_name=args.seed_objective)
    print(json.dumps(jsonable(res), indent=2))
    return 0


LISTABLE = ("cycles", "baselines", "agents", "envs", "vehicles", "configs")


def cmd_list(args: argparse.Namespace) -> int:
    if args.what == "cycles":
        from cvtgym.envs.physics import load_cycle
        from cvtgym.envs.physics.cycles import cycle_names

        for name in cycle_names():
            c = load_cycle(name)
            print(f"{name:<22} {c.duration_s:6.0f} s  {c.distance_m / 1000:6.2f} km  "
                  f"max {float(c.speed_mps.max()) * 3.6:5.1f} km/h")
        print("synthetic              random stops, ramps and cruises (training; seeded by the env)")
        print("synthetic-hilly        the same on a rolling road, grades up to +-5 %")
    elif args.what == "baselines":
        from .evaluation import BASELINES

        for name in BASELINES:
            print(f"baseline:{name}")
    elif args.what == "agents":
        from .benchmark import agent_info, find_agents

        for name, env_id, model in find_agents():
            print(f"{name:<32} {env_id:<26} {agent_info(model)['kind']}")
    elif args.what == "configs":
        from cvtgym.envs.paths import configs_dir

        for folder in ("agents", "sweeps", "envs", "vehicles"):
            names = sorted(p.stem for p in (configs_dir() / folder).glob("*.yaml"))
            print(f"{folder + ':':<10} {', '.join(names)}")
    elif args.what == "envs":
        from cvtgym.envs import ENV_IDS

        for env_id, kw in ENV_IDS.items():
            print(f"{env_id:<26} {', '.join(f'{k}={v}' for k, v in kw.items())}")
    else:
        from cvtgym.envs.config import vehicle_names

        print("\n".join(vehicle_names()))
    return 0


def _add_list(sub: Any) -> None:
    p = sub.add_parser("list", help="list the cycles, baselines, shipped agents, env ids, vehicles or shipped configs",
                       epilog=EPILOG)
    p.add_argument("what", choices=LISTABLE, help="what to list")
    p.set_defaults(func=cmd_list)


def _add_accel(sub: Any) -> None:
    p = sub.add_parser("accel", help="wide-open-throttle acceleration test from rest",
                       description="Wide-open throttle from rest (thesis test). CVTs follow the "
                       "performance OOL, the automatic its shift map. The default vehicle carries "
                       "the 3.0 L V6, the thesis' acceleration engine.", epilog=EPILOG)
    p.add_argument("--transmission", required=True, choices=TRANSMISSIONS, help="driveline")
    p.add_argument("--vehicle", default="thesis_v6", help="vehicle config name or .yaml path (default thesis_v6)")
    p.add_argument("--dt", type=float, default=ACCEL_DT_S, help=f"integration step in s (default {ACCEL_DT_S:g})")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--trace", default=None, metavar="FILE.csv", help="write the run sample by sample (CSV, SI units)")
    p.set_defaults(func=cmd_accel)


def _add_simulate(sub: Any) -> None:
    p = sub.add_parser("simulate", help="follow a drive cycle with a rule-based controller",
                       description="Follow a drive cycle with the driver model and a rule-based "
                       "ratio controller; prints fuel, tracking and energy split.", epilog=EPILOG)
    p.add_argument("--transmission", required=True, choices=TRANSMISSIONS, help="driveline")
    p.add_argument("--cycle", required=True, help="cycle name (ECE, EUDC, NEDC, WLTC, ...) or CSV path")
    p.add_argument("--controller", default=None,
                   help="ool-economy | ool-performance (CVTs), shift-map (automatic); default per driveline")
    p.add_argument("--vehicle", default="thesis", help="vehicle config name or .yaml path (default thesis)")
    p.add_argument("--dt", type=float, default=DEFAULT_DT_S, help=f"integration step in s (default {DEFAULT_DT_S:g})")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--plot", default=None, metavar="FILE", help="write speed/ratio/engine-speed figure (PNG)")
    p.add_argument("--trace", default=None, metavar="FILE.csv", help="write the run sample by sample (CSV, SI units)")
    p.set_defaults(func=cmd_simulate)


def _add_thesis(sub: Any) -> None:
    p = sub.add_parser("thesis", help="reproduce the thesis comparison (report + figures)",
                       description="Acceleration and ECE/EUDC fuel for the three drivelines and the "
                       "ideal car; writes DIR/report.md, DIR/results.json and PNG figures.", epilog=EPILOG)
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--workers", type=int, default=None, help="processes (default: up to 2)")
    p.set_defaults(func=cmd_thesis)


def _add_evaluate(sub: Any) -> None:
    p = sub.add_parser("evaluate", help="score a policy (baseline or saved agent) on cycles",
                       description="Run a policy deterministically in a cvtgym env on each cycle and print the "
                       "fuel and tracking metrics plus gap_to_optimum_frac (fuel / the optimum on the env's own "
                       "dynamics - 1).", epilog=EPILOG)
    p.add_argument("--policy", required=True, help=POLICY_HELP)
    p.add_argument("--env", required=True, help=ENV_HELP)
    p.add_argument("--cycles", default="ECE,EUDC", help="comma-separated cycle names or CSV paths (default ECE,EUDC)")
    p.add_argument("--no-optimum", action="store_true", help="skip the optimum (no gap_to_optimum_frac)")
    p.add_argument("--horizon-s", type=float, default=None, metavar="H",
                   help="baseline:mpc: plan over H seconds (default the env's preview_s; the reference beyond the "
                   "preview is assumed held)")
    p.add_argument("--env-kwargs", default=None, metavar="JSON",
                   help="env settings on top of the id's, e.g. '{\"action_mode\": \"ool_residual\"}'; required for a "
                   "model without meta.json ('{}' for the id's defaults)")
    p.add_argument("--vecnormalize", default=None, metavar="PATH",
                   help="a saved model's observation statistics (VecNormalize's .pkl) where they are not found beside "
                   "it: vecnormalize.pkl, a checkpoint's vecnormalize_N.pkl, rl-zoo3's ENV_ID/vecnormalize.pkl")
    p.add_argument("--phases", action="store_true", help="also the fuel burnt standing, accelerating, cruising "
                   "and braking (the reference's change over a step beyond +-0.1 m/s2), beside the optimum's")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_evaluate)


def _add_benchmark(sub: Any) -> None:
    p = sub.add_parser("benchmark", help="the scoreboard: every baseline and agent against the optimum",
                       description="Score every baseline and every agent in agents/pretrained on both CVT "
                       "drivelines (and the automatic with its shift map) against the optimum; writes "
                       "DIR/scoreboard.md, .csv, results.json and figures.", epilog=EPILOG)
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--quick", action="store_true", help="ECE and EUDC only (default: ECE, EUDC, NEDC, WLTC, "
                   "FTP-75, HWFET, US06)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: up to 2)")
    p.set_defaults(func=cmd_benchmark)


def _add_sweep(sub: Any) -> None:
    p = sub.add_parser("sweep", help="hyperparameter sweep or many-seed run: one worker of an Optuna study",
                       description="Each trial is one `cvtgym train` run (runs/sweeps/STUDY/trial_N, resumable) with "
                       "hyperparameters sampled from a YAML search space; the objective is the validation cycles' fuel "
                       "gap to the optimum, reported during training to the pruner. Start the same command on as many "
                       "processes and machines as you like: they share the study. A worker killed mid-trial leaves its "
                       "trial failed by heartbeat and re-queued.", epilog=EPILOG)
    p.add_argument("--algo", required=True, choices=("ppo", "sac", "td3"), help="algorithm")
    p.add_argument("--env", required=True, help=ENV_HELP)
    p.add_argument("--study", required=True, help="study name (shared by every worker)")
    p.add_argument("--storage", default=None, metavar="URL", help="postgresql+psycopg://USER@HOST/DB for many "
                   "machines (default: the journal file runs/sweeps/STUDY.journal, many processes on one machine)")
    p.add_argument("--n-trials", type=int, default=None, help="finished trials the study needs, counted over all "
                   "workers (default 20; a seed sweep: its seeds)")
    p.add_argument("--n-timesteps", type=int, default=None, help="cap each trial's training steps")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="this worker starts no trial after S s")
    p.add_argument("--space", default=None, metavar="FILE.yaml",
                   help="search space: a YAML path or a shipped name (default configs/sweeps/ALGO.yaml)")
    p.add_argument("--config", default=None, help="agent config merged over the shipped one (as for train)")
    p.add_argument("--enqueue", default=None, metavar="seeds=A-B", help="a seed sweep: one fixed trial per seed "
                   "(the config as is), shared by the workers")
    p.add_argument("--pruner", default="median", choices=("median", "halving", "none"), help="default median")
    p.add_argument("--seed", type=int, default=0, help="training seed of a search's trials (default 0)")
    p.add_argument("--trial-seeds", type=int, default=1, metavar="N", help="seed-aware search: each trial trains "
                   "on N seeds (--seed, --seed + 1, ...) and is scored by --seed-objective over them (default 1)")
    p.add_argument("--seed-objective", default="mean", choices=("mean", "worst"), help="a trial's value over its "
                   "seeds: the mean of their best validation gaps or the worst one (default mean)")
    p.add_argument("--heartbeat-interval", type=float, default=10.0, metavar="S", help="default 10 s")
    p.add_argument("--grace-period", type=float, default=60.0, metavar="S",
                   help="a running trial whose heartbeat is older than this is failed and re-queued (default 60 s)")
    p.add_argument("--torch-threads", type=int, default=None, metavar="N", help="as for train")
    p.set_defaults(func=cmd_sweep)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cvtgym",
        description="CVT ratio-control simulator, Gymnasium environments and benchmark.",
        epilog=EPILOG,
    )
    parser.add_argument("--version", action="version", version=f"cvtgym {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    from .distill import add_parser as add_distill_parser
    from .results import add_parser as add_seed_table_parser
    from .results import add_ship_parser
    from .sweep_report import add_parser as add_report_parser
    from .train import add_parser as add_train_parser
    from .zoo import add_parser as add_zoo_parser

    _add_list(sub)
    _add_accel(sub)
    _add_simulate(sub)
    _add_thesis(sub)
    _add_evaluate(sub)
    _add_benchmark(sub)
    add_train_parser(sub, EPILOG, ENV_HELP)
    add_distill_parser(sub, EPILOG, ENV_HELP)
    add_ship_parser(sub, EPILOG)
    add_zoo_parser(sub, EPILOG)
    _add_sweep(sub)
    add_report_parser(sub, EPILOG)
    add_seed_table_parser(sub, EPILOG)
    return parser


def _one_line_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                      file: Any = None, line: str | None = None) -> None:
    """Python warnings as the CLI prints its own: one line, ``cvtgym: warning: ...``."""
    text = str(message).splitlines()[0] if str(message) else category.__name__
    print(f"cvtgym: warning: {text}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """The ``cvtgym`` command; an interruption while the parser is built (it imports each
    subcommand's module) is one line too."""
    try:
        return _main(argv)
    except KeyboardInterrupt:
        print("cvtgym: interrupted", file=sys.stderr)
        return 130


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    shown = warnings.showwarning
    warnings.showwarning = _one_line_warning
    for key, value in vars(args).items():  # an empty string is never a name, a path or a list
        if isinstance(value, str) and not value.strip() and key not in ("func", "command"):
            print(f"cvtgym: error: --{key.replace('_', '-')} {value!r}: empty; give a value", file=sys.stderr)
            return 2
    on_term = threading.current_thread() is threading.main_thread()  # (signal handlers: main thread only)
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if on_term else None
    from .progress import CompileNotice

    notice = CompileNotice()
    notice.__enter__()
    try:
        dt = getattr(args, "dt", None)
        if dt is not None:
            check_dt(dt, "--dt")
        return int(args.func(args))
    except BrokenPipeError:  # the reader went away (e.g. `| head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt as exc:
        detail = f": {exc}" if str(exc) else ""
        if isinstance(exc, Terminated):
            print(f"cvtgym: terminated (SIGTERM){detail}", file=sys.stderr)
            return 143
        print(f"cvtgym: interrupted{detail}", file=sys.stderr)
        return 130
    except (OSError, ValueError) as exc:  # bad input; unwritable, missing, full disk, permission
        if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
            msg = f"{exc.filename}: {exc.strerror}"
        else:
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"cvtgym: error: {msg}", file=sys.stderr)
        return 2
    finally:
        notice.__exit__()
        warnings.showwarning = shown
        if on_term:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
