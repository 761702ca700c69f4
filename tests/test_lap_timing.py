"""Lap and sector timing at the finish line, on every track length.

The sector boundaries are ``finish * k / N``; in float32 ``finish * N / N`` need not round back
to ``finish``, and progress is clipped at ``finish``, so the last boundary must be the finish
itself or a completed lap loses its last split (and its lap time). Tested as a property over
thousands of lengths (one step across the finish, vmapped), and with whole laps of the QSS
driver on circles and on closed CSV tracks of several shapes and lengths.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import f1_env
from f1_env.envs import core, packed, simulate
from f1_env.envs.gym_env import F1LapEnv
from f1_env.envs.qss_driver import QSSDriver
from f1_env.track import Track

CIRCLE_POINTS = 600  # every circle's grid: one compiled step and QSS reference for all


def _circle(radius_m: float) -> Track:
    length = 2 * math.pi * radius_m
    s = np.linspace(0.0, length, 9)
    return Track.from_curvature(
        s,
        np.full(s.shape, 1 / radius_m),
        8.0,
        True,
        name=f"circle_{radius_m:g}",
        ds_m=length / (CIRCLE_POINTS - 1),
    )


class _Stepped:
    """A driver seen only through ``predict``: ``simulate_lap`` steps the module-level jitted
    core with it, compiled once for tracks of one grid size, where a driver with
    ``jax_policy`` gets a lap program compiled for it alone."""

    def __init__(self, driver):
        self.predict = driver.predict


@pytest.fixture(scope="module")
def circle_params():
    return core.make_params(_circle(60.0), laps=3)


def _float32_lengths(n: int, seed: int = 0) -> np.ndarray:
    """``n`` random track lengths [m] in float32, 300 m to 8 km."""
    return np.random.default_rng(seed).uniform(300.0, 8000.0, n).astype(np.float32)


@pytest.mark.parametrize("laps", [1, 2, 3])
@pytest.mark.slow
def test_one_step_across_the_finish_records_the_last_split_for_any_length(circle_params, laps):
    ep = dataclasses.replace(circle_params, laps=laps)
    lengths = _float32_lengths(4000, seed=laps)
    n = laps * core.NUM_SECTORS
    finish32 = lengths * np.float32(laps)
    naive = finish32[:, None] * np.arange(1, n + 1, dtype=np.float32) / np.float32(n)
    # The property bites: for many of these lengths the naive last boundary misses the finish.
    assert np.sum(naive[:, -1] > finish32) > 100

    _, state0 = core.reset(jax.random.PRNGKey(0), ep)

    def one(length):
        params = dataclasses.replace(ep, track=dataclasses.replace(ep.track, length_m=length))
        finish = length * laps
        before = jnp.arange(1, n, dtype=length.dtype)  # splits of the sectors already run
        splits = state0.split_times_s.at[:-1].set(before)
        veh = dataclasses.replace(state0.vehicle, s_m=finish - 0.3)  # 0.3 m to go at ~60 m/s
        state = dataclasses.replace(
            state0, vehicle=veh, split_times_s=splits, time_s=jnp.asarray(float(n), length.dtype)
        )
        _, new, _, term, _, info = core.step(None, state, jnp.array([0.0, 1.0, -1.0]), params)
        return new.split_times_s, term, info["reason"], info["time_s"]

    splits, term, reason, t_end = jax.jit(jax.vmap(one))(jnp.asarray(lengths))
    splits, t_end = np.asarray(splits), np.asarray(t_end)
    assert np.all(np.asarray(term)) and np.all(np.asarray(reason) == core.LAP_COMPLETED)
    assert np.all(splits >= 0), f"{np.sum(np.any(splits < 0, axis=1))} lengths lost a split"
    np.testing.assert_array_equal(splits[:, -1], t_end)
    for row in splits[:50]:
        lap_times, sectors = simulate.lap_results(row, laps)
        assert len(lap_times) == laps and len(sectors) == n


@pytest.mark.parametrize("radius_m", [60.0, 61.7, 95.0])
@pytest.mark.slow
def test_qss_driver_laps_of_a_circle_have_a_lap_time_and_three_sectors(radius_m):
    track = _circle(radius_m)
    assert track.s_m.size == CIRCLE_POINTS
    traj = f1_env.simulate_lap(track, _Stepped(QSSDriver(track)))
    assert traj.completed, traj.reason
    assert traj.lap_time_s is not None and traj.lap_time_s > 0
    assert len(traj.sector_times_s) == core.NUM_SECTORS
    assert sum(traj.sector_times_s) == pytest.approx(traj.lap_time_s, rel=1e-6)


def _closed_csv(path, xy, half_width_m=5.0):
    lines = ["# x_m,y_m,w_tr_right_m,w_tr_left_m"]
    lines += [f"{x:.4f},{y:.4f},{half_width_m},{half_width_m}" for x, y in xy]
    path.write_text("\n".join(lines) + "\n")
    return path


def _stadium(straight_m, radius_m, step_m=5.0):
    """Points round a stadium (two straights, two half circles), anticlockwise."""
    pts = []
    for x in np.arange(0.0, straight_m, step_m):
        pts.append((x, 0.0))
    for a in np.arange(0.0, math.pi, step_m / radius_m):
        pts.append((straight_m + radius_m * math.sin(a), radius_m * (1 - math.cos(a))))
    for x in np.arange(straight_m, 0.0, -step_m):
        pts.append((x, 2 * radius_m))
    for a in np.arange(0.0, math.pi, step_m / radius_m):
        pts.append((-radius_m * math.sin(a), radius_m * (1 + math.cos(a))))
    return pts


@pytest.mark.parametrize("straight_m,radius_m", [(400.0, 60.0), (733.0, 85.0), (1210.0, 110.0)])
@pytest.mark.slow
def test_closed_csv_tracks_complete_with_a_lap_time_in_the_env(tmp_path, straight_m, radius_m):
    track = Track.from_csv(_closed_csv(tmp_path / "stadium.csv", _stadium(straight_m, radius_m)))
    env = F1LapEnv(track=track)
    driver = QSSDriver(track)
    obs, _ = env.reset(seed=0)
    for _ in range(20_000):
        action, _ = driver.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    assert info["reason"] == "lap_completed"
    assert info["lap_time_s"] == pytest.approx(info["time_s"])
    assert len(info["sector_times_s"]) == core.NUM_SECTORS


def test_episode_info_without_a_recorded_lap_end_has_no_lap_time(circle_params):
    """A completed reason with splits missing (old state) must not raise."""
    info = packed.episode_info(np.full(9, -1.0), core.LAP_COMPLETED, circle_params)
    assert info["lap_time_s"] is None and info["lap_times_s"] == []
