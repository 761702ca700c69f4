"""The F1Lap environment as pure functions (gymnax style).

``reset(key, params) -> (obs, state)`` and
``step(key, state, action, params) -> (obs, state, reward, terminated, truncated, info)``
over two pytrees, :class:`EnvState` and :class:`EnvParams`. Both functions are jitted once;
``jax.vmap`` over states (and keys, actions) gives the batched environment. The Gymnasium
classes (:mod:`f1_env.envs.gym_env`, :mod:`f1_env.envs.vector_env`) are thin adapters over these.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.physics import dynamics
from f1_env.physics.params import VehicleParams
from f1_env.reference import qss
from f1_env.track import conditions
from f1_env.track import data as trackdata
from f1_env.track.data import TrackData
from f1_env.util.arrays import default_float, device_array

CURVATURE_PREVIEW_M = (0.0, 10.0, 20.0, 35.0, 50.0, 75.0, 100.0, 150.0, 200.0, 250.0, 300.0)
SPEED_PREVIEW_M = (0.0, 2.0, 5.0, 10.0, 25.0, 50.0, 100.0, 200.0, 300.0)
NUM_SECTORS = 3

CRASH_FORFEITS = ("to_go", "gain", "none")  # what a crash forfeits (make_params)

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
class EnvParams:
    """Everything fixed during an episode: car, track, reference, rates, reward, limits."""

    vehicle: VehicleParams
    track: TrackData
    ref_speed_mps: jax.Array  # QSS reference on the track grid (N,)
    ref_time_s: jax.Array  # (N,)
    ref_lap_time_s: jax.Array
    start_speed_mps: jax.Array
    control_dt_s: jax.Array
    max_time_s: jax.Array  # truncation
    off_track_margin_m: jax.Array  # centre beyond an edge by more than this ends the episode
    crash_penalty_s: jax.Array  # extra penalty on termination off track / spun / non-finite
    start_noise: jax.Array  # (3,) half-ranges of (n [m], heading error [rad], speed fraction)
    max_lap_time_factor: jax.Array  # time limit / reference time to the finish
    num_substeps: int = dataclasses.field(metadata=dict(static=True))
    laps: int = dataclasses.field(metadata=dict(static=True))
    reward: str = dataclasses.field(metadata=dict(static=True))
    randomize_start: bool = dataclasses.field(metadata=dict(static=True))
    start: str = dataclasses.field(default="line", metadata=dict(static=True))
    crash_forfeit: str = dataclasses.field(default="to_go", metadata=dict(static=True))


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


MIN_CONTROL_HZ, MAX_CONTROL_HZ = 1.0, 1000.0  # agent action rate bounds [Hz]
MAX_PHYSICS_HZ = 20_000.0  # physics substep rate bound [Hz]
MAX_LAP_TIME_FACTOR = 100.0  # truncation at most this many reference laps
MAX_LAPS = 1000
# The time limit in control steps, at most: up to 2**22 steps a float32 clock still counts
# each step (its spacing there is half a step), and the limit's step is found by counting.
MAX_TIME_LIMIT_STEPS = 2**22


def _is_number(value) -> bool:
    """A real number that is not a bool (``True`` is an int to Python, never a rate or a speed)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


MAX_INSIDE_MARGIN_M = 3.0  # the most negative off_track_margin_m


def make_params(
    track,
    vehicle: VehicleParams | None = None,
    *,
    laps=1,
    start_speed_mps=None,
    control_hz=50.0,
    physics_hz=200.0,
    reward="qss_delta",
    randomize_start=False,
    max_lap_time_factor=2.0,
    off_track_margin_m=1.0,
    crash_penalty_s=5.0,
    start_noise=(0.5, 0.02, 0.03),
    profile=None,
    dtype=None,
    start="line",
    crash_forfeit="to_go",
    track_data=None,
) -> EnvParams:
    """Build :class:`EnvParams` for ``track`` (a :class:`f1_env.track.Track`).

    ``profile`` and ``track_data`` replace the QSS reference and the lookup arrays computed
    from ``track`` (:func:`make_params_set` passes those of a set of tracks on one grid
    size).

    ``off_track_margin_m``: the episode ends off track when the car's centre is more than
    this beyond an edge (1 m, the car's half width: the inner wheels still on the edge line);
    a negative margin keeps the centre that far inside (-1 m: the whole car on the road, the
    optimal lap's bound).

    ``start_speed_mps`` defaults to the track's standing speed (open tracks) or the QSS
    reference speed at s = 0 (closed tracks, a flying start).

    ``start="anywhere"`` (for training) starts each episode at a uniformly drawn progress
    ``s`` in [0, race length) at the QSS reference speed there, with a time limit of
    ``max_lap_time_factor`` x the reference time from there to the finish; ``"line"`` (the
    default, for evaluation) starts at s = 0.

    ``crash_forfeit`` sets what a crash forfeits under ``"qss_delta"``, besides
    ``crash_penalty_s``: ``"to_go"`` (default) the reference time still to go, so that no
    crash scores better than any finish; ``"gain"`` the time gained on the reference since
    the episode started (when positive), so that overspeeding into a crash gains nothing while
    the cost stays bounded (for training from a fresh policy, which the to-go forfeit of up
    to ~50 s teaches to crawl); ``"none"`` nothing. A completed lap's return is the
    same in every mode.
    """
    if start not in ("line", "anywhere"):
        raise ValueError(f"start = {start!r}: must be 'line' or 'anywhere'")
    if crash_forfeit not in CRASH_FORFEITS:
        raise ValueError(
            f"crash_forfeit = {crash_forfeit!r}: must be one of "
            f"{', '.join(map(repr, CRASH_FORFEITS))}"
        )
    vehicle = VehicleParams() if vehicle is None else vehicle
    vehicle = conditions.vehicle_on(track, vehicle)  # the track's air density, if it has one
    if reward not in ("qss_delta", "progress"):
        raise ValueError(f"reward = {reward!r}: must be 'qss_delta' or 'progress'")
    if not (
        isinstance(laps, (int, np.integer))
        and not isinstance(laps, (bool, np.bool_))
        and 1 <= laps <= MAX_LAPS
    ):
        raise ValueError(f"laps = {laps!r}: must be an integer in [1, {MAX_LAPS}]")
    if laps > 1 and not track.closed:
        raise ValueError(f"laps = {laps}: track {track.name!r} is open, so only 1 lap")
    if not isinstance(randomize_start, (bool, np.bool_)):
        raise ValueError(f"randomize_start = {randomize_start!r}: must be True or False")
    for name, value in (
        ("control_hz", control_hz),
        ("physics_hz", physics_hz),
        ("max_lap_time_factor", max_lap_time_factor),
    ):
        if not (_is_number(value) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} = {value!r}: must be a positive number")
    # Bounds that keep a step's cost and the float32 clock sane: at most 20 000 substeps.
    if not MIN_CONTROL_HZ <= control_hz <= MAX_CONTROL_HZ:
        raise ValueError(
            f"control_hz = {control_hz!r}: must be in [{MIN_CONTROL_HZ:g}, {MAX_CONTROL_HZ:g}] Hz"
        )
    if not physics_hz <= MAX_PHYSICS_HZ:
        raise ValueError(f"physics_hz = {physics_hz!r}: must be at most {MAX_PHYSICS_HZ:g} Hz")
    if not 1.0 <= max_lap_time_factor <= MAX_LAP_TIME_FACTOR:
        raise ValueError(
            f"max_lap_time_factor = {max_lap_time_factor!r}: must be in [1, "
            f"{MAX_LAP_TIME_FACTOR:g}]"
        )
    if not (
        _is_number(off_track_margin_m)
        and math.isfinite(off_track_margin_m)
        and off_track_margin_m >= -MAX_INSIDE_MARGIN_M
    ):
        raise ValueError(
            f"off_track_margin_m = {off_track_margin_m!r}: must be a number >= "
            f"{-MAX_INSIDE_MARGIN_M:g} (negative: the car's centre must stay that far inside "
            f"the edges)"
        )
    if not (
        _is_number(crash_penalty_s) and math.isfinite(crash_penalty_s) and crash_penalty_s >= 0
    ):
        raise ValueError(f"crash_penalty_s = {crash_penalty_s!r}: must be a number >= 0")
    noise = np.asarray(start_noise, dtype=object).ravel()
    if not (
        noise.size == 3
        and all(_is_number(x) and math.isfinite(x) and x >= 0 for x in noise)
        and noise[2] < 1
    ):
        raise ValueError(
            f"start_noise = {start_noise!r}: must be three numbers >= 0 (n [m], "
            f"heading error [rad], speed fraction < 1)"
        )
    ratio = physics_hz / control_hz
    num_substeps = int(round(ratio))
    if num_substeps < 1 or abs(ratio - num_substeps) > 1e-6 * ratio:
        raise ValueError(
            f"physics_hz = {physics_hz!r}: must be a whole multiple of control_hz = {control_hz!r}"
        )
    dtype = dtype or default_float()
    f = lambda x: device_array(x, dtype)
    profile = profile or qss.speed_profile(track, vehicle, dtype=dtype)
    if start_speed_mps is None:
        start_speed_mps = float(profile.speed_mps[0]) if track.closed else track.start_speed_mps
    if not (
        _is_number(start_speed_mps)
        and math.isfinite(start_speed_mps)
        and 0.0 <= start_speed_mps <= 120.0
    ):
        raise ValueError(f"start_speed_mps = {start_speed_mps!r}: must be in [0, 120] m/s")
    ref_lap = float(profile.lap_time_s)
    max_time_s = max_lap_time_factor * ref_lap * laps
    if not max_time_s <= MAX_TIME_LIMIT_STEPS / control_hz:
        raise ValueError(
            f"max_lap_time_factor x reference lap x laps = {max_lap_time_factor:g} x "
            f"{ref_lap:.6g} s x {laps} = {max_time_s:.6g} s: the time limit must be at most "
            f"{MAX_TIME_LIMIT_STEPS} control steps ({MAX_TIME_LIMIT_STEPS / control_hz:.6g} s); "
            "lower max_lap_time_factor or laps"
        )
    return EnvParams(
        vehicle=vehicle,
        track=TrackData.from_track(track, dtype) if track_data is None else track_data,
        ref_speed_mps=f(profile.speed_mps),
        ref_time_s=f(profile.time_s),
        ref_lap_time_s=f(ref_lap),
        start_speed_mps=f(start_speed_mps),
        control_dt_s=f(1.0 / control_hz),
        max_time_s=f(max_time_s),
        off_track_margin_m=f(off_track_margin_m),
        crash_penalty_s=f(crash_penalty_s),
        start_noise=f(start_noise),
        max_lap_time_factor=f(max_lap_time_factor),
        num_substeps=num_substeps,
        laps=int(laps),
        reward=reward,
        randomize_start=bool(randomize_start),
        start=start,
        crash_forfeit=crash_forfeit,
    )


def make_params_set(
    tracks, vehicle: VehicleParams | None = None, *, n_points=None, dtype=None, **options
) -> EnvParams:
    """:class:`EnvParams` of a set of tracks, stacked: every array has a leading axis of one
    entry per track, so that ``jax.vmap(step, (None, 0, 0, 0))`` runs env ``k`` on track
    ``k`` (see :func:`params_axis`).

    The tracks (all circuits, or all open) are resampled to grids of one size, ``n_points``
    (default: the largest track's), so that they stack; their QSS references are computed
    together on those grids in one vmapped program
    (:func:`f1_env.reference.qss.speed_profile_set`). ``options`` are those of
    :func:`make_params`, the same for every track.
    """
    tracks = list(tracks)
    if not tracks:
        raise ValueError("tracks: need at least one track")
    if len({t.closed for t in tracks}) != 1:
        raise ValueError("tracks: circuits and open tracks cannot share a set")
    for t in tracks:
        if getattr(t, "drs_zones", ()) or getattr(t, "air_density_kgpm3", None) is not None:
            raise ValueError(
                f"tracks: {t.name!r} has DRS zones or its own air density; a set of tracks "
                "shares one QSS computation on curvature alone, so its tracks must have "
                "neither (make one env per such track)"
            )
    n = max(t.s_m.size for t in tracks) if n_points is None else n_points
    if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 2):
        raise ValueError(f"n_points = {n_points!r}: must be an integer >= 2")
    vehicle = VehicleParams() if vehicle is None else vehicle
    dtype = dtype or default_float()
    datas = [
        td if td.curvature_1pm.shape[0] == n else trackdata.resample(td, int(n))
        for td in (TrackData.from_track(t, dtype) for t in tracks)
    ]
    closed = tracks[0].closed
    starts = None if closed else [t.start_speed_mps for t in tracks]
    profiles = qss.speed_profile_set(
        jnp.stack([d.curvature_1pm for d in datas]),
        jnp.stack([d.ds_m for d in datas]),
        vehicle,
        closed=closed,
        start_speeds_mps=starts,
    )
    params = [
        make_params(t, vehicle, dtype=dtype, track_data=d,
                    profile=jax.tree_util.tree_map(lambda x, k=k: x[k], profiles), **options)
        for k, (t, d) in enumerate(zip(tracks, datas))
    ]  # fmt: skip
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *params)


def params_axis(params: EnvParams):
    """0 for stacked params (:func:`make_params_set`, one entry per env), None for one
    track's: the ``in_axes`` of ``params`` in a ``vmap`` over envs."""
    return 0 if jnp.ndim(params.ref_lap_time_s) == 1 else None


def params_of(params: EnvParams, k: int) -> EnvParams:
    """Track ``k``'s params from stacked ones."""
    return jax.tree_util.tree_map(lambda x: x[k], params)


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
    veh0 = state.vehicle
    veh = dynamics.advance(
        veh0,
        steer,
        throttle,
        brake,
        params.vehicle,
        params.track,
        dt / params.num_substeps,
        params.num_substeps,
    )
    finite = _finite(veh)
    veh = jax.tree_util.tree_map(lambda new, old: jnp.where(finite, new, old), veh, veh0)

    s0, s1 = veh0.s_m, veh.s_m
    finish = race_length_m(params)
    moved = s1 - s0
    crossed = finite & (s1 >= finish)
    frac = jnp.where(
        crossed, jnp.clip((finish - s0) / jnp.where(moved > 0, moved, 1.0), 0.0, 1.0), 1.0
    )
    t0 = state.time_s
    t1 = t0 + frac * dt
    s_end = jnp.where(crossed, finish, s1)

    # Sector splits: boundaries at k * L / NUM_SECTORS, times interpolated within the step. The
    # last boundary is the finish itself: finish * N / N need not round back to finish, and
    # progress stops at finish, so a rounded-up last boundary would never be reached.
    n_splits = params.laps * NUM_SECTORS
    bounds = finish * jnp.arange(1, n_splits + 1) / n_splits
    bounds = jnp.where(jnp.arange(n_splits) == n_splits - 1, finish, bounds)
    hit = (s0 < bounds) & (s_end >= bounds) & (state.split_times_s < 0) & finite
    t_hit = t0 + dt * jnp.clip((bounds - s0) / jnp.where(moved > 0, moved, 1.0), 0.0, 1.0)
    t_hit = jnp.where(bounds >= finish, t1, t_hit)
    splits = jnp.where(hit, t_hit, state.split_times_s)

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
        parts = {"reward_ref_time": gained, "reward_time": spent, "reward_crash": penalty}
    else:
        penalty = jnp.where(crash, -params.crash_penalty_s, 0.0)
        parts = {"reward_progress": (s_end - s0) / 100.0, "reward_crash": penalty}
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
    return observation(new, params), new, reward, terminated, truncated, info


reset_jit = jax.jit(reset)
step_jit = jax.jit(step)
