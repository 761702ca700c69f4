"""One rollout primitive: a policy driven through the functional core, as one ``lax.scan``.

:func:`rollout` is what every whole-run caller uses: lap simulation, sensitivities, the
validation experiments, imitation and the JAX training loop's evaluation. The policy is a
pure function ``policy_apply(policy_params, obs) -> action`` and its parameters are an
argument (a pytree), so the program compiles once per policy architecture and track layout,
not once per set of weights.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.envs import core


def max_steps(env_params: core.EnvParams) -> int:
    """Control steps that cover an episode up to its time limit (one more than the limit)."""
    return int(np.ceil(float(env_params.max_time_s) / float(env_params.control_dt_s))) + 1


def run(
    policy_apply, policy_params, key, env_params: core.EnvParams, num_steps: int, *, step_keys=None
):
    """Unjitted body of :func:`rollout` (for use inside other jitted or vmapped programs).

    Runs ``num_steps`` control steps from ``core.reset(key, env_params)``. Once an episode
    ends the state is frozen: later records repeat it with ``valid = False`` and zero reward.
    With ``step_keys`` (``num_steps`` PRNG keys) the policy is stochastic:
    ``policy_apply(policy_params, obs, step_key)``. Returns ``(start, final, records)``;
    ``records`` holds, per step, the observation the action was taken on, the action, the
    state after the step, the reward, the info dict and ``valid``.
    """
    obs, start = core.reset(key, env_params)

    def body(carry, step_key):
        obs, st = carry
        if step_keys is None:
            action = policy_apply(policy_params, obs)
        else:
            action = policy_apply(policy_params, obs, step_key)
        obs2, st2, reward, _, _, info = core.step(None, st, action, env_params)
        keep = st.done
        st2 = jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), st, st2)
        obs2 = jnp.where(keep, obs, obs2)
        reward = jnp.where(keep, 0.0, reward)
        rec = dict(obs=obs, action=action, state=st2, reward=reward, info=info, valid=~keep)
        return (obs2, st2), rec

    (_, final), recs = jax.lax.scan(body, (obs, start), step_keys, length=num_steps)
    return start, final, recs


@functools.partial(jax.jit, static_argnames=("policy_apply", "num_steps"))
def rollout(policy_apply, policy_params, key, env_params: core.EnvParams, num_steps: int):
    """:func:`run`, jitted: compiled once per (policy architecture, track layout, length)."""
    return run(policy_apply, policy_params, key, env_params, num_steps)


@functools.partial(jax.jit, static_argnames=("policy_apply", "num_steps"))
def rollout_batch(policy_apply, policy_params, keys, env_params: core.EnvParams, num_steps: int):
    """:func:`run` over a batch of reset keys (one episode each), in one program."""
    return jax.vmap(lambda k: run(policy_apply, policy_params, k, env_params, num_steps))(keys)


def summary(final: core.EnvState):
    """(completed, lap time [s] or NaN) of a finished (batch of) episode(s), in JAX."""
    completed = final.reason == core.LAP_COMPLETED
    return completed, jnp.where(completed, final.time_s, jnp.nan)


def call_method(_, obs, *, fn):
    """Adapter for drivers that are plain functions of the observation (no parameters)."""
    return fn(obs)


@functools.cache
def parameterless(fn):
    """``policy_apply`` for a parameterless ``fn(obs)``; cached so that it compiles once."""
    return functools.partial(call_method, fn=fn)
