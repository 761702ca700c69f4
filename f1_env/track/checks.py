"""Input checks for track construction: one clear ``ValueError`` naming the field."""

from __future__ import annotations

import math
import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# Curvature and widths at s = 0 and s = L of a closed track are one point; they may differ by
# rounding only.
SEAM_TOL = 1.0e-6
# A grid of more points than this is refused rather than allocated: 1 000 km at 1 m, and every
# real circuit at 1 m has under 8 000.
MAX_GRID_POINTS = 1_000_000


def finite_scalar(
    value: object, field: str, *, positive: bool = False, non_negative: bool = False
) -> float:
    if np.ndim(value) != 0:
        raise ValueError(f"{field}: expected a scalar, got shape {np.shape(value)}")
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{field}: expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{field}: must be finite, got {x!r}")
    if positive and x <= 0.0:
        raise ValueError(f"{field}: must be > 0, got {x!r}")
    if non_negative and x < 0.0:
        raise ValueError(f"{field}: must be >= 0, got {x!r}")
    return x


def finite_1d(value: ArrayLike, field: str) -> FloatArray:
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{field}: expected a 1-D array of numbers, got {value!r}") from None
    if a.ndim != 1:
        raise ValueError(f"{field}: must be 1-D, got shape {a.shape}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise ValueError(f"{field}: must be finite, got {float(a[bad[0]])!r} at index {bad[0]}")
    return a


def check_bool(value: object, field: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{field}: expected True or False, got {value!r}")
    return bool(value)


def check_name(value: object) -> str:
    if not isinstance(value, str) or not value:
        raise ValueError(f"name: expected a non-empty string, got {value!r}")
    return value


def uniform_grid(length_m: float, ds_m: float) -> FloatArray:
    """Uniform grid on [0, L], both ends included; ds is adjusted so that N - 1 steps fit L."""
    ds = finite_scalar(ds_m, "ds_m", positive=True)
    if ds > length_m:
        raise ValueError(f"ds_m: must be <= length_m ({length_m!r} m), got {ds!r}")
    if length_m / ds > MAX_GRID_POINTS:
        raise ValueError(
            f"length_m / ds_m = {length_m:g} m / {ds:g} m: at most {MAX_GRID_POINTS} grid "
            f"points (a longer track needs a coarser ds_m)"
        )
    n = int(round(length_m / ds)) + 1
    return np.linspace(0.0, length_m, n)


def width_on_grid(
    value: ArrayLike, field: str, sample_s: FloatArray | None, grid_s: FloatArray, closed: bool
) -> FloatArray:
    """A half width [m], scalar or one value per sample, as an array on the grid."""
    if np.ndim(value) == 0:
        w = finite_scalar(value, field, positive=True)
        return np.full(grid_s.shape, w)
    a = finite_1d(value, field)
    n_expected = grid_s.size if sample_s is None else sample_s.size
    if a.size != n_expected:
        what = "grid point, N = round(length_m / ds_m) + 1" if sample_s is None else "sample of s_m"
        raise ValueError(
            f"{field}: expected a scalar or {n_expected} values (one per {what}), got {a.size}"
        )
    bad = np.flatnonzero(a <= 0.0)
    if bad.size:
        raise ValueError(f"{field}: must be > 0, got {float(a[bad[0]])!r} at index {bad[0]}")
    if closed and abs(a[-1] - a[0]) > SEAM_TOL:
        raise ValueError(
            f"{field}: on a closed track the first and last values are the same "
            f"point, but they differ: {float(a[0])!r} and {float(a[-1])!r}"
        )
    return a.copy() if sample_s is None else np.interp(grid_s, sample_s, a)


def resolve_widths(
    half_width_m: ArrayLike | None,
    left: ArrayLike | None,
    right: ArrayLike | None,
    sample_s: FloatArray | None,
    grid_s: FloatArray,
    closed: bool,
) -> tuple[FloatArray, FloatArray]:
    if half_width_m is None and (left is None or right is None):
        raise ValueError(
            "half_width_m: required unless both half_width_left_m and half_width_right_m are given"
        )
    if left is None:
        left_grid = width_on_grid(half_width_m, "half_width_m", sample_s, grid_s, closed)
    else:
        left_grid = width_on_grid(left, "half_width_left_m", sample_s, grid_s, closed)
    if right is None:
        right_grid = width_on_grid(half_width_m, "half_width_m", sample_s, grid_s, closed)
    else:
        right_grid = width_on_grid(right, "half_width_right_m", sample_s, grid_s, closed)
    return left_grid, right_grid


def warn_about_folds(where: str, s_m, curvature_1pm, w_left, w_right, stacklevel: int) -> None:
    """Warn (naming ``where`` and the place) if an edge folds over itself: a half width [m]
    at least the radius of a corner turning to that side, where the edge runs backwards."""
    for side, width, turn in (("left", w_left, curvature_1pm), ("right", w_right, -curvature_1pm)):
        width, turn = np.asarray(width), np.asarray(turn)
        folds = np.flatnonzero(width * turn >= 1.0)
        if folds.size:
            i = folds[np.argmax(width[folds] * turn[folds])]
            warnings.warn(
                f"{where}: the {side} edge folds over itself at s = {s_m[i]:.0f} m "
                f"(half width {width[i]:.2f} m > corner radius {1 / turn[i]:.3g} m; "
                f"{folds.size} grid points)",
                stacklevel=stacklevel + 1,
            )


CLOSURE_TOL_POSITION_M = 0.01
"""Largest gap [m] between the start and end of a closed centreline."""
CLOSURE_TOL_HEADING_RAD = 1.0e-3
"""Largest heading gap [rad] between the start and end of a closed centreline (modulo 2*pi)."""


def check_closure(track, require_single_turn: bool) -> None:
    """A closed track closes to ``CLOSURE_TOL_POSITION_M`` and ``CLOSURE_TOL_HEADING_RAD`` (and
    turns once when ``require_single_turn``); a ``ValueError`` otherwise."""
    gap, heading_gap = track.closure_error()
    turn = float(track.heading_rad[-1] - track.heading_rad[0])
    if (
        gap >= CLOSURE_TOL_POSITION_M
        or heading_gap >= CLOSURE_TOL_HEADING_RAD
        or (require_single_turn and abs(round(turn / (2.0 * math.pi))) != 1)
    ):
        raise ValueError(
            f"closed: track {track.name!r} does not close: position gap {gap:.6g} m, heading "
            f"gap {1e3 * heading_gap:.6g} mrad, total heading change {turn:.6g} rad "
            f"(limits {CLOSURE_TOL_POSITION_M} m, {1e3 * CLOSURE_TOL_HEADING_RAD:g} mrad"
            + (", total heading change ±2*pi)" if require_single_turn else ")")
        )


def check_seam(track) -> None:
    """A closed track's curvature and widths agree at s = 0 and s = L."""
    for k in ("curvature_1pm", "half_width_left_m", "half_width_right_m"):
        a = getattr(track, k)
        if abs(a[-1] - a[0]) > SEAM_TOL:
            raise ValueError(
                f"{k}: on a closed track s = 0 and s = L are the same point, "
                f"but the values differ: {float(a[0])!r} and {float(a[-1])!r}"
            )
