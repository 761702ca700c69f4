"""Tests for the real circuits (f1_env/track/circuits, docs/tracks.md#real-circuits) and the
smoothing of CSV centrelines (``Track.from_csv(smoothing_m=...)``).

The surveyed points are the reference: with ``smoothing_m=0`` the centreline passes through
every one of them, with smoothing it keeps about ``smoothing_m`` RMS from them.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

import f1_env.track.builtin
from f1_env.reference import qss
from f1_env.track import Track
from f1_env.track import builtin as tracks

CIRCUITS = Path(f1_env.track.builtin.__file__).with_name("circuits")
REAL_LENGTH_KM = {  # official lap length of the layout surveyed
    "monza": 5.793,
    "spa": 7.004,
    "silverstone": 5.891,
    "suzuka": 5.807,
    "budapest": 4.381,
    "spielberg": 4.318,
    "austin": 5.513,
    "catalunya": 4.655,  # before turn 10 was reprofiled in 2021
    "hockenheim": 4.574,
    "melbourne": 5.303,  # before the 2022 reprofile
    "mexico_city": 4.304,
    "montreal": 4.361,
    "nuerburgring": 5.148,  # the Grand Prix circuit
    "sakhir": 5.412,
    "sao_paulo": 4.309,
    "sepang": 5.543,
    "shanghai": 5.451,
    "sochi": 5.848,
    "yas_marina": 5.554,  # before the 2021 reprofile
    "zandvoort": 4.307,  # before the 2020 rebuild
}
COUNTER_CLOCKWISE = ("austin", "sao_paulo", "yas_marina")
FILES = {name: CIRCUITS / f1_env.track.builtin._CIRCUIT_FILES[name] for name in REAL_LENGTH_KM}
# The tightest corners of these circuits (Monza's first chicane, Spielberg's turn 3, Spa's
# La Source) have centreline radii of 9.5-11 m in the surveyed data at every smoothing from
# 0.25 m to 1 m; the interpolating fit adds noise spikes of 5.7 m (Spa) and 6.2 m (Spielberg).
MIN_RADIUS_M = 9.0
# Four surveys keep a tighter spike after smoothing, in a slow corner: Austin's turn 1, Sakhir's
# turn 10 hairpin, Shanghai's turn 14 hairpin, Yas Marina's turn 7 hairpin.
TIGHT_SPIKE_RADIUS_M = {"austin": 7.0, "sakhir": 6.5, "shanghai": 4.5, "yas_marina": 8.0}


def surveyed_points(name):
    return np.loadtxt(FILES[name], delimiter=",", comments="#", usecols=(0, 1))


def distances_to_centreline(track, points):
    """Distance [m] from each point to the nearest point of the track's centreline."""
    s = np.linspace(0.0, track.length_m, 8 * track.s_m.size)
    x, y, _ = track.centerline(s)
    _, i = cKDTree(np.stack([x, y], axis=1)).query(points)
    s = s[i]
    for _ in range(4):  # Newton steps to the foot of the perpendicular
        x, y, psi = track.centerline(s)
        s = s + (points[:, 0] - x) * np.cos(psi) + (points[:, 1] - y) * np.sin(psi)
    x, y, _ = track.centerline(s)
    return np.hypot(points[:, 0] - x, points[:, 1] - y)


def smallest_radius_m(track):
    return 1.0 / float(np.max(np.abs(track.curvature_1pm)))


# --------------------------------------------------------------------------------------------
# The shipped circuits
# --------------------------------------------------------------------------------------------


def test_every_circuit_is_shipped_with_its_licence_and_registered():
    assert set(REAL_LENGTH_KM) == set(tracks.circuit_names())
    for path in FILES.values():
        assert path.is_file(), path
    assert "GNU LESSER GENERAL PUBLIC LICENSE" in (CIRCUITS / "LICENSE").read_text()
    source = (CIRCUITS / "SOURCE.md").read_text()
    assert "TUMFTM/racetrack-database" in source and "LGPL-3.0" in source


@pytest.mark.parametrize("name", list(REAL_LENGTH_KM))
def test_circuit_is_closed_with_its_real_length_and_corners(name):
    track = tracks.get(name)
    assert track.name == name and track.closed and track.start_speed_mps is None
    gap, heading_gap = track.closure_error()
    assert gap < 1e-6 and heading_gap < 1e-6
    # The TUM centrelines are 0.1-0.2 % shorter than the official lap.
    assert track.length_m == pytest.approx(1e3 * REAL_LENGTH_KM[name], rel=0.01)
    assert smallest_radius_m(track) > TIGHT_SPIKE_RADIUS_M.get(name, MIN_RADIUS_M)
    assert np.all(track.half_width_left_m > 3.0) and np.all(track.half_width_right_m > 3.0)
    turns = round(float(track.heading_rad[-1] - track.heading_rad[0]) / (2 * math.pi))
    # Suzuka is a figure of eight.
    assert turns == (0 if name == "suzuka" else 1 if name in COUNTER_CLOCKWISE else -1)


@pytest.mark.parametrize("name", ["spa", "spielberg"])
@pytest.mark.filterwarnings("ignore:.*edge folds over itself:UserWarning")  # Spa's spike
def test_interpolating_fit_has_radii_below_real_corners(name):
    track = Track.from_csv(FILES[name], smoothing_m=0)
    assert smallest_radius_m(track) < 0.7 * MIN_RADIUS_M


# Spielberg (the shortest) in the fast tests; one QSS lap compiles for several seconds.
@pytest.mark.parametrize(
    "name",
    [n if n == "spielberg" else pytest.param(n, marks=pytest.mark.slow) for n in REAL_LENGTH_KM],
)
def test_circuit_has_a_finite_qss_reference_lap(name):
    track = tracks.get(name)
    lap_s = float(qss.speed_profile(track).lap_time_s)
    assert math.isfinite(lap_s) and track.length_m / 100.0 < lap_s < track.length_m / 30.0


@pytest.mark.parametrize("name", list(REAL_LENGTH_KM)[:6])  # the table of docs/tracks.md
@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::UserWarning")  # Spa's fold, Suzuka's bridge, unsmoothed
def test_smoothing_makes_the_qss_lap_faster_by_a_few_percent(name):
    smoothed = tracks.get(name)
    # The interpolating fit on a grid of as many points as the smoothed track's (spacing
    # ~1.001 m, not 1 m): its QSS lap runs the program compiled for the smoothed track's grid
    # instead of compiling one of its own.
    length_m = Track.from_csv(FILES[name], smoothing_m=0, ds_m=10.0).length_m
    exact_track = Track.from_csv(
        FILES[name], smoothing_m=0, ds_m=length_m / (smoothed.s_m.size - 1)
    )
    assert exact_track.s_m.size == smoothed.s_m.size
    assert exact_track.ds_m == pytest.approx(1.0, abs=0.01)
    smooth = float(qss.speed_profile(smoothed).lap_time_s)
    exact = float(qss.speed_profile(exact_track).lap_time_s)
    assert 0.90 * exact < smooth < exact


# --------------------------------------------------------------------------------------------
# Smoothing
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["monza", "suzuka"])
@pytest.mark.filterwarnings("ignore:.*centreline crosses itself:UserWarning")  # Suzuka's bridge
def test_without_smoothing_the_centreline_passes_through_every_point(name):
    # A fine grid, so that the Hermite interpolation between grid points is exact to 1e-7 m.
    track = Track.from_csv(FILES[name], smoothing_m=0, ds_m=0.1)
    assert np.max(distances_to_centreline(track, surveyed_points(name))) < 1e-6
    again = Track.from_csv(FILES[name], smoothing_m=None, ds_m=0.1)
    for attr in ("curvature_1pm", "x_m", "y_m", "heading_rad", "half_width_left_m"):
        np.testing.assert_array_equal(getattr(again, attr), getattr(track, attr))


@pytest.mark.parametrize("name", ["spa", "budapest"])
@pytest.mark.parametrize("smoothing_m", [0.25, 0.5, 1.0])
def test_smoothing_keeps_about_smoothing_m_rms_from_the_points(name, smoothing_m):
    track = Track.from_csv(FILES[name], smoothing_m=smoothing_m)
    d = distances_to_centreline(track, surveyed_points(name))
    rms = float(np.sqrt(np.mean(d**2)))
    assert 0.5 * smoothing_m < rms < 2.0 * smoothing_m


def test_smoothing_is_on_by_default():
    default = Track.from_csv(FILES["spielberg"])
    explicit = Track.from_csv(FILES["spielberg"], smoothing_m=0.5)
    np.testing.assert_array_equal(default.curvature_1pm, explicit.curvature_1pm)
    assert default.length_m != Track.from_csv(FILES["spielberg"], smoothing_m=0).length_m
    np.testing.assert_array_equal(default.curvature_1pm, tracks.get("spielberg").curvature_1pm)


@pytest.mark.parametrize("smoothing_m", [-0.5, float("nan"), float("inf"), True, "0.5", [0.5]])
def test_bad_smoothing_raises_naming_it(smoothing_m):
    with pytest.raises(ValueError, match="smoothing_m"):
        Track.from_csv(FILES["spielberg"], smoothing_m=smoothing_m)


def test_smoothing_that_shrinks_the_circuit_to_a_point_raises_naming_it():
    with pytest.raises(ValueError, match=r"Spielberg.csv: smoothing_m: .* too large"):
        Track.from_csv(FILES["spielberg"], smoothing_m=1e4)
