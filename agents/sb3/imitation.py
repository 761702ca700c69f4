"""Warm start for learned drivers: imitation of the QSS driver (DAgger).

The QSS driver is run from randomized starts through the batched functional core (one
``vmap``-ed ``lax.scan``), and the policy network of a stable-baselines3 model is fitted to its
actions by least squares on the deterministic action. DAgger rounds then let the fitted policy
drive (its weights evaluated in JAX inside the same batched rollout) and label the states it
reaches with the QSS driver's actions. RL (``train.py --warm-start qss``) then starts from a car
that already laps.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import torch

from f1_env.envs import core, rollout

_ACTIVATIONS = {
    "Tanh": jnp.tanh,
    "ReLU": jax.nn.relu,
    "ELU": jax.nn.elu,
    "LeakyReLU": jax.nn.leaky_relu,
    "GELU": jax.nn.gelu,
    "SiLU": jax.nn.silu,
}


def actor_weights(model):
    """The deterministic actor of an SB3 PPO/SAC ``MlpPolicy`` as a pytree of arrays,
    ``((W, b, activation), ...)``, for :func:`actor_apply`."""
    if hasattr(model.policy, "actor"):  # SAC: squashed Gaussian
        seq, head = model.policy.actor.latent_pi, model.policy.actor.mu
    else:
        seq, head = model.policy.mlp_extractor.policy_net, model.policy.action_net
    layers, names = [], []
    for module in list(seq) + [head]:
        kind = type(module).__name__
        if kind == "Linear":
            layers.append(
                (
                    jnp.asarray(module.weight.detach().numpy()),
                    jnp.asarray(module.bias.detach().numpy()),
                )
            )
            names.append("identity")
        elif kind in _ACTIVATIONS:
            names[-1] = kind
        else:
            raise ValueError(f"unsupported layer {kind} in the policy network")
    squash = "tanh" if hasattr(model.policy, "actor") else "clip"
    return tuple(layers), (tuple(names), squash)


def actor_apply(layers, structure, obs):
    """Deterministic action of the actor given by :func:`actor_weights` (pure JAX)."""
    names, squash = structure
    x = obs
    for (w, b), name in zip(layers, names):
        x = x @ w.T + b
        if name != "identity":
            x = _ACTIVATIONS[name](x)
    return jnp.tanh(x) if squash == "tanh" else jnp.clip(x, -1.0, 1.0)


def _episodes(track, params, episodes, seed):
    ep = core.make_params(track, params, randomize_start=True)
    return ep, rollout.max_steps(ep), jax.random.split(jax.random.PRNGKey(seed), episodes)


@functools.partial(jax.jit, static_argnames=("expert", "structure", "steps"))
def _record(keys, layers, ep, *, expert, structure, steps, noise, beta):
    """Batched runs that execute the learner's action (or, with probability ``beta`` per
    episode, the expert's) and record the expert's label at every state visited."""

    def run(key):
        k_reset, k_noise, k_mix = jax.random.split(key, 3)
        use_expert = jax.random.uniform(k_mix) < beta

        def policy(layers, obs, k):
            label = expert(obs)
            act = (
                label
                if structure is None
                else jnp.where(use_expert, label, actor_apply(layers, structure, obs))
            )
            return act.at[0].add(noise * jax.random.normal(k, (), obs.dtype))

        _, final, recs = rollout.run(
            policy, layers, k_reset, ep, steps, step_keys=jax.random.split(k_noise, steps)
        )
        labels = jax.vmap(expert)(recs["obs"])
        return recs["obs"], labels, recs["valid"], final.reason, final.time_s

    return jax.vmap(run)(keys)


def qss_demonstrations(
    track,
    driver,
    params=None,
    *,
    episodes: int = 32,
    seed: int = 0,
    noise: float = 0.0,
    learner=None,
    beta: float = 0.0,
):
    """(observations, expert actions) over ``episodes`` randomized starts.

    The expert is ``driver.jax_policy``. Without ``learner`` the expert drives; with a learner
    (an SB3 model) the learner drives and the expert labels the states it reaches (DAgger),
    except in a fraction ``beta`` of the episodes. ``noise`` > 0 perturbs the executed steering
    (not the labels) so the data covers recoveries from small errors (DART-style).
    Also returns the episodes' termination reasons and times.
    """
    ep, steps, keys = _episodes(track, params, episodes, seed)
    layers, structure = (None, None) if learner is None else actor_weights(learner)
    o, a, v, reason, time_s = _record(
        keys,
        layers,
        ep,
        expert=driver.jax_policy,
        structure=structure,
        steps=steps,
        noise=jnp.float32(noise),
        beta=jnp.float32(beta),
    )
    v = np.asarray(v).reshape(-1)
    return (
        np.asarray(o).reshape(-1, core.OBS_SIZE)[v],
        np.asarray(a).reshape(-1, 3)[v],
        np.asarray(reason),
        np.asarray(time_s),
    )


def fit_policy(
    model,
    observations,
    actions,
    *,
    epochs: int = 30,
    batch_size: int = 512,
    lr: float = 1e-3,
    seed: int = 0,
    sac_log_std: float | None = -3.0,
) -> float:
    """Fit the SB3 policy's deterministic action to ``actions`` (MSE); returns the final loss.

    PPO: the Gaussian mean (its ``log_std`` parameter is left as configured). SAC: the
    squashed mean ``tanh(mu)``; its state-dependent log std is pulled to ``sac_log_std``.
    The value function / critics are not touched.
    """
    policy = model.policy
    gen = torch.Generator().manual_seed(seed)
    obs = torch.as_tensor(observations, dtype=torch.float32)
    act = torch.as_tensor(np.clip(actions, -1.0, 1.0), dtype=torch.float32)
    from agents.sb3.training import actor_parameters

    # PPO's log_std parameter stays as configured (the fit is of the mean only).
    log_std = getattr(policy, "log_std", None)
    params = [p for p in actor_parameters(model) if p is not log_std]
    opt = torch.optim.Adam(params, lr=lr)
    loss = torch.tensor(0.0)
    for _ in range(epochs):
        perm = torch.randperm(obs.shape[0], generator=gen)
        for i in range(0, obs.shape[0], batch_size):
            idx = perm[i : i + batch_size]
            mean, log_std = _action_mean(policy, obs[idx])
            loss = torch.mean((mean - act[idx]) ** 2)
            if log_std is not None and sac_log_std is not None:
                loss = loss + 1e-2 * torch.mean((log_std - sac_log_std) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
    return float(loss.detach())


def _action_mean(policy, obs):
    if hasattr(policy, "actor"):  # SAC: squashed Gaussian; its deterministic action
        mu, log_std, _ = policy.actor.get_action_dist_params(obs)
        return torch.tanh(mu), log_std
    features = policy.extract_features(obs, policy.pi_features_extractor)
    latent_pi = policy.mlp_extractor.forward_actor(features)
    return torch.clamp(policy.action_net(latent_pi), -1.0, 1.0), None


def dagger(
    model,
    track,
    driver,
    params=None,
    *,
    iterations: int = 6,
    episodes: int = 32,
    noise: float = 0.03,
    epochs: int = 40,
    refit_epochs: int = 15,
    seed: int = 0,
    log=None,
) -> list[dict]:
    """Fit ``model``'s policy to ``driver`` (the QSS driver) by DAgger and keep the best fit.

    Round 0 records the driver itself from ``episodes`` randomized starts (steering noise
    ``noise``) and fits the policy to it (``epochs``). Each further round lets the fitted policy
    drive from new randomized starts, labels every state it reaches with the driver's action,
    adds them to the data set and refits (``refit_epochs``): the policy learns to act in the
    states its own errors lead to, which plain cloning never sees. Each round's own episodes
    grade the fit of the round before (lap completion, mean lap time); the policy is left at
    the best-graded fit. Returns one record per graded fit.
    """
    obs, act, _, _ = qss_demonstrations(
        track, driver, params, episodes=episodes, seed=seed, noise=noise
    )
    loss = fit_policy(model, obs, act, epochs=epochs, seed=seed)
    history, best, best_state = [], None, None
    for k in range(1, iterations + 1):
        o, a, reason, time_s = qss_demonstrations(
            track, driver, params, episodes=episodes, seed=seed + 1000 * k, learner=model
        )
        done = reason == core.REASONS.index("lap_completed")
        rec = {
            "round": k - 1,
            "samples": int(obs.shape[0]),
            "mse": loss,
            "completion_rate": float(done.mean()),
            "mean_lap_time_s": float(time_s[done].mean()) if done.any() else None,
        }
        history.append(rec)
        if log is not None:
            log(rec)
        score = (rec["completion_rate"], -(rec["mean_lap_time_s"] or np.inf))
        if best is None or score > best:
            best = score
            best_state = {n: t.detach().clone() for n, t in model.policy.state_dict().items()}
        if k == iterations:
            break
        obs, act = np.concatenate([obs, o]), np.concatenate([act, a])
        loss = fit_policy(model, obs, act, epochs=refit_epochs, seed=seed + k)
    model.policy.load_state_dict(best_state)
    return history
