"""Ship a trained driver: ``python -m agents.ship RUN_DIR`` copies the run's best model to
``agents/pretrained/{algo}_{track}.zip`` and writes beside it the JSON record that
``tests/test_pretrained.py`` checks: the run's config, seed, steps and wall time (``run.json``),
and the evaluation the model reaches now — the standard-start lap (deterministic, what the test
reproduces) and ``--episodes`` randomized starts (seeds 0..N-1, which no training evaluation
used; training evaluates on seeds from 1 000 000).

``python -m agents.ship --refresh`` re-evaluates the drivers already shipped (after a change to
the physics) and rewrites the ``evaluation`` of their records; the rest of a record is kept.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import sys
from pathlib import Path

from agents import arguments
from agents.drivers import PRETRAINED_DIR, load_model, read_env_record
from f1_env.util import jax_cache
from f1_env.util.atomic import replacing


def evaluation(track_name: str, model, episodes: int) -> dict:
    """The record's ``evaluation``: the standard-start lap and ``episodes`` randomized starts
    (:func:`agents.laps.evaluate`, the model through the interface of the env its zip
    records)."""
    from agents import laps
    from agents.drivers import LearnedDriver
    from f1_env.envs import core
    from f1_env.reference import qss
    from f1_env.track import builtin as tracks

    track = tracks.get(track_name)
    driver = LearnedDriver(model, "shipped", Path("shipped.zip"))
    (run,) = laps.evaluate(driver, core.make_params(track), [0], track=track, record=True).runs
    lap = {
        "note": "standard start, deterministic policy, 50 Hz control, 200 Hz physics",
        "completed": bool(run.completed),
        "reason": run.reason,
        "lap_time_s": float(run.lap_time_s) if run.completed else None,
        "distance_m": float(run.s_m[-1]),
        "time_s": float(run.time_s[-1]),
        "qss_lap_time_s": float(qss.lap_time(track)),
    }
    randomized = core.make_params(track, randomize_start=True)
    ev = laps.LapEvaluation.of(laps.evaluate(driver, randomized, range(episodes), track=track))
    lap["randomized_starts"] = {
        "seeds": list(range(episodes)),
        "completion_rate": ev.completion_rate,
        "mean_lap_time_s": ev.mean_lap_time_s,
        "best_lap_time_s": ev.best_lap_time_s,
        "reasons": ev.reasons,
    }
    return lap


def config_of(run: dict) -> str | None:
    """The run's hyperparameter file, as the repository names it (``agents/configs/NAME.yaml``)
    when it lies there."""
    config = run.get("config") or run.get("args", {}).get("config")
    if config is None:
        return None
    root = PRETRAINED_DIR.parents[1]
    try:
        return str(Path(config).resolve().relative_to(root))
    except ValueError:
        return str(config)


def env_record_of(model) -> dict:
    """The record's ``env_id`` and ``env_kwargs``: the env the model's zip names."""
    return read_env_record(model, Path("shipped.zip"))


def refresh(episodes: int) -> int:
    """Re-evaluate every shipped driver and rewrite the evaluation in its record."""
    for path in sorted(PRETRAINED_DIR.glob("*.json")):
        record = json.loads(path.read_text())
        model = load_model(PRETRAINED_DIR / record["model"], record["algo"])
        record["evaluation"] = evaluation(record["track"], model, episodes)
        with replacing(path, ".json") as tmp:
            Path(tmp).write_text(json.dumps(record, indent=2) + "\n")
        print(json.dumps({"refreshed": str(path), "evaluation": record["evaluation"]}, indent=2))
    return 0


class UsageError(ValueError):
    """Bad command-line input: one line on stderr, exit status 2."""


def _is_name(value: str) -> bool:
    return value.replace("_", "").isalnum() and value.islower()


@dataclasses.dataclass(frozen=True)
class ShipArgs:
    """The command line of ``python -m agents.ship`` (:func:`agents.arguments.parse`)."""

    run_dir: Path | None = dataclasses.field(
        default=None, metadata=dict(help="a train.py --out directory", positional=True)
    )
    model: str = dataclasses.field(
        default="best_model.zip", metadata=dict(help="model file in RUN_DIR to ship")
    )
    episodes: int = dataclasses.field(default=10, metadata=dict(help="randomized-start episodes"))
    summary: str = dataclasses.field(
        default="", metadata=dict(help="one-paragraph description for the record")
    )
    name: str | None = dataclasses.field(
        default=None,
        metadata=dict(help="shipped name (default: ALGO); the files are NAME_TRACK.zip/.json"),
    )
    stem: str | None = dataclasses.field(
        default=None,
        metadata=dict(
            help="file name of the shipped model and record instead of NAME_TRACK (e.g. "
            "ppo_any_track)"
        ),
    )
    refresh: bool = dataclasses.field(
        default=False, metadata=dict(help="re-evaluate the shipped drivers instead (no RUN_DIR)")
    )


def parse_args(argv=None) -> ShipArgs:
    a = arguments.parse(
        ShipArgs, argv, prog="python -m agents.ship", description=__doc__.split("\n")[0],
        error=UsageError,
    )  # fmt: skip
    if a.refresh == (a.run_dir is not None):
        raise UsageError("give RUN_DIR or --refresh (one of them)")
    if a.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {a.episodes}")
    for flag, value in (("--name", a.name), ("--stem", a.stem)):
        if value is not None and not _is_name(value):
            raise UsageError(f"{flag} {value!r}: lower-case letters, digits and '_' only")
    return a


def main(argv=None) -> int:
    try:
        a = parse_args(argv)
    except UsageError as exc:
        print(f"python -m agents.ship: error: {exc}", file=sys.stderr)
        return 2
    if a.refresh:
        return refresh(a.episodes)
    return ship(a)


def ship(a: ShipArgs) -> int:
    """Copy ``a.run_dir``'s model into agents/pretrained/ and write its record."""
    run = json.loads((a.run_dir / "run.json").read_text())
    algo, track_name = run["args"]["algo"], run["args"]["track"]
    model = load_model(a.run_dir / a.model, algo)
    lap = evaluation(track_name, model, a.episodes)
    best = run.get("best_evaluation") or {}
    name = a.name or algo
    record = {
        "algo": algo,
        "track": track_name,
        "model": f"{a.stem or f'{name}_{track_name}'}.zip",
        "training": {
            "summary": a.summary,
            "seed": run["seed"],
            "shipped_model": a.model,
            "shipped_timesteps": best.get("timesteps")
            if a.model == "best_model.zip"
            else run["timesteps"],
            "total_timesteps": run["timesteps"],
            "wall_time_s": run["wall_time_s"]
            + (run.get("warm_start") or {}).get("wall_time_s", 0.0),
        },
        **env_record_of(model),
        "config": config_of(run),
        "source_run": run,
        "evaluation": lap,
    }
    dest = PRETRAINED_DIR / record["model"]
    with replacing(dest, ".zip") as tmp:
        shutil.copyfile(a.run_dir / a.model, tmp)
    with replacing(dest.with_suffix(".json"), ".json") as tmp:
        Path(tmp).write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps({"shipped": str(dest), "evaluation": lap}, indent=2))
    return 0


if __name__ == "__main__":
    jax_cache.enable()
    sys.exit(main())
