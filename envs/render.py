"""``rgb_array`` frames: speed trace so far, ratio, and the operating point on the BSFC map."""

from __future__ import annotations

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

    from agents.plots import draw_bsfc_map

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
