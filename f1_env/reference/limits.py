"""The steady-state limits of the QSS reference (:mod:`f1_env.reference.qss`, whose docstring
describes the construction): axle loads, the traction force in the scheduled gear, the
largest acceleration and deceleration at a speed on a curvature, and the cornering limit
``V_max(kappa)``, all differentiable in the vehicle parameters."""

from __future__ import annotations

import contextvars

import jax
import jax.numpy as jnp

from f1_env.physics import dynamics, mathfn
from f1_env.physics import powertrain as ptm
from f1_env.physics.tyre import axles_grip_n, peak_mu

MODELS = ("axle", "point_mass")


_BISECTION_STEPS = 48


_NEWTON_STEPS = 3


# Exact shortcuts for the profile of parameters whose values are known when it is traced
# (``qss.speed_profile``, ``qss.speed_profile_set``): "load_free" (``Tyre.load_sensitivity``
# is 0: one pass of the load-transfer fixed point is the fixed point) and "linear_curvature"
# (the tyre curves' E are 0: eq. (5)'s inverse needs no Newton step). Each leaves every value
# as it is and removes work from the program: the default car's profile compiles in half the
# time. Traced parameters (``jax.grad``) take the general path, whose derivatives these
# shortcuts would change.
_SHORTCUTS: contextvars.ContextVar[frozenset] = contextvars.ContextVar(
    "qss_shortcuts", default=frozenset()
)


def _shortcuts_for(params) -> tuple[str, ...]:
    """The shortcuts that are exact for ``params`` (none if its tyre's values are traced)."""
    ty = params.tyre
    try:
        load_free = float(ty.load_sensitivity) == 0.0
        linear = float(ty.e_lat) == 0.0 and float(ty.e_long) == 0.0
    except TypeError:  # a traced value (jax.errors.ConcretizationTypeError) or an array
        return ()
    return tuple(n for n, ok in (("linear_curvature", linear), ("load_free", load_free)) if ok)


def _loads(v, params, drs=None):
    """Static axle loads, drag and total load at speed ``v``; ``drs`` (0-1 or None) opens the
    DRS flap as in :func:`f1_env.physics.dynamics.axle_loads_n`."""
    ch, ae = params.chassis, params.aero
    wheelbase = ch.cog_to_front_m + ch.cog_to_rear_m
    weight = ch.mass_kg * ch.gravity_mps2
    q = 0.5 * ae.air_density_kgpm3 * v * v
    down = q * ae.downforce_area_m2
    rear_share, drag_area, total = 1.0 - ae.balance_front, ae.drag_area_m2, weight + down
    if drs is not None:
        rear_share = rear_share - drs * ae.drs_downforce_loss
        drag_area = drag_area * (1.0 - drs * ae.drs_drag_reduction)
        total = weight + down * (1.0 - drs * ae.drs_downforce_loss)
    front = weight * ch.cog_to_rear_m / wheelbase + ae.balance_front * down
    rear = weight * ch.cog_to_front_m / wheelbase + rear_share * down
    return front, rear, q * drag_area, total


def traction_force_n(v, params, blend_rpm=0.0):
    """Full-throttle force at the road [N] in the gear the shift schedule holds at speed ``v``.

    That is the lowest gear whose engine speed is below the upshift point (the top gear up to
    the rev limiter). No wheel slip.

    The force drops where the schedule shifts up (13 800 rpm is past the point where the next
    gear pulls harder). So that the lap time stays a smooth function of the parameters, the
    step can be spread over ``blend_rpm`` of engine speed centred on the upshift point: gear
    ``g``'s share falls from 1 to 0 by a C1 smoothstep as its engine speed passes
    ``upshift_rpm +- blend_rpm / 2``. Outside these bands the force is exactly the scheduled
    gear's. ``blend_rpm=0`` (default; a Python number) is the hard step of the reference.
    """
    pt = params.powertrain
    ratios = jnp.asarray(pt.gear_ratios)
    n = ratios.shape[-1]
    rpm = (v / pt.wheel_radius_m)[..., None] * ratios * ptm.RPM_PER_RADPS
    if blend_rpm == 0:
        gear = jnp.minimum(jnp.sum(rpm >= pt.upshift_rpm, axis=-1), n - 1)
        return ptm.wheel_force_curve_n(v, gear, pt)
    # Gears fully past the band are left behind; the next one (gear g) may be inside its band,
    # sharing the force with g + 1. Adjacent gears are far more than a band apart in rpm.
    g = jnp.minimum(jnp.sum(rpm >= pt.upshift_rpm + 0.5 * blend_rpm, axis=-1), n - 1)
    rpm_g = jnp.take_along_axis(rpm, g[..., None], axis=-1)[..., 0]
    past = jnp.where(g < n - 1, mathfn.smoothstep((rpm_g - pt.upshift_rpm) / blend_rpm + 0.5), 0.0)
    f_g = ptm.wheel_force_curve_n(v, g, pt)
    f_next = ptm.wheel_force_curve_n(v, jnp.minimum(g + 1, n - 1), pt)
    return f_g + past * (f_next - f_g)


_TRANSFER_PASSES = 2  # fixed-point passes of the load-sensitive friction under load transfer


def _transfer_iterate(limits, fz_f0, fz_r0, shift0, k, tyre, lateral):
    """``limits(mu_f, mu_r)``, the largest longitudinal force F, with each axle's peak friction
    taken at its load under that force's transfer: the front carries ``fz_f0 + shift0 - k F``
    and the rear ``fz_r0 - shift0 + k F``, with ``shift0`` the transfer without F.

    ``lateral``: the (front, rear) lateral load transfer of the cornering.

    Without load sensitivity one pass is exact. With it the friction follows the load, a
    fixed point found from the static loads in a few passes (the transfer moves the friction
    by a few per cent, and F by less).
    """
    d_f, d_r = lateral
    force = limits(peak_mu(fz_f0, tyre, d_f), peak_mu(fz_r0, tyre, d_r))
    if "load_free" in _SHORTCUTS.get():
        return force
    for _ in range(_TRANSFER_PASSES):
        shift = shift0 - k * jnp.minimum(force, 1e6)
        mu_f = peak_mu(jnp.maximum(fz_f0 + shift, 1.0), tyre, d_f)
        mu_r = peak_mu(jnp.maximum(fz_r0 - shift, 1.0), tyre, d_r)
        force = limits(mu_f, mu_r)
    return force


def _axle_force_limit(c, a0, k, fy, mu):
    """Largest F >= 0 with ``(c F)^2 + fy^2 <= mu^2 (a0 + k F)^2`` (inf when unbounded).

    ``c`` is the axle's share of F, ``a0 + k F`` its load (load transfer ``k = +-h/L``).
    """
    qa = c * c - mu * mu * k * k
    qb = -2.0 * mu * mu * a0 * k
    qc = fy * fy - mu * mu * a0 * a0
    disc = qb * qb - 4.0 * qa * qc
    safe_qa = jnp.where(jnp.abs(qa) > 1e-12, qa, 1e-12)
    root = (-qb + _sqrt_pos(disc)) / (2.0 * safe_qa)
    big = jnp.asarray(1e12, root.dtype)
    limit = jnp.where(qa > 1e-12, root, big)
    feasible = (qc <= 0.0) | ((disc >= 0.0) & (root >= 0.0) & (qa > 1e-12))
    return jnp.where(feasible, jnp.maximum(limit, 0.0), 0.0)


@jax.custom_jvp
def _sqrt_pos(x):
    """``sqrt(max(x, 0))`` whose derivative is 0 where ``x <= 0`` (the flat side of the clip).

    The plain form's derivative there is ``0 * inf``, a NaN that would reach every parameter
    through the unselected branch of a ``jnp.where``. The value is the plain form's.
    """
    return jnp.sqrt(jnp.maximum(x, 0.0))


@_sqrt_pos.defjvp
def _sqrt_pos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    y = _sqrt_pos(x)
    pos = x > 0.0
    return y, jnp.where(pos, 0.5 * dx / jnp.where(pos, y, 1.0), 0.0)


@jax.custom_jvp
def _arcsin_clipped(u):
    """``arcsin(clip(u, 0, 1))`` with the one-sided derivative of the clip at the ends.

    At full utilisation (``u >= 1``) the derivative is 0 (the clipped, flat side) instead of
    the infinite slope of ``arcsin`` at 1: the inverse tyre curve is vertical at its peak.
    """
    return jnp.arcsin(jnp.clip(u, 0.0, 1.0))


@_arcsin_clipped.defjvp
def _arcsin_clipped_jvp(primals, tangents):
    (u,), (du,) = primals, tangents
    inside = (u >= 0.0) & (u < 1.0)
    safe = jnp.where(inside, u, 0.0)
    return _arcsin_clipped(u), jnp.where(inside, du / jnp.sqrt(1.0 - safe * safe), 0.0)


@jax.custom_jvp
def _solve_curvature(target, e):
    """``x`` with ``x - E (x - atan x) = target`` (eq. 5's inner argument, ``x = B s``)."""
    x = target
    for _ in range(6):  # Newton; exact in one step for E = 0
        g = x - e * (x - jnp.arctan(x)) - target
        x = x - g / (1.0 - e * x * x / (1.0 + x * x))
    return x


@_solve_curvature.defjvp
def _solve_curvature_jvp(primals, tangents):
    # Implicit-function rule on the solved equation rather than through the iterations.
    (target, e), (d_target, d_e) = primals, tangents
    x = _solve_curvature(target, e)
    return x, (d_target + d_e * (x - jnp.arctan(x))) / (1.0 - e * x * x / (1.0 + x * x))


def _slip_for_utilisation(u, b, c, e):
    """Slip at which eq. (5) delivers the fraction ``u`` in [0, 1] of its peak (rising side)."""
    target = jnp.tan(_arcsin_clipped(u) / c)
    if "linear_curvature" in _SHORTCUTS.get():
        return target / b
    return _solve_curvature(target, e) / b


def _cornering_terms(v, kappa, params, drs=None):
    """Per-axle lateral forces of steady cornering and the longitudinal force it costs.

    A cornering bicycle runs at a body slip angle ``beta ~ b kappa - alpha_r`` and steers its
    front wheels by ``delta ~ L kappa + alpha_f - alpha_r``. Holding speed then needs, beyond
    drag, ``m a_y (tan(alpha_r) - b kappa)`` (the centripetal acceleration has a body-x
    component) plus ``F_yf sin(delta)`` (the steered front force points backwards). Slip angles
    come from inverting eq. (5) at each axle's lateral utilisation.
    """
    ch, ty = params.chassis, params.tyre
    m = ch.mass_kg
    wheelbase = ch.cog_to_front_m + ch.cog_to_rear_m
    fz_f0, fz_r0, drag, _ = _loads(v, params, drs)
    k_abs = jnp.abs(kappa)
    ay = v * v * k_abs
    fy_f = m * ay * ch.cog_to_rear_m / wheelbase
    fy_r = m * ay * ch.cog_to_front_m / wheelbase
    d_f, d_r = dynamics.lateral_transfer_n(ay, params)
    alpha_f = _slip_for_utilisation(
        fy_f / (peak_mu(fz_f0, ty, d_f) * fz_f0), ty.b_lat, ty.c_lat, ty.e_lat
    )
    alpha_r = _slip_for_utilisation(
        fy_r / (peak_mu(fz_r0, ty, d_r) * fz_r0), ty.b_lat, ty.c_lat, ty.e_lat
    )
    delta = wheelbase * k_abs + alpha_f - alpha_r
    crab_body = m * ay * (jnp.tan(alpha_r) - ch.cog_to_rear_m * k_abs)
    crab_steer = fy_f * jnp.sin(delta)
    return fz_f0, fz_r0, drag, fy_f, fy_r, crab_body, crab_steer


def cornering_resistance_n(v, kappa, params):
    """Longitudinal force [N] that holding speed ``v`` on ``kappa`` costs: drag plus the body-slip
    and steer-angle terms of a cornering bicycle (see :func:`_cornering_terms`)."""
    _, _, drag, _, _, crab_body, crab_steer = _cornering_terms(v, kappa, params)
    return drag + crab_body + crab_steer


def traction_with_slip_n(v, force, params, gear_blend_rpm=0.0):
    """Full-throttle force at the road [N] at speed ``v`` when the rear axle delivers about
    ``force``: the engine runs at the speed of the slipping wheel (quasi-static, no load
    transfer)."""
    _, fz_r0, _, _ = _loads(v, params)
    return _traction_with_slip(v, force, fz_r0, params, gear_blend_rpm)


def _traction_with_slip(v, force, fz_r, params, blend_rpm):
    """Engine force at the road when delivering ``force``: the wheel turns faster than the road
    by the slip ratio the tyre needs, and the engine runs at that speed. At a steady wheel
    speed the road force is the wheel torque / radius; the slip power is lost in the tyre."""
    ty = params.tyre
    slip = _slip_for_utilisation(
        force / (peak_mu(fz_r, ty) * fz_r), ty.b_long, ty.c_long, ty.e_long
    )
    return traction_force_n(v * (1.0 + slip), params, blend_rpm)


def accel_limit_mps2(v, kappa, params, model="axle", gear_blend_rpm=0.0, drs=None):
    """Largest longitudinal acceleration [m/s^2] at speed ``v`` on curvature ``kappa``.

    Negative when the car cannot hold speed (drag above what traction allows, or a lateral
    demand beyond the grip). ``gear_blend_rpm``: see :func:`traction_force_n`. ``drs``: how far
    the DRS flap is open (0-1; None: shut).
    """
    ch, ty = params.chassis, params.tyre
    m = ch.mass_kg
    if model == "point_mass":
        fz_f0, fz_r0, drag, _ = _loads(v, params, drs)
        ay = v * v * jnp.abs(kappa)
        engine = traction_force_n(v, params, gear_blend_rpm)
        grip = axles_grip_n(fz_f0, fz_r0, ty)
        fx = _sqrt_pos(grip * grip - (m * ay) ** 2)
        fx = jnp.where(m * ay <= grip, jnp.minimum(fx, engine), 0.0)
        return (fx - drag) / m
    fz_f0, fz_r0, drag, fy_f, fy_r, crab_body, crab_steer = _cornering_terms(v, kappa, params, drs)
    resist = drag + crab_body + crab_steer
    # The load transfer follows the body-x acceleration, (F - drag - crab_steer) / m: with the
    # car at a body slip angle it exceeds the acceleration along the path by crab_body / m.
    body = drag + crab_steer
    wheelbase = ch.cog_to_front_m + ch.cog_to_rear_m
    k = ch.cog_height_m / wheelbase
    lateral = dynamics.lateral_transfer_n(v * v * jnp.abs(kappa), params)
    mu_f0, mu_r0 = peak_mu(fz_f0, ty, lateral[0]), peak_mu(fz_r0, ty, lateral[1])

    def limits(mu_f, mu_r):
        # Rear traction: its load is fz_r0 + (F - body) k.
        rear = _axle_force_limit(1.0, fz_r0 - body * k, k, fy_r, mu_r)
        # The front axle, unloaded by the transfer, must keep its lateral share.
        front_room = (mu_f * fz_f0 - fy_f) / jnp.maximum(mu_f * k, 1e-12)
        front = jnp.where(fy_f <= mu_f * fz_f0, body + front_room, 0.0)
        return jnp.minimum(rear, front)

    grip = _transfer_iterate(limits, fz_f0, fz_r0, body * k, k, ty, lateral)
    engine = traction_force_n(v, params, gear_blend_rpm)
    fx = jnp.minimum(grip, engine)
    fx = jnp.minimum(
        grip, _traction_with_slip(v, fx, fz_r0 + (fx - body) * k, params, gear_blend_rpm)
    )
    lateral_ok = (fy_f <= mu_f0 * fz_f0) & (fy_r <= mu_r0 * fz_r0)
    return jnp.where(lateral_ok, (fx - resist) / m, -(resist + fy_r) / m)


def decel_limit_mps2(v, kappa, params, model="axle"):
    """Largest deceleration [m/s^2, positive] at speed ``v`` on curvature ``kappa``."""
    ch, ty = params.chassis, params.tyre
    m = ch.mass_kg
    if model == "point_mass":
        fz_f0, fz_r0, drag, _ = _loads(v, params)
        ay = v * v * jnp.abs(kappa)
        grip = axles_grip_n(fz_f0, fz_r0, ty)
        fx = _sqrt_pos(grip * grip - (m * ay) ** 2)
        return (fx + drag) / m
    fz_f0, fz_r0, drag, fy_f, fy_r, crab_body, crab_steer = _cornering_terms(v, kappa, params)
    resist = drag + crab_body + crab_steer
    body = drag + crab_steer  # sets the load transfer, as in accel_limit_mps2
    wheelbase = ch.cog_to_front_m + ch.cog_to_rear_m
    k = ch.cog_height_m / wheelbase
    bias = params.brakes.bias_front

    def limits(mu_f, mu_r):
        # Braking force F at the road moves (F + body) k of load to the front.
        front = _axle_force_limit(bias, fz_f0 + body * k, k, fy_f, mu_f)
        rear = _axle_force_limit(1.0 - bias, fz_r0 - body * k, -k, fy_r, mu_r)
        return jnp.minimum(front, rear)

    torque = ptm.max_brake_torque_nm(params.brakes) / params.powertrain.wheel_radius_m
    lateral = dynamics.lateral_transfer_n(v * v * jnp.abs(kappa), params)
    fb = jnp.minimum(_transfer_iterate(limits, fz_f0, fz_r0, body * k, -k, ty, lateral), torque)
    return (fb + resist) / m


def top_speed_mps(params, model="axle", gear_blend_rpm=0.0):
    """Straight-line top speed [m/s]: where the engine force in the scheduled gear meets drag."""
    return cornering_limit_mps(
        jnp.zeros(1), params, model, v_hi=200.0, gear_blend_rpm=gear_blend_rpm
    )[0]


def cornering_limit_mps(kappa, params, model="axle", v_hi=200.0, gear_blend_rpm=0.0, drs=None):
    """Highest steady speed [m/s] on curvature ``kappa`` (array): the largest V at which the car
    can hold speed, i.e. ``accel_limit_mps2(V, kappa) >= 0``. On a straight: the top speed.
    ``drs``: (array like ``kappa``, or None) how far the DRS flap is open.
    """
    kappa = jnp.asarray(kappa)
    g = lambda v: accel_limit_mps2(v, kappa, params, model, gear_blend_rpm, drs)
    lo = jnp.zeros_like(kappa)
    hi = jnp.full_like(kappa, v_hi)

    def bisect(_, bounds):
        lo, hi = bounds
        mid = 0.5 * (lo + hi)
        ok = g(mid) >= 0.0
        return jnp.where(ok, mid, lo), jnp.where(ok, hi, mid)

    lo, hi = jax.lax.stop_gradient(jax.lax.fori_loop(0, _BISECTION_STEPS, bisect, (lo, hi)))
    v = lo
    # Newton steps on g(V) = 0 from the bracketed root (value unchanged to rounding), with the
    # parameters held constant; then the derivative by the implicit-function rule,
    # dV/dp = -(dg/dp) / (dg/dV), through a term that is exactly zero in value.
    fixed = jax.lax.stop_gradient(params)
    g_fixed = lambda v: accel_limit_mps2(v, kappa, fixed, model, gear_blend_rpm, drs)
    slope = jnp.ones_like(v)
    for _ in range(_NEWTON_STEPS):
        val, slope = jax.jvp(g_fixed, (v,), (jnp.ones_like(v),))
        step = jnp.where(
            jnp.abs(slope) > 1e-6, val / jnp.where(jnp.abs(slope) > 1e-6, slope, 1.0), 0.0
        )
        v = jnp.clip(v - step, lo - 1e-3, hi + 1e-3)
    live = g(v)
    ok = jnp.abs(slope) > 1e-6
    return v - jnp.where(ok, (live - jax.lax.stop_gradient(live)) / jnp.where(ok, slope, 1.0), 0.0)
