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

from f1_env.envs import core, interfaces


def max_steps(env_params: core.EnvParams) -> int:
    """Control steps that cover an episode up to its time limit (one more than the limit)."""
    return int(np.ceil(float(env_params.max_time_s) / float(env_params.control_dt_s))) + 1


def run(
    policy_apply,
    policy_params,
    key,
    env_params: core.EnvParams,
    num_steps: int,
    *,
    step_keys=None,
    interface: str = "controls",
    action_repeat: int = 1,
):
    """Unjitted body of :func:`rollout` (for use inside other jitted or vmapped programs).

    Runs ``num_steps`` control steps from ``core.reset(key, env_params)``. Once an episode
    ends the state is frozen: later records repeat it with ``valid = False`` and zero reward.
    With ``step_keys`` (``num_steps`` PRNG keys) the policy is stochastic:
    ``policy_apply(policy_params, obs, step_key)``. Returns ``(start, final, records)``;
    ``records`` holds, per step, the observation the action was taken on, the action, the
    state after the step, the reward, the info dict and ``valid``.

    ``interface`` and ``action_repeat`` (:mod:`f1_env.envs.interfaces`): the policy decides
    on every ``action_repeat``-th env step and its decision is held; at every env step it is
    turned into the env's action by :func:`f1_env.envs.interfaces.env_action` (the
    ``action`` recorded). ``num_steps`` counts env steps.
    """
    interfaces.get(interface)
    obs, start = core.reset(key, env_params)

    def decide(obs, step_key):
        if step_keys is None:
            return policy_apply(policy_params, obs)
        return policy_apply(policy_params, obs, step_key)

    def body(carry, step_key):
        obs, st, held = carry
        if action_repeat == 1:
            decision = decide(obs, step_key)
        else:
            decision = jnp.where(st.steps % action_repeat == 0, decide(obs, step_key), held)
        action = interfaces.env_action(interface, obs, decision, env_params.vehicle)
        obs2, st2, reward, _, _, info = core.step(None, st, action, env_params)
        keep = st.done
        st2 = jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), st, st2)
        obs2 = jnp.where(keep, obs, obs2)
        reward = jnp.where(keep, 0.0, reward)
        rec = dict(obs=obs, action=action, state=st2, reward=reward, info=info, valid=~keep)
        return (obs2, st2, decision), rec

    held = jnp.zeros(3, obs.dtype)
    (_, final, _), recs = jax.lax.scan(body, (obs, start, held), step_keys, length=num_steps)
    return start, final, recs


_STATIC = ("policy_apply", "num_steps", "interface", "action_repeat")


@functools.partial(jax.jit, static_argnames=_STATIC)
def rollout(
    policy_apply,
    policy_params,
    key,
    env_params: core.EnvParams,
    num_steps: int,
    interface: str = "controls",
    action_repeat: int = 1,
):
    """:func:`run`, jitted: compiled once per (policy architecture, track layout, length)."""
    return run(
        policy_apply,
        policy_params,
        key,
        env_params,
        num_steps,
        interface=interface,
        action_repeat=action_repeat,
    )


@functools.partial(jax.jit, static_argnames=_STATIC)
def rollout_batch(
    policy_apply,
    policy_params,
    keys,
    env_params: core.EnvParams,
    num_steps: int,
    interface: str = "controls",
    action_repeat: int = 1,
):
    """:func:`run` over a batch of reset keys (one episode each), in one program."""
    one = lambda k: run(
        policy_apply,
        policy_params,
        k,
        env_params,
        num_steps,
        interface=interface,
        action_repeat=action_repeat,
    )
    return jax.vmap(one)(keys)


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


def evaluate_laps(
    policy_apply,
    policy_params,
    keys,
    env_params: core.EnvParams,
    num_steps: int,
    *,
    interface: str = "controls",
    action_repeat: int = 1,
):
    """Every start of ``keys`` driven by a deterministic policy through ``interface``, in one
    ``vmap`` (unjitted: for use inside jitted programs). Returns ``(completed, lap time [s]
    or NaN, progress [0, 1])``, one per key: the laps of a JAX policy in
    :func:`agents.laps.evaluate` (the benchmark, the any-track table) and in the JAX trainers'
    evaluations."""

    def one(key):
        _, final, _ = run(
            policy_apply,
            policy_params,
            key,
            env_params,
            num_steps,
            interface=interface,
            action_repeat=action_repeat,
        )
        completed, lap = summary(final)
        progress = jnp.clip(final.vehicle.s_m / core.race_length_m(env_params), 0.0, 1.0)
        return completed, lap, progress

    return jax.vmap(one)(keys)
