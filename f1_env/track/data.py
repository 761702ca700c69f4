"""A track as JAX arrays, for lookups inside jitted physics.

:class:`TrackData` holds the uniformly sampled curvature and half-widths of a
:class:`f1_env.track.Track`. Progress ``s`` may run past the track length on closed tracks
(several laps); lookups wrap it. On open tracks lookups clamp to the ends.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.util.arrays import default_float, device_array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TrackData:
    curvature_1pm: jax.Array  # (N,) on the uniform grid s = i * ds_m, both ends included
    half_width_left_m: jax.Array  # (N,)
    half_width_right_m: jax.Array  # (N,)
    ds_m: jax.Array  # grid spacing [m]
    length_m: jax.Array  # [m]
    closed: bool = dataclasses.field(metadata=dict(static=True))
    # (N,) 0-1: where the track's DRS zones let the flap open; None when it has none
    drs_grid: jax.Array | None = None

    @classmethod
    def from_track(cls, track, dtype=None) -> TrackData:
        dtype = dtype or default_float()
        as_ = lambda a: device_array(np.asarray(a, dtype=np.float64), dtype)
        zones = track.drs_zone_grid() if hasattr(track, "drs_zone_grid") else None
        return cls(
            curvature_1pm=as_(track.curvature_1pm),
            half_width_left_m=as_(track.half_width_left_m),
            half_width_right_m=as_(track.half_width_right_m),
            ds_m=as_(track.ds_m),
            length_m=as_(track.length_m),
            closed=bool(track.closed),
            drs_grid=None if zones is None else as_(zones),
        )

    def curvature(self, s_m):
        """Centreline curvature [1/m] at progress ``s_m``: the lookup the physics calls
        (:mod:`f1_env.physics.dynamics` takes any object with this method)."""
        return curvature(self, s_m)

    def drs_zone(self, s_m):
        """How far the DRS zones let the flap open (0-1) at ``s_m``; None without zones (the
        physics' :func:`f1_env.physics.dynamics.drs_open` asks)."""
        if self.drs_grid is None:
            return None
        return sample(self, self.drs_grid, s_m)


# XLA's CPU runtime runs a program's kernels one after another on the calling thread when
# every buffer they touch is at most 512 bytes, and on its thread pool (where the hand-offs
# cost more than a small program's arithmetic) otherwise.
CHUNK_SIZE = 128  # float32 values: 512 bytes


@jax.tree_util.register_pytree_node_class
class ChunkedArray:
    """A 1-D array held as chunks of at most ``CHUNK_SIZE`` values, indexed like the array
    (``x[i]`` for integer ``i`` of any shape, ``x.shape``, ``x.dtype``): the lookups of one
    env's jitted step then touch no buffer over 512 bytes (:func:`chunked`). Each lookup
    reads every chunk at the offset and picks the chunk, so the values are the array's,
    bit for bit, at ``n / CHUNK_SIZE`` times the reads: for one env, not for batches."""

    def __init__(self, chunks, size: int):
        self.chunks, self.size = tuple(chunks), int(size)

    @classmethod
    def of(cls, x) -> ChunkedArray:
        x = jnp.asarray(x)
        return cls([x[k : k + CHUNK_SIZE] for k in range(0, x.shape[0], CHUNK_SIZE)], x.shape[0])

    @property
    def shape(self):
        return (self.size,)

    @property
    def dtype(self):
        return self.chunks[0].dtype

    def __getitem__(self, i):
        i = jnp.asarray(i)
        offset, which = i % CHUNK_SIZE, i // CHUNK_SIZE
        out = self.chunks[0][offset]
        for k, c in enumerate(self.chunks[1:], 1):  # no intermediate over the index's shape
            out = jnp.where(which == k, c[jnp.minimum(offset, c.shape[0] - 1)], out)
        return out

    def tree_flatten(self):
        return self.chunks, self.size

    @classmethod
    def tree_unflatten(cls, size, chunks):
        return cls(chunks, size)


def chunked(td: TrackData) -> TrackData:
    """``td`` with its lookup arrays as :class:`ChunkedArray` (for one env's jitted step)."""
    return dataclasses.replace(
        td,
        curvature_1pm=ChunkedArray.of(td.curvature_1pm),
        half_width_left_m=ChunkedArray.of(td.half_width_left_m),
        half_width_right_m=ChunkedArray.of(td.half_width_right_m),
        drs_grid=None if td.drs_grid is None else ChunkedArray.of(td.drs_grid),
    )


def local_s(td: TrackData, s_m):
    """Progress folded onto [0, L]: modulo the length on closed tracks, clamped on open ones."""
    if td.closed:
        return jnp.mod(s_m, td.length_m)
    return jnp.clip(s_m, 0.0, td.length_m)


def sample(td: TrackData, values, s_m):
    """Linear interpolation of a grid array ``values`` (N,) at progress ``s_m``."""
    x = local_s(td, s_m) / td.ds_m
    n = values.shape[0]
    i = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, n - 2)
    w = x - i
    return values[i] * (1.0 - w) + values[i + 1] * w


def curvature(td: TrackData, s_m):
    """Centreline curvature [1/m] at progress ``s_m`` (positive = left-hand bend)."""
    return sample(td, td.curvature_1pm, s_m)


def half_widths(td: TrackData, s_m):
    """(left, right) half-widths [m] at progress ``s_m``."""
    return sample(td, td.half_width_left_m, s_m), sample(td, td.half_width_right_m, s_m)


def resample(td: TrackData, n_points: int) -> TrackData:
    """``td`` on a uniform grid of ``n_points`` points over the same length: curvature and
    half-widths are :func:`sample`-d there, so lookups at the new grid points return what
    they returned before."""
    s = jnp.linspace(0.0, td.length_m, n_points, dtype=td.curvature_1pm.dtype)
    return TrackData(
        curvature_1pm=sample(td, td.curvature_1pm, s),
        half_width_left_m=sample(td, td.half_width_left_m, s),
        half_width_right_m=sample(td, td.half_width_right_m, s),
        ds_m=td.length_m / (n_points - 1),
        length_m=td.length_m,
        closed=td.closed,
        drs_grid=None if td.drs_grid is None else sample(td, td.drs_grid, s),
    )


def padded(td: TrackData, n_points: int) -> TrackData:
    """``td`` with its grid arrays extended to ``n_points`` by repeating their last value.

    Lookups (:func:`local_s` keeps the progress within the track) return what they returned
    before: the grid spacing and the length are unchanged, so every lookup reads the same two
    grid points with the same weights, except at the track's very end, where it reads the last
    point and its copy with weight 0 instead of the point before and the last with weight 1.
    Jitted functions that take a :class:`TrackData` compile once per array shape, so tracks
    padded to the same size share one compiled program."""
    n = td.curvature_1pm.shape[0]
    if n_points < n:
        raise ValueError(f"n_points = {n_points}: the track has {n} grid points already")

    def pad(a):
        return jnp.concatenate([a, jnp.repeat(a[-1:], n_points - n)])

    return dataclasses.replace(
        td,
        curvature_1pm=pad(td.curvature_1pm),
        half_width_left_m=pad(td.half_width_left_m),
        half_width_right_m=pad(td.half_width_right_m),
        drs_grid=None if td.drs_grid is None else pad(td.drs_grid),
    )
