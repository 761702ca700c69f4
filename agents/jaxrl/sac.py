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
from agents.jaxrl.export import folded_layers
from agents.jaxrl.networks import ObsStats, obs_scale, obs_stats_init, obs_stats_update
from agents.jaxrl.wrappers import auto_reset, repeated_step
from f1_env.envs import core, interfaces

ACTION_SIZE = 3
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # SB3's clamp of the actor's log std
TANH_EPS = 1e-6  # SB3's epsilon in the log-probability of the tanh squashing

# unstack is re-exported for agents.jaxrl.run, which drives both algorithms alike.
__all__ = [
    "SACConfig",
    "make_evaluate",
    "make_init",
    "make_train_chunk",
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


# --- Networks ---------------------------------------------------------------------------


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


def init_networks(key, cfg: SACConfig, obs_size: int = core.OBS_SIZE) -> dict:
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


# --- Acting policy (for evaluation and export) ------------------------------------------


def acting_policy(net: dict, stats: ObsStats) -> dict:
    offset, scale = obs_scale(stats)
    return {"actor": net["actor"], "offset": offset, "scale": scale}


def policy_apply(policy: dict, obs):
    """Deterministic action (tanh of the mean), as SB3's ``predict(deterministic=True)``."""
    mean, _ = actor_dist(policy["actor"], (obs - policy["offset"]) / policy["scale"])
    return jnp.tanh(mean)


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


# --- Export to stable-baselines3 ---------------------------------------------------------


def _critic_folded(layers, offset, scale):
    """A critic's layers with the observation part of its input normalisation folded in."""
    pad = lambda x, v: np.concatenate([x, np.full(ACTION_SIZE, v)])
    return folded_layers(layers, pad(offset, 0.0), pad(scale, 1.0))


def to_sb3(net: dict, stats: ObsStats, cfg: SACConfig, env, sb3_kwargs: dict | None = None):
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
