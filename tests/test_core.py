"""The compiled core: one set of kernels behind every face, safe to fork, fed only what it expects."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import gymnasium as gym
import numpy as np
import pytest

import cvtgym  # noqa: F401
from cvtgym.envs.batch import SlotRunner
from cvtgym.envs.period import PARALLEL_MIN_SLOTS
from cvtgym.envs.physics import Powertrain, StepInputs
from cvtgym.envs.physics.engine import fuel_rate
from cvtgym.envs.physics.jit import compiled_sources, drop_stale_caches
from cvtgym.envs.physics.lookup import interp_sloped, segment


def _big_batch_sum(n: int) -> float:
    r = SlotRunner(n, "cvt-tc", "cycle")
    r.seed(list(range(n)))
    r.reset(np.ones(n, dtype=bool))
    for _ in range(3):
        r.step(np.zeros((n, 1)))
    return float(r.core.state.v_mps.sum())


def test_a_process_that_ran_the_parallel_period_can_fork_workers():
    """The benchmark, the DP and the thesis runs fork pools after the parent stepped big batches
    (GNU OpenMP would kill the children)."""
    n = PARALLEL_MIN_SLOTS + 16  # the thread pool has run in this process
    here = _big_batch_sum(n)
    with ProcessPoolExecutor(max_workers=1) as pool:
        there = pool.submit(_big_batch_sum, n).result(timeout=120)
    assert there == here


def test_parallel_and_serial_periods_agree_bit_for_bit():
    n = PARALLEL_MIN_SLOTS + 16
    picks = (0, n // 2 + 1, n - 1)
    big = SlotRunner(n, "cvpst", "cycle", action_mode="ool_residual", randomize=True)
    big.seed(list(range(n)))
    big.reset(np.ones(n, dtype=bool))
    small = [SlotRunner(1, "cvpst", "cycle", action_mode="ool_residual", randomize=True) for _ in picks]
    for s, seed in zip(small, picks, strict=True):
        s.seed([seed])
        s.reset(np.ones(1, dtype=bool))
    rng = np.random.default_rng(1)
    for _ in range(40):
        a = rng.uniform(-1, 1, (n, 1))
        obs, rew, *_ = big.step(a)
        for s, i in zip(small, picks, strict=True):
            o1, r1, *_ = s.step(a[i : i + 1])
            assert np.array_equal(o1[0], obs[i]) and r1[0] == rew[i]


def test_batched_step_equals_one_slot_at_a_time(thesis):
    pt = Powertrain(thesis, "cvt-tc")
    n = 5
    s = pt.initial_state(n, v_mps=np.linspace(0.0, 25.0, n))
    inp = StepInputs(np.linspace(0.0, 1.0, n), np.linspace(0.0, 500.0, n), np.linspace(-1.0, 1.0, n))
    for _ in range(30):
        s_new, out = pt.step(s, inp, 0.05)
        for i in range(n):
            one = pt.initial_state(1)
            one.data[0], one.ledger.data[0] = s.data[i], s.ledger.data[i]
            one_new, one_out = pt.step(one, StepInputs(inp.pedal_frac[i : i + 1], inp.brake_force_n[i : i + 1],
                                                       inp.ratio_rate_ps[i : i + 1]), 0.05)
            assert one_new.v_mps[0] == s_new.v_mps[i]
            assert one_new.fuel_g[0] == s_new.fuel_g[i]
            assert one_out.engine_torque_nm[0] == out.engine_torque_nm[i]
        s = s_new


def test_component_methods_use_the_step_kernels(thesis):
    """The numpy-facing engine methods are the kernels applied element-wise (any shape)."""
    pt = Powertrain(thesis, "cvt-tc")
    w = np.linspace(50.0, 650.0, 24).reshape(4, 6)
    t = np.linspace(-30.0, 160.0, 24).reshape(4, 6)
    f = pt.engine.fuel_rate_gps(w, t)
    assert f.shape == (4, 6)
    tab = pt.engine.tab[0]
    for i in range(4):
        for j in range(6):
            assert f[i, j] == fuel_rate(tab, w[i, j], t[i, j])
    assert pt.engine.fuel_rate_gps(300.0, 50.0).shape == ()


def test_actions_of_other_dtypes_and_layouts_step_the_same():
    """The bound compiled entry point only ever sees contiguous float64 (n, k) actions."""
    base = gym.make_vec("cvtgym/CVT-TC-v2", num_envs=4, vectorization_mode="vector_entry_point")
    other = gym.make_vec("cvtgym/CVT-TC-v2", num_envs=4, vectorization_mode="vector_entry_point")
    base.reset(seed=3)
    other.reset(seed=3)
    wide = np.tile(np.array([[0.25, -9.0]], dtype=np.float32), (4, 1))
    for _ in range(5):
        o1, *_ = base.step(np.full((4, 1), 0.25))
        o2, *_ = other.step(wide[:, :1])  # a float32, non-contiguous view
        assert np.array_equal(o1, o2)


@pytest.mark.parametrize("bad", [np.array([[np.nan]]), np.array([[0.0, 1.0]]), "fast"])
def test_bad_actions_are_refused_before_the_compiled_code(bad):
    env = gym.make("cvtgym/CVPST-v2")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    obs, *_ = env.step(np.zeros(1, dtype=np.float32))  # the env still works
    assert np.all(np.isfinite(obs))


def test_the_compiled_cache_is_dropped_when_an_inlined_source_changes(tmp_path, monkeypatch):
    # numba keys a cache by its own file's timestamp: a caller that inlines another file's
    # kernels must not keep running the old copy after that file changes
    pkg = tmp_path / "cvtgym_cache_probe"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    dep = pkg / "dep.py"
    dep.write_text("from numba import njit\n\n\n@njit(cache=True)\ndef g(x):\n    return x + 1.0\n")
    (pkg / "mod.py").write_text("from numba import njit\n\nfrom .dep import g\n\n\n"
                                "@njit(cache=True)\ndef f(x):\n    return g(x) * 2.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    from cvtgym_cache_probe import mod

    assert set(compiled_sources(vars(mod))) >= {mod.__file__, str(dep)}  # found through the imported kernel

    def cached() -> int:
        return len(mod.f._cache._cache_file._load_index())

    drop_stale_caches(vars(mod))  # first stamp
    assert mod.f(1.0) == 4.0 and cached() == 1
    drop_stale_caches(vars(mod))  # nothing changed: the cache stays
    assert cached() == 1
    text = dep.read_text()
    dep.unlink()  # unreadable: best effort, the cache stays
    drop_stale_caches(vars(mod))
    assert cached() == 1
    dep.write_text(text + "# version 2\n")
    drop_stale_caches(vars(mod))
    assert cached() == 0


def test_the_tables_precomputed_slopes_are_the_quotients_of_their_curves(thesis):
    # interp_sloped reads them in place of dividing: a table built with the wrong slope would
    # move every lookup off the tabulated line
    for transmission in ("cvt-tc", "cvpst"):
        tab = Powertrain(thesis, transmission).tab
        e, c = tab["engine"][0], tab["tc"][0]
        sg, sr = e["speed_grid_radps"], c["speed_ratio"]
        for grid, curve, slope in ((sg, e["wot_torque_nm"], e["wot_torque_slopes"]),
                                   (sg, e["ct_torque_nm"], e["ct_torque_slopes"]),
                                   (sg, e["fuel_at_min_torque_gps"], e["fuel_at_min_torque_slopes"]),
                                   (sg, e["willans_slope_gpspnm"], e["willans_slope_slopes"]),
                                   (sr, c["capacity"], c["capacity_slopes"]),
                                   (sr, c["torque_ratio"], c["torque_ratio_slopes"])):
            np.testing.assert_array_equal(slope, np.diff(curve) / np.diff(grid))
            x = np.linspace(grid[0] - 1.0, grid[-1] + 1.0, 997)
            looked_up = np.array([interp_sloped(segment(v, grid), v, grid, curve, slope) for v in x])
            np.testing.assert_array_equal(looked_up, np.interp(x, grid, curve))


def test_a_one_trace_core_steps_as_a_core_of_copies_and_stores_the_trace_once():
    """The optimum's DP runs ``TaskCore(one_trace=True)``: every slot reads one stored row of the trace
    and its grade (a broadcast view) instead of a copy each. On a long cycle the lock-up id's widest
    speed-keyed stage (about 300,000 slots) once took 14 GB and the full board was OOM-killed. The
    period's results are the same bits as a core of copies, and the one-trace core refuses what would
    give a slot another trace."""
    from cvtgym.envs.task import TaskCore, draw_setup

    base = gym.make("cvtgym/CVT-TC-v2").unwrapped
    n = 64
    setup = draw_setup(base.cfg, base.pt, "cycle", np.random.default_rng(0), {"cycle": "EUDC", "randomize": False})
    cores = [TaskCore(base.pt, base.cfg, "cycle", n, one_trace=one) for one in (False, True)]
    for core in cores:
        core.reset_slots(np.ones(n, dtype=bool), [setup] * n)
    shared = cores[1]
    assert shared.ref.strides[0] == 0 and shared.grade.strides[0] == 0 and shared.ref.shape == cores[0].ref.shape
    actions = np.random.default_rng(1).uniform(-1.0, 1.0, (40, n, 1))
    for a in actions:
        out = [core.step_raw(a) for core in cores]
        assert out[0][0].tobytes() == out[1][0].tobytes() and out[0][1].tobytes() == out[1][1].tobytes()
    assert cores[0].state.data.tobytes() == shared.state.data.tobytes()
    with pytest.raises(ValueError, match="one setup"):
        shared.reset_slots(np.arange(n) < 2, [setup] * 2)
    with pytest.raises(ValueError, match="ref=False"):
        shared.gather(np.zeros(n, dtype=np.int64))
