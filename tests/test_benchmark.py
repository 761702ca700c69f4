"""The benchmark command: its protocol against a plain Gymnasium loop, its records, its errors,
and the leaderboard and README table made from the shipped results."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents import benchmark

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "agents.benchmark", *map(str, args)],
        capture_output=True, text=True, cwd=ROOT, timeout=300,
    )  # fmt: skip


@pytest.mark.parametrize(
    ("args", "named"),
    [
        ((), "--policy"),
        (("--policy", "nope"), "'nope'"),
        (("--policy", "qss", "--tracks", "nowhere"), "nowhere"),
        (("--policy", "qss", "--tracks", "seed_sector", "--out", "/proc/x"), "/proc/x"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, named):
    proc = _cli(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and named in lines[0], proc.stderr


def test_the_suite_is_the_documented_one():
    from f1_env.track import builtin as tracks

    names = benchmark.suite_tracks()
    assert len(names) == len(set(names)) == 3 + len(tracks.circuit_names()) + 4
    pools = {f"random_{i}" for i in range(32)}  # the env's track="random" pool
    assert not pools & set(names)
    assert all(int(n.split("_")[1]) < 1_000_000 for n in benchmark.PROCEDURAL)  # any-track's


@pytest.mark.slow
def test_a_driver_scores_as_a_plain_gymnasium_loop_on_its_env(tmp_path):
    """The shipped PPO through the benchmark (its policy in JAX, the functional core) against
    plain SB3 on ``gymnasium.make(env_id, randomize_start=True)`` from ``reset(seed=k)``:
    the same laps to 1e-3 s; the QSS driver's own gap is zero."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    import f1_env  # noqa: F401
    from agents.drivers import pretrained_path

    assert benchmark.main(["--policy", "qss", "--policy", "ppo", "--tracks", "seed_sector",
                           "--out", str(tmp_path)]) == 0  # fmt: skip
    res = json.loads((tmp_path / "ppo.json").read_text())
    qss = json.loads((tmp_path / "qss.json").read_text())
    row = res["tracks"][0]
    assert res["env_id"] == "F1LapCommands-v0" and res["complete_suite"] is False
    assert qss["tracks"][0]["gap_to_qss_driver_pct"] == 0.0
    model = PPO.load(pretrained_path("ppo"))
    laps = []
    env = gym.make(res["env_id"], track="seed_sector", randomize_start=True)
    for k in benchmark.STARTS:
        obs, _ = env.reset(seed=k)  # a seeded reset starts where a fresh env's does
        while True:
            obs, _, terminated, truncated, info = env.step(
                model.predict(obs, deterministic=True)[0]
            )
            if terminated or truncated:
                break
        laps.append(info["lap_time_s"])
    env.close()
    np.testing.assert_allclose(row["lap_times_s"], laps, atol=1e-3)
    assert row["gap_to_qss_driver_pct"] == pytest.approx(
        100 * (np.mean(laps) / qss["tracks"][0]["mean_lap_time_s"] - 1), abs=0.01
    )
    assert (tmp_path / "ppo.md").read_text().count("\n| ppo |") == 1


def test_the_leaderboard_and_the_readme_table_are_made_from_the_shipped_results():
    from agents import leaderboard

    results = json.loads(leaderboard.LEADERBOARD_JSON.read_text())
    optimal = benchmark.load_optimal()
    results = [leaderboard.with_optimal(r, optimal) for r in results]
    assert {r["driver"] for r in results} >= {"qss", "ppo", "sac", "ppo_scratch", "ppo_any_track"}
    assert all(r["complete_suite"] and r["suite"] == benchmark.SUITE for r in results)
    assert leaderboard.LEADERBOARD_MD.read_text() == leaderboard.page(results)
    readme = leaderboard.README.read_text()
    block = readme.split(leaderboard.TABLE_START)[1].split(leaderboard.TABLE_END)[0]
    assert block.strip() == benchmark.table(results).strip()


def test_the_shipped_optimal_laps_bound_the_qss_driver():
    """Every valid optimal lap is faster than the QSS driver's laps on its track (and than
    its own QSS reference): a bound, not a guess."""
    from agents import leaderboard

    rows = json.loads(benchmark.OPTIMAL_FILE.read_text())["tracks"]
    qss = next(
        r for r in json.loads(leaderboard.LEADERBOARD_JSON.read_text()) if r["driver"] == "qss"
    )
    qss_laps = {t["track"]: t["mean_lap_time_s"] for t in qss["tracks"]}
    valid = [r for r in rows if r["valid"]]
    assert {r["track"] for r in valid} >= set(benchmark.BUILTIN)
    for r in valid:
        assert r["lap_time_s"] < r["qss_lap_time_s"], r
        if qss_laps.get(r["track"]) is not None:
            assert r["lap_time_s"] < qss_laps[r["track"]], r
