"""The networks of the JAX SAC, as SB3's ``MlpPolicy`` for SAC lays them out: a ReLU actor
(the mean and log-std heads on one latent) squashed by a tanh, twin critics on the
observation and the action with their Polyak targets, and the deterministic acting policy."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from agents.jaxrl.networks import ObsStats, obs_scale
from f1_env.envs import core

ACTION_SIZE = 3
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # SB3's clamp of the actor's log std
TANH_EPS = 1e-6  # SB3's epsilon in the log-probability of the tanh squashing


def _linear(key, n_in, n_out, scale=1.0):
    """PyTorch's default ``nn.Linear`` initialisation (uniform +-1/sqrt(n_in)), scaled."""
    k_w, k_b = jax.random.split(key)
    bound = 1.0 / math.sqrt(n_in)
    return {
        "w": scale * jax.random.uniform(k_w, (n_in, n_out), jnp.float32, -bound, bound),
        "b": scale * jax.random.uniform(k_b, (n_out,), jnp.float32, -bound, bound),
    }


def _mlp(key, sizes):
    keys = jax.random.split(key, len(sizes) - 1)
    return [_linear(k, a, b) for k, a, b in zip(keys, sizes[:-1], sizes[1:])]


def relu_mlp(layers, x):
    for i, layer in enumerate(layers):
        x = x @ layer["w"] + layer["b"]
        if i < len(layers) - 1:
            x = jax.nn.relu(x)
    return x


def init_networks(key, cfg, obs_size: int = core.OBS_SIZE) -> dict:
    """Actor (latent MLP, mean and log-std heads), two critics and their targets, and the
    log of the entropy coefficient. The heads start small (x0.01) about ``initial_action``
    and ``log_std_init``, so a fresh actor is that action with that noise."""
    k_lat, k_mu, k_ls, k_q1, k_q2 = jax.random.split(key, 5)
    latent = _mlp(k_lat, (obs_size, *cfg.pi_hidden))
    mu = _linear(k_mu, cfg.pi_hidden[-1], ACTION_SIZE, 0.01)
    mu["b"] = mu["b"] + jnp.asarray(cfg.initial_action, jnp.float32)
    log_std = _linear(k_ls, cfg.pi_hidden[-1], ACTION_SIZE, 0.01)
    log_std["b"] = log_std["b"] + jnp.asarray(cfg.log_std_init, jnp.float32)
    sizes = (obs_size + ACTION_SIZE, *cfg.qf_hidden, 1)
    critics = [_mlp(k_q1, sizes), _mlp(k_q2, sizes)]
    return {
        "actor": {"latent": latent, "mu": mu, "log_std": log_std},
        "critics": critics,
        "targets": jax.tree_util.tree_map(jnp.copy, critics),
        "log_alpha": jnp.log(jnp.asarray(cfg.init_alpha, jnp.float32)),
    }


def actor_dist(actor, x):
    """(mean, log std) of the Gaussian before the tanh."""
    h = jax.nn.relu(relu_mlp(actor["latent"], x))
    mean = h @ actor["mu"]["w"] + actor["mu"]["b"]
    log_std = jnp.clip(h @ actor["log_std"]["w"] + actor["log_std"]["b"], LOG_STD_MIN, LOG_STD_MAX)
    return mean, log_std


def sample_action(actor, x, key):
    """(action in (-1, 1), its log-probability) of the tanh-squashed Gaussian."""
    mean, log_std = actor_dist(actor, x)
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
    a = jnp.tanh(u)
    z = (u - mean) * jnp.exp(-log_std)
    logp = jnp.sum(-0.5 * z * z - log_std - 0.5 * jnp.log(2.0 * jnp.pi), axis=-1)
    logp = logp - jnp.sum(jnp.log(1.0 - a * a + TANH_EPS), axis=-1)
    return a, logp


def q_values(critics, x, action):
    """(Q1, Q2) of normalised observations and actions."""
    xa = jnp.concatenate([x, action], axis=-1)
    return tuple(relu_mlp(c, xa)[..., 0] for c in critics)


def acting_policy(net: dict, stats: ObsStats) -> dict:
    offset, scale = obs_scale(stats)
    return {"actor": net["actor"], "offset": offset, "scale": scale}


def policy_apply(policy: dict, obs):
    """Deterministic action (tanh of the mean), as SB3's ``predict(deterministic=True)``."""
    mean, _ = actor_dist(policy["actor"], (obs - policy["offset"]) / policy["scale"])
    return jnp.tanh(mean)
