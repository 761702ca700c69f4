"""Warm start for learned drivers: behaviour cloning of the QSS driver.

The QSS driver is run from randomized starts through the batched functional core (one
``vmap``-ed ``lax.scan``), and the policy network of a stable-baselines3 model is fitted to its
actions by least squares on the action mean. RL then starts from a car that already laps.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import torch

from f1_env import core


def qss_demonstrations(track, driver, params=None, *, episodes: int = 32, seed: int = 0,
                       noise: float = 0.0):
    """(observations, actions) of ``driver.jax_policy`` over ``episodes`` randomized starts.

    ``noise`` > 0 perturbs the executed steering (not the recorded labels) so the data covers
    recoveries from small errors (DART-style).
    """
    ep = core.make_params(track, params, randomize_start=True)
    steps = int(np.ceil(float(ep.max_time_s) / float(ep.control_dt_s)))

    def run(key):
        k_reset, k_noise = jax.random.split(key)
        obs, state = core.reset(k_reset, ep)

        def body(carry, k):
            obs, state = carry
            act = driver.jax_policy(obs)
            executed = act.at[0].add(noise * jax.random.normal(k, (), obs.dtype))
            obs2, state2, *_ = core.step(None, state, executed, ep)
            valid = ~state.done
            return (obs2, state2), (obs, act, valid)

        _, (o, a, v) = jax.lax.scan(body, (obs, state), jax.random.split(k_noise, steps))
        return o, a, v

    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    o, a, v = jax.jit(jax.vmap(run))(keys)
    v = np.asarray(v).reshape(-1)
    return np.asarray(o).reshape(-1, core.OBS_SIZE)[v], np.asarray(a).reshape(-1, 3)[v]


def fit_policy(model, observations, actions, *, epochs: int = 30, batch_size: int = 512,
               lr: float = 1e-3, seed: int = 0) -> float:
    """Fit the SB3 policy's action mean to ``actions`` (MSE); returns the final loss."""
    policy = model.policy
    gen = torch.Generator().manual_seed(seed)
    obs = torch.as_tensor(observations, dtype=torch.float32)
    act = torch.as_tensor(np.clip(actions, -1.0, 1.0), dtype=torch.float32)
    params = [p for n, p in policy.named_parameters()
              if not n.startswith(("value_net", "mlp_extractor.value_net", "critic", "log_std"))]
    opt = torch.optim.Adam(params, lr=lr)
    loss = torch.tensor(0.0)
    for _ in range(epochs):
        perm = torch.randperm(obs.shape[0], generator=gen)
        for i in range(0, obs.shape[0], batch_size):
            idx = perm[i:i + batch_size]
            mean = _action_mean(policy, obs[idx])
            loss = torch.mean((mean - act[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
    return float(loss.detach())


def _action_mean(policy, obs):
    if hasattr(policy, "actor"):  # SAC: squashed Gaussian; its deterministic action
        return policy.actor(obs, deterministic=True)
    features = policy.extract_features(obs, policy.pi_features_extractor)
    latent_pi = policy.mlp_extractor.forward_actor(features)
    return torch.clamp(policy.action_net(latent_pi), -1.0, 1.0)


def main(argv=None) -> int:
    """``python -m agents.imitation --out FILE``: a PPO driver cloned from the QSS driver."""
    import argparse
    import json
    import os
    import time

    from stable_baselines3 import PPO

    from agents.qss_driver import QSSDriver
    from f1_env import tracks
    from f1_env.sb3 import F1LapSB3VecEnv

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--track", default="seed_sector")
    ap.add_argument("--episodes", type=int, default=32, help="demonstration episodes")
    ap.add_argument("--noise", type=float, default=0.03, help="steering noise [-] when recording")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="model .zip to write")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(a.seed)
    np.random.seed(a.seed)
    track = tracks.get(a.track)
    started = time.time()
    obs, act = qss_demonstrations(track, QSSDriver(track), episodes=a.episodes, seed=a.seed,
                                  noise=a.noise)
    venv = F1LapSB3VecEnv(num_envs=8, seed=a.seed, track=a.track, randomize_start=True)
    model = PPO("MlpPolicy", venv, device="cpu", seed=a.seed, policy_kwargs=dict(
        log_std_init=-2.0, ortho_init=True, activation_fn=torch.nn.Tanh,
        net_arch=dict(pi=[256, 256], vf=[256, 256])))
    loss = fit_policy(model, obs, act, epochs=a.epochs, seed=a.seed)
    tmp = a.out + ".tmp.zip"
    model.save(tmp)
    os.replace(tmp, a.out)
    print(json.dumps({"samples": int(obs.shape[0]), "mse": loss,
                      "wall_time_s": round(time.time() - started, 1), **vars(a)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
