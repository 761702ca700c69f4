"""Action interfaces: the Gymnasium ids and wrapper against the functional core they run."""

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import f1_env  # noqa: F401  (registers the ids)
from f1_env.envs import core, interfaces, rollout
from f1_env.envs.gym_env import F1LapEnv
from f1_env.envs.qss_driver import QSSDriver
from f1_env.envs.simulate import simulate_lap
from f1_env.envs.wrappers import ActionInterface
from f1_env.track import builtin as tracks

IDS = {"F1LapCommands-v0": "qss_commands", "F1LapScaledSteer-v0": "scaled_steer",
       "F1LapOneFoot-v0": "one_foot"}  # fmt: skip


def _interface_env(env):
    while not isinstance(env, ActionInterface):
        env = env.env
    return env


@pytest.mark.parametrize("env_id", sorted(IDS))
def test_each_id_is_its_interface_with_the_documented_decision_period(env_id):
    env = gym.make(env_id)
    wrapper = _interface_env(env)
    spec = interfaces.get(IDS[env_id])
    assert wrapper.interface == spec.name and spec.env_id == env_id
    assert wrapper.action_repeat == spec.action_repeat
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    assert env.observation_space.shape == (core.OBS_SIZE,)
    inner = env.unwrapped.max_episode_steps
    assert env.spec.max_episode_steps == -(-inner // spec.action_repeat)  # decisions
    env.close()


def test_a_decision_holds_the_command_for_its_env_steps_and_sums_their_rewards():
    env = gym.make("F1LapCommands-v0", action_repeat=7)
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(np.zeros(3, np.float32))
    assert info["time_s"] == pytest.approx(7 * 0.02, abs=1e-6)
    assert env.unwrapped.state.steps == 7
    parts = sum(v for k, v in info.items() if k.startswith("reward_"))
    assert parts == pytest.approx(reward, abs=1e-5)
    assert -0.1 < reward < 0.1 and not (terminated or truncated)


def test_the_wrapper_steps_like_the_functional_core_it_transforms():
    """``F1LapCommands-v0`` from ``reset(seed=s)`` against ``interfaces.step`` from
    ``core.reset(PRNGKey(s))``, the same commands: observations and rewards to float32
    rounding (the env's Numba kernel against XLA), the same ends."""
    env = gym.make("F1LapCommands-v0", randomize_start=True)
    obs, _ = env.reset(seed=11)
    params = env.unwrapped.env_params
    core_obs, state = core.reset(jax.random.PRNGKey(11), params)
    np.testing.assert_allclose(obs, np.asarray(core_obs), atol=1e-5)
    step = jax.jit(lambda st, o, a: interfaces.step("qss_commands", 10, st, o, a, params))
    rng = np.random.default_rng(0)
    for _ in range(40):
        command = rng.uniform(-0.5, 0.5, 3).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(command)
        core_obs, state, r, term, trunc, core_info = step(state, core_obs, command)
        np.testing.assert_allclose(obs, np.asarray(core_obs), atol=2e-4)
        assert reward == pytest.approx(float(r), abs=2e-4)
        assert (terminated, truncated) == (bool(term), bool(trunc))
        assert info["time_s"] == pytest.approx(float(core_info["time_s"]), abs=1e-5)
        if terminated or truncated:
            break


def test_a_zero_command_is_the_qss_driver_in_every_path():
    """The plain QSS driver, the commands env driven with zeros (plain Gymnasium loop), and
    a zero-command policy through ``simulate_lap``'s rollout: one lap time."""
    track = tracks.get("seed_sector")
    plain = simulate_lap(track, QSSDriver(track))

    class ZeroCommands:
        interface, action_repeat = "qss_commands", 10

        @staticmethod
        def jax_policy(obs):
            return jnp.zeros(3, obs.dtype)

    held = simulate_lap(track, ZeroCommands())
    env = gym.make("F1LapCommands-v0")
    env.reset(seed=0)
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(3, np.float32))
        if terminated or truncated:
            break
    assert plain.completed and held.completed and info["lap_completed"]
    assert held.lap_time_s == pytest.approx(plain.lap_time_s, abs=1e-4)
    assert info["lap_time_s"] == pytest.approx(plain.lap_time_s, abs=1e-3)


def test_rollout_decides_every_action_repeat_steps():
    track = tracks.get("seed_sector")
    params = core.make_params(track)
    calls = lambda _, obs: obs[:3] * 0.0 + obs[0]  # the decision: the speed when it was taken
    _, _, recs = rollout.rollout(
        calls, None, jax.random.PRNGKey(0), params, 25, interface="scaled_steer", action_repeat=5
    )
    throttle = np.asarray(recs["action"])[:, 1]
    vx = np.asarray(recs["obs"])[:, 0]
    for t in range(25):
        assert throttle[t] == pytest.approx(vx[t - t % 5], abs=1e-7)


def test_seeded_reset_starts_where_the_core_does_with_that_key():
    env = F1LapEnv("gp_circuit", randomize_start=True)
    params = env.env_params
    for seed in (0, 5, 123456):
        obs, _ = env.reset(seed=seed)
        ref, _ = core.reset(jax.random.PRNGKey(seed), params)
        np.testing.assert_allclose(obs, np.asarray(ref), atol=1e-5)
    vec = gym.make_vec("F1Lap-v0", 3, track="gp_circuit", randomize_start=True)
    obs, _ = vec.reset(seed=5)
    for i in range(3):
        ref, _ = core.reset(jax.random.PRNGKey(5 + i), params)
        np.testing.assert_allclose(obs[i], np.asarray(ref), atol=1e-5)


def test_the_interface_envs_pass_the_checkers():
    import warnings

    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every warning but the note that it is a wrapper
        warnings.filterwarnings("ignore", message=".*different from the unwrapped version")
        check_env(_interface_env(gym.make("F1LapCommands-v0")))
        sb3_check_env(gym.make("F1LapScaledSteer-v0"))


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: gym.make("F1LapCommands-v0", action_repeat=0), "action_repeat = 0"),
        (lambda: gym.make("F1LapCommands-v0", action_repeat=2.5), "action_repeat = 2.5"),
        (lambda: gym.make("F1LapCommands-v0", action_repeat=True), "action_repeat = True"),
        (lambda: ActionInterface(F1LapEnv(), "mirror"), "interface = 'mirror'"),
        (lambda: ActionInterface(gym.make("Pendulum-v1"), "qss_commands"), "F1Lap-v0 env"),
    ],
)
def test_bad_interface_arguments_are_named(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_a_hand_wrapped_env_records_its_wrapper_and_remakes():
    env = ActionInterface(gym.make("F1Lap-v0", track="short_circuit"), "scaled_steer")
    spec = env.spec
    assert spec.id == "F1Lap-v0" and spec.additional_wrappers[-1].name == "ActionInterface"
    again = gym.make(spec)
    assert _interface_env(again).interface == "scaled_steer"
    assert again.unwrapped.track.name == "short_circuit"
