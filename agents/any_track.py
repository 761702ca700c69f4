"""``python -m agents.any_track [MODEL]``: a driver against the QSS driver on many tracks.

For each named track (built-in and real circuits) and each of ``--random`` procedural
circuits (seeds ``--first-seed`` ..., roads of ``--widths``; the generalist's training
circuits start at 1 000 000, so seeds below are held out), both drivers run the same
``--starts`` randomized starts (reset keys 0 .. starts-1), deterministic, whole laps in JAX
(:func:`agents.laps.evaluate`; the procedural circuits all in one vmapped program). Prints a
table and writes it to ``--out`` as JSON. ``MODEL`` is an SB3 PPO zip of the JAX backend (a
command policy, or on the raw controls); default: the shipped
``agents/pretrained/ppo_any_track.zip``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from agents import laps
from agents.drivers import GENERALIST_FILE, PRETRAINED_DIR
from f1_env.util import jax_cache

DEFAULT_TRACKS = ("seed_sector", "gp_circuit", "short_circuit", "monza", "spa", "silverstone",
                  "suzuka", "budapest", "spielberg")  # fmt: skip
GENERALIST = PRETRAINED_DIR / GENERALIST_FILE


def _drivers(model_path: Path) -> dict:
    """The model (through the interface of the env it drives) and the QSS driver, as JAX
    policies (:func:`agents.benchmark.resolve`)."""
    from agents import benchmark

    try:
        return {"model": benchmark.resolve(str(model_path)), "qss": benchmark.resolve("qss")}
    except benchmark.UsageError as exc:
        raise SystemExit(f"python -m agents.any_track: error: {exc}") from None


def _laps(driver, params, keys, steps, stacked: bool):
    res = laps.evaluate(driver, params, keys, stacked=stacked, num_steps=steps)
    return res.completed, res.lap_time_s


def _row(name, length_m, done_q, lap_q, done_m, lap_m) -> dict:
    mean = lambda done, lap: float(np.mean(lap[done])) if done.any() else None
    q, m = mean(done_q, lap_q), mean(done_m, lap_m)
    return dict(track=name, length_m=round(float(length_m), 1),
                qss_driver=dict(completed=int(done_q.sum()), mean_lap_s=q),
                model=dict(completed=int(done_m.sum()), mean_lap_s=m),
                gap=None if (q is None or m is None) else m / q - 1.0)  # fmt: skip


def evaluate(
    model_path: Path, track_names, random_seeds, starts: int, widths: str = "uniform"
) -> dict:
    from f1_env.envs import core, rollout
    from f1_env.track import builtin as tracks
    from f1_env.track.procedural import random_track

    pol = _drivers(model_path)
    keys = range(starts)
    rows = []
    for name in track_names:
        track = tracks.get(name)
        params = core.make_params(track, randomize_start=True)
        steps = rollout.max_steps(params)
        res = {k: _laps(pol[k], params, keys, steps, False) for k in pol}
        rows.append(_row(name, track.length_m, *res["qss"], *res["model"]))
        print(_line(rows[-1]), flush=True)
    random_rows = []
    if random_seeds:
        circuits = [random_track(s, n_points=7001, widths=widths) for s in random_seeds]
        params = core.make_params_set(circuits, randomize_start=True)
        steps = max(rollout.max_steps(core.params_of(params, k)) for k in range(len(circuits)))
        res = {k: _laps(pol[k], params, keys, steps, True) for k in pol}
        for i, (seed, c) in enumerate(zip(random_seeds, circuits)):
            random_rows.append(
                _row(
                    f"random_{seed}",
                    c.length_m,
                    res["qss"][0][i],
                    res["qss"][1][i],
                    res["model"][0][i],
                    res["model"][1][i],
                )
            )
    return dict(
        model=str(model_path),
        starts=starts,
        random_widths=widths,
        tracks=rows,
        random=_random_summary(random_rows, starts),
        random_tracks=random_rows,
    )


def _random_summary(rows, starts) -> dict | None:
    if not rows:
        return None
    gaps = np.array([r["gap"] for r in rows if r["gap"] is not None])
    return dict(circuits=len(rows),
                model_all_completed=sum(r["model"]["completed"] == starts for r in rows),
                qss_driver_all_completed=sum(r["qss_driver"]["completed"] == starts
                                             for r in rows),
                median_gap=float(np.median(gaps)) if gaps.size else None,
                worst_gap=float(gaps.max()) if gaps.size else None,
                best_gap=float(gaps.min()) if gaps.size else None,
                within_5_percent=int(np.sum(gaps <= 0.05)))  # fmt: skip


def _line(r) -> str:
    fmt = lambda d: (
        ("-" if d["mean_lap_s"] is None else f"{d['mean_lap_s']:.3f} s") + (f" ({d['completed']})")
    )
    gap = "" if r["gap"] is None else f"{100 * r['gap']:+.2f} %"
    return f"{r['track']:>14} {r['length_m'] / 1000:5.2f} km  QSS driver {fmt(r['qss_driver'])}" \
           f"  model {fmt(r['model'])}  {gap}"  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m agents.any_track",
                                 description=__doc__.split("\n")[0])  # fmt: skip
    ap.add_argument("model", nargs="?", type=Path, default=GENERALIST)
    ap.add_argument("--track", action="append", help="named track (repeatable; default: all "
                    "built-in and real circuits)")  # fmt: skip
    ap.add_argument("--random", type=int, default=100, help="procedural circuits (default 100)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--widths", choices=("uniform", "varying"), default="uniform",
                    help="the procedural circuits' roads (random_track's widths)")  # fmt: skip
    ap.add_argument("--starts", type=int, default=10, help="randomized starts per track")
    ap.add_argument("--out", type=Path, default=None, help="write the table as JSON here")
    a = ap.parse_args(argv)
    if not a.model.is_file():
        ap.error(f"no model file at {a.model}")
    if a.random < 0 or a.starts < 1 or a.first_seed < 0:
        ap.error("--random >= 0, --starts >= 1 and --first-seed >= 0")
    from f1_env.track import builtin as tracks

    names = a.track or list(DEFAULT_TRACKS)
    unknown = [n for n in names if not tracks.is_known(n)]
    if unknown:
        ap.error(f"unknown track(s) {', '.join(unknown)}; known: {tracks.known_text()}")
    seeds = list(range(a.first_seed, a.first_seed + a.random))
    out = evaluate(a.model, names, seeds, a.starts, a.widths)
    summary = out["random"]
    if summary:
        print(
            f"{summary['circuits']} procedural circuits ({a.widths} widths, seeds {a.first_seed}-"
            f"{a.first_seed + a.random - 1}): model {summary['model_all_completed']} and QSS "
            f"driver {summary['qss_driver_all_completed']} complete every start; gap to the QSS "
            f"driver median {100 * summary['median_gap']:+.2f} %, worst "
            f"{100 * summary['worst_gap']:+.2f} %, {summary['within_5_percent']} within 5 %"
        )
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(out, indent=2, default=lambda x: None if (
            isinstance(x, float) and math.isnan(x)) else x) + "\n")  # fmt: skip
    return 0


if __name__ == "__main__":
    jax_cache.enable()
    sys.exit(main())
