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
"""

from __future__ import annotations

import contextvars
import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.physics import dynamics, mathfn
from f1_env.physics import powertrain as ptm
from f1_env.physics.params import VehicleParams
from f1_env.physics.tyre import axles_grip_n, peak_mu
from f1_env.track import conditions
from f1_env.util import store
from f1_env.util.arrays import default_float

MODELS = ("axle", "point_mass")
_BISECTION_STEPS = 48
_NEWTON_STEPS = 3
GEAR_BLEND_RPM = 100.0  # upshift band [rpm] of the differentiable lap time (lap_time)

# Exact shortcuts for the profile of parameters whose values are known when it is traced
# (:func:`speed_profile`, :func:`speed_profile_set`): "load_free" (``Tyre.load_sensitivity``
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


# ----------------------------------------------------------------------------------------------
# Envelope
# ----------------------------------------------------------------------------------------------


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


# ----------------------------------------------------------------------------------------------
# Forward/backward passes
# ----------------------------------------------------------------------------------------------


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
    :func:`traction_force_n`. ``drs`` (N,): the track's DRS zones (0-1; None: none); the flap
    is open where they allow while the car accelerates or holds its speed, and shut under
    braking (the backward pass).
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


_profile = jax.jit(
    _profile_impl, static_argnames=("closed", "model", "gear_blend_rpm", "shortcuts")
)
