"""Reading TUM racetrack-database CSV files for :meth:`f1_env.track.geometry.Track.from_csv`:
the rows, the smoothing spline through the surveyed points, and the warnings for geometry that
folds over itself."""

from __future__ import annotations

import math
import numbers
import warnings
from pathlib import Path

import numpy as np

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


def warn_about_geometry(path, s_m, curvature_1pm, w_left, w_right, xy) -> None:
    """Warn (naming where) if an edge folds over itself, where a half width exceeds the
    radius of a corner turning to that side, or if the centreline crosses itself (legal on a
    figure-of-eight with a bridge, but the env has no notion of levels)."""
    for side, width, turn in (("left", w_left, curvature_1pm), ("right", w_right, -curvature_1pm)):
        folds = np.flatnonzero(width * turn >= 1.0)
        if folds.size:
            i = folds[np.argmax(width[folds] * turn[folds])]
            warnings.warn(
                f"{path}: the {side} edge folds over itself at s = {s_m[i]:.0f} m "
                f"(half width {width[i]:.2f} m > corner radius {1 / turn[i]:.2f} m; "
                f"{folds.size} grid points)",
                stacklevel=3,
            )
    crossing = _first_crossing(xy[:, 0], xy[:, 1], s_m)
    if crossing is not None:
        warnings.warn(
            f"{path}: the centreline crosses itself at s = {crossing[0]:.0f} m and "
            f"s = {crossing[1]:.0f} m",
            stacklevel=3,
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
