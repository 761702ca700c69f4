"""The optimal lap's gear schedules (:mod:`f1_env.ocp.gears`): the environment's gearbox run
along a speed trace, and when a schedule is its lap's own."""

from __future__ import annotations

import numpy as np
import pytest

from f1_env.ocp import gears
from f1_env.ocp.model import RADAU_C
from f1_env.physics.params import VehicleParams

PARAMS = VehicleParams()
H = 10.0  # mesh interval [m]


def shift_speeds(params=PARAMS):
    """(upshift, downshift) road speeds [m/s] of each gear, from the gearbox's own figures."""
    pt = params.powertrain
    to_rpm = np.asarray(pt.gear_ratios) * 60.0 / (2.0 * np.pi) / float(pt.wheel_radius_m)
    return float(pt.upshift_rpm) / to_rpm, float(pt.downshift_rpm) / to_rpm


UP, DOWN = shift_speeds()


def trace(points):
    """(s, t, v) at 10 m nodes: speeds linear between ``points`` [(s, v)], and their times."""
    s_pts, v_pts = np.asarray(points, float).T
    s = np.arange(0.0, s_pts[-1] + 0.5 * H, H)
    v = np.interp(s, s_pts, v_pts)
    t = np.concatenate([[0.0], np.cumsum(np.diff(s) * 2.0 / (v[1:] + v[:-1]))])
    return s, t, v


def lap_and_schedule(kind, miss):
    """A lap that comes within 0.2 % of a shift speed, the gear it starts in, and the schedule
    of a lap like it whose speed there is ``miss`` (a fraction of the shift speed) beyond it.

    * burst into a gear: a straight whose top speed is just under 6th's upshift speed; the
      other lap's goes over it, into 7th and back;
    * dip into a gear: a corner whose apex is just over 3rd's downshift speed; the other's
      goes under it, into 2nd and back;
    * late upshift: a long straight, where the car gains speed slowly; the other lap is
      slower by ``miss`` and shifts into 7th later (or not at all).
    """
    if kind == "burst into a gear":
        gear0 = 5
        lap = [(0, 90.0), (600, UP[5] * 0.998), (1200, 70.0)]
        other = [(0, 90.0), (600, UP[5] * (1 + miss)), (1200, 70.0)]
    elif kind == "dip into a gear":
        gear0 = 4
        lap = [(0, 70.0), (500, DOWN[2] * 1.002), (1000, 70.0)]
        other = [(0, 70.0), (500, DOWN[2] * (1 - miss)), (1000, 70.0)]
    else:
        gear0 = 5
        lap = [(0, 100.0), (2000, UP[5] * 1.02), (2500, UP[5] * 1.02)]
        other = [(s, v * (1 - miss)) for s, v in lap]
    s, t, v = trace(lap)
    schedule = gears.gear_schedule(*trace(other), gear0, PARAMS)[0]
    return (s, t, v), gear0, schedule


def stage_s(s):
    return s[:-1, None] + RADAU_C[None, :] * H


KINDS = ["burst into a gear", "dip into a gear", "late upshift"]


@pytest.mark.parametrize("kind", KINDS)
def test_a_schedule_whose_shift_the_lap_grazes_is_the_laps_own(kind):
    (s, t, v), gear0, schedule = lap_and_schedule(kind, miss=0.002)
    points = stage_s(s)
    own = gears.gear_schedule(s, t, v, gear0, PARAMS)[0]
    # the lap's own schedule shifts differently, beyond the tolerance along the track
    assert not gears.same_shifts(own, schedule, points)
    assert gears.within_shift_speeds(schedule, s, t, v, gear0, PARAMS, points)
    assert gears.within_shift_speeds(own, s, t, v, gear0, PARAMS, points)


@pytest.mark.parametrize("kind", KINDS)
def test_a_schedule_whose_shift_the_lap_misses_by_more_is_not(kind):
    miss = 4.0 * gears.SHIFT_SPEED_TOLERANCE
    (s, t, v), gear0, schedule = lap_and_schedule(kind, miss=miss)
    points = stage_s(s)
    assert not gears.within_shift_speeds(schedule, s, t, v, gear0, PARAMS, points)
    # ... unless the tolerance allows for the miss
    wide = 1.5 * miss
    assert gears.within_shift_speeds(schedule, s, t, v, gear0, PARAMS, points, speed_tolerance=wide)
