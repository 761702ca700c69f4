"""The constant-radius test (docs/physics.md#6-a-constant-radius-cornering-check).

:func:`cornering_predictions` gives the independent predictions of the steady cornering limit
(axle balance, point mass, axle balance with drag, a trimmed bicycle) and the QSS reference's;
:func:`constant_radius_limits` and :func:`constant_radius_limit` measure the limit with the
closed-loop driver of :class:`CircleDriverGains` on :func:`circle_track`.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import brentq

from f1_env.physics import dynamics
from f1_env.physics import powertrain as ptm
from f1_env.reference import qss
from f1_env.track.data import TrackData
from f1_env.track.geometry import Track
from validation.common import _default, _f
from validation.numpy_model import _car, _np_peak, _np_slip_for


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
