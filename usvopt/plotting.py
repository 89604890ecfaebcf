"""Plotting of simulation results (matplotlib, imported lazily; never shows a window).

Functions return the Figure; saving is the caller's business. The benchmarks draw every figure
from saved results through these functions.
"""

from __future__ import annotations

import numpy as np

__all__ = ["plot_result", "plot_trajectory", "new_figure"]


def new_figure(*args, **kwargs):
    """A Figure not attached to any GUI (the Agg canvas); safe in workers and CI."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(*args, **kwargs)
    FigureCanvasAgg(fig)
    return fig


def plot_trajectory(ax, result, *, label: str = "USV", color=None, reference: bool = True,
                    obstacles: bool = True):
    """Draw the path, the reference and the obstacles' tracks on ``ax``."""
    if reference:
        ax.plot(result.eta_d[:, 0], result.eta_d[:, 1], "k--", lw=1.0, label="reference")
    ax.plot(result.x[:, 0], result.x[:, 1], color=color, lw=1.5, label=label)
    if obstacles and len(result.obstacles):
        from matplotlib.patches import Circle

        ob = result.obstacles
        for i in range(len(ob)):
            if ob.moving[i]:
                ax.plot(ob.p[i, :, 0], ob.p[i, :, 1], ":", color="tab:red", lw=0.8)
                ax.add_patch(Circle(ob.p[i, -1], ob.radius[i], fc="none", ec="tab:red"))
            else:
                ax.add_patch(Circle(ob.p[i, 0], ob.radius[i], fc="tab:orange", ec="k", alpha=0.7))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)


def plot_result(result, *, title: str | None = None):
    """Overview of one run: trajectory, position error, forces, velocities.

    Parameters
    ----------
    result : SimResult
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = new_figure(figsize=(11, 8), layout="constrained")
    axs = fig.subplots(2, 2)
    plot_trajectory(axs[0, 0], result)
    axs[0, 0].legend(loc="best", fontsize=8)
    axs[0, 1].plot(result.t, result.position_error)
    axs[0, 1].set_xlabel("t [s]")
    axs[0, 1].set_ylabel("position error [m]")
    axs[0, 1].grid(True, alpha=0.3)
    tt = result.t[:-1]
    for i, lab in enumerate(["tau_u [N]", "tau_v [N]", "tau_r [N m]"]):
        axs[1, 0].plot(tt, result.tau[:, i], lw=0.8, label=lab)
    axs[1, 0].set_xlabel("t [s]")
    axs[1, 0].set_ylabel("applied force")
    axs[1, 0].legend(fontsize=8)
    axs[1, 0].grid(True, alpha=0.3)
    for i, lab in enumerate(["u [m/s]", "v [m/s]", "r [rad/s]"]):
        axs[1, 1].plot(result.t, result.x[:, 3 + i], lw=0.8, label=lab)
    axs[1, 1].set_xlabel("t [s]")
    axs[1, 1].set_ylabel("body velocity")
    axs[1, 1].legend(fontsize=8)
    axs[1, 1].grid(True, alpha=0.3)
    fig.suptitle(title or f"{result.controller} on {result.scenario_id} "
                          f"(seed {result.seed}, trial {result.index}, {result.status})")
    return fig
