"""Quasi-steady-state (QSS) lap-time reference, built from this car's own limits.

The reference speed ``V(s)`` is the classic forward/backward construction (Casanova 2000,
ch. 4) over a g-g-V envelope derived from the vehicle model rather than a point-mass circle
(docs/physics.md#qss-reference, #7-a-reference-the-car-can-drive):

* **Lateral**, per axle with yaw balance: in steady cornering the axles carry ``m a_y b/L``
  (front) and ``m a_y a/L`` (rear) of the lateral force; each must fit in ``mu * Fz`` of its
  axle, with its share of the downforce and the longitudinal load transfer ``m a_x h / L``.
* **Traction** through the rear axle only: the engine map in the gear the shift schedule
  holds (the lowest gear whose engine speed is below the upshift point), and the rear axle's
  friction ellipse, which also carries the lateral share.
* **Braking** on both axles, split by the bias, capped by the peak torques and by each axle's
  friction ellipse with load transfer; drag helps.
* **Drag** everywhere; top speed is where the engine force meets drag.
* **Steady-state bicycle corrections**: the body slip and steer angle of a cornering bicycle
  (slip angles from inverting eq. (5)) cost a longitudinal force that the rear axle must also
  deliver, and the traction force is read at the engine speed of the slipping rear wheel.

Each axle limit with load transfer is a quadratic in the axle force and is solved in closed
form, so the profile is differentiable in the vehicle parameters. The cornering limit
``V_max(kappa)`` is found by bisection and then refined by Newton steps on the same
condition, which carry its derivative (implicit-function rule).

Closed tracks wrap: the passes start at the slowest point of the cornering limit, which no
acceleration or braking can change. Open tracks start at ``track.start_speed_mps``.

Gradients. :func:`lap_time` is differentiable (``jax.grad``) in every float field of the
parameters; :mod:`f1_env.reference.sensitivity` checks it against central differences. Where the
construction is not smooth:

* **Minima** (forward against backward pass, the cornering-limit cap, grip against engine,
  front against rear axle, the brake-torque cap) take the derivative of the smaller branch,
  a sub-gradient at ties; the lap time is continuous across a switch of branch.
* **Clips** -- ``sqrt(max(x, 0))`` and the inverse tyre curve at full utilisation -- take the
  derivative of the flat side of the clip (0) where clipped, instead of ``0 * inf``.
* **Cornering limit**: bisection carries no derivative; ``dV/dp = -(dg/dp) / (dg/dV)`` by the
  implicit-function rule at the root of ``g = accel_limit_mps2``.
* **Gear changes**: the shift schedule's force steps down at each upshift, so with the hard
  step the lap time on the s-grid jumps whenever a grid speed crosses an upshift speed: a
  sawtooth in any parameter that moves speeds or shift points (drag, efficiency, ratios...).
  Its slope is not the lap time's trend (8 % off for the drag area on ``seed_sector``).
  :func:`lap_time` therefore spreads the step over :data:`GEAR_BLEND_RPM` (100 rpm, 0.7 % of
  the upshift speed; see :func:`traction_force_n`), which makes it smooth and moves it by
  under 2 ms. :func:`speed_profile` (the environment's reference) keeps the hard step.
* **No derivative** where the QSS does not use a field (yaw inertia, load-transfer lag,
  steering, downshift point, shift time, wheel and engine inertia), nor where a limit is not
  reached on the lap (rev limiter, idle speed, map points below the speeds driven).

``model="point_mass"`` gives the seed's variant for comparison: one friction circle of radius
``mu (m g + downforce) / m`` for cornering, traction and braking alike (no axle balance, no
brake-torque limit, no rear-only traction), with the same engine map and drag.

This module is the reference's API; the steady-state limits are computed in
:mod:`f1_env.reference.limits` and the passes in :mod:`f1_env.reference.passes` (their public
names are importable from here too).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.physics.params import VehicleParams
from f1_env.reference.limits import (
    MODELS,
    _shortcuts_for,
    accel_limit_mps2,
    cornering_limit_mps,
    cornering_resistance_n,
    decel_limit_mps2,
    top_speed_mps,
    traction_force_n,
    traction_with_slip_n,
)
from f1_env.reference.passes import SpeedProfile, _profile_impl, profile_arrays
from f1_env.track import conditions
from f1_env.util import store
from f1_env.util.arrays import default_float

__all__ = [
    "GEAR_BLEND_RPM",
    "MODELS",
    "SpeedProfile",
    "accel_limit_mps2",
    "cornering_limit_mps",
    "cornering_resistance_n",
    "decel_limit_mps2",
    "lap_time",
    "lap_time_and_grad",
    "profile_arrays",
    "speed_profile",
    "speed_profile_set",
    "top_speed_mps",
    "traction_force_n",
    "traction_with_slip_n",
]

GEAR_BLEND_RPM = 100.0  # upshift band [rpm] of the differentiable lap time (lap_time)


def _check(track, params):
    if not isinstance(params, VehicleParams):
        raise TypeError(f"params must be a VehicleParams, got {type(params).__name__}")
    if not track.closed and track.start_speed_mps is None:
        raise ValueError(f"track {track.name!r} is open and has no start_speed_mps")


def speed_profile(
    track, params=None, *, model="axle", dtype=None, gear_blend_rpm=0.0
) -> SpeedProfile:
    """The QSS reference of ``params`` (default car) on ``track``.

    Args:
      track: a :class:`f1_env.track.Track`.
      params: :class:`f1_env.VehicleParams`; default ``VehicleParams()``.
      model: ``"axle"`` (this car's limits) or ``"point_mass"`` (the seed's g-g circle).
      dtype: array dtype (default: JAX's default float).
      gear_blend_rpm: upshift band [rpm] (see :func:`traction_force_n`); 0, the default, is
        the reference the environment and the drivers use.
    """
    params = VehicleParams() if params is None else params
    _check(track, params)
    params = conditions.vehicle_on(track, params)
    dtype = np.dtype(dtype or default_float())
    kappa = np.asarray(track.curvature_1pm, dtype)
    ds = float(track.ds_m)
    start = None if track.closed else float(track.start_speed_mps)
    grid = track.drs_zone_grid() if hasattr(track, "drs_zone_grid") else None
    drs = None if grid is None else np.asarray(grid, dtype)
    blend = float(gear_blend_rpm)
    leaves = jax.tree_util.tree_leaves(params)
    key = None
    if not any(isinstance(x, jax.core.Tracer) for x in leaves):  # kept only when concrete
        key = store.digest("qss", kappa, ds, track.closed, start, drs, model, blend, leaves)
        kept = _KEPT.get(key)
        if kept is not None:
            return jax.device_put(kept)
    profile = _profile(
        jnp.asarray(kappa),
        jnp.asarray(ds, dtype),
        params,
        track.closed,
        start,
        model,
        blend,
        None if drs is None else jnp.asarray(drs),
        _shortcuts_for(params),
    )
    if key is not None:
        _KEPT.put(key, jax.device_get(profile))
    return profile


# The references computed before, by what they depend on (memory and disk: f1_env.util.store);
# a first make of a track's env spends most of its time here.
_KEPT = store.Store("reference")


def _drs_grid(track, dtype):
    grid = track.drs_zone_grid() if hasattr(track, "drs_zone_grid") else None
    return None if grid is None else jnp.asarray(grid, dtype)


def speed_profile_set(
    kappa, ds_m, params=None, *, closed, start_speeds_mps=None, model="axle"
) -> SpeedProfile:
    """The QSS references of a set of tracks on grids of one size, in one vmapped program.

    Args:
      kappa: curvature (K, N) of K tracks on uniform grids of N points each.
      ds_m: grid spacings (K,).
      params: :class:`f1_env.VehicleParams`; default ``VehicleParams()``.
      closed: whether the tracks are circuits (all alike).
      start_speeds_mps: (K,) standing speeds of open tracks; None for circuits.
    Returns a :class:`SpeedProfile` whose arrays have a leading axis of size K; track k's
    is :func:`speed_profile` of a track with that grid.
    """
    params = VehicleParams() if params is None else params
    if not isinstance(params, VehicleParams):
        raise TypeError(f"params must be a VehicleParams, got {type(params).__name__}")
    kappa = jnp.asarray(kappa)
    ds = jnp.asarray(ds_m, kappa.dtype)
    fast = _shortcuts_for(params)
    if closed:
        return _profile_set(kappa, ds, params, True, None, model, fast)
    if start_speeds_mps is None:
        raise ValueError("start_speeds_mps: required for open tracks")
    starts = jnp.asarray(start_speeds_mps, kappa.dtype)
    return _profile_set(kappa, ds, params, False, starts, model, fast)


@functools.partial(jax.jit, static_argnames=("closed", "model", "shortcuts"))
def _profile_set(kappa, ds, params, closed, starts, model, shortcuts=()):
    def one(k, d, st):
        return _profile_impl(k, d, params, closed, st, model, shortcuts=shortcuts)

    if closed:
        return jax.vmap(lambda k, d: one(k, d, None))(kappa, ds)
    return jax.vmap(one)(kappa, ds, starts)


def lap_time(track, params=None, *, model="axle", gear_blend_rpm=GEAR_BLEND_RPM) -> jax.Array:
    """QSS lap time [s], differentiable in every float field of ``params`` (``jax.grad``).

    The profile of :func:`speed_profile` with the upshift spread over ``gear_blend_rpm``
    (default :data:`GEAR_BLEND_RPM`, see "Gradients" in the module docstring), which keeps the
    lap time a smooth function of the parameters; it lies within 2 ms of the reference lap
    time on the built-in tracks. ``gear_blend_rpm=0`` gives the reference's value exactly.
    """
    return speed_profile(track, params, model=model, gear_blend_rpm=gear_blend_rpm).lap_time_s


def lap_time_and_grad(track, params=None, *, model="axle", gear_blend_rpm=GEAR_BLEND_RPM):
    """``(lap_time(track, params), its gradient)``: the gradient is a :class:`VehicleParams` of
    ``dT/dp`` [s per unit]. Compiled once per track grid size and options, so repeated calls
    (a sensitivity table, an optimiser loop) reuse the compiled backward pass."""
    params = VehicleParams() if params is None else params
    _check(track, params)
    params = conditions.vehicle_on(track, params)
    dtype = jnp.asarray(jax.tree_util.tree_leaves(params)[0]).dtype
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.asarray(0.0).dtype
    kappa = jnp.asarray(np.asarray(track.curvature_1pm), dtype)
    ds = jnp.asarray(track.ds_m, dtype)
    start = None if track.closed else float(track.start_speed_mps)
    return _lap_time_and_grad(
        kappa,
        ds,
        params,
        track.closed,
        start,
        model,
        float(gear_blend_rpm),
        _drs_grid(track, dtype),
    )


def _lap_time_impl(kappa, ds, params, closed, start, model, gear_blend_rpm, drs=None):
    return _profile_impl(kappa, ds, params, closed, start, model, gear_blend_rpm, drs).lap_time_s


_lap_time_and_grad = jax.jit(
    jax.value_and_grad(_lap_time_impl, argnums=2),
    static_argnames=("closed", "start", "model", "gear_blend_rpm"),
)


_profile = jax.jit(
    _profile_impl, static_argnames=("closed", "model", "gear_blend_rpm", "shortcuts")
)
