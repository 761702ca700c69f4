"""Action interfaces as Gymnasium environments: :class:`ActionInterface` and the registered ids.

``gymnasium.make("F1LapCommands-v0")`` is ``F1Lap-v0`` driven through the QSS driver's
commands, each held for 10 env steps (0.2 s); ``F1LapScaledSteer-v0`` and ``F1LapOneFoot-v0``
are the other interfaces of :mod:`f1_env.envs.interfaces`. Every id takes ``F1Lap-v0``'s
keyword arguments and ``action_repeat``. A policy trained on one of them runs on it with any
Gymnasium client (stable-baselines3, rl-baselines3-zoo, CleanRL); the shipped drivers record
the id and keyword arguments they drive (``agents/pretrained/*.json``: ``env_id``,
``env_kwargs``).

Example::

    >>> import gymnasium, f1_env
    >>> env = gymnasium.make("F1LapCommands-v0", track="seed_sector")
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample() * 0)
    >>> info["time_s"]  # one decision: 10 env steps of 0.02 s
    0.2
"""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from f1_env.envs import core, interfaces, programs
from f1_env.envs.gym_env import F1LapEnv
from f1_env.envs.options import check_action

ENTRY_POINT = "f1_env.envs.wrappers:make_env"


def _mapper(interface: str, vehicle, numba: bool):
    """``(obs, action) -> env action`` of ``interface`` for the car ``vehicle``: compiled by
    Numba from its jaxpr when ``numba`` (as the env's step, :mod:`f1_env.accel.jaxpr_numba`;
    a few microseconds a call against XLA's ~0.2 ms; the program written for this car before
    is loaded, not traced again), else jitted by XLA."""
    fn = lambda o, a: jnp.asarray(interfaces.env_action(interface, o, a, vehicle), jnp.float32)
    if numba:
        try:
            from f1_env.accel import jaxpr_numba

            example = np.zeros(core.OBS_SIZE, np.float32), np.zeros(3, np.float32)
            key = programs.params_key(vehicle)
            return jaxpr_numba.compiled(
                programs.numba_program(f"interface {interface}", lambda: fn, example, key)
            )
        except Exception as err:  # noqa: BLE001 - any failure keeps XLA's map
            gym.logger.warn(f"{interface}: the Numba map did not compile ({err}); using XLA")
    return jax.jit(fn)


class ActionInterface(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """``F1Lap-v0`` driven through an action interface (:mod:`f1_env.envs.interfaces`).

    ``step(action)`` is one decision: ``action`` (in ``Box(-1, 1, (3,))``, the interface's
    meaning) is held for ``action_repeat`` env steps (the interface's default when None),
    each turned into the env's (steer, throttle, brake) from that step's observation by
    :func:`f1_env.envs.interfaces.env_action`; the rewards are summed, an episode that ends on
    the way ends the decision, and ``info`` is the last env step's with its reward parts
    summed (they still add up to the reward). ``spec.max_episode_steps`` counts decisions.

    Args:
        env: an ``F1Lap-v0`` env (:class:`f1_env.envs.gym_env.F1LapEnv`, wrapped or not).
        interface: ``"qss_commands"``, ``"scaled_steer"``, ``"one_foot"`` or ``"controls"``.
        action_repeat: env steps per decision, in [1, 1000]; None: the interface's default.

    ## Version History
    * v0: initial version.
    """

    def __init__(self, env: gym.Env, interface: str, action_repeat: int | None = None):
        spec = interfaces.get(interface)
        repeat = spec.action_repeat if action_repeat is None else action_repeat
        repeat = interfaces.check_action_repeat(repeat)
        if not isinstance(env.unwrapped, F1LapEnv):
            raise ValueError(
                f"ActionInterface wraps an F1Lap-v0 env (f1_env.envs.gym_env.F1LapEnv), got "
                f"{type(env.unwrapped).__name__}"
            )
        gym.utils.RecordConstructorArgs.__init__(
            self, interface=interface, action_repeat=action_repeat
        )
        gym.Wrapper.__init__(self, env)
        self.interface, self.action_repeat = interface, repeat
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.metadata = dict(
            env.metadata, render_fps=float(env.metadata.get("render_fps", 50.0)) / repeat
        )
        self._obs = None
        self._parts = None  # the info keys of the reward's parts
        # (id(vehicle), numba) -> (vehicle, compiled map): a pool's tracks differ in air
        self._maps = {}

    def env_action(self, obs, action) -> np.ndarray:
        """The env's (steer, throttle, brake) for the policy's ``action`` at observation
        ``obs`` (one env step of a decision)."""
        a = np.asarray(action, np.float32)
        return np.asarray(self._map()(np.asarray(obs, np.float32), a), np.float32)

    def _map(self):
        vehicle = self.env.unwrapped.env_params.vehicle
        numba = getattr(self.env.unwrapped, "step_backend", "xla") == "numba"
        hit = self._maps.get((id(vehicle), numba))
        if hit is None or hit[0] is not vehicle:
            hit = (vehicle, _mapper(self.interface, vehicle, numba))
            self._maps[(id(vehicle), numba)] = hit
        return hit[1]

    @property
    def max_episode_steps(self) -> int:
        """The env's time limit in decisions."""
        return math.ceil(self.env.unwrapped.max_episode_steps / self.action_repeat)

    @property
    def spec(self) -> EnvSpec | None:
        spec = self.env.spec
        if spec is None:
            return None
        if spec.entry_point != ENTRY_POINT:  # wrapped by hand: Gymnasium's record of it
            return super().spec
        if spec.max_episode_steps is None or spec.max_episode_steps == getattr(
            self.env.unwrapped, "max_episode_steps", None
        ):
            spec = dataclasses.replace(spec, max_episode_steps=self.max_episode_steps)
        return spec

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs
        return obs, info

    def step(self, action):
        if self._obs is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        command = check_action(action)  # the env's checks and messages; the interface clips
        drive = self._map()
        total, parts = 0.0, {}
        for _ in range(self.action_repeat):
            a = np.asarray(drive(self._obs, command), np.float32)  # = self.env_action
            obs, reward, terminated, truncated, info = self.env.step(a)
            self._obs = obs
            total += reward
            if self.action_repeat > 1:
                for k in self._parts or self._reward_parts(info):
                    parts[k] = parts.get(k, 0.0) + info[k]
            if terminated or truncated:
                break
        info.update(parts)
        return obs, total, terminated, truncated, info

    def _reward_parts(self, info) -> list[str]:
        self._parts = [k for k in info if k.startswith("reward_")]
        return self._parts


def make_env(interface: str, action_repeat: int | None = None, **kwargs) -> gym.Env:
    """The entry point of the interface ids: ``F1Lap-v0`` with ``kwargs``, wrapped in
    :class:`ActionInterface`."""
    interfaces.get(interface)
    if action_repeat is not None:
        interfaces.check_action_repeat(action_repeat)
    return ActionInterface(F1LapEnv(**kwargs), interface, action_repeat)
