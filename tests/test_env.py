"""Tests of the Gymnasium adapters over the functional core (F1Lap-v0 and its batched version).

Layers: the API checkers (Gymnasium, SB3) and registration; determinism for a given seed;
pickling; the reward against its parts and against the QSS reference over a whole lap; the
batched env against single envs step for step across autoresets; a seeded stress test of
adversarial inputs on every built-in track; bad input at the boundary; SB3 training; rendering.

Every jitted env costs a compile of a few seconds, so envs are module-scoped fixtures, built once
(per track where the test runs on every track).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

import collections
import copy
import pickle
import re
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import f1_env
from f1_env.envs import core
from f1_env.envs.gym_env import F1LapEnv
from f1_env.envs.qss_driver import QSSDriver
from f1_env.envs.vector_env import F1LapVectorEnv, info_at
from f1_env.track import builtin as tracks

TRACKS = tracks.names()
BATCH = 256  # envs in the stress batch; x STRESS_STEPS >= 100 000 env-steps per track
STRESS_STEPS = 400
STANDING_BATCH = 32
CHECKED_SUBENVS = (0, 1, BATCH - 1)  # sub-envs replayed by a single env
REWARD_PARTS_QSS = {"reward_ref_time", "reward_time", "reward_crash"}
REWARD_PARTS_PROGRESS = {"reward_progress", "reward_crash"}
END_KEYS = {"lap_completed", "lap_time_s", "lap_times_s", "sector_times_s", "qss_lap_time_s"}


# --------------------------------------------------------------------------------------------
# helpers


def random_actions(seed: int, shape, low=-1.0, high=1.0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(low, high, (*shape, 3)).astype(np.float32)


def drive(env, actions):
    """Step ``env`` from its current state through ``actions``, resetting (unseeded) at each
    episode end. Returns (observations after each step, rewards, episode-ended flags)."""
    obs, rewards, ends = [], [], []
    for a in actions:
        o, r, term, trunc, _ = env.step(a)
        if term or trunc:
            o, _ = env.reset()
        obs.append(o)
        rewards.append(r)
        ends.append(term or trunc)
    return np.array(obs), np.array(rewards), np.array(ends)


def rollout(env, actions, seed):
    obs0, _ = env.reset(seed=seed)
    obs, rewards, ends = drive(env, actions)
    return np.concatenate([obs0[None], obs]), rewards, ends


def reward_parts(info) -> dict[str, float]:
    return {k: v for k, v in info.items() if k.startswith("reward_")}


def adversarial_actions(seed: int, steps: int, n: int) -> np.ndarray:
    """(steps, n, 3) actions for a batch of cars driven at full speed: random actions and
    blocks meant to break the physics, one kind per env (env i gets kind i % 8)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1.0, 1.0, (steps, n, 3))
    k = np.arange(steps)[:, None]
    kind = np.arange(n) % 8
    side = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    onset = rng.integers(0, steps // 2, n)  # when a block starts
    after = k >= onset
    blocks = {
        # 0: uniform random
        1: (np.sign(a[..., 0]), np.sign(a[..., 1]), np.sign(a[..., 2])),  # bang-bang
        # full throttle straight, then full lock at full throttle (top-speed lock-up)
        2: (np.where(after, side, 0.0), 1.0, -1.0),
        3: (0.2 * a[..., 0], 1.0, 1.0),  # throttle and brake together
        4: (side * rng.uniform(0.3, 1.0, n), 1.0, -1.0),  # constant steer at full power: spin
        5: (
            np.where(after, a[..., 0], 0.0),
            np.where(after, a[..., 1], -1.0),
            np.where(after, a[..., 2], 1.0),
        ),  # brake to a stop, then random
        6: tuple(4.0 * a[..., j] for j in range(3)),  # out of range (clipped inside)
        # slalom: full-lock reversals every few steps at full throttle
        7: (side * np.sign(np.sin(2 * np.pi * k / rng.choice([4, 10, 25], n)) + 1e-9), 1.0, -1.0),
    }
    for g, (steer, throttle, brake) in blocks.items():
        m = kind == g
        a[:, m, 0] = np.broadcast_to(steer, (steps, n))[:, m]
        a[:, m, 1] = np.broadcast_to(throttle, (steps, n))[:, m]
        a[:, m, 2] = np.broadcast_to(brake, (steps, n))[:, m]
    return a.astype(np.float32)


def standing_actions(seed: int, steps: int, n: int) -> np.ndarray:
    """(steps, n, 3) actions for cars that start at rest; kinds 0 and 1 never move."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1.0, 1.0, (steps, n, 3))
    kind = np.arange(n) % 8
    side = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    blocks = {
        0: (0.0, -1.0, -1.0),  # sit: no pedals
        1: (0.0, -1.0, 1.0),  # sit on the brakes
        2: (0.0, 1.0, -1.0),  # full-throttle launch (wheelspin)
        3: (side, 1.0, -1.0),  # launch at full lock
        4: (side, -1.0, -1.0),  # full lock at rest
        5: (a[..., 0], a[..., 1], a[..., 2]),  # random
        6: (0.0, 1.0, 1.0),  # both pedals at rest
        7: (0.0, -0.98, -1.0),  # creep: 1 % throttle
    }
    for g, (steer, throttle, brake) in blocks.items():
        m = kind == g
        a[:, m, 0] = np.broadcast_to(steer, (steps, n))[:, m]
        a[:, m, 1] = np.broadcast_to(throttle, (steps, n))[:, m]
        a[:, m, 2] = np.broadcast_to(brake, (steps, n))[:, m]
    return a.astype(np.float32)


def run_checked(venv, actions, seed) -> collections.Counter:
    """Step a batched env through ``actions`` asserting the per-step invariants; returns the
    count of episode-end reasons."""
    obs, _ = venv.reset(seed=seed)
    assert np.all(np.isfinite(obs))
    reasons = collections.Counter()
    for a in actions:
        obs, rew, term, trunc, info = venv.step(a)
        assert obs.dtype == np.float32 and obs.shape == venv.observation_space.shape
        assert np.all(np.isfinite(obs)), "non-finite observation"
        assert np.all(np.isfinite(rew)), "non-finite reward"
        assert np.all(np.abs(obs) <= core.OBS_BOUND)
        assert not np.any(term & trunc)
        done = term | trunc
        code = info["reason"]
        np.testing.assert_array_equal(code != core.RUNNING, done)
        assert np.all(code[trunc] == core.TIME_LIMIT) and np.all(code[term] != core.TIME_LIMIT)
        if not done.any():
            assert "final_obs" not in info
            continue
        np.testing.assert_array_equal(info["_final_obs"], done)
        np.testing.assert_array_equal(info["_final_info"], done)
        assert np.all(np.isfinite(info["final_obs"][done]))
        for i in np.flatnonzero(done):
            reason = core.REASONS[code[i]]
            end = info_at(info["final_info"], i)
            assert END_KEYS <= end.keys()
            assert end["lap_completed"] == (reason == "lap_completed")
            assert all(np.isfinite(end["sector_times_s"]))
            if reason == "non_finite":
                assert "error" in end
            reasons[reason] += 1
    return reasons


# --------------------------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope="module")
def wrapped_env():
    env = gymnasium.make("F1Lap-v0")
    yield env
    env.close()


@pytest.fixture(scope="module")
def env(wrapped_env):
    """The default F1Lap-v0 (seed_sector), unwrapped."""
    return wrapped_env.unwrapped


@pytest.fixture(scope="module", params=TRACKS)
def track_name(request):
    return request.param


@pytest.fixture(scope="module")
def rand_env(track_name):
    return F1LapEnv(track=track_name, randomize_start=True)


@pytest.fixture(scope="module")
def batch_env(track_name):
    venv = gymnasium.make_vec(
        "F1Lap-v0",
        num_envs=BATCH,
        vectorization_mode="vector_entry_point",
        track=track_name,
        randomize_start=True,
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    assert isinstance(venv, F1LapVectorEnv)
    yield venv
    venv.close()


@pytest.fixture(scope="module")
def driver(env):
    return QSSDriver(env.track)


@pytest.fixture(scope="module")
def qss_traj(env, driver):
    """simulate_lap of the QSS driver on seed_sector (the reference path: one lax.scan)."""
    return f1_env.simulate_lap(env.track, driver)


@pytest.fixture(scope="module")
def qss_env_lap(env, driver):
    """A lap of the QSS driver through ``F1LapEnv.step``, via its SB3-style ``predict``."""
    obs, _ = env.reset(seed=0)
    rewards, infos = [], []
    for _ in range(10_000):
        action, _ = driver.predict(obs, deterministic=True)
        obs, r, term, trunc, info = env.step(action)
        rewards.append(r)
        infos.append(info)
        if term or trunc:
            break
    return np.array(rewards), infos


# --------------------------------------------------------------------------------------------
# API checkers, registration, spec


def test_gymnasium_and_sb3_env_checkers_pass_without_warnings(env):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)
        sb3_check_env(env, warn=True)


def test_make_after_import(wrapped_env):
    assert wrapped_env.spec.id == "F1Lap-v0"
    env = wrapped_env.unwrapped
    assert isinstance(env, F1LapEnv)
    assert isinstance(env.track, f1_env.Track) and env.track.name == "seed_sector"
    assert isinstance(env.params, f1_env.VehicleParams)
    assert env.observation_space.shape == (core.OBS_SIZE,) == (len(core.OBS_NAMES),)
    assert env.action_space.shape == (3,)


@pytest.mark.filterwarnings("ignore:os.fork")
@pytest.mark.slow
def test_make_with_module_prefix_in_fresh_interpreter():
    code = (
        "import sys, gymnasium\n"
        "assert 'f1_env' not in sys.modules\n"
        "env = gymnasium.make('f1_env:F1Lap-v0', track='short_circuit')\n"
        "u = env.unwrapped\n"
        "import f1_env\n"
        "assert isinstance(u, f1_env.F1LapEnv) and isinstance(u.track, f1_env.Track)\n"
        "assert isinstance(u.params, f1_env.VehicleParams)\n"
        "print(u.track.name, u.observation_space.shape, u.observation_space.dtype)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split() == ["short_circuit", f"({core.OBS_SIZE},)", "float32"]


def test_docstring_observation_table_covers_the_observation():
    rows = re.findall(r"^\s*\| (\d+)(?:[-,] ?(\d+))? \|", F1LapEnv.__doc__, re.M)
    last = max(int(b or a) for a, b in rows)
    assert last == core.OBS_SIZE - 1


def test_docstring_observation_space_shape():
    assert f"({core.OBS_SIZE},)" in F1LapEnv.__doc__.split("## Observation Space")[1][:80]


# --------------------------------------------------------------------------------------------
# pickling and determinism


def test_pickle_and_deepcopy_step_identically(env):
    env.reset(seed=11)
    drive(env, random_actions(1, (10,)))
    clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
    actions = random_actions(2, (150,))  # long enough to crash and reset at least once
    obs, rewards, ends = drive(env, actions)
    assert ends.any()
    for clone in clones:
        c_obs, c_rewards, c_ends = drive(clone, actions)
        np.testing.assert_array_equal(c_obs, obs)
        np.testing.assert_array_equal(c_rewards, rewards)
        np.testing.assert_array_equal(c_ends, ends)


@pytest.mark.slow
def test_same_seed_same_trajectory(rand_env):
    actions = random_actions(3, (200,))
    first = rollout(rand_env, actions, seed=42)
    second = rollout(rand_env, actions, seed=42)
    assert first[2].any()  # the run crossed a reset, so the seeded stream is exercised
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)


def test_randomized_start_depends_on_seed_within_documented_ranges(rand_env):
    starts = np.array([rand_env.reset(seed=s)[0] for s in range(20)])
    assert len({s.tobytes() for s in starts}) == len(starts)
    np.testing.assert_array_equal(rand_env.reset(seed=0)[0], starts[0])
    i = {name: k for k, name in enumerate(core.OBS_NAMES)}
    n_m = starts[:, i["n"]] * 6.0
    xi = starts[:, i["heading_error"]] * np.pi / 4
    speed = starts[:, i["vx"]] * core.SPEED_SCALE_MPS
    v0 = float(rand_env.env_params.start_speed_mps)
    assert np.all(np.abs(n_m) <= 0.5 + 1e-6) and np.ptp(n_m) > 0.2
    assert np.all(np.abs(xi) <= 0.02 + 1e-6)
    assert np.all((speed >= 0.97 * v0 - 1e-3) & (speed <= v0 + 1e-3))


def test_fixed_start_does_not_depend_on_seed(env):
    starts = [env.reset(seed=s)[0] for s in (0, 1, 12345)] + [env.reset()[0]]
    for s in starts[1:]:
        np.testing.assert_array_equal(s, starts[0])


# --------------------------------------------------------------------------------------------
# reward and end-of-episode info


def test_reward_parts_sum_to_reward_over_a_qss_lap(qss_env_lap):
    rewards, infos = qss_env_lap
    for r, info in zip(rewards, infos):
        parts = reward_parts(info)
        assert parts.keys() == REWARD_PARTS_QSS
        assert sum(parts.values()) == pytest.approx(r, abs=1e-5)


def test_qss_lap_return_is_reference_minus_lap_time(qss_env_lap):
    rewards, infos = qss_env_lap
    end = infos[-1]
    assert end["reason"] == "lap_completed" and end["lap_completed"]
    assert abs(rewards.sum() - (end["qss_lap_time_s"] - end["lap_time_s"])) < 1e-3


def test_env_lap_time_matches_simulate_lap(qss_env_lap, qss_traj):
    end = qss_env_lap[1][-1]
    assert qss_traj.completed
    assert end["lap_time_s"] == pytest.approx(qss_traj.lap_time_s, rel=1e-3)
    assert end["qss_lap_time_s"] == pytest.approx(qss_traj.qss_lap_time_s, rel=1e-6)


def test_end_of_episode_info(qss_env_lap, env):
    end = qss_env_lap[1][-1]
    assert END_KEYS <= end.keys()
    assert end["lap_times_s"] == [end["lap_time_s"]]
    sectors = end["sector_times_s"]
    assert len(sectors) == core.NUM_SECTORS and all(t > 0 for t in sectors)
    assert sum(sectors) == pytest.approx(end["lap_time_s"], rel=1e-5)
    assert end["qss_lap_time_s"] == pytest.approx(float(env.env_params.ref_lap_time_s))
    assert end["time_s"] == pytest.approx(end["lap_time_s"])
    # Only the last step ends the episode; the running steps carry no end-of-episode keys.
    assert all(
        info["reason"] == "running" and not END_KEYS & info.keys() for info in qss_env_lap[1][:-1]
    )


def test_crash_ends_the_episode_with_the_penalty_and_needs_reset(env):
    env.reset(seed=0)
    for _ in range(1000):
        obs, r, term, trunc, info = env.step(np.array([1.0, 1.0, -1.0], np.float32))
        parts = reward_parts(info)
        assert sum(parts.values()) == pytest.approx(r, abs=1e-5)
        if term or trunc:
            break
    assert term and not trunc
    assert info["reason"] in ("off_track", "spun")
    # The crash forfeits the reference time still to go, plus the fixed penalty.
    ep = env.env_params
    to_go = float(core.ref_time(ep, core.race_length_m(ep)) - core.ref_time(ep, info["s_m"]))
    assert to_go > 0
    assert parts["reward_crash"] == pytest.approx(-(to_go + float(ep.crash_penalty_s)), abs=1e-3)
    assert info["lap_completed"] is False and info["lap_time_s"] is None
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(3, np.float32))
    env.reset(seed=0)
    env.step(np.zeros(3, np.float32))


def test_time_limit_truncates_a_car_at_rest():
    env = F1LapEnv(start_speed_mps=0.0, control_hz=10.0, max_lap_time_factor=1.0)
    env.reset(seed=0)
    limit_s = float(env.env_params.max_time_s)
    for _ in range(int(limit_s * 10.0) + 5):
        obs, r, term, trunc, info = env.step(np.array([0.0, -1.0, -1.0], np.float32))
        if term or trunc:
            break
    assert trunc and not term and info["reason"] == "time_limit"
    assert info["time_s"] == pytest.approx(limit_s, abs=0.1 + 1e-4)
    assert info["s_m"] < 1.0 and np.all(np.isfinite(obs))
    assert info["lap_completed"] is False and info["lap_time_s"] is None
    assert info["lap_times_s"] == [] and info["sector_times_s"] == []
    assert reward_parts(info)["reward_crash"] == 0.0


def test_progress_reward_parts_and_sum():
    env = F1LapEnv(track="short_circuit", reward="progress")
    obs, _ = env.reset(seed=0)
    total, ended = 0.0, False
    for a in random_actions(4, (1000,), low=-0.3, high=1.0):
        obs, r, term, trunc, info = env.step(a)
        parts = reward_parts(info)
        assert parts.keys() == REWARD_PARTS_PROGRESS
        assert sum(parts.values()) == pytest.approx(r, abs=1e-5)
        total += parts["reward_progress"]
        if term or trunc:
            ended = True
            break
    assert ended and info["reason"] in ("off_track", "spun")
    assert parts["reward_crash"] == -float(env.env_params.crash_penalty_s)
    # Progress telescopes: the episode's progress reward is the distance covered / 100 m.
    assert total == pytest.approx(info["s_m"] / 100.0, abs=1e-3)


# --------------------------------------------------------------------------------------------
# batched env


@pytest.mark.slow
def test_batch_env_matches_single_envs_across_autoresets(batch_env, rand_env):
    seed, steps = 100, 200
    actions = random_actions(5, (steps, BATCH))
    idx = list(CHECKED_SUBENVS)
    obs0, _ = batch_env.reset(seed=seed)
    assert len({o.tobytes() for o in obs0}) == BATCH  # randomized starts differ per sub-env
    rec = collections.defaultdict(list)
    for k in range(steps):
        obs, rew, term, trunc, info = batch_env.step(actions[k])
        rec["obs"].append(obs[idx])
        rec["rew"].append(rew[idx])
        rec["term"].append(term[idx])
        rec["trunc"].append(trunc[idx])
        rec["reason"].append(info["reason"][idx])
        final = info.get("final_obs", np.full_like(obs, np.nan))
        rec["final_obs"].append(final[idx])
        rec["final_info"].append(
            [info_at(info["final_info"], i) if "final_info" in info else None for i in idx]
        )
    rec = {k: np.array(v) if k != "final_info" else v for k, v in rec.items()}

    # float32 rounding differs between the vmapped and the single compiled step
    close = dict(rtol=1e-4, atol=1e-4)
    resets = 0
    for j, i in enumerate(idx):
        o, _ = rand_env.reset(seed=seed + i)
        np.testing.assert_allclose(o, obs0[i], **close)
        for k in range(steps):
            o, r, term, trunc, info = rand_env.step(actions[k, i])
            where = f"sub-env {i}, step {k}"
            assert (term, trunc) == (rec["term"][k, j], rec["trunc"][k, j]), where
            assert info["reason"] == core.REASONS[rec["reason"][k, j]], where
            assert r == pytest.approx(rec["rew"][k, j], rel=1e-4, abs=1e-4), where
            if term or trunc:
                resets += 1
                np.testing.assert_allclose(o, rec["final_obs"][k, j], **close, err_msg=where)
                end = rec["final_info"][k][j]
                assert end["lap_completed"] == info["lap_completed"]
                np.testing.assert_allclose(end["sector_times_s"], info["sector_times_s"], **close)
                o, _ = rand_env.reset()
            np.testing.assert_allclose(o, rec["obs"][k, j], **close, err_msg=where)
    assert resets >= len(idx)


def test_batch_stress_adversarial_actions(batch_env, track_name):
    actions = adversarial_actions(6, STRESS_STEPS, BATCH)
    reasons = run_checked(batch_env, actions, seed=7)
    assert actions.shape[0] * actions.shape[1] >= 100_000
    assert sum(reasons.values()) >= BATCH // 2, reasons  # the adversarial blocks do end episodes
    assert reasons["off_track"] + reasons["spun"] > 0


@pytest.mark.slow
def test_batch_stress_standing_start(track_name):
    """Cars at rest (start_speed_mps=0): sitting, launching, steering at rest; the cars that
    never move must run into the time limit (1 x the QSS lap time). At 10 Hz control (20
    physics substeps per step) the time limit comes within a few hundred steps."""
    venv = F1LapVectorEnv(
        STANDING_BATCH,
        track=track_name,
        start_speed_mps=0.0,
        control_hz=10.0,
        max_lap_time_factor=1.0,
        randomize_start=True,
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    steps = int(np.ceil(float(venv.env_params.max_time_s / venv.env_params.control_dt_s))) + 2
    reasons = run_checked(venv, standing_actions(8, steps, STANDING_BATCH), seed=9)
    assert reasons["time_limit"] >= STANDING_BATCH // 4, reasons  # kinds 0 and 1 sit still


def test_batch_env_observations_are_writable(batch_env):
    obs, _ = batch_env.reset(seed=0)
    step_obs = batch_env.step(np.zeros((BATCH, 3), np.float32))[0]
    assert step_obs.flags.writeable
    assert obs.flags.writeable


# --------------------------------------------------------------------------------------------
# Gymnasium vector conventions: autoreset modes, info layout, seeds, limits, async


SMALL_BATCH = 8


@pytest.fixture(scope="module")
def next_step_env():
    """The batched env in its default mode (NEXT_STEP), seed_sector, randomized starts."""
    venv = gymnasium.make_vec("F1Lap-v0", num_envs=SMALL_BATCH, randomize_start=True)
    yield venv
    venv.close()


@pytest.fixture(scope="module")
def single_rand_env():
    return F1LapEnv(randomize_start=True)


def test_make_vec_defaults_to_the_native_env_with_next_step_autoreset(next_step_env):
    assert isinstance(next_step_env, F1LapVectorEnv)
    assert next_step_env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    same = F1LapVectorEnv(2, autoreset_mode=AutoresetMode.SAME_STEP)
    assert same.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert F1LapVectorEnv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP  # per instance


@pytest.mark.parametrize("mode", ["sometimes", AutoresetMode.DISABLED, None, 1])
def test_unsupported_autoreset_modes_are_rejected(mode):
    with pytest.raises(ValueError, match="autoreset_mode"):
        F1LapVectorEnv(2, autoreset_mode=mode)


@pytest.mark.slow
def test_next_step_autoreset_matches_single_envs(next_step_env, single_rand_env):
    seed, steps = 300, 160
    actions = random_actions(20, (steps, SMALL_BATCH))
    obs0, _ = next_step_env.reset(seed=seed)
    rec = []
    for k in range(steps):
        obs, rew, term, trunc, info = next_step_env.step(actions[k])
        rec.append((obs, rew, term, trunc, info))
    close = dict(rtol=1e-4, atol=1e-4)
    resets = 0
    for i in (0, SMALL_BATCH - 1):
        o, _ = single_rand_env.reset(seed=seed + i)
        np.testing.assert_allclose(o, obs0[i], **close)
        ended = False
        for k, (obs, rew, term, trunc, info) in enumerate(rec):
            where = f"sub-env {i}, step {k}"
            if ended:  # the step after an end is the reset: action ignored, nothing scored
                o, _ = single_rand_env.reset()
                assert (rew[i], term[i], trunc[i]) == (0.0, False, False), where
                assert info["reason"][i] == core.RUNNING and not info["_time_s"][i], where
                np.testing.assert_allclose(obs[i], o, **close, err_msg=where)
                ended = False
                resets += 1
                continue
            o, r, t, tr, single = single_rand_env.step(actions[k, i])
            assert (t, tr) == (term[i], trunc[i]), where
            assert r == pytest.approx(rew[i], rel=1e-4, abs=1e-4), where
            np.testing.assert_allclose(obs[i], o, **close, err_msg=where)
            mine = info_at(info, i)
            assert mine["reason"] == core.REASONS.index(single["reason"]), where
            assert mine["s_m"] == pytest.approx(single["s_m"], rel=1e-4, abs=1e-3), where
            if t or tr:
                ended = True
                assert END_KEYS <= mine.keys(), where
                assert mine["lap_completed"] == single["lap_completed"]
                assert (mine["lap_time_s"] is None) == (single["lap_time_s"] is None)
                np.testing.assert_allclose(
                    mine["sector_times_s"], single["sector_times_s"], **close
                )
            else:
                assert not END_KEYS & mine.keys(), where
    assert resets >= 2


def test_info_is_a_dict_of_arrays_with_masks(next_step_env):
    next_step_env.reset(seed=1)
    _, rew, _, _, info = next_step_env.step(np.zeros((SMALL_BATCH, 3), np.float32))
    keys = [k for k in info if not k.startswith("_")]
    assert {"reason", "s_m", "speed_mps", "gear", *REWARD_PARTS_QSS} <= set(keys)
    for k in keys:
        assert info[k].shape[0] == SMALL_BATCH and info[f"_{k}"].dtype == bool, k
        assert info[f"_{k}"].all(), k  # no episode ended: every sub-env has every key
    assert np.all(info["gear"] >= 1)  # 1-based, as in the single env
    np.testing.assert_allclose(sum(info[k] for k in REWARD_PARTS_QSS), rew, atol=1e-5)
    assert not np.allclose(rew, 0.0)


def test_gymnasium_vector_observation_wrappers_accept_the_native_env():
    from gymnasium.wrappers.vector import NormalizeObservation, RecordEpisodeStatistics

    venv = RecordEpisodeStatistics(NormalizeObservation(F1LapVectorEnv(4)))
    venv.reset(seed=0)
    ended = 0
    for a in random_actions(21, (150, 4)):
        obs, rew, term, trunc, info = venv.step(a)
        assert obs.shape == (4, core.OBS_SIZE) and np.all(np.isfinite(obs))
        if "episode" in info:
            ended += int(info["_episode"].sum())
    assert ended >= 1  # episodes ended, and the statistics wrapper saw them
    assert abs(float(np.mean(obs))) < 3.0  # normalized
    with pytest.raises(Exception, match="NEXT_STEP|NextStep"):
        NormalizeObservation(F1LapVectorEnv(2, autoreset_mode=AutoresetMode.SAME_STEP))


@pytest.mark.parametrize("mode", ["vector_entry_point", "sync"])
@pytest.mark.slow
def test_make_vec_max_episode_steps_truncates(mode):
    venv = gymnasium.make_vec("F1Lap-v0", num_envs=2, vectorization_mode=mode, max_episode_steps=7)
    venv.reset(seed=0)
    straight = np.tile(np.array([0.0, 0.0, -1.0], np.float32), (2, 1))
    for k in range(1, 9):
        _, rew, term, trunc, _ = venv.step(straight)
        assert not term.any()
        assert trunc.all() == (k == 7) and trunc.any() == (k == 7), k
    venv.close()  # step 8 was the reset step (NEXT_STEP in both modes)
    with pytest.raises(ValueError, match="max_episode_steps"):
        F1LapVectorEnv(2, max_episode_steps=0)


def test_spec_max_episode_steps_is_the_internal_time_limit():
    env = gymnasium.make("F1Lap-v0", start_speed_mps=0.0, control_hz=10.0, max_lap_time_factor=1.0)
    steps = env.spec.max_episode_steps
    assert steps == env.unwrapped.max_episode_steps
    assert steps == pytest.approx(float(env.unwrapped.env_params.max_time_s) * 10.0, abs=1)
    env.reset(seed=0)
    for k in range(1, steps + 1):
        _, _, term, trunc, info = env.step(np.array([0.0, -1.0, -1.0], np.float32))
        assert not term and trunc == (k == steps), k
    assert info["reason"] == "time_limit"
    # A limit given to make() is Gymnasium's TimeLimit and shows in the spec as usual.
    assert gymnasium.make("F1Lap-v0", max_episode_steps=10).spec.max_episode_steps == 10


@pytest.mark.parametrize(
    "seed", [1.5, True, -1, "3", np.random.default_rng(0), [1, 2], [0.5] * SMALL_BATCH, {"seed": 1}]
)
def test_batched_reset_rejects_bad_seeds_in_one_line(next_step_env, seed):
    with pytest.raises(ValueError) as err:
        next_step_env.reset(seed=seed)
    assert "seed" in str(err.value) and "\n" not in str(err.value)


def test_batched_reset_without_seed_continues_the_seeded_streams(next_step_env):
    runs = []
    for _ in range(2):
        first, _ = next_step_env.reset(seed=5)
        second, _ = next_step_env.reset()
        runs.append((first, second))
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    assert not np.array_equal(runs[0][0], runs[0][1])
    seeds = list(range(10, 10 + SMALL_BATCH))
    np.testing.assert_array_equal(
        next_step_env.reset(seed=seeds)[0], next_step_env.reset(seed=10)[0]
    )


def test_batched_env_pickles_and_steps_identically(next_step_env):
    next_step_env.reset(seed=2)
    next_step_env.step(random_actions(22, (SMALL_BATCH,)))
    clone = pickle.loads(pickle.dumps(next_step_env))
    for a in random_actions(23, (60, SMALL_BATCH)):
        want = next_step_env.step(a)
        got = clone.step(a)
        for x, y in zip(got[:4], want[:4]):
            np.testing.assert_array_equal(x, y)


def _start_method():
    import multiprocessing

    return multiprocessing.get_context().get_start_method()


@pytest.mark.filterwarnings("ignore:os.fork")
@pytest.mark.skipif(_start_method() != "fork", reason="the default start method is not fork")
def test_async_make_vec_with_fork_fails_at_once_with_the_fix(capfd):
    # The forked workers refuse at their env construction, each writing the fix in one line
    # (no traceback); AsyncVectorEnv then finds their pipes closed (the first closed pipe may
    # end the others before they write).
    with pytest.raises((EOFError, OSError)):
        gymnasium.make_vec("F1Lap-v0", num_envs=2, vectorization_mode="async")
    err = capfd.readouterr().err
    lines = [line for line in err.splitlines() if "forked after JAX started" in line]
    assert 1 <= len(lines) <= 2, err[-3000:]
    assert all("spawn" in line and "vector_entry_point" in line for line in lines)
    assert "Traceback" not in err, err[-3000:]


@pytest.mark.timeout(600)
@pytest.mark.slow
def test_async_make_vec_with_spawn_matches_the_native_env():
    kwargs = dict(num_envs=2, track="short_circuit", randomize_start=True)
    ctx = "spawn" if _start_method() == "fork" else None
    venv = gymnasium.make_vec(
        "F1Lap-v0", vectorization_mode="async", vector_kwargs={"context": ctx}, **kwargs
    )
    native = gymnasium.make_vec("F1Lap-v0", vectorization_mode="vector_entry_point", **kwargs)
    try:
        a, b = venv.reset(seed=4)[0], native.reset(seed=4)[0]
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4)
        for act in random_actions(24, (5, 2)):
            a, b = venv.step(act), native.step(act)
            np.testing.assert_allclose(a[0], b[0], rtol=1e-4, atol=1e-4)
            np.testing.assert_allclose(a[1], b[1], rtol=1e-4, atol=1e-4)
    finally:
        venv.close()
        native.close()


def test_env_in_a_process_forked_after_jax_started_refuses_at_once():
    import multiprocessing

    import jax.numpy as jnp

    jnp.zeros(1).block_until_ready()  # JAX started in this process
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()

    def child(q):
        try:
            F1LapEnv()
            q.put("built")
        except RuntimeError as err:
            q.put(str(err))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # JAX's own os.fork warning
        proc = ctx.Process(target=child, args=(queue,))
        proc.start()
    msg = queue.get(timeout=120)
    proc.join(timeout=60)
    assert "forked after JAX started" in msg and "spawn" in msg


# --------------------------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize(
    "action",
    [
        [np.nan, 0.0, 0.0],
        [0.0, np.inf, 0.0],
        np.array([0.0, np.nan, 0.0], np.float32),  # the action space's own type, not finite
        np.array([0.0, 0.0, -np.inf], np.float32),
        [0.0, 0.0, -np.inf],  # not finite
        [0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0],
        [[0.0, 0.0, 0.0]],
        0.0,
        [],  # wrong shape
        ["a", "b", "c"],
        ["0", "0", "0"],
        [0.0, None, 0.0],
        None,
        {"steer": 0.0},  # not numbers
        np.array([1j, 0, 0]),
    ],
)
def test_bad_action_raises_value_error_and_leaves_state(env, action):
    good = random_actions(10, (2,))
    env.reset(seed=0)
    env.step(good[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", np.exceptions.ComplexWarning)
        with pytest.raises(ValueError):
            env.step(action)
    after = env.step(good[1])[0]
    env.reset(seed=0)
    env.step(good[0])
    np.testing.assert_array_equal(after, env.step(good[1])[0])


def test_out_of_range_actions_are_clipped(env):
    raw = random_actions(11, (60,), low=-4.0, high=4.0)
    first = rollout(env, raw, seed=0)
    second = rollout(env, np.clip(raw, -1.0, 1.0), seed=0)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)
    prev = [core.OBS_NAMES.index(n) for n in ("prev_steer", "prev_throttle", "prev_brake")]
    assert np.all(np.abs(first[0][:, prev]) <= 1.0)


def test_an_action_steps_alike_as_float32_float64_or_a_list(env):
    raw = random_actions(12, (40,), low=-2.0, high=2.0)
    first = rollout(env, raw, seed=0)
    for other in ([a.astype(np.float64) for a in raw], [a.tolist() for a in raw]):
        for a, b in zip(first, rollout(env, other, seed=0)):
            np.testing.assert_array_equal(a, b)


def test_step_leaves_the_action_it_is_given_alone(env):
    env.reset(seed=0)
    action = np.array([0.3, 2.0, -1.0], np.float32)
    env.step(action)
    np.testing.assert_array_equal(action, np.array([0.3, 2.0, -1.0], np.float32))


def test_step_before_reset_needs_reset():
    with pytest.raises(gymnasium.error.ResetNeeded):
        F1LapEnv().step(np.zeros(3, np.float32))
    with pytest.raises(gymnasium.error.ResetNeeded):
        F1LapVectorEnv(2).step(np.zeros((2, 3), np.float32))


@pytest.mark.parametrize("track", ["nordschleife", "random_", "random_-1", "", 3, None])
def test_unknown_track_raises_value_error_listing_known_names(track):
    names = ".*".join(TRACKS)
    with pytest.raises(ValueError, match=names):
        F1LapEnv(track=track)
    with pytest.raises(ValueError, match=names):
        F1LapVectorEnv(2, track=track)
    with pytest.raises(ValueError, match=names):
        gymnasium.make("F1Lap-v0", track=track)


BAD_KWARGS = [
    dict(laps=0),
    dict(laps=-1),
    dict(laps=1.5),
    dict(laps=2),  # seed_sector is open: 1 lap
    dict(control_hz=-1),
    dict(control_hz=0),
    dict(physics_hz=float("nan")),
    dict(physics_hz=float("inf")),
    dict(reward="x"),
    dict(start_speed_mps=-1.0),
    dict(start_speed_mps=float("nan")),
    dict(max_lap_time_factor=0.5),
    dict(params="car"),
    dict(render_mode="human"),
    dict(render_mode="rgb"),
    # bools are not numbers here; rates and the time limit are bounded
    dict(laps=True),
    dict(start_speed_mps=True),
    dict(control_hz=True),
    dict(randomize_start="no"),
    dict(randomize_start=1),
    dict(physics_hz=1e9),
    dict(control_hz=1e-300),
    dict(control_hz=5000.0),
    dict(max_lap_time_factor=1e308),
]


@pytest.mark.parametrize(
    "kwargs", BAD_KWARGS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items())
)
def test_invalid_kwargs_raise_value_error(kwargs):
    with pytest.raises(ValueError):
        F1LapEnv(**kwargs)
    with pytest.raises(ValueError):
        F1LapVectorEnv(2, **kwargs)
    if "render_mode" not in kwargs:  # gymnasium.make handles render modes itself
        with pytest.raises(ValueError):
            gymnasium.make("F1Lap-v0", **kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(physics_hz=1e9),
        dict(control_hz=1e-300),
        dict(max_lap_time_factor=1e308),
        dict(laps=True),
        dict(randomize_start="no"),
        dict(start_speed_mps=True),
    ],
    ids=lambda kw: ",".join(kw),
)
def test_invalid_kwargs_fail_fast_with_one_line_naming_the_argument(kwargs):
    with pytest.raises(ValueError) as err:
        F1LapEnv(**kwargs)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{next(iter(kwargs))} = "), msg


@pytest.mark.slow
def test_single_gear_car_has_finite_observations():
    params = f1_env.VehicleParams().replace(**{"powertrain.gear_ratios": np.array([5.0])})
    env = F1LapEnv(params=params, start_speed_mps=30.0)
    obs, _ = env.reset(seed=0)
    gear = core.OBS_NAMES.index("gear")
    assert obs[gear] == -1.0
    for _ in range(20):
        obs, *_ = env.step(np.array([0.0, 1.0, -1.0], np.float32))
        assert np.all(np.isfinite(obs)) and obs[gear] == -1.0


@pytest.mark.parametrize("num_envs", [0, -3, 2.5, "4", True])
def test_batch_env_invalid_num_envs(num_envs):
    with pytest.raises(ValueError):
        F1LapVectorEnv(num_envs)


def test_batch_env_bad_actions(batch_env):
    batch_env.reset(seed=0)
    bad = [
        np.zeros((BATCH, 2)),
        np.zeros(3),
        np.zeros((BATCH - 1, 3)),
        np.full((BATCH, 3), "x"),
        np.where(np.eye(BATCH, 3) > 0, np.nan, 0.0),
    ]
    for a in bad:
        with pytest.raises(ValueError):
            batch_env.step(a)


def test_huge_finite_actions_are_clipped_not_called_infinite(env):
    big = np.array([1e300, -1e300, 1e300], np.float64)
    first = rollout(env, [big] * 5, seed=0)
    second = rollout(env, [np.array([1.0, -1.0, 1.0], np.float32)] * 5, seed=0)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match=r"^action must be finite, got \[0.0, 0.0, inf\]$"):
        env.step(np.array([0.0, 0.0, np.inf]))


def test_batch_env_names_the_sub_env_with_a_non_finite_action(next_step_env):
    next_step_env.reset(seed=0)
    a = np.zeros((SMALL_BATCH, 3))
    a[5, 1] = np.nan
    with pytest.raises(ValueError, match=r"for env 5 \(1 envs\)$"):
        next_step_env.step(a)


def test_sb3_vec_env_rejects_what_the_other_envs_reject():
    from f1_env.envs.sb3 import F1LapSB3VecEnv

    venv = F1LapSB3VecEnv(num_envs=2, seed=0)
    venv.reset()
    for bad, match in (
        (np.zeros(6), "shape"),
        (np.full((2, 3), np.inf), "finite"),
        (np.zeros((3, 2)), "shape"),
        (np.full((2, 3), "a"), "dtype"),
    ):
        with pytest.raises(ValueError, match=match):
            venv.step_async(bad)
    obs, *_ = venv.step(np.full((2, 3), 1e300))  # finite: clipped like 1.0
    assert np.all(np.isfinite(obs))
    venv.close()


# --------------------------------------------------------------------------------------------
# stable-baselines3


@pytest.mark.slow
def test_sb3_vec_env_trains_ppo_and_reports_terminal_observation():
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO

    from f1_env.envs.sb3 import F1LapSB3VecEnv

    torch.set_num_threads(1)
    venv = F1LapSB3VecEnv(num_envs=4, seed=0)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps >= 256

    venv.reset()
    ended = 0
    for a in random_actions(12, (500, 4)):
        obs, rewards, dones, infos = venv.step(a)
        assert rewards.dtype == np.float32 and np.all(np.isfinite(rewards))
        for i in range(4):
            if not dones[i]:
                assert "terminal_observation" not in infos[i]
                continue
            ended += 1
            last = infos[i]["terminal_observation"]
            assert last.shape == (core.OBS_SIZE,) and np.all(np.isfinite(last))
            assert not np.array_equal(last, obs[i])  # obs[i] is the next episode's start
            assert infos[i]["reason"] in core.REASONS[1:]
            assert infos[i]["episode"]["l"] > 0
            assert END_KEYS <= infos[i].keys()
        if ended >= 2:
            break
    assert ended >= 2
    venv.close()


# --------------------------------------------------------------------------------------------
# rendering (software OpenGL: keep frames few and small)


def test_render_rgb_array():
    pytest.importorskip("mujoco")
    env = gymnasium.make("F1Lap-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frames = [env.render()]
    for _ in range(3):
        env.step(np.array([0.5, 1.0, -1.0], np.float32))
        frames.append(env.render())
    env.close()
    for f in frames:
        assert f.shape == (480, 640, 3) and f.dtype == np.uint8
        assert f.std() > 5.0  # not a blank frame
    assert not np.array_equal(frames[0], frames[-1])


@pytest.mark.filterwarnings("ignore:os.fork")
def test_render_trajectory_of_a_simulated_lap_to_mp4(qss_traj, env, tmp_path):
    pytest.importorskip("mujoco")
    imageio = pytest.importorskip("imageio.v2")
    from f1_env.viz.render import render_trajectory, write_mp4

    t = qss_traj
    part = slice(0, 40)  # 0.8 s at 50 Hz
    frames = render_trajectory(
        env.track,
        t.time_s[part],
        t.x_m[part],
        t.y_m[part],
        t.yaw_rad[part],
        t.steer_rad[part],
        t.speed_mps[part],
        t.gear[part],
        fps=30.0,
        width=320,
        height=240,
        max_frames=20,
    )
    assert len(frames) == 20
    assert all(f.shape == (240, 320, 3) and f.dtype == np.uint8 for f in frames)
    path = write_mp4(tmp_path / "lap.mp4", frames, fps=30.0)
    back = imageio.mimread(path)
    assert len(back) == 20 and back[0].shape == (240, 320, 3)


@pytest.mark.filterwarnings("ignore:os.fork")
@pytest.mark.slow
def test_record_video_plays_an_episode_in_real_time(tmp_path):
    pytest.importorskip("mujoco")
    pytest.importorskip("moviepy")
    imageio = pytest.importorskip("imageio.v3")
    from gymnasium.wrappers import RecordVideo

    steps = 20
    env = gymnasium.make("F1Lap-v0", render_mode="rgb_array", max_episode_steps=steps)
    assert env.metadata["render_fps"] == 50.0  # the control rate: one frame per step
    env = RecordVideo(
        env, str(tmp_path / "videos"), episode_trigger=lambda _: True, disable_logger=True
    )
    env.reset(seed=0)
    for k in range(1, steps + 1):  # noqa: B007  (k is read after the loop)
        _, _, term, trunc, info = env.step(np.array([0.0, 0.0, -1.0], np.float32))
        if term or trunc:
            break
    assert trunc and k == steps
    env.close()
    (video,) = (tmp_path / "videos").glob("*.mp4")
    frames = list(imageio.imiter(video))
    fps = imageio.immeta(video)["fps"]
    assert len(frames) == steps + 1  # the start and every step
    assert fps == pytest.approx(50.0)
    episode_s = info["time_s"]
    assert len(frames) / fps == pytest.approx(episode_s + 1 / fps, rel=1e-3)  # real time
    assert F1LapEnv(control_hz=10.0).metadata["render_fps"] == 10.0


@pytest.mark.slow
def test_core_install_imports_and_steps_without_the_extras():
    """Only jax, numpy, scipy and gymnasium importable: the env works, rendering says which
    extra it needs."""
    code = (
        "import importlib.abc, sys\n"
        "EXTRAS = {'torch', 'stable_baselines3', 'tensorboard', 'mujoco', 'imageio', 'PIL',\n"
        "          'imageio_ffmpeg', 'matplotlib', 'moviepy', 'casadi', 'optax', 'tqdm', 'rich',\n"
        "          'yaml'}\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in EXTRAS:\n"
        "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import gymnasium, numpy as np, f1_env\n"
        "env = gymnasium.make('F1Lap-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0)\n"
        "obs, *_ = env.step(np.zeros(3, np.float32))\n"
        # next_step_env's batch: its programs come from F1Lap's store, not compiled again
        f"venv = gymnasium.make_vec('F1Lap-v0', num_envs={SMALL_BATCH}, randomize_start=True)\n"
        "venv.reset(seed=0)\n"
        f"venv.step(np.zeros(({SMALL_BATCH}, 3), np.float32))\n"
        "try:\n"
        "    env.render()\n"
        "except gymnasium.error.DependencyNotInstalled as err:\n"
        "    print('render:', err)\n"
        "print('loaded:', sorted({m.split('.')[0] for m in sys.modules} & EXTRAS))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.splitlines()
    assert lines[-1] == "loaded: []"
    assert lines[-2].startswith("render: rendering needs the 'render' extra"), lines
