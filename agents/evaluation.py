"""The evaluation run behind ``evaluate.py``: arguments, drivers, episodes, plots, videos and
the output folder (staged, then moved into place). Metrics and the report are the plain
functions of :mod:`f1_env.evaluation`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import re
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path

from agents import interrupts
from agents.drivers import DriverLoadError, load_driver, pretrained_path
from agents.interrupts import Terminated
from f1_env.envs import core
from f1_env.envs.simulate import Trajectory, simulate_lap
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
from f1_env.evaluation.report import PLOT_FILES, print_summary, report_markdown
from f1_env.physics.params import VehicleParams
from f1_env.track import builtin as tracks
from f1_env.util import jax_cache, progress
from f1_env.util.atomic import replacing

DESCRIPTION = (
    "Evaluate F1Lap drivers against the clock and the QSS reference: metrics, plots and videos."
)
DEFAULT_OUT = Path("results")
DEFAULT_TRACK = "seed_sector"
BASELINE = "qss"
OPTIMAL = "optimal (OCP)"  # the minimum-time lap in the plots (no driver name has spaces)
CORNER_COUNT = 12  # corners in the report's corner table: every corner, up to the 12 tightest


class UsageError(Exception):
    """Bad command-line input: reported as one line on stderr, exit status 2."""


# ----------------------------------------------------------------------------------------------
# Arguments


@dataclasses.dataclass(frozen=True)
class EvalArgs:
    """What to evaluate and where to write it."""

    policies: tuple[str, ...]  # driver specs as given (empty: the defaults)
    tracks: tuple[str, ...]  # track names (f1_env.track.builtin)
    episodes: int  # episodes per driver and track; 0 = standard start, then randomized
    out: Path  # output folder
    video: bool  # write lap_<driver>.mp4
    time_scale: float  # sim seconds per video second
    video_fps: float  # video frame rate [1/s]
    max_video_s: float | None  # cap on the video length [s of video]; None = whole lap
    video_size: tuple[int, int]  # (width, height) [px]
    optimal: bool = True  # solve (or read from the cache) the minimum-time lap
    optimal_ds_m: float = 5.0  # its mesh spacing [m]


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage block
        raise UsageError(message)


def _positive(kind):
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a valid {kind.__name__}: {text!r}") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
        return value

    return parse


def _size(text):
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m or min(int(m[1]), int(m[2])) < 16:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT (each >= 16 px), got {text!r}")
    return int(m[1]), int(m[2])


def parse_args(argv=None) -> EvalArgs:
    p = _Parser(prog="evaluate.py", description=DESCRIPTION)
    p.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="SPEC",
        help="qss, ppo, sac, ppo_scratch, any (trained on procedural circuits) or a model .zip "
        "path; repeatable (default: qss and the shipped ppo)",
    )
    p.add_argument(
        "--track",
        action="append",
        default=[],
        metavar="NAME",
        help=f"track name, repeatable (default: {DEFAULT_TRACK}; known: {tracks.known_text()})",
    )
    p.add_argument(
        "--episodes",
        type=_positive(int),
        default=5,
        help="episodes per driver and track (default: 5)",
    )
    p.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help="output folder (default: results/)"
    )
    p.add_argument(
        "--video",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="write lap_<driver>.mp4 (default: yes)",
    )
    p.add_argument(
        "--time-scale",
        type=_positive(float),
        default=2.0,
        help="sim seconds per video second (default: 2)",
    )
    p.add_argument(
        "--video-fps", type=_positive(float), default=30.0, help="video frame rate (default: 30)"
    )
    p.add_argument(
        "--max-video-s",
        type=_positive(float),
        default=None,
        help="cap on the video length in seconds of video (default: whole lap)",
    )
    p.add_argument(
        "--video-size",
        type=_size,
        default=(640, 480),
        metavar="WxH",
        help="video frame size in pixels (default: 640x480)",
    )
    p.add_argument(
        "--optimal",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="add the minimum-time (OCP) lap and every driver's gap to it (default: "
        "yes; cached after the first solve)",
    )
    p.add_argument(
        "--optimal-ds",
        type=_positive(float),
        default=5.0,
        metavar="M",
        help="mesh spacing of the OCP in metres (default: 5)",
    )
    a = p.parse_args(argv)
    if not 0.5 <= a.optimal_ds <= 50.0:
        raise UsageError(f"argument --optimal-ds: must be in [0.5, 50] m, got {a.optimal_ds!r}")
    return EvalArgs(
        policies=tuple(a.policy),
        tracks=tuple(a.track) or (DEFAULT_TRACK,),
        episodes=a.episodes,
        out=a.out,
        video=a.video,
        time_scale=a.time_scale,
        video_fps=a.video_fps,
        max_video_s=a.max_video_s,
        video_size=a.video_size,
        optimal=a.optimal,
        optimal_ds_m=a.optimal_ds,
    )


# ----------------------------------------------------------------------------------------------
# Drivers


class _SteppedDriver:
    """A driver seen only through ``predict``.

    ``simulate_lap`` runs a driver that has ``jax_policy`` as one ``lax.scan``, which it compiles
    afresh on every call (~10 s on a CPU core); through ``predict`` it steps the module-level
    jitted ``core.step``, compiled once per process and shared by every driver (~3 s a lap).
    The laps are the same.
    """

    def __init__(self, driver):
        self.driver, self.name = driver, driver.name

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.driver.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )


def _check_spaces(driver, spec: str) -> None:
    model = getattr(driver, "model", None)
    if model is None:
        return
    obs = getattr(model.observation_space, "shape", None)
    act = getattr(model.action_space, "shape", None)
    if obs != (core.OBS_SIZE,) or act != (3,):
        raise UsageError(
            f"policy {spec!r}: model expects observations {obs} and actions {act}, "
            f"F1Lap-v0 has ({core.OBS_SIZE},) and (3,)"
        )


def resolve_policies(specs: tuple[str, ...]) -> tuple[list[str], str | None]:
    """The driver specs to run (the QSS baseline first, no repeats) and a note, if any."""
    note = None
    if not specs:
        specs = (BASELINE, "ppo")
        if not pretrained_path("ppo").is_file():
            specs = (BASELINE,)
            note = (
                f"note: no shipped PPO driver at {_display(pretrained_path('ppo'))}; "
                "evaluating the QSS driver only"
            )
    ordered = [BASELINE] + [s for s in specs if s != BASELINE]
    return list(dict.fromkeys(ordered)), note


def load_learned(specs: list[str], track) -> dict[str, object]:
    """Load every non-QSS driver once (they do not depend on the track)."""
    out = {}
    for spec in specs:
        if spec == BASELINE:
            continue
        try:
            driver = load_driver(spec, track)  # imports torch only for a model file that exists
        except DriverLoadError as exc:
            raise UsageError(f"policy {spec!r}: {exc}") from None
        import torch

        torch.set_num_threads(1)  # many small forward passes; threads only contend
        _check_spaces(driver, spec)
        out[spec] = driver
    return out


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


# ----------------------------------------------------------------------------------------------
# Output folder


def _display(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def make_staging(out: Path) -> Path:
    """A fresh temporary folder beside ``out`` (same file system, so the final moves are
    renames); checks that ``out`` can be written."""
    out = out.expanduser()
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and not os.access(out, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out}: folder is not writable")
    parent = out.absolute().parent
    for folder in (parent, *parent.parents):
        if folder.exists():
            if not folder.is_dir():
                raise UsageError(f"--out {out}: {folder} is a file, not a folder")
            break
    try:
        parent.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=f".{out.name or 'out'}.tmp-", dir=parent))
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None


def commit(staging: Path, out: Path) -> list[Path]:
    """Move every file of ``staging`` into ``out`` (reports last); returns the final paths."""
    files = sorted(
        (p for p in staging.rglob("*") if p.is_file()),
        key=lambda p: (p.suffix in (".json", ".md"), str(p)),
    )
    moved = []
    for src in files:
        dst = out / src.relative_to(staging)
        dst.parent.mkdir(parents=True, exist_ok=True)
        os.replace(src, dst)
        moved.append(dst)
    return moved


def _write_text(path: Path, text: str) -> None:
    with replacing(path) as tmp:  # a fresh temporary name: concurrent runs do not collide
        tmp.write_text(text)


# ----------------------------------------------------------------------------------------------
# Evaluation


def _log(msg: str) -> None:
    progress.write(msg)


def run_episodes(track, driver, name: str, episodes: int, standard, randomized):
    trajs = []
    _log(f"[{track.name}] {name}: {episodes} episode(s); the first compiles the simulation")
    with progress.bar(total=episodes, desc=f"[{track.name}] {name}", unit="episode") as pbar:
        for ep in range(episodes):
            params = standard if ep == 0 else randomized
            t0 = time.perf_counter()
            traj = simulate_lap(track, driver, env_params=params, seed=ep)
            lap = f"{traj.lap_time_s:.3f} s" if traj.completed else traj.reason
            _log(
                f"[{track.name}] {name}: episode {ep + 1}/{episodes} "
                f"({'standard' if ep == 0 else 'randomized'} start): {lap} "
                f"({time.perf_counter() - t0:.1f} s)"
            )
            trajs.append(traj)
            pbar.update(1)
    return trajs


def write_video(path: Path, track, traj: Trajectory, args: EvalArgs) -> dict:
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


def evaluate_track(
    track, specs, learned, args: EvalArgs, folder: Path, vehicle: VehicleParams
) -> dict:
    from f1_env.viz import plots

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
    corners = corner_deltas(
        track,
        runs,
        names[BASELINE],
        plots.corner_windows(track, CORNER_COUNT),
        with_optimal.get(OPTIMAL),
    )

    t0 = time.perf_counter()
    colours = plots.driver_colours(list(with_optimal))
    p = {k: folder / v for k, v in PLOT_FILES.items()}
    plots.gg_diagram(p["gg"], runs, vehicle, colours=colours, title=f"g-g diagram - {track.name}")
    plots.speed_vs_distance(p["speed"], track, with_optimal, profile, colours=colours)
    plots.racing_line(p["racing_line"], track, with_optimal, colours=colours)
    plots.controls_vs_distance(p["controls"], track, runs, max_steer_rad=max_steer, colours=colours)
    plots.gear_rpm_vs_distance(p["gear_rpm"], track, runs, colours=colours)
    plots.time_delta_vs_distance(
        p["time_delta"], track, runs, names[BASELINE], profile, colours=colours
    )
    _log(f"[{track.name}] plots: {time.perf_counter() - t0:.1f} s")

    if args.video:
        for name, traj in runs.items():
            t0 = time.perf_counter()
            video = write_video(folder / f"lap_{name}.mp4", track, traj, args)
            summaries[name]["video"] = video
            _log(
                f"[{track.name}] {name}: video {video['frames']} frames "
                f"({time.perf_counter() - t0:.1f} s)"
            )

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
    _write_text(folder / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    _write_text(folder / "report.md", report_markdown(metrics))
    return metrics


def run(args: EvalArgs) -> int:
    from f1_env.util import jax_runtime

    jax_runtime.run_inline()  # the laps step a jitted core.step from Python, as the env does
    t_start = time.perf_counter()
    for name in args.tracks:
        if not tracks.is_known(name):
            raise UsageError(f"--track {name!r}: unknown track; known: {tracks.known_text()}")
    track_objs = [tracks.get(name) for name in dict.fromkeys(args.tracks)]
    specs, note = resolve_policies(args.policies)
    staging = make_staging(args.out)
    try:
        learned = load_learned(specs, track_objs[0])
        if note:
            print(note, flush=True)
        vehicle = VehicleParams()
        results = []
        for track in track_objs:
            folder = staging / track.name if len(track_objs) > 1 else staging
            results.append(evaluate_track(track, specs, learned, args, folder, vehicle))
        interrupts.raise_if_signalled()
        moved = commit(staging, args.out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    for m in results:
        print_summary(m)
    print(
        f"\nwrote {len(moved)} files to {_display(args.out)}/ in "
        f"{time.perf_counter() - t_start:.0f} s"
    )
    return 0


def main(argv=None) -> int:
    """Exit status: 0 done, 2 bad input, 130 interrupted (SIGINT), 143 terminated (SIGTERM);
    an interrupted or terminated run prints one line and leaves ``--out`` as it was."""
    try:
        with interrupts.signals_raised():
            return run(parse_args(argv))
    except UsageError as exc:
        print(f"evaluate.py: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("evaluate.py: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("evaluate.py: terminated", file=sys.stderr)
        return 143


def console_main() -> None:
    """``evaluate.py`` and the ``f1lap-evaluate`` console script: run, then exit with the
    status. After an interrupt the interpreter's teardown is skipped: JAX's and MuJoCo's
    native threads may be mid-call, and tearing down under them can crash the process."""
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering, before mujoco loads
    jax_cache.enable()
    status = main()
    if status in (130, 143):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    sys.exit(status)
