"""The env's params: :class:`EnvParams` (everything fixed during an episode) and their
building and checks, for one track (:func:`make_params`) and for a set of tracks stacked
(:func:`make_params_set`). :mod:`f1_env.envs.core` re-exports these names."""

from __future__ import annotations

import dataclasses
import math
import numbers

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.physics.params import VehicleParams
from f1_env.reference import qss
from f1_env.track import conditions
from f1_env.track import data as trackdata
from f1_env.track.data import TrackData
from f1_env.util.arrays import default_float, device_array

CRASH_FORFEITS = ("to_go", "gain", "none")  # what a crash forfeits (make_params)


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
    num_substeps = _check_options(
        track, laps, control_hz, physics_hz, reward, randomize_start, max_lap_time_factor,
        off_track_margin_m, crash_penalty_s, start_noise,
    )  # fmt: skip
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


def _check_options(
    track, laps, control_hz, physics_hz, reward, randomize_start, max_lap_time_factor,
    off_track_margin_m, crash_penalty_s, start_noise,
) -> int:  # fmt: skip
    """:func:`make_params`' checks of its options (a ValueError names the argument); returns
    the physics substeps per control step."""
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
    return num_substeps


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
