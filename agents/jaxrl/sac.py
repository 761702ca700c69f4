"""SAC trained end to end in JAX: vmapped envs, a replay buffer and the updates in one program.

Each iteration steps ``num_envs`` copies of the functional core (:mod:`f1_env.envs.core`) once
(one decision, held for ``action_repeat`` env steps as in :mod:`agents.jaxrl.ppo`), writes the
transitions into a replay buffer kept in the training state, and makes ``gradient_steps``
SAC updates (Haarnoja et al. 2018: twin critics with Polyak-averaged targets, a tanh-squashed
Gaussian actor, the entropy coefficient tuned towards ``target_entropy``) with optax;
``updates_per_call`` iterations run in one ``lax.scan`` per host call, and several seeds train
side by side (``jax.vmap`` over the whole state, buffers included).

The networks are SB3's ``MlpPolicy`` for SAC (ReLU MLPs; the actor's mean and log std heads
on one latent; one MLP per critic on the observation and the action), so a trained policy is
exported to a standard SB3 ``SAC`` zip (:func:`to_sb3`), critics and entropy coefficient
included. Observations are normalised with statistics gathered over the first
``learning_starts`` transitions and then frozen (the buffer keeps raw observations), folded
into the first layers on export.

A fresh actor's mean head starts at ``initial_action`` (before the tanh) with small weights,
so with ``driver: qss`` the untrained policy is the QSS driver (zero command) with
exploration noise of std ``exp(log_std_init)``. Time limits and ``episode_steps`` are
truncations, bootstrapped from the state reached; only a crash or a completed lap is
terminal.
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
from agents.jaxrl.networks import ObsStats, obs_scale, obs_stats_init, obs_stats_update
from agents.jaxrl.sac_export import actor_from_sb3, to_sb3
from agents.jaxrl.sac_networks import (
    ACTION_SIZE,
    acting_policy,
    actor_dist,
    init_networks,
    policy_apply,
    q_values,
    relu_mlp,
    sample_action,
)
from agents.jaxrl.wrappers import auto_reset, repeated_step
from f1_env.envs import core, interfaces

# The networks, the acting policy and the export live beside; re-exported for the run loop
# (agents.jaxrl.run drives both algorithms alike) and the drivers.
__all__ = [
    "SACConfig",
    "acting_policy",
    "actor_dist",
    "actor_from_sb3",
    "init_networks",
    "make_evaluate",
    "make_init",
    "make_train_chunk",
    "policy_apply",
    "q_values",
    "relu_mlp",
    "sample_action",
    "shard_envs",
    "to_sb3",
    "unstack",
]


@dataclasses.dataclass(frozen=True)
class SACConfig:
    """Hyperparameters of the JAX SAC loop (an entry of ``agents/configs/sac_seed_sector.yaml``)."""

    num_envs: int = 64  # envs stepped in one vmap (per seed): transitions per iteration
    gradient_steps: int = 8  # SAC updates per iteration
    batch_size: int = 256
    buffer_size: int = 1_000_000  # transitions kept (a multiple of num_envs)
    learning_starts: int = 10_000  # transitions collected before the first update
    learning_rate: float = 3e-4  # critics and entropy coefficient
    actor_learning_rate: float | None = None  # None: learning_rate
    anneal_actor_lr: bool = False  # the actor's rate decays linearly to 0 over the run
    gamma: float = 0.98  # per decision
    tau: float = 0.005  # Polyak factor of the target critics
    init_alpha: float = 0.1  # initial entropy coefficient
    target_entropy: float | None = None  # None: -(action size), as SB3
    reward_scale: float = 1.0  # training reward = env reward x scale
    max_grad_norm: float = 10.0
    pi_hidden: tuple[int, ...] = (256, 256)
    qf_hidden: tuple[int, ...] = (256, 256)
    log_std_init: tuple[float, float, float] = (-1.0, -1.0, -1.0)  # the fresh actor's
    initial_action: tuple[float, float, float] = (0.0, 0.0, 0.0)  # fresh mean, before tanh
    # The first critic_warmup_updates iterations train the critics only (the actor and the
    # entropy coefficient held): the fresh actor is the QSS driver, and an actor trained on
    # a young critic drives it off its line before the critic has learnt what that costs.
    critic_warmup_updates: int = 0
    episode_steps: int = 100  # decisions; training episodes are truncated after this many
    normalize_obs: bool = True
    updates_per_call: int = 200  # iterations per jitted host call
    interface: str = "qss_commands"  # what the action means (f1_env.envs.interfaces)
    action_repeat: int = 10  # env steps per decision

    @property
    def transitions_per_update(self) -> int:
        return self.num_envs

    @property
    def env_steps_per_update(self) -> int:
        return self.num_envs * self.action_repeat

    def check(self) -> None:
        """Raise ValueError naming the first bad field."""
        for name in (
            "num_envs",
            "gradient_steps",
            "batch_size",
            "buffer_size",
            "learning_starts",
            "episode_steps",
            "updates_per_call",
            "action_repeat",
        ):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name} = {v!r}: must be an integer >= 1")
        if not (
            isinstance(self.critic_warmup_updates, int)
            and not isinstance(self.critic_warmup_updates, bool)
            and self.critic_warmup_updates >= 0
        ):
            raise ValueError(
                f"critic_warmup_updates = {self.critic_warmup_updates!r}: must be an integer >= 0"
            )
        if self.buffer_size % self.num_envs:
            raise ValueError(
                f"buffer_size = {self.buffer_size} is not a multiple of num_envs = {self.num_envs}"
            )
        if self.learning_starts > self.buffer_size:
            raise ValueError(
                f"learning_starts = {self.learning_starts} exceeds buffer_size = {self.buffer_size}"
            )
        for name in ("learning_rate", "init_alpha", "reward_scale", "max_grad_norm"):
            v = getattr(self, name)
            if not (
                isinstance(v, (int, float))
                and not isinstance(v, bool)
                and math.isfinite(v)
                and v > 0
            ):
                raise ValueError(f"{name} = {v!r}: must be a positive number")
        if self.actor_learning_rate is not None and not (
            isinstance(self.actor_learning_rate, (int, float))
            and math.isfinite(self.actor_learning_rate)
            and self.actor_learning_rate > 0
        ):
            raise ValueError(
                f"actor_learning_rate = {self.actor_learning_rate!r}: a positive number or null"
            )
        for name in ("gamma", "tau"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 < v <= 1.0):
                raise ValueError(f"{name} = {v!r}: must be in (0, 1]")
        if self.target_entropy is not None and not (
            isinstance(self.target_entropy, (int, float)) and math.isfinite(self.target_entropy)
        ):
            raise ValueError(f"target_entropy = {self.target_entropy!r}: a number or null")
        if self.interface not in interfaces.NAMES:
            raise ValueError(f"interface = {self.interface!r}: one of {list(interfaces.NAMES)}")
        for name in ("pi_hidden", "qf_hidden"):
            v = getattr(self, name)
            if not (len(v) >= 1 and all(isinstance(h, int) and h >= 1 for h in v)):
                raise ValueError(f"{name} = {v!r}: must be a list of layer widths >= 1")
        for name in ("log_std_init", "initial_action"):
            if len(getattr(self, name)) != ACTION_SIZE:
                raise ValueError(f"{name}: needs {ACTION_SIZE} numbers")

    @property
    def entropy_target(self) -> float:
        return -float(ACTION_SIZE) if self.target_entropy is None else float(self.target_entropy)


# --- Training state and one iteration ---------------------------------------------------


class Buffer(NamedTuple):
    obs: jax.Array  # (size, obs) raw
    action: jax.Array
    reward: jax.Array  # scaled
    next_obs: jax.Array  # raw, before any reset
    terminal: jax.Array
    pos: jax.Array  # next write index
    filled: jax.Array  # transitions stored


class TrainState(NamedTuple):
    net: dict
    opt_state: Any
    stats: ObsStats
    buffer: Buffer
    env_state: core.EnvState  # (num_envs,) batched
    obs: jax.Array  # (num_envs, obs) raw observations of env_state
    episode_t: jax.Array  # (num_envs,) decisions since the episode's reset
    key: jax.Array
    update: jax.Array  # iterations done


def make_optimizers(cfg: SACConfig):
    def adam(lr):
        return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(lr))

    actor_lr = cfg.learning_rate if cfg.actor_learning_rate is None else cfg.actor_learning_rate
    return {
        "actor": adam(actor_lr),
        "critics": adam(cfg.learning_rate),
        "log_alpha": optax.adam(cfg.learning_rate),
    }


def _init_opt(cfg: SACConfig, net: dict) -> dict:
    return {k: opt.init(net[k]) for k, opt in make_optimizers(cfg).items()}


def init_state(key, cfg: SACConfig, env_params: core.EnvParams) -> TrainState:
    k_net, k_env, key = jax.random.split(key, 3)
    net = init_networks(k_net, cfg)
    obs, env_state = jax.vmap(core.reset, (0, core.params_axis(env_params)))(
        jax.random.split(k_env, cfg.num_envs), env_params
    )
    n, size = core.OBS_SIZE, cfg.buffer_size
    buffer = Buffer(
        jnp.zeros((size, n)),
        jnp.zeros((size, ACTION_SIZE)),
        jnp.zeros(size),
        jnp.zeros((size, n)),
        jnp.zeros(size),
        jnp.zeros((), jnp.int32),
        jnp.zeros((), jnp.int32),
    )
    stats = obs_stats_init()
    if cfg.normalize_obs:
        stats = obs_stats_update(stats, obs)
    return TrainState(
        net,
        _init_opt(cfg, net),
        stats,
        buffer,
        env_state,
        obs,
        jnp.zeros(cfg.num_envs, jnp.int32),
        key,
        jnp.zeros((), jnp.int32),
    )


def _collect(cfg: SACConfig, env_params: core.EnvParams, ts: TrainState, key):
    """One decision of every env: act (sampled), step, store, auto-reset."""
    k_act, k_reset = jax.random.split(key)
    offset, scale = obs_scale(ts.stats)
    action, _ = sample_action(ts.net["actor"], (ts.obs - offset) / scale, k_act)
    obs2, state2, reward, term, trunc, info = repeated_step(
        cfg, env_params, ts.env_state, ts.obs, action
    )
    episode_t = ts.episode_t + 1
    trunc = trunc | (~term & (episode_t >= cfg.episode_steps))
    done = term | trunc
    b = ts.buffer
    put = lambda arr, x: jax.lax.dynamic_update_slice_in_dim(arr, x.astype(arr.dtype), b.pos, 0)
    buffer = Buffer(
        put(b.obs, ts.obs),
        put(b.action, action),
        put(b.reward, reward * cfg.reward_scale),
        put(b.next_obs, obs2),
        put(b.terminal, term.astype(jnp.float32)),
        (b.pos + cfg.num_envs) % cfg.buffer_size,
        jnp.minimum(b.filled + cfg.num_envs, cfg.buffer_size),
    )
    stats = ts.stats
    if cfg.normalize_obs:  # gathered while the buffer fills, then frozen
        new = obs_stats_update(stats, obs2)
        stats = jax.tree_util.tree_map(
            lambda a, o: jnp.where(b.filled < cfg.learning_starts, a, o), new, stats
        )
    env_state, obs_next = auto_reset(k_reset, env_params, done, state2, obs2)
    info = dict(
        reward=reward,
        done=done.astype(jnp.float32),
        completed=((info["reason"] == core.LAP_COMPLETED) & term).astype(jnp.float32),
        crashed=(term & (info["reason"] != core.LAP_COMPLETED)).astype(jnp.float32),
        speed_mps=ts.obs[:, 0] * core.SPEED_SCALE_MPS,
        action=action,
    )
    ts = ts._replace(
        stats=stats,
        buffer=buffer,
        env_state=env_state,
        obs=obs_next,
        episode_t=jnp.where(done, 0, episode_t),
    )
    return ts, info


def critic_loss(net, batch, key, cfg: SACConfig):
    """(loss, Q1) of the twin critics on one minibatch (normalised observations): the soft
    Bellman target from the target critics' minimum, held fixed."""
    alpha = jnp.exp(net["log_alpha"])
    a_next, logp_next = sample_action(net["actor"], batch["next_obs"], key)
    q_next = jnp.minimum(*q_values(net["targets"], batch["next_obs"], a_next))
    target = batch["reward"] + cfg.gamma * (1.0 - batch["terminal"]) * jax.lax.stop_gradient(
        q_next - alpha * logp_next
    )
    q1, q2 = q_values(net["critics"], batch["obs"], batch["action"])
    critic_loss = 0.5 * (jnp.mean((q1 - target) ** 2) + jnp.mean((q2 - target) ** 2))
    return critic_loss, q1


def update_step(
    cfg: SACConfig,
    env_params: core.EnvParams,
    ts: TrainState,
    _=None,
    *,
    train: bool = True,
    total_updates: int = 0,
):
    """One iteration: a decision of every env, then ``gradient_steps`` SAC updates
    (``total_updates``: the run's iterations, for ``anneal_actor_lr``)."""
    optim = make_optimizers(cfg)
    key, k_collect, k_train = jax.random.split(ts.key, 3)
    ts, info = _collect(cfg, env_params, ts._replace(key=key), k_collect)
    offset, scale = obs_scale(ts.stats)
    norm = lambda o: (o - offset) / scale

    def grad_step(carry, k):
        net, opt_state = carry
        k_idx, k_critic, k_actor = jax.random.split(k, 3)
        idx = jax.random.randint(k_idx, (cfg.batch_size,), 0, ts.buffer.filled)
        b = ts.buffer
        batch = dict(
            obs=norm(b.obs[idx]),
            action=b.action[idx],
            reward=b.reward[idx],
            next_obs=norm(b.next_obs[idx]),
            terminal=b.terminal[idx],
        )
        alpha = jnp.exp(net["log_alpha"])

        (c_loss, q1), g_c = jax.value_and_grad(
            lambda c: critic_loss({**net, "critics": c}, batch, k_critic, cfg), has_aux=True
        )(net["critics"])
        upd, os_c = optim["critics"].update(g_c, opt_state["critics"], net["critics"])
        critics = optax.apply_updates(net["critics"], upd)

        def actor_loss(actor):
            a, logp = sample_action(actor, batch["obs"], k_actor)
            q = jnp.minimum(*q_values(critics, batch["obs"], a))
            return jnp.mean(alpha * logp - q), logp

        (a_loss, logp), g_a = jax.value_and_grad(actor_loss, has_aux=True)(net["actor"])
        entropy_gap = jax.lax.stop_gradient(logp + cfg.entropy_target).mean()
        g_alpha = -entropy_gap  # d/d log_alpha of -(log_alpha (logp + target))
        if cfg.critic_warmup_updates:
            hold = ts.update < cfg.critic_warmup_updates
            g_a, g_alpha = jax.tree_util.tree_map(lambda g: jnp.where(hold, 0.0, g), (g_a, g_alpha))
        upd, os_a = optim["actor"].update(g_a, opt_state["actor"], net["actor"])
        if cfg.anneal_actor_lr and total_updates:  # linear decay to 0 over the run
            frac = jnp.clip(1.0 - ts.update / total_updates, 0.0, 1.0)
            upd = jax.tree_util.tree_map(lambda u: frac * u, upd)
        actor = optax.apply_updates(net["actor"], upd)
        upd, os_al = optim["log_alpha"].update(g_alpha, opt_state["log_alpha"], net["log_alpha"])
        log_alpha = optax.apply_updates(net["log_alpha"], upd)
        targets = jax.tree_util.tree_map(
            lambda t, c: (1 - cfg.tau) * t + cfg.tau * c, net["targets"], critics
        )
        net = dict(actor=actor, critics=critics, targets=targets, log_alpha=log_alpha)
        opt_state = dict(actor=os_a, critics=os_c, log_alpha=os_al)
        return (net, opt_state), dict(
            critic_loss=c_loss, actor_loss=a_loss, q=q1.mean(), entropy=-logp.mean()
        )

    if train:
        (net, opt_state), aux = jax.lax.scan(
            grad_step, (ts.net, ts.opt_state), jax.random.split(k_train, cfg.gradient_steps)
        )
        metrics = {k: v.mean() for k, v in aux.items()}
        ts = ts._replace(net=net, opt_state=opt_state)
    else:
        metrics = dict(critic_loss=jnp.nan, actor_loss=jnp.nan, q=jnp.nan, entropy=jnp.nan)
    episodes = jnp.maximum(info["done"].sum(), 1.0)
    metrics.update(
        reward=info["reward"].mean(),
        episodes=info["done"].sum(),
        completed_frac=info["completed"].sum() / episodes,
        crash_frac=info["crashed"].sum() / episodes,
        speed_mps=info["speed_mps"].mean(),
        alpha=jnp.exp(ts.net["log_alpha"]),
        **{f"action_{i}": info["action"][:, i].mean() for i in range(ACTION_SIZE)},
    )
    return ts._replace(update=ts.update + 1), metrics


def make_train_chunk(
    cfg: SACConfig, env_params: core.EnvParams, total_updates: int = 0, num_seeds: int = 1
):
    """``chunk(states) -> (states, metrics)``: ``cfg.updates_per_call`` iterations for every
    seed (leading axis), jitted (the input states are donated). While the buffers hold fewer
    than ``learning_starts`` transitions the chunk only collects."""
    del num_seeds

    def run(ts, train):
        step = functools.partial(
            update_step, cfg, env_params, train=train, total_updates=total_updates
        )
        return jax.lax.scan(step, ts, None, length=cfg.updates_per_call)

    collect = jax.jit(jax.vmap(lambda ts: run(ts, False)), donate_argnums=0)
    train = jax.jit(jax.vmap(lambda ts: run(ts, True)), donate_argnums=0)

    def chunk(states):
        filled = int(np.min(jax.device_get(states.buffer.filled)))
        return (collect if filled < cfg.learning_starts else train)(states)

    return chunk


def make_init(cfg: SACConfig, env_params: core.EnvParams, total_updates: int = 0, initial=None):
    """``init(keys) -> states``: one training state per key, stacked on a leading seed axis
    (each seed by its own call of one jitted program, as :func:`agents.jaxrl.ppo.make_init`)."""
    del total_updates
    if initial is not None:
        raise ValueError("the jax SAC starts from a fresh actor")
    one = jax.jit(lambda k: init_state(k, cfg, env_params))

    def init(keys):
        return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[one(k) for k in keys])

    return init


def shard_envs(states: TrainState) -> TrainState:
    """A no-op: the replay buffer is per seed and sampled as a whole, so SAC runs on one
    device."""
    return states


# --- Evaluation in JAX ------------------------------------------------------------------


def make_evaluate(cfg: SACConfig, eval_params: core.EnvParams, episodes: int, seed: int):
    """``evaluate(nets, stats) -> (completed, lap time [s] or NaN, progress [-])``, each
    (seeds, episodes), as :func:`agents.jaxrl.ppo.make_evaluate`."""
    return evaluator(cfg, eval_params, episodes, seed, policy_apply, acting_policy)
