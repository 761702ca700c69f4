"""Acting in JAX for any trainer: the evaluation of every seed's deterministic policy, and
the seeds of a stacked state."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from f1_env.envs import core, rollout


def evaluator(cfg, eval_params: core.EnvParams, episodes: int, seed: int, command, acting):
    """:func:`make_evaluate` for any algorithm: ``command(policy, obs)`` is its deterministic
    action, ``acting(net, stats)`` its policy pytree; the config's interface maps it."""
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(episodes) + seed)
    steps = rollout.max_steps(eval_params)

    def one_seed(net, stats):
        return rollout.evaluate_laps(
            command,
            acting(net, stats),
            keys,
            eval_params,
            steps,
            interface=cfg.interface,
            action_repeat=cfg.action_repeat,
        )

    return jax.jit(jax.vmap(one_seed))


def unstack(tree, i: int):
    """Seed ``i`` of a seed-stacked pytree."""
    return jax.tree_util.tree_map(lambda x: x[i], tree)
