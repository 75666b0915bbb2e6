"""``render()`` of ``proxops/Docking-v1``: the approach drawn with matplotlib (off-screen) as an RGB array."""

from __future__ import annotations

import numpy as np

WIDTH_PX, HEIGHT_PX = 640, 320
"""The image's size."""


def approach_image(model, trace_lvlh_m: np.ndarray, state, limit) -> np.ndarray:
    """The episode so far, (HEIGHT_PX, WIDTH_PX, 3) uint8: the true path in two LVLH planes around the target.

    Left: radial x against along-track y; right: x against cross-track z. The keep-out sphere
    (grey), the port (red), the path (blue) and the chaser (black); the title gives the time,
    the distance to the port and the speed against the speed limit.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(WIDTH_PX / 80, HEIGHT_PX / 80), dpi=80)
    FigureCanvasAgg(fig)
    port = model.port_lvlh_m
    keepout = model.profile.keepout_radius_m
    r, v = state.r_lvlh_m[0], state.v_lvlh_mps[0]
    d = float(np.linalg.norm(r - port))
    span = max(0.5, 1.1 * float(np.abs(trace_lvlh_m).max()))
    for ax, j, name in ((fig.add_subplot(1, 2, 1), 1, "y along-track (m)"), (fig.add_subplot(1, 2, 2), 2, "z cross-track (m)")):
        if keepout:
            ax.add_patch(_circle(keepout))
        ax.plot(trace_lvlh_m[:, j], trace_lvlh_m[:, 0], color="tab:blue", lw=1.2)
        ax.plot([port[j]], [port[0]], "o", color="tab:red", ms=4)
        ax.plot([r[j]], [r[0]], "k^", ms=6)
        ax.set_xlim(-span, span)
        ax.set_ylim(-0.1 * span, span)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(name)
        ax.set_ylabel("x radial (m)")
        ax.grid(alpha=0.3)
    t = float(state.step[0] * model.dt_s)
    fig.suptitle(f"t = {t:.0f} s   d = {d:.3f} m   speed {100 * np.linalg.norm(v):.2f} cm/s (limit {100 * float(limit(d)):.2f})", fontsize=9)
    fig.tight_layout()
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()


def _circle(radius: float):
    from matplotlib.patches import Circle

    return Circle((0.0, 0.0), radius, color="0.6", alpha=0.6)
