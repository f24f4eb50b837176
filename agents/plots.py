"""Figures (matplotlib, Agg backend): time histories and operating points on the BSFC map."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from envs.physics import Powertrain  # noqa: E402
from envs.physics.simulate import History  # noqa: E402
from envs.physics.units import MPS_TO_KMH, RADPS_TO_RPM  # noqa: E402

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


def draw_bsfc_map(ax: plt.Axes, pt: Powertrain) -> None:
    """BSFC contours (g/kWh), WOT curve and economy OOL of the powertrain's engine."""
    eng = pt.engine
    w = np.linspace(eng.speed_grid_radps[0], eng.max_speed_radps, 120)
    t_wot = eng.wot_torque_nm(w)
    tq = np.linspace(5.0, float(t_wot.max()), 100)
    ww, tt = np.meshgrid(w, tq)
    bsfc = eng.bsfc_g_per_kwh(ww, tt)
    bsfc = np.where(tt <= eng.wot_torque_nm(ww), bsfc, np.nan)
    levels = [240, 250, 260, 280, 300, 330, 370, 420, 500, 600]
    cs = ax.contour(ww * RADPS_TO_RPM, tt, bsfc, levels=levels, colors="0.6", linewidths=0.7)
    ax.clabel(cs, fmt="%d", fontsize=7)
    ax.plot(w * RADPS_TO_RPM, t_wot, "k-", lw=1.5, label="WOT")
    line = eng.economy_line
    ax.plot(line["speed_radps"] * RADPS_TO_RPM, line["torque_nm"], "g--", lw=1.5, label="economy OOL")
    ax.set_xlabel("engine speed (rpm)")
    ax.set_ylabel("engine torque (N m)")


def plot_operating_points(pt: Powertrain, hist: History, title: str, path: Path) -> None:
    """Engine operating points of a run over the BSFC map with the OOL."""
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    draw_bsfc_map(ax, pt)
    w = hist.array("engine_speed_radps")[::5] * RADPS_TO_RPM
    tq = hist.array("engine_torque_nm")[::5]
    ax.scatter(w, tq, s=3, c="tab:red", alpha=0.35, label="operating points")
    ax.set_ylim(bottom=min(0.0, float(np.min(tq))))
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
