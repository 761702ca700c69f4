"""PPO trained end to end in JAX: rollout and update in one jitted program over vmapped envs.

The loop follows the PureJaxRL / brax layout: ``num_envs`` copies of the functional core
(:mod:`f1_env.envs.core`) step in one ``vmap``; ``num_steps`` steps are collected in a
``lax.scan``; GAE and ``num_epochs`` x ``num_minibatches`` clipped-objective updates with optax
follow in the same program, and ``updates_per_call`` such iterations run in one more
``lax.scan`` per host call. Several seeds train side by side in one program (``jax.vmap`` over
the whole training state), and the env batch is sharded over the devices when there are
several.

The networks are SB3's ``MlpPolicy`` for PPO (separate policy and value MLPs, a Gaussian with
a state-independent log std, actions clipped by the env), so a trained policy is exported to a
standard SB3 ``PPO`` zip (:func:`export_sb3`): the running observation normalisation is folded
into the first layers, so the exported model acts on the env's raw observations.

The policy acts through an action interface (``interface``, :mod:`f1_env.envs.interfaces`:
the env's controls, commands to the QSS driver, speed-scaled steering), each decision held for
``action_repeat`` env steps, as the interface's Gymnasium env (``F1LapCommands-v0``, ...)
does. :func:`from_sb3` reads a trained SB3 ``PPO`` back, to go on from it.

Episodes for training end as the env ends them (lap completed, crash, time limit) or after
``episode_steps`` steps. Time limits and ``episode_steps`` are truncations: the return is
bootstrapped with the value of the state reached (``r + gamma V(s')``), so reaching the time
limit is never a free exit. Only a crash or a completed lap is terminal.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from agents.jaxrl.acting import evaluator, unstack
from agents.jaxrl.export import from_sb3, to_sb3
from agents.jaxrl.networks import (
    ACTION_SIZE,
    ACTIVATIONS,
    ObsStats,
    acting_policy,
    gaussian_entropy,
    gaussian_log_prob,
    init_network,
    mlp_apply,
    obs_scale,
    obs_stats_init,
    obs_stats_update,
    policy_apply_for,
)
from agents.jaxrl.wrappers import auto_reset, lateral_potential, repeated_step
from f1_env.envs import core, interfaces

# The algorithm's export and acting, for the run loop (agents.jaxrl.run): learner.to_sb3, ...
__all__ = ["PPOConfig", "from_sb3", "make_evaluate", "make_init", "make_train_chunk",
           "shard_envs", "to_sb3", "unstack"]  # fmt: skip


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Hyperparameters of the JAX PPO loop (one YAML entry of ``agents/configs/ppo.yaml``)."""

    num_envs: int = 1024  # envs stepped in one vmap (per seed)
    num_steps: int = 32  # steps per env per update (the rollout length)
    num_epochs: int = 4  # passes over each rollout
    num_minibatches: int = 8  # minibatches per pass
    learning_rate: float = 3e-4
    anneal_lr: bool = True  # linear decay to 0 over the run
    gamma: float = 0.995  # 200-step (4 s) horizon at 50 Hz: longer than a braking zone
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    max_grad_norm: float = 0.5
    pi_hidden: tuple[int, ...] = (64, 64)
    vf_hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    log_std_init: tuple[float, float, float] = (-1.0, -1.0, -1.0)  # steer, throttle, brake
    initial_action: tuple[float, float, float] = (0.0, 0.0, -1.0)  # fresh policy's mean
    reward_scale: float = 1.0  # training reward = env reward x scale
    episode_steps: int = 1000  # training episodes are truncated after this many steps
    normalize_obs: bool = True
    updates_per_call: int = 10  # PPO iterations per jitted host call
    # Potential-based shaping of the training reward (Ng et al. 1999), r + gamma Phi(s') -
    # Phi(s) with Phi = -lateral_shaping_s (n / 6 m)^2: moving towards the centreline pays at
    # once, while over an episode the shaping adds up to the change of Phi alone, so the
    # width stays free to use. 0 disables it.
    lateral_shaping_s: float = 0.0
    # The first vf_warmup_updates PPO iterations train the value function only (the policy
    # and its std held): a policy started from a trained one (train.py --init) then meets
    # advantages from a critic that has learnt its returns, not from a random one.
    vf_warmup_updates: int = 0
    # What the policy's action means (f1_env.envs.interfaces): "controls" (the env's steer,
    # throttle, brake), "qss_commands" (a command to the QSS driver; a fresh command policy
    # is the plain QSS driver), "scaled_steer", "one_foot".
    interface: str = "controls"
    # Each decision is held for action_repeat env steps (the rewards summed; gamma, lambda
    # and episode_steps count decisions), as in the interface's Gymnasium env.
    action_repeat: int = 1

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def env_steps_per_update(self) -> int:
        return self.batch_size * self.action_repeat

    def check(self) -> None:
        """Raise ValueError naming the first bad field."""
        positive_ints = (
            "num_envs",
            "num_steps",
            "num_epochs",
            "num_minibatches",
            "episode_steps",
            "updates_per_call",
            "action_repeat",
        )
        for name in positive_ints:
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name} = {v!r}: must be an integer >= 1")
        if self.batch_size % self.num_minibatches:
            raise ValueError(
                f"num_envs x num_steps = {self.batch_size} is not divisible by "
                f"num_minibatches = {self.num_minibatches}"
            )
        for name in ("learning_rate", "clip_eps", "max_grad_norm", "reward_scale"):
            v = getattr(self, name)
            if not (
                isinstance(v, (int, float))
                and not isinstance(v, bool)
                and math.isfinite(v)
                and v > 0
            ):
                raise ValueError(f"{name} = {v!r}: must be a positive number")
        for name in ("gamma", "gae_lambda"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 < v <= 1.0):
                raise ValueError(f"{name} = {v!r}: must be in (0, 1]")
        if not (isinstance(self.vf_warmup_updates, int) and self.vf_warmup_updates >= 0):
            raise ValueError(
                f"vf_warmup_updates = {self.vf_warmup_updates!r}: must be an integer >= 0"
            )
        for name in ("vf_coef", "ent_coef", "lateral_shaping_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} = {v!r}: must be a number >= 0")
        if self.interface not in interfaces.NAMES:
            raise ValueError(f"interface = {self.interface!r}: one of {list(interfaces.NAMES)}")
        if self.interface == "controls" and self.action_repeat != 1:
            raise ValueError(
                f"action_repeat = {self.action_repeat}: the controls interface (F1Lap-v0) "
                "decides every env step; hold decisions with another interface"
            )
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation = {self.activation!r}: one of {sorted(ACTIVATIONS)}")
        for name in ("pi_hidden", "vf_hidden"):
            v = getattr(self, name)
            if not (len(v) >= 1 and all(isinstance(h, int) and h >= 1 for h in v)):
                raise ValueError(f"{name} = {v!r}: must be a list of layer widths >= 1")
        for name in ("log_std_init", "initial_action"):
            if len(getattr(self, name)) != ACTION_SIZE:
                raise ValueError(f"{name}: needs {ACTION_SIZE} numbers (steer, throttle, brake)")


# --- Losses -----------------------------------------------------------------------------


def gae(rewards, values, next_values, terminals, dones, gamma: float, lam: float):
    """Generalised advantage estimation over a rollout (time first).

    ``next_values`` is V of the state each step reached (before any reset), so truncated
    steps bootstrap; ``terminals`` zero that bootstrap; ``dones`` (terminal or truncated)
    cut the recursion at episode ends. Returns (advantages, value targets).
    """
    deltas = rewards + gamma * next_values * (1.0 - terminals) - values

    def body(adv_next, x):
        delta, done = x
        adv = delta + gamma * lam * (1.0 - done) * adv_next
        return adv, adv

    _, adv = jax.lax.scan(body, jnp.zeros_like(deltas[0]), (deltas, dones), reverse=True)
    return adv, adv + values


def ppo_loss(net, batch, cfg: PPOConfig):
    """Clipped surrogate + value loss - entropy bonus; advantages normalised per minibatch."""
    mean = mlp_apply(net["pi"], batch["obs"], cfg.activation)
    value = mlp_apply(net["vf"], batch["obs"], cfg.activation)[..., 0]
    logp = gaussian_log_prob(mean, net["log_std"], batch["action"])
    ratio = jnp.exp(logp - batch["logp"])
    adv = batch["adv"]
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip_eps, 1 + cfg.clip_eps) * adv)
    pg_loss = pg.mean()
    v_loss = 0.5 * jnp.mean((value - batch["target"]) ** 2)
    entropy = gaussian_entropy(net["log_std"])
    loss = pg_loss + cfg.vf_coef * v_loss - cfg.ent_coef * entropy
    approx_kl = jnp.mean((ratio - 1.0) - (logp - batch["logp"]))
    clip_frac = jnp.mean(jnp.abs(ratio - 1.0) > cfg.clip_eps)
    return loss, dict(
        pg_loss=pg_loss, v_loss=v_loss, entropy=entropy, approx_kl=approx_kl, clip_frac=clip_frac
    )


# --- Training state and one update ------------------------------------------------------


class TrainState(NamedTuple):
    net: dict
    opt_state: Any
    stats: ObsStats
    env_state: core.EnvState  # (num_envs,) batched
    obs: jax.Array  # (num_envs, obs) raw observations of env_state
    episode_t: jax.Array  # (num_envs,) steps since the episode's reset
    key: jax.Array
    update: jax.Array  # PPO iterations done


def make_optimizer(cfg: PPOConfig, total_updates: int):
    n_grad = max(total_updates, 1) * cfg.num_epochs * cfg.num_minibatches
    lr = (
        optax.linear_schedule(cfg.learning_rate, 0.0, n_grad)
        if cfg.anneal_lr
        else cfg.learning_rate
    )
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(lr, eps=1e-5))


def init_state(key, cfg: PPOConfig, env_params: core.EnvParams, total_updates: int):
    k_net, k_env, key = jax.random.split(key, 3)
    net = init_network(k_net, cfg)
    opt_state = make_optimizer(cfg, total_updates).init(net)
    obs, env_state = jax.vmap(core.reset, (0, core.params_axis(env_params)))(
        jax.random.split(k_env, cfg.num_envs), env_params
    )
    stats = obs_stats_init()
    if cfg.normalize_obs:
        stats = obs_stats_update(stats, obs)
    return TrainState(
        net,
        opt_state,
        stats,
        env_state,
        obs,
        jnp.zeros(cfg.num_envs, jnp.int32),
        key,
        jnp.zeros((), jnp.int32),
    )


def _env_step(cfg: PPOConfig, env_params: core.EnvParams, net, stats, carry, key):
    """One step of every env: act, step, bootstrap value, auto-reset."""
    env_state, obs, episode_t = carry
    k_act, k_reset = jax.random.split(key)
    offset, scale = obs_scale(stats)
    x = (obs - offset) / scale
    mean = mlp_apply(net["pi"], x, cfg.activation)
    value = mlp_apply(net["vf"], x, cfg.activation)[..., 0]
    noise = jax.random.normal(k_act, mean.shape)
    action = mean + jnp.exp(net["log_std"]) * noise
    logp = gaussian_log_prob(mean, net["log_std"], action)
    obs2, state2, reward, term, trunc, info = repeated_step(cfg, env_params, env_state, obs, action)
    episode_t = episode_t + 1
    trunc = trunc | (~term & (episode_t >= cfg.episode_steps))
    done = term | trunc
    next_value = mlp_apply(net["vf"], (obs2 - offset) / scale, cfg.activation)[..., 0]
    shaping = cfg.gamma * lateral_potential(obs2, cfg) - lateral_potential(obs, cfg)
    env_state, obs_next = auto_reset(k_reset, env_params, done, state2, obs2)
    episode_t = jnp.where(done, 0, episode_t)
    transition = dict(
        obs=x,
        raw_obs=obs,
        action=action,
        logp=logp,
        value=value,
        next_value=next_value,
        reward=(reward + shaping) * cfg.reward_scale,
        env_reward=reward,
        terminal=term.astype(jnp.float32),
        done=done.astype(jnp.float32),
        completed=(info["reason"] == core.LAP_COMPLETED) & term,
        crashed=term & (info["reason"] != core.LAP_COMPLETED),
    )
    return (env_state, obs_next, episode_t), transition


def update_step(
    cfg: PPOConfig, env_params: core.EnvParams, total_updates: int, ts: TrainState, _=None
):
    """One PPO iteration: collect ``num_steps`` x ``num_envs``, then the epochs of updates."""
    optimizer = make_optimizer(cfg, total_updates)
    key, k_roll, k_perm = jax.random.split(ts.key, 3)
    step = functools.partial(_env_step, cfg, env_params, ts.net, ts.stats)
    (env_state, obs, episode_t), traj = jax.lax.scan(
        step, (ts.env_state, ts.obs, ts.episode_t), jax.random.split(k_roll, cfg.num_steps)
    )
    adv, target = gae(
        traj["reward"],
        traj["value"],
        traj["next_value"],
        traj["terminal"],
        traj["done"],
        cfg.gamma,
        cfg.gae_lambda,
    )
    flat = lambda x: x.reshape((cfg.batch_size,) + x.shape[2:])
    data = {k: flat(traj[k]) for k in ("obs", "action", "logp")}
    data.update(adv=flat(adv), target=flat(target))

    def epoch(carry, k):
        net, opt_state = carry
        perm = jax.random.permutation(k, cfg.batch_size)
        mb = jax.tree_util.tree_map(
            lambda x: x[perm].reshape((cfg.num_minibatches, -1) + x.shape[1:]), data
        )

        def minibatch(carry, batch):
            net, opt_state = carry
            (_, aux), grads = jax.value_and_grad(ppo_loss, has_aux=True)(net, batch, cfg)
            if cfg.vf_warmup_updates:
                hold = ts.update < cfg.vf_warmup_updates
                held = jax.tree_util.tree_map(
                    lambda g: jnp.where(hold, 0.0, g),
                    {"pi": grads["pi"], "log_std": grads["log_std"]},
                )
                grads = {**grads, **held}
            updates, opt_state = optimizer.update(grads, opt_state, net)
            return (optax.apply_updates(net, updates), opt_state), aux

        return jax.lax.scan(minibatch, (net, opt_state), mb)

    (net, opt_state), aux = jax.lax.scan(
        epoch, (ts.net, ts.opt_state), jax.random.split(k_perm, cfg.num_epochs)
    )
    stats = ts.stats
    if cfg.normalize_obs:
        stats = obs_stats_update(stats, flat(traj["raw_obs"]))
    episodes = jnp.maximum(traj["done"].sum(), 1.0)
    metrics = {k: v.mean() for k, v in aux.items()}
    metrics.update(
        reward=traj["env_reward"].mean(),
        episodes=traj["done"].sum(),
        completed_frac=traj["completed"].sum() / episodes,
        crash_frac=traj["crashed"].sum() / episodes,
        speed_mps=(traj["raw_obs"][..., 0] * core.SPEED_SCALE_MPS).mean(),
        value=traj["value"].mean(),
        std=jnp.exp(net["log_std"]).mean(),
    )
    new = TrainState(net, opt_state, stats, env_state, obs, episode_t, key, ts.update + 1)
    return new, metrics


def make_train_chunk(
    cfg: PPOConfig, env_params: core.EnvParams, total_updates: int, num_seeds: int
):
    """``chunk(states) -> (states, metrics)``: ``cfg.updates_per_call`` PPO iterations for
    every seed (leading axis), jitted (the input states are donated)."""

    def chunk(ts):
        return jax.lax.scan(
            functools.partial(update_step, cfg, env_params, total_updates),
            ts,
            None,
            length=cfg.updates_per_call,
        )

    return jax.jit(jax.vmap(chunk), donate_argnums=0)


def make_init(
    cfg: PPOConfig,
    env_params: core.EnvParams,
    total_updates: int,
    initial: list[tuple[dict, ObsStats]] | None = None,
):
    """``init(keys) -> states``: one training state per key, stacked on a leading seed axis.
    ``initial`` (one ``(net, stats)`` per key, e.g. from :func:`from_sb3`) replaces the fresh
    networks; the log std stays ``cfg.log_std_init`` (the config sets the exploration).

    Each seed is initialised by its own call of one jitted program and the results are
    stacked: the ``vmap`` of the whole initialisation over 3 seeds of >= 512 envs never
    returned on the CPU (XLA 0.10.2, 2 cores), while each seed alone takes seconds."""
    one = jax.jit(lambda k: init_state(k, cfg, env_params, total_updates))
    optimizer = make_optimizer(cfg, total_updates)

    def start_from(ts: TrainState, net: dict, stats: ObsStats) -> TrainState:
        net = dict(jax.tree_util.tree_map(jnp.asarray, net), log_std=ts.net["log_std"])
        if jax.tree_util.tree_structure(net) != jax.tree_util.tree_structure(ts.net) or any(
            a.shape != b.shape
            for a, b in zip(jax.tree_util.tree_leaves(net), jax.tree_util.tree_leaves(ts.net))
        ):
            raise ValueError(
                "the initial networks' layout differs from the config's "
                f"(pi_hidden {list(cfg.pi_hidden)}, vf_hidden {list(cfg.vf_hidden)})"
            )
        return ts._replace(net=net, opt_state=optimizer.init(net), stats=stats)

    def init(keys):
        states = [one(k) for k in keys]
        if initial is not None:
            states = [start_from(ts, *init_i) for ts, init_i in zip(states, initial)]
        return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *states)

    return init


def shard_envs(states: TrainState) -> TrainState:
    """Place the env batch (axis 1, after the seeds) across the devices when there are
    several and the batch divides evenly; the rest is replicated. A no-op on one device."""
    devices = jax.devices()
    n_envs = states.obs.shape[1]
    if len(devices) < 2 or n_envs % len(devices):
        return states
    from jax.sharding import Mesh, NamedSharding
    from jax.sharding import PartitionSpec as P

    mesh = Mesh(np.asarray(devices), ("envs",))
    by_env = NamedSharding(mesh, P(None, "envs"))
    replicated = NamedSharding(mesh, P())
    env_part = dict(env_state=states.env_state, obs=states.obs, episode_t=states.episode_t)
    env_part = jax.device_put(env_part, by_env)
    rest = jax.device_put(states._replace(env_state=None, obs=None, episode_t=None), replicated)
    return rest._replace(**env_part)


# --- Evaluation in JAX ------------------------------------------------------------------


def make_evaluate(cfg: PPOConfig, eval_params: core.EnvParams, episodes: int, seed: int):
    """``evaluate(nets, stats) -> (completed, lap time [s] or NaN, progress [-])``, each
    (seeds, episodes): the
    deterministic policy of every seed from the same ``episodes`` randomized starts (reset
    keys ``PRNGKey(seed + j)``), each a whole run through :func:`f1_env.envs.rollout.run`."""
    return evaluator(cfg, eval_params, episodes, seed, policy_apply_for(cfg.activation),
                     acting_policy)  # fmt: skip
