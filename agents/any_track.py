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

import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

from agents import arguments, laps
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
        raise UsageError(str(exc)) from None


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


class UsageError(ValueError):
    """Bad command-line input: one line on stderr, exit status 2."""


@dataclasses.dataclass(frozen=True)
class AnyTrackArgs:
    """The command line of ``python -m agents.any_track`` (:func:`agents.arguments.parse`)."""

    model: Path = dataclasses.field(
        default=GENERALIST,
        metadata=dict(
            help="an SB3 PPO zip (default: the shipped any-track driver)", positional=True
        ),
    )
    tracks: tuple[str, ...] = dataclasses.field(
        default=(),
        metadata=dict(
            help=f"named track (repeatable; default: {', '.join(DEFAULT_TRACKS)})",
            flag="--track",
            action="append",
            metavar="TRACK",
        ),
    )
    random: int = dataclasses.field(default=100, metadata=dict(help="procedural circuits"))
    first_seed: int = dataclasses.field(
        default=0, metadata=dict(help="seed of the first procedural circuit")
    )
    widths: str = dataclasses.field(
        default="uniform",
        metadata=dict(
            help="the procedural circuits' roads (random_track's widths)",
            choices=("uniform", "varying"),
        ),
    )
    starts: int = dataclasses.field(default=10, metadata=dict(help="randomized starts per track"))
    out: Path | None = dataclasses.field(
        default=None, metadata=dict(help="write the table as JSON here")
    )


def parse_args(argv=None) -> AnyTrackArgs:
    from f1_env.track import builtin as tracks

    a = arguments.parse(
        AnyTrackArgs, argv, prog="python -m agents.any_track",
        description=__doc__.split("\n")[0], error=UsageError,
    )  # fmt: skip
    if not a.model.is_file():
        raise UsageError(f"no model file at {a.model}")
    if a.random < 0 or a.starts < 1 or a.first_seed < 0:
        raise UsageError("--random >= 0, --starts >= 1 and --first-seed >= 0")
    unknown = [n for n in a.tracks if not tracks.is_known(n)]
    if unknown:
        raise UsageError(f"unknown track(s) {', '.join(unknown)}; known: {tracks.known_text()}")
    return a


def main(argv=None) -> int:
    try:
        a = parse_args(argv)
        seeds = list(range(a.first_seed, a.first_seed + a.random))
        out = evaluate(a.model, a.tracks or list(DEFAULT_TRACKS), seeds, a.starts, a.widths)
    except UsageError as exc:
        print(f"python -m agents.any_track: error: {exc}", file=sys.stderr)
        return 2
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
