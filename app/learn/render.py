"""An environment's picture: a top view (x, y) and a front view (x, z) of the board and pegs,
each robot's shaft and tool tip, the desired positions and the goals (matplotlib, Agg)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402

COLOURS = ("#2f6fb3", "#c0392b", "#27865f", "#8e44ad")
SIZE = (6.4, 3.2)  # inches at 100 dpi: a 640 x 320 image


def draw(env) -> np.ndarray:
    """The env now as an (H, W, 3) uint8 image."""
    from matplotlib.figure import Figure

    s = env.session
    fig = Figure(figsize=SIZE, dpi=100)
    canvas = FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    board = env.scene.world.board
    for ax, (a, b), title in zip(axes, ((0, 1), (0, 2)), ("top (x, y)", "front (x, z)")):
        if board is not None:
            c, sz = np.array(board.center), np.array(board.size)
            top = c[2] + 0.5 * sz[2]
            lo, hi = c - 0.5 * sz, c + 0.5 * sz
            ax.add_patch(plt.Rectangle((1e3 * lo[a], 1e3 * lo[b]), 1e3 * (hi[a] - lo[a]), 1e3 * (hi[b] - lo[b]),
                                       color="#eee2c7", zorder=0))
            for px, py in board.pegs:
                p = np.array([c[0] + px, c[1] + py, top])
                if b == 1:
                    ax.plot(1e3 * p[0], 1e3 * p[1], "o", color="#6b5a3a", ms=3)
                else:
                    ax.plot([1e3 * p[0]] * 2, [1e3 * top, 1e3 * (top + board.peg_height)], color="#6b5a3a", lw=1)
        for i, k in enumerate(s.kins):
            col = COLOURS[i % len(COLOURS)]
            sa, sb, tip = k.shaft.a.t, k.shaft.b.t, k.tip.t
            ax.plot(1e3 * np.array([sa[a], sb[a], tip[a]]), 1e3 * np.array([sa[b], sb[b], tip[b]]), color=col, lw=2)
            ax.plot(1e3 * tip[a], 1e3 * tip[b], "o", color=col, ms=4)
        if env._goal is not None:
            for k, i in enumerate(env.driven):
                col = COLOURS[i % len(COLOURS)]
                ax.plot(1e3 * env._goal[k, a], 1e3 * env._goal[k, b], "x", color=col, ms=8, mew=2)
                ax.plot(1e3 * env._desired[k, a], 1e3 * env._desired[k, b], "+", color=col, ms=8)
        ax.set_xlim(-90, 90)
        ax.set_ylim(-90, 90) if b == 1 else ax.set_ylim(-30, 150)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=8)
        ax.tick_params(labelsize=6)
    fig.suptitle(f"{env.scene.id}  t = {s.t:.2f} s  (mm; x goal, + desired)", fontsize=8)
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
