"""Tests for f1_env.track (Track) and f1_env.track.builtin (built-in tracks).

Geometry is checked against analytic results (circle, straight, ellipse) and against an
independent re-implementation of the seed's kappa(s); built-in circuits against closure,
self-intersection, edge clearance and the features their docstrings promise.
"""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.special import ellipe

from f1_env.track import CLOSURE_TOL_HEADING_RAD, CLOSURE_TOL_POSITION_M, MAX_CSV_POINTS, Track
from f1_env.track import builtin as tracks

DATA = Path(__file__).parent / "data"
ELLIPSE_CSV = DATA / "ellipse_300x200.csv"  # a = 300 m, b = 200 m, 200 points uniform in angle
ELLIPSE_A_M, ELLIPSE_B_M = 300.0, 200.0

SEED_CORNERS = [  # the seed's corner table, docs/physics.md#track-geometry
    (350.0, 430.0, 520.0, 600.0, +150.0),
    (800.0, 840.0, 900.0, 950.0, +40.0),
    (980.0, 1010.0, 1040.0, 1080.0, -40.0),
    (1300.0, 1360.0, 1440.0, 1500.0, -25.0),
    (1900.0, 1990.0, 2200.0, 2300.0, +200.0),
]
CLOSED_TRACKS = ["gp_circuit", "short_circuit"]


def seed_kappa(s):
    """The seed's kappa_track(s), re-implemented in numpy (docs/physics.md#track-geometry)."""
    s = np.asarray(s, dtype=np.float64)
    out = np.zeros_like(s)
    for s_e, s_as, s_ae, s_x, radius in SEED_CORNERS:
        ramp_in = np.clip((s - s_e) / (s_as - s_e), 0.0, 1.0)
        ramp_out = np.clip((s_x - s) / (s_x - s_ae), 0.0, 1.0)
        on_arc = ((s >= s_e) & (s <= s_x)).astype(np.float64)
        out = out + on_arc * np.minimum(ramp_in, ramp_out) / radius
    return out


def cumtrapz(y, x):
    return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(x))])


def count_self_intersections(x, y):
    """Proper crossings between non-adjacent segments of the polyline (x, y)."""
    p = np.stack([x, y], axis=1)
    a, b = p[:-1], p[1:]
    n_seg = len(a)
    seg_len = np.hypot(*(b - a).T)
    # Two segments no longer than h can only cross if their midpoints are within h.
    pairs = cKDTree(0.5 * (a + b)).query_pairs(seg_len.max() * 1.001, output_type="ndarray")
    i, j = pairs.min(axis=1), pairs.max(axis=1)
    keep = (j - i > 1) & ~((i == 0) & (j == n_seg - 1))
    i, j = i[keep], j[keep]

    def orient(p1, p2, p3):
        return np.sign(
            (p2[:, 0] - p1[:, 0]) * (p3[:, 1] - p1[:, 1])
            - (p2[:, 1] - p1[:, 1]) * (p3[:, 0] - p1[:, 0])
        )

    crosses = (orient(a[i], b[i], a[j]) * orient(a[i], b[i], b[j]) < 0) & (
        orient(a[j], b[j], a[i]) * orient(a[j], b[j], b[i]) < 0
    )
    return int(np.count_nonzero(crosses))


def corner_runs(track):
    """(s_start, s_end, signed minimum radius) of every run of non-zero curvature."""
    k = track.curvature_1pm
    nz = np.abs(k) > 1e-12
    edges = np.flatnonzero(np.diff(nz.astype(np.int8)))
    starts = list(edges[nz[edges + 1]] + 1)
    ends = list(edges[~nz[edges + 1]])
    if nz[0]:
        starts.insert(0, 0)
    if nz[-1]:
        ends.append(len(k) - 1)
    runs = []
    for i0, i1 in zip(starts, ends):
        seg = k[i0 : i1 + 1]
        peak = seg[np.argmax(np.abs(seg))]
        runs.append((track.s_m[i0], track.s_m[i1], 1.0 / peak))
    return runs


def longest_straight_m(track):
    """Longest run of zero curvature [m], wrapping over s = 0 on closed tracks."""
    zero = np.abs(track.curvature_1pm) <= 1e-12
    if track.closed:
        zero = np.concatenate([zero[:-1], zero[:-1]])
    best = run = 0
    for z in zero:
        run = run + 1 if z else 0
        best = max(best, run)
    return (best - 1) * track.ds_m


# --------------------------------------------------------------------------------------------
# Analytic shapes
# --------------------------------------------------------------------------------------------


def test_circle_from_curvature_closes_and_matches_analytic_circle():
    radius = 80.0
    length = 2 * math.pi * radius
    s = np.linspace(0.0, length, 37)
    track = Track.from_curvature(s, np.full(s.shape, 1 / radius), 6.0, True)
    assert track.closed and track.start_speed_mps is None
    assert track.length_m == pytest.approx(length, rel=1e-15)
    gap, heading_gap = track.closure_error()
    assert gap < 1e-9 and heading_gap < 1e-12
    np.testing.assert_allclose(track.x_m, radius * np.sin(track.s_m / radius), atol=1e-9)
    np.testing.assert_allclose(track.y_m, radius * (1 - np.cos(track.s_m / radius)), atol=1e-9)
    np.testing.assert_allclose(track.heading_rad, track.s_m / radius, atol=1e-12)
    assert track.heading_rad[-1] == pytest.approx(2 * math.pi)
    # Between grid points too.
    sq = np.random.default_rng(0).uniform(0.0, length, 500)
    x, y, psi = track.centerline(sq)
    np.testing.assert_allclose(x, radius * np.sin(sq / radius), atol=1e-7)
    np.testing.assert_allclose(y, radius * (1 - np.cos(sq / radius)), atol=1e-7)
    np.testing.assert_allclose(psi, sq / radius, atol=1e-12)


def test_straight_has_zero_heading():
    track = Track.from_curvature([0.0, 500.0], [0.0, 0.0], 5.0, False, start_speed_mps=10.0)
    assert track.s_m.size == 501 and track.ds_m == 1.0
    np.testing.assert_array_equal(track.heading_rad, 0.0)
    np.testing.assert_allclose(track.x_m, track.s_m, atol=1e-12)
    np.testing.assert_array_equal(track.y_m, 0.0)
    straight = Track.from_corners([], 200.0, 5.0, False, start_speed_mps=0.0)
    np.testing.assert_array_equal(straight.curvature_1pm, 0.0)
    np.testing.assert_array_equal(straight.heading_rad, 0.0)


def test_from_curvature_interpolates_linearly_and_integrates_heading_exactly():
    s = np.array([0.0, 10.0, 25.0, 27.5, 60.0])
    k = np.array([0.0, 0.01, -0.02, 0.0, 0.005])
    track = Track.from_curvature(s, k, 4.0, False, start_speed_mps=1.0, ds_m=0.1)
    np.testing.assert_allclose(track.curvature(s), k, atol=1e-15)
    sq = np.random.default_rng(1).uniform(0.0, 60.0, 200)
    np.testing.assert_allclose(track.curvature(sq), np.interp(sq, s, k), atol=1e-12)
    fine = np.linspace(0.0, 60.0, 600_001)
    psi = cumtrapz(np.interp(fine, s, k), fine)
    np.testing.assert_allclose(track.heading_rad, np.interp(track.s_m, fine, psi), atol=1e-9)


def test_grid_spacing_is_adjusted_to_fit_length():
    track = Track.from_corners([], 100.4, 5.0, False, start_speed_mps=0.0, ds_m=1.0)
    assert track.s_m.size == 101
    assert track.ds_m == pytest.approx(1.004)
    assert track.s_m[0] == 0.0 and track.s_m[-1] == 100.4


def test_from_corners_reproduces_seed_curvature_and_centreline():
    track = Track.from_corners(SEED_CORNERS, 3100.0, 6.0, False, start_speed_mps=60.0)
    s = np.random.default_rng(2).uniform(0.0, 3100.0, 2000)
    np.testing.assert_allclose(track.curvature(s), seed_kappa(s), atol=1e-12)
    np.testing.assert_allclose(track.curvature_1pm, seed_kappa(track.s_m), atol=1e-15)
    fine = np.linspace(0.0, 3100.0, 310_001)  # 1 cm
    psi = cumtrapz(seed_kappa(fine), fine)
    x, y = cumtrapz(np.cos(psi), fine), cumtrapz(np.sin(psi), fine)
    idx = np.arange(0, fine.size, 100)
    np.testing.assert_allclose(track.heading_rad, psi[idx], atol=1e-6)
    np.testing.assert_allclose(track.x_m, x[idx], atol=1e-4)
    np.testing.assert_allclose(track.y_m, y[idx], atol=1e-4)


def test_per_side_widths():
    track = Track.from_corners(
        [],
        100.0,
        None,
        False,
        start_speed_mps=0.0,
        half_width_left_m=4.0,
        half_width_right_m=np.linspace(5.0, 7.0, 101),
    )
    np.testing.assert_array_equal(track.half_width_left_m, 4.0)
    left, right = track.half_widths(50.0)
    assert left == 4.0 and right == pytest.approx(6.0)
    track = Track.from_curvature(
        [0.0, 50.0, 100.0],
        [0.0, 0.0, 0.0],
        [3.0, 4.0, 5.0],
        False,
        start_speed_mps=0.0,
        half_width_right_m=2.5,
    )
    left, right = track.half_widths(np.array([25.0, 75.0]))
    np.testing.assert_allclose(left, [3.5, 4.5])
    np.testing.assert_allclose(right, [2.5, 2.5])


# --------------------------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------------------------


def test_from_csv_recovers_ellipse_length_curvature_and_widths():
    a, b = ELLIPSE_A_M, ELLIPSE_B_M
    track = Track.from_csv(ELLIPSE_CSV, smoothing_m=0)  # exact points: the interpolating spline
    assert track.name == "ellipse_300x200" and track.closed
    assert track.start_speed_mps is None
    perimeter = 4 * a * ellipe(1 - (b / a) ** 2)
    assert track.length_m == pytest.approx(perimeter, rel=1e-6)
    # Uniform in arc length.
    step = np.hypot(np.diff(track.x_m), np.diff(track.y_m))
    np.testing.assert_allclose(step, track.ds_m, rtol=1e-5)
    # Starts at the first CSV point, drives counter-clockwise (positive curvature).
    assert (track.x_m[0], track.y_m[0]) == pytest.approx((a, 0.0))
    assert track.heading_rad[0] == pytest.approx(math.pi / 2)
    theta = np.arctan2(track.y_m / b, track.x_m / a)
    kappa = a * b / (a**2 * np.sin(theta) ** 2 + b**2 * np.cos(theta) ** 2) ** 1.5
    np.testing.assert_allclose(track.curvature_1pm, kappa, rtol=2e-3)
    np.testing.assert_allclose((track.x_m / a) ** 2 + (track.y_m / b) ** 2, 1.0, atol=1e-6)
    np.testing.assert_allclose(track.half_width_left_m, 5.0 + np.cos(theta), atol=1e-3)
    np.testing.assert_allclose(track.half_width_right_m, 6.0 + 0.5 * np.sin(2 * theta), atol=1e-3)
    gap, heading_gap = track.closure_error()
    assert gap < 1e-9 and heading_gap < 1e-9
    assert track.heading_rad[-1] - track.heading_rad[0] == pytest.approx(2 * math.pi)


def test_from_csv_accepts_plain_header_and_repeated_closing_point(tmp_path):
    lines = ELLIPSE_CSV.read_text().splitlines()
    path = tmp_path / "plain.csv"
    path.write_text("\n".join([lines[0].lstrip("# ")] + lines[1:] + [lines[1]]) + "\n")
    track = Track.from_csv(path, name="plain", ds_m=2.0)
    reference = Track.from_csv(ELLIPSE_CSV, ds_m=2.0)
    assert track.name == "plain"
    assert track.length_m == pytest.approx(reference.length_m, rel=1e-12)
    np.testing.assert_allclose(track.curvature_1pm, reference.curvature_1pm, atol=1e-12)


# --------------------------------------------------------------------------------------------
# Queries
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["gp_circuit", "seed_sector"])
def test_to_world_offsets_to_the_left_for_positive_n(name):
    track = tracks.get(name)
    rng = np.random.default_rng(3)
    s = rng.uniform(0.0, track.length_m, 300)
    n = rng.uniform(-6.0, 6.0, 300)
    x, y, psi = track.centerline(s)
    X, Y, yaw = track.to_world(s, n, 0.0)
    np.testing.assert_allclose(np.hypot(X - x, Y - y), np.abs(n), atol=1e-9)
    # cross(tangent, offset) has the sign of n: positive n is to the left.
    cross = np.cos(psi) * (Y - y) - np.sin(psi) * (X - x)
    np.testing.assert_allclose(cross, n, atol=1e-9)
    np.testing.assert_allclose(yaw, psi)
    _, _, yaw = track.to_world(s, n, 0.25)
    np.testing.assert_allclose(yaw, psi + 0.25)
    Xs, Ys, yaws = track.to_world(100.0, 2.0, -0.1)
    assert all(isinstance(v, float) for v in (Xs, Ys, yaws))


def test_centerline_is_continuous_and_consistent_with_grid():
    track = tracks.get("short_circuit")
    x, y, psi = track.centerline(track.s_m[:-1])
    np.testing.assert_allclose(x, track.x_m[:-1], atol=1e-9)
    np.testing.assert_allclose(y, track.y_m[:-1], atol=1e-9)
    np.testing.assert_allclose(psi, track.heading_rad[:-1], atol=1e-12)
    s = np.linspace(0.0, track.length_m, 20_001)
    x, y, _ = track.centerline(s)
    # Chord = arc to within arc**2 / (24 R**2) = 2e-6 at the 18 m hairpin; a jump would be far more.
    np.testing.assert_allclose(np.hypot(np.diff(x), np.diff(y)), np.diff(s), rtol=1e-5)


@pytest.mark.parametrize("name", CLOSED_TRACKS)
def test_closed_tracks_wrap_s(name):
    track = tracks.get(name)
    L = track.length_m
    s = np.random.default_rng(4).uniform(0.0, L, 100)
    for shift in (L, 3 * L, -L):
        np.testing.assert_allclose(track.curvature(s + shift), track.curvature(s), atol=1e-12)
        np.testing.assert_allclose(
            track.centerline(s + shift)[:2], track.centerline(s)[:2], atol=1e-6
        )
        np.testing.assert_allclose(track.half_widths(s + shift), track.half_widths(s))
    assert track.centerline(L)[:2] == pytest.approx(track.centerline(0.0)[:2])


def test_open_tracks_clip_s():
    track = tracks.get("seed_sector")
    assert track.centerline(-10.0) == track.centerline(0.0)
    assert track.centerline(track.length_m + 50.0) == track.centerline(track.length_m)
    assert track.curvature(1e6) == track.curvature(track.length_m)


def test_scalar_in_scalar_out_array_in_array_out():
    track = tracks.get("gp_circuit")
    assert isinstance(track.curvature(1000.0), float)
    assert track.curvature(np.array([1000.0, 2000.0])).shape == (2,)
    assert track.curvature(np.zeros((3, 4))).shape == (3, 4)


# --------------------------------------------------------------------------------------------
# Built-in tracks
# --------------------------------------------------------------------------------------------


def test_names_and_cache():
    assert tracks.names() == ["seed_sector", "gp_circuit", "short_circuit"]
    circuits = ["monza", "spa", "silverstone", "suzuka", "budapest", "spielberg"]
    assert tracks.circuit_names()[:6] == circuits and len(tracks.circuit_names()) == 20
    circuits = tracks.circuit_names()
    assert tracks.all_names() == tracks.names() + circuits
    assert tracks.is_known("random_12") and not tracks.is_known("random_x")
    assert tracks.get("random_12").length_m == tracks.random_track(12).length_m
    assert tracks.get("gp_circuit") is tracks.get("gp_circuit")
    with pytest.raises(ValueError):  # cached arrays are read-only
        tracks.get("gp_circuit").curvature_1pm[0] = 1.0
    with pytest.raises(ValueError, match="gp_circuit"):
        tracks.get("nordschleife")


def test_seed_sector():
    track = tracks.get("seed_sector")
    assert track.length_m == 3100.0 and not track.closed
    assert track.start_speed_mps == 60.0
    assert track.s_m.size == 3101 and track.ds_m == 1.0
    np.testing.assert_array_equal(track.half_width_left_m, 6.0)
    np.testing.assert_array_equal(track.half_width_right_m, 6.0)
    np.testing.assert_allclose(track.curvature_1pm, seed_kappa(track.s_m), atol=1e-15)
    # The sector does not close (the seed's own observation).
    assert track.closure_error()[0] > 100.0
    assert "seed_sector" in repr(track)


@pytest.mark.parametrize("name", CLOSED_TRACKS)
def test_closed_builtin_tracks_close_and_do_not_self_intersect(name):
    track = tracks.get(name)
    assert track.closed and track.start_speed_mps is None
    gap, heading_gap = track.closure_error()
    assert gap < CLOSURE_TOL_POSITION_M and heading_gap < CLOSURE_TOL_HEADING_RAD
    assert gap < 1e-9 and heading_gap < 1e-9  # solved, not just within tolerance
    assert abs(track.heading_rad[-1] - track.heading_rad[0]) == pytest.approx(2 * math.pi)
    assert count_self_intersections(track.x_m, track.y_m) == 0
    np.testing.assert_array_equal(track.half_width_left_m, 6.0)
    np.testing.assert_array_equal(track.half_width_right_m, 6.0)
    # Edge clearance: points more than 50 m apart along the track are > 12 m + 10 m apart.
    p = np.stack([track.x_m[:-1], track.y_m[:-1]], axis=1)
    clearance = 2 * 6.0 + 10.0
    pairs = cKDTree(p).query_pairs(clearance, output_type="ndarray")
    ds = np.abs(track.s_m[pairs[:, 0]] - track.s_m[pairs[:, 1]])
    ds = np.minimum(ds, track.length_m - ds)
    assert np.all(ds <= 50.0), "non-neighbouring parts of the track overlap"


def test_self_intersection_detector_finds_a_crossing():
    t = np.linspace(0.1, 2 * math.pi + 0.1, 400)  # the crossing falls inside segments
    assert count_self_intersections(np.sin(t), np.sin(t) * np.cos(t)) == 1  # figure eight
    assert count_self_intersections(np.cos(t), np.sin(t)) == 0


def test_gp_circuit_features():
    track = tracks.get("gp_circuit")
    assert 4500.0 <= track.length_m <= 5500.0
    assert track.heading_rad[-1] == pytest.approx(2 * math.pi)  # counter-clockwise
    assert longest_straight_m(track) >= 1000.0
    runs = corner_runs(track)
    radii = np.array([r for _, _, r in runs])
    assert np.any(np.abs(radii) <= 25.0), "hairpin"
    assert np.any((np.abs(radii) >= 150.0) & (np.abs(radii) <= 400.0)), "sweeper"
    chicane = [
        (a, b)
        for a, b in zip(runs[:-1], runs[1:])
        if a[2] * b[2] < 0
        and b[0] - a[1] <= 200.0
        and 30.0 <= abs(a[2]) <= 50.0
        and 30.0 <= abs(b[2]) <= 50.0
    ]
    assert chicane, "chicane"


def test_short_circuit_features():
    track = tracks.get("short_circuit")
    assert 2000.0 <= track.length_m <= 2500.0
    assert track.heading_rad[-1] == pytest.approx(-2 * math.pi)  # clockwise
    radii = np.abs([r for _, _, r in corner_runs(track)])
    assert np.all(radii <= 100.0), "slow and medium corners only"
    assert np.any(radii <= 25.0)
    assert longest_straight_m(track) < 500.0


# --------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------

GOOD = dict(length_m=3100.0, half_width_m=6.0, closed=False, start_speed_mps=60.0)


def corners_with(index, row):
    rows = list(SEED_CORNERS)
    rows[index] = row
    return rows


@pytest.mark.parametrize(
    "corners, field",
    [
        (corners_with(2, (940.0, 1010.0, 1040.0, 1080.0, -40.0)), r"corners\[2\]"),  # overlap
        (list(reversed(SEED_CORNERS)), r"corners\[1\]"),  # unsorted
        (corners_with(0, (350.0, 430.0, 520.0, 600.0)), r"corners\[0\]"),  # 4 values
        (corners_with(0, (350.0, 430.0, float("nan"), 600.0, 150.0)), r"corners\[0\]"),
        (corners_with(0, (350.0, 430.0, 520.0, float("inf"), 150.0)), r"corners\[0\]"),
        (corners_with(1, (800.0, 840.0, 900.0, 950.0, 0.0)), r"corners\[1\]"),  # R = 0
        (corners_with(1, (800.0, 900.0, 840.0, 950.0, 40.0)), r"corners\[1\]"),  # order
        (corners_with(1, (800.0, 800.0, 800.0, 800.0, 40.0)), r"corners\[1\]"),  # empty
        (corners_with(0, (-10.0, 430.0, 520.0, 600.0, 150.0)), r"corners\[0\]"),  # before 0
        (corners_with(4, (1900.0, 1990.0, 2200.0, 3200.0, 200.0)), r"corners\[4\]"),  # beyond L
        ([("a", 1, 2, 3, 4)], r"corners\[0\]"),
        (42, "corners"),
    ],
)
def test_bad_corners(corners, field):
    with pytest.raises(ValueError, match=field):
        Track.from_corners(corners, **GOOD)


@pytest.mark.parametrize(
    "override, field",
    [
        (dict(length_m=0.0), "length_m"),
        (dict(length_m=-5.0), "length_m"),
        (dict(length_m=float("nan")), "length_m"),
        (dict(ds_m=0.0), "ds_m"),
        (dict(ds_m=float("inf")), "ds_m"),
        (dict(half_width_m=0.0), "half_width_m"),
        (dict(half_width_m=-1.0), "half_width_m"),
        (dict(half_width_m=float("nan")), "half_width_m"),
        (dict(half_width_m=np.full(50, 6.0)), "half_width_m"),
        (dict(half_width_m=None), "half_width_m"),
        (dict(half_width_left_m=-1.0), "half_width_left_m"),
        (dict(half_width_right_m=np.full(3101, np.inf)), "half_width_right_m"),
        (dict(start_speed_mps=None), "start_speed_mps"),
        (dict(start_speed_mps=-1.0), "start_speed_mps"),
        (dict(start_speed_mps=float("nan")), "start_speed_mps"),
        (dict(closed="yes"), "closed"),
        (dict(name=""), "name"),
    ],
)
def test_bad_corner_track_arguments(override, field):
    with pytest.raises(ValueError, match=field):
        Track.from_corners(SEED_CORNERS, **{**GOOD, **override})


def test_closed_track_that_does_not_close_is_rejected():
    with pytest.raises(ValueError, match=r"closed.* m, heading gap .* mrad"):
        Track.from_corners(SEED_CORNERS, 3100.0, 6.0, True)
    # Closes in position but turns twice.
    s = np.linspace(0.0, 4 * math.pi * 50.0, 50)
    with pytest.raises(ValueError, match="closed"):
        Track.from_curvature(s, np.full(s.shape, 1 / 50.0), 6.0, True)
    # Near miss: a circle 2 cm too long.
    s = np.array([0.0, 2 * math.pi * 50.0 + 0.02])
    with pytest.raises(ValueError, match="closed"):
        Track.from_curvature(s, np.full(2, 1 / 50.0), 6.0, True)


def test_closed_track_start_speed_is_rejected():
    s = np.linspace(0.0, 2 * math.pi * 50.0, 50)
    with pytest.raises(ValueError, match="start_speed_mps"):
        Track.from_curvature(s, np.full(s.shape, 1 / 50.0), 6.0, True, start_speed_mps=50.0)


@pytest.mark.parametrize(
    "s, k, field",
    [
        ([0.0, 1.0, 2.0], [[0.0, 0.0, 0.0]], "curvature_1pm"),  # 2-D
        ([0.0, 1.0, 2.0], [0.0, 0.0], "curvature_1pm"),  # length mismatch
        ([0.0, 1.0, 2.0], [0.0, float("nan"), 0.0], "curvature_1pm"),
        ([0.0, 1.0, float("inf")], [0.0, 0.0, 0.0], "s_m"),
        ([[0.0, 1.0, 2.0]], [0.0, 0.0, 0.0], "s_m"),
        ([1.0, 2.0, 3.0], [0.0, 0.0, 0.0], "s_m"),  # not from 0
        ([0.0, 2.0, 1.0], [0.0, 0.0, 0.0], "s_m"),  # not increasing
        ([0.0, 1.0, 1.0], [0.0, 0.0, 0.0], "s_m"),
        ([0.0], [0.0], "s_m"),
        (5.0, 0.0, "s_m"),
    ],
)
def test_bad_curvature_samples(s, k, field):
    with pytest.raises(ValueError, match=field):
        Track.from_curvature(s, k, 6.0, False, start_speed_mps=1.0)


def test_bad_sampled_widths_and_seam():
    s = [0.0, 1.0, 2.0]
    with pytest.raises(ValueError, match="half_width_m"):
        Track.from_curvature(s, [0.0] * 3, [6.0, 6.0], False, start_speed_mps=1.0)
    with pytest.raises(ValueError, match="half_width_left_m"):
        Track.from_curvature(
            s, [0.0] * 3, 6.0, False, start_speed_mps=1.0, half_width_left_m=[6.0, 0.0, 6.0]
        )
    radius = 50.0
    s = np.linspace(0.0, 2 * math.pi * radius, 5)
    k = np.full(5, 1 / radius)
    k[-1] += 1e-3
    with pytest.raises(ValueError, match="curvature_1pm"):
        Track.from_curvature(s, k, 6.0, True)
    with pytest.raises(ValueError, match="half_width_m"):
        Track.from_curvature(s, np.full(5, 1 / radius), [6.0, 6.0, 6.0, 6.0, 5.0], True)


def write_csv(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return path


def ellipse_rows(n=20):
    t = 2 * math.pi * np.arange(n) / n
    return [(300 * math.cos(a), 200 * math.sin(a), 6.0, 6.0) for a in t]


@pytest.mark.parametrize(
    "header, rows, field",
    [
        ("# x_m,y_m,w_tr_right_m", [r[:3] for r in ellipse_rows()], "w_tr_left_m"),
        ("# x_m,w_tr_right_m,w_tr_left_m", [r[1:] for r in ellipse_rows()], "y_m"),
        ("300,0,6,6", ellipse_rows()[1:], "x_m"),  # no header
        (
            "# x_m,y_m,w_tr_right_m,w_tr_left_m",
            [(float("nan"), 1.0, 6.0, 6.0)] + ellipse_rows()[1:],
            "x_m",
        ),
        (
            "# x_m,y_m,w_tr_right_m,w_tr_left_m",
            ellipse_rows()[:5] + [(0.0, 200.0, float("nan"), 6.0)] + ellipse_rows()[6:],
            "w_tr_right_m",
        ),
        (
            "# x_m,y_m,w_tr_right_m,w_tr_left_m",
            ellipse_rows()[:5] + [(0.0, 200.0, 6.0, -1.0)] + ellipse_rows()[6:],
            "w_tr_left_m",
        ),
        ("# x_m,y_m,w_tr_right_m,w_tr_left_m", ellipse_rows(5), "x_m"),  # too few points
        (
            "# x_m,y_m,w_tr_right_m,w_tr_left_m",
            ellipse_rows()[:3] + ellipse_rows()[2:],
            "x_m",
        ),  # duplicate point
    ],
)
def test_bad_csv(tmp_path, header, rows, field):
    path = write_csv(tmp_path / "bad.csv", header, rows)
    with pytest.raises(ValueError, match=field):
        Track.from_csv(path)


def test_query_with_non_finite_s_is_rejected():
    with pytest.raises(ValueError, match="s"):
        tracks.get("gp_circuit").curvature(float("nan"))


HEADER = "# x_m,y_m,w_tr_right_m,w_tr_left_m"


def test_csv_with_a_byte_order_mark_reads_like_one_without(tmp_path):
    plain = write_csv(tmp_path / "plain.csv", HEADER, ellipse_rows(40))
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    a, b = Track.from_csv(plain), Track.from_csv(bom)
    assert a.length_m == b.length_m
    np.testing.assert_array_equal(a.curvature_1pm, b.curvature_1pm)


@pytest.mark.parametrize("case", ["latin1", "huge_coordinate", "too_many_points"])
def test_bad_csv_files_give_one_line_naming_the_file(tmp_path, case):
    path = tmp_path / f"{case}.csv"
    if case == "latin1":
        write_csv(path, HEADER + ",Kurve", [(*r, "Südkurve") for r in ellipse_rows()])
        path.write_bytes(path.read_text().encode("latin-1"))
        match = "not UTF-8"
    elif case == "huge_coordinate":
        write_csv(path, HEADER, [(1e300, 0.0, 6.0, 6.0)] + ellipse_rows()[1:])
        match = "'x_m' must be within"
    else:
        n = MAX_CSV_POINTS + 1
        t = 2 * math.pi * np.arange(n) / n
        rows = np.stack([2e4 * np.cos(t), 2e4 * np.sin(t), np.full(n, 6.0), np.full(n, 6.0)], 1)
        path.write_text(HEADER + "\n" + "\n".join(f"{a:.3f},{b:.3f},6,6" for a, b, *_ in rows))
        match = f"more than {MAX_CSV_POINTS}"
    with pytest.raises(ValueError) as err:
        Track.from_csv(path)
    msg = str(err.value)
    assert msg.startswith(str(path)) and match in msg and "\n" not in msg, msg


def test_csv_whose_edge_folds_over_itself_warns_where(tmp_path):
    # A 300 x 40 m ellipse: its ends have a radius of 40**2 / 300 = 5.3 m, under the 6 m width.
    t = 2 * math.pi * np.arange(80) / 80
    rows = [(300 * math.cos(a), 40 * math.sin(a), 6.0, 6.0) for a in t]
    with pytest.warns(UserWarning, match=r"left edge folds over itself at s = \d+ m"):
        Track.from_csv(write_csv(tmp_path / "thin.csv", HEADER, rows))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Track.from_csv(write_csv(tmp_path / "wide.csv", HEADER, ellipse_rows(40)))


def test_csv_centreline_that_crosses_itself_warns_where(tmp_path):
    # A figure of eight (a lemniscate of Gerono, 800 x 200 m) from the tip of one lobe: the
    # centreline crosses at the origin, a quarter and three quarters of the way round.
    t = math.pi / 2 + 2 * math.pi * np.arange(200) / 200  # from the right-hand tip
    rows = [(400 * math.sin(a), 200 * math.sin(a) * math.cos(a), 4.0, 4.0) for a in t]
    with pytest.warns(UserWarning, match=r"crosses itself at s = \d+ m and s = \d+ m") as rec:
        track = Track.from_csv(write_csv(tmp_path / "eight.csv", HEADER, rows))
    (msg,) = [str(w.message) for w in rec if "crosses" in str(w.message)]
    s_a, s_b = map(float, re.findall(r"s = (\d+) m", msg))
    assert s_a == pytest.approx(0.25 * track.length_m, abs=10.0)
    assert s_b == pytest.approx(0.75 * track.length_m, abs=10.0)


def test_csv_of_collinear_points_is_rejected_naming_where_it_turns_back(tmp_path):
    rows = [(x, 0.0, 5.0, 5.0) for x in np.arange(0.0, 500.0, 10.0)]
    with pytest.raises(
        ValueError,
        match=r"x_m, y_m: the centreline turns back on itself at s = "
        r"\d+ m",
    ):
        Track.from_csv(write_csv(tmp_path / "line.csv", HEADER, rows))


@pytest.mark.parametrize("name", ["seed_sector", "gp_circuit"])  # open, closed
def test_a_padded_grid_looks_up_what_the_track_holds(name):
    """``padded`` (the optimal lap's kernels share one compiled program per padded size): at
    every progress, inside the track, at its ends and past them (folded or clamped), the
    curvature, widths and DRS zones are the unpadded track's, bit for bit; padding to fewer
    points than the track has is an error naming them."""
    import jax.numpy as jnp

    from f1_env.track import data as trackdata

    track = tracks.get(name)
    if track.closed:
        track = track.with_conditions(drs_zones=((100.0, 900.0),))
    td = trackdata.TrackData.from_track(track)
    n = td.curvature_1pm.shape[0]
    big = trackdata.padded(td, 2 * n + 3)
    assert big.curvature_1pm.shape == (2 * n + 3,)
    length = float(td.length_m)
    s = jnp.concatenate([jnp.linspace(-7.0, length + 7.0, 4001), jnp.asarray([0.0, length])])
    pairs = [
        (trackdata.curvature(td, s), trackdata.curvature(big, s)),
        (trackdata.half_widths(td, s)[0], trackdata.half_widths(big, s)[0]),
        (trackdata.half_widths(td, s)[1], trackdata.half_widths(big, s)[1]),
    ]
    if track.closed:
        pairs.append((td.drs_zone(s), big.drs_zone(s)))
    for plain, pad in pairs:
        np.testing.assert_array_equal(np.asarray(pad), np.asarray(plain))
    with pytest.raises(ValueError, match=f"has {n} grid points"):
        trackdata.padded(td, n - 1)


def test_chunked_arrays_look_up_what_the_arrays_hold():
    """ChunkedArray (one env's lookup arrays in 512-byte chunks): the same values as the
    array at every index, the last, partial chunk included, and the same interpolated
    samples of a track, in and out of jit."""
    import jax
    import jax.numpy as jnp

    from f1_env.track import data as trackdata

    x = jnp.sin(jnp.arange(300, dtype=jnp.float32) * 0.37)
    chunks = trackdata.ChunkedArray.of(x)
    assert chunks.shape == (300,) and [c.shape[0] for c in chunks.chunks] == [128, 128, 44]
    idx = jnp.asarray([0, 1, 127, 128, 129, 255, 256, 298, 299])
    np.testing.assert_array_equal(np.asarray(chunks[idx]), np.asarray(x[idx]))
    assert float(jax.jit(lambda c, i: c[i])(chunks, jnp.int32(200))) == float(x[200])

    td = trackdata.TrackData.from_track(tracks.get("seed_sector"))
    s = jnp.linspace(-5.0, float(td.length_m) + 5.0, 2001)
    for plain, chunked in (
        (trackdata.curvature(td, s), trackdata.curvature(trackdata.chunked(td), s)),
        (trackdata.half_widths(td, s)[1], trackdata.half_widths(trackdata.chunked(td), s)[1]),
    ):
        np.testing.assert_array_equal(np.asarray(chunked), np.asarray(plain))
