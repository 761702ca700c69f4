"""Evaluation plots of recorded laps (matplotlib, Agg, PNG files).

A leaf module like :mod:`f1_env.viz.render`: it only reads tracks,
:class:`f1_env.envs.simulate.Trajectory` records and the QSS reference, and nothing in physics,
track or environment imports it. Figures are built on ``matplotlib.figure.Figure`` (the Agg
canvas, no pyplot state), so importing this module changes no global matplotlib setting;
callers import it lazily.

Every plotting function takes the destination ``path`` first and ``runs``, an ordered mapping of
driver name to ``Trajectory`` (the first episode of each driver), and returns the path. PNGs are
written atomically: a temporary name in the same folder, then ``os.replace``. Units inside are
SI; the axes show km/h, g, degrees, % and rpm.

Functions:
    ``driver_colours(names)``            fixed colour per driver (qss, ppo, sac first).
    ``gg_envelope(v_mps, params)``       the car's closed g-g curve at one speed.
    ``gg_diagram``                       a_x vs a_y of each driver over the g-g-V envelope.
    ``speed_vs_distance``                speed of each driver and of the QSS reference.
    ``racing_line``                      the line over the track, coloured by speed, with zooms.
    ``corner_windows(track)``            the tightest corners (the zooms of ``racing_line``).
    ``controls_vs_distance``             steer, throttle, brake.
    ``gear_rpm_vs_distance``             gear and engine speed.
    ``time_delta_vs_distance``           time lost or gained against a baseline driver.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from f1_env.viz import figures
from f1_env.viz.figures import REFERENCE_COLOUR, driver_colours

__all__ = [
    "REFERENCE_COLOUR",
    "controls_vs_distance",
    "corner_windows",
    "driver_colours",
    "gear_rpm_vs_distance",
    "gg_diagram",
    "gg_envelope",
    "racing_line",
    "speed_vs_distance",
    "time_delta_vs_distance",
]

# ----------------------------------------------------------------------------------------------
# g-g diagram


def gg_envelope(v_mps: float, params, *, points: int = 4000, max_lateral_g: float = 20.0):
    """The car's g-g envelope at speed ``v_mps`` as one closed curve.

    For each curvature ``kappa`` of a sweep, the lateral acceleration is ``a_y = v^2 kappa`` and
    the longitudinal range runs from ``-decel_limit_mps2(v, kappa)`` to ``accel_limit_mps2(v,
    kappa)`` (:mod:`f1_env.reference.qss`, the limits the QSS reference is built on). The sweep
    stops at the lateral limit: the last curvature at which the car can still coast, i.e. the best
    acceleration is at least ``-cornering_resistance_n / m`` (past the lateral grip
    ``accel_limit_mps2`` reports less than that). The curve is closed there by a straight
    segment and mirrored for right-handers.

    Args:
        v_mps: speed [m/s] (> 0).
        params: :class:`f1_env.physics.params.VehicleParams`.
        points: curvature samples from 0 to ``max_lateral_g * g / v^2``.

    Returns:
        ``(a_y, a_x)`` [m/s^2], arrays (M,) with the last point equal to the first.
    """
    import jax.numpy as jnp

    from f1_env.reference import qss

    if not (np.isfinite(v_mps) and v_mps > 0):
        raise ValueError(f"v_mps must be a positive speed, got {v_mps!r}")
    g = float(params.chassis.gravity_mps2)
    kappa = np.linspace(0.0, max_lateral_g * g / v_mps**2, points)
    v = jnp.full(kappa.shape, float(v_mps))
    k = jnp.asarray(kappa)
    upper = np.asarray(qss.accel_limit_mps2(v, k, params), float)
    lower = -np.asarray(qss.decel_limit_mps2(v, k, params), float)
    coast = -np.asarray(qss.cornering_resistance_n(v, k, params), float) / float(
        params.chassis.mass_kg
    )
    feasible = (upper >= coast - 1e-6) & (upper >= lower)
    if not feasible[0]:
        raise ValueError(f"no feasible acceleration at {v_mps} m/s on a straight")
    last = int(np.argmin(feasible)) - 1 if not feasible.all() else points - 1
    ay = v_mps**2 * kappa[: last + 1]
    up, lo = upper[: last + 1], lower[: last + 1]
    curve_ay = np.concatenate([ay, ay[::-1], -ay, -ay[::-1], ay[:1]])
    curve_ax = np.concatenate([up, lo[::-1], lo, up[::-1], up[:1]])
    return curve_ay, curve_ax


def gg_diagram(
    path,
    runs: Mapping,
    params,
    *,
    speeds_kmh: Sequence[float] = (100.0, 200.0, 300.0),
    colours: Mapping[str, str] | None = None,
    title: str | None = None,
) -> str:
    """a_x against a_y [g] of every run, over the car's g-g-V envelope at ``speeds_kmh``."""
    colours = figures.colours_of(runs, colours)
    g = float(params.chassis.gravity_mps2)
    with figures.figure(figsize=(7.2, 6.4)) as fig:
        ax = fig.add_subplot()
        for i, kmh in enumerate(speeds_kmh):
            ey, ex = gg_envelope(kmh / figures.KMH_PER_MPS, params)
            ax.plot(
                ey / g,
                ex / g,
                color=figures.ENVELOPE_COLOURS[i % len(figures.ENVELOPE_COLOURS)],
                lw=1.6,
                ls=("--", "-.", "-")[i % 3],
                label=f"car limit at {kmh:.0f} km/h",
                zorder=2,
            )
        for name, traj in runs.items():
            ax.scatter(
                np.asarray(traj.ay_mps2)[1:] / g,
                np.asarray(traj.ax_mps2)[1:] / g,
                s=4,
                alpha=0.35,
                color=colours[name],
                lw=0,
                zorder=3,
                rasterized=True,
            )
            ax.scatter([], [], s=20, color=colours[name], label=figures.label(name, traj))
        ax.axhline(0.0, color="#555555", lw=0.7, zorder=1)
        ax.axvline(0.0, color="#555555", lw=0.7, zorder=1)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("lateral acceleration $a_y$ [g]  (+ left)")
        ax.set_ylabel("longitudinal acceleration $a_x$ [g]  (+ forward)")
        ax.set_title(title or "g-g diagram")
        ax.legend(loc="lower center", ncol=2, markerscale=1.5)
        return figures.save(fig, path)


# ----------------------------------------------------------------------------------------------
# Traces against distance


def speed_vs_distance(
    path,
    track,
    runs: Mapping,
    profile=None,
    *,
    colours: Mapping[str, str] | None = None,
    title: str | None = None,
) -> str:
    """Speed [km/h] against distance of every run, and of the QSS reference ``profile``
    (:class:`f1_env.reference.qss.SpeedProfile`) when given."""
    colours = figures.colours_of(runs, colours)
    with figures.figure(figsize=(11, 4.8)) as fig:
        ax = fig.add_subplot()
        if profile is not None:
            ax.plot(
                np.asarray(profile.s_m),
                np.asarray(profile.speed_mps) * figures.KMH_PER_MPS,
                color=REFERENCE_COLOUR,
                ls="--",
                lw=1.2,
                label=f"QSS reference ({float(profile.lap_time_s):.3f} s)",
                zorder=4,
            )
        for name, traj in runs.items():
            s, v = figures.progress(traj), np.asarray(traj.speed_mps) * figures.KMH_PER_MPS
            ax.plot(s, v, color=colours[name], lw=1.5, label=figures.label(name, traj), zorder=3)
            figures.mark_end(ax, traj, s, v, colours[name])
        figures.sector_lines(ax, track.length_m)
        ax.set_xlim(0.0, track.length_m)
        ax.set_xlabel("distance along the centreline $s$ [m]")
        ax.set_ylabel("speed [km/h]")
        ax.set_title(title or f"Speed vs distance - {track.name}", pad=14)
        ax.legend(loc="lower right")
        return figures.save(fig, path)


def controls_vs_distance(
    path,
    track,
    runs: Mapping,
    *,
    max_steer_rad: float | None = None,
    colours: Mapping[str, str] | None = None,
    title: str | None = None,
) -> str:
    """Steer angle [deg], throttle and brake [%] against distance (``max_steer_rad``: the
    steering lock, drawn as dashed lines)."""
    colours = figures.colours_of(runs, colours)
    with figures.figure(figsize=(11, 7.2)) as fig:
        axes = fig.subplots(3, 1, sharex=True)
        for name, traj in runs.items():
            s, c = figures.progress(traj)[1:], colours[name]
            axes[0].plot(
                s,
                np.degrees(np.asarray(traj.steer_rad)[1:]),
                color=c,
                lw=1.1,
                label=figures.label(name, traj),
            )
            axes[1].plot(s, 100.0 * np.asarray(traj.throttle)[1:], color=c, lw=1.1)
            axes[2].plot(s, 100.0 * np.asarray(traj.brake)[1:], color=c, lw=1.1)
        if max_steer_rad is not None:
            for sign in (1, -1):
                axes[0].axhline(sign * np.degrees(max_steer_rad), color="#999999", lw=0.9, ls="--")
        axes[0].set_ylabel("steer angle [deg]\n(+ left)")
        axes[1].set_ylabel("throttle [%]")
        axes[2].set_ylabel("brake [%]")
        for a in axes[1:]:
            a.set_ylim(-5, 105)
        for i, a in enumerate(axes):
            figures.sector_lines(a, track.length_m, labels=i == 0)
        axes[-1].set_xlim(0.0, track.length_m)
        axes[-1].set_xlabel("distance along the centreline $s$ [m]")
        axes[0].legend(loc="upper right", ncol=min(len(runs), 4))
        axes[0].set_title(title or f"Driver controls - {track.name}", pad=14)
        return figures.save(fig, path)


def gear_rpm_vs_distance(
    path,
    track,
    runs: Mapping,
    *,
    colours: Mapping[str, str] | None = None,
    title: str | None = None,
) -> str:
    """Engaged gear and engine speed [rpm] against distance."""
    colours = figures.colours_of(runs, colours)
    with figures.figure(figsize=(11, 5.6)) as fig:
        axes = fig.subplots(2, 1, sharex=True, height_ratios=(1, 1.3))
        top_gear = 1
        for name, traj in runs.items():
            s, c = figures.progress(traj), colours[name]
            gear = np.asarray(traj.gear)
            top_gear = max(top_gear, int(gear.max()))
            axes[0].plot(
                s, gear, color=c, lw=1.4, drawstyle="steps-post", label=figures.label(name, traj)
            )
            axes[1].plot(s, np.asarray(traj.engine_rpm), color=c, lw=1.1)
        axes[0].set_yticks(range(1, top_gear + 1))
        axes[0].set_ylim(0.5, top_gear + 0.5)
        axes[0].set_ylabel("gear")
        axes[1].set_ylabel("engine speed [rpm]")
        for i, a in enumerate(axes):
            figures.sector_lines(a, track.length_m, labels=i == 0)
        axes[-1].set_xlim(0.0, track.length_m)
        axes[-1].set_xlabel("distance along the centreline $s$ [m]")
        axes[0].legend(loc="lower right", ncol=min(len(runs), 4))
        axes[0].set_title(title or f"Gear and engine speed - {track.name}", pad=14)
        return figures.save(fig, path)


def _time_at(traj, s_grid: np.ndarray) -> np.ndarray:
    from f1_env.envs.simulate import at_distance

    return at_distance(traj, s_grid)


def time_delta_vs_distance(
    path,
    track,
    runs: Mapping,
    baseline: str,
    profile=None,
    *,
    colours: Mapping[str, str] | None = None,
    title: str | None = None,
) -> str:
    """Time of every run minus the time of ``runs[baseline]`` at the same distance [s]
    (positive: behind the baseline), and of the QSS reference ``profile`` when given."""
    colours = figures.colours_of(runs, colours)
    if baseline not in runs:
        raise ValueError(f"baseline {baseline!r} is not one of the runs: {', '.join(runs)}")
    base = runs[baseline]
    base_end = float(figures.progress(base)[-1])
    with figures.figure(figsize=(11, 4.6)) as fig:
        ax = fig.add_subplot()
        ax.axhline(
            0.0, color=colours[baseline], lw=1.5, label=f"{figures.label(baseline, base)} = 0"
        )
        if profile is not None:
            s = np.linspace(0.0, base_end, 2000)
            ref = np.interp(s, np.asarray(profile.s_m), np.asarray(profile.time_s))
            ax.plot(
                s,
                ref - _time_at(base, s),
                color=REFERENCE_COLOUR,
                ls="--",
                lw=1.2,
                label=f"QSS reference ({float(profile.lap_time_s):.3f} s)",
            )
        for name, traj in runs.items():
            if name == baseline:
                continue
            end = min(base_end, float(figures.progress(traj)[-1]))
            s = np.linspace(0.0, end, 2000)
            d = _time_at(traj, s) - _time_at(base, s)
            ax.plot(s, d, color=colours[name], lw=1.5, label=figures.label(name, traj))
            figures.mark_end(ax, traj, s, d, colours[name])
        figures.sector_lines(ax, track.length_m)
        ax.set_xlim(0.0, track.length_m)
        ax.set_xlabel("distance along the centreline $s$ [m]")
        ax.set_ylabel(f"time delta to {baseline} [s]\n(+ behind)")
        ax.set_title(title or f"Time delta to the {baseline} driver - {track.name}", pad=14)
        ax.legend(loc="best")
        return figures.save(fig, path)


# ----------------------------------------------------------------------------------------------
# Racing line


def _edges(track):
    s = np.asarray(track.s_m)
    zero = np.zeros_like(s)
    xl, yl, _ = track.to_world(s, np.asarray(track.half_width_left_m), zero)
    xr, yr, _ = track.to_world(s, -np.asarray(track.half_width_right_m), zero)
    return np.asarray(xl), np.asarray(yl), np.asarray(xr), np.asarray(yr)


def _draw_track(ax, track, edges) -> None:
    xl, yl, xr, yr = edges
    ax.fill(
        np.concatenate([xl, xr[::-1]]),
        np.concatenate([yl, yr[::-1]]),
        color=figures.TRACK_FILL,
        lw=0,
        zorder=0,
    )
    for x, y in ((xl, yl), (xr, yr)):
        ax.plot(x, y, color=figures.TRACK_EDGE, lw=0.8, zorder=1)
    # Start (and finish, on a circuit) line across the road.
    ax.plot([xl[0], xr[0]], [yl[0], yr[0]], color="black", lw=2.5, zorder=2)
    if not track.closed:
        ax.plot([xl[-1], xr[-1]], [yl[-1], yr[-1]], color="black", lw=2.5, zorder=2)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def corner_windows(
    track, count: int = 3, *, min_curvature_1pm: float = 1.0 / 400.0, merge_gap_m: float = 60.0
) -> list[tuple[float, float, float]]:
    """The ``count`` tightest corners as ``(s_start, s_end, min_radius)`` [m], in track order.

    A corner is a stretch with ``|kappa| >= min_curvature_1pm``; stretches less than
    ``merge_gap_m`` apart (a chicane) are one corner.
    """
    kappa = np.abs(np.asarray(track.curvature_1pm))
    s = np.asarray(track.s_m)
    on = kappa >= min_curvature_1pm
    edges = np.flatnonzero(np.diff(on.astype(int)))
    starts = list(s[edges[np.asarray(on[edges + 1])] + 1])
    ends = list(s[edges[~np.asarray(on[edges + 1])]])
    if on[0]:
        starts.insert(0, s[0])
    if on[-1]:
        ends.append(s[-1])
    spans: list[list[float]] = []
    for a, b in zip(starts, ends):
        if spans and a - spans[-1][1] < merge_gap_m:
            spans[-1][1] = b
        else:
            spans.append([a, b])
    scored = []
    for a, b in spans:
        k = kappa[(s >= a) & (s <= b)].max()
        scored.append((k, a, b))
    best = sorted(scored, reverse=True)[:count]
    return sorted((float(a), float(b), float(1.0 / k)) for k, a, b in best)


def racing_line(
    path,
    track,
    runs: Mapping,
    *,
    zooms: int = 3,
    colours: Mapping[str, str] | None = None,
    title: str | None = None,
) -> str:
    """The line driven over the track: one map per run coloured by speed [km/h] (top), and
    the ``zooms`` tightest corners with every run's line in its driver colour (bottom)."""
    colours = figures.colours_of(runs, colours)
    edges = _edges(track)
    windows = corner_windows(track, zooms) if zooms else []
    n_maps = len(runs)
    map_cols = min(n_maps, 3)
    map_rows = int(np.ceil(n_maps / map_cols))
    cols = max(map_cols, len(windows), 1)
    speeds = np.concatenate([np.asarray(t.speed_mps) for t in runs.values()]) * figures.KMH_PER_MPS
    norm = Normalize(np.floor(speeds.min() / 10) * 10, np.ceil(speeds.max() / 10) * 10)
    height = 5.2 * map_rows / max(1, map_cols / 1.6) + (3.6 if windows else 0.0)
    with figures.figure(figsize=(12, max(6.0, height))) as fig:
        rows = map_rows + (1 if windows else 0)
        grid = fig.add_gridspec(rows, 1, height_ratios=[1.6] * map_rows + ([1] if windows else []))
        top = grid[:map_rows].subgridspec(map_rows, map_cols)
        lc, map_axes = None, []
        for i, (name, traj) in enumerate(runs.items()):
            ax = fig.add_subplot(top[i // map_cols, i % map_cols])
            map_axes.append(ax)
            lc = _speed_map(ax, track, edges, traj, norm, windows)
            ax.set_title(figures.label(name, traj), color=colours[name], fontsize=10)
        if lc is not None:
            fig.colorbar(
                lc, ax=map_axes, label="speed [km/h]", shrink=0.8, pad=0.01, location="right"
            )
        if windows:
            bottom = grid[map_rows].subgridspec(1, cols)
            for j, window in enumerate(windows):
                _corner_zoom(fig.add_subplot(bottom[0, j]), track, edges, runs, colours, window, j)
            if len(runs) > 1:
                handles = [Line2D([], [], color=colours[n], lw=2) for n in runs]
                fig.legend(handles, list(runs), loc="outside lower center", ncol=len(runs))
        fig.suptitle(title or f"Racing line - {track.name}", fontweight="bold")
        return figures.save(fig, path)


def _speed_map(ax, track, edges, traj, norm, windows):
    """One run's line over the whole track, coloured by speed, with the zoom windows boxed;
    returns the coloured line (for the colour bar)."""
    _draw_track(ax, track, edges)
    xy = np.stack([np.asarray(traj.x_m), np.asarray(traj.y_m)], axis=1)
    seg = np.stack([xy[:-1], xy[1:]], axis=1)
    lc = LineCollection(seg, cmap=figures.SPEED_CMAP, norm=norm, lw=2.2, zorder=3, capstyle="round")
    kmh = np.asarray(traj.speed_mps, float) * figures.KMH_PER_MPS
    lc.set_array(0.5 * (kmh[:-1] + kmh[1:]))
    ax.add_collection(lc)
    figures.mark_end(ax, traj, xy[:, 0], xy[:, 1], "black")
    for j, (a, b, _) in enumerate(windows):
        x0, x1, y0, y1 = _window_box(track, a, b)
        ax.add_patch(
            Rectangle(
                (x0, y0), x1 - x0, y1 - y0, fill=False, ec="#444444", lw=0.8, ls="--", zorder=4
            )
        )
        ax.text(x0, y1, f" {j + 1}", ha="left", va="bottom", fontsize=9, color="#444444", zorder=4)
    return lc


def _corner_zoom(ax, track, edges, runs, colours, window, j: int) -> None:
    """Every run's line through corner ``j`` (``window`` of :func:`corner_windows`)."""
    a, b, radius = window
    _draw_track(ax, track, edges)
    for name, traj in runs.items():
        ax.plot(traj.x_m, traj.y_m, color=colours[name], lw=1.6, zorder=3, label=name)
    x0, x1, y0, y1 = _window_box(track, a, b)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_title(
        f"{j + 1}: s = {a:.0f}-{b:.0f} m, min radius {radius:.0f} m",
        fontsize=9.5,
        fontweight="normal",
    )


def _window_box(track, s_start: float, s_end: float):
    """(x0, x1, y0, y1) [m] around the stretch [s_start, s_end], with a margin of road."""
    margin_m = float(np.clip(0.75 * (s_end - s_start), 40.0, 80.0))
    s = np.linspace(max(0.0, s_start - margin_m), min(track.length_m, s_end + margin_m), 200)
    hw = float(max(np.max(track.half_width_left_m), np.max(track.half_width_right_m)))
    x, y, _ = track.to_world(s, np.zeros_like(s), np.zeros_like(s))
    x, y = np.asarray(x), np.asarray(y)
    return x.min() - hw, x.max() + hw, y.min() - hw, y.max() + hw
