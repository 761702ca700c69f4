"""The forward/backward passes of the QSS reference (:mod:`f1_env.reference.qss`, whose
docstring describes the construction) over the limits of :mod:`f1_env.reference.limits`,
and the :class:`SpeedProfile` they give."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from f1_env.reference.limits import (
    _SHORTCUTS,
    MODELS,
    _sqrt_pos,
    accel_limit_mps2,
    cornering_limit_mps,
    decel_limit_mps2,
)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SpeedProfile:
    """The QSS reference on the track grid. Arrays (N,) over ``s_m``."""

    s_m: jax.Array
    speed_mps: jax.Array  # reference speed
    time_s: jax.Array  # reference time at s (0 at s = 0)
    accel_mps2: jax.Array  # reference longitudinal acceleration dV/dt = V dV/ds
    limit_mps: jax.Array  # steady cornering limit V_max(kappa(s)) (top speed on straights)
    lap_time_s: jax.Array
    closed: bool = dataclasses.field(metadata=dict(static=True))

    def speed_at(self, s_m):
        return jnp.interp(_fold(self, s_m), self.s_m, self.speed_mps)

    def time_at(self, s_m):
        """Reference time [s] at progress ``s_m``; on closed tracks it keeps counting laps."""
        laps = jnp.floor(s_m / self.s_m[-1]) if self.closed else 0.0
        return laps * self.lap_time_s + jnp.interp(_fold(self, s_m), self.s_m, self.time_s)


def _fold(profile, s_m):
    length = profile.s_m[-1]
    return jnp.mod(s_m, length) if profile.closed else jnp.clip(s_m, 0.0, length)


_ON_LIMIT_REL = 1e-4  # a pass speed this close (relative) below the cap counts as on it


@jax.custom_jvp
def _cap(v, cap):
    """``min(v, cap)``; for the derivative a speed within ``_ON_LIMIT_REL`` of the cap is on it.

    In a long corner at the cornering limit the explicit pass step overshoots the limit
    (``dA/dV`` is steep there) and hovers a few um/s below it; the derivative of that hovering
    grows step by step although the speeds stay pinned to the limit. Their derivative is the
    limit's.
    """
    return jnp.minimum(v, cap)


@_cap.defjvp
def _cap_jvp(primals, tangents):
    (v, cap), (dv, dcap) = primals, tangents
    on_limit = v >= cap * (1.0 - _ON_LIMIT_REL)
    return _cap(v, cap), jnp.where(on_limit, dcap, dv)


def _forward(v0, kappa, vmax, ds, accel, drs=None):
    """V^2 integrated in s with a midpoint step, capped by the cornering limit. With ``drs``
    (an array like ``kappa``), ``accel(v, kappa, drs)``; without, ``accel(v, kappa)``."""

    def step(v, xs):
        if drs is None:
            k0, k1, cap = xs
            a1 = accel(v, k0)
            a2_at = lambda vm: accel(vm, 0.5 * (k0 + k1))
        else:
            k0, k1, cap, d0, d1 = xs
            a1 = accel(v, k0, d0)
            a2_at = lambda vm: accel(vm, 0.5 * (k0 + k1), 0.5 * (d0 + d1))
        v_mid = _sqrt_pos(v * v + a1 * ds)
        a2 = a2_at(v_mid)
        v_next = _cap(_sqrt_pos(v * v + 2.0 * a2 * ds), cap)
        return v_next, v_next

    xs = (kappa[:-1], kappa[1:], vmax[1:])
    if drs is not None:
        xs = xs + (drs[:-1], drs[1:])
    _, vs = jax.lax.scan(step, v0, xs)
    return jnp.concatenate([v0[None], vs])


def profile_arrays(
    kappa,
    ds,
    params,
    *,
    closed,
    start_speed_mps=None,
    model="axle",
    gear_blend_rpm=0.0,
    drs=None,
):
    """Reference speed (N,) on a uniform grid of curvature ``kappa`` (N,) with spacing ``ds``.

    For closed tracks ``kappa[0] == kappa[-1]`` (the same point). ``gear_blend_rpm``: see
    :func:`f1_env.reference.limits.traction_force_n`. ``drs`` (N,): the track's DRS zones
    (0-1; None: none); the flap is open where they allow while the car accelerates or holds
    its speed, and shut under braking (the backward pass).
    """
    if model not in MODELS:
        raise ValueError(f"model = {model!r}: must be one of {MODELS}")
    vmax = cornering_limit_mps(kappa, params, model, gear_blend_rpm=gear_blend_rpm, drs=drs)
    if drs is None:
        acc = lambda v, k: accel_limit_mps2(v, k, params, model, gear_blend_rpm)
    else:
        acc = lambda v, k, d: accel_limit_mps2(v, k, params, model, gear_blend_rpm, d)
    dec = lambda v, k: decel_limit_mps2(v, k, params, model)
    if closed:
        n = kappa.shape[0] - 1  # unique points
        i0 = jnp.argmin(vmax[:n])
        order = (jnp.arange(n + 1) + i0) % n  # start at the slowest point, wrap once
        k_r, v_r = kappa[order], vmax[order]
        fwd = _forward(v_r[0], k_r, v_r, ds, acc, None if drs is None else drs[order])
        bwd = _forward(v_r[0], k_r[::-1], v_r[::-1], ds, dec)[::-1]
        v_rolled = jnp.minimum(fwd, bwd)[:n]
        speed = jnp.zeros(n, v_rolled.dtype).at[order[:n]].set(v_rolled)
        return jnp.concatenate([speed, speed[:1]]), vmax
    v0 = jnp.asarray(start_speed_mps, kappa.dtype)
    fwd = _forward(v0, kappa, vmax.at[0].set(jnp.maximum(vmax[0], v0)), ds, acc, drs)
    bwd = _forward(vmax[-1], kappa[::-1], vmax[::-1], ds, dec)[::-1]
    speed = jnp.minimum(fwd, bwd)
    return speed.at[0].set(jnp.minimum(v0, bwd[0])), vmax


def _times(speed, ds):
    seg = 2.0 * ds / jnp.maximum(speed[1:] + speed[:-1], 1e-6)
    return jnp.concatenate([jnp.zeros(1, speed.dtype), jnp.cumsum(seg)])


def _profile_impl(
    kappa, ds, params, closed, start, model, gear_blend_rpm=0.0, drs=None, shortcuts=()
):
    token = _SHORTCUTS.set(frozenset(shortcuts))  # read while this traces (see _SHORTCUTS)
    try:
        speed, vmax = profile_arrays(
            kappa,
            ds,
            params,
            closed=closed,
            start_speed_mps=start,
            model=model,
            gear_blend_rpm=gear_blend_rpm,
            drs=drs,
        )
    finally:
        _SHORTCUTS.reset(token)
    time = _times(speed, ds)
    dv2 = jnp.gradient(speed * speed, ds)
    s = jnp.arange(kappa.shape[0], dtype=kappa.dtype) * ds
    return SpeedProfile(
        s_m=s,
        speed_mps=speed,
        time_s=time,
        accel_mps2=0.5 * dv2,
        limit_mps=vmax,
        lap_time_s=time[-1],
        closed=closed,
    )
