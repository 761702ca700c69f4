"""What ``evaluate.py`` makes of one track: every driver's episodes
(:func:`agents.laps.evaluate`), their metrics against the QSS reference and the optimal lap,
the plots and videos, ``metrics.json`` and ``report.md``."""

from __future__ import annotations

import json
import math
import re
import time
import warnings
from pathlib import Path

from agents import laps
from agents.drivers import load_driver
from f1_env.envs import core
from f1_env.envs.simulate import Trajectory
from f1_env.evaluation.metrics import (
    add_gaps,
    corner_deltas,
    driver_summary,
    episode_metrics,
    optimal_failure,
    optimal_metrics,
    optimal_trajectory,
    reference_metrics,
)
from f1_env.evaluation.report import PLOT_FILES, report_markdown
from f1_env.physics.params import VehicleParams
from f1_env.util import progress
from f1_env.util.atomic import replacing

BASELINE = "qss"
OPTIMAL = "optimal (OCP)"  # the minimum-time lap in the plots (no driver name has spaces)
CORNER_COUNT = 12  # corners in the report's corner table: every corner, up to the 12 tightest


class _SteppedDriver:
    """A driver seen only through ``predict``.

    ``simulate_lap`` runs a driver that has ``jax_policy`` as one ``lax.scan``, which it compiles
    afresh for every driver it is given (seconds of compilation a track); through ``predict``
    it steps the module-level jitted ``core.step``, compiled once per process and shared by
    every driver, which is faster for the few laps of an evaluation. The laps are the same.
    """

    def __init__(self, driver):
        self.driver, self.name = driver, driver.name

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.driver.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )


def _unique_names(drivers: dict[str, object]) -> dict[str, str]:
    """spec -> a driver name unique among this run's drivers, safe in a file name."""
    names, taken = {}, set()
    for spec, driver in drivers.items():
        base = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(getattr(driver, "name", spec))) or "driver"
        name, k = base, 2
        while name in taken:
            name, k = f"{base}_{k}", k + 1
        taken.add(name)
        names[spec] = name
    return names


def solve_optimal(track, vehicle: VehicleParams, ds_m: float):
    """(OptimalLap or None, status line): the OCP lap, from the cache when it is there."""
    import f1_env.ocp as optimal

    t0 = time.perf_counter()
    _log(
        f"[{track.name}] optimal: the minimum-time lap (from the cache, or a solve of a few "
        f"minutes)"
    )
    try:
        lap = optimal.min_time_lap(track, vehicle, ds_m=ds_m)
    except (ValueError, RuntimeError) as exc:  # infeasible setup or a solver error: go on
        return None, f"error: {exc}".splitlines()[0]
    took = time.perf_counter() - t0
    if lap.converged:
        _log(f"[{track.name}] optimal: {lap.lap_time_s:.3f} s ({lap.status}, {took:.1f} s)")
    else:
        _log(f"[{track.name}] optimal: NOT CONVERGED ({lap.status}); no optimal row")
    return lap, lap.status


def write_text(path: Path, text: str) -> None:
    with replacing(path) as tmp:  # a fresh temporary name: concurrent runs do not collide
        tmp.write_text(text)


def _log(msg: str) -> None:
    progress.write(msg)


def run_episodes(track, driver, name: str, episodes: int, standard, randomized):
    """The driver's recorded runs (:func:`agents.laps.evaluate`): episode 0 from the standard
    start, episode k from the randomized start of seed k."""
    _log(f"[{track.name}] {name}: {episodes} episode(s); the first compiles the simulation")
    with progress.bar(total=episodes, desc=f"[{track.name}] {name}", unit="episode") as pbar:

        def logged(start: str, first: int):
            def on_episode(j, traj, wall_s):
                lap = f"{traj.lap_time_s:.3f} s" if traj.completed else traj.reason
                _log(
                    f"[{track.name}] {name}: episode {first + j + 1}/{episodes} "
                    f"({start} start): {lap} ({wall_s:.1f} s)"
                )
                pbar.update(1)

            return on_episode

        runs = laps.evaluate(
            driver, standard, [0], track=track, record=True, on_episode=logged("standard", 0)
        ).runs
        if episodes > 1:
            runs += laps.evaluate(
                driver,
                randomized,
                range(1, episodes),
                track=track,
                record=True,
                on_episode=logged("randomized", 1),
            ).runs
    return list(runs)


def write_video(path: Path, track, traj: Trajectory, args) -> dict:
    """``traj`` as an MP4 of the chase camera (:mod:`f1_env.viz.render`), as ``args``
    (:class:`agents.evaluation.EvalArgs`) says; returns the record of it."""
    from f1_env.viz import render

    width, height = args.video_size
    max_frames = None
    if args.max_video_s is not None:
        max_frames = max(1, int(math.floor(args.max_video_s * args.video_fps + 1e-9)))
    frames = render.trajectory_frames(
        track,
        traj.time_s,
        traj.x_m,
        traj.y_m,
        traj.yaw_rad,
        traj.steer_rad,
        traj.speed_mps,
        traj.gear,
        fps=args.video_fps,
        time_scale=args.time_scale,
        width=width,
        height=height,
        max_frames=max_frames,
    )
    count = [0]
    span_s = float(traj.time_s[-1] - traj.time_s[0])
    total = int(math.floor(span_s * args.video_fps / args.time_scale + 1e-9)) + 1
    total = total if max_frames is None else min(total, max_frames)

    def counted(pbar):
        for f in frames:
            count[0] += 1
            pbar.update(1)
            yield f

    with warnings.catch_warnings():
        # imageio starts ffmpeg with fork + exec; JAX warns about any fork, but the child execs
        # at once and never touches JAX's threads.
        warnings.filterwarnings(
            "ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning
        )
        with progress.bar(total=total, desc=f"[{track.name}] {path.name}", unit="frame") as pbar:
            render.write_mp4(path, counted(pbar), fps=args.video_fps)
    return {
        "file": path.name,
        "frames": count[0],
        "fps": args.video_fps,
        "time_scale": args.time_scale,
        "width": width,
        "height": height,
    }


def evaluate_track(track, specs, learned, args, folder: Path, vehicle: VehicleParams) -> dict:
    """Every driver of ``specs`` (the QSS driver, ``learned[spec]`` for the others) on
    ``track``: episodes, metrics, the optimal lap, plots, videos; ``metrics.json`` and
    ``report.md`` in ``folder``. ``args`` is :class:`agents.evaluation.EvalArgs`."""
    folder.mkdir(parents=True, exist_ok=True)
    qss_driver = load_driver(BASELINE, track, vehicle)
    drivers = {
        spec: (_SteppedDriver(qss_driver) if spec == BASELINE else learned[spec]) for spec in specs
    }
    names = _unique_names(drivers)
    profile = qss_driver.profile
    standard = core.make_params(track, vehicle, profile=profile)
    randomized = core.make_params(track, vehicle, profile=profile, randomize_start=True)
    max_steer = float(vehicle.steering.max_angle_rad)

    runs, summaries = {}, {}
    for spec, driver in drivers.items():
        name = names[spec]
        trajs = run_episodes(track, driver, name, args.episodes, standard, randomized)
        eps = []
        for k, traj in enumerate(trajs):
            e = {"episode": k, "start": "standard" if k == 0 else "randomized", "seed": k}
            e.update(episode_metrics(traj, track, max_steer))
            eps.append(e)
        summaries[name] = driver_summary(spec, eps)
        runs[name] = trajs[0]
    ref = reference_metrics(track, profile)
    opt_lap, opt = None, None
    if args.optimal:
        opt_lap, status = solve_optimal(track, vehicle, args.optimal_ds_m)
        opt = (
            optimal_metrics(opt_lap, ref["lap_time_s"])
            if opt_lap is not None
            else optimal_failure(status, args.optimal_ds_m)
        )
    optimal_s = opt["lap_time_s"] if opt is not None else None
    add_gaps(summaries, names[BASELINE], ref["lap_time_s"], optimal_s)
    # The distance plots show the optimal lap beside the drivers.
    with_optimal = dict(runs)
    if optimal_s is not None:
        with_optimal[OPTIMAL] = optimal_trajectory(opt_lap, track)
    corners = _plots(track, runs, with_optimal, names[BASELINE], profile, vehicle, folder)
    if args.video:
        for name, traj in runs.items():
            summaries[name]["video"] = _video(folder / f"lap_{name}.mp4", track, traj, args)
    metrics = {
        "track": track.name,
        "track_length_m": float(track.length_m),
        "closed": bool(track.closed),
        "episodes": args.episodes,
        "control_hz": round(1.0 / float(standard.control_dt_s), 6),
        "baseline_driver": names[BASELINE],
        "qss_reference": ref,
        "plots": dict(PLOT_FILES),
        "optimal": opt,
        "drivers": summaries,
        "corners": corners,
    }
    write_text(folder / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    write_text(folder / "report.md", report_markdown(metrics))
    return metrics


def _plots(track, runs, with_optimal, baseline, profile, vehicle, folder: Path) -> list:
    """The report's plots (:data:`f1_env.evaluation.report.PLOT_FILES`); returns the corner
    table (the corners are the plots' windows)."""
    from f1_env.viz import plots

    corners = corner_deltas(
        track,
        runs,
        baseline,
        plots.corner_windows(track, CORNER_COUNT),
        with_optimal.get(OPTIMAL),
    )
    t0 = time.perf_counter()
    max_steer = float(vehicle.steering.max_angle_rad)
    colours = plots.driver_colours(list(with_optimal))
    p = {k: folder / v for k, v in PLOT_FILES.items()}
    plots.gg_diagram(p["gg"], runs, vehicle, colours=colours, title=f"g-g diagram - {track.name}")
    plots.speed_vs_distance(p["speed"], track, with_optimal, profile, colours=colours)
    plots.racing_line(p["racing_line"], track, with_optimal, colours=colours)
    plots.controls_vs_distance(p["controls"], track, runs, max_steer_rad=max_steer, colours=colours)
    plots.gear_rpm_vs_distance(p["gear_rpm"], track, runs, colours=colours)
    plots.time_delta_vs_distance(p["time_delta"], track, runs, baseline, profile, colours=colours)
    _log(f"[{track.name}] plots: {time.perf_counter() - t0:.1f} s")
    return corners


def _video(path: Path, track, traj: Trajectory, args) -> dict:
    t0 = time.perf_counter()
    video = write_video(path, track, traj, args)
    _log(
        f"[{track.name}] {path.stem.removeprefix('lap_')}: video {video['frames']} frames "
        f"({time.perf_counter() - t0:.1f} s)"
    )
    return video
