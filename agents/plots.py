"""Figures (matplotlib, Agg backend): time histories and operating points on the BSFC map."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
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
                          label: str = "operating points", overlays: list[tuple[str, History]] | None = None) -> None:
    """Engine operating points of a run (every ``stride``-th sample) over the BSFC map with the OOL;
    ``overlays``: other runs' points on the same map, each with its label."""
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    draw_bsfc_map(ax, pt)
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


def plot_scoreboard(rows: list[dict], cycles: list[str], path: Path) -> None:
    """Grouped bars: fuel (L/100 km) per policy and driveline, one group per cycle."""
    labels: list[str] = []
    for r in rows:
        lab = f"{r['driveline']}: {r['policy']}"
        if lab not in labels:
            labels.append(lab)
    fig, ax = plt.subplots(figsize=(6.0 + 2.2 * len(cycles), 5.5))
    width = 0.8 / len(labels)
    x = np.arange(len(cycles))
    cmap = plt.get_cmap("tab20")
    for k, lab in enumerate(labels):
        vals = []
        for c in cycles:
            m = [r for r in rows if f"{r['driveline']}: {r['policy']}" == lab and r["cycle"] == c]
            fuel = m[0]["fuel_l_per_100km"] if m else None
            vals.append(np.nan if fuel is None else fuel)
        ax.bar(x + (k - len(labels) / 2 + 0.5) * width, vals, width, label=lab, color=cmap(k % 20))
    ax.set_xticks(x, cycles)
    ax.set_ylabel("fuel (L/100 km)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    atomic_save_figure(fig, path)
    plt.close(fig)
