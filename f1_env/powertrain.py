"""Engine map, gearbox and brakes.

* Engine torque: PCHIP through the map breakpoints (Fritsch-Carlson slopes with the same end
  conditions as ``scipy.interpolate.PchipInterpolator``), clipped outside the map.
* Gearbox: 7-speed state machine with hysteresis (up at ``upshift_rpm``, down at
  ``downshift_rpm``), a torque interrupt of ``shift_time_s`` per shift, and a rev limiter.
* Brakes: total torque split by the bias to both axles (SEED_NOTES 4).
"""

from __future__ import annotations

import jax.numpy as jnp

RPM_PER_RADPS = 60.0 / (2.0 * jnp.pi)


def _pchip_slopes(x, y):
    """Node slopes of the monotone cubic (Fritsch & Carlson 1980; SciPy's end conditions)."""
    h = jnp.diff(x)
    m = jnp.diff(y) / h
    w1 = 2.0 * h[1:] + h[:-1]
    w2 = h[1:] + 2.0 * h[:-1]
    m0, m1 = m[:-1], m[1:]
    same_sign = (jnp.sign(m0) * jnp.sign(m1)) > 0
    safe0 = jnp.where(same_sign, m0, 1.0)
    safe1 = jnp.where(same_sign, m1, 1.0)
    interior = jnp.where(same_sign, (w1 + w2) / (w1 / safe0 + w2 / safe1), 0.0)

    def edge(h0, h1, m0_, m1_):
        d = ((2.0 * h0 + h1) * m0_ - h0 * m1_) / (h0 + h1)
        d = jnp.where(jnp.sign(d) != jnp.sign(m0_), 0.0, d)
        flip = (jnp.sign(m0_) != jnp.sign(m1_)) & (jnp.abs(d) > jnp.abs(3.0 * m0_))
        return jnp.where(flip, 3.0 * m0_, d)

    d_first = edge(h[0], h[1], m[0], m[1])
    d_last = edge(h[-1], h[-2], m[-1], m[-2])
    return jnp.concatenate([d_first[None], interior, d_last[None]])


def pchip(xq, x, y):
    """Monotone piecewise-cubic Hermite interpolation of (x, y) at ``xq``, clipped to the ends."""
    x, y = jnp.asarray(x), jnp.asarray(y)
    d = _pchip_slopes(x, y)
    xq = jnp.clip(xq, x[0], x[-1])
    i = jnp.clip(jnp.sum(xq[..., None] >= x, axis=-1) - 1, 0, x.shape[0] - 2)
    h = x[i + 1] - x[i]
    t = (xq - x[i]) / h
    t2, t3 = t * t, t * t * t
    return ((2 * t3 - 3 * t2 + 1) * y[i] + (t3 - 2 * t2 + t) * h * d[i]
            + (-2 * t3 + 3 * t2) * y[i + 1] + (t3 - t2) * h * d[i + 1])


def engine_rpm(omega_wheel_radps, gear, pt):
    """Engine speed [rpm] from the rear-wheel speed in ``gear`` (0-based), no clutch slip."""
    return jnp.abs(omega_wheel_radps) * jnp.asarray(pt.gear_ratios)[gear] * RPM_PER_RADPS


def engine_torque_nm(rpm, throttle, pt):
    """Engine torque [N m] at ``rpm`` and ``throttle`` in [0, 1].

    Below idle the clutch slips (the engine runs at ``idle_rpm``); above the rev limit the
    torque ramps to zero over ``rev_limit_band_rpm``.
    """
    full = pchip(jnp.maximum(rpm, pt.idle_rpm), pt.engine_rpm, pt.engine_torque_nm)
    limiter = jnp.clip((pt.rev_limit_rpm + pt.rev_limit_band_rpm - rpm) / pt.rev_limit_band_rpm,
                       0.0, 1.0)
    return full * throttle * limiter


def drive_torque_nm(omega_wheel_radps, gear, throttle, in_shift, pt):
    """Drive torque at the rear axle [N m]: engine torque x ratio x efficiency, zero in a shift."""
    rpm = engine_rpm(omega_wheel_radps, gear, pt)
    return engine_torque_nm(rpm, throttle, pt) * jnp.asarray(pt.gear_ratios)[gear] * pt.efficiency * (
        1.0 - in_shift)


def gearbox_update(gear, shift_timer_s, road_speed_mps, dt_s, pt):
    """One tick of the gearbox state machine; returns (gear, shift_timer_s).

    Shift points are read at the engine speed the road speed implies (no wheel slip), so that
    wheelspin runs the engine into the limiter instead of shifting up. A shift may start only
    when no shift is in progress; it starts the torque interrupt.
    """
    n = pt.gear_ratios.shape[-1]
    rpm = engine_rpm(road_speed_mps / pt.wheel_radius_m, gear, pt)
    timer = jnp.maximum(shift_timer_s - dt_s, 0.0)
    free = timer <= 0.0
    up = free & (rpm >= pt.upshift_rpm) & (gear < n - 1)
    down = free & (rpm <= pt.downshift_rpm) & (gear > 0)
    new_gear = gear + up.astype(gear.dtype) - down.astype(gear.dtype)
    timer = jnp.where(up | down, pt.shift_time_s, timer)
    return new_gear, timer


def max_brake_torque_nm(br):
    """Total brake torque at full pedal [N m]: the largest at which neither axle is over peak."""
    front = br.peak_torque_front_nm / jnp.maximum(br.bias_front, 1e-9)
    rear = br.peak_torque_rear_nm / jnp.maximum(1.0 - br.bias_front, 1e-9)
    return jnp.minimum(front, rear)


def brake_torques_nm(pedal, br):
    """Brake torques (front, rear) [N m] for a pedal in [0, 1], split by the bias."""
    total = pedal * max_brake_torque_nm(br)
    return br.bias_front * total, (1.0 - br.bias_front) * total


def wheel_force_curve_n(speed_mps, gear, pt):
    """Full-throttle tractive force at the road [N] in ``gear`` at ``speed_mps`` (no slip)."""
    omega = speed_mps / pt.wheel_radius_m
    return drive_torque_nm(omega, gear, 1.0, 0.0, pt) / pt.wheel_radius_m
