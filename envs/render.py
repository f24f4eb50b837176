"""Drawing for the env and for the reports: ``rgb_array`` frames (speed trace so far, ratio, and
the operating point on the BSFC map) and the BSFC map itself, which ``agents/plots.py`` draws
its figures on too (matplotlib is imported only when something is drawn)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .physics import Powertrain
from .physics.units import MPS_TO_KMH, RADPS_TO_RPM


def render_frame(pt: Powertrain, history: list[tuple[float, float, float, float, float, float]],
                 title: str) -> NDArray[np.uint8]:
    """An (H, W, 3) uint8 frame. ``history`` rows: (t, v, v_ref, ratio, w_e, T_e)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 3.2), dpi=80)
    canvas = FigureCanvasAgg(fig)
    ax1, ax2, ax3 = fig.subplots(1, 3)
    h = np.asarray(history, dtype=np.float64).reshape(-1, 6)
    if h.shape[0]:
        ax1.plot(h[:, 0], h[:, 2] * MPS_TO_KMH, "k--", lw=1, label="reference")
        ax1.plot(h[:, 0], h[:, 1] * MPS_TO_KMH, lw=1.2, label="vehicle")
        ax2.plot(h[:, 0], h[:, 3], lw=1.2)
    draw_bsfc_map(ax3, pt)
    if h.shape[0]:
        ax3.plot(h[-1, 4] * RADPS_TO_RPM, h[-1, 5], "ro", ms=6)
    ax1.set_xlabel("time (s)")
    ax1.set_ylabel("speed (km/h)")
    ax1.set_title(title, fontsize=9)
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("ratio (-)")
    lo, hi = pt.unit.overall_ratio_span
    ax2.set_ylim(lo * 0.9, hi * 1.05)
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()


def draw_bsfc_map(ax: Any, pt: Powertrain, colorbar: bool = False) -> None:
    """BSFC contours labelled in g/kWh (filled, light to dark as consumption rises, with a colour
    bar labelled ``BSFC (g/kWh)`` when ``colorbar``), the WOT curve and the economy OOL of the
    powertrain's engine."""
    eng = pt.engine
    w = np.linspace(eng.speed_grid_radps[0], eng.max_speed_radps, 120)
    t_wot = eng.wot_torque_nm(w)
    tq = np.linspace(5.0, float(t_wot.max()), 100)
    ww, tt = np.meshgrid(w, tq)
    bsfc = eng.bsfc_g_per_kwh(ww, tt)
    bsfc = np.where(tt <= eng.wot_torque_nm(ww), bsfc, np.nan)
    levels = [240, 250, 260, 280, 300, 330, 370, 420, 500, 600]
    filled = ax.contourf(ww * RADPS_TO_RPM, tt, bsfc, levels=[*levels, 10_000], cmap="Greys", alpha=0.35)
    cs = ax.contour(ww * RADPS_TO_RPM, tt, bsfc, levels=levels, colors="0.45", linewidths=0.7)
    ax.clabel(cs, fmt="%d g/kWh", fontsize=6)
    if colorbar:
        bar = ax.figure.colorbar(filled, ax=ax, ticks=levels, pad=0.02)
        bar.set_label("BSFC (g/kWh)")
    ax.plot(w * RADPS_TO_RPM, t_wot, "k-", lw=1.5, label="WOT")
    line = eng.economy_line
    ax.plot(line["speed_radps"] * RADPS_TO_RPM, line["torque_nm"], "g--", lw=1.5, label="economy OOL")
    ax.set_xlabel("engine speed (rpm)")
    ax.set_ylabel("engine torque (N m)")
