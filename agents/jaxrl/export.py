"""Export of the JAX PPO to stable-baselines3 and back: :func:`to_sb3`, :func:`from_sb3`."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from agents.jaxrl.networks import ACTION_SIZE, OBS_VAR_EPS, ObsStats, obs_scale
from f1_env.envs import core


def folded_layers(layers, offset, scale):
    """``layers`` with the input normalisation ``(obs - offset) / scale`` folded into the
    first layer, so that they act on raw observations."""
    first = dict(layers[0])
    w = first["w"] / scale[:, None]
    first["b"] = first["b"] - offset / scale @ first["w"]
    first["w"] = w
    return [first] + list(layers[1:])


def sb3_policy_kwargs(cfg) -> dict:
    import torch.nn as nn

    act = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "silu": nn.SiLU}[cfg.activation]
    return dict(
        net_arch=dict(pi=list(cfg.pi_hidden), vf=list(cfg.vf_hidden)),
        activation_fn=act,
        log_std_init=float(np.mean(cfg.log_std_init)),
        ortho_init=True,
    )


def to_sb3(net: dict, stats: ObsStats, cfg, env, sb3_kwargs: dict | None = None):
    """A stable-baselines3 ``PPO`` whose ``MlpPolicy`` holds these weights (normalisation
    folded in). ``env`` gives the spaces (an ``F1LapEnv``)."""
    import torch
    from stable_baselines3 import PPO

    offset, scale = (np.asarray(x, np.float64) for x in obs_scale(stats))
    net = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), net)
    model = PPO(
        "MlpPolicy",
        env,
        device="cpu",
        policy_kwargs=sb3_policy_kwargs(cfg),
        gamma=cfg.gamma,
        gae_lambda=cfg.gae_lambda,
        clip_range=cfg.clip_eps,
        ent_coef=cfg.ent_coef,
        vf_coef=cfg.vf_coef,
        max_grad_norm=cfg.max_grad_norm,
        n_epochs=cfg.num_epochs,
        learning_rate=cfg.learning_rate,
        **(sb3_kwargs or {}),
    )
    pol = model.policy
    pairs = [
        (pol.mlp_extractor.policy_net, pol.action_net, folded_layers(net["pi"], offset, scale)),
        (pol.mlp_extractor.value_net, pol.value_net, folded_layers(net["vf"], offset, scale)),
    ]
    with torch.no_grad():
        for body, head, layers in pairs:
            linears = [m for m in body if isinstance(m, torch.nn.Linear)] + [head]
            if len(linears) != len(layers):
                raise ValueError("network layout differs from the SB3 policy's")
            for lin, layer in zip(linears, layers):
                lin.weight.copy_(torch.as_tensor(layer["w"].T, dtype=torch.float32))
                lin.bias.copy_(torch.as_tensor(layer["b"], dtype=torch.float32))
        pol.log_std.copy_(torch.as_tensor(net["log_std"], dtype=torch.float32))
    return model


def from_sb3(model) -> tuple[dict, ObsStats, dict]:
    """``(net, stats, layout)`` of an SB3 ``PPO`` ``MlpPolicy`` (the inverse of
    :func:`to_sb3`): its weights as this module's networks, identity normalisation (the
    model acts on raw observations) and ``layout`` (pi_hidden, vf_hidden, activation) for
    the config. Raises ValueError for another kind of model."""
    import torch

    policy = getattr(model, "policy", None)
    extractor = getattr(policy, "mlp_extractor", None)
    if extractor is None or not hasattr(policy, "action_net"):
        raise ValueError(f"{type(model).__name__}: not an SB3 PPO MlpPolicy model")
    names = {
        nn_cls.__name__: key
        for key, nn_cls in (
            ("tanh", torch.nn.Tanh),
            ("relu", torch.nn.ReLU),
            ("elu", torch.nn.ELU),
            ("silu", torch.nn.SiLU),
        )
    }

    def layers(body, head):
        linears = [m for m in body if isinstance(m, torch.nn.Linear)] + [head]
        acts = {type(m).__name__ for m in body if not isinstance(m, torch.nn.Linear)}
        return (
            [
                {
                    "w": jnp.asarray(m.weight.detach().numpy().T),
                    "b": jnp.asarray(m.bias.detach().numpy()),
                }
                for m in linears
            ],
            acts,
        )

    pi, pi_acts = layers(extractor.policy_net, policy.action_net)
    vf, vf_acts = layers(extractor.value_net, policy.value_net)
    acts = pi_acts | vf_acts
    if len(acts) != 1 or next(iter(acts)) not in names:
        raise ValueError(f"unsupported activation(s) {sorted(acts)} in the SB3 policy")
    if pi[0]["w"].shape[0] != core.OBS_SIZE or pi[-1]["w"].shape[1] != ACTION_SIZE:
        raise ValueError("the SB3 policy's observation or action size is not F1Lap-v0's")
    log_std = jnp.asarray(policy.log_std.detach().numpy())
    n = core.OBS_SIZE
    stats = ObsStats(jnp.asarray(1e6, jnp.float32), jnp.zeros(n), jnp.full(n, 1.0 - OBS_VAR_EPS))
    layout = dict(
        pi_hidden=tuple(int(l["w"].shape[1]) for l in pi[:-1]),
        vf_hidden=tuple(int(l["w"].shape[1]) for l in vf[:-1]),
        activation=names[next(iter(acts))],
    )
    return {"pi": pi, "vf": vf, "log_std": log_std}, stats, layout
