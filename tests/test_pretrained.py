"""The shipped drivers load and reproduce the result recorded beside them (deterministic env)."""

import json

import pytest

from agents.learned import ALGOS, load_driver, pretrained_path, shipped_names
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
    from agents.learned import PRETRAINED_DIR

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
