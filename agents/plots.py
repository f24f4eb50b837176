"""Figures (matplotlib, Agg backend): time histories and operating points on the BSFC map."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cvtgym.envs.physics import Powertrain  # noqa: E402
from cvtgym.envs.physics.simulate import History  # noqa: E402
from cvtgym.envs.physics.units import MPS_TO_KMH, RADPS_TO_RPM  # noqa: E402
from cvtgym.envs.render import draw_bsfc_map  # noqa: E402

from .io import atomic_save_figure  # noqa: E402


def plot_acceleration(hist: History, title: str, path: Path) -> None:
    """Speed, ratio, distance and acceleration against time (the thesis' figure set)."""
    t = hist.array("t_s")
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    series = [
        (axes[0, 0], hist.array("v_mps") * MPS_TO_KMH, "speed (km/h)"),
        (axes[0, 1], hist.array("ratio"), "transmission ratio (-)"),
        (axes[1, 0], hist.array("x_m"), "distance (m)"),
        (axes[1, 1], hist.array("accel_mps2"), "acceleration (m/s$^2$)"),
    ]
    for ax, y, label in series:
        ax.plot(t, y, lw=1.2)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    atomic_save_figure(fig, path)
    plt.close(fig)


def plot_operating_points(pt: Powertrain, hist: History, title: str, path: Path, stride: int = 5,
                          label: str = "operating points", overlays: list[tuple[str, History]] | None = None) -> Any:
    """Engine operating points of a run (every ``stride``-th sample) over the BSFC map with the OOL;
    ``overlays``: other runs' points on the same map, each with its label."""
    fig, ax = plt.subplots(figsize=(8.5, 5.5))
    draw_bsfc_map(ax, pt, colorbar=True)
    lowest = 0.0
    colours = ("tab:red", "tab:blue", "tab:purple", "tab:orange")  # the map draws the OOL in green
    for i, (name, h) in enumerate([(label, hist), *(overlays or [])]):
        w = h.array("engine_speed_radps")[::stride] * RADPS_TO_RPM
        tq = h.array("engine_torque_nm")[::stride]
        ax.scatter(w, tq, s=3 if i == 0 else 4, c=colours[i % len(colours)], alpha=0.35, label=name)
        lowest = min(lowest, float(np.min(tq)))
    ax.set_ylim(bottom=lowest)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    atomic_save_figure(fig, path)
    plt.close(fig)
    return fig


def plot_cycle(hist: History, title: str, path: Path) -> None:
    """Reference and actual speed, ratio and engine speed along a cycle."""
    t = hist.array("t_s")
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    axes[0].plot(t, hist.array("v_ref_mps") * MPS_TO_KMH, "k--", lw=1, label="reference")
    axes[0].plot(t, hist.array("v_mps") * MPS_TO_KMH, lw=1.2, label="vehicle")
    axes[0].set_ylabel("speed (km/h)")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, hist.array("ratio"), lw=1.2)
    axes[1].set_ylabel("transmission ratio (-)")
    axes[2].plot(t, hist.array("engine_speed_radps") * RADPS_TO_RPM, lw=1.2)
    axes[2].set_ylabel("engine speed (rpm)")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    atomic_save_figure(fig, path)
    plt.close(fig)


DRIVELINE_COLOURS = {"cvt-tc": "#1f77b4", "cvpst": "#d62728", "cvt-tc lock-up": "#2ca02c", "automatic": "#7f7f7f"}
GAP_AXIS_CAP_PCT = 10.0  # gaps beyond this run to the panel's edge (in red); every bar prints its value


def plot_scoreboard(rows: list[dict], cycles: list[str], path: Path) -> Any:
    """One panel per cycle: every policy's gap to the optimum of its env (%, sorted, the optimum
    the zero line), coloured by driveline, each bar labelled with its absolute fuel (L/100 km).
    The ideal car (a thermodynamic reference below any optimum) is left out; gaps beyond
    :data:`GAP_AXIS_CAP_PCT` run to the panel's edge with their value printed. Returns the figure
    (closed) for tests."""
    panels = [c for c in cycles if any(r["cycle"] == c for r in rows)]
    ncol = min(4, len(panels))
    nrow = -(-len(panels) // ncol)
    per_panel = max(sum(1 for r in rows if r["cycle"] == c and r["policy"] != "ideal") for c in panels)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 0.32 * per_panel * nrow + 1.6 * nrow),
                             squeeze=False)
    for ax, cycle in zip(axes.flat, panels, strict=False):
        mine = sorted((r for r in rows if r["cycle"] == cycle and r["policy"] != "ideal"),
                      key=lambda r: r["gap_to_optimum_frac"], reverse=True)
        gaps = np.array([100.0 * r["gap_to_optimum_frac"] for r in mine])
        top = max(1.0, min(GAP_AXIS_CAP_PCT, float(gaps.max()) * 1.35 + 0.5))
        y = np.arange(len(mine))
        colours = [DRIVELINE_COLOURS.get(r["driveline"], "#9467bd") for r in mine]
        ax.barh(y, np.clip(gaps, None, top), color=colours, height=0.7)
        ax.axvline(0.0, color="k", lw=1.0)
        for yi, (g, r) in enumerate(zip(gaps, mine, strict=True)):
            text = f"{r['fuel_l_per_100km']:.2f} L/100 km, {g:+.1f} %"
            ax.text(min(max(g, 0.0), top) + 0.01 * top, yi, text, va="center", fontsize=6.5,
                    color="k" if g <= top else "#8c1515")
        ax.set_yticks(y, [f"{r['driveline']}: {r['policy']}" for r in mine], fontsize=7)
        ax.set_xlim(min(0.0, float(gaps.min()) * 1.2) - 0.02 * top, top * 1.75)
        ax.set_xlabel("gap to the optimum (%)", fontsize=7.5)
        ax.set_title(cycle, fontsize=10)
        ax.grid(axis="x", alpha=0.3)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    handles = [matplotlib.patches.Patch(color=c, label=d) for d, c in DRIVELINE_COLOURS.items()
               if any(r["driveline"] == d for r in rows)]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.suptitle("Fuel above the optimum on the env's own dynamics (0 = the optimum; the automatic is "
                 "measured against the CVT-TC's)", fontsize=10)
    fig.tight_layout(rect=(0, 0.04, 1, 0.96))
    atomic_save_figure(fig, path)
    plt.close(fig)
    return fig
