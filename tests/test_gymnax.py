"""Tests of the gymnax adapter (:mod:`f1_env.gymnax`).

Layers: the adapter against ``gymnasium.make`` of the same id and keyword arguments, step for
step from the same seed; ``jit`` and ``vmap``; gymnax's auto-reset; the spaces; bad arguments
at the boundary; and rejax's PPO learning on it on a small budget.

Every env is a module-scoped fixture: each costs a compile of several seconds.
"""

from __future__ import annotations

import math

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("gymnax")

import f1_env  # noqa: E402,F401  (registers the ids)
import f1_env.gymnax as f1_gymnax  # noqa: E402
from f1_env.envs import core  # noqa: E402
from f1_env.envs.options import truncation_step  # noqa: E402

DECISIONS = 50
# Float32 rounding (the Gymnasium env's step is another XLA program of the same function); the
# previous action's pedals, under the QSS driver the output of its feedback, read the state's
# rounding amplified about a hundredfold (1e-4 at times, with the state within 1e-5).
PREV_ACTION = [core.OBS_NAMES.index(f"prev_{n}") for n in ("steer", "throttle", "brake")]
ATOL = np.full(core.OBS_SIZE, 1e-4, np.float32)
ATOL[PREV_ACTION] = 1e-3
KWARGS = {
    "F1Lap-v0": dict(track="seed_sector", randomize_start=True, step_backend="xla"),
    "F1LapCommands-v0": dict(track="seed_sector", crash_forfeit="gain", step_backend="xla"),
}


@pytest.fixture(scope="module")
def made():
    """Each id's (gymnax env, its params, the jitted step_env, the jitted batched reset and
    step over 4 keys, the Gymnasium env), built on first use: every test of an id runs these
    same compiled programs, a compile of several seconds each."""
    built = {}

    def get(env_id):
        if env_id not in built:
            env, params = f1_gymnax.make(env_id, **KWARGS[env_id])
            built[env_id] = (
                env,
                params,
                jax.jit(env.step_env),
                jax.jit(jax.vmap(env.reset, in_axes=(0, None))),
                jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None))),
                gymnasium.make(env_id, **KWARGS[env_id]),
            )
        return built[env_id]

    yield get
    for made_env in built.values():
        made_env[-1].close()


@pytest.fixture(scope="module", params=sorted(KWARGS))
def pair(request, made):
    """(env id, gymnax env, its params, the jitted step_env, the Gymnasium env)."""
    env, params, step_env, _, _, gym_env = made(request.param)
    return request.param, env, params, step_env, gym_env


@pytest.fixture(scope="module", params=sorted(KWARGS))
def batched(request, made):
    """(gymnax env, its params, the jitted step_env, the jitted batched reset and step)."""
    return made(request.param)[:5]


def test_it_agrees_step_for_step_with_the_gymnasium_env(pair):
    env_id, env, params, step_env, gym_env = pair
    # Beyond [-1, 1] on purpose (both clip); strong enough to end some episodes on the way.
    actions = np.random.default_rng(3).uniform(-1.3, 1.3, (DECISIONS, 3)).astype(np.float32)
    seed, ended = 7, 0
    gym_obs, _ = gym_env.reset(seed=seed)
    obs, state = env.reset(jax.random.PRNGKey(seed), params)
    np.testing.assert_allclose(obs, gym_obs, atol=1e-5)
    for k, a in enumerate(actions):
        gym_obs, gym_r, term, trunc, gym_info = gym_env.step(a)
        obs, state, r, done, info = step_env(jax.random.PRNGKey(k), state, a, params)
        diff = np.abs(np.asarray(obs) - gym_obs)
        assert (diff <= ATOL).all(), (env_id, k, core.OBS_NAMES[diff.argmax()], diff.max())
        assert float(r) == pytest.approx(gym_r, abs=1e-4), (env_id, k)
        assert bool(done) == (term or trunc), (env_id, k)
        assert bool(info["terminated"]) == term and bool(info["truncated"]) == trunc
        assert core.REASONS[int(info["reason"])] == gym_info["reason"]
        for name in ("time_s", "s_m", "speed_mps", "reward_crash", "reward_ref_time"):
            assert float(info[name]) == pytest.approx(gym_info[name], abs=1e-3), (name, k)
        if term or trunc:
            ended += 1
            seed += 1
            gym_obs, _ = gym_env.reset(seed=seed)
            obs, state = env.reset(jax.random.PRNGKey(seed), params)
            np.testing.assert_allclose(obs, gym_obs, atol=1e-5)
    assert int(state.time) >= 1


def test_a_completed_lap_reports_the_gymnasium_env_s_lap_time(made):
    """The QSS driver (zero commands) completes seed_sector: ``lap_time_s`` is NaN until the
    decision that completes it, then Gymnasium's ``info["lap_time_s"]``."""
    env, params, step_env, _, _, gym_env = made("F1LapCommands-v0")
    _, state = env.reset(jax.random.PRNGKey(0), params)
    rewards, lap_time, completed = [], [], []
    zero, key = np.zeros(3, np.float32), jax.random.PRNGKey(0)  # step_env's compiled shapes
    for _ in range(params.max_steps_in_episode):
        _, state, reward, done, info = step_env(key, state, zero, params)
        rewards.append(float(reward))
        lap_time.append(float(info["lap_time_s"]))
        completed.append(bool(info["completed"]))
        if bool(done):
            break
    end = len(rewards) - 1
    assert bool(done) and completed[end] and not any(completed[:end])
    assert np.isnan(lap_time[:end]).all()

    gym_env.reset(seed=0)
    total, k, over = 0.0, 0, False
    while not over:
        _, r, term, trunc, info = gym_env.step(np.zeros(3, np.float32))
        total, k, over = total + r, k + 1, term or trunc
    assert info["lap_completed"] and k == end + 1
    assert lap_time[end] == pytest.approx(info["lap_time_s"], abs=1e-3)
    assert float(np.sum(rewards)) == pytest.approx(total, abs=1e-3)


def test_jit_and_vmap_over_keys(batched):
    _, params, step_env, vreset, vstep = batched
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    obs0, state0 = vreset(keys, params)
    assert obs0.shape == (4, core.OBS_SIZE)
    actions = jnp.zeros((4, 3)).at[:, 1].set(1.0)
    obs, state, reward, done, info = vstep(keys, state0, actions, params)
    assert obs.shape == (4, core.OBS_SIZE) and reward.shape == done.shape == (4,)
    assert info["lap_time_s"].shape == (4,) and state.time.tolist() == [1, 1, 1, 1]
    assert not np.asarray(done).any()  # so the batched step is step_env's, no reset
    one_state = jax.tree.map(lambda x: x[2], state0)
    one = step_env(keys[2], one_state, actions[2], params)
    np.testing.assert_allclose(one[0], obs[2], atol=1e-6)
    assert float(one[2]) == pytest.approx(float(reward[2]), abs=1e-6)


def test_gymnax_step_resets_an_ended_episode(batched):
    """Steering hard left off the track ends the episode; gymnax's ``step`` then returns the
    reset observation and state (from its key), and ``info`` the ended decision's; the other
    episodes of the batch go on."""
    _, params, _, vreset, vstep = batched
    _, state = vreset(jax.random.split(jax.random.PRNGKey(5), 4), params)
    left = jnp.tile(jnp.array([1.0, 1.0, -1.0]), (4, 1))
    for k in range(params.max_steps_in_episode):
        keys = jax.random.split(jax.random.PRNGKey(100 + k), 4)
        before = state.time
        obs, state, reward, done, info = vstep(keys, state, left, params)
        if bool(done.any()):
            break
    done = np.asarray(done)
    assert done.any()
    ended = int(np.argmax(done))
    assert core.REASONS[int(info["reason"][ended])] in ("off_track", "spun")
    assert float(info["reward_crash"][ended]) < 0 and not bool(info["completed"][ended])
    np.testing.assert_array_equal(np.asarray(state.time), np.where(done, 0, before + 1))
    assert not np.asarray(state.core_state.done).any()
    key_reset = jax.vmap(jax.random.split)(keys)[:, 1]
    obs_re, state_re = vreset(key_reset, params)
    np.testing.assert_array_equal(np.asarray(obs)[done], np.asarray(obs_re)[done])
    np.testing.assert_array_equal(
        np.asarray(state.core_state.vehicle.vx_mps)[done],
        np.asarray(state_re.core_state.vehicle.vx_mps)[done],
    )
    if not done.all():  # the standard start is the same for every key: all end together
        assert not np.array_equal(np.asarray(obs)[~done], np.asarray(obs_re)[~done])


def test_the_spaces_and_the_gymnax_attributes(made):
    env, params, *_, gym_env = made("F1LapCommands-v0")
    space = env.action_space(params)
    assert space.shape == (3,) and space.low == -1.0 and space.high == 1.0
    assert env.observation_space(params).shape == (core.OBS_SIZE,)
    assert env.num_actions == 3 and env.name == "F1LapCommands-v0"
    assert env.default_params is params and isinstance(params, core.EnvParams)
    assert env.action_repeat == 10
    assert params.max_steps_in_episode == gym_env.spec.max_episode_steps
    obs, state = env.reset(jax.random.PRNGKey(0), params)
    np.testing.assert_allclose(env.get_obs(state, params), obs, atol=1e-6)
    assert not bool(env.is_terminal(state, params))
    assert bool(env.observation_space(params).contains(obs))
    env2, params2 = f1_gymnax.make("f1_env:F1Lap-v0", action_repeat=4)
    assert env2.action_repeat == 4 and env2.interface == "controls"
    assert params2.max_steps_in_episode == math.ceil(truncation_step(params2) / 4)


@pytest.mark.parametrize(
    "kwargs, named",
    [
        (dict(env_id="F1Lap-v9"), "env_id"),
        (dict(env_id="F1LapCommands-v0", action_repeat=0), "action_repeat"),
        (dict(action_repeat=2.5), "action_repeat"),
        (dict(render_mode="rgb_array"), "render_mode"),
        (dict(step_backend="numba"), "step_backend"),
        (dict(track=["seed_sector", "gp_circuit"]), "track"),
        (dict(track="random"), "track"),
        (dict(track="random", track_pool=4), "track_pool"),
        (dict(track="nowhere"), "track"),
        (dict(laps=0), "laps"),
        (dict(control_hz=True), "control_hz"),
        (dict(crash_forfeit="all"), "crash_forfeit"),
        (dict(start="pit"), "start"),
        (dict(params={"mass": 800}), "params"),
    ],
)
def test_bad_arguments_are_named(kwargs, named):
    with pytest.raises(ValueError, match=named):
        f1_gymnax.make(**kwargs)


def test_importing_f1_env_does_not_import_gymnax():
    import subprocess
    import sys

    code = "import sys, f1_env, f1_env.envs.interfaces; assert 'gymnax' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.slow
def test_rejax_ppo_learns_on_it():
    """rejax's PPO, given the env as ``gymnax.make`` would: ~33 000 decisions of
    ``F1LapCommands-v0`` on seed_sector (about 45 s on 2 cores, mostly the compile). A fresh
    policy's exploration noise drives the car off (a crash forfeits the reference time still
    to go); after training it gets further round, so the evaluations' mean return rises.
    Evaluated on 16 episodes each (rejax's ``evaluate``; its default callback runs 128).
    Seeds 0-3 gained 25, 25, 11 and 22 s (last two evaluations against the first)."""
    rejax = pytest.importorskip("rejax")
    from rejax.evaluate import evaluate

    env, env_params = f1_gymnax.make("F1LapCommands-v0", track="seed_sector")
    total = 32_768
    algo = rejax.PPO.create(
        env=env,
        env_params=env_params,
        num_envs=16,
        num_steps=64,
        num_epochs=4,
        num_minibatches=8,
        total_timesteps=total,
        eval_freq=total // 4,
        learning_rate=1e-3,
        normalize_observations=True,
        ent_coef=0.0,
    )

    def eval_callback(algo, ts, rng):
        act = algo.make_act(ts)
        return evaluate(act, rng, algo.env, algo.env_params, 16, env_params.max_steps_in_episode)

    algo = algo.replace(eval_callback=eval_callback)
    _, (lengths, returns) = jax.jit(algo.train)(jax.random.PRNGKey(0))
    mean = np.asarray(returns).mean(axis=1)  # the initial evaluation, then one per eval_freq
    assert mean.shape == (5,) and np.isfinite(mean).all()
    assert mean[-2:].mean() > mean[0] + 5.0, mean  # seconds of the reference
    assert np.asarray(lengths).mean(axis=1)[-1] > np.asarray(lengths).mean(axis=1)[0], lengths
