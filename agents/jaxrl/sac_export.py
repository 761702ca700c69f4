"""Export of the JAX SAC to stable-baselines3 (:func:`to_sb3`: actor, critics, targets and
entropy coefficient) and back (:func:`actor_from_sb3`: the actor, for acting in JAX)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from agents.jaxrl.export import folded_layers
from agents.jaxrl.networks import ObsStats, obs_scale
from agents.jaxrl.sac_networks import ACTION_SIZE
from f1_env.envs import core


def _critic_folded(layers, offset, scale):
    """A critic's layers with the observation part of its input normalisation folded in."""
    pad = lambda x, v: np.concatenate([x, np.full(ACTION_SIZE, v)])
    return folded_layers(layers, pad(offset, 0.0), pad(scale, 1.0))


def to_sb3(net: dict, stats: ObsStats, cfg, env, sb3_kwargs: dict | None = None):
    """A stable-baselines3 ``SAC`` whose ``MlpPolicy`` holds these weights: actor, critics,
    target critics and entropy coefficient (normalisation folded in). ``env`` gives the
    spaces (an ``F1LapEnv``)."""
    import torch
    from stable_baselines3 import SAC

    offset, scale = (np.asarray(x, np.float64) for x in obs_scale(stats))
    net = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), net)
    model = SAC(
        "MlpPolicy",
        env,
        device="cpu",
        gamma=cfg.gamma,
        tau=cfg.tau,
        learning_rate=cfg.learning_rate,
        batch_size=cfg.batch_size,
        buffer_size=1,
        learning_starts=cfg.learning_starts,
        target_entropy=cfg.entropy_target,
        ent_coef=f"auto_{cfg.init_alpha}",
        policy_kwargs=dict(net_arch=dict(pi=list(cfg.pi_hidden), qf=list(cfg.qf_hidden))),
        **(sb3_kwargs or {}),
    )

    def load(linears, layers):
        if len(linears) != len(layers):
            raise ValueError("network layout differs from the SB3 policy's")
        for lin, layer in zip(linears, layers):
            lin.weight.copy_(torch.as_tensor(layer["w"].T, dtype=torch.float32))
            lin.bias.copy_(torch.as_tensor(layer["b"], dtype=torch.float32))

    linears = lambda seq: [m for m in seq if isinstance(m, torch.nn.Linear)]
    actor = net["actor"]
    latent = folded_layers(actor["latent"], offset, scale)
    with torch.no_grad():
        load(linears(model.actor.latent_pi), latent)
        load([model.actor.mu, model.actor.log_std], [actor["mu"], actor["log_std"]])
        for critic, key in ((model.critic, "critics"), (model.critic_target, "targets")):
            for q_net, layers in zip(critic.q_networks, net[key]):
                load(linears(q_net), _critic_folded(layers, offset, scale))
        model.log_ent_coef.copy_(
            torch.as_tensor(np.atleast_1d(net["log_alpha"]), dtype=torch.float32)
        )
    return model


def actor_from_sb3(model) -> dict:
    """The acting policy (:func:`acting_policy`'s pytree, identity normalisation) of an SB3
    ``SAC`` ``MlpPolicy``: its actor's weights as this module's, for :func:`policy_apply`
    (the inverse of :func:`to_sb3`'s actor part). Raises ValueError for another model."""
    import torch

    actor = getattr(model, "actor", None)
    if actor is None or not hasattr(actor, "latent_pi") or not hasattr(actor, "mu"):
        raise ValueError(f"{type(model).__name__}: not an SB3 SAC MlpPolicy model")
    if any(not isinstance(m, (torch.nn.Linear, torch.nn.ReLU)) for m in actor.latent_pi):
        raise ValueError("the SB3 SAC actor is not a ReLU MLP")
    as_layer = lambda m: {
        "w": jnp.asarray(m.weight.detach().numpy().T),
        "b": jnp.asarray(m.bias.detach().numpy()),
    }
    latent = [as_layer(m) for m in actor.latent_pi if isinstance(m, torch.nn.Linear)]
    if latent[0]["w"].shape[0] != core.OBS_SIZE or actor.mu.out_features != ACTION_SIZE:
        raise ValueError("the SB3 SAC actor's observation or action size is not F1Lap-v0's")
    net = {"latent": latent, "mu": as_layer(actor.mu), "log_std": as_layer(actor.log_std)}
    return {"actor": net, "offset": jnp.zeros(core.OBS_SIZE), "scale": jnp.ones(core.OBS_SIZE)}
