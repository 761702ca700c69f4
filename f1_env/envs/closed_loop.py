"""The closed-loop lap time of a driver as a differentiable function of the car's parameters.

A driver on the functional core (:mod:`f1_env.envs.core`) from the standard start to the finish
line, as :func:`f1_env.envs.simulate.simulate_lap` runs it. The finish time is interpolated
within the control step (``core.step``), so it moves smoothly with the parameters. The
parameter-table helpers are in :mod:`f1_env.reference.sensitivity`.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from f1_env.envs import core, rollout
from f1_env.physics.params import VehicleParams
from f1_env.reference import qss


def closed_loop_lap_time_fn(
    track,
    make_policy: Callable[[VehicleParams], Callable],
    params: VehicleParams | None = None,
    *,
    follow_reference: bool = True,
    control_hz: float = 50.0,
    physics_hz: float = 200.0,
    max_lap_time_factor: float = 1.5,
    dtype=None,
) -> Callable[[VehicleParams], jax.Array]:
    """A pure function ``params -> lap time [s]`` of a driver on ``track``; ``jit``/``grad``-able.

    The run is :func:`f1_env.envs.simulate.simulate_lap`'s: the standard start, one lap, the same
    control and physics rates, as one ``lax.scan`` of ``core.step`` of fixed length
    (``max_lap_time_factor`` x the QSS lap time of ``params``); once the episode ends the state
    is frozen, so the final time is the finish time, interpolated within the control step. A
    run that does not complete the lap (off track, spun, time limit) returns NaN.

    Args:
      track: a :class:`f1_env.track.Track`.
      make_policy: ``params -> policy``, ``policy(obs) -> action`` a pure JAX function, e.g.
        ``lambda p: QSSDriver(track, p).jax_policy``. It is called with the parameters being
        differentiated, so a driver that knows the car (the QSS driver's envelope) moves with
        them; pass a fixed policy (``lambda p: policy``) to hold the driver fixed.
      params: the car that fixes the run's structure (start speed, number of steps); default
        ``VehicleParams()``.
      follow_reference: True (default): the QSS reference in the observation is rebuilt from
        the differentiated parameters (the driver targets the new car's reference, as a
        re-simulation with ``QSSDriver(track, new_params)`` does). False: it stays that of
        ``params`` (a driver that keeps its old targets).
      dtype: float dtype of the run (default JAX's default float; use float64 for checks).
    """
    params = VehicleParams() if params is None else params
    dtype = dtype or jnp.asarray(0.0).dtype
    base = core.make_params(
        track,
        params,
        control_hz=control_hz,
        physics_hz=physics_hz,
        max_lap_time_factor=max_lap_time_factor,
        dtype=dtype,
    )
    max_steps = rollout.max_steps(base)
    key = jax.random.PRNGKey(0)

    def lap_time(p: VehicleParams):
        env = dataclasses.replace(base, vehicle=p)
        if follow_reference:
            prof = qss.speed_profile(track, p, dtype=dtype)
            env = dataclasses.replace(
                env,
                ref_speed_mps=prof.speed_mps,
                ref_time_s=prof.time_s,
                ref_lap_time_s=prof.lap_time_s,
            )
        policy = make_policy(p)
        _, final, _ = rollout.run(lambda _, obs: policy(obs), None, key, env, max_steps)
        done = final.reason == core.LAP_COMPLETED
        return jnp.where(done, final.time_s, jnp.nan)

    return lap_time
