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
    ``drivers``: driver name -> the entry below, in evaluation order.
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

import numpy as np

from f1_env.envs import core
from f1_env.envs.simulate import Trajectory

FULL_PEDAL = 0.99  # a pedal at or above this counts as on its upper rail
STEER_SATURATED = 0.99  # |steer| at or above this fraction of the lock counts as saturated
STEER_DEADBAND = 0.01  # steer within this fraction of the lock around zero has no sign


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
    """The ``optimal`` entry of metrics.json for an :class:`f1_env.optimal.OptimalLap`."""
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
    """An :class:`f1_env.optimal.OptimalLap` as a recorded run, for the distance plots."""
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
