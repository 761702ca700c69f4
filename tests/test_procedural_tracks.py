"""Procedural circuits (f1_env.track.builtin.random_track): valid, simple, of F1 character and
reproducible, judged by checks written independently of the generator's own
(:mod:`validation.procedural_tracks`)."""

import numpy as np
import pytest

from f1_env.track import builtin as tracks
from f1_env.track.procedural import random_track
from validation.procedural_tracks import check_circuit, survey


@pytest.mark.parametrize("seed", range(20))
def test_random_tracks_are_valid_circuits(seed):
    check_circuit(random_track(seed))


@pytest.mark.slow
def test_a_hundred_more_seeds_give_valid_circuits_of_f1_character():
    """Seeds 20-119 (0-19 are checked above): every one valid, and as many of F1 character as
    docs/tracks.md's thousand seeds (``benchmarks/procedural_tracks.py``) say, in the same
    proportions: over 30 % with a hairpin, over 20 % with a long straight, over 30 % with a
    chicane (seeds 20-119 have 97, 35 and 90)."""
    r = survey(range(20, 120))
    assert r["circuits"] == 100 and not r["invalid"], r["invalid"]
    # Spread over the range, not piled at one end.
    assert r["length_min_m"] < 3600 and r["length_max_m"] > 6000
    assert 4000 < r["length_median_m"] < 5500
    assert r["hairpin"] > 30 and r["long_straight"] > 20 and r["chicane"] > 30, r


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
