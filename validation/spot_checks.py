"""The notebook's single-point checks (docs/physics.md#checks) and the tyre peaks
(docs/physics.md#2-tyre-coefficients).

* :func:`coast_down` -- drag deceleration at 50 m/s.
* :func:`powertrain_point` -- 120 rad/s wheel speed in 3rd, full throttle.
* :func:`peak_power` -- peak of the engine map's power curve.
* :func:`kinematic_steer_deg` -- the kinematic steer angle ``atan(L / R)``.
* :func:`tyre_peaks` -- peak positions of eq. (5), found on a grid.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.physics import dynamics
from f1_env.physics import powertrain as ptm
from f1_env.physics.tyre import magic_formula
from f1_env.track.data import TrackData
from f1_env.track.geometry import Track
from validation.common import _default, _f
from validation.numpy_model import _car, _np_engine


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
