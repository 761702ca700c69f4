"""Input checks for track construction: one clear ``ValueError`` naming the field."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# Curvature and widths at s = 0 and s = L of a closed track are one point; they may differ by
# rounding only.
SEAM_TOL = 1.0e-6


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
