"""The F1Lap environment as pure functions (gymnax style).

``reset(key, params) -> (obs, state)`` and
``step(key, state, action, params) -> (obs, state, reward, terminated, truncated, info)``
over two pytrees, :class:`EnvState` and :class:`EnvParams`. Both functions are jitted once;
``jax.vmap`` over states (and keys, actions) gives the batched environment. The Gymnasium
classes (:mod:`f1_env.envs.gym_env`, :mod:`f1_env.envs.vector_env`) are thin adapters over these.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from f1_env.envs.params import (  # noqa: F401  (the params and their building, re-exported)
    CRASH_FORFEITS,
    MAX_CONTROL_HZ,
    MAX_INSIDE_MARGIN_M,
    MAX_LAP_TIME_FACTOR,
    MAX_LAPS,
    MAX_PHYSICS_HZ,
    MAX_TIME_LIMIT_STEPS,
    MIN_CONTROL_HZ,
    EnvParams,
    make_params,
    make_params_set,
    params_axis,
    params_of,
)
from f1_env.physics import dynamics
from f1_env.track import data as trackdata

CURVATURE_PREVIEW_M = (0.0, 10.0, 20.0, 35.0, 50.0, 75.0, 100.0, 150.0, 200.0, 250.0, 300.0)
SPEED_PREVIEW_M = (0.0, 2.0, 5.0, 10.0, 25.0, 50.0, 100.0, 200.0, 300.0)
NUM_SECTORS = 3

# Termination reasons (info["reason"]).
RUNNING, LAP_COMPLETED, OFF_TRACK, SPUN, NON_FINITE, TIME_LIMIT = range(6)
REASONS = ("running", "lap_completed", "off_track", "spun", "non_finite", "time_limit")

# Observation scaling: physical value / scale.
SPEED_SCALE_MPS = 100.0
LATERAL_SPEED_SCALE_MPS = 10.0
YAW_RATE_SCALE_RADPS = 2.0
CURVATURE_SCALE_1PM = 1.0 / 25.0  # a 25 m radius reads 1
SLIP_SCALE = 0.2
RPM_SCALE = 15000.0
OBS_BOUND = 10.0  # observations are clipped to [-OBS_BOUND, OBS_BOUND] (a spinning car)


def _obs_layout():
    names = ["vx", "vy", "yaw_rate", "n", "heading_error", "edge_left", "edge_right"]
    names += [f"curvature_{int(d)}m" for d in CURVATURE_PREVIEW_M]
    names += ["slip_ratio_rear", "gear", "engine_rpm", "steer"]
    names += ["prev_steer", "prev_throttle", "prev_brake"]
    names += [f"ref_speed_{int(d)}m" for d in SPEED_PREVIEW_M]
    return tuple(names)


OBS_NAMES = _obs_layout()
OBS_SIZE = len(OBS_NAMES)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class EnvState:
    vehicle: dynamics.VehicleState
    time_s: jax.Array
    steps: jax.Array  # int32
    prev_action: jax.Array  # (3,) in [-1, 1]
    split_times_s: jax.Array  # (laps * NUM_SECTORS,) time at each sector end, -1 = not yet
    done: jax.Array  # bool
    reason: jax.Array  # int32, one of REASONS
    time_limit_s: jax.Array  # the episode is truncated when time_s reaches this
    start_s_m: jax.Array  # progress at the episode's start


# ----------------------------------------------------------------------------------------------


def ref_time(params: EnvParams, s_m):
    """QSS reference time [s] at progress ``s_m`` (counting laps on closed tracks)."""
    td = params.track
    t = trackdata.sample(td, params.ref_time_s, s_m)
    if td.closed:
        return jnp.floor(s_m / td.length_m) * params.ref_lap_time_s + t
    return t


def race_length_m(params: EnvParams):
    return params.track.length_m * params.laps


def observation(state: EnvState, params: EnvParams):
    """The observation vector (float), layout ``OBS_NAMES``, scaled to roughly [-1, 1]."""
    v, td = state.vehicle, params.track
    vp = params.vehicle
    s = v.s_m
    left, right = trackdata.half_widths(td, s)
    curv = trackdata.curvature(td, s + jnp.asarray(CURVATURE_PREVIEW_M, s.dtype))
    ref = trackdata.sample(td, params.ref_speed_mps, s + jnp.asarray(SPEED_PREVIEW_M, s.dtype))
    slip = dynamics.slip_ratio_rear(v, vp)
    rpm = dynamics.engine_speed_rpm(v, vp)
    n_gears = vp.powertrain.gear_ratios.shape[-1]
    scalars = jnp.stack(
        [
            v.vx_mps / SPEED_SCALE_MPS,
            v.vy_mps / LATERAL_SPEED_SCALE_MPS,
            v.yaw_rate_radps / YAW_RATE_SCALE_RADPS,
            v.n_m / left.dtype.type(6.0),
            v.heading_error_rad / (jnp.pi / 4),
            (left - v.n_m) / 6.0,
            (right + v.n_m) / 6.0,
        ]
    )
    tail = jnp.stack(
        [
            jnp.clip(slip / SLIP_SCALE, -5.0, 5.0),
            2.0 * v.gear.astype(s.dtype) / max(n_gears - 1, 1) - 1.0,  # one gear reads -1
            2.0 * rpm / RPM_SCALE - 1.0,
            v.steer_rad / vp.steering.max_angle_rad,
        ]
    )
    obs = jnp.concatenate(
        [scalars, curv / CURVATURE_SCALE_1PM, tail, state.prev_action, ref / SPEED_SCALE_MPS]
    )
    return jnp.clip(obs, -OBS_BOUND, OBS_BOUND).astype(s.dtype)


def action_to_controls(action, params: EnvParams):
    """[-1, 1]^3 -> (steer command [rad], throttle [0, 1], brake [0, 1]); clipped."""
    a = jnp.clip(action, -1.0, 1.0)
    steer = a[0] * params.vehicle.steering.max_angle_rad
    return steer, 0.5 * (a[1] + 1.0), 0.5 * (a[2] + 1.0)


def reset(key, params: EnvParams):
    """Start of an episode: at s = 0 on the centreline (perturbed when ``randomize_start``),
    or, with ``params.start == "anywhere"``, at a uniformly drawn ``s`` at the reference speed
    there."""
    k_noise, k_start = key, jax.random.fold_in(key, 1)  # the line start's draw unchanged
    speed = params.start_speed_mps
    s0 = n0 = xi0 = jnp.zeros_like(speed)
    time_limit = params.max_time_s
    if params.start == "anywhere":
        s0 = jax.random.uniform(k_start, (), speed.dtype) * race_length_m(params)
        speed = trackdata.sample(params.track, params.ref_speed_mps, s0)
        to_go = ref_time(params, race_length_m(params)) - ref_time(params, s0)
        time_limit = params.max_lap_time_factor * to_go
    if params.randomize_start:
        u = jax.random.uniform(k_noise, (3,), speed.dtype, -1.0, 1.0) * params.start_noise
        n0, xi0 = u[0], u[1]
        speed = speed * (1.0 - 0.5 * (u[2] + params.start_noise[2]))
    veh = dynamics.initial_state(
        speed, params.vehicle, s_m=s0, n_m=n0, heading_error_rad=xi0, dtype=speed.dtype
    )
    state = EnvState(
        vehicle=veh,
        time_s=jnp.zeros_like(speed),
        steps=jnp.zeros((), jnp.int32),
        prev_action=jnp.array([0.0, -1.0, -1.0], speed.dtype),
        split_times_s=-jnp.ones(params.laps * NUM_SECTORS, speed.dtype),
        done=jnp.zeros((), bool),
        reason=jnp.zeros((), jnp.int32),
        time_limit_s=jnp.asarray(time_limit, speed.dtype),
        start_s_m=veh.s_m,
    )
    return observation(state, params), state


def _finite(tree):
    leaves = [
        jnp.all(jnp.isfinite(x))
        for x in jax.tree_util.tree_leaves(tree)
        if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)
    ]
    return jnp.all(jnp.stack(leaves))


def step(key, state: EnvState, action, params: EnvParams):
    """Advance one control period. Returns (obs, state, reward, terminated, truncated, info).

    ``info`` holds the reward's parts (they sum to the reward), the termination reason and the
    telemetry of the new state. Progress is clipped at the finish line, and the finish time is
    interpolated within the step, so the return of a completed lap under ``"qss_delta"`` is the
    reference lap time minus the lap time.
    """
    del key  # the dynamics are deterministic
    steer, throttle, brake = action_to_controls(action, params)
    dt = params.control_dt_s
    veh, finite = _advance(state.vehicle, steer, throttle, brake, params)
    finish = race_length_m(params)
    moved, crossed, t1, s_end = _finish_crossing(state, veh, finite, finish, dt)
    splits = _sector_splits(state, finite, finish, moved, t1, s_end, dt, params)
    reason, terminated, truncated = _episode_end(state, veh, finite, crossed, t1, params)
    parts = _reward_parts(state, reason, finish, s_end, t1, params)
    reward = sum(parts.values())

    prev_action = jnp.clip(action, -1.0, 1.0).astype(state.prev_action.dtype)
    new = EnvState(
        vehicle=veh,
        time_s=t1,
        steps=state.steps + 1,
        prev_action=prev_action,
        split_times_s=splits,
        done=terminated | truncated,
        reason=reason,
        time_limit_s=state.time_limit_s,
        start_s_m=state.start_s_m,
    )
    info = _step_info(parts, veh, reason, t1, s_end, throttle, brake, params)
    return observation(new, params), new, reward, terminated, truncated, info


def _advance(veh0, steer, throttle, brake, params: EnvParams):
    """The vehicle one control period on, and whether that state is finite; a non-finite
    state is not taken (the vehicle stays at ``veh0``, the episode ends ``"non_finite"``)."""
    veh = dynamics.advance(
        veh0,
        steer,
        throttle,
        brake,
        params.vehicle,
        params.track,
        params.control_dt_s / params.num_substeps,
        params.num_substeps,
    )
    finite = _finite(veh)
    veh = jax.tree_util.tree_map(lambda new, old: jnp.where(finite, new, old), veh, veh0)
    return veh, finite


def _finish_crossing(state: EnvState, veh, finite, finish, dt):
    """``(moved, crossed, t1, s_end)``: the progress of the step [m], whether it crossed the
    finish, the time at its end [s] (at the finish, interpolated within the step, when it
    crossed) and the progress at its end, clipped at the finish."""
    s0, s1 = state.vehicle.s_m, veh.s_m
    moved = s1 - s0
    crossed = finite & (s1 >= finish)
    frac = jnp.where(
        crossed, jnp.clip((finish - s0) / jnp.where(moved > 0, moved, 1.0), 0.0, 1.0), 1.0
    )
    t1 = state.time_s + frac * dt
    s_end = jnp.where(crossed, finish, s1)
    return moved, crossed, t1, s_end


def _sector_splits(state: EnvState, finite, finish, moved, t1, s_end, dt, params: EnvParams):
    """The split times after the step: boundaries at k * L / NUM_SECTORS, times interpolated
    within the step. The last boundary is the finish itself: finish * N / N need not round back
    to finish, and progress stops at finish, so a rounded-up last boundary would never be
    reached."""
    s0, t0 = state.vehicle.s_m, state.time_s
    n_splits = params.laps * NUM_SECTORS
    bounds = finish * jnp.arange(1, n_splits + 1) / n_splits
    bounds = jnp.where(jnp.arange(n_splits) == n_splits - 1, finish, bounds)
    hit = (s0 < bounds) & (s_end >= bounds) & (state.split_times_s < 0) & finite
    t_hit = t0 + dt * jnp.clip((bounds - s0) / jnp.where(moved > 0, moved, 1.0), 0.0, 1.0)
    t_hit = jnp.where(bounds >= finish, t1, t_hit)
    return jnp.where(hit, t_hit, state.split_times_s)


def _episode_end(state: EnvState, veh, finite, crossed, t1, params: EnvParams):
    """``(reason, terminated, truncated)`` after the step; the first of non-finite, finished,
    off track and spun that holds is the reason, else the time limit truncates."""
    left, right = trackdata.half_widths(params.track, veh.s_m)
    margin = params.off_track_margin_m
    off = (veh.n_m > left + margin) | (veh.n_m < -(right + margin))
    spun = (jnp.abs(veh.heading_error_rad) > 0.5 * jnp.pi) | (veh.vx_mps < -1.0)
    reason = jnp.where(
        ~finite,
        NON_FINITE,
        jnp.where(
            crossed, LAP_COMPLETED, jnp.where(off, OFF_TRACK, jnp.where(spun, SPUN, RUNNING))
        ),
    )
    terminated = reason != RUNNING
    truncated = ~terminated & (t1 >= state.time_limit_s)
    reason = jnp.where(truncated, TIME_LIMIT, reason)
    return reason, terminated, truncated


def _reward_parts(state: EnvState, reason, finish, s_end, t1, params: EnvParams) -> dict:
    """The step's reward as its parts (``info``'s ``reward_*``; they sum to the reward)."""
    s0, t0 = state.vehicle.s_m, state.time_s
    crash = (reason == OFF_TRACK) | (reason == SPUN) | (reason == NON_FINITE)
    if params.reward == "qss_delta":
        # A crash forfeits the reference time still to go, so that ending early never scores
        # better than finishing slowly, and a crash further round still scores better.
        to_go = ref_time(params, finish) - ref_time(params, s_end)
        if params.crash_forfeit == "to_go":
            forfeit = to_go
        elif params.crash_forfeit == "gain":
            gain = ref_time(params, s_end) - ref_time(params, state.start_s_m) - t1
            forfeit = jnp.maximum(gain, 0.0)
        else:
            forfeit = 0.0
        penalty = jnp.where(crash, -(forfeit + params.crash_penalty_s), 0.0)
        gained = ref_time(params, s_end) - ref_time(params, s0)
        spent = -(t1 - t0)
        return {"reward_ref_time": gained, "reward_time": spent, "reward_crash": penalty}
    penalty = jnp.where(crash, -params.crash_penalty_s, 0.0)
    return {"reward_progress": (s_end - s0) / 100.0, "reward_crash": penalty}


def _step_info(parts, veh, reason, t1, s_end, throttle, brake, params: EnvParams) -> dict:
    """The step's ``info``: the reward's parts, the reason and the new state's telemetry."""
    out = dynamics.outputs(veh, throttle, brake, params.vehicle, params.track)
    info = dict(parts)
    info.update(
        reason=reason,
        time_s=t1,
        s_m=s_end,
        speed_mps=out["speed_mps"],
        ax_mps2=out["ax_mps2"],
        ay_mps2=out["ay_mps2"],
        engine_rpm=out["engine_rpm"],
        gear=veh.gear + 1,
        steer_rad=veh.steer_rad,
        throttle=throttle,
        brake=brake,
        slip_ratio_rear=out["slip_ratio_rear"],
    )
    return info


reset_jit = jax.jit(reset)
step_jit = jax.jit(step)
