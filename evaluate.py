"""Evaluate F1Lap drivers against the clock and the QSS reference: metrics, plots and videos.

Usage::

    python evaluate.py              # QSS + shipped PPO on seed_sector -> results/
    python evaluate.py --policy sac --policy runs/x.zip --track gp_circuit --episodes 3
    python evaluate.py --no-video --out /tmp/eval
    python evaluate.py --no-optimal            # skip the minimum-time (OCP) lap

Every driver (``--policy``: ``qss``, ``ppo``, ``sac`` -- the shipped drivers in
``agents/pretrained/`` -- or a stable-baselines3 model ``.zip``) drives ``--episodes`` laps of
every ``--track`` with its deterministic policy: episode 0 from the standard start, episodes
1..N-1 from randomized starts (``core.make_params(..., randomize_start=True)``, seed = episode
index), the same starts for every driver. The QSS driver is always evaluated too: it is the
baseline of the gaps and of the time-delta plot. With no ``--policy`` the drivers are ``qss``
and the shipped ``ppo`` (``qss`` alone, with a note, while no PPO driver is shipped).

The **optimal** row is the minimum-time lap of the same car from the same start
(:func:`f1_env.optimal.min_time_lap`, mesh ``--optimal-ds`` metres), using the whole width of
the track: the bound for the drivers (a local optimum of the discretised problem); every driver
gets its gap to it. OCP results are cached on disk
(:func:`f1_env.optimal.cache_dir`, ``$F1LAP_CACHE_DIR`` overrides), so only the first run per
track and car pays for the solve (about a minute on seed_sector). A failed or unconverged solve
is reported (status in ``metrics.json`` and ``report.md``) and the evaluation goes on without it.

Output (in ``--out``, default ``results/``; one subfolder per track when there are several):

* ``metrics.json``, ``report.md`` (tables and the plots embedded by relative path);
* ``gg.png``, ``speed.png``, ``racing_line.png``, ``controls.png``, ``gear_rpm.png``,
  ``time_delta.png`` (first episode of every driver; :mod:`f1_env.plots`);
* ``lap_<driver>.mp4``: the first episode, MuJoCo chase camera (:mod:`f1_env.render`), time
  compressed by ``--time-scale`` (sim seconds per video second). ``--no-video`` skips it.

Everything is written to a temporary folder beside ``--out`` and moved into place file by file
(``os.replace``) only once all of it is done, so a failed run leaves ``--out`` as it was (files
of earlier runs that this run does not write again are left alone). Bad
input (unknown policy or track, missing or corrupt model, unwritable ``--out``, bad numbers)
prints one line on stderr and exits with status 2; Ctrl-C (SIGINT) or SIGTERM ends the run
with one line and status 130 / 143, the temporary folder removed.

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

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco (the renderer)

import argparse
import dataclasses
import json
import math
import re
import shutil
import signal
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from agents.learned import DriverLoadError, load_driver, pretrained_path
from f1_env.envs import core
from f1_env.envs.simulate import Trajectory, simulate_lap
from f1_env.physics.params import VehicleParams
from f1_env.track import builtin as tracks
from f1_env.util import progress
from f1_env.util.atomic import replacing

DEFAULT_OUT = Path("results")
DEFAULT_TRACK = "seed_sector"
BASELINE = "qss"
OPTIMAL = "optimal (OCP)"  # the minimum-time lap in the plots (no driver name has spaces)
FULL_PEDAL = 0.99  # a pedal at or above this counts as on its upper rail
STEER_SATURATED = 0.99  # |steer| at or above this fraction of the lock counts as saturated
STEER_DEADBAND = 0.01  # steer within this fraction of the lock around zero has no sign
PLOT_FILES = {"gg": "gg.png", "speed": "speed.png", "racing_line": "racing_line.png",
              "controls": "controls.png", "gear_rpm": "gear_rpm.png",
              "time_delta": "time_delta.png"}


class UsageError(Exception):
    """Bad command-line input: reported as one line on stderr, exit status 2."""


# ----------------------------------------------------------------------------------------------
# Arguments


@dataclasses.dataclass(frozen=True)
class EvalArgs:
    """What to evaluate and where to write it."""

    policies: tuple[str, ...]  # driver specs as given (empty: the defaults)
    tracks: tuple[str, ...]  # track names (f1_env.tracks)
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
    p = _Parser(prog="evaluate.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", action="append", default=[], metavar="SPEC",
                   help="qss, ppo, sac or a model .zip path; repeatable (default: qss and the "
                        "shipped ppo)")
    p.add_argument("--track", action="append", default=[], metavar="NAME",
                   help=f"track name, repeatable (default: {DEFAULT_TRACK}; known: "
                        f"{', '.join(tracks.names())})")
    p.add_argument("--episodes", type=_positive(int), default=5,
                   help="episodes per driver and track (default: 5)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default: "
                   "results/)")
    p.add_argument("--video", action=argparse.BooleanOptionalAction, default=True,
                   help="write lap_<driver>.mp4 (default: yes)")
    p.add_argument("--time-scale", type=_positive(float), default=2.0,
                   help="sim seconds per video second (default: 2)")
    p.add_argument("--video-fps", type=_positive(float), default=30.0,
                   help="video frame rate (default: 30)")
    p.add_argument("--max-video-s", type=_positive(float), default=None,
                   help="cap on the video length in seconds of video (default: whole lap)")
    p.add_argument("--video-size", type=_size, default=(640, 480), metavar="WxH",
                   help="video frame size in pixels (default: 640x480)")
    p.add_argument("--optimal", action=argparse.BooleanOptionalAction, default=True,
                   help="add the minimum-time (OCP) lap and every driver's gap to it (default: "
                        "yes; cached after the first solve)")
    p.add_argument("--optimal-ds", type=_positive(float), default=5.0, metavar="M",
                   help="mesh spacing of the OCP in metres (default: 5)")
    a = p.parse_args(argv)
    if not 0.5 <= a.optimal_ds <= 50.0:
        raise UsageError(f"argument --optimal-ds: must be in [0.5, 50] m, got {a.optimal_ds!r}")
    return EvalArgs(policies=tuple(a.policy), tracks=tuple(a.track) or (DEFAULT_TRACK,),
                    episodes=a.episodes, out=a.out, video=a.video, time_scale=a.time_scale,
                    video_fps=a.video_fps, max_video_s=a.max_video_s, video_size=a.video_size,
                    optimal=a.optimal, optimal_ds_m=a.optimal_ds)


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
        return self.driver.predict(observation, state=state, episode_start=episode_start,
                                   deterministic=deterministic)


def _check_spaces(driver, spec: str) -> None:
    model = getattr(driver, "model", None)
    if model is None:
        return
    obs = getattr(model.observation_space, "shape", None)
    act = getattr(model.action_space, "shape", None)
    if obs != (core.OBS_SIZE,) or act != (3,):
        raise UsageError(f"policy {spec!r}: model expects observations {obs} and actions {act}, "
                         f"F1Lap-v0 has ({core.OBS_SIZE},) and (3,)")


def resolve_policies(specs: tuple[str, ...]) -> tuple[list[str], str | None]:
    """The driver specs to run (the QSS baseline first, no repeats) and a note, if any."""
    note = None
    if not specs:
        specs = (BASELINE, "ppo")
        if not pretrained_path("ppo").is_file():
            specs = (BASELINE,)
            note = (f"note: no shipped PPO driver at {_display(pretrained_path('ppo'))}; "
                    "evaluating the QSS driver only")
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


# ----------------------------------------------------------------------------------------------
# Metrics


def _mean(x) -> float | None:
    x = np.asarray(x, float)
    return float(x.mean()) if x.size else None


def episode_metrics(traj: Trajectory, track, max_steer_rad: float) -> dict:
    """Diagnostics of one episode (see the module docstring)."""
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
        "steer_saturation_fraction": _mean(np.abs(steer) >= STEER_SATURATED * max_steer_rad)
        or 0.0,
        "steer_sign_changes_per_s": flips / duration if duration > 0 else 0.0,
        "gears_used": sorted({int(g) for g in np.asarray(traj.gear)}),
    }


def driver_summary(spec: str, episodes: list[dict]) -> dict:
    """Summary over a driver's episodes (gaps are filled in by :func:`add_gaps`)."""
    done = [e for e in episodes if e["completed"] and e["lap_time_s"] is not None]
    laps = np.array([e["lap_time_s"] for e in done], float)
    sectors = np.array([e["sector_times_s"] for e in done if len(e["sector_times_s"]) ==
                        core.NUM_SECTORS], float).reshape(-1, core.NUM_SECTORS)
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


def add_gaps(drivers: dict[str, dict], baseline: str, ref_lap_s: float,
             optimal_lap_s: float | None = None) -> None:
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
    return {"converged": bool(ok), "status": lap.status,
            "lap_time_s": float(lap.lap_time_s) if ok else None,
            "sector_times_s": lap.sector_times_s(core.NUM_SECTORS) if ok else None,
            "top_speed_mps": float(speed.max()) if ok else None,
            "min_speed_mps": float(speed.min()) if ok else None,
            "gap_to_qss_reference_s": gap,
            "gap_to_qss_reference_pct": None if gap is None else 100.0 * gap / ref_lap_s,
            "model": lap.model, "ds_m": float(lap.options["ds_m"]),
            "num_intervals": int(lap.num_intervals), "iterations": int(lap.iterations),
            "solve_time_s": float(lap.solve_time_s)}


def optimal_failure(status: str, ds_m: float) -> dict:
    """The ``optimal`` entry when the OCP could not even be set up (bad input, solver error)."""
    return {"converged": False, "status": status, "lap_time_s": None, "sector_times_s": None,
            "top_speed_mps": None, "min_speed_mps": None, "gap_to_qss_reference_s": None,
            "gap_to_qss_reference_pct": None, "model": "axle", "ds_m": float(ds_m),
            "num_intervals": None, "iterations": None, "solve_time_s": None}


def optimal_trajectory(lap, track) -> Trajectory:
    """An :class:`f1_env.optimal.OptimalLap` as a recorded run, for the distance plots."""
    s = np.asarray(lap.s_m, float)
    x, y, yaw = track.to_world(s, lap.n_m, lap.heading_error_rad)
    zeros = np.zeros_like(s)
    sectors = lap.sector_times_s(core.NUM_SECTORS)
    return Trajectory(
        track_name=track.name, completed=True, lap_time_s=float(lap.lap_time_s),
        lap_times_s=[float(lap.lap_time_s)], sector_times_s=sectors,
        qss_lap_time_s=float(lap.qss_lap_time_s), reason="lap_completed",
        time_s=np.asarray(lap.time_s, float), s_m=s, n_m=np.asarray(lap.n_m, float),
        heading_error_rad=np.asarray(lap.heading_error_rad, float),
        speed_mps=np.asarray(lap.speed_mps, float), vx_mps=np.asarray(lap.vx_mps, float),
        vy_mps=np.asarray(lap.vy_mps, float), yaw_rate_radps=np.asarray(lap.yaw_rate_radps, float),
        ax_mps2=zeros, ay_mps2=zeros, steer_rad=np.asarray(lap.steer_rad, float),
        throttle=np.asarray(lap.throttle, float), brake=np.asarray(lap.brake, float),
        gear=np.asarray(lap.gear), engine_rpm=zeros, slip_ratio_rear=zeros, reward=zeros[1:],
        x_m=np.asarray(x, float), y_m=np.asarray(y, float), yaw_rad=np.asarray(yaw, float))


def solve_optimal(track, vehicle: VehicleParams, ds_m: float):
    """(OptimalLap or None, status line): the OCP lap, from the cache when it is there."""
    from f1_env import ocp as optimal

    t0 = time.perf_counter()
    _log(f"[{track.name}] optimal: the minimum-time lap (from the cache, or a solve of a few "
         f"minutes)")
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


def reference_metrics(track, profile) -> dict:
    bounds = track.length_m * np.arange(0, core.NUM_SECTORS + 1) / core.NUM_SECTORS
    times = np.interp(bounds, np.asarray(profile.s_m), np.asarray(profile.time_s))
    speed = np.asarray(profile.speed_mps, float)
    return {"lap_time_s": float(profile.lap_time_s),
            "sector_times_s": [float(x) for x in np.diff(times)],
            "top_speed_mps": float(speed.max()), "min_speed_mps": float(speed.min())}


# ----------------------------------------------------------------------------------------------
# Report


def _f(x, fmt="{:.3f}", none="-"):
    return none if x is None else fmt.format(x)


def _gap(s, pct):
    return "-" if s is None else f"{s:+.3f} s ({pct:+.2f} %)"


def unfinished(d: dict) -> str:
    """How the episodes that did not finish ended, e.g. ``"off track x2"`` (or ``""``)."""
    reasons = [e["reason"] for e in d["per_episode"] if not e["completed"]]
    return ", ".join(f"{r.replace('_', ' ')} x{reasons.count(r)}" for r in dict.fromkeys(reasons))


def report_markdown(m: dict) -> str:
    ref = m["qss_reference"]
    kmh = 3.6
    lines = [
        f"# F1Lap evaluation: {m['track']}",
        "",
        f"Track `{m['track']}`: {m['track_length_m']:.0f} m, "
        f"{'closed circuit' if m['closed'] else 'open sector'}. "
        f"{m['episodes']} episode(s) per driver: episode 0 from the standard start, the rest "
        f"from randomized starts (the same for every driver). Deterministic policies, "
        f"{m['control_hz']:.0f} Hz control.",
        "",
        f"**QSS reference lap: {ref['lap_time_s']:.3f} s** (sectors "
        + " / ".join(f"{x:.3f}" for x in ref["sector_times_s"])
        + f" s; {ref['top_speed_mps'] * kmh:.1f} km/h top, {ref['min_speed_mps'] * kmh:.1f} "
        "km/h minimum).",
        "",
        "## Lap times",
        "",
        "| Driver | Completed | Lap time mean [s] | Best [s] | Gap to QSS driver | "
        "Gap to QSS reference | Gap to optimum | S1 / S2 / S3 mean [s] | Unfinished |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    opt = m.get("optimal")
    if opt is not None and opt["converged"]:
        lines.append(
            f"| **optimal** (OCP) | - | {opt['lap_time_s']:.3f} | {opt['lap_time_s']:.3f} | - | "
            f"{_gap(opt['gap_to_qss_reference_s'], opt['gap_to_qss_reference_pct'])} | - | "
            + " / ".join(f"{x:.3f}" for x in opt["sector_times_s"]) + " | - |")
    for name, d in m["drivers"].items():
        sectors = ("-" if d["sector_times_mean_s"] is None
                   else " / ".join(f"{x:.3f}" for x in d["sector_times_mean_s"]))
        done = round(d["completion_rate"] * d["episodes"])
        lines.append(
            f"| {name} | {done}/{d['episodes']} ({100 * d['completion_rate']:.0f} %) | "
            f"{_f(d['lap_time_mean_s'])} | {_f(d['lap_time_best_s'])} | "
            f"{_gap(d['gap_to_qss_driver_s'], d['gap_to_qss_driver_pct'])} | "
            f"{_gap(d['gap_to_qss_reference_s'], d['gap_to_qss_reference_pct'])} | "
            f"{_gap(d['gap_to_optimal_s'], d['gap_to_optimal_pct'])} | {sectors} | "
            f"{unfinished(d) or '-'} |")
    lines += [
        "",
        "## Driving",
        "",
        "| Driver | Top speed [km/h] | Min speed [km/h] | Off track [s] | Full throttle | "
        "Full brake | Steer at lock | Steer sign changes [1/s] | Gears used |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for name, d in m["drivers"].items():
        lines.append(
            f"| {name} | {d['top_speed_mps'] * kmh:.1f} | {d['min_speed_mps'] * kmh:.1f} | "
            f"{d['time_off_track_s']:.2f} | {100 * d['throttle_full_fraction']:.1f} % | "
            f"{100 * d['brake_full_fraction']:.1f} % | "
            f"{100 * d['steer_saturation_fraction']:.1f} % | "
            f"{d['steer_sign_changes_per_s']:.2f} | "
            f"{', '.join(str(g) for g in d['gears_used'])} |")
    lines += [
        "",
        "Full throttle / brake: fraction of control steps with the pedal at >= 99 %. Steer at "
        "lock: |steer| >= 99 % of the steering lock. Off track: time with the car's centre "
        "beyond a track edge. Means over episodes; gaps compare mean lap times.",
        "",
    ]
    if opt is not None:
        if opt["converged"]:
            lines += [
                f"Optimal: the minimum-time lap of the same car from the same start "
                f"(`f1_env.optimal`, direct collocation on the environment's vehicle equations, "
                f"{opt['num_intervals']} intervals of {opt['ds_m']:g} m, IPOPT: {opt['status']}, "
                f"{opt['iterations']} iterations, {opt['solve_time_s']:.0f} s). It uses the whole "
                f"width of the track: a bound for the drivers (a local optimum of the discretised "
                f"problem).", ""]
        else:
            lines += [f"**Optimal lap not available**: the minimum-time problem did not solve "
                      f"({opt['status']}); no gaps to the optimum.", ""]
    videos = [(n, d["video"]) for n, d in m["drivers"].items() if d["video"]]
    if videos:
        lines += ["## Videos (first episode)", ""]
        for name, v in videos:
            lines.append(f"- [{v['file']}]({v['file']}): {name}, {v['frames']} frames at "
                         f"{v['fps']:g} fps, {v['time_scale']:g}x real time")
        lines.append("")
    captions = {"speed": "Speed vs distance", "time_delta": "Time delta to the QSS driver",
                "racing_line": "Racing line", "gg": "g-g diagram",
                "controls": "Controls", "gear_rpm": "Gear and engine speed"}
    lines += ["## Plots (first episode)", ""]
    for key, caption in captions.items():
        lines += [f"### {caption}", "", f"![{caption}]({m['plots'][key]})", ""]
    return "\n".join(lines)


def print_summary(m: dict) -> None:
    ref = m["qss_reference"]["lap_time_s"]
    print(f"\n{m['track']}: QSS reference lap {ref:.3f} s, {m['episodes']} episode(s) per driver")
    header = f"{'driver':<16} {'lap time [s]':>12} {'best [s]':>9} {'gap to qss':>20} " \
             f"{'completed':>10}  unfinished"
    print(header)
    print("-" * len(header))
    for name, d in m["drivers"].items():
        gap = "-" if d["gap_to_qss_driver_s"] is None else \
            f"{d['gap_to_qss_driver_s']:+.3f} s ({d['gap_to_qss_driver_pct']:+.2f} %)"
        done = f"{round(d['completion_rate'] * d['episodes'])}/{d['episodes']}"
        print(f"{name:<16} {_f(d['lap_time_mean_s']):>12} {_f(d['lap_time_best_s']):>9} "
              f"{gap:>20} {done:>10}  {unfinished(d) or '-'}")
    opt = m.get("optimal")
    if opt is not None:
        if opt["converged"]:
            print(f"{'optimal (OCP)':<16} {opt['lap_time_s']:>12.3f} {opt['lap_time_s']:>9.3f} "
                  f"{'-':>20} {'-':>10}  -")
            for name, d in m["drivers"].items():
                if d["gap_to_optimal_s"] is not None:
                    print(f"  {name}: {d['gap_to_optimal_s']:+.3f} s "
                          f"({d['gap_to_optimal_pct']:+.2f} %) to the optimum")
        else:
            print(f"{'optimal (OCP)':<16} not available: {opt['status']}")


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
    files = sorted((p for p in staging.rglob("*") if p.is_file()),
                   key=lambda p: (p.suffix in (".json", ".md"), str(p)))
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
            _log(f"[{track.name}] {name}: episode {ep + 1}/{episodes} "
                 f"({'standard' if ep == 0 else 'randomized'} start): {lap} "
                 f"({time.perf_counter() - t0:.1f} s)")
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
        track, traj.time_s, traj.x_m, traj.y_m, traj.yaw_rad, traj.steer_rad, traj.speed_mps,
        traj.gear, fps=args.video_fps, time_scale=args.time_scale, width=width, height=height,
        max_frames=max_frames)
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
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called",
                                category=RuntimeWarning)
        with progress.bar(total=total, desc=f"[{track.name}] {path.name}", unit="frame") as pbar:
            render.write_mp4(path, counted(pbar), fps=args.video_fps)
    return {"file": path.name, "frames": count[0], "fps": args.video_fps,
            "time_scale": args.time_scale, "width": width, "height": height}


def evaluate_track(track, specs, learned, args: EvalArgs, folder: Path,
                   vehicle: VehicleParams) -> dict:
    from f1_env.viz import plots

    folder.mkdir(parents=True, exist_ok=True)
    qss_driver = load_driver(BASELINE, track, vehicle)
    drivers = {spec: (_SteppedDriver(qss_driver) if spec == BASELINE else learned[spec])
               for spec in specs}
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
        opt = (optimal_metrics(opt_lap, ref["lap_time_s"]) if opt_lap is not None
               else optimal_failure(status, args.optimal_ds_m))
    optimal_s = opt["lap_time_s"] if opt is not None else None
    add_gaps(summaries, names[BASELINE], ref["lap_time_s"], optimal_s)
    # The distance plots show the optimal lap beside the drivers.
    with_optimal = dict(runs)
    if optimal_s is not None:
        with_optimal[OPTIMAL] = optimal_trajectory(opt_lap, track)

    t0 = time.perf_counter()
    colours = plots.driver_colours(list(with_optimal))
    p = {k: folder / v for k, v in PLOT_FILES.items()}
    plots.gg_diagram(p["gg"], runs, vehicle, colours=colours,
                     title=f"g-g diagram - {track.name}")
    plots.speed_vs_distance(p["speed"], track, with_optimal, profile, colours=colours)
    plots.racing_line(p["racing_line"], track, with_optimal, colours=colours)
    plots.controls_vs_distance(p["controls"], track, runs, max_steer_rad=max_steer,
                               colours=colours)
    plots.gear_rpm_vs_distance(p["gear_rpm"], track, runs, colours=colours)
    plots.time_delta_vs_distance(p["time_delta"], track, runs, names[BASELINE], profile,
                                 colours=colours)
    _log(f"[{track.name}] plots: {time.perf_counter() - t0:.1f} s")

    if args.video:
        for name, traj in runs.items():
            t0 = time.perf_counter()
            video = write_video(folder / f"lap_{name}.mp4", track, traj, args)
            summaries[name]["video"] = video
            _log(f"[{track.name}] {name}: video {video['frames']} frames "
                 f"({time.perf_counter() - t0:.1f} s)")

    metrics = {
        "track": track.name, "track_length_m": float(track.length_m),
        "closed": bool(track.closed), "episodes": args.episodes,
        "control_hz": round(1.0 / float(standard.control_dt_s), 6), "baseline_driver":
        names[BASELINE], "qss_reference": ref, "plots": dict(PLOT_FILES), "optimal": opt,
        "drivers": summaries,
    }
    _write_text(folder / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    _write_text(folder / "report.md", report_markdown(metrics))
    return metrics


def run(args: EvalArgs) -> int:
    t_start = time.perf_counter()
    for name in args.tracks:
        if name not in tracks.names():
            raise UsageError(f"--track {name!r}: unknown track; known: "
                             f"{', '.join(tracks.names())}")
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
        moved = commit(staging, args.out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    for m in results:
        print_summary(m)
    print(f"\nwrote {len(moved)} files to {_display(args.out)}/ in "
          f"{time.perf_counter() - t_start:.0f} s")
    return 0


class Terminated(BaseException):
    """SIGTERM, raised like KeyboardInterrupt so that every ``finally`` runs (the staging
    folder is removed) and no ``except Exception`` swallows it."""


def _on_sigterm(signum, frame):
    raise Terminated()


def main(argv=None) -> int:
    """Exit status: 0 done, 2 bad input, 130 interrupted (SIGINT), 143 terminated (SIGTERM);
    an interrupted or terminated run prints one line and leaves ``--out`` as it was."""
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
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
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    status = main()
    if status in (130, 143):
        # Skip the interpreter's teardown: JAX's and MuJoCo's native threads may be mid-call
        # after an interrupt, and tearing down under them can crash the process.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    sys.exit(status)
