"""Minimum-time laps (f1_env.optimal) on every built-in track, against the QSS reference.

    python benchmarks/optimal_lap.py              # 5 m mesh and its halving; ~15 min cold
    python benchmarks/optimal_lap.py --no-cache   # solve everything again (solve times)

Prints one table: per track and model (``axle``: the environment's bicycle; ``point_mass``: the
g-g circle), the OCP lap time at a 5 m mesh, the QSS reference lap time and the gain, the lap
time on the halved mesh (2.5 m) and the change, IPOPT's status, iterations and solve time; and
for the axle model the open-loop re-simulation of the OCP controls on the environment's physics
(:func:`f1_env.optimal.resimulate`) over the first sector: its time against the OCP's.

Solve times include the JAX compilation of the collocation kernels (about 20 s per process and
model); results come from the cache (:func:`f1_env.optimal.cache_dir`) unless ``--no-cache``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from f1_env import core, optimal, qss, tracks


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--no-cache", action="store_true", help="solve again, do not read the cache")
    p.add_argument("--ds", type=float, default=5.0, help="mesh spacing [m] (default 5)")
    p.add_argument("--track", action="append", default=[], help="track (default: all)")
    a = p.parse_args(argv)
    cache = not a.no_cache
    rows = []
    for name in a.track or tracks.names():
        track = tracks.get(name)
        for model in optimal.MODELS:
            ref = float(qss.lap_time(track, model=model))
            t0 = time.perf_counter()
            lap = optimal.min_time_lap(track, model=model, ds_m=a.ds, cache=cache)
            wall = time.perf_counter() - t0
            half = optimal.min_time_lap(track, model=model, ds_m=a.ds / 2, cache=cache)
            row = dict(track=name, model=model, qss=ref, lap=lap, half=half, wall=wall)
            if model == "axle" and lap.converged:
                end = track.length_m / core.NUM_SECTORS
                run = optimal.resimulate(lap, track, until_s_m=end)
                row.update(s1_ocp=float(lap.time_at(end)), s1_env=run["time_s"])
                # Where the open-loop car is still on the OCP's line (within 0.5 m).
                off = np.nonzero(np.abs(run["line_error_m"]) > 0.5)[0]
                i = int(off[0]) if off.size else run["s_m"].size - 1
                row.update(held_s=float(run["s_m"][i]), held_env=float(run["t"][i]),
                           held_ocp=float(lap.time_at(run["s_m"][i])))
            rows.append(row)
            _print_row(row)
    return 0


def _print_row(r):
    lap, half = r["lap"], r["half"]
    f = lambda x: "-" if x is None else f"{x:.3f}"
    gain = None if lap.lap_time_s is None else 100 * (lap.lap_time_s - r["qss"]) / r["qss"]
    change = (None if lap.lap_time_s is None or half.lap_time_s is None
              else 100 * (half.lap_time_s - lap.lap_time_s) / lap.lap_time_s)
    resim = ""
    if "s1_ocp" in r:
        err = (None if r["s1_env"] is None
               else 100 * (r["s1_env"] - r["s1_ocp"]) / r["s1_ocp"])
        held = 100 * (r["held_env"] - r["held_ocp"]) / r["held_ocp"]
        resim = (f"  S1 OCP {r['s1_ocp']:.3f} s, env open-loop {f(r['s1_env'])} s "
                 f"({'did not reach the end' if err is None else f'{err:+.3f} %'}); on the line "
                 f"(< 0.5 m) to s = {r['held_s']:.0f} m: {r['held_env']:.3f} s vs "
                 f"{r['held_ocp']:.3f} s ({held:+.3f} %)")
    print(f"{r['track']:<14} {r['model']:<10} OCP {f(lap.lap_time_s)} s  QSS {r['qss']:.3f} s "
          f"({'-' if gain is None else f'{gain:+.2f} %'})  mesh/2 {f(half.lap_time_s)} s "
          f"({'-' if change is None else f'{change:+.4f} %'})  {lap.status}, "
          f"{lap.iterations} it, {lap.solve_time_s:.1f} s solve, {r['wall']:.1f} s here"
          + resim, flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
