"""Minimum-time laps (f1_env.ocp) on every built-in track, against the QSS reference.

    python benchmarks/optimal_lap.py              # default meshes and their halving; ~15 min cold
    python benchmarks/optimal_lap.py --no-cache   # solve everything again (solve times)

Prints one table: per track and model (``axle``: the environment's bicycle; ``point_mass``: the
g-g circle), the OCP lap time on its default mesh, the QSS reference lap time and the gain, the lap
time on the halved mesh and the change, IPOPT's status, iterations and solve time; and
for the axle model the re-simulation of the OCP controls on the environment's physics
(:func:`f1_env.ocp.resimulate`): open loop, how far the car holds the OCP's line (within
0.5 m) and its time there against the OCP's; with the tracking LQR, its first-sector and lap
times against the OCP's, with the largest line error and the RMS steer correction of each.

Solve times include the JAX compilation of the collocation kernels (about 20 s per process,
model and track grid padded to a power of two); results come from the cache
(:func:`f1_env.ocp.cache_dir`) unless ``--no-cache``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import f1_env.ocp as optimal
from f1_env.envs import core
from f1_env.reference import qss
from f1_env.track import builtin as tracks


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--no-cache", action="store_true", help="solve again, do not read the cache")
    p.add_argument(
        "--ds",
        type=float,
        default=None,
        help="mesh spacing [m] (default: optimal.DEFAULT_DS_M, 5 axle, 2.5 point mass)",
    )
    p.add_argument("--track", action="append", default=[], help="track (default: all)")
    a = p.parse_args(argv)
    cache = not a.no_cache
    rows = []
    for name in a.track or tracks.names():
        track = tracks.get(name)
        for model in optimal.MODELS:
            ref = float(qss.lap_time(track, model=model))
            t0 = time.perf_counter()
            ds = a.ds or optimal.DEFAULT_DS_M[model]
            lap = optimal.min_time_lap(track, model=model, ds_m=ds, cache=cache)
            wall = time.perf_counter() - t0
            half = optimal.min_time_lap(track, model=model, ds_m=ds / 2, cache=cache)
            row = dict(track=name, model=model, qss=ref, lap=lap, half=half, wall=wall)
            if model == "axle" and lap.converged:
                row.update(_replays(lap, track))
            rows.append(row)
            _print_row(row)
    return 0


def _replays(lap, track):
    """Open-loop and tracking replays of the OCP on the environment's physics."""
    end = track.length_m / core.NUM_SECTORS
    run = optimal.resimulate(lap, track)
    off = np.nonzero(np.abs(run["line_error_m"]) > 0.5)[0]  # where it leaves the OCP's line
    i = int(off[0]) if off.size else run["s_m"].size - 1
    out = dict(
        held_s=float(run["s_m"][i]),
        held_env=float(run["t"][i]),
        held_ocp=float(lap.time_at(run["s_m"][i])),
        s1_ocp=float(lap.time_at(end)),
    )
    s1 = optimal.resimulate(lap, track, until_s_m=end, tracking=True)
    in_s1 = s1["s_m"] <= end
    out.update(
        s1_env=s1["time_s"],
        s1_line=float(np.max(np.abs(s1["line_error_m"][in_s1]))),
        s1_steer=float(np.sqrt(np.mean(s1["steer_correction_rad"][in_s1] ** 2))),
    )
    whole = optimal.resimulate(lap, track, tracking=True)
    on_lap = whole["s_m"] <= track.length_m
    out.update(
        lap_env=whole["time_s"],
        lap_line=float(np.max(np.abs(whole["line_error_m"][on_lap]))),
        lap_steer=float(np.sqrt(np.mean(whole["steer_correction_rad"][on_lap] ** 2))),
    )
    return out


def _print_row(r):
    lap, half = r["lap"], r["half"]
    f = lambda x: "-" if x is None else f"{x:.3f}"
    gain = None if lap.lap_time_s is None else 100 * (lap.lap_time_s - r["qss"]) / r["qss"]
    change = (
        None
        if lap.lap_time_s is None or half.lap_time_s is None
        else 100 * (half.lap_time_s - lap.lap_time_s) / lap.lap_time_s
    )
    resim = ""
    if "s1_ocp" in r:
        pct = lambda x, ref: "did not reach it" if x is None else f"{100 * (x - ref) / ref:+.3f} %"
        resim = (
            f"\n    open loop: on the line (< 0.5 m) to s = {r['held_s']:.0f} m, "
            f"{r['held_env']:.3f} s vs OCP {r['held_ocp']:.3f} s "
            f"({pct(r['held_env'], r['held_ocp'])})"
            f"\n    tracking LQR: S1 {f(r['s1_env'])} s vs OCP {r['s1_ocp']:.3f} s "
            f"({pct(r['s1_env'], r['s1_ocp'])}), line error <= {r['s1_line']:.3f} m, "
            f"steer correction {1e3 * r['s1_steer']:.2f} mrad RMS; lap {f(r['lap_env'])} s "
            f"({pct(r['lap_env'], lap.lap_time_s)}), line error <= {r['lap_line']:.3f} m, "
            f"steer correction {1e3 * r['lap_steer']:.2f} mrad RMS"
        )
    print(
        f"{r['track']:<14} {r['model']:<10} OCP {f(lap.lap_time_s)} s  QSS {r['qss']:.3f} s "
        f"({'-' if gain is None else f'{gain:+.2f} %'})  mesh/2 {f(half.lap_time_s)} s "
        f"({'-' if change is None else f'{change:+.4f} %'})  {lap.status}, "
        f"{lap.iterations} it, {lap.solve_time_s:.1f} s solve, {r['wall']:.1f} s here" + resim,
        flush=True,
    )


if __name__ == "__main__":
    raise SystemExit(main())
