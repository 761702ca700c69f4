"""Corner-by-corner time deltas and width used (``corner_deltas``) and the report's section.

Synthetic runs with piecewise-constant speeds along a straight 1 km "track": the time through
a window is its length over the speed, so every delta is known in closed form.
"""

from __future__ import annotations

import math
import types

import numpy as np
import pytest

from f1_env.evaluation.metrics import corner_deltas, corner_spans, driver_summary
from f1_env.evaluation.report import PLOT_FILES, corners_markdown, report_markdown

LENGTH = 1000.0
CORNERS = [(200.0, 300.0, 50.0), (380.0, 450.0, 30.0), (800.0, 1000.0, 100.0)]
# 80 m before, 40 m after; corners 1 and 2 are 80 m apart (< 120 m), so the straight between
# them is split 40 : 80 (one third of it to corner 1); corner 3 is clipped at the track's end.
SPANS = [(120.0, 300.0 + 80.0 / 3.0), (300.0 + 80.0 / 3.0, 490.0), (720.0, 1000.0)]
U, V_OPT = 50.0, 70.0  # baseline and optimal lap: constant speeds [m/s]
V1, V2, BREAK = 40.0, 60.0, 500.0  # "slow_fast": 40 m/s up to 500 m, 60 m/s after
N_AMP, N_WAVE = 4.0, 500.0  # its lateral offset: 4 sin(2 pi s / 500) [m]


class StraightTrack:
    length_m = LENGTH
    s_m = np.linspace(0.0, LENGTH, 201)

    @staticmethod
    def half_widths(s):
        s = np.asarray(s, float)
        return 7.0 - s / 1000.0, np.full_like(s, 5.0)  # the left side narrows along the track


def run(t_of_s, speed_of_s, n_of_s, end_m=LENGTH, ds=0.5):
    s = np.arange(0.0, end_m + 1e-9, ds)
    return types.SimpleNamespace(
        s_m=s, time_s=t_of_s(s), speed_mps=speed_of_s(s), n_m=n_of_s(s), completed=end_m == LENGTH
    )


def constant(v, n=0.0, end_m=LENGTH):
    return run(lambda s: s / v, lambda s: np.full_like(s, v), lambda s: np.full_like(s, n), end_m)


def t_slow_fast(s):
    s = np.asarray(s, float)
    return np.where(s <= BREAK, s / V1, BREAK / V1 + (s - BREAK) / V2)


def n_wave(s):
    return N_AMP * np.sin(2 * np.pi * np.asarray(s, float) / N_WAVE)


RUNS = {
    "qss": constant(U, n=-1.0),
    "slow_fast": run(t_slow_fast, lambda s: np.where(s < BREAK, V1, V2), n_wave),
    "crashed": constant(45.0, end_m=600.0),  # ends on the straight before corner 3
}


@pytest.fixture(scope="module")
def result():
    return corner_deltas(StraightTrack(), RUNS, "qss", CORNERS, constant(V_OPT, n=2.0))


def test_windows_pad_split_and_clip():
    spans = corner_spans(CORNERS, LENGTH)
    assert np.allclose(spans, SPANS)
    assert spans[0][1] == spans[1][0]  # neighbours touch, no stretch counted twice
    # Far apart: the full margins; near the start: clipped at 0.
    far = corner_spans([(50.0, 100.0, 20.0), (400.0, 500.0, 20.0)], 2000.0)
    assert np.allclose(far, [(0.0, 140.0), (320.0, 540.0)])


def test_window_geometry(result):
    ws = result["windows"]
    assert [w["corner"] for w in ws] == [1, 2, 3]
    assert np.allclose([(w["s_start_m"], w["s_end_m"]) for w in ws], SPANS)
    assert np.allclose(
        [(w["corner_start_m"], w["corner_end_m"], w["min_radius_m"]) for w in ws], CORNERS
    )
    for w, (_, b) in zip(ws, SPANS):
        assert w["half_width_left_m"] == pytest.approx(7.0 - b / 1000.0)  # narrowest: at b
        assert w["half_width_right_m"] == pytest.approx(5.0)
    assert result["baseline"] == "qss"
    assert (result["pad_before_m"], result["pad_after_m"]) == (80.0, 40.0)


def test_time_deltas_to_the_baseline_and_the_optimum(result):
    for w, (a, b) in zip(result["windows"], SPANS):
        length = b - a
        d = w["drivers"]
        expect = float(t_slow_fast(b) - t_slow_fast(a))
        assert d["slow_fast"]["time_s"] == pytest.approx(expect, abs=1e-9)
        assert d["slow_fast"]["delta_to_baseline_s"] == pytest.approx(expect - length / U, abs=1e-9)
        assert d["slow_fast"]["delta_to_optimal_s"] == pytest.approx(
            expect - length / V_OPT, abs=1e-9
        )
        assert d["qss"]["delta_to_baseline_s"] == 0.0
        assert d["qss"]["delta_to_optimal_s"] == pytest.approx(length / U - length / V_OPT)
        assert w["optimal"]["time_s"] == pytest.approx(length / V_OPT)
    # Corners 1-2 at 40 m/s (slower than the baseline's 50), corner 3 at 60 m/s (faster).
    signs = [np.sign(w["drivers"]["slow_fast"]["delta_to_baseline_s"]) for w in result["windows"]]
    assert signs == [1, 1, -1]


def test_speed_and_width_used(result):
    for w, (a, b) in zip(result["windows"], SPANS):
        d = w["drivers"]
        dense = n_wave(np.linspace(a, b, 200_001))
        assert d["slow_fast"]["n_min_m"] == pytest.approx(dense.min(), abs=1e-3)
        assert d["slow_fast"]["n_max_m"] == pytest.approx(dense.max(), abs=1e-3)
        assert d["slow_fast"]["min_speed_mps"] == (V1 if b <= BREAK else V2)
        assert d["qss"]["n_min_m"] == d["qss"]["n_max_m"] == -1.0
        assert w["optimal"]["n_min_m"] == w["optimal"]["n_max_m"] == 2.0
    # Window 2 (326.7-490 m) holds the wave's trough at 375 m; from there it rises to 625 m,
    # so its largest offset is at the window's end.
    w2 = result["windows"][1]["drivers"]["slow_fast"]
    assert w2["n_min_m"] == pytest.approx(-N_AMP, abs=1e-3)
    assert w2["n_max_m"] == pytest.approx(N_AMP * math.sin(2 * math.pi * SPANS[1][1] / N_WAVE))


def test_a_run_that_did_not_cover_a_window(result):
    ws = result["windows"]
    for w, (a, b) in zip(ws[:2], SPANS[:2]):
        crashed = w["drivers"]["crashed"]
        assert crashed["delta_to_baseline_s"] == pytest.approx((b - a) / 45.0 - (b - a) / U)
    assert all(v is None for v in ws[2]["drivers"]["crashed"].values())
    total = result["totals"]["drivers"]["crashed"]
    assert total == {"time_s": None, "delta_to_baseline_s": None, "delta_to_optimal_s": None}


def test_totals_are_sums_over_the_windows(result):
    t = result["totals"]["drivers"]
    expect_time = sum(float(t_slow_fast(b) - t_slow_fast(a)) for a, b in SPANS)
    covered = sum(b - a for a, b in SPANS)
    assert t["slow_fast"]["time_s"] == pytest.approx(expect_time)
    assert t["slow_fast"]["delta_to_baseline_s"] == pytest.approx(expect_time - covered / U)
    assert t["slow_fast"]["delta_to_optimal_s"] == pytest.approx(expect_time - covered / V_OPT)
    assert t["qss"]["delta_to_baseline_s"] == 0.0
    assert result["totals"]["optimal"]["time_s"] == pytest.approx(covered / V_OPT)


def test_without_an_optimal_lap():
    c = corner_deltas(StraightTrack(), RUNS, "qss", CORNERS)
    assert all(w["optimal"] is None for w in c["windows"])
    assert all(w["drivers"]["slow_fast"]["delta_to_optimal_s"] is None for w in c["windows"])
    assert c["totals"]["optimal"] is None
    text = "\n".join(corners_markdown(c))
    assert "Δ to optimum" not in text and "slow_fast: Δ to QSS driver [s]" in text


def test_unknown_baseline():
    with pytest.raises(ValueError, match="baseline"):
        corner_deltas(StraightTrack(), RUNS, "nobody", CORNERS)


def _cells(line):
    return [c.strip() for c in line.strip().strip("|").split("|")]


def test_report_renders_the_corner_table(result):
    episode = dict(
        completed=True,
        lap_time_s=20.0,
        sector_times_s=[6.0, 7.0, 7.0],
        top_speed_mps=60.0,
        min_speed_mps=40.0,
        time_off_track_s=0.0,
        throttle_full_fraction=0.5,
        brake_full_fraction=0.1,
        steer_saturation_fraction=0.0,
        steer_sign_changes_per_s=0.1,
        gears_used=[3, 4],
        reason="lap_completed",
    )
    m = {
        "track": "straight",
        "track_length_m": LENGTH,
        "closed": False,
        "episodes": 1,
        "control_hz": 50.0,
        "baseline_driver": "qss",
        "qss_reference": {
            "lap_time_s": 20.0,
            "sector_times_s": [6.0, 7.0, 7.0],
            "top_speed_mps": 50.0,
            "min_speed_mps": 50.0,
        },
        "plots": dict(PLOT_FILES),
        "optimal": None,
        "drivers": {name: driver_summary(name, [episode]) for name in RUNS},
        "corners": result,
    }
    text = report_markdown(m)
    assert "## Corners" in text and "negative = faster" in text
    lines = text[text.index("## Corners") :].splitlines()
    header = next(line for line in lines if line.startswith("| Corner"))
    cols = _cells(header)
    assert "qss: Δ to QSS driver [s]" not in cols  # the baseline gets no delta to itself
    for name in ("slow_fast", "crashed"):
        for what in ("Δ to QSS driver [s]", "Δ to optimum [s]", "n used [m]"):
            assert f"{name}: {what}" in cols
    rows = {_cells(line)[0]: _cells(line) for line in lines if line.startswith("| T")}
    label = "T2 327-490 m, R 30 m"
    assert list(rows)[1] == label
    row = dict(zip(cols, rows[label]))
    a, b = SPANS[1]
    delta = float(t_slow_fast(b) - t_slow_fast(a)) - (b - a) / U
    assert row["slow_fast: Δ to QSS driver [s]"] == f"{delta:+.3f}"
    assert row["Road [m]"] == f"{-5.0:+.1f}..{7.0 - b / 1000.0:+.1f}"
    lo, hi = -N_AMP, N_AMP * math.sin(2 * math.pi * b / N_WAVE)
    assert row["slow_fast: n used [m]"] == f"{lo:+.1f}..{hi:+.1f}"
    assert row["qss: n used [m]"] == "-1.0..-1.0"
    assert row["optimum: n used [m]"] == "+2.0..+2.0"
    crashed_t3 = dict(zip(cols, list(rows.values())[2]))
    assert crashed_t3["crashed: Δ to QSS driver [s]"] == "-"
    total = dict(zip(cols, next(_cells(x) for x in lines if x.startswith("| **Total**"))))
    covered = sum(b - a for a, b in SPANS)
    t_all = sum(float(t_slow_fast(b) - t_slow_fast(a)) for a, b in SPANS)
    assert total["slow_fast: Δ to QSS driver [s]"] == f"{t_all - covered / U:+.3f}"
    assert total["slow_fast: Δ to optimum [s]"] == f"{t_all - covered / V_OPT:+.3f}"
    assert total["crashed: Δ to QSS driver [s]"] == "-"


def test_many_drivers_get_one_table_each(result):
    runs = {**RUNS, "third": constant(55.0)}
    c = corner_deltas(StraightTrack(), runs, "qss", CORNERS)
    text = "\n".join(corners_markdown(c))
    assert text.count("| Corner") == 3
    assert "### slow_fast" in text and "### crashed" in text and "### third" in text


def test_a_track_without_corners():
    assert corners_markdown(corner_deltas(StraightTrack(), RUNS, "qss", []))[-2:] == [
        "No corners found on this track.",
        "",
    ]


def test_the_windows_of_the_builtin_circuit_do_not_overlap():
    from f1_env.track import builtin
    from f1_env.viz.plots import corner_windows

    track = builtin.get("gp_circuit")
    corners = corner_windows(track, 12)
    spans = corner_spans(corners, track.length_m)
    assert len(spans) == len(corners) >= 5
    for (a, b), (c0, c1, _) in zip(spans, corners):
        assert 0.0 <= a <= c0 < c1 <= b <= track.length_m
    assert all(b0 <= a1 for (_, b0), (a1, _) in zip(spans, spans[1:]))
