"""Off-screen rendering of a trajectory as an RGB array (matplotlib's Agg backend)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from lander.config import EnvConfig


def render_trajectory(positions: NDArray[np.float64], config: EnvConfig) -> NDArray[np.uint8]:
    """Draw the trajectory so far in three views, with the glideslope cone when it applies.

    Args:
        positions: (T, 3) positions in metres.

    Returns:
        (H, W, 3) uint8 image.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 3.2), dpi=80)
    canvas = FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    views = (
        (0, 2, "downrange x (m)", "altitude z (m)"),
        (1, 2, "crossrange y (m)", "altitude z (m)"),
    )
    top = max(float(np.max(positions[:, 2])), 1.0)
    for ax, (i, j, xl, yl) in zip(axes[:2], views, strict=True):
        ax.plot(positions[:, i], positions[:, j], lw=1.2)
        ax.plot(positions[-1, i], positions[-1, j], "o", ms=4)
        if config.gs_lim_deg > 0:
            reach = top / math.tan(math.radians(config.gs_lim_deg))
            ax.plot([-reach, 0, reach], [top, 0, top], "k--", lw=0.8, label="glideslope")
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.axhline(0.0, color="0.5", lw=0.8)
    axes[2].plot(positions[:, 0], positions[:, 1], lw=1.2)
    axes[2].plot([0.0], [0.0], "kx")
    axes[2].set_xlabel("downrange x (m)")
    axes[2].set_ylabel("crossrange y (m)")
    fig.suptitle(f"step {len(positions) - 1}, altitude {positions[-1, 2]:.1f} m", fontsize=9)
    fig.tight_layout()
    canvas.draw()
    image = np.asarray(canvas.buffer_rgba())[..., :3]
    return image.copy()
