"""Action interfaces: what a policy's action means, as a transformation of the functional core.

An interface maps the policy's action in [-1, 1]^3 to the env's (steer, throttle, brake) at
every env step, from that step's observation, and holds each decision for ``action_repeat``
env steps. It is written once here, in JAX; the Gymnasium wrapper
(:class:`f1_env.envs.wrappers.ActionInterface`, the ids ``F1LapCommands-v0``, ...), the
gymnax adapter, the rollouts of :mod:`f1_env.envs.rollout` and the JAX trainers all run
these functions.

================  =======================  ======  ======================================
interface         Gymnasium id             repeat  the policy's action
================  =======================  ======  ======================================
``controls``      ``F1Lap-v0``             1       the env's (steer, throttle, brake)
``qss_commands``  ``F1LapCommands-v0``     10      a command to the QSS driver: lateral
                                                   target ``6 m x a0``, speed target
                                                   ``x (1 + 0.1 a1)`` of the reference,
                                                   steering offset ``0.1 a2`` of the lock
``scaled_steer``  ``F1LapScaledSteer-v0``  1       the controls, steering scaled by
                                                   ``min(1, 25 m/s / v)``
``one_foot``      ``F1LapOneFoot-v0``      1       ``scaled_steer``, and of throttle and
                                                   brake only the one pressed harder
================  =======================  ======  ======================================

``repeat`` is the default ``action_repeat`` (env steps of 0.02 s per decision).

* ``qss_commands``: the QSS driver (:func:`f1_env.envs.qss_driver.commanded_action`) keeps the
  car stable while the command sets its line and pace; a zero command is the plain QSS driver.
  A command held for 0.2 s moves the car measurably, where white noise at 50 Hz is averaged
  out by the driver's feedback.
* ``scaled_steer``: a variable-ratio rack: the whole lock at hairpin speeds, +-25/v of it at
  speed (+-6 deg at 80 m/s, where a fast corner needs 1-3 deg), so that exploration noise in
  steering shrinks as the car's response to it grows.
* ``one_foot``: noise on the brake at full throttle (or on the throttle under braking) no
  longer drags the car; a tie releases both pedals.

A held decision is one step of the interface: the rewards of its env steps are summed (so the
return is the env's), an episode that ends on the way ends the decision there (the state is
frozen from that env step on), and ``info`` is that of the last env step taken, its reward
parts summed.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from f1_env.envs import core


@dataclasses.dataclass(frozen=True)
class Interface:
    """An action interface: its name, registered Gymnasium id and default decision period."""

    name: str
    env_id: str
    action_repeat: int
    summary: str


INTERFACES = {
    i.name: i
    for i in (
        Interface("controls", "F1Lap-v0", 1, "the env's steer, throttle and brake"),
        Interface(
            "qss_commands",
            "F1LapCommands-v0",
            10,
            "commands to the QSS driver: lateral target, speed factor, steering offset",
        ),
        Interface(
            "scaled_steer",
            "F1LapScaledSteer-v0",
            1,
            "the controls with the steering scaled by min(1, 25 m/s / v)",
        ),
        Interface(
            "one_foot",
            "F1LapOneFoot-v0",
            1,
            "scaled_steer with one foot on the pedals (the one pressed harder applies)",
        ),
    )
}
NAMES = tuple(INTERFACES)
MAX_ACTION_REPEAT = 1000
FULL_LOCK_SPEED_MPS = 25.0  # scaled_steer: the whole lock up to this speed
_VX = core.OBS_NAMES.index("vx")


def get(name) -> Interface:
    """The interface called ``name``; a ValueError naming the known ones otherwise."""
    if not isinstance(name, str) or name not in INTERFACES:
        raise ValueError(f"interface = {name!r}: one of {', '.join(NAMES)}")
    return INTERFACES[name]


def check_action_repeat(action_repeat, name: str = "action_repeat") -> int:
    """``action_repeat`` as an int in [1, MAX_ACTION_REPEAT]; a ValueError naming it
    otherwise."""
    ok = (
        isinstance(action_repeat, int | float)
        and not isinstance(action_repeat, bool)
        and math.isfinite(action_repeat)
        and float(action_repeat).is_integer()
        and 1 <= action_repeat <= MAX_ACTION_REPEAT
    )
    if not ok:
        raise ValueError(
            f"{name} = {action_repeat!r}: a whole number of env steps in [1, {MAX_ACTION_REPEAT}]"
        )
    return int(action_repeat)


def env_action(interface: str, obs, action, vehicle):
    """The env's action for one observation ``obs`` and policy ``action`` under
    ``interface`` (a name of :data:`INTERFACES`); ``vehicle`` is the env's
    :class:`f1_env.physics.params.VehicleParams` (``EnvParams.vehicle``)."""
    get(interface)
    if interface == "controls":
        return action
    if interface == "qss_commands":
        from f1_env.envs.qss_driver import commanded_action

        return commanded_action(obs, action, vehicle)
    v = jnp.maximum(obs[_VX] * core.SPEED_SCALE_MPS, 1.0)
    scale = jnp.minimum(1.0, FULL_LOCK_SPEED_MPS / v)
    action = jnp.clip(action, -1.0, 1.0)
    steer, throttle, brake = action[0] * scale, action[1], action[2]  # pedals: -1 = released
    if interface == "scaled_steer":
        return jnp.stack([steer, throttle, brake])
    return jnp.stack(
        [
            steer,
            jnp.where(throttle > brake, throttle, -1.0),
            jnp.where(brake > throttle, brake, -1.0),
        ]
    )


def step(interface: str, action_repeat: int, state: core.EnvState, obs, action, params):
    """One decision of one env: ``action`` held for ``action_repeat`` env steps, each mapped
    by :func:`env_action` from that step's observation. ``obs`` is the observation of
    ``state``. Returns what :func:`f1_env.envs.core.step` returns, over the decision (see the
    module docstring); ``jax.vmap`` it for a batch."""
    get(interface)
    if action_repeat == 1:
        a = env_action(interface, obs, action, params.vehicle)
        return core.step(None, state, a, params)

    def body(carry, _):
        st, o, total, info, ended = carry
        o2, st2, r, term, trunc, info2 = core.step(
            None, st, env_action(interface, o, action, params.vehicle), params
        )
        keep = lambda new, old: jnp.where(ended, old, new)
        st2 = jax.tree_util.tree_map(keep, st2, st)
        parts = {k: v + info[k] for k, v in info2.items() if k.startswith("reward_")}
        info2 = jax.tree_util.tree_map(keep, dict(info2, **parts), info)
        total = total + jnp.where(ended, 0.0, r)
        return (st2, keep(o2, o), total, info2, ended | term | trunc), None

    _, _, _, _, _, info0 = jax.eval_shape(core.step, None, state, jnp.zeros(3, obs.dtype), params)
    zeros = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), info0)
    zero = jnp.zeros((), obs.dtype)
    (state2, obs2, reward, info, _), _ = jax.lax.scan(
        body, (state, obs, zero, zeros, jnp.zeros((), bool)), None, length=action_repeat
    )
    terminated = state2.done & (state2.reason != core.TIME_LIMIT)
    truncated = state2.done & (state2.reason == core.TIME_LIMIT)
    return obs2, state2, reward, terminated, truncated, info
