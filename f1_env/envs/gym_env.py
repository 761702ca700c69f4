"""The Gymnasium adapter over the functional core: ``F1Lap-v0`` (one car; the batched env is
:mod:`f1_env.envs.vector_env`), and the helpers both adapters share."""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import os
import sys
from typing import Any

import gymnasium as gym
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from gymnasium.vector import AsyncVectorEnv

from f1_env._registration import register_envs  # noqa: F401  (its old home)
from f1_env.accel import few_kernels
from f1_env.envs import core
from f1_env.envs.simulate import lap_results
from f1_env.physics.params import VehicleParams
from f1_env.track import builtin as tracks
from f1_env.track import data as trackdata
from f1_env.track.geometry import Track
from f1_env.util import jax_runtime

# Scalars returned by the jitted step in one array (one device-to-host copy per step).
_PACK = (
    "reward",
    "terminated",
    "truncated",
    "reason",
    "time_s",
    "s_m",
    "speed_mps",
    "ax_mps2",
    "ay_mps2",
    "engine_rpm",
    "gear",
    "steer_rad",
    "throttle",
    "brake",
    "slip_ratio_rear",
)


def _resolve_track(track) -> Track:
    if isinstance(track, Track):
        return track
    if isinstance(track, str):
        return tracks.get(track)
    raise ValueError(
        f"track = {track!r}: pass a built-in name ({tracks.known_text()}) or an f1_env.Track"
    )


RANDOM_POOL = "random"  # track="random": the procedural circuits random_0 ... random_{n-1}
RANDOM_POOL_SIZE = 32  # their number unless track_pool says


def _resolve_pool(track, track_pool=None) -> list[Track]:
    """The tracks an env draws from: ``[track]`` for one track (a name or a Track), or a pool:
    a list or tuple of names and Tracks, or ``"random"``, the procedural circuits
    ``random_0 ... random_{track_pool - 1}``."""
    if track_pool is not None:
        if not (
            isinstance(track_pool, (int, np.integer))
            and not isinstance(track_pool, (bool, np.bool_))
            and track_pool >= 1
        ):
            raise ValueError(f"track_pool = {track_pool!r}: must be an integer >= 1")
        if not (isinstance(track, str) and track == RANDOM_POOL):
            raise ValueError(
                f"track_pool = {track_pool!r}: only with track={RANDOM_POOL!r} (the pool of "
                f"procedural circuits random_0 ... random_<track_pool - 1>), got track = "
                f"{track!r}"
            )
    if isinstance(track, str) and track == RANDOM_POOL:
        n = RANDOM_POOL_SIZE if track_pool is None else int(track_pool)
        track = [f"{tracks.RANDOM_PREFIX}{i}" for i in range(n)]
    if not isinstance(track, (list, tuple)):
        return [_resolve_track(track)]
    if not track:
        raise ValueError(
            f"track = {track!r}: a pool needs at least one track (built-in names or "
            f"f1_env.Track objects)"
        )
    pool = []
    for i, item in enumerate(track):
        if not isinstance(item, Track) and not tracks.is_known(item):
            raise ValueError(
                f"track[{i}] = {item!r}: unknown track; a pool holds built-in names "
                f"({tracks.known_text()}) or f1_env.Track objects"
            )
        pool.append(_resolve_track(item))
    if len({t.closed for t in pool}) > 1:
        kind = lambda closed: ", ".join(t.name for t in pool if t.closed == closed)
        raise ValueError(
            f"track: a pool cannot mix circuits ({kind(True)}) and open tracks ({kind(False)})"
        )
    return pool


def _is_plain_action(action) -> bool:
    """Whether ``action`` is a finite float32 array of shape (3,), the action space's own
    type: checked in a fraction of the general path's time."""
    if type(action) is not np.ndarray or action.dtype != np.float32 or action.shape != (3,):
        return False
    a0, a1, a2 = action.tolist()
    return math.isfinite(a0) and math.isfinite(a1) and math.isfinite(a2)


def _check_action(action, batch: int | None = None) -> np.ndarray:
    """The action as float32 of shape (3,) (or (batch, 3)), clipped to [-1, 1].

    Finiteness is judged on the values as given (1e300 is finite, and clipped like 4.0)
    before the cast to float32, where it would overflow to inf.
    """
    if batch is None and _is_plain_action(action):
        return action.copy()  # the jitted step clips it, as below
    shape = (3,) if batch is None else (batch, 3)
    try:
        raw = np.asarray(action)
    except (TypeError, ValueError):
        raise ValueError(f"action must be numeric with shape {shape}, got {action!r}") from None
    if raw.dtype.kind not in "fiub":
        raise ValueError(f"action must be a float array, got dtype {raw.dtype}")
    if raw.shape != shape:
        raise ValueError(
            f"action must have shape {shape} (steer, throttle, brake), got {raw.shape}"
        )
    a = raw.astype(np.float64)
    bad = ~np.isfinite(a)
    if bad.any():
        if batch is None:
            raise ValueError(f"action must be finite, got {a.tolist()}")
        i = int(np.flatnonzero(bad.any(axis=1))[0])
        raise ValueError(
            f"action must be finite, got {a[i].tolist()} for env {i} "
            f"({int(bad.any(axis=1).sum())} envs)"
        )
    return np.clip(a, -1.0, 1.0).astype(np.float32)


def _truncation_step(env_params) -> int:
    """The step on which the time limit truncates an episode from the line start: the first
    ``k`` with ``k * dt >= max_time_s``, accumulated in the env's float precision as
    :func:`f1_env.envs.core.step` does."""
    dt = np.asarray(env_params.control_dt_s)
    limit = np.asarray(env_params.max_time_s)
    n = int(math.ceil(float(limit) / float(dt))) + 8
    clock = np.cumsum(np.full(n, dt, dtype=dt.dtype), dtype=dt.dtype)  # sequential sums
    return int(np.argmax(clock >= limit)) + 1


# JAX is multithreaded: a process forked after JAX started deadlocks in its first JAX call.
_FORKED_AFTER_JAX = False
_FORK_FIX = (
    "use gymnasium.make_vec(..., vectorization_mode='vector_entry_point') (one batched "
    "JAX step, the fastest), or vectorization_mode='async' with "
    "vector_kwargs={'context': 'spawn'} (or 'forkserver')"
)


def _mark_fork_child():
    global _FORKED_AFTER_JAX
    from jax._src import xla_bridge

    _FORKED_AFTER_JAX = xla_bridge.backends_are_initialized()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_mark_fork_child)


def _refuse_forked_jax():
    """Fail at once where the env would deadlock: in a process forked after JAX started, or
    while ``AsyncVectorEnv`` builds its probe env before forking its workers."""
    if _FORKED_AFTER_JAX:
        raise RuntimeError(
            f"F1Lap-v0 cannot run in a process forked after JAX started (it "
            f"would deadlock): {_FORK_FIX}"
        )
    frame = sys._getframe(1)
    for _ in range(16):
        frame = frame.f_back
        if frame is None:
            return
        owner = frame.f_locals.get("self") if frame.f_code.co_name == "__init__" else None
        if isinstance(owner, AsyncVectorEnv):
            if multiprocessing.get_context(owner.context).get_start_method() == "fork":
                raise ValueError(
                    f"F1Lap-v0 cannot run in AsyncVectorEnv workers started by "
                    f"fork (JAX is multithreaded: they would deadlock): {_FORK_FIX}"
                )
            return


def _key_data(rng) -> np.ndarray:
    """The raw data of ``jax.random.PRNGKey(seed)`` for a seed drawn from ``rng`` (numpy only:
    building keys eagerly with JAX costs ~0.1 ms each, many per batched step)."""
    return np.array([0, int(rng.integers(2**31 - 1))], dtype=np.uint32)


def seed_key(seed: int) -> np.ndarray:
    """The reset key of ``reset(seed=seed)``: the data of ``jax.random.PRNGKey(seed)`` (for
    ``seed < 2**32``; larger seeds are taken modulo ``2**32``), so that a seeded reset starts
    where :func:`f1_env.envs.core.reset` with that key does (``simulate_lap(seed=...)``, the
    gymnax adapter, the JAX trainers' evaluations)."""
    return np.array([0, int(seed) % 2**32], dtype=np.uint32)


def _env_kwargs(
    track,
    laps,
    start_speed_mps,
    control_hz,
    physics_hz,
    reward,
    randomize_start,
    max_lap_time_factor,
    params,
    start="line",
    crash_forfeit="to_go",
    track_pool=None,
):
    """(tracks, vehicle params, env params): one track's params, or for a pool of two or more
    tracks their params stacked on one grid size (:func:`f1_env.envs.core.make_params_set`)."""
    pool = _resolve_pool(track, track_pool)
    params = VehicleParams() if params is None else params
    if not isinstance(params, VehicleParams):
        raise ValueError(f"params must be an f1_env.VehicleParams, got {type(params).__name__}")
    options = dict(
        laps=laps,
        start_speed_mps=start_speed_mps,
        control_hz=control_hz,
        physics_hz=physics_hz,
        reward=reward,
        randomize_start=randomize_start,
        max_lap_time_factor=max_lap_time_factor,
        start=start,
        crash_forfeit=crash_forfeit,
    )
    if len(pool) == 1:
        return pool, params, core.make_params(pool[0], params, **options)
    n = max(t.s_m.size for t in pool)
    return pool, params, core.make_params_set(pool, params, n_points=n, **options)


def _pool_params(stacked) -> list[core.EnvParams]:
    """Each track's params of stacked ones, host-side (numpy leaves)."""
    host = jax.device_get(stacked)
    return [core.params_of(host, k) for k in range(len(host.ref_lap_time_s))]


class _Flat:
    """One float array <-> EnvState. Every jitted call takes and returns one buffer: with
    XLA on the CPU each extra buffer costs about as much as the physics of a step."""

    def __init__(self, env_params):
        _, state = core.reset(jax.random.PRNGKey(0), env_params)
        flat, self._unravel = jax.flatten_util.ravel_pytree(state)
        self.size = flat.shape[0]
        # Where each top-level field of EnvState lies in the vector (ravel_pytree's order).
        self._slices, start = {}, 0
        for path, leaf in jax.tree_util.tree_flatten_with_path(state)[0]:
            size = int(np.size(leaf))
            name = path[0].name
            first = self._slices.get(name, slice(start, start))
            self._slices[name] = slice(first.start, start + size)
            start += size

    def field(self, flat, name: str) -> np.ndarray:
        """One top-level field of the state in a (host) vector, as numpy, no JAX call: the
        episode's end reads its splits and reason so, at every episode end."""
        return np.asarray(flat)[self._slices[name]]

    def pack(self, state):
        return jax.flatten_util.ravel_pytree(state)[0]

    def unpack(self, flat):
        return self._unravel(flat)


def _packed_step(env_params, flat: _Flat):
    """(state vector, action) -> one vector [obs | state | _PACK scalars | reward parts]."""

    def fn(state_vec, action):
        state = flat.unpack(state_vec)
        obs, state, reward, term, trunc, info = core.step(None, state, action, env_params)
        vals = dict(info, reward=reward, terminated=term, truncated=trunc)
        pack = jnp.stack([jnp.asarray(vals[k], obs.dtype) for k in _PACK])
        parts = jnp.stack([info[k] for k in sorted(info) if k.startswith("reward_")])
        return jnp.concatenate(
            [obs, flat.pack(state).astype(obs.dtype), pack, parts.astype(obs.dtype)]
        )

    return fn


def _packed_reset(env_params, flat: _Flat):
    def fn(key):
        obs, state = core.reset(key, env_params)
        return jnp.concatenate([obs, flat.pack(state).astype(obs.dtype)])

    return fn


def _one_env_params(env_params):
    """``env_params`` with the track's and the reference's lookup arrays held in chunks of
    512 bytes (:class:`f1_env.track.data.ChunkedArray`), for one env's jitted step: no
    buffer of the program is then over 512 bytes, and XLA's CPU runtime runs its ~330
    kernels one after another on the calling thread instead of handing them between the
    threads of its pool (``benchmarks/step_profile.py``). The values looked up are the
    same; the batched paths keep the plain arrays (each lookup reads every chunk)."""
    chunk = trackdata.ChunkedArray.of
    return dataclasses.replace(
        env_params,
        track=trackdata.chunked(env_params.track),
        ref_speed_mps=chunk(env_params.ref_speed_mps),
        ref_time_s=chunk(env_params.ref_time_s),
    )


STEP_BACKENDS = ("auto", "numba", "xla")


def _numba_step(env_params, flat: _Flat, required: bool):
    """One env's packed step compiled by :mod:`f1_env.accel.jaxpr_numba` from the same JAX
    program (one machine-code function instead of XLA's few hundred kernels), or ``None``
    when Numba is missing or the program has an operation it cannot write (unless
    ``required``: then the error)."""
    try:
        from f1_env.accel import jaxpr_numba

        return jaxpr_numba.compile_numba(
            _packed_step(env_params, flat),
            np.zeros(flat.size, np.float32),
            np.zeros(3, np.float32),
        )
    except ImportError as err:
        if required:
            raise gym.error.DependencyNotInstalled(
                f"step_backend = 'numba' needs numba: pip install numba ({err})"
            ) from None
    except NotImplementedError:
        if required:
            raise
    except Exception as err:  # Numba could not compile what was written: keep XLA's step
        from numba.core.errors import NumbaError

        if required or not isinstance(err, NumbaError):
            raise
        gym.logger.warn(
            f"step_backend='auto': the Numba kernel did not compile ({type(err).__name__}); "
            "stepping with XLA"
        )
    return None


def _pooled(stacked, flat: _Flat):
    """The packed (step, reset) of a pool: ``_packed_step`` / ``_packed_reset`` with the track
    index ``k`` as a last argument, taking track ``k``'s params of ``stacked`` inside the
    program (one compiled program for every track of the pool)."""

    def step(state_vec, action, k):
        return _packed_step(core.params_of(stacked, k), flat)(state_vec, action)

    def reset(key, k):
        return _packed_reset(core.params_of(stacked, k), flat)(key)

    return step, reset


NON_FINITE_ERROR = (
    "the physics state became non-finite (NaN/inf); the episode was ended and the last finite "
    "state kept"
)


def _episode_info(split_times_s, reason_code, env_params) -> dict[str, Any]:
    """End-of-episode info from the sector split times and the termination reason."""
    laps_t, sectors = lap_results(np.asarray(split_times_s), env_params.laps)
    reason = core.REASONS[int(reason_code)]
    completed = reason == "lap_completed"
    info = {
        "lap_completed": completed,
        "lap_time_s": laps_t[0] if completed and laps_t else None,
        "lap_times_s": laps_t,
        "sector_times_s": sectors,
        "qss_lap_time_s": float(env_params.ref_lap_time_s),
    }
    if reason == "non_finite":
        info["error"] = NON_FINITE_ERROR
    return info


class F1LapEnv(gym.Env):
    """F1Lap-v0: drive a 2022-era Formula 1 car around a track against the QSS reference.

    A dynamic bicycle model (Pacejka tyres with a friction ellipse, aero downforce and drag,
    engine map with a 7-speed gearbox, brakes with bias) in track coordinates. Physics is pure
    JAX (:mod:`f1_env.envs.core`); this class owns the key and the state and calls one jitted step.

    ## Action Space
    ``Box(-1, 1, (3,), float32)``; values outside [-1, 1] are clipped.

    | index | action   | mapping                                   | unit |
    |-------|----------|-------------------------------------------|------|
    | 0     | steer    | ``a * 20 deg`` road-wheel angle command, reached at <= 120 deg/s | rad |
    | 1     | throttle | ``(a + 1) / 2`` in [0, 1]                 | -    |
    | 2     | brake    | ``(a + 1) / 2`` in [0, 1]; 1 = 10.3 kN m total, split 58/42 F/R | - |

    ## Observation Space
    ``Box(-10, 10, (34,), float32)``, physical value / scale (clipped at +-10):

    | index | observation | scale |
    |-------|-------------|-------|
    | 0 | body longitudinal velocity vx [m/s] | 100 |
    | 1 | body lateral velocity vy [m/s] | 10 |
    | 2 | yaw rate [rad/s] | 2 |
    | 3 | lateral offset n from the centreline [m], left + | 6 |
    | 4 | heading error to the centreline [rad] | pi/4 |
    | 5, 6 | distance to the left / right track edge [m] | 6 |
    | 7-17 | centreline curvature [1/m] at 0, 10, 20, 35, 50, 75, 100, 150, 200, 250, 300 m | 1/25 |
    | 18 | rear slip ratio [-] | 0.2 |
    | 19 | gear (1st..7th -> -1..1) | - |
    | 20 | engine speed [rpm] | 2/15000, offset -1 |
    | 21 | road-wheel steer angle [rad] | 20 deg |
    | 22-24 | previous action (steer, throttle, brake) | 1 |
    | 25-33 | QSS reference speed at 0, 2, 5, 10, 25, 50, 100, 200, 300 m ahead [m/s] | 100 |

    ## Rewards
    ``reward="qss_delta"`` (default): per step ``t_ref(s_new) - t_ref(s_old) - dt``, the time
    gained on the QSS reference, where ``t_ref(s)`` is the reference time at progress ``s``
    and the finish is interpolated within the step; over a completed lap the return is exactly
    the QSS reference lap time minus the lap time. ``reward="progress"``: metres gained / 100.
    Termination off track, spun or non-finite adds a penalty (``reward_crash``): under
    ``"qss_delta"`` minus the reference time still to go to the finish minus 5 s, so that a
    crash late in the lap scores better than an early one (for a car faster than half the
    reference pace) and a crash scores worse than finishing up to twice the forfeited
    reference time (+5 s) later; under ``"progress"`` minus 5. With ``crash_forfeit="gain"``
    the crash forfeits instead the time gained on the reference since the episode began (when
    positive), and with ``"none"`` nothing: bounded crash costs, for training from a fresh
    policy (a completed lap's return is the same in every mode). The parts are in ``info``
    (``reward_ref_time``, ``reward_time``, ``reward_crash`` / ``reward_progress``) and sum to
    the reward.

    ## Starting State
    At s = 0 on the centreline, heading along it, wheels rolling, in the gear the shift schedule
    holds. Open tracks start at the track's standing speed (``seed_sector``: 60 m/s); closed
    tracks start flying at the QSS reference speed. ``randomize_start=True`` draws a uniform
    lateral offset within +-0.5 m, heading error within +-0.02 rad and a speed up to 3 % lower,
    from the reset's key: ``reset(seed=s)`` uses ``jax.random.PRNGKey(s)`` (the functional
    core's ``reset(PRNGKey(s), params)`` starts there too), later resets keys drawn from
    the env's ``np_random``. ``start="anywhere"`` (for training) starts at
    a uniformly drawn progress ``s`` at the QSS reference speed there (perturbed the same way
    when ``randomize_start``), with the time limit counted from there to the finish; lap and
    sector times are then those of the part driven.

    ## Episode End
    Terminated when the lap(s) are completed (``info["reason"] == "lap_completed"``), when the
    car's centre is more than 1 m beyond a track edge (``"off_track"``), when it has spun
    (heading error beyond 90 deg or going backwards, ``"spun"``), or when the physics became
    non-finite (``"non_finite"``, with ``info["error"]``). Truncated at
    ``max_lap_time_factor`` x the QSS lap time x laps (``"time_limit"``). At the end ``info``
    holds ``lap_completed``, ``lap_time_s`` (None unless completed), ``lap_times_s``,
    ``sector_times_s`` (three equal-length sectors per lap) and ``qss_lap_time_s``.

    ## Arguments
    ``gymnasium.make("F1Lap-v0", track="seed_sector", laps=1, start_speed_mps=None,
    control_hz=50.0, physics_hz=200.0, reward="qss_delta", randomize_start=False,
    max_lap_time_factor=2.0, params=None, render_mode=None, start="line",
    crash_forfeit="to_go", track_pool=None)``

    * ``track``: a built-in name (``f1_env.track.builtin.all_names()``, or ``"random_<seed>"`` for
      the procedural circuit of that seed) or an :class:`f1_env.Track`; or a pool, for
      training across tracks: a list or tuple of those (all circuits or all open), or
      ``"random"``, the procedural circuits ``random_0 ... random_<track_pool - 1>``. Every
      ``reset()`` draws a track of the pool uniformly with the env's ``np_random`` (so
      ``reset(seed=s)`` repeats it); ``self.track`` and ``self.env_params`` are then that
      track's, reset's ``info["track"]`` names it, ``qss_lap_time_s`` is its reference lap
      and ``pool_names`` lists the pool. The pool's tracks are resampled to one grid size
      (the largest track's, :func:`f1_env.envs.core.make_params_set`) and run one compiled
      program; ``spec.max_episode_steps`` is the pool's longest limit. A pool of one track is
      that track alone.
    * ``track_pool``: the number of procedural circuits of ``track="random"`` (an integer
      >= 1, default 32); only with ``track="random"``.
    * ``laps``: laps per episode (closed tracks only).
    * ``start_speed_mps``: override the start speed [m/s].
    * ``control_hz``, ``physics_hz``: action rate in [1, 1000] Hz and physics substep rate up
      to 20 kHz; ``physics_hz`` must be a whole multiple of ``control_hz``.
    * ``max_lap_time_factor``: the time limit in QSS lap times, in [1, 100];
      ``spec.max_episode_steps`` is that limit in steps.
    * ``params``: an :class:`f1_env.VehicleParams` (default: the 2022-era car).
    * ``start``: ``"line"`` (s = 0) or ``"anywhere"`` (see Starting State).
    * ``crash_forfeit``: ``"to_go"``, ``"gain"`` or ``"none"`` (see Rewards).
    * ``render_mode``: ``"rgb_array"`` (MuJoCo chase camera, 640x480) or None;
      ``metadata["render_fps"]`` is ``control_hz``, so recorded frames play in real time.
    * ``step_backend``: what runs the step. ``"auto"`` (default): one machine-code function
      compiled by Numba from the step's jaxpr (:mod:`f1_env.accel.jaxpr_numba`; about 7x
      XLA's step here), or XLA where that cannot be written (a pool of tracks, an operation
      it does not know). ``"numba"`` requires the Numba kernel, ``"xla"`` keeps XLA's.
      ``env.unwrapped.step_backend`` says which one runs. Both run the same JAX program and
      agree to float32 rounding; the first env of a track and car compiles its kernel in
      about 20-40 s, kept on disk for later processes (``F1LAP_NUMBA_CACHE``).

    JAX's CPU dispatch: constructing the env asks JAX to run CPU computations inline on the
    calling thread (``jax.config`` ``jax_cpu_enable_async_dispatch = False``, which JAX reads
    once, when its CPU backend starts: it takes effect if no JAX computation ran before in
    the process), since the env's reset and XLA step are tiny programs waited for at once
    (``step_backend="xla"`` runs about twice as fast so). ``F1LAP_CPU_ASYNC_DISPATCH=1``
    keeps JAX's asynchronous dispatch (:mod:`f1_env.util.jax_runtime`). Importing
    :mod:`f1_env` changes no JAX setting.

    Gymnasium 1.x has no plugin entry points: ``gymnasium.make("F1Lap-v0")`` needs
    ``import f1_env`` first, and tools that take only an env id can pass the module-prefixed id
    ``"f1_env:F1Lap-v0"``, which imports it. The batched version, :class:`F1LapVectorEnv`, is
    ``gymnasium.make_vec("F1Lap-v0", num_envs)``.

    ## Version History
    * v0: initial version. Changed since, with the dynamics, the observation (of a car with
      more than one gear) and the reward as they were:

      * the last sector boundary is the finish itself, so every completed lap reports its lap
        time and all its sector times (on some track lengths float32 rounding lost them);
      * a one-gear car observes gear -1 (was NaN);
      * ``metadata["render_fps"]`` is the control rate (was 30) and ``spec.max_episode_steps``
        the internal time limit in steps (was None);
      * the batched env autoresets ``NEXT_STEP`` by default, as Gymnasium's own vector envs
        (it was ``SAME_STEP`` only, now ``autoreset_mode=AutoresetMode.SAME_STEP``); its
        ``info`` is Gymnasium's dict of arrays with ``_key`` masks, ``final_info`` included
        (was an object array of dicts); it takes ``max_episode_steps``, and ``reset()`` after
        ``reset(seed=s)`` continues the seeded streams (it drew fresh ones);
      * bad arguments (bools as numbers, unbounded rates and time limits, bad seeds, actions
        beyond float32) are a ``ValueError`` naming the argument;
      * new options for training, off by default: ``start="anywhere"`` and
        ``crash_forfeit="gain"`` / ``"none"``.
      * ``core.make_params(off_track_margin_m=...)`` may be negative (the car's centre must
        stay that far inside the edges; -1 m keeps the whole car on the road, the optimal
        lap's bound); the default stays 1 m.
      * new option, off by default: ``track`` may be a pool of tracks (a list, or
        ``"random"`` with ``track_pool``), one drawn at every reset.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50.0}  # per env: control_hz

    def __init__(
        self,
        track="seed_sector",
        laps=1,
        start_speed_mps=None,
        control_hz=50.0,
        physics_hz=200.0,
        reward="qss_delta",
        randomize_start=False,
        max_lap_time_factor=2.0,
        params=None,
        render_mode=None,
        start="line",
        crash_forfeit="to_go",
        track_pool=None,
        step_backend="auto",
    ):
        _refuse_forked_jax()
        jax_runtime.run_inline()  # before the first JAX computation: see the class docstring
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r}: must be 'rgb_array' or None")
        if step_backend not in STEP_BACKENDS:
            raise ValueError(
                f"step_backend = {step_backend!r}: must be one of {', '.join(STEP_BACKENDS)}"
            )
        self._backend_choice = step_backend
        self._pool, self.params, env_params = _env_kwargs(
            track,
            laps,
            start_speed_mps,
            control_hz,
            physics_hz,
            reward,
            randomize_start,
            max_lap_time_factor,
            params,
            start,
            crash_forfeit,
            track_pool,
        )
        self.pool_names = [t.name for t in self._pool]
        # A pool: its stacked params (device) and each track's (host); the current track is
        # drawn at every reset (pool track 0 until then).
        self._stacked = env_params if len(self._pool) > 1 else None
        self._pool_params = None if self._stacked is None else _pool_params(env_params)
        self._k = 0
        self.track = self._pool[0]
        self.env_params = env_params if self._stacked is None else self._pool_params[0]
        self.metadata = dict(self.metadata, render_fps=float(control_hz))  # frames in real time
        self.max_episode_steps = max(map(_truncation_step, self._pool_params or [env_params]))
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Box(
            -core.OBS_BOUND, core.OBS_BOUND, (core.OBS_SIZE,), np.float32
        )
        self._reward_names = sorted(k for k in self._info_keys() if k.startswith("reward_"))
        # The info entries of a step, in the order the packed step writes them.
        self._info_names = (*_PACK[3:], *self._reward_names)
        self._qss_lap = float(self.env_params.ref_lap_time_s)
        self._build()
        self._state = None
        self._done = False
        self._scene = None
        self._trail: list[tuple[float, float]] = []

    def _info_keys(self):
        _, state = jax.eval_shape(core.reset, jax.random.PRNGKey(0), self.env_params)
        out = jax.eval_shape(core.step, None, state, jnp.zeros(3), self.env_params)
        return out[5].keys()

    def _build(self):
        if self._stacked is not None:  # a pool: one program for all its tracks
            if self._backend_choice == "numba":
                raise ValueError(
                    "step_backend = 'numba': a pool of tracks steps with XLA only "
                    "(step_backend='auto' or 'xla')"
                )
            self._flat = _Flat(self._pool_params[0])
            step, reset = _pooled(self._stacked, self._flat)
            self._reset_fn, self._step_fn = jax.jit(reset), jax.jit(few_kernels(step))
            self.step_backend = "xla"
            return
        ep = self.env_params
        self._flat = _Flat(ep)
        one = _one_env_params(ep)
        self._reset_fn = jax.jit(_packed_reset(one, self._flat))
        if self._backend_choice != "xla":
            self._step_fn = _numba_step(ep, self._flat, self._backend_choice == "numba")
            if self._step_fn is not None:
                self.step_backend = "numba"
                return
        # The step's float32 divides, square roots and loop carry in forms XLA fuses into
        # fewer kernels (f1_env/accel/xla_kernels.py): one env's step is kernel-bound.
        self._step_fn = jax.jit(few_kernels(_packed_step(one, self._flat)))
        self.step_backend = "xla"

    def _track_arg(self) -> tuple:
        """The jitted functions' last arguments: the current track's index for a pool."""
        return () if self._stacked is None else (np.int32(self._k),)

    @property
    def spec(self) -> EnvSpec | None:
        """The registration spec; its ``max_episode_steps`` is the internal time limit in steps
        unless ``gymnasium.make(..., max_episode_steps=)`` set a (TimeLimit) limit of its own."""
        spec = self.__dict__.get("_spec")
        if spec is not None and spec.max_episode_steps is None:
            spec = dataclasses.replace(spec, max_episode_steps=self.max_episode_steps)
        return spec

    @spec.setter
    def spec(self, value: EnvSpec | None):
        self.__dict__["_spec"] = value

    @property
    def state(self) -> core.EnvState | None:
        """The functional-core state of the running episode (None before reset)."""
        return None if self._state is None else self._flat.unpack(jnp.asarray(self._state))

    # Pickling and deepcopy: drop the compiled functions and the renderer, rebuild them.
    def __getstate__(self):
        d = dict(self.__dict__)
        for k in ("_reset_fn", "_step_fn", "_scene", "_flat"):
            d.pop(k, None)
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._scene = None
        self._build()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if self._stacked is not None:  # a pool: draw the track (before the key)
            k = int(self.np_random.integers(len(self._pool)))
            if k != self._k and self._scene is not None:  # the scene shows one track
                self._scene.close()
                self._scene = None
            self._k, self.track, self.env_params = k, self._pool[k], self._pool_params[k]
            self._qss_lap = float(self.env_params.ref_lap_time_s)
        key = _key_data(self.np_random)  # drawn on every reset: later streams stay the same
        if seed is not None:
            key = seed_key(seed)
        out = np.asarray(self._reset_fn(key, *self._track_arg()))
        self._state = out[core.OBS_SIZE :]
        self._done = False
        self._trail = []
        info = {"qss_lap_time_s": self._qss_lap}
        if self._stacked is not None:
            info["track"] = self.track.name
        return out[: core.OBS_SIZE].astype(np.float32), info

    def step(self, action):
        if self._state is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if self._done:
            raise gym.error.ResetNeeded("the episode has ended; call reset() before step()")
        a = _check_action(action)
        out = np.asarray(self._step_fn(self._state, a, *self._track_arg()))
        state_end = core.OBS_SIZE + self._flat.size
        obs, self._state = out[: core.OBS_SIZE], out[core.OBS_SIZE : state_end]
        # The _PACK scalars and the reward parts, as Python floats (one conversion).
        reward, term, trunc, *rest = out[state_end:].tolist()
        terminated, truncated = term != 0.0, trunc != 0.0
        info = dict(zip(self._info_names, rest))
        info["gear"] = int(info["gear"])
        info["reason"] = core.REASONS[int(info["reason"])]
        if terminated or truncated:
            self._done = True
            splits = self._flat.field(self._state, "split_times_s")
            reason = int(self._flat.field(self._state, "reason")[0])
            info.update(_episode_info(splits, reason, self.env_params))
        return obs.astype(np.float32), reward, terminated, truncated, info

    def world_pose(self):
        """(x, y, yaw, steer) of the car in world coordinates [m, m, rad, rad]."""
        v = jax.device_get(self.state.vehicle)
        x, y, yaw = self.track.to_world(
            float(max(v.s_m, 0.0)), float(v.n_m), float(v.heading_error_rad)
        )
        return x, y, yaw, float(v.steer_rad)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        if self._state is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        try:
            from f1_env.viz.render import TrackScene
        except ModuleNotFoundError as err:
            raise gym.error.DependencyNotInstalled(
                f"rendering needs the 'render' extra: pip install 'f1lap[render]' ({err})"
            ) from None

        if self._scene is None:
            self._scene = TrackScene(self.track)
        x, y, yaw, steer = self.world_pose()
        self._trail.append((x, y))
        state = jax.device_get(self.state)
        v = state.vehicle
        overlay = {
            "time": f"{float(state.time_s):6.2f} s",
            "speed": f"{3.6 * float(np.hypot(v.vx_mps, v.vy_mps)):5.0f} km/h",
            "gear": f"{int(v.gear) + 1}",
        }
        return self._scene.frame(
            x, y, yaw, steer, trail_xy=np.asarray(self._trail), overlay=overlay
        )

    def close(self):
        if self._scene is not None:
            self._scene.close()
            self._scene = None


def _reward_names(env_params) -> list[str]:
    return (
        ["reward_crash", "reward_ref_time", "reward_time"]
        if (env_params.reward == "qss_delta")
        else ["reward_crash", "reward_progress"]
    )
