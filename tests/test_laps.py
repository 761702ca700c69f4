"""The one evaluation path (agents.laps.evaluate): a JAX policy's starts in one vmap give the
laps that its recorded runs give, and the summary reads them."""

import math

import numpy as np
import pytest

from agents import laps
from f1_env.envs import core
from f1_env.track import builtin as tracks


@pytest.mark.slow
def test_the_vmapped_and_the_recorded_laps_agree():
    track = tracks.get("seed_sector")
    params = core.make_params(track, randomize_start=True)
    driver = laps.qss_commands_driver()
    fast = laps.evaluate(driver, params, [0, 1])
    recorded = laps.evaluate(driver, params, [0, 1], track=track, record=True)
    assert fast.completed.all() and recorded.completed.all()
    np.testing.assert_allclose(fast.lap_time_s, recorded.lap_time_s, atol=1e-4)
    assert [r.reason for r in recorded.runs] == ["lap_completed"] * 2
    ev = laps.LapEvaluation.of(recorded, timesteps=7)
    assert ev.episodes == 2 and ev.completion_rate == 1.0 and ev.reasons == {"lap_completed": 2}
    assert ev.best_lap_time_s <= ev.mean_lap_time_s and ev.timesteps == 7


def test_a_summary_of_laps_that_never_finished():
    res = laps.Laps(
        seeds=(0, 1),
        completed=np.array([False, False]),
        lap_time_s=np.array([math.nan, math.nan]),
        progress=np.array([0.25, 0.75]),
        reasons=("off_track", "spin"),
        returns=np.array([-1.0, -3.0]),
    )
    ev = laps.LapEvaluation.of(res)
    assert ev.mean_lap_time_s is None and ev.completion_rate == 0.0 and ev.mean_progress == 0.5
    assert ev.score() == (0.0, -math.inf, -2.0)


def test_a_stack_of_tracks_needs_a_jax_policy():
    with pytest.raises(ValueError, match="JAX policy"):
        laps.evaluate(object(), None, [0], stacked=True)
