"""Env transformations of the JAX trainers that are not action interfaces: auto-reset of a
batch, one decision of a batch (:func:`f1_env.envs.interfaces.step`, vmapped), and the
lateral shaping potential. The interfaces themselves are :mod:`f1_env.envs.interfaces`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from f1_env.envs import core, interfaces


def auto_reset(key, env_params: core.EnvParams, done, state, obs):
    """``(state, obs)`` of a batch with every env that is ``done`` reset (its own key)."""
    obs_r, state_r = jax.vmap(core.reset, (0, core.params_axis(env_params)))(
        jax.random.split(key, obs.shape[0]), env_params
    )
    pick = lambda new, old: jnp.where(done.reshape(done.shape + (1,) * (new.ndim - 1)), new, old)
    return jax.tree_util.tree_map(pick, state_r, state), pick(obs_r, obs)


def repeated_step(cfg, env_params: core.EnvParams, env_state, obs, action):
    """One decision of every env (batched): :func:`f1_env.envs.interfaces.step` with the
    config's ``interface`` and ``action_repeat``."""
    one = lambda st, o, a, p: interfaces.step(cfg.interface, cfg.action_repeat, st, o, a, p)
    return jax.vmap(one, (0, 0, 0, core.params_axis(env_params)))(
        env_state, obs, action, env_params
    )


_N_INDEX = core.OBS_NAMES.index("n")


def lateral_potential(obs, cfg):
    """Phi of the lateral shaping from raw observations (``n`` is observed as n / 6 m)."""
    return -cfg.lateral_shaping_s * obs[..., _N_INDEX] ** 2
