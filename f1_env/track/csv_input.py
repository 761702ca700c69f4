"""Reading TUM racetrack-database CSV files for :meth:`f1_env.track.geometry.Track.from_csv`:
the rows, the smoothing spline through the surveyed points, and the warnings for geometry that
folds over itself."""

from __future__ import annotations

import math
import numbers
import warnings
from pathlib import Path

import numpy as np

from f1_env.track.checks import uniform_grid, warn_about_folds

MIN_CSV_POINTS = 10
"""Fewest centreline points a CSV track may have."""
MAX_CSV_POINTS = 100_000
"""Most centreline points a CSV track may have (a 1 m spacing over 100 km; bounds memory)."""
MAX_CSV_COORD_M = 1.0e6
"""Largest coordinate magnitude [m] in a CSV track."""
CSV_COLUMNS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
CSV_SMOOTHING_M = 0.5
"""Default RMS distance [m] of a CSV track's centreline from its surveyed points
(docs/tracks.md#real-circuits)."""
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)  # the arc length S(t) of the spline


def read_csv_lines(path: Path) -> list[str]:
    """The non-blank lines of a UTF-8 CSV (a byte-order mark is dropped), at most
    ``MAX_CSV_POINTS`` data lines plus headers and comments; one clear error otherwise."""
    lines: list[str] = []
    data = 0
    try:
        with open(path, encoding="utf-8-sig", newline="") as f:
            for ln in f:
                if not ln.strip():
                    continue
                lines.append(ln.rstrip("\r\n"))
                if len(lines) > 1 and not ln.lstrip().startswith("#"):
                    data += 1
                    if data > MAX_CSV_POINTS:
                        raise ValueError(
                            f"{path}: more than {MAX_CSV_POINTS} centreline points; "
                            f"resample the centreline more coarsely"
                        )
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not UTF-8 text (byte {err.start}: {err.reason})") from None
    return lines


def check_smoothing(value: object) -> float:
    """``smoothing_m`` as a float >= 0 (None -> 0, the interpolating spline)."""
    if value is None:
        return 0.0
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"smoothing_m: expected a number of metres >= 0 or None, got {value!r}")
    x = float(value)
    if not math.isfinite(x) or x < 0.0:
        raise ValueError(f"smoothing_m: must be finite and >= 0, got {x!r}")
    return x


def smoothing_spline(path: Path, loop, t_knots, smoothing_m: float):
    """The periodic cubic smoothing spline of the closed polyline ``loop`` (shape (m + 1, 2),
    the first point repeated at the end) against the chord-length parameter ``t_knots``: a
    :class:`scipy.interpolate.BSpline` of x, y (values of shape (..., 2)) on [0, t_knots[-1]]
    whose residual sum of squares at the m points is ``m * smoothing_m**2`` (FITPACK
    ``percur``, through ``splprep(per=1)``)."""
    from scipy.interpolate import BSpline, splprep

    m = len(loop) - 1
    (tck, _), _, ier, msg = splprep(
        loop.T, u=t_knots, per=1, s=m * smoothing_m**2, full_output=1, quiet=1
    )
    if ier == -2:  # no interior knots left: the closed curve has shrunk to a point
        raise ValueError(
            f"{path}: smoothing_m: {smoothing_m!r} m is too large for this centreline "
            f"(the smoothing spline collapses to a point)"
        )
    if ier > 0:
        reason = " ".join(str(msg).split())
        raise ValueError(f"{path}: smoothing_m: the smoothing spline fit failed ({reason})")
    t, c, k = tck
    return BSpline(t, np.stack(c, axis=1), k)


def warn_about_geometry(path, s_m, curvature_1pm, w_left, w_right, xy, stacklevel=3) -> None:
    """Warn (naming where) if an edge folds over itself, where a half width exceeds the
    radius of a corner turning to that side (:func:`.checks.warn_about_folds`), or if the
    centreline crosses itself (legal on a figure-of-eight with a bridge, but the env has no
    notion of levels)."""
    warn_about_folds(str(path), s_m, curvature_1pm, w_left, w_right, stacklevel + 1)
    crossing = _first_crossing(xy[:, 0], xy[:, 1], s_m)
    if crossing is not None:
        warnings.warn(
            f"{path}: the centreline crosses itself at s = {crossing[0]:.0f} m and "
            f"s = {crossing[1]:.0f} m",
            stacklevel=stacklevel,
        )


def _first_crossing(x, y, s_m, max_segments: int = 3000):
    """(s_a, s_b) [m] of a crossing of the closed polyline through (x, y) with itself (on at
    most ``max_segments`` segments), or None."""
    step = max(1, int(math.ceil((len(x) - 1) / max_segments)))
    idx = np.unique(np.r_[np.arange(0, len(x) - 1, step), len(x) - 1])
    px, py, ps = x[idx], y[idx], s_m[idx]
    ax, ay, bx, by = px[:-1], py[:-1], px[1:], py[1:]
    m = len(ax)

    def orient(ox, oy, qx, qy, rx, ry):
        return np.sign((qx - ox) * (ry - oy) - (qy - oy) * (rx - ox))

    for lo in range(0, m, 256):
        i = np.arange(lo, min(lo + 256, m))[:, None]
        j = np.arange(m)[None, :]
        # Neighbours share an end point; the last segment meets the first at the seam.
        valid = (j > i + 1) & ~((i == 0) & (j == m - 1))
        d1 = orient(ax[i], ay[i], bx[i], by[i], ax[j], ay[j])
        d2 = orient(ax[i], ay[i], bx[i], by[i], bx[j], by[j])
        d3 = orient(ax[j], ay[j], bx[j], by[j], ax[i], ay[i])
        d4 = orient(ax[j], ay[j], bx[j], by[j], bx[i], by[i])
        hit = valid & (d1 * d2 < 0) & (d3 * d4 < 0)
        if hit.any():
            a, b = np.argwhere(hit)[0]
            return float(ps[lo + a]), float(ps[b])
    return None


def read_points(path: Path):
    """``(xy (m, 2) [m], half widths (m, 2) left, right [m])`` of the CSV ``path``: every row
    checked (finite, within ``MAX_CSV_COORD_M``, widths > 0), a repeated closing point
    dropped, at least ``MIN_CSV_POINTS`` points."""
    lines = read_csv_lines(path)
    if not lines:
        raise ValueError(f"{path}: empty file")
    columns = [c.strip() for c in lines[0].lstrip("#").split(",")]
    for col in CSV_COLUMNS:
        if col not in columns:
            raise ValueError(
                f"{path}: missing column {col!r} in header {lines[0]!r} "
                f"(need {', '.join(CSV_COLUMNS)})"
            )
    rows = [ln for ln in lines[1:] if not ln.lstrip().startswith("#")]
    try:
        data = np.loadtxt(rows, delimiter=",", ndmin=2, dtype=np.float64)
    except ValueError as err:
        raise ValueError(f"{path}: unreadable data: {err}") from None
    if data.size and data.shape[1] != len(columns):
        raise ValueError(f"{path}: header has {len(columns)} columns, data has {data.shape[1]}")
    col = {c: data[:, columns.index(c)] if data.size else np.empty(0) for c in CSV_COLUMNS}
    for c, v in col.items():
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise ValueError(
                f"{path}: column {c!r} must be finite, got {float(v[bad[0]])!r} in "
                f"data row {bad[0]}"
            )
    for c in ("x_m", "y_m"):
        bad = np.flatnonzero(np.abs(col[c]) > MAX_CSV_COORD_M)
        if bad.size:
            raise ValueError(
                f"{path}: column {c!r} must be within +-{MAX_CSV_COORD_M:g} m, "
                f"got {float(col[c][bad[0]])!r} in data row {bad[0]}"
            )
    xy = np.stack([col["x_m"], col["y_m"]], axis=1)
    widths = np.stack([col["w_tr_left_m"], col["w_tr_right_m"]], axis=1)
    if len(xy) >= 2 and np.array_equal(xy[0], xy[-1]):
        xy, widths = xy[:-1], widths[:-1]
    if len(xy) < MIN_CSV_POINTS:
        raise ValueError(
            f"{path}: x_m, y_m: need at least {MIN_CSV_POINTS} distinct "
            f"centreline points, got {len(xy)}"
        )
    for c, i in (("w_tr_left_m", 0), ("w_tr_right_m", 1)):
        bad = np.flatnonzero(widths[:, i] <= 0.0)
        if bad.size:
            raise ValueError(
                f"{path}: column {c!r} must be > 0, got "
                f"{float(widths[bad[0], i])!r} in data row {bad[0]}"
            )

    return xy, widths


def read_csv_track(path, ds_m: float, smoothing_m: float | None) -> dict:
    """The grid arrays of :meth:`f1_env.track.Track.from_csv` (``s_m``, ``curvature_1pm``, the
    half widths, ``x_m``, ``y_m``, ``heading_rad``) from a TUM racetrack-database CSV: the
    file checked row by row, a periodic (smoothing) spline through its points resampled
    uniformly in arc length."""
    from scipy.interpolate import CubicSpline

    path = Path(path)
    smoothing = check_smoothing(smoothing_m)
    xy, widths = read_points(path)
    loop = np.vstack([xy, xy[:1]])
    chord = np.hypot(*np.diff(loop, axis=0).T)
    bad = np.flatnonzero(chord <= 0.0)
    if bad.size:
        raise ValueError(
            f"{path}: x_m, y_m: data rows {bad[0]} and {(bad[0] + 1) % len(xy)} are the same point"
        )
    t_knots = np.concatenate([[0.0], np.cumsum(chord)])
    if smoothing == 0.0:
        spline = CubicSpline(t_knots, loop, axis=0, bc_type="periodic")
    else:
        spline = smoothing_spline(path, loop, t_knots, smoothing)
    d1, d2 = spline.derivative(1), spline.derivative(2)

    # Arc length S(t) by Gauss-Legendre on 8 sub-intervals per knot interval.
    sub = 8
    t_fine = np.interp(
        np.arange(sub * (len(t_knots) - 1) + 1) / sub, np.arange(len(t_knots)), t_knots
    )
    a, b = t_fine[:-1], t_fine[1:]
    half = 0.5 * (b - a)
    tq = (0.5 * (a + b))[:, None] + half[:, None] * _GL_X[None, :]
    speed = np.hypot(*np.moveaxis(d1(tq), -1, 0))
    s_fine = np.concatenate([[0.0], np.cumsum(half * (speed @ _GL_W))])
    length = float(s_fine[-1])
    grid = uniform_grid(length, ds_m)
    t_of_s = CubicSpline(s_fine, t_fine)
    t = np.clip(t_of_s(grid), 0.0, t_knots[-1])
    t[0], t[-1] = 0.0, t_knots[-1]

    pos, v, acc = spline(t), d1(t), d2(t)
    back = np.flatnonzero(np.sum(v[:-1] * v[1:], axis=1) <= 0.0)
    if back.size:  # a cusp: e.g. collinear points, the loop closing back along itself
        raise ValueError(
            f"{path}: x_m, y_m: the centreline turns back on itself at s = "
            f"{grid[back[0]]:.0f} m (points collinear or out of order?)"
        )
    curvature = (v[:, 0] * acc[:, 1] - v[:, 1] * acc[:, 0]) / np.hypot(v[:, 0], v[:, 1]) ** 3
    heading = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
    s_knots = s_fine[::sub]
    w_loop = np.vstack([widths, widths[:1]])
    w_left = np.interp(grid, s_knots, w_loop[:, 0])
    w_right = np.interp(grid, s_knots, w_loop[:, 1])
    warn_about_geometry(path, grid, curvature, w_left, w_right, pos, stacklevel=4)
    return dict(
        s_m=grid,
        curvature_1pm=curvature,
        half_width_left_m=w_left,
        half_width_right_m=w_right,
        x_m=pos[:, 0],
        y_m=pos[:, 1],
        heading_rad=heading,
    )
