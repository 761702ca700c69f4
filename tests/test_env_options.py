"""The adapters' signatures, made from the one list of env options (f1_env.envs.options):
the parameters, order and defaults that F1Lap-v0 documents, and Python's own TypeErrors."""

import importlib.util
import inspect

import gymnasium as gym
import pytest
from gymnasium.vector import AutoresetMode

import f1_env  # noqa: F401  (registers F1Lap-v0)
from f1_env.envs import gym_env, vector_env
from f1_env.envs.gym_env import F1LapEnv
from f1_env.envs.vector_env import F1LapVectorEnv

# As F1LapEnv's docstring ("## Arguments") and the README list them, in order.
DOCUMENTED = [
    ("track", "seed_sector"),
    ("laps", 1),
    ("start_speed_mps", None),
    ("control_hz", 50.0),
    ("physics_hz", 200.0),
    ("reward", "qss_delta"),
    ("randomize_start", False),
    ("max_lap_time_factor", 2.0),
    ("params", None),
    ("render_mode", None),
    ("start", "line"),
    ("crash_forfeit", "to_go"),
    ("track_pool", None),
]


def _params(cls):
    return [(p.name, p.default) for p in inspect.signature(cls).parameters.values()]


def test_single_env_signature_is_the_documented_one():
    assert _params(F1LapEnv) == [*DOCUMENTED, ("step_backend", "auto")]


def test_vector_env_signature():
    (first, first_default), *rest = _params(F1LapVectorEnv)
    assert first == "num_envs" and first_default is inspect.Parameter.empty
    tail = [("autoreset_mode", AutoresetMode.NEXT_STEP), ("max_episode_steps", None)]
    assert rest == [*DOCUMENTED[:10], *tail, *DOCUMENTED[10:]]


def test_unknown_keyword_is_pythons_type_error():
    with pytest.raises(TypeError, match=r"F1LapEnv\.__init__\(\) got an unexpected keyword "):
        gym.make("F1Lap-v0", control_rate=10.0)
    with pytest.raises(TypeError, match=r"F1LapVectorEnv\.__init__\(\) got an unexpected "):
        F1LapVectorEnv(2, step_backend="xla")  # the single env's option only
    with pytest.raises(TypeError, match=r"takes from 1 to 15 positional arguments but 16 were"):
        F1LapEnv(*range(15))
    with pytest.raises(TypeError, match=r"missing 1 required positional argument: 'num_envs'"):
        F1LapVectorEnv(track="seed_sector")
    with pytest.raises(TypeError, match=r"got multiple values for argument 'track'"):
        F1LapEnv("seed_sector", track="seed_sector")


def test_positional_arguments_bind_in_order():
    bound = gym_env._Arguments("gp_circuit", 2, 40.0, 10.0, 100.0)
    assert (bound.track, bound.laps, bound.start_speed_mps) == ("gp_circuit", 2, 40.0)
    assert (bound.control_hz, bound.physics_hz, bound.step_backend) == (10.0, 100.0, "auto")
    vec = vector_env._Arguments(4, "gp_circuit", *[None] * 9, AutoresetMode.SAME_STEP, 7)
    assert (vec.num_envs, vec.track, vec.params, vec.render_mode) == (4, "gp_circuit", None, None)
    assert (vec.autoreset_mode, vec.max_episode_steps) == (AutoresetMode.SAME_STEP, 7)


@pytest.mark.skipif(importlib.util.find_spec("gymnax") is None, reason="gymnax not installed")
def test_gymnax_make_unknown_keyword():
    import f1_env.gymnax

    with pytest.raises(TypeError, match=r"^make\(\) got an unexpected keyword argument 'lap'$"):
        f1_env.gymnax.make("F1Lap-v0", lap=2)
