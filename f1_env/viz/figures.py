"""What every plot of :mod:`f1_env.viz.plots` shares: its style, the drivers' colours, the
figure and its atomic PNG writer, and the marks of the distance plots (sectors, a run's end)."""

from __future__ import annotations

import contextlib
import os
from typing import Mapping, Sequence

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from f1_env.util.atomic import replacing

DPI = 120
KMH_PER_MPS = 3.6
NUM_SECTORS = 3  # as f1_env.envs.core.NUM_SECTORS; the sector lines of the distance plots

REFERENCE_COLOUR = "#222222"  # the QSS reference speed profile: dashed
NAMED_COLOURS = {"qss": "#1f77b4", "ppo": "#d62728", "sac": "#2ca02c"}
PALETTE = ("#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f")
ENVELOPE_COLOURS = ("#b0b0b0", "#707070", "#303030")  # light (slow) to dark (fast)
TRACK_FILL = "#d9d9d9"
TRACK_EDGE = "#737373"
SPEED_CMAP = "turbo"

STYLE = {
    "font.size": 9.5,
    "axes.titlesize": 11,
    "axes.titleweight": "bold",
    "axes.labelsize": 9.5,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.fontsize": 8.5,
    "legend.framealpha": 0.9,
    "figure.facecolor": "white",
}


def driver_colours(names: Sequence[str]) -> dict[str, str]:
    """A colour per driver name: fixed for ``qss``/``ppo``/``sac``, then a palette in order."""
    out, k = {}, 0
    for name in names:
        if name in NAMED_COLOURS:
            out[name] = NAMED_COLOURS[name]
        else:
            out[name] = PALETTE[k % len(PALETTE)]
            k += 1
    return out


def colours_of(runs: Mapping, colours: Mapping[str, str] | None) -> dict[str, str]:
    if not runs:
        raise ValueError("runs: need at least one trajectory")
    return dict(colours) if colours is not None else driver_colours(list(runs))


@contextlib.contextmanager
def figure(**kw):
    with matplotlib.rc_context(STYLE):
        yield Figure(layout="constrained", **kw)


def save(fig: Figure, path) -> str:
    """Write ``fig`` to ``path`` as PNG, atomically."""
    with replacing(path, ".png") as tmp:
        fig.savefig(tmp, dpi=DPI, format="png")
    return os.fspath(path)


def progress(traj) -> np.ndarray:
    """Distance along the centreline [m], made non-decreasing (a car may creep backwards)."""
    from f1_env.envs.simulate import progress_m

    return progress_m(traj)


def sector_lines(ax, length_m: float, *, labels: bool = True) -> None:
    for k in range(1, NUM_SECTORS):
        ax.axvline(length_m * k / NUM_SECTORS, color="#999999", lw=0.8, ls=":", zorder=0)
    if labels:
        for k in range(NUM_SECTORS):
            ax.text(
                (k + 0.5) / NUM_SECTORS,
                1.01,
                f"S{k + 1}",
                transform=ax.transAxes,
                ha="center",
                va="bottom",
                fontsize=8,
                color="#666666",
            )


def mark_end(ax, traj, x, y, colour) -> None:
    """An x where a run that did not finish ended."""
    if not traj.completed:
        ax.plot(x[-1], y[-1], marker="x", ms=8, mew=2, color=colour, zorder=5)


def label(name: str, traj) -> str:
    if traj.completed and traj.lap_time_s is not None:
        return f"{name} ({traj.lap_time_s:.3f} s)"
    return f"{name} ({traj.reason.replace('_', ' ')})"
