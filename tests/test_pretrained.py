"""The shipped drivers load and reproduce the result recorded beside them (deterministic env)."""

import json

import numpy as np
import pytest

from agents.drivers import (
    ALGOS,
    PRETRAINED_DIR,
    DriverLoadError,
    load_driver,
    pretrained_path,
    shipped_names,
)
from f1_env.envs.simulate import simulate_lap
from f1_env.track import builtin as tracks


def test_every_algorithm_and_the_scratch_driver_ship():
    assert set(ALGOS) | {"ppo_scratch"} <= set(shipped_names())


@pytest.mark.parametrize("algo", shipped_names())
@pytest.mark.slow
def test_shipped_driver_reproduces_its_recorded_run(algo):
    path = pretrained_path(algo)
    meta = json.loads(path.with_suffix(".json").read_text())
    track = tracks.get("seed_sector")
    driver = load_driver(algo, track)
    run = simulate_lap(track, driver)
    rec = meta["evaluation"]
    assert run.reason == rec["reason"]
    assert run.completed == rec["completed"]
    if rec["completed"]:
        assert run.lap_time_s == pytest.approx(rec["lap_time_s"], abs=0.02)
    else:
        assert run.s_m[-1] == pytest.approx(rec["distance_m"], abs=1.0)
        assert run.time_s[-1] == pytest.approx(rec["time_s"], abs=0.1)


@pytest.mark.slow
def test_shipped_drivers_rank_as_the_readme_says():
    """PPO (commanding the QSS driver) <= 0.98 x the QSS driver, PPO < SAC <= 0.99 x the QSS
    driver < the QSS driver < PPO from a fresh policy, on fresh laps from the standard start;
    and PPO's and SAC's gains over the QSS driver are RL's: their warm start is the QSS driver
    itself."""
    track = tracks.get("seed_sector")
    lap = {}
    for name in ("qss", "ppo", "sac", "ppo_scratch"):
        run = simulate_lap(track, load_driver(name, track))
        assert run.completed, name
        lap[name] = run.lap_time_s
    assert lap["ppo"] <= 0.98 * lap["qss"] < lap["qss"] < lap["ppo_scratch"], lap
    assert lap["ppo"] < lap["sac"] <= 0.99 * lap["qss"], lap
    for name in ("ppo", "sac"):
        meta = json.loads(pretrained_path(name).with_suffix(".json").read_text())
        warm = meta["warm_start"]["standard_start_lap_time_s"]
        assert warm == pytest.approx(lap["qss"], abs=0.02)
        assert warm - meta["evaluation"]["lap_time_s"] >= 0.5 * (lap["qss"] - lap[name])


@pytest.mark.slow
def test_any_track_driver_reproduces_its_record_on_tracks_it_never_trained_on():
    """The driver trained on procedural circuits only: its recorded lap on gp_circuit, and
    completed laps on short_circuit and on Budapest (a real circuit's road, asymmetric and of
    changing width) as its record's table says."""
    from agents.drivers import PRETRAINED_DIR

    meta = json.loads((PRETRAINED_DIR / "ppo_any_track.json").read_text())
    assert meta["track"] == "gp_circuit"
    rec = meta["evaluation"]
    track = tracks.get("gp_circuit")
    run = simulate_lap(track, load_driver("any", track))
    assert run.completed and run.lap_time_s == pytest.approx(rec["lap_time_s"], abs=0.02)
    short = tracks.get("short_circuit")
    row = next(r for r in meta["tracks"]["named"] if r["track"] == "short_circuit")
    assert row["model"]["completed"] == 10
    assert simulate_lap(short, load_driver("any", short)).completed
    budapest = tracks.get("budapest")
    row = next(r for r in meta["tracks"]["named"] if r["track"] == "budapest")
    assert row["model"]["completed"] == 10 and row["gap"] < 0.05
    assert simulate_lap(budapest, load_driver("any", budapest)).completed


ZIPS = sorted(p.stem for p in PRETRAINED_DIR.glob("*.zip"))


def _plain_sb3_laps(stem: str, episodes: int) -> list[float | None]:
    """A new user's loop: plain SB3 and Gymnasium on the env the record names. Episode 0
    from the standard start, episode k from ``reset(seed=k)`` with randomized starts."""
    import gymnasium as gym
    from stable_baselines3 import PPO, SAC

    import f1_env  # noqa: F401  (registers the ids)

    record = json.loads((PRETRAINED_DIR / f"{stem}.json").read_text())
    model = {"ppo": PPO, "sac": SAC}[record["algo"]].load(PRETRAINED_DIR / f"{stem}.zip")
    laps = []
    for ep in range(episodes):
        env = gym.make(record["env_id"], **record["env_kwargs"], randomize_start=ep > 0)
        obs, _ = env.reset(seed=ep)
        while True:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        laps.append(info["lap_time_s"])
    return laps


@pytest.mark.parametrize("stem", ZIPS)
@pytest.mark.slow
def test_shipped_zip_laps_under_plain_sb3_as_evaluate_py_says(stem):
    """Each shipped zip with plain SB3 on its record's env laps seed_sector from 10 starts,
    and its mean lap equals evaluate.py's (``agents.track_evaluation.run_episodes``, the same
    starts) to 1e-3 s."""
    from agents.track_evaluation import run_episodes
    from f1_env.envs import core

    laps = _plain_sb3_laps(stem, 10)
    assert all(lap is not None for lap in laps), laps
    track = tracks.get("seed_sector")
    spec = {"ppo_any_track": "any"}.get(stem, stem.removesuffix("_seed_sector"))
    standard = core.make_params(track)
    randomized = core.make_params(track, randomize_start=True)
    runs = run_episodes(track, load_driver(spec, track), spec, 10, standard, randomized)
    assert all(r.completed for r in runs)
    assert np.mean(laps) == pytest.approx(np.mean([r.lap_time_s for r in runs]), abs=1e-3)


def test_every_shipped_record_names_an_env_that_gymnasium_makes():
    import gymnasium as gym

    import f1_env  # noqa: F401

    for stem in ZIPS:
        record = json.loads((PRETRAINED_DIR / f"{stem}.json").read_text())
        assert record["env_id"] in gym.registry, stem
        spec = gym.spec(record["env_id"])
        assert set(record["env_kwargs"]) <= {"track", "action_repeat"}, stem
        assert spec.id == record["env_id"]


def test_a_model_given_another_env_fails_in_one_line():
    with pytest.raises(DriverLoadError, match="drives F1LapCommands-v0") as err:
        load_driver("ppo", None, env_id="F1Lap-v0")
    assert "\n" not in str(err.value)


def test_a_model_with_a_private_action_map_and_no_env_record_is_refused(tmp_path):
    from agents.drivers import load_model

    model = load_model(pretrained_path("ppo"))
    del model.f1lap_env
    model.f1lap_driver = "qss"
    model.save(tmp_path / "old.zip")
    with pytest.raises(DriverLoadError, match="private action map"):
        load_driver(str(tmp_path / "old.zip"), None)
