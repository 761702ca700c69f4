"""Ship a trained driver: ``python -m agents.ship RUN_DIR`` copies the run's best model to
``agents/pretrained/{algo}_{track}.zip`` and writes beside it the JSON record that
``tests/test_pretrained.py`` checks: the run's config, seed, steps and wall time (``run.json``),
and the evaluation the model reaches now — the standard-start lap (deterministic, what the test
reproduces) and ``--episodes`` randomized starts (seeds 0..N-1, which no training evaluation
used; training evaluates on seeds from 1 000 000).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from agents.learned import PRETRAINED_DIR, load_model
from f1_env.atomic import replacing


def standard_lap(track, model) -> dict:
    from agents.learned import LearnedDriver
    from f1_env import qss
    from f1_env.simulate import simulate_lap

    run = simulate_lap(track, LearnedDriver(model, "shipped", Path()))
    return {"note": "standard start, deterministic policy, 50 Hz control, 200 Hz physics",
            "completed": bool(run.completed), "reason": run.reason,
            "lap_time_s": float(run.lap_time_s) if run.completed else None,
            "distance_m": float(run.s_m[-1]), "time_s": float(run.time_s[-1]),
            "qss_lap_time_s": float(qss.lap_time(track))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m agents.ship", description=__doc__.split("\n")[0])
    ap.add_argument("run_dir", type=Path, help="a train.py --out directory")
    ap.add_argument("--model", default="best_model.zip", help="model file in RUN_DIR to ship")
    ap.add_argument("--episodes", type=int, default=10, help="randomized-start episodes")
    ap.add_argument("--summary", default="", help="one-paragraph description for the record")
    a = ap.parse_args(argv)
    run = json.loads((a.run_dir / "run.json").read_text())
    algo, track_name = run["args"]["algo"], run["args"]["track"]

    from agents.training import evaluate_laps
    from f1_env import tracks
    from f1_env.env import F1LapEnv

    model = load_model(a.run_dir / a.model, algo)
    track = tracks.get(track_name)
    lap = standard_lap(track, model)
    ev = evaluate_laps(model, F1LapEnv(track, randomize_start=True), a.episodes, seed=0)
    lap["randomized_starts"] = {"seeds": list(range(a.episodes)),
                                "completion_rate": ev.completion_rate,
                                "mean_lap_time_s": ev.mean_lap_time_s,
                                "best_lap_time_s": ev.best_lap_time_s, "reasons": ev.reasons}
    best = run.get("best_evaluation") or {}
    record = {"algo": algo, "track": track_name, "model": f"{algo}_{track_name}.zip",
              "training": {"summary": a.summary, "seed": run["seed"],
                           "shipped_model": a.model,
                           "shipped_timesteps": best.get("timesteps") if a.model == "best_model.zip"
                           else run["timesteps"],
                           "total_timesteps": run["timesteps"],
                           "wall_time_s": run["wall_time_s"]
                           + (run.get("warm_start") or {}).get("wall_time_s", 0.0)},
              "source_run": run, "evaluation": lap}
    dest = PRETRAINED_DIR / record["model"]
    with replacing(dest, ".zip") as tmp:
        shutil.copyfile(a.run_dir / a.model, tmp)
    with replacing(dest.with_suffix(".json"), ".json") as tmp:
        Path(tmp).write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps({"shipped": str(dest), "evaluation": lap}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
