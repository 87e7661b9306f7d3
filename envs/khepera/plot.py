"""Host side: a top-down picture of the Khepera arena with robot trajectories (matplotlib)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from envs.khepera.env import ARENA_HALF, BOX_HALF, ROBOT_RADIUS, KheperaParams


def plot_arena(
    trajectories: Sequence[np.ndarray] | np.ndarray = (),
    path: str | Path | None = None,
    ax=None,
    params: KheperaParams | None = None,
    labels: Sequence[str] | None = None,
):
    """Draw walls, box, light, start and goal lines, and each trajectory [T, >=2] of (x, y, ...).

    A single [T, >=2] array counts as one trajectory. `labels` name the trajectories in the legend
    (default "trajectory i"). Saves to `path` when given; returns the axes.
    """
    from matplotlib.patches import Circle, Rectangle

    params = KheperaParams() if params is None else params
    if ax is None and path is None:  # to be shown: pyplot's current backend
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(figsize=(5, 5))
    elif ax is None:  # only saved: a bare Figure, so pyplot's state and backend stay untouched
        from matplotlib.figure import Figure

        ax = Figure(figsize=(5, 5)).subplots()
    h, b = ARENA_HALF, BOX_HALF
    ax.add_patch(Rectangle((-h, -h), 2 * h, 2 * h, fill=False, lw=3, ec="k", label="walls"))
    ax.add_patch(Rectangle((-b, -b), 2 * b, 2 * b, fc="0.6", ec="k", label="box"))
    lx, ly, _ = params.light_pos
    ax.plot([lx], [ly], marker="*", ms=16, color="gold", mec="k", ls="none", label="light")
    # The lines x + y = c, clipped to the arena.
    for c, style, name in ((params.goal_sum, "g--", "goal"), (params.start_sum, "b:", "start")):
        x = np.array([max(-h, c - h), min(h, c + h)])
        ax.plot(x, c - x, style, label=f"{name}: x + y = {c:g}")
    one = getattr(trajectories, "ndim", None) == 2
    arrays = [trajectories] if one else trajectories
    if labels is not None and len(labels) != len(arrays):
        raise ValueError(f"labels: {len(labels)} given for {len(arrays)} trajectories")
    for i, traj in enumerate(arrays):
        traj = np.asarray(traj)
        label = f"trajectory {i}" if labels is None else labels[i]
        (line,) = ax.plot(traj[:, 0], traj[:, 1], lw=1, label=label)
        ax.add_patch(Circle(traj[0, :2], ROBOT_RADIUS, fc="none", ec=line.get_color()))
        ax.plot(*traj[-1, :2], "o", color=line.get_color(), ms=3)
    ax.set_xlim(-h - 0.05, h + 0.05)
    ax.set_ylim(-h - 0.05, h + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1), fontsize="x-small")
    if path is not None:
        ax.figure.savefig(path, dpi=120, bbox_inches="tight")
    return ax
