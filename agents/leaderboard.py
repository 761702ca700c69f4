"""The leaderboard of the F1Lap benchmark: ``docs/leaderboard.md`` and the README's results
table, made from the shipped results in ``docs/leaderboard.json``
(``f1lap-benchmark --leaderboard``)."""

from __future__ import annotations

import json
from pathlib import Path

from agents import benchmark

ROOT = Path(__file__).resolve().parent.parent
LEADERBOARD_JSON = ROOT / "docs" / "leaderboard.json"
LEADERBOARD_MD = ROOT / "docs" / "leaderboard.md"
README = ROOT / "README.md"
TABLE_START, TABLE_END = "<!-- results-table:start -->", "<!-- results-table:end -->"


def with_optimal(res: dict, optimal: dict[str, float]) -> dict:
    """``res`` with its gaps to the optimal lap from ``optimal`` (the shipped laps now)."""
    rows = []
    for r in res["tracks"]:
        opt = optimal.get(r["track"])
        done = r["completed"] == r["starts"] and r["mean_lap_time_s"] is not None
        gap = 100.0 * (r["mean_lap_time_s"] / opt - 1.0) if opt is not None and done else None
        rows.append(dict(r, optimal_lap_time_s=opt, gap_to_optimal_pct=gap))
    return dict(res, tracks=rows, summary=benchmark.summarize(rows))


def write() -> None:
    """docs/leaderboard.md and the README's results table, from docs/leaderboard.json (the
    gaps to the optimal lap from the shipped optimal laps)."""
    try:
        results = json.loads(LEADERBOARD_JSON.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise benchmark.UsageError(f"{LEADERBOARD_JSON}: {exc}") from None
    optimal = benchmark.load_optimal()
    results = [with_optimal(r, optimal) for r in results]
    LEADERBOARD_MD.write_text(page(results))
    text = README.read_text()
    a, b = text.index(TABLE_START) + len(TABLE_START), text.index(TABLE_END)
    README.write_text(text[:a] + "\n" + benchmark.table(results) + text[b:])


def page(results: list[dict]) -> str:
    """``docs/leaderboard.md``."""
    from f1_env.track import builtin as tracks

    n_real = len(tracks.circuit_names())
    suite, n_builtin, n_procedural = (
        benchmark.SUITE,
        len(benchmark.BUILTIN),
        len(benchmark.PROCEDURAL),
    )
    rows = benchmark.table(results)
    tracks_md = "\n".join(
        f"| {r['driver']} | "
        + " | ".join(
            "—"
            if t["mean_lap_time_s"] is None or t["completed"] < t["starts"]
            else f"{t['mean_lap_time_s']:.3f}"
            for t in r["tracks"]
        )
        + " |"
        for r in results
    )
    names = [t["track"] for t in results[0]["tracks"]] if results else []
    head = "| driver | " + " | ".join(names) + " |\n|---|" + "---:|" * len(names) + "\n"
    return f"""# Leaderboard: {suite}

Every driver over the same suite (`agents/benchmark.py`): the {n_builtin} built-in tracks,
the {n_real} real circuits and {n_procedural} procedural circuits that no training set of the
project holds, three randomized starts each (`reset(seed=k)`, k = 0, 1, 2), each driver on the
env its zip records. The QSS driver is the baseline of the gaps; the optimal lap is the
minimum-time lap of the same car (`agents/benchmark_optimal.json`; tracks without a converged
solve have no gap to it). Made by `f1lap-benchmark --policy NAME` and, for this page and the
README's table, `f1lap-benchmark --leaderboard` from `docs/leaderboard.json`.

{rows}
Gaps are means over the tracks where the gap exists: to the QSS driver where both complete
every start, to the optimal lap where the driver completes every start and the track has an
optimal lap. The training budget is the shipped model's (env steps to the model shipped, wall
time of the run on a 2-core CPU unless its record says otherwise).

## Mean lap time per track [s] (— : not every start completed)

{head}{tracks_md}

## Adding a driver

1. Save it as an SB3 PPO or SAC zip (`MlpPolicy`) that records the env it drives:
   `agents.drivers.save_with_env(model, path, env_id, env_kwargs)` (a model trained on plain
   `F1Lap-v0` needs nothing).
2. `f1lap-benchmark --policy path/to/model.zip --out results/benchmark` (a few minutes;
   progress is shown) writes `NAME.json` and the row `NAME.md`.
3. Add the JSON object to `docs/leaderboard.json` with its training budget (env steps, wall
   time, machine), then `f1lap-benchmark --leaderboard`.
"""
