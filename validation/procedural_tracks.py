"""Procedural circuits (:func:`f1_env.track.procedural.random_track`) judged by checks written
independently of the generator's own (docs/tracks.md, "Procedural circuits").

* :func:`check_circuit` -- one circuit: closed, 3-7 km, widths in range, no corner tighter
  than 15 m, edges that neither fold (|kappa| w < 1) nor cross (every pair of 10 m edge
  segments, by the orientation test); raises AssertionError naming what fails.
* :func:`character` -- what makes a circuit of F1 character: a hairpin under 30 m, a straight
  over 700 m, a left and a right within 60 m.
* :func:`survey` -- :func:`check_circuit` and :func:`character` over many seeds, as counts.

``tests/test_procedural_tracks.py`` runs these on a few hundred seeds;
``benchmarks/procedural_tracks.py`` on a thousand.
"""

from __future__ import annotations

import math

import numpy as np

from f1_env.track import CLOSURE_TOL_POSITION_M
from f1_env.track.procedural import random_track


def _segments_cross(p, q):
    """Which segments of polyline ``p`` cross which of polyline ``q`` (proper crossings), by
    the orientation test on every pair."""
    a, b = p[:-1, None], p[1:, None]
    c, d = q[None, :-1], q[None, 1:]

    def orient(o, u, v):  # collinear points (one straight) within 1e-3 m^2 count as none
        cross = ((u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1])
                 - (u[..., 1] - o[..., 1]) * (v[..., 0] - o[..., 0]))  # fmt: skip
        return np.where(np.abs(cross) < 1e-3, 0.0, np.sign(cross))

    return (orient(a, b, c) * orient(a, b, d) < 0) & (orient(c, d, a) * orient(c, d, b) < 0)


def edges(track, step_m=10.0):
    k = max(1, int(round(step_m / track.ds_m)))
    h = track.heading_rad[::k]
    x, y = track.x_m[::k], track.y_m[::k]
    nx, ny = -np.sin(h), np.cos(h)
    wl, wr = track.half_width_left_m[::k], track.half_width_right_m[::k]
    left = np.stack([x + nx * wl, y + ny * wl], 1)
    right = np.stack([x - nx * wr, y - ny * wr], 1)
    return left, right


def runs(mask):
    """Lengths (in samples) of the circular runs of True in ``mask``."""
    if mask.all():
        return [mask.size]
    start = int(np.argmin(mask))  # a False sample: no run is split at the ends
    m = np.roll(mask, -start)
    out, n = [], 0
    for v in m:
        if v:
            n += 1
        elif n:
            out.append(n)
            n = 0
    return out + ([n] if n else [])


def check_circuit(track, width_range=(5.0, 8.0)):
    assert track.closed
    gap = math.hypot(track.x_m[-1] - track.x_m[0], track.y_m[-1] - track.y_m[0])
    assert gap < CLOSURE_TOL_POSITION_M
    turned = track.heading_rad[-1] - track.heading_rad[0]
    assert abs(turned - 2 * math.pi) <= 1e-3, turned
    assert 3000.0 <= track.length_m <= 7000.0
    k = np.abs(track.curvature_1pm[:-1])
    w = np.maximum(track.half_width_left_m, track.half_width_right_m)
    sides = np.concatenate([track.half_width_left_m, track.half_width_right_m])
    assert width_range[0] <= sides.min() and sides.max() <= width_range[1]
    assert 1.0 / k.max() >= 15.0 - 1e-6  # no corner tighter than a 15 m hairpin
    assert np.all(k * w[:-1] < 1.0)  # the inner edge never folds over itself
    # Every corner (a run of curvature) reaches at least the curvature of a 400 m sweeper.
    peaks = [seg.max() for seg in np.split(k, np.flatnonzero(np.diff(k > 0)) + 1) if seg[0] > 0]
    assert min(peaks) >= 1.0 / 400.0 - 1e-9
    straights = np.asarray(runs(k < 1e-9)) * track.ds_m
    assert straights.max() <= 1200.0 + 2 * track.ds_m
    left, right = edges(track)
    for p, q in ((left, left), (right, right), (left, right)):
        cross = _segments_cross(p, q)
        if p is q:  # a segment meets its neighbours at a shared point, not a crossing
            cross &= np.abs(np.subtract.outer(np.arange(len(p) - 1), np.arange(len(q) - 1))) > 1
        assert not cross.any(), f"{track.name}: its edges cross"


def character(track) -> dict[str, bool]:
    """A hairpin (a radius under 30 m), a straight over 700 m, a chicane (a left and a right
    60 m apart)."""
    k = np.abs(track.curvature_1pm)
    sign = np.sign(track.curvature_1pm)
    return dict(
        hairpin=bool(1.0 / k.max() < 30.0),
        long_straight=bool(max(runs(k < 1e-9)) * track.ds_m > 700.0),
        chicane=bool(np.any((sign[:-60] * sign[60:]) < 0)),
    )


def survey(seeds) -> dict:
    """:func:`check_circuit` and :func:`character` of ``random_track(seed)`` for each seed:
    ``circuits``, ``invalid`` (the seeds that fail a check, with what failed), the counts of
    each character, and the lengths' min, median and max [m]."""
    lengths, invalid = [], {}
    counts = dict(hairpin=0, long_straight=0, chicane=0)
    for seed in seeds:
        track = random_track(seed)
        try:
            check_circuit(track)
        except AssertionError as e:
            invalid[seed] = str(e) or "a check failed"
        for name, has in character(track).items():
            counts[name] += has
        lengths.append(track.length_m)
    lengths = np.asarray(lengths)
    return dict(
        circuits=len(lengths),
        invalid=invalid,
        **counts,
        length_min_m=float(lengths.min()),
        length_median_m=float(np.median(lengths)),
        length_max_m=float(lengths.max()),
    )
