"""Inputs that once ran out of memory, broadcast late or were taken as something else: each
is refused at once with one line naming the argument and its bound, and every track
constructor warns of an edge that folds over itself as ``Track.from_csv`` does."""

import warnings

import gymnasium
import numpy as np
import pytest

import f1_env  # noqa: F401 - registers the envs
from f1_env.envs import core, options
from f1_env.physics.params import Powertrain, VehicleParams
from f1_env.track import builtin as tracks
from f1_env.track.geometry import Track
from f1_env.track.procedural import random_track


def open_track(corners):
    return Track.from_corners(corners, 100.0, 6.0, False, start_speed_mps=10.0)


def one_line(exc_info) -> str:
    text = str(exc_info.value)
    assert "\n" not in text
    return text


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: VehicleParams().replace(**{"chassis.mass_kg": 1e30}),
         "Chassis.mass_kg = 1e+30"),
        (lambda: Powertrain(gear_ratios=[[3, 2], [1.5, 1]]),
         "Powertrain.gear_ratios has shape (2, 2)"),
        (lambda: VehicleParams.preset(["a"]), "unknown preset ['a']"),
        (lambda: Track.from_corners([], 1e12, 6.0, False, start_speed_mps=10.0),
         "at most 1000000 grid"),
        (lambda: random_track(True), "seed: expected an integer >= 0, got True"),
        (lambda: options.seed_key(True), "seed = True: must be an integer >= 0"),
        (lambda: core.make_params(tracks.get("seed_sector"), laps=10**9),
         "laps = 1000000000: must be an integer in [1, 1000]"),
    ],
)  # fmt: skip
def test_bad_input_is_refused_in_one_line_naming_it(make, message):
    with pytest.raises(ValueError) as exc:
        make()
    assert message in one_line(exc)


def test_a_batch_of_parameter_sets_may_still_batch_the_gear_ratios():
    ratios = np.array([[12.0, 9.0, 7.0], [11.0, 8.5, 6.9]])
    pt = Powertrain(gear_ratios=ratios, upshift_rpm=np.array([11500.0, 11500.0]),
                    downshift_rpm=np.array([6000.0, 6000.0]))  # fmt: skip
    assert pt.gear_ratios.shape == (2, 3)


def test_gymnasium_make_refuses_a_billion_laps_before_allocating():
    with pytest.raises(ValueError) as exc:
        gymnasium.make("F1Lap-v0", laps=10**9)
    assert "laps = 1000000000" in one_line(exc)


def test_a_time_limit_past_what_the_clock_counts_is_refused():
    """With tyre.mu = 1e-6 the reference lap is ~1e5 s and 100 of them ~1e7 s, further than
    the float32 clock counts in 50 Hz steps: the env would never truncate."""
    vehicle = VehicleParams().replace(**{"tyre.mu": 1e-6})
    with pytest.raises(ValueError) as exc:
        core.make_params(tracks.get("seed_sector"), vehicle)
    text = one_line(exc)
    assert "max_lap_time_factor x reference lap x laps" in text and "4194304 control steps" in text


def test_the_truncation_step_is_where_the_float32_clock_reaches_the_limit():
    params = core.make_params(tracks.get("seed_sector"), max_lap_time_factor=1.0)
    step = options.truncation_step(params)
    dt = np.float32(params.control_dt_s)
    clock = np.cumsum(np.full(step, dt, np.float32), dtype=np.float32)
    assert clock[-1] >= np.float32(params.max_time_s) > clock[-2]
    coarse = params.__class__(**{**params.__dict__, "max_time_s": np.float32(1e9)})
    with pytest.raises(ValueError, match="more than 4194304 control steps"):
        options.truncation_step(coarse)


@pytest.mark.parametrize(
    "build",
    [
        lambda: open_track([(10, 20, 30, 40, 1e-3)]),  # R = 1 mm
        lambda: open_track([(10, 20, 30, 40, 2.0)]),  # R = 2 m, half width 6 m
        lambda: Track.from_curvature([0.0, 100.0], [10.0, 10.0], 6.0, False, start_speed_mps=10.0),
        lambda: open_track([(10, 20, 30, 40, 20.0)]).with_half_widths(
            np.full(101, 25.0), np.full(101, 6.0)
        ),
    ],
)  # fmt: skip
def test_every_track_constructor_warns_of_an_edge_folding_over_itself(build):
    with pytest.warns(UserWarning, match=r"left edge folds over itself at s = \d+ m"):
        build()


def test_no_fold_warning_where_the_edges_clear_the_corners():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        open_track([(10, 20, 30, 40, 20.0)])
        random_track(3)


def test_reset_refuses_a_bool_seed():
    env = gymnasium.make("F1Lap-v0", track="short_circuit")
    with pytest.raises(ValueError) as exc:
        env.reset(seed=True)
    assert "seed = True: must be an integer >= 0" in one_line(exc)
    env.reset(seed=3)
    env.close()
