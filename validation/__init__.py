"""Validation experiments for the vehicle model: pure functions that return numbers.

Each experiment says which check of ``docs/physics.md`` it implements and returns a
dict of plain Python floats (or small lists), so tests can assert on it and
``benchmarks/physics_report.py`` can print it. Nothing here prints or plots.

Predictions are computed independently of the code under test wherever the check is about
that code: closed-form formulas, and NumPy/SciPy re-derivations from the parameter values
(``scipy.interpolate.PchipInterpolator`` for the engine map, ``scipy.optimize.brentq`` for
balances). Simulated results come from :func:`f1_env.physics.dynamics.advance` driven by small JAX
drivers written here, or from :func:`f1_env.envs.simulate.simulate_lap` with the QSS driver.

Experiments:

* :func:`coast_down` -- #checks: drag deceleration at 50 m/s.
* :func:`powertrain_point` -- #checks: 120 rad/s wheel speed in 3rd, full throttle.
* :func:`peak_power` -- #checks: peak of the engine map's power curve.
* :func:`kinematic_steer_deg` -- #checks: the kinematic steer angle ``atan(L / R)``.
* :func:`tyre_peaks` -- #2-tyre-coefficients: peak positions of eq. (5), found on a grid.
* :func:`cornering_predictions`, :func:`constant_radius_limit`,
  :func:`constant_radius_limits` -- #6-a-constant-radius-cornering-check: the constant-radius
  test.
* :func:`top_speed_run` -- #3-one-powertrain: top speed from power against drag.
* :func:`standing_start` -- 0-100 and 0-200 km/h, traction-limited and full-throttle.
* :func:`qss_lap_times`, :func:`qss_driver_lap`, :func:`convergence`,
  :func:`float64_laps` -- #7-a-reference-the-car-can-drive and #integrator: the QSS reference,
  the QSS driver
  against it, the physics step and the float precision.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.optimize import brentq, minimize_scalar

from f1_env.envs import rollout, simulate
from f1_env.physics import dynamics
from f1_env.physics import powertrain as ptm
from f1_env.physics.params import VehicleParams
from f1_env.physics.tyre import magic_formula
from f1_env.reference import qss
from f1_env.track import builtin as tracks
from f1_env.track.data import TrackData
from f1_env.track.geometry import Track

KMH = 1.0 / 3.6  # m/s per km/h


def _f(x) -> float:
    return float(np.asarray(x))


def _default(params):
    return VehicleParams() if params is None else params


# ----------------------------------------------------------------------------------------------
# Independent NumPy re-derivations (not the package's functions)
# ----------------------------------------------------------------------------------------------


def _np_magic_formula(slip, fz_n, mu, b, c, e):
    """Eq. (5) in NumPy: ``mu Fz sin(C atan(B s - E (B s - atan(B s))))``."""
    bs = b * np.asarray(slip, float)
    return mu * fz_n * np.sin(c * np.arctan(bs - e * (bs - np.arctan(bs))))


def _np_peak(b, c, e, upper):
    """Slip [-] or [rad] of the maximum of eq. (5) on (0, upper), found numerically."""
    grid = np.linspace(0.0, upper, 20001)
    i = int(np.argmax(_np_magic_formula(grid, 1.0, 1.0, b, c, e)))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    res = minimize_scalar(
        lambda s: -_np_magic_formula(s, 1.0, 1.0, b, c, e),
        bounds=(lo, hi),
        method="bounded",
        options=dict(xatol=1e-12),
    )
    return float(res.x)


def _np_slip_for(u, b, c, e, peak):
    """Slip on the rising side of eq. (5) where it delivers the fraction ``u`` of its peak."""
    u = min(max(float(u), 0.0), 1.0)
    top = _np_magic_formula(peak, 1.0, 1.0, b, c, e)
    if u >= top:
        return peak
    return brentq(lambda s: _np_magic_formula(s, 1.0, 1.0, b, c, e) - u, 0.0, peak, xtol=1e-14)


def _np_engine(params):
    """The engine map as SciPy's PCHIP (clipped at the ends, as in the seed)."""
    pt = params.powertrain
    rpm = np.asarray(pt.engine_rpm, float)
    trq = np.asarray(pt.engine_torque_nm, float)
    spline = PchipInterpolator(rpm, trq)
    return lambda x: spline(np.clip(x, rpm[0], rpm[-1]))


def _car(params):
    """Plain floats of the parameters the closed-form checks need."""
    ch, ae, ty = params.chassis, params.aero, params.tyre
    return dict(
        m=_f(ch.mass_kg),
        g=_f(ch.gravity_mps2),
        a=_f(ch.cog_to_front_m),
        b=_f(ch.cog_to_rear_m),
        h=_f(ch.cog_height_m),
        rho=_f(ae.air_density_kgpm3),
        cla=_f(ae.downforce_area_m2),
        cda=_f(ae.drag_area_m2),
        beta_f=_f(ae.balance_front),
        mu=_f(ty.mu),
        by=_f(ty.b_lat),
        cy=_f(ty.c_lat),
        ey=_f(ty.e_lat),
    )


# ----------------------------------------------------------------------------------------------
# Seed checks
# ----------------------------------------------------------------------------------------------


def coast_down(params=None, speed_mps=50.0):
    """Longitudinal acceleration [m/s^2] coasting straight at ``speed_mps``
    (docs/physics.md#checks).

    Read from :func:`f1_env.physics.dynamics.outputs` (wheels rolling freely, no pedals, straight
    track); the prediction is pure drag, ``-rho C_D A V^2 / (2 m)`` (seed: -2.029 m/s^2).
    """
    params = _default(params)
    straight = Track.from_curvature(
        [0.0, 1000.0], [0.0, 0.0], 6.0, False, name="straight", start_speed_mps=speed_mps
    )
    td = TrackData.from_track(straight)
    state = dynamics.initial_state(speed_mps, params)
    out = jax.jit(dynamics.outputs)(state, 0.0, 0.0, params, td)
    c = _car(params)
    return dict(
        speed_mps=float(speed_mps),
        ax_mps2=_f(out["ax_mps2"]),
        ay_mps2=_f(out["ay_mps2"]),
        drag_prediction_mps2=-0.5 * c["rho"] * c["cda"] * speed_mps**2 / c["m"],
    )


def powertrain_point(params=None, omega_wheel_radps=120.0, gear=3):
    """Engine speed [rpm] and wheel torque [N m] at ``omega_wheel_radps`` in ``gear`` (1-based),
    full throttle, no shift in progress. Seed: 8 021 rpm and 3 425 N m in 3rd
    (docs/physics.md#checks).

    Returns the package's values and a SciPy re-derivation
    (``rpm = omega * ratio * 60 / 2 pi``, ``T = T_map(rpm) * ratio * eta``).
    """
    params = _default(params)
    pt = params.powertrain
    g = jnp.asarray(gear - 1, jnp.int32)
    rpm = _f(ptm.engine_rpm(jnp.asarray(omega_wheel_radps), g, pt))
    torque = _f(ptm.drive_torque_nm(jnp.asarray(omega_wheel_radps), g, 1.0, 0.0, pt))
    ratio = float(np.asarray(pt.gear_ratios)[gear - 1])
    rpm_ref = omega_wheel_radps * ratio * 60.0 / (2.0 * math.pi)
    torque_ref = float(_np_engine(params)(rpm_ref)) * ratio * _f(pt.efficiency)
    return dict(
        engine_rpm=rpm,
        wheel_torque_nm=torque,
        engine_rpm_reference=rpm_ref,
        wheel_torque_nm_reference=torque_ref,
    )


def peak_power(params=None):
    """Peak power [kW] of the full-throttle engine map and where it lies [rpm]
    (docs/physics.md#checks).

    Found on a 0.1 rpm grid over the map with :func:`f1_env.physics.powertrain.engine_torque_nm`
    (seed: 722 kW at 13 139 rpm on its 400-point grid), and with SciPy's PCHIP.
    """
    params = _default(params)
    pt = params.powertrain
    rpm_map = np.asarray(pt.engine_rpm, float)
    grid = np.arange(rpm_map[0], rpm_map[-1] + 0.05, 0.1)
    trq = np.asarray(ptm.engine_torque_nm(jnp.asarray(grid), 1.0, pt), float)
    power = trq * grid * 2.0 * math.pi / 60.0 / 1e3
    i = int(np.argmax(power))
    power_ref = _np_engine(params)(grid) * grid * 2.0 * math.pi / 60.0 / 1e3
    j = int(np.argmax(power_ref))
    return dict(
        peak_kw=float(power[i]),
        peak_rpm=float(grid[i]),
        peak_kw_reference=float(power_ref[j]),
        peak_rpm_reference=float(grid[j]),
    )


def kinematic_steer_deg(radius_m, params=None):
    """Kinematic (Ackermann) road-wheel angle ``atan(L / R)`` [deg]; 7.41 at 25 m
    (docs/physics.md#checks)."""
    params = _default(params)
    wheelbase = _f(params.chassis.cog_to_front_m) + _f(params.chassis.cog_to_rear_m)
    return math.degrees(math.atan(wheelbase / radius_m))


def tyre_peaks(params=None, fz_n=5000.0):
    """Where eq. (5) peaks, found on a fine grid of the package's
    :func:`f1_env.physics.tyre.magic_formula` (not its ``peak_slip``), and the peak values [N]
    (docs/physics.md#2-tyre-coefficients).

    Grids: slip angle 0..20 deg in 1e-4 deg steps, slip ratio 0..0.5 in 1e-6 steps.
    The far-slip values (20 deg, slip ratio 0.5) show the roll-off after the peak.
    """
    params = _default(params)
    ty = params.tyre
    alpha = np.arange(0.0, 20.0 + 1e-9, 1e-4)
    fy = np.asarray(
        magic_formula(jnp.asarray(np.radians(alpha)), fz_n, ty.mu, ty.b_lat, ty.c_lat, ty.e_lat),
        float,
    )
    kappa = np.arange(0.0, 0.5 + 1e-12, 1e-6)
    fx = np.asarray(
        magic_formula(jnp.asarray(kappa), fz_n, ty.mu, ty.b_long, ty.c_long, ty.e_long), float
    )
    i, j = int(np.argmax(fy)), int(np.argmax(fx))
    return dict(
        fz_n=float(fz_n),
        mu_fz_n=_f(ty.mu) * fz_n,
        lateral_peak_deg=float(alpha[i]),
        lateral_peak_n=float(fy[i]),
        lateral_at_20deg_n=float(fy[-1]),
        longitudinal_peak=float(kappa[j]),
        longitudinal_peak_n=float(fx[j]),
        longitudinal_at_0p5_n=float(fx[-1]),
    )


# ----------------------------------------------------------------------------------------------
# Constant radius (docs/physics.md#6-a-constant-radius-cornering-check)
# ----------------------------------------------------------------------------------------------


def circle_track(radius_m, half_width_m=6.0, num_points=629) -> Track:
    """A closed left-hand circle of ``radius_m`` [m] (constant curvature 1/R).

    ``num_points`` grid points whatever the radius, so circles of different radii share array
    shapes (one compile for a batch of them).
    """
    length = 2.0 * math.pi * radius_m
    return Track.from_curvature(
        [0.0, length],
        [1.0 / radius_m, 1.0 / radius_m],
        half_width_m,
        True,
        name=f"circle_R{radius_m:g}",
        ds_m=length / (num_points - 1),
    )


def _axle_balance(radius_m, c):
    """Eq. (16) of docs/physics.md per axle,
    ``V_i = sqrt(mu g / (1/R - mu beta_i q' / (share_i m)))`` with ``q' = rho C_L A / 2``; inf
    where the denominator is not positive."""
    wheelbase = c["a"] + c["b"]
    q = 0.5 * c["rho"] * c["cla"]
    out = []
    for share, beta in ((c["b"] / wheelbase, c["beta_f"]), (c["a"] / wheelbase, 1 - c["beta_f"])):
        den = 1.0 / radius_m - c["mu"] * beta * q / (share * c["m"])
        out.append(math.sqrt(c["mu"] * c["g"] / den) if den > 0 else math.inf)
    return out


def _axle_balance_with_drag(radius_m, c, v_hi):
    """Axle balance with the rear friction circle also carrying the drag force:
    ``hypot(m V^2/R * a/L, rho C_D A V^2 / 2) = mu (m g a/L + (1 - beta_f) q' V^2)``."""
    wheelbase = c["a"] + c["b"]
    q = 0.5 * c["rho"] * c["cla"]

    def rear(v):
        fz = c["m"] * c["g"] * c["a"] / wheelbase + (1 - c["beta_f"]) * q * v * v
        fy = c["m"] * v * v / radius_m * c["a"] / wheelbase
        fx = 0.5 * c["rho"] * c["cda"] * v * v
        return c["mu"] * fz - math.hypot(fx, fy)

    hi = min(v_hi, 300.0)
    return brentq(rear, 1.0, hi) if rear(hi) < 0 else math.inf


def _trimmed_bicycle(radius_m, c, *, body_x_transfer=True):
    """Steady-state bicycle on the circle, NumPy/SciPy: the largest V at which both axles can
    carry what the trim needs (per-axle friction circles, eq. (6), drive on the rear).

    In the trim the CoG runs on radius R at speed V with yaw rate V/R and body slip beta:
    the yaw balance sets the axle lateral forces (rear ``m v_x r a/L``, front ``m v_x r b/L /
    cos delta``), the slip angles follow from inverting eq. (5) on its rising side, beta and
    the steer angle delta from eq. (1); the rear must also deliver
    ``drag + F_yf sin(delta) - m v_y r`` longitudinally. With ``body_x_transfer`` the body-x
    acceleration ``-v_y r`` moves load ``m a_x h / L`` to the rear, as the dynamics does
    (docs/physics.md#axle-loads, with a_x in the body frame); without it, the loads are static
    plus aero.
    Returns (V_lim, dict of the trim at V_lim) -- angles in degrees.
    """
    wheelbase = c["a"] + c["b"]
    q = 0.5 * c["rho"] * c["cla"]
    peak = _np_peak(c["by"], c["cy"], c["ey"], math.radians(30.0))
    m, a, b, h, mu = c["m"], c["a"], c["b"], c["h"], c["mu"]

    def trim(v):
        r = v / radius_m
        beta, delta = 0.0, wheelbase / radius_m
        for _ in range(60):
            vx, vy = v * math.cos(beta), v * math.sin(beta)
            ax = -vy * r if body_x_transfer else 0.0
            fz_f = m * c["g"] * b / wheelbase + c["beta_f"] * q * vx * vx - m * ax * h / wheelbase
            fz_r = (
                m * c["g"] * a / wheelbase
                + (1 - c["beta_f"]) * q * vx * vx
                + m * ax * h / wheelbase
            )
            fy_r = m * vx * r * a / wheelbase
            fy_f = m * vx * r * b / wheelbase / math.cos(delta)
            alpha_r = _np_slip_for(fy_r / (mu * fz_r), c["by"], c["cy"], c["ey"], peak)
            alpha_f = _np_slip_for(fy_f / (mu * fz_f), c["by"], c["cy"], c["ey"], peak)
            beta = math.asin(b * math.cos(alpha_r) / radius_m) - alpha_r
            delta = alpha_f + math.atan((vy + a * r) / vx)
        fx_r = 0.5 * c["rho"] * c["cda"] * vx * vx + fy_f * math.sin(delta) - m * vy * r
        margin = min(mu * fz_f - fy_f, mu * fz_r - math.hypot(fx_r, fy_r))
        return margin, dict(
            body_slip_deg=math.degrees(beta),
            steer_deg=math.degrees(delta),
            alpha_front_deg=math.degrees(alpha_f),
            alpha_rear_deg=math.degrees(alpha_r),
            fx_rear_n=fx_r,
        )

    hi = 150.0
    if trim(hi)[0] >= 0:
        return math.inf, {}
    v = brentq(lambda x: trim(x)[0], 5.0, hi, xtol=1e-6)
    return v, trim(v)[1]


def cornering_predictions(radius_m, params=None):
    """Predictions of the steady cornering limit [m/s] on radius ``radius_m``
    (docs/physics.md#6-a-constant-radius-cornering-check).

    * ``axle_front_mps``, ``axle_rear_mps``, ``axle_balance_mps`` (their min): each axle
      carries its static-load share of ``m a_y`` and gets its aero share of the downforce.
    * ``point_mass_mps``: the seed's ``sqrt(mu g R / (1 - mu R rho C_L A / (2 m)))``.
    * ``axle_drag_mps``: the axle balance with the rear friction circle also carrying drag.
    * ``trimmed_bicycle_mps`` (+ ``trim``): the steady bicycle of :func:`_trimmed_bicycle`,
      with the body-x load transfer that the dynamics has; ``trimmed_bicycle_static_mps``
      without it (51.5 m/s at 100 m, docs/physics.md#6-a-constant-radius-cornering-check).
    * ``qss_mps``: the package's :func:`f1_env.reference.qss.cornering_limit_mps` (body slip and
      steer terms, no transfer in steady cornering).
    All but the last are computed here, independently of the package.
    """
    params = _default(params)
    c = _car(params)
    front, rear = _axle_balance(radius_m, c)
    den = 1.0 - c["mu"] * radius_m * c["rho"] * c["cla"] / (2.0 * c["m"])
    point_mass = math.sqrt(c["mu"] * c["g"] * radius_m / den) if den > 0 else math.inf
    axle = min(front, rear)
    with_drag = min(front, _axle_balance_with_drag(radius_m, c, rear))
    trim_v, trim = _trimmed_bicycle(radius_m, c, body_x_transfer=True)
    trim_static, _ = _trimmed_bicycle(radius_m, c, body_x_transfer=False)
    qss_v = _f(qss.cornering_limit_mps(jnp.asarray([1.0 / radius_m]), params)[0])
    return dict(
        radius_m=float(radius_m),
        axle_front_mps=front,
        axle_rear_mps=rear,
        axle_balance_mps=axle,
        limiting_axle="front" if front < rear else "rear",
        point_mass_mps=point_mass,
        axle_drag_mps=with_drag,
        trimmed_bicycle_mps=trim_v,
        trimmed_bicycle_static_mps=trim_static,
        trim=trim,
        qss_mps=qss_v,
    )


@dataclasses.dataclass(frozen=True)
class CircleDriverGains:
    """The constant-radius test driver (SI units).

    Steering: kinematic feed-forward ``atan(L kappa)`` of a commanded curvature made of the
    circle's 1/R, pure-pursuit feedback on the lateral offset and heading error (look-ahead
    ``pursuit_time_s`` x speed), an integral of the offset (the trim steer differs from the
    kinematic angle by the slip angles), and yaw-rate feedback on the curvature driven
    (``r / v``); counter-steer when the rear slip angle passes ``rear_slip_start`` x its peak.
    Throttle: speed PI controller on the ramped target with drag and ramp feed-forward through
    the full-throttle drive force in the current gear; faded out between ``rear_slip_start``
    and ``rear_slip_end`` x the rear axle's peak slip angle (the rear slip-angle guard).
    """

    pursuit_time_s: float = 0.9
    pursuit_min_m: float = 8.0
    pursuit_max_m: float = 60.0
    offset_integral_1ps: float = 0.5  # integral of n, in units of the proportional term
    yaw_gain: float = 3.0
    speed_gain_1ps: float = 1.0
    speed_integral_1ps2: float = 0.5
    speed_integral_max_n: float = 5000.0
    rear_slip_start: float = 0.8
    rear_slip_end: float = 1.1
    countersteer_gain: float = 2.0


def _circle_run(td, radius, v0, v_end, ramp, params, gains, n_steps, dt_ctrl, n_sub):
    """Closed-loop run on a circle; returns per-control-step records (arrays)."""
    ch, pt, ae = params.chassis, params.powertrain, params.aero
    a, b = ch.cog_to_front_m, ch.cog_to_rear_m
    wheelbase = a + b
    peak = _lateral_peak_rad(params)
    st = dynamics.initial_state(v0, params)
    st = dataclasses.replace(
        st, yaw_rate_radps=v0 / radius, steer_rad=jnp.arctan(wheelbase / radius)
    )
    zero = jnp.zeros_like(v0)

    def body(carry, k):
        st, int_n, int_v = carry
        t = k * dt_ctrl
        v_tgt = jnp.minimum(v0 + ramp * t, v_end)
        v = jnp.maximum(st.vx_mps, 1.0)
        n, xi, r, vy = st.n_m, st.heading_error_rad, st.yaw_rate_radps, st.vy_mps
        ld = jnp.clip(gains.pursuit_time_s * v, gains.pursuit_min_m, gains.pursuit_max_m)
        kappa_cmd = (
            1.0 / radius
            - 2.0 * (n + ld * jnp.sin(xi)) / (ld * ld)
            - 2.0 * gains.offset_integral_1ps * int_n / (ld * ld)
        )
        kappa_yaw = kappa_cmd + gains.yaw_gain * (kappa_cmd - r / v)
        alpha_r = jnp.arctan((b * r - vy) / v)
        excess = jnp.maximum(jnp.abs(alpha_r) - gains.rear_slip_start * peak, 0.0)
        steer = (
            jnp.arctan(wheelbase * kappa_yaw) - gains.countersteer_gain * jnp.sign(alpha_r) * excess
        )

        drag = 0.5 * ae.air_density_kgpm3 * ae.drag_area_m2 * v * v
        full = ptm.drive_torque_nm(st.omega_rear_radps, st.gear, 1.0, 0.0, pt) / pt.wheel_radius_m
        accel = ramp * (v_tgt < v_end) + gains.speed_gain_1ps * (v_tgt - st.vx_mps)
        force = ch.mass_kg * accel + drag + int_v
        throttle = jnp.clip(force / jnp.maximum(full, 1.0), 0.0, 1.0)
        guard = jnp.clip(
            1.0
            - (jnp.abs(alpha_r) - gains.rear_slip_start * peak)
            / ((gains.rear_slip_end - gains.rear_slip_start) * peak),
            0.0,
            1.0,
        )
        throttle = throttle * guard

        st2 = dynamics.advance(st, steer, throttle, 0.0, params, td, dt_ctrl / n_sub, n_sub)
        int_n2 = int_n + n * dt_ctrl
        int_v2 = int_v + ch.mass_kg * gains.speed_integral_1ps2 * (v_tgt - st.vx_mps) * dt_ctrl
        int_v2 = jnp.clip(int_v2, -gains.speed_integral_max_n, gains.speed_integral_max_n)
        vx2 = jnp.maximum(st2.vx_mps, 1.0)
        alpha_r2 = jnp.arctan((b * st2.yaw_rate_radps - st2.vy_mps) / vx2)
        alpha_f2 = st2.steer_rad - jnp.arctan((st2.vy_mps + a * st2.yaw_rate_radps) / vx2)
        rec = dict(
            time_s=t + dt_ctrl,
            target_mps=v_tgt,
            speed_mps=jnp.hypot(st2.vx_mps, st2.vy_mps),
            n_m=st2.n_m,
            heading_error_rad=st2.heading_error_rad,
            alpha_rear_rad=alpha_r2,
            alpha_front_rad=alpha_f2,
            body_slip_rad=jnp.arctan2(st2.vy_mps, st2.vx_mps),
            steer_rad=st2.steer_rad,
            throttle=throttle,
            gear=st2.gear + 1,
            yaw_rate_radps=st2.yaw_rate_radps,
        )
        return (st2, int_n2, int_v2), rec

    _, recs = jax.lax.scan(body, (st, zero, zero), jnp.arange(n_steps))
    return recs


def _circle_run_batch_impl(td, radius, v0, v_end, ramp, params, gains, n_steps, dt_ctrl, n_sub):
    """:func:`_circle_run` vmapped over (track, radius, start and end speeds)."""
    run = lambda td_, r_, a_, b_: _circle_run(
        td_, r_, a_, b_, ramp, params, gains, n_steps, dt_ctrl, n_sub
    )
    return jax.vmap(run)(td, radius, v0, v_end)


_circle_run_batch = jax.jit(_circle_run_batch_impl, static_argnums=(6, 7, 8, 9))


def _lateral_peak_rad(params):
    """Peak slip angle [rad] of the lateral curve; closed form with E = 0 (the package's
    defaults), otherwise the Newton solve of ``x - E (x - atan x) = tan(pi / 2C)``."""
    ty = params.tyre
    target = jnp.tan(jnp.pi / (2.0 * ty.c_lat))
    x = target
    for _ in range(20):
        x = x - (x - ty.e_lat * (x - jnp.arctan(x)) - target) / (
            1.0 - ty.e_lat * x * x / (1.0 + x * x)
        )
    return x / ty.b_lat


def _limit_from_run(rec, radius, peak_rad, *, n_tol_m, tracking_tol_mps, settle_s, window_s):
    """The measured limit of one run: see :func:`constant_radius_limit`."""
    t = rec["time_s"]
    dt = float(t[1] - t[0])
    n = rec["n_m"]
    # Speed on the path scaled to radius R: same lateral acceleration as v^2 / (R - n).
    v_r = rec["speed_mps"] * np.sqrt(radius / np.maximum(radius - n, 1.0))
    # The speed lag, averaged over 1 s so that a 50 ms torque interrupt does not count.
    k_lag = max(int(round(1.0 / dt)), 1)
    lag = np.convolve(rec["target_mps"] - rec["speed_mps"], np.ones(k_lag) / k_lag)[: t.size]
    checks = {
        "offset": np.abs(n) > n_tol_m,
        "rear_sliding": np.abs(rec["alpha_rear_rad"]) > peak_rad,
        "speed_lost": lag > tracking_tol_mps,
        "heading": np.abs(rec["heading_error_rad"]) > 0.3,
    }
    settle = t <= settle_s
    first = {
        k: (int(np.flatnonzero(v & ~settle)[0]) if np.any(v & ~settle) else t.size)
        for k, v in checks.items()
    }
    i_fail = min(first.values())
    reason = min(first, key=first.get) if i_fail < t.size else "none (end of run)"
    k = max(int(round(window_s / dt)), 1)
    ma = np.convolve(v_r, np.ones(k) / k, mode="valid")  # ma[i] = mean of v_r[i:i + k]
    last = i_fail - k + 1  # windows ending before the first failure
    start = int(np.searchsorted(t, settle_s))
    if last <= start:
        raise RuntimeError(
            f"constant radius R={radius} m: the run failed while settling "
            f"({reason} at t={float(t[min(i_fail, t.size - 1)]):.1f} s)"
        )
    i = start + int(np.argmax(ma[start:last]))
    mid = i + k // 2
    return dict(
        measured_mps=float(ma[i]),
        measured_time_s=float(t[mid]),
        fail_time_s=float(t[min(i_fail, t.size - 1)]),
        fail_reason=reason,
        max_instant_mps=float(np.max(v_r[start:i_fail])),
        body_slip_deg=float(np.degrees(np.mean(rec["body_slip_rad"][i : i + k]))),
        steer_deg=float(np.degrees(np.mean(rec["steer_rad"][i : i + k]))),
        alpha_rear_deg=float(np.degrees(np.mean(rec["alpha_rear_rad"][i : i + k]))),
        alpha_front_deg=float(np.degrees(np.mean(rec["alpha_front_rad"][i : i + k]))),
        offset_m=float(np.mean(n[i : i + k])),
        gear=int(rec["gear"][mid]),
        max_abs_offset_m=float(np.max(np.abs(n[start:i_fail]))),
    )


def constant_radius_limits(
    radii_m,
    params=None,
    *,
    ramp_mps2=0.1,
    start_fraction=0.85,
    end_fraction=1.05,
    n_tol_m=0.5,
    tracking_tol_mps=0.15,
    window_s=2.0,
    settle_s=12.0,
    control_hz=50.0,
    physics_hz=200.0,
    gains: CircleDriverGains | None = None,
):
    """The constant-radius test (docs/physics.md#6-a-constant-radius-cornering-check), for several
    radii at once (one compile).

    For each radius R: a closed circle of half width 6 m; the car starts on it at
    ``start_fraction`` x the lowest prediction (axle balance with drag) in its cornering trim
    (yaw rate v/R, kinematic steer), and the driver of :class:`CircleDriverGains` raises the
    target speed by ``ramp_mps2`` per second up to ``end_fraction`` x that prediction.

    The car holds the radius while ``|n| <= n_tol_m``, the rear slip angle stays below the
    tyre's peak (not sliding), the heading error stays below 0.3 rad and the speed, averaged
    over 1 s (so that a 50 ms torque interrupt does not count), keeps within
    ``tracking_tol_mps`` of the target: once it cannot, the car is at its limit, and what
    follows is a limit cycle of slides and recoveries, not a steady state. The measured limit
    is the highest ``window_s`` moving average, before the first violation after ``settle_s``
    (the start, in a trim without body slip, settles in ~10 s), of the speed scaled to radius
    R (``v sqrt(R / (R - n))``, the same lateral acceleration). The ramp keeps the run
    quasi-static: the measurement moves by ~0.1 % between ramps of 0.05 and 0.2 m/s^2 and
    lies within 0.2 % of the steady-state trim of :func:`cornering_predictions`.

    Returns one dict per radius: the predictions of :func:`cornering_predictions`, the
    measured limit and where the run failed, and the trim seen at the limit (body slip,
    steer and slip angles in degrees, lateral offset, gear).
    """
    params = _default(params)
    gains = gains or CircleDriverGains()
    radii = [float(r) for r in np.atleast_1d(radii_m)]
    preds = [cornering_predictions(r, params) for r in radii]
    v_ref = [min(p["axle_drag_mps"], p["trimmed_bicycle_mps"]) for p in preds]
    v0 = [start_fraction * v for v in v_ref]
    v1 = [end_fraction * v for v in v_ref]
    duration = max((b - a) / ramp_mps2 for a, b in zip(v0, v1)) + 10.0
    dt_ctrl = 1.0 / control_hz
    n_sub = max(1, int(math.ceil(physics_hz / control_hz - 1e-9)))
    n_steps = int(math.ceil(duration / dt_ctrl))
    tds = [TrackData.from_track(circle_track(r)) for r in radii]
    td = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *tds)
    arr = lambda xs: jnp.asarray(xs, jnp.asarray(0.0).dtype)
    recs = _circle_run_batch(
        td, arr(radii), arr(v0), arr(v1), float(ramp_mps2), params, gains, n_steps, dt_ctrl, n_sub
    )
    recs = {k: np.asarray(v) for k, v in jax.device_get(recs).items()}
    peak = float(_lateral_peak_rad(params))
    out = []
    for i, (r, p) in enumerate(zip(radii, preds)):
        rec = {k: v[i] for k, v in recs.items()}
        res = _limit_from_run(
            rec,
            r,
            peak,
            n_tol_m=n_tol_m,
            tracking_tol_mps=tracking_tol_mps,
            settle_s=settle_s,
            window_s=window_s,
        )
        res.update(p)
        res.update(
            start_mps=v0[i], ramp_mps2=float(ramp_mps2), rear_peak_slip_deg=math.degrees(peak)
        )
        out.append(res)
    return out


def constant_radius_limit(radius_m, params=None, **kwargs):
    """The constant-radius test for one radius; see :func:`constant_radius_limits` for the method
    and the keyword arguments. Expected (docs/physics.md#6-a-constant-radius-cornering-check) at
    R = 100 m: axle balance 52.8 m/s, point mass 54.5, with drag 52.4, a trimmed bicycle (no
    body-x load transfer) ~51.5."""
    return constant_radius_limits([radius_m], params, **kwargs)[0]


# ----------------------------------------------------------------------------------------------
# Straight line
# ----------------------------------------------------------------------------------------------


def straight_track(length_m=6000.0, start_speed_mps=0.0) -> Track:
    """An open straight of ``length_m`` [m], half width 6 m, starting at ``start_speed_mps``."""
    return Track.from_curvature(
        [0.0, length_m], [0.0, 0.0], 6.0, False, name="straight", start_speed_mps=start_speed_mps
    )


def power_drag_balance(params=None):
    """Top speed (docs/physics.md#3-one-powertrain) re-derived in NumPy/SciPy: per gear, the speed
    [m/s] where the full-throttle force ``T(rpm) ratio eta / r_w`` meets drag
    ``rho C_D A V^2 / 2``, with the rpm of the road speed (no slip), the map by
    ``PchipInterpolator`` (clipped) and a hard cut at the rev limit (then that gear's top is the
    speed at the rev limit). The best gear is the fastest.
    Also the speed at which the shift schedule would leave each gear (upshift rpm).
    """
    params = _default(params)
    pt = params.powertrain
    torque = _np_engine(params)
    c = _car(params)
    rw, eta = _f(pt.wheel_radius_m), _f(pt.efficiency)
    limit = _f(pt.rev_limit_rpm)
    per_gear = []
    for ratio in np.asarray(pt.gear_ratios, float):
        rpm_of = lambda v: v / rw * ratio * 60.0 / (2.0 * math.pi)
        v_limit = limit / (ratio * 60.0 / (2.0 * math.pi)) * rw
        excess = lambda v: torque(rpm_of(v)) * ratio * eta / rw - 0.5 * c["rho"] * c["cda"] * v * v
        per_gear.append(brentq(excess, 1.0, v_limit) if excess(v_limit) < 0 else v_limit)
    best = int(np.argmax(per_gear))
    up = _f(pt.upshift_rpm)
    upshift = [up / (r * 60.0 / (2.0 * math.pi)) * rw for r in np.asarray(pt.gear_ratios, float)]
    return dict(
        balance_mps=float(per_gear[best]),
        balance_gear=best + 1,
        per_gear_mps=[float(v) for v in per_gear],
        upshift_speed_mps=upshift,
    )


def _straight_run(params, td, v0, throttle_fn, n_steps, dt_ctrl, n_sub):
    st = dynamics.initial_state(v0, params)

    def body(st, k):
        out = dynamics.outputs(st, 0.0, 0.0, params, td)
        thr = throttle_fn(out["slip_ratio_rear"], params)
        st2 = dynamics.advance(st, 0.0, thr, 0.0, params, td, dt_ctrl / n_sub, n_sub)
        o2 = dynamics.outputs(st2, thr, 0.0, params, td)
        return st2, dict(
            time_s=(k + 1) * dt_ctrl,
            speed_mps=o2["speed_mps"],
            gear=st2.gear + 1,
            engine_rpm=o2["engine_rpm"],
            slip_ratio_rear=o2["slip_ratio_rear"],
            throttle=thr,
            ax_mps2=o2["ax_mps2"],
            s_m=st2.s_m,
        )

    _, recs = jax.lax.scan(body, st, jnp.arange(n_steps))
    return recs


_straight_run_jit = jax.jit(_straight_run, static_argnums=(3, 4, 5, 6))


def _full_throttle(slip, params):
    return jnp.ones_like(slip)


def _traction_control(slip, params):
    """Throttle faded from 1 to 0 as the rear slip ratio goes from 0.9 to 1.3 x its peak."""
    ty = params.tyre
    target = jnp.tan(jnp.pi / (2.0 * ty.c_long)) / ty.b_long  # E = 0 peak; checked by tyre_peaks
    return jnp.clip((1.3 * target - slip) / (0.4 * target), 0.0, 1.0)


def top_speed_run(
    params=None, *, start_speed_mps=60.0, duration_s=60.0, control_hz=50.0, physics_hz=200.0
):
    """Top speed (docs/physics.md#3-one-powertrain): full throttle on a 6 km straight from
    ``start_speed_mps`` until the speed settles; compared with :func:`power_drag_balance`
    (independent) and :func:`f1_env.reference.qss.top_speed_mps` (the package's reference).

    Returns the top speed [m/s], the gear at top speed (1-based), how much the speed still
    changed over the last 5 s, and the predictions.
    """
    params = _default(params)
    td = TrackData.from_track(straight_track(6000.0, start_speed_mps))
    dt = 1.0 / control_hz
    n_sub = max(1, int(math.ceil(physics_hz / control_hz - 1e-9)))
    rec = jax.device_get(
        _straight_run_jit(
            params,
            td,
            float(start_speed_mps),
            _full_throttle,
            int(duration_s * control_hz),
            dt,
            n_sub,
        )
    )
    v = np.asarray(rec["speed_mps"], float)
    i = int(np.argmax(v))
    last5 = int(5.0 * control_hz)
    bal = power_drag_balance(params)
    return dict(
        top_speed_mps=float(v[i]),
        final_speed_mps=float(v[-1]),
        gear_at_top=int(rec["gear"][i]),
        engine_rpm_at_top=float(rec["engine_rpm"][i]),
        slip_ratio_at_top=float(rec["slip_ratio_rear"][i]),
        change_last_5s_mps=float(v[-1] - v[-1 - last5]),
        distance_m=float(rec["s_m"][-1]),
        qss_top_speed_mps=_f(qss.top_speed_mps(params)),
        **bal,
    )


def _crossing_time(t, v, target):
    i = int(np.argmax(v >= target))
    if v[i] < target:
        return math.nan
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (target - v[i - 1]) * (t[i] - t[i - 1]) / (v[i] - v[i - 1]))


def standing_start(params=None, *, duration_s=8.0, control_hz=1000.0, physics_hz=1000.0):
    """Times [s] from rest to 100 and 200 km/h on a straight.

    * ``traction``: throttle modulated by a slip-ratio controller on the rear slip (faded
      from 1 to 0 between 0.9 and 1.3 x the tyre's peak slip ratio), run at ``control_hz``
      because the wheel-spin mode is fast at low speed (launch control).
    * ``full_throttle``: pedal flat from rest (wheelspin, engine on the limiter).

    Also the largest engine speed seen [rpm] and the gears used.
    """
    params = _default(params)
    td = TrackData.from_track(straight_track(1000.0, 0.0))
    dt = 1.0 / control_hz
    n_sub = max(1, int(math.ceil(physics_hz / control_hz - 1e-9)))
    n = int(duration_s * control_hz)
    out = {}
    for name, fn in (("traction", _traction_control), ("full_throttle", _full_throttle)):
        rec = jax.device_get(_straight_run_jit(params, td, 0.0, fn, n, dt, n_sub))
        t = np.asarray(rec["time_s"], float)
        v = np.asarray(rec["speed_mps"], float)
        out[name] = dict(
            t_100_s=_crossing_time(t, v, 100.0 * KMH),
            t_200_s=_crossing_time(t, v, 200.0 * KMH),
            max_engine_rpm=float(np.max(rec["engine_rpm"])),
            max_slip_ratio=float(np.max(rec["slip_ratio_rear"])),
            gears_used=sorted(int(g) for g in np.unique(rec["gear"])),
            speed_at_end_mps=float(v[-1]),
        )
    return out


# ----------------------------------------------------------------------------------------------
# Laps
# ----------------------------------------------------------------------------------------------


def qss_lap_times(track_name, params=None):
    """docs/physics.md#7-a-reference-the-car-can-drive: QSS lap time [s] of the axle model and of
    the seed's point mass."""
    params = _default(params)
    track = tracks.get(track_name)
    axle = qss.speed_profile(track, params)
    point = qss.speed_profile(track, params, model="point_mass")
    ta, tp = _f(axle.lap_time_s), _f(point.lap_time_s)
    return dict(
        track=track_name,
        axle_s=ta,
        point_mass_s=tp,
        difference_s=ta - tp,
        max_over_limit_mps=_f(jnp.max(axle.speed_mps - axle.limit_mps)),
    )


def qss_driver_lap(track_name, params=None, *, physics_hz=200.0, control_hz=50.0):
    """The QSS driver (:class:`f1_env.envs.qss_driver.QSSDriver`) on a built-in track: lap time [s],
    the QSS reference, the gap, whether it finished, and the gears it used."""
    from f1_env.envs.qss_driver import QSSDriver

    params = _default(params)
    track = tracks.get(track_name)
    traj = simulate.simulate_lap(
        track, QSSDriver(track, params), params, control_hz=control_hz, physics_hz=physics_hz
    )
    lap = traj.lap_time_s
    return dict(
        track=track_name,
        physics_hz=float(physics_hz),
        completed=bool(traj.completed),
        reason=traj.reason,
        lap_time_s=None if lap is None else float(lap),
        qss_lap_time_s=float(traj.qss_lap_time_s),
        gap=None if lap is None else float(lap / traj.qss_lap_time_s - 1.0),
        gears_used=sorted(int(g) for g in np.unique(traj.gear)),
        max_speed_mps=float(np.max(traj.speed_mps)),
        dtype=str(jnp.asarray(0.0).dtype),
    )


def convergence(track_name, physics_hz=(200.0, 400.0), params=None):
    """Integrator convergence: QSS-driver lap times [s] at two physics rates (same 50 Hz
    control) and their relative difference (``laps``: the two :func:`qss_driver_lap` dicts)."""
    laps = [qss_driver_lap(track_name, params, physics_hz=hz) for hz in physics_hz]
    t0, t1 = laps[0]["lap_time_s"], laps[1]["lap_time_s"]
    rel = None if t0 is None or t1 is None else abs(t1 - t0) / t0
    return dict(
        track=track_name,
        physics_hz=[float(h) for h in physics_hz],
        lap_times_s=[t0, t1],
        relative_difference=rel,
        laps=laps,
    )


_FLOAT64_CHILD = """
import json, sys
sys.path.insert(0, sys.argv[3])
import jax
jax.config.update("jax_enable_x64", True)
import validation
names = json.loads(sys.argv[1])
hz = float(sys.argv[2])
print(json.dumps([validation.qss_driver_lap(n, physics_hz=hz) for n in names]))
"""


def float64_laps_command(track_names, physics_hz=200.0):
    """The command that runs :func:`qss_driver_lap` in float64 in a fresh interpreter (x64
    cannot be switched on safely in a process that has already traced float32 code)."""
    repo_root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    return [
        sys.executable,
        "-c",
        _FLOAT64_CHILD,
        json.dumps(list(track_names)),
        str(float(physics_hz)),
        repo_root,
    ]


def parse_float64_laps(stdout):
    """The result of :func:`float64_laps_command`: one :func:`qss_driver_lap` dict per track."""
    return json.loads(stdout.strip().splitlines()[-1])


def float64_laps(track_names, physics_hz=200.0, timeout_s=600.0):
    """QSS-driver laps in float64 (a subprocess); compare with :func:`qss_driver_lap` here."""
    env = dict(os.environ, JAX_ENABLE_X64="1")
    proc = subprocess.run(
        float64_laps_command(track_names, physics_hz),
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout_s,
        check=True,
    )
    return parse_float64_laps(proc.stdout)


def friction_use_along_lap(track_name, params=None, *, physics_hz=200.0, control_hz=50.0):
    """Eq. (6) along a QSS-driver lap: per control step, each axle's ``hypot(Fx, Fy)`` against
    ``mu Fz`` from :func:`f1_env.physics.dynamics.outputs` (the forces at the start of the step,
    with the pedals the driver applies in it).

    Returns arrays (one value per step driven) of the front and rear utilisation
    ``hypot(Fx, Fy) / (mu Fz)``, their maxima, the number of steps and whether the lap was
    completed.
    """
    from f1_env.envs import core
    from f1_env.envs.qss_driver import QSSDriver

    params = _default(params)
    track = tracks.get(track_name)
    driver = QSSDriver(track, params)
    env = core.make_params(
        track, params, control_hz=control_hz, physics_hz=physics_hz, profile=driver.profile
    )
    max_steps = rollout.max_steps(env)
    policy = rollout.parameterless(driver.jax_policy)

    @jax.jit
    def run(env):
        start, final, recs = rollout.run(policy, None, jax.random.PRNGKey(0), env, max_steps)
        # Forces at the start of each step, with the pedals applied in it.
        before = jax.tree_util.tree_map(
            lambda x0, xs: jnp.concatenate([x0[None], xs[:-1]]),
            start.vehicle,
            recs["state"].vehicle,
        )

        def forces(vehicle, action):
            _, throttle, brake = core.action_to_controls(action, env)
            out = dynamics.outputs(vehicle, throttle, brake, env.vehicle, env.track)
            return {
                k: out[k]
                for k in (
                    "fx_front_n",
                    "fy_front_n",
                    "fz_front_n",
                    "fx_rear_n",
                    "fy_rear_n",
                    "fz_rear_n",
                )
            }

        out = jax.vmap(forces)(before, recs["action"])
        return final.reason, dict(out, valid=recs["valid"])

    reason, recs = jax.device_get(run(env))
    valid = np.asarray(recs["valid"])
    mu = _f(params.tyre.mu)
    use = {}
    for axle in ("front", "rear"):
        fx, fy, fz = (np.asarray(recs[f"{c}_{axle}_n"], float)[valid] for c in ("fx", "fy", "fz"))
        use[axle] = np.hypot(fx, fy) / (mu * fz)
    return dict(
        track=track_name,
        steps=int(valid.sum()),
        completed=core.REASONS[int(reason)] == "lap_completed",
        front_use=use["front"],
        rear_use=use["rear"],
        max_front_use=float(use["front"].max()),
        max_rear_use=float(use["rear"].max()),
    )
