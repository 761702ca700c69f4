"""The env's arguments resolved and checked, shared by the Gymnasium, vector and gymnax
adapters: the track or pool of tracks, the vehicle and env params, the action, the reset keys
and the time limit in steps."""

from __future__ import annotations

import dataclasses
import inspect
import math
from typing import Any

import jax
import numpy as np

from f1_env.envs import core
from f1_env.physics.params import VehicleParams
from f1_env.track import builtin as tracks
from f1_env.track.geometry import Track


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


def check_action(action, batch: int | None = None) -> np.ndarray:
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


def truncation_step(env_params) -> int:
    """The step on which the time limit truncates an episode from the line start: the first
    ``k`` with ``k * dt >= max_time_s``, accumulated in the env's float precision as
    :func:`f1_env.envs.core.step` does."""
    dt = np.asarray(env_params.control_dt_s)
    limit = np.asarray(env_params.max_time_s)
    steps = float(limit) / float(dt)
    if not steps <= core.MAX_TIME_LIMIT_STEPS:  # counted below, one float per step
        raise ValueError(
            f"max_time_s = {float(limit):g} s: more than {core.MAX_TIME_LIMIT_STEPS} control "
            f"steps of {float(dt):g} s"
        )
    clock = np.cumsum(np.full(int(math.ceil(steps)) + 8, dt, dtype=dt.dtype), dtype=dt.dtype)
    reached = clock >= limit  # sequential sums, as the env's clock
    if not reached.any():
        raise ValueError(f"max_time_s = {float(limit):g} s: the {dt.dtype} clock never reaches it")
    return int(np.argmax(reached)) + 1


def key_data(rng) -> np.ndarray:
    """The raw data of ``jax.random.PRNGKey(seed)`` for a seed drawn from ``rng`` (numpy only:
    building keys eagerly with JAX costs ~0.1 ms each, many per batched step)."""
    return np.array([0, int(rng.integers(2**31 - 1))], dtype=np.uint32)


def seed_key(seed: int) -> np.ndarray:
    """The reset key of ``reset(seed=seed)``: the data of ``jax.random.PRNGKey(seed)`` (for
    ``seed < 2**32``; larger seeds are taken modulo ``2**32``), so that a seeded reset starts
    where :func:`f1_env.envs.core.reset` with that key does (``simulate_lap(seed=...)``, the
    gymnax adapter, the JAX trainers' evaluations). A bool is no seed: ``ValueError``."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed = {seed!r}: must be an integer >= 0 (or None)")
    return np.array([0, int(seed) % 2**32], dtype=np.uint32)


@dataclasses.dataclass(frozen=True)
class EnvOptions:
    """The options that make an env's tracks, car and params (:meth:`build`), with
    ``F1Lap-v0``'s defaults, in the order it takes them: the one list of them, from which the
    Gymnasium and vector envs' signatures are made (:func:`arguments`) and which the gymnax
    adapter's ``make(**options)`` takes (:meth:`from_keywords`)."""

    track: Any = "seed_sector"
    laps: int = 1
    start_speed_mps: float | None = None
    control_hz: float = 50.0
    physics_hz: float = 200.0
    reward: str = "qss_delta"
    randomize_start: bool = False
    max_lap_time_factor: float = 2.0
    params: VehicleParams | None = None
    start: str = "line"
    crash_forfeit: str = "to_go"
    track_pool: int | None = None

    @classmethod
    def of(cls, arguments) -> EnvOptions:
        """The options among ``arguments`` (an object with an attribute per option)."""
        return cls(**{f.name: getattr(arguments, f.name) for f in dataclasses.fields(cls)})

    @classmethod
    def from_keywords(cls, owner: str, keywords: dict) -> EnvOptions:
        """The options of a call ``owner(..., **keywords)``; a keyword that is no option is the
        TypeError Python raises for a function without it."""
        names = {f.name for f in dataclasses.fields(cls)}
        for name in keywords:
            if name not in names:
                raise TypeError(f"{owner}() got an unexpected keyword argument {name!r}")
        return cls(**keywords)

    def build(self) -> tuple[list[Track], VehicleParams, core.EnvParams]:
        """(tracks, vehicle params, env params): one track's params, or for a pool of two or
        more tracks their params stacked on one grid size
        (:func:`f1_env.envs.core.make_params_set`)."""
        pool = _resolve_pool(self.track, self.track_pool)
        params = VehicleParams() if self.params is None else self.params
        if not isinstance(params, VehicleParams):
            raise ValueError(f"params must be an f1_env.VehicleParams, got {type(params).__name__}")
        options = {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name not in ("track", "params", "track_pool")
        }
        if len(pool) == 1:
            return pool, params, core.make_params(pool[0], params, **options)
        n = max(t.s_m.size for t in pool)
        return pool, params, core.make_params_set(pool, params, n_points=n, **options)


def option_fields(first: str, last: str) -> list[tuple[str, Any]]:
    """:class:`EnvOptions`' fields from ``first`` to ``last`` (both included), as
    ``(name, default)`` for :func:`arguments`."""
    names = [f.name for f in dataclasses.fields(EnvOptions)]
    chosen = names[names.index(first) : names.index(last) + 1]
    return [(name, EnvOptions.__dataclass_fields__[name].default) for name in chosen]


def arguments(owner: str, *fields: str | tuple[str, Any]) -> type:
    """The arguments of ``owner.__init__(self, ...)``, declared once as ``fields`` (a name: a
    required argument; ``(name, default)``): a frozen dataclass named ``owner``, whose
    ``__init__`` has those parameters, so that Python binds a call to ``owner`` and raises
    its TypeErrors (an unknown keyword, too many arguments) as for a method written out.
    :func:`init_signature` gives ``owner.__init__`` the same signature for ``inspect``."""
    specs = [
        (field, Any)
        if isinstance(field, str)
        else (field[0], Any, dataclasses.field(default=field[1]))
        for field in fields
    ]
    return dataclasses.make_dataclass(owner, specs, frozen=True)


def init_signature(arguments_type: type) -> inspect.Signature:
    """The signature of an ``__init__`` that takes the arguments of ``arguments_type``."""
    sig = inspect.signature(arguments_type)
    this = inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD)
    return sig.replace(parameters=[this, *sig.parameters.values()], return_annotation=None)


def pool_params(stacked) -> list[core.EnvParams]:
    """Each track's params of stacked ones, host-side (numpy leaves)."""
    host = jax.device_get(stacked)
    return [core.params_of(host, k) for k in range(len(host.ref_lap_time_s))]
