"""Race-track geometry: centreline curvature kappa(s), half widths and world coordinates.

The input checks are :mod:`f1_env.track.checks`, the piecewise-linear curvature
:mod:`f1_env.track.curvature`, the CSV reading :mod:`f1_env.track.csv_input`.

A track is described by its centreline curvature ``kappa(s)`` [1/m] as a function of arc length
``s`` [m] (positive curvature turns left), plus the half widths to the left and right edges [m].
The world centreline follows from (docs/physics.md#track-geometry)

    psi(s) = psi_0 + int_0^s kappa ds',   X(s) = X_0 + int_0^s cos psi ds',   Y(s) = ... sin psi ...

Every track is stored on a uniform grid ``s_m = linspace(0, L, N)`` with ``N = round(L / ds) + 1``
(both ends included), so for a closed track index 0 and index N-1 describe the same point.

Three ways to build one:

* :meth:`Track.from_corners` -- the seed's corner table (clothoid in, arc, clothoid out).
* :meth:`Track.from_curvature` -- curvature samples, linearly interpolated.
* :meth:`Track.from_csv` -- a TUM racetrack-database CSV (``x_m, y_m, w_tr_right_m, w_tr_left_m``),
  smoothed by default (``smoothing_m``).

For the first two the curvature is piecewise linear in ``s``, so the heading is integrated
analytically (piecewise quadratic) and the position by 6-point Gauss-Legendre quadrature on every
interval between grid points and curvature breakpoints: closure errors are those of the track
itself, not of the integrator. A closed track must close to within 1 cm and 1 mrad, otherwise the
constructor raises; nothing is closed silently.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from f1_env.track.checks import (  # the closure limits are part of this module's interface
    CLOSURE_TOL_HEADING_RAD,
    CLOSURE_TOL_POSITION_M,
    check_bool,
    check_closure,
    check_name,
    check_seam,
    finite_1d,
    finite_scalar,
    resolve_widths,
    uniform_grid,
    warn_about_folds,
)
from f1_env.track.csv_input import (  # the CSV limits are part of this module's interface
    CSV_COLUMNS,
    CSV_SMOOTHING_M,
    MAX_CSV_COORD_M,
    MAX_CSV_POINTS,
    MIN_CSV_POINTS,
    read_csv_track,
)
from f1_env.track.curvature import PiecewiseLinearCurvature, corner_segments, curvature_samples

__all__ = [
    "CLOSURE_TOL_HEADING_RAD",
    "CLOSURE_TOL_POSITION_M",
    "CSV_COLUMNS",
    "CSV_SMOOTHING_M",
    "MAX_CSV_COORD_M",
    "MAX_CSV_POINTS",
    "MIN_CSV_POINTS",
    "Track",
]

_KEEP = object()  # with_conditions: an argument left out

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# Track
# --------------------------------------------------------------------------------------------


def _check_positive(w: FloatArray, field: str) -> None:
    bad = np.flatnonzero(w <= 0.0)
    if bad.size:
        raise ValueError(f"{field}: must be > 0, got {float(w[bad[0]])!r} at index {bad[0]}")


def _grid_array(value: ArrayLike, field: str, n: int) -> FloatArray:
    """``value`` as a read-only float64 array of the grid's ``n`` points (a ``ValueError``
    names ``field`` otherwise)."""
    a = finite_1d(value, field)
    if a.size != n:
        raise ValueError(f"{field}: expected {n} values (one per grid point), got {a.size}")
    a.flags.writeable = False
    return a


class Track:
    """A race track on a uniform arc-length grid.

    Build one with :meth:`from_corners`, :meth:`from_curvature` or :meth:`from_csv`.
    All array attributes are read-only ``float64`` arrays of shape ``(N,)`` on the grid ``s_m``.

    Attributes:
        name: track name.
        length_m: centreline length L [m].
        closed: True for a circuit (s wraps modulo L), False for an open sector (s clipped to
            [0, L]).
        ds_m: grid spacing [m], ``L / (N - 1)``.
        s_m: arc length of the grid points [m], 0 ... L.
        curvature_1pm: centreline curvature [1/m], positive = turning left.
        half_width_left_m, half_width_right_m: distance from centreline to the left / right
            edge [m].
        x_m, y_m: world centreline [m]; (0, 0) at s = 0 for tracks built from curvature.
        heading_rad: centreline heading [rad], unwrapped (continuous); 0 at s = 0 for tracks built
            from curvature, so a closed counter-clockwise track ends at +2*pi.
        start_speed_mps: open tracks: the speed [m/s] at s = 0 at the start. Closed tracks:
            ``None`` (they start flying at the reference speed).
        air_density_kgpm3: the air density at the track [kg/m^3], which the physics then uses
            in place of the car's ``aero.air_density_kgpm3``; ``None`` (default): the car's.
            Set with :meth:`with_conditions` (:func:`f1_env.track.conditions.air_density_kgpm3`
            gives it from the altitude and the temperature).
        drs_zones: ``((s_start, s_end), ...)`` [m], where a car with DRS may open its flap
            (docs/physics.md#drs); ``()`` (default): none. Set with :meth:`with_conditions`.
        surveyed: True for a track read from surveyed points (:meth:`from_csv`), whose
            curvature carries the survey's noise; False for exact geometry.
    """

    air_density_kgpm3: float | None = None
    drs_zones: tuple[tuple[float, float], ...] = ()
    surveyed: bool = False  # built from surveyed points (from_csv), not from exact geometry

    def __init__(
        self,
        *,
        name: str,
        closed: bool,
        s_m: FloatArray,
        curvature_1pm: FloatArray,
        half_width_left_m: FloatArray,
        half_width_right_m: FloatArray,
        x_m: FloatArray,
        y_m: FloatArray,
        heading_rad: FloatArray,
        start_speed_mps: float | None,
        require_single_turn: bool = True,
    ):
        """Low-level constructor on an already uniform grid; use the ``from_*`` classmethods."""
        self.name = check_name(name)
        self.closed = check_bool(closed, "closed")
        arrays = {
            "s_m": s_m,
            "curvature_1pm": curvature_1pm,
            "half_width_left_m": half_width_left_m,
            "half_width_right_m": half_width_right_m,
            "x_m": x_m,
            "y_m": y_m,
            "heading_rad": heading_rad,
        }
        n = finite_1d(s_m, "s_m").size
        for k, v in arrays.items():
            setattr(self, k, _grid_array(v, k, n))
        if n < 2:
            raise ValueError(f"s_m: need at least 2 grid points, got {n}")
        self.length_m = float(self.s_m[-1])
        self.ds_m = self.length_m / (n - 1)
        if self.s_m[0] != 0.0 or self.length_m <= 0.0:
            raise ValueError(
                f"s_m: must run from 0 to a positive length, got "
                f"[{float(self.s_m[0])!r}, {self.length_m!r}]"
            )
        if np.max(np.abs(np.diff(self.s_m) - self.ds_m)) > 1e-9 * max(1.0, self.length_m):
            raise ValueError("s_m: must be a uniform grid")
        for k in ("half_width_left_m", "half_width_right_m"):
            _check_positive(getattr(self, k), k)

        if self.closed:
            if start_speed_mps is not None:
                raise ValueError(
                    f"start_speed_mps: closed tracks start flying at the reference "
                    f"speed; pass None, got {start_speed_mps!r}"
                )
            self.start_speed_mps = None
            check_seam(self)
            check_closure(self, require_single_turn)
        else:
            if start_speed_mps is None:
                raise ValueError(
                    "start_speed_mps: required for an open track (the speed at s = 0 at the start)"
                )
            self.start_speed_mps = finite_scalar(
                start_speed_mps, "start_speed_mps", non_negative=True
            )

    # ---- constructors ----------------------------------------------------------------------

    @classmethod
    def from_corners(
        cls,
        corners: Sequence[Sequence[float]],
        length_m: float,
        half_width_m: ArrayLike | None,
        closed: bool,
        *,
        name: str = "custom",
        start_speed_mps: float | None = None,
        ds_m: float = 1.0,
        half_width_left_m: ArrayLike | None = None,
        half_width_right_m: ArrayLike | None = None,
    ) -> Track:
        """Track from a corner table (docs/physics.md#track-geometry).

        Args:
            corners: rows ``(s_enter, s_apex_start, s_apex_end, s_exit, R_signed)`` [m]. The
                curvature ramps linearly 0 -> 1/R over [s_enter, s_apex_start], holds 1/R over
                [s_apex_start, s_apex_end] and ramps back to 0 over [s_apex_end, s_exit];
                R > 0 is a left-hander. Rows sorted, not overlapping, inside [0, length_m];
                between corners the track is straight.
            length_m: track length L [m], > 0.
            half_width_m: half width [m] of both sides: a scalar or an array of shape (N,) on the
                grid, N = round(L / ds_m) + 1. May be None if both per-side widths are given.
            closed: True for a circuit; it must close to 1 cm / 1 mrad and turn once (±2*pi).
            name: track name.
            start_speed_mps: speed at s = 0 [m/s]; required for open tracks, None for closed.
            ds_m: requested grid spacing [m]; adjusted so that N - 1 steps fit L exactly.
            half_width_left_m, half_width_right_m: per-side half widths [m] overriding
                half_width_m (scalar or shape (N,)).
        """
        length = finite_scalar(length_m, "length_m", positive=True)
        curv = corner_segments(corners, length)
        return cls._from_piecewise(
            curv,
            length,
            half_width_m,
            half_width_left_m,
            half_width_right_m,
            None,
            closed,
            name,
            start_speed_mps,
            ds_m,
        )

    @classmethod
    def from_curvature(
        cls,
        s_m: ArrayLike,
        curvature_1pm: ArrayLike,
        half_width_m: ArrayLike | None,
        closed: bool,
        *,
        name: str = "custom",
        start_speed_mps: float | None = None,
        ds_m: float = 1.0,
        half_width_left_m: ArrayLike | None = None,
        half_width_right_m: ArrayLike | None = None,
    ) -> Track:
        """Track from curvature samples, linearly interpolated between them.

        Args:
            s_m: arc length of the samples [m], shape (M,), strictly increasing from 0; the track
                length is ``s_m[-1]``.
            curvature_1pm: curvature at the samples [1/m], shape (M,), positive = left. For a
                closed track the first and last sample are the same point and must agree.
            half_width_m: half width [m] of both sides: a scalar or shape (M,) (one per sample).
                May be None if both per-side widths are given.
            closed: True for a circuit; it must close to 1 cm / 1 mrad and turn once (±2*pi).
            name, start_speed_mps, ds_m, half_width_left_m, half_width_right_m: as in
                :meth:`from_corners` (per-side widths: scalar or shape (M,)).
        """
        curv, s = curvature_samples(s_m, curvature_1pm)
        return cls._from_piecewise(
            curv,
            float(s[-1]),
            half_width_m,
            half_width_left_m,
            half_width_right_m,
            s,
            closed,
            name,
            start_speed_mps,
            ds_m,
        )

    @classmethod
    def _from_piecewise(
        cls,
        curv: PiecewiseLinearCurvature,
        length_m: float,
        half_width_m: ArrayLike | None,
        left: ArrayLike | None,
        right: ArrayLike | None,
        sample_s: FloatArray | None,
        closed: bool,
        name: str,
        start_speed_mps: float | None,
        ds_m: float,
    ) -> Track:
        grid = uniform_grid(length_m, ds_m)
        closed = check_bool(closed, "closed")
        w_left, w_right = resolve_widths(half_width_m, left, right, sample_s, grid, closed)
        x, y = curv.positions(grid)
        curvature = curv.curvature(grid)
        warn_about_folds(f"track {name!r}", grid, curvature, w_left, w_right, stacklevel=3)
        return cls(
            name=name,
            closed=closed,
            s_m=grid,
            curvature_1pm=curvature,
            half_width_left_m=w_left,
            half_width_right_m=w_right,
            x_m=x,
            y_m=y,
            heading_rad=curv.heading(grid),
            start_speed_mps=start_speed_mps,
        )

    @classmethod
    def from_csv(
        cls,
        path: str | Path,
        *,
        name: str | None = None,
        ds_m: float = 1.0,
        smoothing_m: float | None = CSV_SMOOTHING_M,
    ) -> Track:
        """Closed track from a TUM racetrack-database CSV.

        The file has a header line (optionally starting with ``#``) naming the columns
        ``x_m, y_m, w_tr_right_m, w_tr_left_m`` (extra columns are ignored), then one centreline
        point per line in driving order. The loop is closed implicitly: the last point does not
        repeat the first (a repeated closing point is accepted and dropped).

        A periodic cubic spline of x, y against cumulative chord length is resampled uniformly
        in arc length; curvature and heading come from its derivatives, the world centreline is
        the spline itself, and the widths are interpolated linearly and periodically in s.

        Surveyed centrelines are noisy, and a spline through every point turns that noise into
        curvature (radii of 5-6 m in corners of 11 m, spikes in fast corners). By default the
        spline is therefore a periodic smoothing spline (FITPACK's ``splprep(per=1)``, same
        chord-length parameter) whose residual sum of squares at the m points is
        ``m * smoothing_m**2``: it passes at an RMS distance of about ``smoothing_m`` from them
        (docs/tracks.md#real-circuits). ``smoothing_m=0`` (or None) is the interpolating spline
        through every point; use it for exact geometry, such as points computed on a curve.

        Args:
            path: CSV file.
            name: track name; default: the file stem.
            ds_m: requested grid spacing [m].
            smoothing_m: RMS distance [m] of the centreline from the CSV points, >= 0; 0 or
                None for the interpolating spline.
        """
        track = cls(
            name=Path(path).stem if name is None else name,
            closed=True,
            require_single_turn=False,
            start_speed_mps=None,
            **read_csv_track(path, ds_m, smoothing_m),
        )
        track.surveyed = True
        return track

    # ---- checks ----------------------------------------------------------------------------

    def closure_error(self) -> tuple[float, float]:
        """(position gap [m], heading gap [rad]) between s = L and s = 0.

        The heading gap is measured to the nearest multiple of 2*pi. Meaningful for closed
        tracks; for open tracks it describes how far the sector is from closing.
        """
        gap = math.hypot(self.x_m[-1] - self.x_m[0], self.y_m[-1] - self.y_m[0])
        turn = float(self.heading_rad[-1] - self.heading_rad[0])
        return gap, abs(turn - 2.0 * math.pi * round(turn / (2.0 * math.pi)))

    # ---- queries ---------------------------------------------------------------------------

    def _wrap(self, s: ArrayLike) -> FloatArray:
        s = np.asarray(s, dtype=np.float64)
        if not np.all(np.isfinite(s)):
            raise ValueError(f"s: must be finite, got {s!r}")
        if self.closed:
            return np.mod(s, self.length_m)
        return np.clip(s, 0.0, self.length_m)

    def curvature(self, s: ArrayLike) -> FloatArray | float:
        """Centreline curvature [1/m] at arc length s [m] (scalar or array), linear in s."""
        s = self._wrap(s)
        return _like(np.interp(s, self.s_m, self.curvature_1pm), s)

    def half_widths(self, s: ArrayLike) -> tuple[FloatArray | float, FloatArray | float]:
        """(left, right) half widths [m] at arc length s [m]."""
        s = self._wrap(s)
        return (
            _like(np.interp(s, self.s_m, self.half_width_left_m), s),
            _like(np.interp(s, self.s_m, self.half_width_right_m), s),
        )

    def centerline(self, s: ArrayLike) -> tuple[FloatArray | float, ...]:
        """(x [m], y [m], heading [rad]) of the centreline at arc length s [m].

        Cubic Hermite interpolation between grid points with the exact derivatives
        (dx/ds = cos psi, dy/ds = sin psi, dpsi/ds = kappa), so the result is continuous and
        exact for a quadratic heading. For a closed track s wraps into [0, L), and the heading
        is that of the first lap.
        """
        s = self._wrap(s)
        i = np.clip(np.floor(s / self.ds_m).astype(np.intp), 0, self.s_m.size - 2)
        h = self.ds_m
        t = (s - self.s_m[i]) / h
        t2, t3 = t * t, t * t * t
        h00, h10 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t
        h01, h11 = -2 * t3 + 3 * t2, t3 - t2
        psi0, psi1 = self.heading_rad[i], self.heading_rad[i + 1]

        def hermite(p0, p1, m0, m1):
            return h00 * p0 + h10 * h * m0 + h01 * p1 + h11 * h * m1

        x = hermite(self.x_m[i], self.x_m[i + 1], np.cos(psi0), np.cos(psi1))
        y = hermite(self.y_m[i], self.y_m[i + 1], np.sin(psi0), np.sin(psi1))
        psi = hermite(psi0, psi1, self.curvature_1pm[i], self.curvature_1pm[i + 1])
        return _like(x, s), _like(y, s), _like(psi, s)

    def to_world(
        self, s: ArrayLike, n: ArrayLike, heading_error: ArrayLike
    ) -> tuple[FloatArray | float, ...]:
        """World pose (X [m], Y [m], yaw [rad]) of a Frenet pose.

        Args:
            s: arc length [m].
            n: lateral offset from the centreline [m], positive to the left.
            heading_error: vehicle yaw minus centreline heading [rad].
        """
        x, y, psi = self.centerline(s)
        n = np.asarray(n, dtype=np.float64)
        heading_error = np.asarray(heading_error, dtype=np.float64)
        X = x - n * np.sin(psi)
        Y = y + n * np.cos(psi)
        yaw = psi + heading_error
        return _like(X, X), _like(Y, Y), _like(yaw, yaw)

    def with_conditions(self, *, air_density_kgpm3=_KEEP, drs_zones=_KEEP) -> Track:
        """A copy of the track with its air density and / or DRS zones set (the arguments left
        out are kept; ``air_density_kgpm3=None`` or ``drs_zones=()`` clears them).

        ``drs_zones``: pairs ``(s_start, s_end)`` [m] in [0, L], each at least
        ``DRS_RAMP_M`` long; on a circuit a zone may cross the line (``s_end < s_start``).
        """
        from f1_env.track import conditions

        new = self._copy()
        if air_density_kgpm3 is not _KEEP:
            new.air_density_kgpm3 = conditions.check_air_density(air_density_kgpm3)
        if drs_zones is not _KEEP:
            new.drs_zones = conditions.check_drs_zones(drs_zones, self.length_m, self.closed)
        return new

    def with_half_widths(self, left_m: ArrayLike, right_m: ArrayLike) -> Track:
        """A copy of the track with new half widths on the same grid: ``left_m`` and
        ``right_m`` [m], one value per grid point (``s_m``), each > 0. The centreline, the
        air and the DRS zones are kept; the original is unchanged."""
        new = self._copy()
        for k, v in (("left_m", left_m), ("right_m", right_m)):
            w = _grid_array(v, k, self.s_m.size)
            _check_positive(w, k)
            setattr(new, f"half_width_{k}", w)
        warn_about_folds(f"track {self.name!r}", self.s_m, self.curvature_1pm,
                         new.half_width_left_m, new.half_width_right_m, stacklevel=2)  # fmt: skip
        return new

    def _copy(self) -> Track:
        """A shallow copy (the arrays are read-only, so they are shared)."""
        new = object.__new__(Track)
        new.__dict__.update(self.__dict__)
        return new

    def drs_zone_grid(self) -> FloatArray | None:
        """How far the DRS zones allow the flap open (0-1) at each grid point, with a
        ``DRS_RAMP_M`` ramp at each end; None when the track has none."""
        from f1_env.track import conditions

        if not self.drs_zones:
            return None
        return conditions.zone_grid(self.s_m, self.drs_zones, self.length_m, self.closed)

    def __repr__(self) -> str:
        kind = "closed" if self.closed else f"open, start {self.start_speed_mps:g} m/s"
        return (
            f"Track({self.name!r}, {self.length_m:.1f} m, {kind}, "
            f"{self.s_m.size} points, ds={self.ds_m:.4g} m)"
        )


def _like(values: FloatArray, ref: ArrayLike) -> FloatArray | float:
    """A Python float for 0-d input, the array otherwise."""
    return float(values) if np.ndim(ref) == 0 else np.asarray(values)
