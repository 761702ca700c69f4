"""Procedural circuits (f1_env.track.builtin.random_track): valid, simple, of F1 character and
reproducible, judged by checks written independently of the generator's own."""

import math

import numpy as np
import pytest

from f1_env.track import CLOSURE_TOL_POSITION_M
from f1_env.track import builtin as tracks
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
    assert track.heading_rad[-1] - track.heading_rad[0] == pytest.approx(2 * math.pi, abs=1e-3)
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


@pytest.mark.parametrize("seed", range(20))
def test_random_tracks_are_valid_circuits(seed):
    check_circuit(random_track(seed))


@pytest.mark.slow
def test_a_thousand_seeds_give_valid_circuits_of_f1_character():
    lengths, hairpins, long_straights, chicanes = [], 0, 0, 0
    for seed in range(1000):
        track = random_track(seed)
        check_circuit(track)
        lengths.append(track.length_m)
        k = np.abs(track.curvature_1pm)
        hairpins += 1.0 / k.max() < 30.0
        long_straights += max(runs(k < 1e-9)) * track.ds_m > 700.0
        sign = np.sign(track.curvature_1pm)
        chicanes += np.any((sign[:-60] * sign[60:]) < 0)  # a left and a right 60 m apart
    lengths = np.asarray(lengths)
    # Spread over the range, not piled at one end.
    assert lengths.min() < 3600 and lengths.max() > 6000 and 4000 < np.median(lengths) < 5500
    assert hairpins > 300 and long_straights > 200 and chicanes > 300


def test_a_seed_gives_the_same_circuit_and_seeds_differ():
    a, b, c = random_track(7), random_track(7), random_track(8)
    np.testing.assert_array_equal(a.curvature_1pm, b.curvature_1pm)
    np.testing.assert_array_equal(a.x_m, b.x_m)
    assert a.name == "random_7" and a.length_m != c.length_m
    assert tracks.random_track is random_track


@pytest.mark.parametrize("seed", range(10))
def test_varying_widths_give_valid_circuits_with_real_roads(seed):
    track = random_track(seed, widths="varying")
    check_circuit(track, width_range=(3.5, 8.0))
    left, right = track.half_width_left_m, track.half_width_right_m
    # The road changes along the lap, each side on its own, smoothly (no step of 1 cm in 1 m)
    # and continuously across the start line.
    assert np.ptp(left) > 0.5 and np.ptp(right) > 0.5
    assert np.abs(left - right).max() > 0.5
    for side in (left, right):
        assert np.abs(np.diff(side)).max() / track.ds_m < 0.05
        assert side[0] == pytest.approx(side[-1], abs=1e-9)
    again = random_track(seed, widths="varying")
    np.testing.assert_array_equal(again.half_width_left_m, left)
    # The layout is the uniform-width circuit's, where the edges leave it room.
    uniform = random_track(seed)
    if uniform.length_m == track.length_m:
        np.testing.assert_array_equal(uniform.curvature_1pm, track.curvature_1pm)


def test_varying_widths_span_narrow_and_wide_roads():
    varying = [random_track(seed, widths="varying") for seed in range(20)]
    sides = np.concatenate([np.concatenate([t.half_width_left_m, t.half_width_right_m])
                            for t in varying])  # fmt: skip
    same_layout = sum(t.length_m == random_track(i).length_m for i, t in enumerate(varying))
    assert same_layout >= 15
    # Real circuits run from about 3.5 m a side (Monza's and Budapest's tightest) to 8 m.
    assert sides.min() < 4.0 and sides.max() > 7.5
    assert 0.05 < np.mean(sides < 5.0) < 0.6


def test_random_track_reference_lap_is_finite():
    from f1_env.reference import qss

    for seed in (0, 1):
        profile = qss.speed_profile(random_track(seed))
        lap = float(profile.lap_time_s)
        # A 3-7 km circuit of this car: between a 330 km/h and a 120 km/h average.
        length = random_track(seed).length_m
        assert length / (330 / 3.6) < lap < length / (120 / 3.6)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(seed=-1), "seed: expected an integer >= 0"),
        (dict(seed=1.5), "seed: expected an integer >= 0"),
        (dict(seed="3"), "seed: expected an integer >= 0"),
        (dict(seed=0, half_width_m=0.5), "half_width_m"),
        (dict(seed=0, widths="wide"), "widths = 'wide': one of uniform, varying"),
        (dict(seed=0, widths="varying", half_width_m=6.0), "not with widths='varying'"),
    ],
)
def test_bad_input_is_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        random_track(**kwargs)
