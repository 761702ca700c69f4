"""Piecewise-linear curvature with its heading integrated exactly, and the corner table of
:meth:`f1_env.track.geometry.Track.from_corners` as curvature breakpoints."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from f1_env.track.checks import finite_1d

FloatArray = NDArray[np.float64]

_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)


class PiecewiseLinearCurvature:
    """kappa(s) linear on each segment [s0_i, s1_i]; segments are contiguous, jumps allowed.

    The heading psi(s) = int_0^s kappa is piecewise quadratic and evaluated exactly.
    """

    def __init__(self, s0: FloatArray, s1: FloatArray, k0: FloatArray, k1: FloatArray):
        self.s0, self.s1, self.k0 = s0, s1, k0
        length = s1 - s0
        self.slope = (k1 - k0) / length
        self.psi0 = np.concatenate([[0.0], np.cumsum(0.5 * (k0 + k1) * length)[:-1]])

    def _locate(self, s: FloatArray) -> tuple[NDArray[np.intp], FloatArray]:
        i = np.clip(np.searchsorted(self.s0, s, side="right") - 1, 0, self.s0.size - 1)
        return i, s - self.s0[i]

    def curvature(self, s: FloatArray) -> FloatArray:
        i, u = self._locate(s)
        return self.k0[i] + self.slope[i] * u

    def heading(self, s: FloatArray) -> FloatArray:
        i, u = self._locate(s)
        return self.psi0[i] + u * (self.k0[i] + 0.5 * self.slope[i] * u)

    def positions(self, grid_s: FloatArray) -> tuple[FloatArray, FloatArray]:
        """X, Y [m] at the grid points, starting at (0, 0) with heading 0."""
        nodes = np.unique(np.concatenate([grid_s, self.s0[1:]]))
        a, b = nodes[:-1], nodes[1:]
        half = 0.5 * (b - a)
        # Quadrature points lie strictly inside a sub-interval, hence inside one segment.
        sq = (0.5 * (a + b))[:, None] + half[:, None] * _GL_X[None, :]
        psi = self.heading(sq)
        dx = half * (np.cos(psi) @ _GL_W)
        dy = half * (np.sin(psi) @ _GL_W)
        x_nodes = np.concatenate([[0.0], np.cumsum(dx)])
        y_nodes = np.concatenate([[0.0], np.cumsum(dy)])
        idx = np.searchsorted(nodes, grid_s)
        return x_nodes[idx], y_nodes[idx]


def corner_segments(
    corners: Sequence[Sequence[float]], length_m: float
) -> PiecewiseLinearCurvature:
    """Validate a corner table and turn it into piecewise-linear curvature segments."""
    try:
        rows = list(corners)
    except TypeError:
        raise ValueError(f"corners: expected a sequence of 5-tuples, got {corners!r}") from None
    seg: list[tuple[float, float, float, float]] = []
    s_prev = 0.0
    for i, row in enumerate(rows):
        field = f"corners[{i}]"
        try:
            values = [float(v) for v in row]
        except (TypeError, ValueError):
            raise ValueError(
                f"{field}: expected 5 numbers (s_enter, s_apex_start, s_apex_end, "
                f"s_exit, R_signed), got {row!r}"
            ) from None
        if len(values) != 5:
            raise ValueError(
                f"{field}: expected 5 numbers (s_enter, s_apex_start, s_apex_end, "
                f"s_exit, R_signed), got {len(values)}: {row!r}"
            )
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"{field}: all values must be finite, got {row!r}")
        s_e, s_as, s_ae, s_x, radius = values
        if not (s_e <= s_as <= s_ae <= s_x) or not s_e < s_x:
            raise ValueError(
                f"{field}: need s_enter <= s_apex_start <= s_apex_end <= s_exit "
                f"and s_enter < s_exit, got {row!r}"
            )
        if radius == 0.0:
            raise ValueError(f"{field}: R_signed must be non-zero, got {radius!r}")
        if s_e < s_prev:
            what = "0" if i == 0 else f"previous s_exit {s_prev!r}"
            raise ValueError(
                f"{field}: s_enter {s_e!r} is before {what} (corners must be "
                f"sorted, must not overlap and must lie in [0, length_m])"
            )
        if s_x > length_m:
            raise ValueError(f"{field}: s_exit {s_x!r} is beyond length_m {length_m!r}")
        k = 1.0 / radius
        if s_e > s_prev:
            seg.append((s_prev, s_e, 0.0, 0.0))
        for a, b, ka, kb in ((s_e, s_as, 0.0, k), (s_as, s_ae, k, k), (s_ae, s_x, k, 0.0)):
            if b > a:
                seg.append((a, b, ka, kb))
        s_prev = s_x
    if length_m > s_prev:
        seg.append((s_prev, length_m, 0.0, 0.0))
    s0, s1, k0, k1 = (np.array(c, dtype=np.float64) for c in zip(*seg))
    return PiecewiseLinearCurvature(s0, s1, k0, k1)


def curvature_samples(s_m, curvature_1pm) -> tuple[PiecewiseLinearCurvature, FloatArray]:
    """The curvature linear between samples ``curvature_1pm`` [1/m] at ``s_m`` [m] (strictly
    increasing from 0), and the checked ``s_m``; a ``ValueError`` names the bad argument."""
    s = finite_1d(s_m, "s_m")
    k = finite_1d(curvature_1pm, "curvature_1pm")
    if k.size != s.size:
        raise ValueError(
            f"curvature_1pm: expected {s.size} values (one per s_m sample), got {k.size}"
        )
    if s.size < 2:
        raise ValueError(f"s_m: need at least 2 samples, got {s.size}")
    if s[0] != 0.0:
        raise ValueError(f"s_m: must start at 0, got {float(s[0])!r}")
    step = np.diff(s)
    bad = np.flatnonzero(step <= 0.0)
    if bad.size:
        raise ValueError(
            f"s_m: must be strictly increasing, got {float(s[bad[0]])!r} then "
            f"{float(s[bad[0] + 1])!r} at index {bad[0] + 1}"
        )
    return PiecewiseLinearCurvature(s[:-1], s[1:], k[:-1], k[1:]), s
