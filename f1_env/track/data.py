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


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TrackData:
    curvature_1pm: jax.Array  # (N,) on the uniform grid s = i * ds_m, both ends included
    half_width_left_m: jax.Array  # (N,)
    half_width_right_m: jax.Array  # (N,)
    ds_m: jax.Array  # grid spacing [m]
    length_m: jax.Array  # [m]
    closed: bool = dataclasses.field(metadata=dict(static=True))

    @classmethod
    def from_track(cls, track, dtype=None) -> TrackData:
        dtype = dtype or jnp.asarray(0.0).dtype
        as_ = lambda a: jnp.asarray(np.asarray(a, dtype=np.float64), dtype)
        return cls(
            curvature_1pm=as_(track.curvature_1pm),
            half_width_left_m=as_(track.half_width_left_m),
            half_width_right_m=as_(track.half_width_right_m),
            ds_m=as_(track.ds_m),
            length_m=as_(track.length_m),
            closed=bool(track.closed),
        )

    def curvature(self, s_m):
        """Centreline curvature [1/m] at progress ``s_m``: the lookup the physics calls
        (:mod:`f1_env.physics.dynamics` takes any object with this method)."""
        return curvature(self, s_m)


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
    )
