"""stable-baselines3 ``VecEnv`` over the batched F1Lap-v0 (one ``vmap``-ed step for all envs).

    from f1_env.envs.sb3 import F1LapSB3VecEnv
    venv = F1LapSB3VecEnv(num_envs=8, track="seed_sector", seed=0)
    model = PPO("MlpPolicy", venv)

SB3 conventions: ``step`` returns ``(obs, rewards, dones, infos)`` with one info dict per
env; an ended episode's last observation is in ``infos[i]["terminal_observation"]``, time-limit
ends set ``infos[i]["TimeLimit.truncated"]``, and ``infos[i]["episode"]`` holds the return and
length (as ``Monitor`` would) plus the lap result.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from f1_env.envs import core
from f1_env.envs.options import check_action
from f1_env.envs.vector_env import F1LapVectorEnv, info_at


class F1LapSB3VecEnv(VecEnv):
    def __init__(self, num_envs: int = 8, seed: int | None = None, **env_kwargs: Any):
        self.venv = F1LapVectorEnv(num_envs, autoreset_mode=AutoresetMode.SAME_STEP, **env_kwargs)
        super().__init__(
            num_envs, self.venv.single_observation_space, self.venv.single_action_space
        )
        self._seed = seed
        self._actions = None
        self._returns = np.zeros(num_envs)
        self._lengths = np.zeros(num_envs, dtype=np.int64)
        self.render_mode = None

    # -- SB3 API --------------------------------------------------------------------------
    def reset(self):
        obs, _ = self.venv.reset(seed=self._seed)
        self._seed = None  # later resets continue the seeded streams
        self._returns[:] = 0.0
        self._lengths[:] = 0
        return obs

    def step_async(self, actions):
        self._actions = check_action(actions, self.num_envs)  # the env's own checks

    def step_wait(self):
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        self._returns += rewards
        self._lengths += 1
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            end = info_at(info["final_info"], i)
            end.pop("reason")
            infos[i] = {
                "terminal_observation": info["final_obs"][i],
                "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                "episode": {"r": float(self._returns[i]), "l": int(self._lengths[i])},
                "reason": core.REASONS[int(info["reason"][i])],
                **end,
            }
            self._returns[i] = 0.0
            self._lengths[i] = 0
        return obs, rewards.astype(np.float32), dones, infos

    def close(self):
        self.venv.close()

    def seed(self, seed: int | None = None):
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.venv, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self.venv, method_name)(*args, **kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._indices(indices)]

    def _indices(self, indices):
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices
