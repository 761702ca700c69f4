"""The QSS driver: a closed-loop driver that tracks the QSS reference on the centreline.

It reads only the environment's observation (``f1_env.envs.core.OBS_NAMES``) and knows the car's
own limits (traction force in the scheduled gear, brake torque, drag, mass), which is what a
racing driver knows of their car.

* **Speed**: feed-forward of the reference acceleration, read from the reference speeds ahead
  (``a = d(V^2/2)/ds``), plus a proportional term on the speed error; the demanded force is
  turned into throttle (through the traction force available) or brake (through the full-pedal
  brake force). Throttle is eased when the rear slip ratio passes the tyre's peak.
* **Steering**: feed-forward of the centreline curvature a short time ahead through the
  kinematic steer angle ``atan(L kappa)``, with pure-pursuit feedback on the lateral offset and
  heading error, and yaw-rate feedback on the curvature being driven (``r / v``), whose gain
  in steer angle falls with speed as the car's yaw response grows.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.envs import core
from f1_env.physics import powertrain as ptm
from f1_env.physics.params import VehicleParams
from f1_env.physics.tyre import peak_slip
from f1_env.reference import qss
from f1_env.track import conditions

_IDX = {name: i for i, name in enumerate(core.OBS_NAMES)}
_CURV_IDX = [_IDX[f"curvature_{int(d)}m"] for d in core.CURVATURE_PREVIEW_M]
_REF_IDX = [_IDX[f"ref_speed_{int(d)}m"] for d in core.SPEED_PREVIEW_M]


@dataclasses.dataclass(frozen=True)
class DriverGains:
    """Tuning of the QSS driver (SI units)."""

    speed_gain_1ps: float = 2.0  # acceleration per m/s of speed error
    accel_preview_s: float = 0.01  # where the reference acceleration is read, ahead in time
    speed_preview_s: float = 0.0  # where the reference speed is read
    steer_preview_s: float = 0.12  # where the curvature feed-forward is read
    pursuit_time_s: float = 0.9  # pure-pursuit look-ahead distance / speed
    pursuit_min_m: float = 8.0
    pursuit_max_m: float = 60.0
    yaw_gain: float = 3.0  # extra curvature command per unit of curvature error (kappa - r/v)
    yaw_gain_s: float = 0.0  # steer [rad] per rad/s of yaw-rate error
    slip_start: float = 1.0  # throttle fades from this fraction of the peak slip ratio ...
    slip_end: float = 1.5  # ... to zero at this fraction
    rear_slip_start: float = 0.8  # throttle fades from this fraction of the peak slip angle ...
    rear_slip_end: float = 1.1  # ... to zero at this fraction (rear axle sliding)
    countersteer_gain: float = 2.0  # steer [rad] per rad of rear slip angle past rear_slip_start
    grip_use_accel: float = 1.0  # fraction of the car's traction limit ever demanded
    grip_use_brake: float = 1.5  # fraction of the car's braking limit ever demanded


class QSSDriver:
    """Closed-loop QSS driver for ``track`` with the car ``params`` (default car).

    ``jax_policy(obs)`` is pure JAX (usable inside ``jit``/``vmap``/``lax.scan``);
    ``predict(obs, state=None, episode_start=None, deterministic=True)`` follows the
    stable-baselines3 protocol, so scripts can treat it like a learned driver.
    """

    def __init__(
        self, track, params: VehicleParams | None = None, gains: DriverGains | None = None
    ):
        self.track = track
        # the track's air density, if it has one (what the environment's physics uses)
        self.params = conditions.vehicle_on(track, VehicleParams() if params is None else params)
        self.gains = gains or DriverGains()
        self.profile = qss.speed_profile(track, self.params)
        self._predict = jax.jit(jax.vmap(self.jax_policy))

    def jax_policy(self, obs):
        return commanded_action(obs, None, self.params, self.gains)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """SB3-style: ``(action, state)``; accepts one observation or a batch."""
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        act = np.asarray(self._predict(obs[None] if single else obs), dtype=np.float32)
        return (act[0] if single else act), state


# A command (u_line, u_speed, u_steer) in [-1, 1]^3 moves the driver's targets by at most:
COMMAND_LINE_M = 6.0  # lateral target n* = u_line x 6 m (the observation's scale of n)
COMMAND_SPEED = 0.1  # speed target x (1 + 0.1 u_speed)
COMMAND_STEER = 0.1  # added steering, fraction of the full lock


def interp_preview(x, xp, fp):
    """``jnp.interp(x, xp, fp)`` for a scalar ``x`` and the few fixed, increasing preview
    distances ``xp`` [m] (a tuple), with the same arithmetic (the same float32 result), as
    selects only: one machine-code kernel can then hold it (:mod:`f1_env.accel.jaxpr_numba`
    has no ``searchsorted``)."""
    xs = [jnp.asarray(d, fp.dtype) for d in xp]
    lo_x, hi_x, lo_f, hi_f = xs[0], xs[1], fp[0], fp[1]
    for k in range(1, len(xs) - 1):  # the segment of the last preview point passed
        past = x >= xs[k]
        lo_x, hi_x = jnp.where(past, xs[k], lo_x), jnp.where(past, xs[k + 1], hi_x)
        lo_f, hi_f = jnp.where(past, fp[k], lo_f), jnp.where(past, fp[k + 1], hi_f)
    f = lo_f + ((x - lo_x) / (hi_x - lo_x)) * (hi_f - lo_f)
    f = jnp.where(x < xs[0], fp[0], f)
    return jnp.where(x > xs[-1], fp[-1], f)


def commanded_action(obs, command, params: VehicleParams, gains: DriverGains | None = None):
    """The QSS driver's action when told to hold the lateral offset ``n*`` and to drive at
    a multiple of the reference speed, plus a small steering offset (``command``, see
    ``COMMAND_*``; ``None`` is the plain driver, on the centreline at the reference speed).

    This is what a policy on the ``qss_commands`` interface acts through
    (:mod:`f1_env.envs.interfaces`, ``F1LapCommands-v0``): the driver keeps the car stable
    while the command sets the line and the pace, so exploration at 300 km/h moves targets,
    not the wheel."""
    p, g = params, gains or DriverGains()
    ch, pt = p.chassis, p.powertrain
    if command is None:
        n_target, speed_factor, steer_add = 0.0, 1.0, 0.0
    else:
        u = jnp.clip(command, -1.0, 1.0)
        n_target = COMMAND_LINE_M * u[0]
        speed_factor = 1.0 + COMMAND_SPEED * u[1]
        steer_add = COMMAND_STEER * u[2]
    o = obs
    vx = o[_IDX["vx"]] * core.SPEED_SCALE_MPS
    v = jnp.maximum(vx, 1.0)
    n = o[_IDX["n"]] * 6.0 - n_target
    xi = o[_IDX["heading_error"]] * (jnp.pi / 4)
    r = o[_IDX["yaw_rate"]] * core.YAW_RATE_SCALE_RADPS
    vy = o[_IDX["vy"]] * core.LATERAL_SPEED_SCALE_MPS
    slip = o[_IDX["slip_ratio_rear"]] * core.SLIP_SCALE
    curv = o[jnp.asarray(_CURV_IDX)] * core.CURVATURE_SCALE_1PM
    ref = o[jnp.asarray(_REF_IDX)] * (core.SPEED_SCALE_MPS * speed_factor)

    # --- speed
    d_a = v * g.accel_preview_s
    h = 2.0
    v_lo = interp_preview(d_a, core.SPEED_PREVIEW_M, ref)
    v_hi = interp_preview(d_a + h, core.SPEED_PREVIEW_M, ref)
    a_ff = (v_hi * v_hi - v_lo * v_lo) / (2.0 * h)
    v_tgt = interp_preview(v * g.speed_preview_s, core.SPEED_PREVIEW_M, ref)
    a_cmd = a_ff + g.speed_gain_1ps * (v_tgt - vx)
    # Never ask for more than the car can give here (the envelope the reference is built on).
    kappa_now = curv[0]
    a_cmd = jnp.clip(
        a_cmd,
        -g.grip_use_brake * qss.decel_limit_mps2(v, kappa_now, p),
        g.grip_use_accel * jnp.maximum(qss.accel_limit_mps2(v, kappa_now, p), 0.0),
    )
    force = ch.mass_kg * a_cmd + qss.cornering_resistance_n(vx, kappa_now, p)
    v_pos = jnp.maximum(vx, 0.5)
    traction = qss.traction_with_slip_n(v_pos, qss.traction_force_n(v_pos, p), p)
    traction = jnp.maximum(traction, 1.0)
    brake_full = ptm.max_brake_torque_nm(p.brakes) / pt.wheel_radius_m
    throttle = jnp.clip(force / traction, 0.0, 1.0)
    kappa_peak = peak_slip(p.tyre.b_long, p.tyre.c_long, p.tyre.e_long)
    fade = (slip - g.slip_start * kappa_peak) / ((g.slip_end - g.slip_start) * kappa_peak)
    throttle = throttle * jnp.clip(1.0 - fade, 0.0, 1.0)
    # Rear axle near its lateral peak: lift, or the drive force pushes it into a slide.
    alpha_r_signed = jnp.arctan((ch.cog_to_rear_m * r - vy) / v)
    alpha_r = jnp.abs(alpha_r_signed)
    alpha_peak = peak_slip(p.tyre.b_lat, p.tyre.c_lat, p.tyre.e_lat)
    slide = (alpha_r - g.rear_slip_start * alpha_peak) / (
        (g.rear_slip_end - g.rear_slip_start) * alpha_peak
    )
    throttle = throttle * jnp.clip(1.0 - slide, 0.0, 1.0)
    brake = jnp.clip(-force / brake_full, 0.0, 1.0)

    # --- steering
    kappa_ff = interp_preview(v * g.steer_preview_s, core.CURVATURE_PREVIEW_M, curv)
    ld = jnp.clip(v * g.pursuit_time_s, g.pursuit_min_m, g.pursuit_max_m)
    kappa_cmd = kappa_ff - 2.0 * (n + ld * jnp.sin(xi)) / (ld * ld)
    wheelbase = ch.cog_to_front_m + ch.cog_to_rear_m
    kappa_yaw = kappa_cmd + g.yaw_gain * (kappa_cmd - r / v)
    steer = jnp.arctan(wheelbase * kappa_yaw) + g.yaw_gain_s * (v * kappa_cmd - r)
    # Counter-steer when the rear axle slides: take front grip away to stop the rotation.
    excess = jnp.maximum(alpha_r - g.rear_slip_start * alpha_peak, 0.0)
    steer = steer - g.countersteer_gain * jnp.sign(alpha_r_signed) * excess
    steer_norm = steer / p.steering.max_angle_rad + steer_add
    return jnp.clip(
        jnp.stack([steer_norm, 2.0 * throttle - 1.0, 2.0 * brake - 1.0]), -1.0, 1.0
    ).astype(obs.dtype)
