"""Re-simulation of an optimal lap on the environment's physics, open loop or with a
time-varying LQR that tracks the OCP's trajectory."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.ocp.gears import gearbox_along
from f1_env.ocp.model import PHYSICS_HZ
from f1_env.ocp.result import OptimalLap
from f1_env.physics import dynamics
from f1_env.physics.params import VehicleParams
from f1_env.track.data import TrackData
from f1_env.track.geometry import Track

# State of the tracking replay: the environment's continuous state, then the steer actuator.
_TRACK_STATES = dynamics.STATE_FIELDS + ("steer_rad",)


@dataclasses.dataclass(frozen=True)
class TrackingWeights:
    """Weights of the tracking replay's time-varying LQR (:func:`resimulate` with ``tracking``):
    the deviation of each state (``_TRACK_STATES``) and of each control (steer command [rad],
    throttle, brake) that costs as much as any other (Bryson's rule)."""

    state_scale: tuple = (1.0, 0.05, 0.01, 0.1, 0.05, 0.01, 5.0, 5.0, 0.01)
    control_scale: tuple = (0.01, 0.01, 0.01)


def resimulate(
    lap: OptimalLap,
    track: Track,
    params: VehicleParams | None = None,
    *,
    until_s_m: float | None = None,
    physics_hz: float = PHYSICS_HZ,
    tracking: TrackingWeights | bool | None = None,
):
    """Drive the OCP's controls through the environment's physics (float64).

    Open loop (``tracking=None``, the default): steer, throttle and brake interpolated in time
    from the OCP (steer at the end of each substep, where :func:`f1_env.physics.dynamics.substep`'s
    rate-limited actuator reaches it; pedals at the substep's midpoint). At the limit the car is
    laterally unstable: the open-loop replay follows the OCP's line closely through the first
    corners and then drifts off it, however exact the controls (the environment's own physics
    at 200 Hz and at 1 kHz drift apart in the same way).

    Tracking (``tracking=True`` or :class:`TrackingWeights`): the same controls plus the
    feedback of a time-varying LQR (finite-horizon, discrete Riccati recursion) on the deviation
    from the OCP's trajectory on the clock, with the environment's substep linearised (``jax``)
    along that trajectory in its scheduled gears. It holds the car on the OCP's line and clock
    through whole laps without changing the plan: ``steer_correction_rad`` says how much
    feedback it took.

    From the environment's start state until ``until_s_m`` (default: the end) or the OCP's time
    runs out; the gearbox is the environment's own. Returns a dict: ``time_s`` [s] at which the
    car reached ``until_s_m`` (``None`` if it did not), and arrays ``t, s_m, n_m, speed_mps`` of
    the run, ``line_error_m`` (``n`` minus the OCP's ``n`` at the same ``s``) and
    ``steer_correction_rad`` (the feedback's part of the steer command; zeros open loop).
    """
    if lap.model != "axle":
        raise ValueError("resimulate: only the axle model drives the environment's physics")
    if not lap.converged:
        raise ValueError(f"resimulate: the OCP did not converge ({lap.status}); no lap to replay")
    if tracking is True:
        tracking = TrackingWeights()
    if tracking not in (None, False) and not isinstance(tracking, TrackingWeights):
        raise TypeError(
            f"resimulate: tracking must be None, a bool or TrackingWeights, "
            f"not {type(tracking).__name__}"
        )
    tracking = tracking or None
    params = VehicleParams() if params is None else params
    target = float(track.length_m if until_s_m is None else until_s_m)
    with jax.enable_x64(True):
        p64 = params.astype(jnp.float64)
        td = TrackData.from_track(track, jnp.float64)
        dt = 1.0 / physics_hz
        t_end = float(np.interp(target, lap.s_m, lap.time_s)) * 1.05 + 0.5
        t = np.arange(0.0, t_end, dt)
        v0 = float(lap.vx_mps[0])
        state = dynamics.initial_state(v0, p64, dtype=jnp.float64)
        if tracking is None:
            steer = np.interp(t + dt, lap.time_s, lap.steer_rad)
            pedal = lambda x: np.interp(t + 0.5 * dt, lap.time_s, x)
            plan = (jnp.asarray(np.stack([steer, pedal(lap.throttle), pedal(lap.brake)], axis=1)),)
            control = lambda st, c: (c[0][0], c[0][1], c[0][2], 0.0 * c[0][0])
        else:
            x_ref, u_ref, box = _reference_on_clock(lap, p64, dt, t.size)
            gains = _tvlqr_gains(x_ref, u_ref, box, p64, td, dt, tracking)
            plan = tuple(jnp.asarray(a) for a in (x_ref[:-1], u_ref, gains))
            control = _lqr_control(p64)

        @jax.jit
        def run(state, plan):
            def body(st, c):
                steer, throttle, brake, correction = control(st, c)
                st = dynamics.substep(st, steer, throttle, brake, p64, td, dt)
                return st, jnp.stack([st.s_m, st.n_m, jnp.hypot(st.vx_mps, st.vy_mps), correction])

            return jax.lax.scan(body, state, plan)

        _, rec = run(state, plan)
        rec = np.asarray(rec)
    s = np.concatenate([[0.0], rec[:, 0]])
    tt = np.concatenate([[0.0], t + dt])
    hit = np.nonzero(s >= target)[0]
    time_at = None
    if hit.size:
        i = int(hit[0])
        time_at = float(tt[i - 1] + (target - s[i - 1]) / (s[i] - s[i - 1]) * dt)
    n = np.concatenate([[0.0], rec[:, 1]])
    return dict(
        time_s=time_at,
        t=tt,
        s_m=s,
        n_m=n,
        speed_mps=np.concatenate([[v0], rec[:, 2]]),
        line_error_m=n - np.interp(s, lap.s_m, lap.n_m),
        steer_correction_rad=np.concatenate([[0.0], rec[:, 3]]),
    )


def _lqr_control(params: VehicleParams):
    """Controls of the tracking replay at a state: the OCP's plus the LQR's correction."""
    max_steer = params.steering.max_angle_rad

    def control(st, plan):
        x_ref, u_ref, gain = plan
        x = jnp.concatenate([st.vector(), st.steer_rad[None]])
        u = u_ref - gain @ (x - x_ref)
        return (
            jnp.clip(u[0], -max_steer, max_steer),
            jnp.clip(u[1], 0.0, 1.0),
            jnp.clip(u[2], 0.0, 1.0),
            u[0] - u_ref[0],
        )

    return control


def _reference_on_clock(lap: OptimalLap, params: VehicleParams, dt: float, num_steps: int):
    """The OCP's trajectory on the physics clock ``t_k = k dt``: states (``_TRACK_STATES``,
    ``num_steps + 1``), controls as the open-loop replay's, and the gearbox's state (gear,
    from_gear, timer) at each substep's start as the environment runs it along that speed."""
    t = np.arange(num_steps + 1) * dt
    at = lambda x, tq=t: np.interp(tq, lap.time_s, x)
    x_ref = np.stack(
        [
            at(lap.s_m),
            at(lap.n_m),
            at(lap.heading_error_rad),
            at(lap.vx_mps),
            at(lap.vy_mps),
            at(lap.yaw_rate_radps),
            at(lap.omega_rear_radps),
            np.zeros_like(t),
            at(lap.steer_rad),
        ],
        axis=1,
    )
    # The load-transfer state lags the body's longitudinal acceleration vx' - vy r.
    ax = np.gradient(x_ref[:, 3], dt) - x_ref[:, 4] * x_ref[:, 5]
    x_ref[:, 7] = _lag(ax, dt, float(params.chassis.load_transfer_lag_s))
    tk = t[:-1]
    u_ref = np.stack(
        [at(lap.steer_rad, tk + dt), at(lap.throttle, tk + 0.5 * dt), at(lap.brake, tk + 0.5 * dt)],
        axis=1,
    )
    g0 = dynamics.initial_state(float(lap.vx_mps[0]), params, dtype=jnp.float64).gear
    box = gearbox_along(x_ref[:, 3], g0, params, dt)
    return x_ref, u_ref, tuple(np.asarray(b) for b in box)


def _lag(x, dt, tau):
    """First-order lag (time constant ``tau``) of the samples ``x``, from zero."""
    y = np.zeros_like(x)
    decay = 1.0 - math.exp(-dt / tau)
    for k in range(1, x.size):
        y[k] = y[k - 1] + (x[k - 1] - y[k - 1]) * decay
    return y


def _tvlqr_gains(x_ref, u_ref, box, params, td, dt, weights: TrackingWeights):
    """Gains ``K_k`` (``u = u_ref - K_k (x - x_ref)``) of the finite-horizon discrete LQR on the
    environment's substep linearised along the reference."""

    def step(x, u, gear, from_gear, timer):
        st = dynamics.VehicleState(
            *(x[i] for i in range(len(_TRACK_STATES))),
            gear=gear,
            shift_timer_s=timer,
            shift_from_gear=from_gear,
        )
        nxt = dynamics.substep(st, u[0], u[1], u[2], params, td, dt)
        return jnp.concatenate([nxt.vector(), nxt.steer_rad[None]])

    jac = jax.jit(jax.vmap(jax.jacfwd(step, argnums=(0, 1))))
    a_mat, b_mat = (
        np.asarray(m)
        for m in jac(jnp.asarray(x_ref[:-1]), jnp.asarray(u_ref), *(jnp.asarray(b) for b in box))
    )
    q = np.diag(1.0 / np.asarray(weights.state_scale, float) ** 2)
    r = np.diag(1.0 / np.asarray(weights.control_scale, float) ** 2)
    p_mat = q.copy()
    gains = np.empty((u_ref.shape[0], u_ref.shape[1], x_ref.shape[1]))
    for k in range(u_ref.shape[0] - 1, -1, -1):
        a, b = a_mat[k], b_mat[k]
        pb = p_mat @ b
        gains[k] = np.linalg.solve(r + b.T @ pb, pb.T @ a)
        p_mat = q + a.T @ p_mat @ (a - b @ gains[k])
        p_mat = 0.5 * (p_mat + p_mat.T)
    return gains
