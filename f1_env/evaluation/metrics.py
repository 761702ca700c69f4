"""Metrics of recorded laps for ``evaluate.py``: plain functions of trajectories and dicts.

metrics.json keys
-----------------
Top level:
    ``track`` (name), ``track_length_m``, ``closed`` (bool), ``episodes`` (per driver),
    ``control_hz``, ``baseline_driver`` (the QSS driver's name, ``"qss"``),
    ``qss_reference``: ``{lap_time_s, sector_times_s (3), top_speed_mps, min_speed_mps}`` of the
    QSS speed profile (the reference the environment's reward is built on),
    ``plots``: ``{gg, speed, racing_line, controls, gear_rpm, time_delta}`` -> file name,
    ``optimal``: the minimum-time lap, ``null`` with ``--no-optimal``, else ``{converged,
    status, lap_time_s, sector_times_s (3), top_speed_mps, min_speed_mps, gap_to_qss_reference_s,
    gap_to_qss_reference_pct, model, ds_m, num_intervals, iterations, solve_time_s}`` (times
    ``null`` unless ``converged``; ``solve_time_s`` is that of the solve that made the cached
    result),
    ``drivers``: driver name -> the entry below, in evaluation order,
    ``corners``: corner by corner (every corner :func:`f1_env.viz.plots.corner_windows` finds,
    up to the 12 tightest), the first episode of every driver against the QSS driver and the
    optimal lap (:func:`corner_deltas`): ``{baseline, pad_before_m, pad_after_m, windows,
    totals}``; each of ``windows`` is ``{corner (1-based), s_start_m, s_end_m (the window),
    corner_start_m, corner_end_m (where the curvature is), min_radius_m, half_width_left_m,
    half_width_right_m (narrowest in the window), drivers: name -> {time_s,
    delta_to_baseline_s, delta_to_optimal_s, min_speed_mps, n_min_m, n_max_m}, optimal: {time_s,
    min_speed_mps, n_min_m, n_max_m} or null}``; ``totals``: ``{drivers: name -> {time_s,
    delta_to_baseline_s, delta_to_optimal_s}, optimal: {time_s} or null}``, sums over the
    windows. ``n`` is the lateral offset from the centreline (+ left); a value is
    ``null`` where a run did not cover the window (or there is no optimal lap).
Per driver (summary over its episodes; ``null`` where no lap was completed):
    ``policy`` (the ``--policy`` value), ``episodes``,
    ``completion_rate`` (fraction of episodes that finished the lap),
    ``lap_time_mean_s``, ``lap_time_std_s``, ``lap_time_best_s`` (completed laps),
    ``sector_times_mean_s``, ``sector_times_best_s`` (3 each; completed laps),
    ``gap_to_qss_driver_s``, ``gap_to_qss_driver_pct`` (mean lap time minus the QSS driver's,
    and as % of the QSS driver's), ``gap_to_qss_reference_s``, ``gap_to_qss_reference_pct``
    (mean lap time minus the reference lap time, and as % of it), ``gap_to_optimal_s``,
    ``gap_to_optimal_pct`` (mean lap time minus the optimal lap, and as % of it),
    ``top_speed_mps`` (max over episodes), ``min_speed_mps`` (min over episodes),
    ``time_off_track_s`` (mean per episode: time with the car's centre beyond an edge,
    ``n > half_width_left`` or ``n < -half_width_right``),
    ``throttle_full_fraction``, ``brake_full_fraction`` (fraction of control steps with the
    pedal at >= 0.99), ``steer_saturation_fraction`` (steps with ``|steer| >= 0.99 x`` the
    steering lock), ``steer_sign_changes_per_s`` (sign flips of the steer angle per second,
    ignoring angles within 1 % of the lock around zero) -- these four are means per episode --
    ``gears_used`` (sorted list of the gears engaged in any episode, 1-based),
    ``video``: ``{file, frames, fps, time_scale, width, height}`` or ``null`` (``--no-video``),
    ``per_episode``: a list, one entry per episode: ``episode``, ``start``
    (``"standard"``/``"randomized"``), ``seed``, ``completed``, ``reason`` (termination
    reason), ``lap_time_s`` (or ``null``), ``sector_times_s`` (those reached), ``duration_s``,
    ``distance_m``, and the same ``top_speed_mps`` ... ``gears_used`` for that episode.
SI units throughout (``_s``, ``_m``, ``_mps``); report.md shows km/h.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from f1_env.envs import core
from f1_env.envs.simulate import Trajectory, at_distance, progress_m

FULL_PEDAL = 0.99  # a pedal at or above this counts as on its upper rail
STEER_SATURATED = 0.99  # |steer| at or above this fraction of the lock counts as saturated
STEER_DEADBAND = 0.01  # steer within this fraction of the lock around zero has no sign
CORNER_PAD_BEFORE_M = 80.0  # a corner's window starts this far before its curvature (braking)
CORNER_PAD_AFTER_M = 40.0  # ... and ends this far after it (traction out of the corner)


def _mean(x) -> float | None:
    x = np.asarray(x, float)
    return float(x.mean()) if x.size else None


def episode_metrics(traj: Trajectory, track, max_steer_rad: float) -> dict:
    """Diagnostics of one episode (the per-episode keys in the module docstring)."""
    t = np.asarray(traj.time_s, float)
    dt = np.diff(t)
    duration = float(t[-1] - t[0])
    s, n = np.asarray(traj.s_m, float), np.asarray(traj.n_m, float)
    left, right = track.half_widths(np.clip(s, 0.0, None))
    off = (n > left) | (n < -right)
    # Index 0 is the start state; the controls at index k >= 1 are those of step k.
    throttle, brake = np.asarray(traj.throttle)[1:], np.asarray(traj.brake)[1:]
    steer = np.asarray(traj.steer_rad, float)[1:]
    signs = np.sign(steer[np.abs(steer) >= STEER_DEADBAND * max_steer_rad])
    flips = int(np.count_nonzero(signs[1:] != signs[:-1]))
    speed = np.asarray(traj.speed_mps, float)
    return {
        "completed": bool(traj.completed),
        "reason": traj.reason,
        "lap_time_s": None if traj.lap_time_s is None else float(traj.lap_time_s),
        "sector_times_s": [float(x) for x in traj.sector_times_s],
        "duration_s": duration,
        "distance_m": float(np.max(s)),
        "top_speed_mps": float(speed.max()),
        "min_speed_mps": float(speed.min()),
        "time_off_track_s": float(dt[off[1:]].sum()),
        "throttle_full_fraction": _mean(throttle >= FULL_PEDAL) or 0.0,
        "brake_full_fraction": _mean(brake >= FULL_PEDAL) or 0.0,
        "steer_saturation_fraction": _mean(np.abs(steer) >= STEER_SATURATED * max_steer_rad) or 0.0,
        "steer_sign_changes_per_s": flips / duration if duration > 0 else 0.0,
        "gears_used": sorted({int(g) for g in np.asarray(traj.gear)}),
    }


def driver_summary(spec: str, episodes: list[dict]) -> dict:
    """Summary over a driver's episodes (gaps are filled in by :func:`add_gaps`)."""
    done = [e for e in episodes if e["completed"] and e["lap_time_s"] is not None]
    laps = np.array([e["lap_time_s"] for e in done], float)
    sectors = np.array(
        [e["sector_times_s"] for e in done if len(e["sector_times_s"]) == core.NUM_SECTORS], float
    ).reshape(-1, core.NUM_SECTORS)
    mean = lambda key: _mean([e[key] for e in episodes])
    return {
        "policy": spec,
        "episodes": len(episodes),
        "completion_rate": len(done) / len(episodes),
        "lap_time_mean_s": _mean(laps),
        "lap_time_std_s": float(laps.std()) if laps.size else None,
        "lap_time_best_s": float(laps.min()) if laps.size else None,
        "sector_times_mean_s": [float(x) for x in sectors.mean(0)] if len(sectors) else None,
        "sector_times_best_s": [float(x) for x in sectors.min(0)] if len(sectors) else None,
        "gap_to_qss_driver_s": None,
        "gap_to_qss_driver_pct": None,
        "gap_to_qss_reference_s": None,
        "gap_to_qss_reference_pct": None,
        "gap_to_optimal_s": None,
        "gap_to_optimal_pct": None,
        "top_speed_mps": max(e["top_speed_mps"] for e in episodes),
        "min_speed_mps": min(e["min_speed_mps"] for e in episodes),
        "time_off_track_s": mean("time_off_track_s"),
        "throttle_full_fraction": mean("throttle_full_fraction"),
        "brake_full_fraction": mean("brake_full_fraction"),
        "steer_saturation_fraction": mean("steer_saturation_fraction"),
        "steer_sign_changes_per_s": mean("steer_sign_changes_per_s"),
        "gears_used": sorted({g for e in episodes for g in e["gears_used"]}),
        "video": None,
        "per_episode": episodes,
    }


def add_gaps(
    drivers: dict[str, dict], baseline: str, ref_lap_s: float, optimal_lap_s: float | None = None
) -> None:
    base = drivers[baseline]["lap_time_mean_s"]
    for d in drivers.values():
        lap = d["lap_time_mean_s"]
        if lap is None:
            continue
        if optimal_lap_s is not None:
            d["gap_to_optimal_s"] = lap - optimal_lap_s
            d["gap_to_optimal_pct"] = 100.0 * (lap - optimal_lap_s) / optimal_lap_s
        d["gap_to_qss_reference_s"] = lap - ref_lap_s
        d["gap_to_qss_reference_pct"] = 100.0 * (lap - ref_lap_s) / ref_lap_s
        if base is not None:
            d["gap_to_qss_driver_s"] = lap - base
            d["gap_to_qss_driver_pct"] = 100.0 * (lap - base) / base


def optimal_metrics(lap, ref_lap_s: float) -> dict:
    """The ``optimal`` entry of metrics.json for an :class:`f1_env.ocp.OptimalLap`."""
    ok = lap.converged and lap.lap_time_s is not None
    speed = np.asarray(lap.speed_mps, float)
    gap = lap.lap_time_s - ref_lap_s if ok else None
    return {
        "converged": bool(ok),
        "status": lap.status,
        "lap_time_s": float(lap.lap_time_s) if ok else None,
        "sector_times_s": lap.sector_times_s(core.NUM_SECTORS) if ok else None,
        "top_speed_mps": float(speed.max()) if ok else None,
        "min_speed_mps": float(speed.min()) if ok else None,
        "gap_to_qss_reference_s": gap,
        "gap_to_qss_reference_pct": None if gap is None else 100.0 * gap / ref_lap_s,
        "model": lap.model,
        "ds_m": float(lap.options["ds_m"]),
        "num_intervals": int(lap.num_intervals),
        "iterations": int(lap.iterations),
        "solve_time_s": float(lap.solve_time_s),
    }


def optimal_failure(status: str, ds_m: float) -> dict:
    """The ``optimal`` entry when the OCP could not even be set up (bad input, solver error)."""
    return {
        "converged": False,
        "status": status,
        "lap_time_s": None,
        "sector_times_s": None,
        "top_speed_mps": None,
        "min_speed_mps": None,
        "gap_to_qss_reference_s": None,
        "gap_to_qss_reference_pct": None,
        "model": "axle",
        "ds_m": float(ds_m),
        "num_intervals": None,
        "iterations": None,
        "solve_time_s": None,
    }


def optimal_trajectory(lap, track) -> Trajectory:
    """An :class:`f1_env.ocp.OptimalLap` as a recorded run, for the distance plots."""
    s = np.asarray(lap.s_m, float)
    x, y, yaw = track.to_world(s, lap.n_m, lap.heading_error_rad)
    zeros = np.zeros_like(s)
    sectors = lap.sector_times_s(core.NUM_SECTORS)
    return Trajectory(
        track_name=track.name,
        completed=True,
        lap_time_s=float(lap.lap_time_s),
        lap_times_s=[float(lap.lap_time_s)],
        sector_times_s=sectors,
        qss_lap_time_s=float(lap.qss_lap_time_s),
        reason="lap_completed",
        time_s=np.asarray(lap.time_s, float),
        s_m=s,
        n_m=np.asarray(lap.n_m, float),
        heading_error_rad=np.asarray(lap.heading_error_rad, float),
        speed_mps=np.asarray(lap.speed_mps, float),
        vx_mps=np.asarray(lap.vx_mps, float),
        vy_mps=np.asarray(lap.vy_mps, float),
        yaw_rate_radps=np.asarray(lap.yaw_rate_radps, float),
        ax_mps2=zeros,
        ay_mps2=zeros,
        steer_rad=np.asarray(lap.steer_rad, float),
        throttle=np.asarray(lap.throttle, float),
        brake=np.asarray(lap.brake, float),
        gear=np.asarray(lap.gear),
        engine_rpm=zeros,
        slip_ratio_rear=zeros,
        reward=zeros[1:],
        x_m=np.asarray(x, float),
        y_m=np.asarray(y, float),
        yaw_rad=np.asarray(yaw, float),
    )


def reference_metrics(track, profile) -> dict:
    bounds = track.length_m * np.arange(0, core.NUM_SECTORS + 1) / core.NUM_SECTORS
    times = np.interp(bounds, np.asarray(profile.s_m), np.asarray(profile.time_s))
    speed = np.asarray(profile.speed_mps, float)
    return {
        "lap_time_s": float(profile.lap_time_s),
        "sector_times_s": [float(x) for x in np.diff(times)],
        "top_speed_mps": float(speed.max()),
        "min_speed_mps": float(speed.min()),
    }


def corner_spans(
    corners: Sequence[tuple[float, float, float]],
    length_m: float,
    before_m: float = CORNER_PAD_BEFORE_M,
    after_m: float = CORNER_PAD_AFTER_M,
) -> list[tuple[float, float]]:
    """The window ``(s_start, s_end)`` [m] of each corner ``(s_start, s_end, min_radius)``.

    A window runs from ``before_m`` before the corner's curvature (its braking zone) to
    ``after_m`` after it, clipped to ``[0, length_m]`` (no window crosses the start line).
    Where the windows of two neighbours would overlap, the straight between them is split in
    the ratio ``after_m : before_m``, so the windows touch and none counts a stretch twice.
    ``corners`` must be in track order and not overlap.
    """
    spans = []
    for k, (a, b, _) in enumerate(corners):
        lo, hi = max(0.0, a - before_m), min(float(length_m), b + after_m)
        if k > 0:
            prev_end = corners[k - 1][1]
            if a - prev_end < before_m + after_m:
                lo = prev_end + (a - prev_end) * after_m / (before_m + after_m)
        if k + 1 < len(corners):
            nxt = corners[k + 1][0]
            if nxt - b < before_m + after_m:
                hi = b + (nxt - b) * after_m / (before_m + after_m)
        spans.append((float(lo), float(hi)))
    return spans


def _in_window(traj, a: float, b: float) -> dict | None:
    """Time, minimum speed and lateral range of ``traj`` over ``[a, b]``, or ``None`` when the
    run does not cover the window."""
    s = progress_m(traj)
    if s[0] > a + 1e-9 or s[-1] < b - 1e-9:
        return None
    inside = (s > a) & (s < b)
    t0, t1 = at_distance(traj, [a, b])
    n = np.concatenate([at_distance(traj, [a, b], traj.n_m), np.asarray(traj.n_m, float)[inside]])
    v = np.concatenate(
        [at_distance(traj, [a, b], traj.speed_mps), np.asarray(traj.speed_mps, float)[inside]]
    )
    return {
        "time_s": float(t1 - t0),
        "min_speed_mps": float(v.min()),
        "n_min_m": float(n.min()),
        "n_max_m": float(n.max()),
    }


def _sub(x, y):
    return None if x is None or y is None else x - y


def corner_deltas(
    track,
    runs: Mapping[str, Trajectory],
    baseline: str,
    corners: Sequence[tuple[float, float, float]],
    optimal: Trajectory | None = None,
    *,
    before_m: float = CORNER_PAD_BEFORE_M,
    after_m: float = CORNER_PAD_AFTER_M,
) -> dict:
    """Where each run gains or loses time, corner by corner, and how much width it uses there.

    Args:
        track: the track (``length_m``, ``s_m`` and ``half_widths``).
        runs: driver name -> a recorded run (the first episode, from the standard start).
        baseline: the name in ``runs`` the deltas are taken to (the QSS driver).
        corners: ``(s_start, s_end, min_radius)`` [m] in track order, as
            :func:`f1_env.viz.plots.corner_windows` finds them; each gets the window of
            :func:`corner_spans`.
        optimal: the minimum-time lap as a run (:func:`optimal_trajectory`), if solved.

    Returns:
        The ``corners`` entry of metrics.json (module docstring). A driver's time in a window
        is its time at the window's end minus that at its start, both interpolated on the
        distance covered; ``delta_to_*`` is that time minus the baseline's (the optimal lap's)
        in the same window, negative where the driver is faster. The totals are the sums over
        the windows (``None`` where any term is).
    """
    if baseline not in runs:
        raise ValueError(f"baseline {baseline!r} is not one of the runs: {', '.join(runs)}")
    spans = corner_spans(corners, track.length_m, before_m, after_m)
    s_track = np.asarray(track.s_m, float)
    windows = [
        _corner_window(track, s_track, k + 1, span, corner, runs, baseline, optimal)
        for k, (span, corner) in enumerate(zip(spans, corners))
    ]
    return {
        "baseline": baseline,
        "pad_before_m": float(before_m),
        "pad_after_m": float(after_m),
        "windows": windows,
        "totals": _corner_totals(windows, runs),
    }


def _corner_window(track, s_track, number, span, corner, runs, baseline, optimal) -> dict:
    """One entry of :func:`corner_deltas`' ``windows``: corner ``number`` (from 1), its window
    ``span`` = ``(a, b)`` [m] and ``corner`` = ``(s_start, s_end, min_radius)`` [m]."""
    (a, b), (c0, c1, radius) = span, corner
    s = np.concatenate([[a, b], s_track[(s_track > a) & (s_track < b)]])
    left, right = track.half_widths(s)
    per = {name: _in_window(traj, a, b) for name, traj in runs.items()}
    opt = _in_window(optimal, a, b) if optimal is not None else None
    base = per[baseline]["time_s"] if per[baseline] is not None else None
    opt_t = opt["time_s"] if opt is not None else None
    drivers = {}
    for name, w in per.items():
        t = w["time_s"] if w is not None else None
        drivers[name] = {
            "time_s": t,
            "delta_to_baseline_s": _sub(t, base),
            "delta_to_optimal_s": _sub(t, opt_t),
            **{
                key: (w[key] if w is not None else None)
                for key in ("min_speed_mps", "n_min_m", "n_max_m")
            },
        }
    return {
        "corner": number,
        "s_start_m": a,
        "s_end_m": b,
        "corner_start_m": float(c0),
        "corner_end_m": float(c1),
        "min_radius_m": float(radius),
        "half_width_left_m": float(np.min(left)),
        "half_width_right_m": float(np.min(right)),
        "drivers": drivers,
        "optimal": opt,
    }


def _corner_totals(windows: list[dict], runs) -> dict:
    """:func:`corner_deltas`' ``totals``: each driver's (and the optimal lap's) sums over the
    ``windows``, ``None`` where any term is."""

    def total(values):
        values = list(values)
        return None if not values or any(v is None for v in values) else float(sum(values))

    opt_total = total(w["optimal"]["time_s"] if w["optimal"] else None for w in windows)
    return {
        "drivers": {
            name: {
                key: total(w["drivers"][name][key] for w in windows)
                for key in ("time_s", "delta_to_baseline_s", "delta_to_optimal_s")
            }
            for name in runs
        },
        "optimal": None if opt_total is None else {"time_s": opt_total},
    }
