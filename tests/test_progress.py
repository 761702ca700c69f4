"""Progress bars: shown on a terminal or with F1LAP_PROGRESS=1, silent in logs, with
F1LAP_PROGRESS=0 or without tqdm; the optimal-lap solve counts its IPOPT iterations."""

from __future__ import annotations

import re
import sys

import pytest

import f1_env.ocp as optimal
from f1_env.track import Track
from f1_env.track import builtin as tracks
from f1_env.util import progress


def _run_bar():
    with progress.bar(total=3, desc="laps", unit="lap") as pbar:
        for _ in range(3):
            pbar.update(1)
    return pbar


def test_bar_shows_when_asked(monkeypatch, capsys):
    pytest.importorskip("tqdm")
    monkeypatch.setenv("F1LAP_PROGRESS", "1")
    _run_bar()
    err = capsys.readouterr().err
    assert "laps:" in err and "/3 [" in err


@pytest.mark.parametrize("setting", ["", "0"])
def test_bar_is_silent_in_captured_output_or_when_switched_off(monkeypatch, capsys, setting):
    monkeypatch.setenv("F1LAP_PROGRESS", setting)
    _run_bar()
    assert capsys.readouterr().err == ""


def test_without_tqdm_bars_are_silent_and_lines_still_print(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "tqdm", None)  # import tqdm now fails
    monkeypatch.setenv("F1LAP_PROGRESS", "1")
    assert isinstance(_run_bar(), progress._Silent)
    progress.write("a line")
    assert capsys.readouterr().err == "a line\n"


@pytest.mark.slow
def test_the_optimal_lap_solve_reports_its_iterations(monkeypatch, capsys):
    pytest.importorskip("casadi")
    pytest.importorskip("tqdm")
    monkeypatch.setenv("F1LAP_PROGRESS", "1")
    # The point mass on test_optimal.py's chicane (1 100 m): the same compiled programs.
    corners = [c for c in tracks.SEED_SECTOR_CORNERS if c[3] <= 1100.0]
    track = Track.from_corners(
        corners,
        1100.0,
        tracks.HALF_WIDTH_M,
        False,
        name="first_1100m",
        start_speed_mps=tracks.SEED_SECTOR_START_SPEED_MPS,
    )
    lap = optimal.min_time_lap(track, model="point_mass", ds_m=20.0, cache=False, max_iter=4)
    assert lap.status == "Maximum_Iterations_Exceeded"
    err = capsys.readouterr().err
    assert "gear schedule 1/1" in err
    counts = [int(n) for n in re.findall(r"optimal lap first_1100m, IPOPT: (\d+)it", err)]
    assert counts and 1 <= max(counts) <= 4, err[-800:]  # counted up to max_iter
