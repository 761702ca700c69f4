"""Networks, observation statistics and distributions of the JAX trainers (SB3's layouts).

The policy and value MLPs are SB3's ``MlpPolicy`` for PPO (orthogonal initialisation), so a
trained policy exports to a standard SB3 zip (:mod:`agents.jaxrl.export`); the observation
statistics are a running mean and variance whose normalisation is folded into the first
layer on export.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from f1_env.envs import core

ACTION_SIZE = 3
# Added to the running variance before scaling: the observations are designed to be O(1), so
# a feature that is (nearly) constant in training is never amplified more than 10x.
OBS_VAR_EPS = 1e-2
ACTIVATIONS = {"tanh": jnp.tanh, "relu": jax.nn.relu, "elu": jax.nn.elu, "silu": jax.nn.silu}


def _orthogonal(key, n_in, n_out, gain):
    return jax.nn.initializers.orthogonal(gain)(key, (n_in, n_out), jnp.float32)


def init_network(key, cfg, obs_size: int = core.OBS_SIZE) -> dict:
    """SB3 ``MlpPolicy`` layout with its orthogonal initialisation (gains sqrt 2, 0.01 for
    the action head, 1 for the value head). Weights are (in, out)."""

    def mlp(key, sizes, head_gain):
        keys = jax.random.split(key, len(sizes))
        layers = []
        for i, (k, n_in, n_out) in enumerate(zip(keys, sizes[:-1], sizes[1:])):
            gain = head_gain if i == len(sizes) - 2 else math.sqrt(2.0)
            layers.append({"w": _orthogonal(k, n_in, n_out, gain), "b": jnp.zeros(n_out)})
        return layers

    k_pi, k_vf = jax.random.split(key)
    pi = mlp(k_pi, (obs_size, *cfg.pi_hidden, ACTION_SIZE), 0.01)
    pi[-1]["b"] = jnp.asarray(cfg.initial_action, jnp.float32)
    vf = mlp(k_vf, (obs_size, *cfg.vf_hidden, 1), 1.0)
    return {"pi": pi, "vf": vf, "log_std": jnp.asarray(cfg.log_std_init, jnp.float32)}


def mlp_apply(layers, x, activation: str):
    act = ACTIVATIONS[activation]
    for i, layer in enumerate(layers):
        x = x @ layer["w"] + layer["b"]
        if i < len(layers) - 1:
            x = act(x)
    return x


class ObsStats(NamedTuple):
    """Running mean and variance of the observations (parallel Welford)."""

    count: jax.Array
    mean: jax.Array
    var: jax.Array


def obs_stats_init(obs_size: int = core.OBS_SIZE) -> ObsStats:
    # float32, not weakly typed: a restored or imported state then has the same types and
    # runs the programs compiled for a fresh one
    return ObsStats(jnp.asarray(1e-4, jnp.float32), jnp.zeros(obs_size), jnp.ones(obs_size))


def obs_stats_update(stats: ObsStats, batch) -> ObsStats:
    b_mean, b_var, b_count = batch.mean(0), batch.var(0), batch.shape[0]
    delta = b_mean - stats.mean
    total = stats.count + b_count
    mean = stats.mean + delta * b_count / total
    m2 = stats.var * stats.count + b_var * b_count + delta**2 * stats.count * b_count / total
    return ObsStats(total, mean, m2 / total)


def obs_scale(stats: ObsStats):
    """(offset, scale): the network sees ``(obs - offset) / scale``."""
    return stats.mean, jnp.sqrt(stats.var + OBS_VAR_EPS)


def gaussian_log_prob(mean, log_std, x):
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z * z - log_std - 0.5 * jnp.log(2.0 * jnp.pi), axis=-1)


def gaussian_entropy(log_std):
    return jnp.sum(log_std + 0.5 * jnp.log(2.0 * jnp.pi * jnp.e), axis=-1)


# --- Acting policy (for evaluation and export) ------------------------------------------


def acting_policy(net: dict, stats: ObsStats) -> dict:
    """The deterministic actor as a pytree: policy layers and the normalisation."""
    offset, scale = obs_scale(stats)
    return {"pi": net["pi"], "offset": offset, "scale": scale}


def policy_apply(policy: dict, obs, *, activation: str = "tanh"):
    """Deterministic action of :func:`acting_policy`'s pytree (the Gaussian's mean, clipped
    to the action box as SB3's ``predict`` does)."""
    x = (obs - policy["offset"]) / policy["scale"]
    return jnp.clip(mlp_apply(policy["pi"], x, activation), -1.0, 1.0)


@functools.cache
def policy_apply_for(activation: str):
    """:func:`policy_apply` with its activation bound (one object per activation, so that
    :func:`f1_env.envs.rollout.rollout` compiles once per architecture)."""
    return functools.partial(policy_apply, activation=activation)
