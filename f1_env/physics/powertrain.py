"""Engine map, gearbox and brakes (docs/physics.md#engine, #gearbox, #brakes).

* Engine torque: PCHIP through the map breakpoints (Fritsch-Carlson slopes with the same end
  conditions as ``scipy.interpolate.PchipInterpolator``), clipped outside the map.
* Gearbox: 7-speed state machine with hysteresis (up at ``upshift_rpm``, down at
  ``downshift_rpm``), a torque cut per shift that loses what a ``shift_time_s`` interrupt does
  (ramped over ``shift_ramp_s`` at both ends), across which the engine's inertia is handed
  from the old gear to the new one, and a rev limiter. Shifts are timed within the substep
  (:func:`gearbox_update`, :func:`shift_state`), so the lap time is a continuous function of
  the car's parameters, not a staircase on the physics step.
* Brakes: total torque split by the bias to both axles (docs/physics.md#brakes).
"""

from __future__ import annotations

import jax.numpy as jnp

RPM_PER_RADPS = 60.0 / (2.0 * jnp.pi)
SHIFT_REACTION_S = 0.005  # from the shift point to the start of the torque cut (>= 1 substep)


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
    return (
        (2 * t3 - 3 * t2 + 1) * y[i]
        + (t3 - 2 * t2 + t) * h * d[i]
        + (-2 * t3 + 3 * t2) * y[i + 1]
        + (t3 - t2) * h * d[i + 1]
    )


def engine_rpm(omega_wheel_radps, gear, pt):
    """Engine speed [rpm] from the rear-wheel speed in ``gear`` (0-based), no clutch slip."""
    return jnp.abs(omega_wheel_radps) * jnp.asarray(pt.gear_ratios)[gear] * RPM_PER_RADPS


def engine_torque_nm(rpm, throttle, pt):
    """Engine torque [N m] at ``rpm`` and ``throttle`` in [0, 1].

    Below idle the clutch slips (the engine runs at ``idle_rpm``); above the rev limit the
    torque ramps to zero over ``rev_limit_band_rpm``.
    """
    full = pchip(jnp.maximum(rpm, pt.idle_rpm), pt.engine_rpm, pt.engine_torque_nm)
    limiter = jnp.clip(
        (pt.rev_limit_rpm + pt.rev_limit_band_rpm - rpm) / pt.rev_limit_band_rpm, 0.0, 1.0
    )
    return full * throttle * limiter


def mguk_torque_nm(rpm, deploy, pt):
    """MGU-K torque at the crankshaft [N m]: ``deploy`` in [0, 1] of ``mguk_power_w`` at the
    engine speed (held at ``idle_rpm`` and below, where the clutch slips), cut by the rev
    limiter like the engine's."""
    omega = jnp.maximum(rpm, pt.idle_rpm) / RPM_PER_RADPS
    limiter = jnp.clip(
        (pt.rev_limit_rpm + pt.rev_limit_band_rpm - rpm) / pt.rev_limit_band_rpm, 0.0, 1.0
    )
    return deploy * pt.mguk_power_w / omega * limiter


def drive_torque_nm(omega_wheel_radps, gear, throttle, in_shift, pt, deploy=None):
    """Drive torque at the rear axle [N m]: (engine + MGU-K torque) x ratio x efficiency, zero
    in a shift. The MGU-K deploys ``deploy`` in [0, 1] of its power (default: the throttle)."""
    rpm = engine_rpm(omega_wheel_radps, gear, pt)
    crank = engine_torque_nm(rpm, throttle, pt) + mguk_torque_nm(
        rpm, throttle if deploy is None else deploy, pt
    )
    return crank * jnp.asarray(pt.gear_ratios)[gear] * pt.efficiency * (1.0 - in_shift)


def gearbox_update(gear, from_gear, shift_timer_s, speed_start_mps, speed_end_mps, dt_s, pt):
    """One substep of the gearbox state machine; returns ``(gear, from_gear, shift_timer_s)``.

    A shift point is crossed when the engine speed implied by the road speed (no wheel slip,
    so that wheelspin runs the engine into the limiter instead of shifting up) passes
    ``upshift_rpm`` / ``downshift_rpm`` during the substep; the crossing time is interpolated
    linearly between the substep's start and end speeds. The new gear is selected at once
    (``gear``; ``from_gear`` keeps the old one) and the torque cut (:func:`torque_cut`)
    starts ``SHIFT_REACTION_S`` after the crossing, or one substep if that is longer (the cut
    cannot start before the substep that saw the crossing has ended). ``shift_timer_s`` is
    the time from the end of this substep to the end of the cut. A shift may start only when
    none is in progress. :func:`shift_state` says what a substep sees of a shift.

    Timed this way, each shift moves continuously with the car's parameters (a shift that falls
    one substep later starts its cut a little later, not a whole substep later), so the lap time
    is a continuous, piecewise-smooth function of them.
    """
    n = pt.gear_ratios.shape[-1]
    ratio = jnp.asarray(pt.gear_ratios)[gear] * RPM_PER_RADPS / pt.wheel_radius_m
    rpm0, rpm1 = speed_start_mps * ratio, speed_end_mps * ratio
    timer = jnp.maximum(shift_timer_s - dt_s, 0.0)
    free = timer <= 0.0
    up = free & (rpm1 >= pt.upshift_rpm) & (gear < n - 1)
    down = free & (rpm1 <= pt.downshift_rpm) & (gear > 0)
    # Fraction of the substep after the crossing (1: crossed at its start or before).
    rise, fall = jnp.maximum(rpm1 - rpm0, 1e-9), jnp.maximum(rpm0 - rpm1, 1e-9)
    after = jnp.where(
        up,
        jnp.clip((rpm1 - pt.upshift_rpm) / rise, 0.0, 1.0),
        jnp.clip((pt.downshift_rpm - rpm1) / fall, 0.0, 1.0),
    )
    from_gear = jnp.where(free, gear, from_gear)
    gear = gear + up.astype(gear.dtype) - down.astype(gear.dtype)
    reaction = jnp.maximum(SHIFT_REACTION_S, dt_s)
    timer = jnp.where(up | down, _cut_span_s(pt) + reaction - after * dt_s, timer)
    return gear, from_gear, timer


def _cut_span_s(pt):
    return pt.shift_time_s + pt.shift_ramp_s


def drive_gear(gear, from_gear, shift_timer_s, pt):
    """The gear the engine drives through: a shift's ``from_gear`` until its cut is at full
    depth (``shift_time_s`` before the cut ends), then ``gear``."""
    return jnp.where(shift_timer_s - pt.shift_time_s > 0.0, from_gear, gear)


def shift_state(gear, from_gear, shift_timer_s, dt_s, pt):
    """What the coming substep sees of a shift in progress: ``(drive_gear, in_shift,
    inertia_ratio2)``.

    * ``drive_gear``: :func:`drive_gear` at the substep's start.
    * ``in_shift``: the cut's mean depth over the substep (:func:`torque_cut`).
    * ``inertia_ratio2``: the squared ratio through which the engine's inertia reaches the
      wheels, its mean over the substep: handed over from ``from_gear`` to ``gear`` linearly
      over the cut (the engine's speed is brought to the new gear's while it is cut), so the
      inertia too moves smoothly with the shift's timing.
    """
    span = _cut_span_s(pt)
    start = shift_timer_s - span  # from the substep's start
    in_shift = (_torque_cut_integral(dt_s - start, pt) - _torque_cut_integral(-start, pt)) / dt_s
    driving = drive_gear(gear, from_gear, shift_timer_s, pt)
    handed = (_ramp_area(dt_s - start, span) - _ramp_area(-start, span)) / dt_s
    shifting = shift_timer_s > 0.0  # (exact zeros, not rounding, when no shift is in progress)
    in_shift, handed = jnp.where(shifting, in_shift, 0.0), jnp.where(shifting, handed, 1.0)
    ratios = jnp.asarray(pt.gear_ratios)
    ratio2 = (1.0 - handed) * ratios[from_gear] ** 2 + handed * ratios[gear] ** 2
    return driving, in_shift, ratio2


def _ramp_area(t, ramp):
    """Integral from -inf to ``t`` of ``clip(t / ramp, 0, 1)``."""
    ramp = jnp.maximum(ramp, 1e-12)
    return jnp.where(t <= 0.0, 0.0, jnp.where(t < ramp, 0.5 * t * t / ramp, t - 0.5 * ramp))


def torque_cut(t_s, pt):
    """Depth of the torque cut in [0, 1] at ``t_s`` after it starts: a ramp to 1 over
    ``shift_ramp_s``, held, and a ramp back to 0 ending ``shift_time_s + shift_ramp_s`` after
    the start. Its area is ``shift_time_s``."""
    ramp = jnp.maximum(pt.shift_ramp_s, 1e-12)
    return jnp.clip(t_s / ramp, 0.0, 1.0) - jnp.clip((t_s - pt.shift_time_s) / ramp, 0.0, 1.0)


def _torque_cut_integral(t_s, pt):
    """Integral of :func:`torque_cut` from its start to ``t_s``."""
    return _ramp_area(t_s, pt.shift_ramp_s) - _ramp_area(t_s - pt.shift_time_s, pt.shift_ramp_s)


def interrupt_fraction(shift_timer_s, dt_s, pt):
    """Mean depth of the torque cut over the coming substep (it ends ``shift_timer_s`` after
    the substep's start): the ``in_shift`` of :func:`f1_env.physics.dynamics.derivatives`."""
    return shift_state(0, 0, shift_timer_s, dt_s, pt)[1]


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
    """Full-throttle tractive force at the road [N] in ``gear`` at ``speed_mps`` (no slip), with
    the MGU-K deploying in full."""
    omega = speed_mps / pt.wheel_radius_m
    return drive_torque_nm(omega, gear, 1.0, 0.0, pt) / pt.wheel_radius_m
