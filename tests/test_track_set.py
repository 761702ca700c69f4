"""A batch of different tracks in one program: core.make_params_set stacks the params of a
set of tracks, and env k of a vmapped step runs track k exactly as it runs alone."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from f1_env.envs import core
from f1_env.reference import qss
from f1_env.track import builtin as tracks
from f1_env.track import data as trackdata
from f1_env.track.procedural import random_track

N_POINTS = 6001


@pytest.fixture(scope="module")
def circuits():
    return [random_track(seed, n_points=N_POINTS) for seed in (3, 11, 12, 40)]


@pytest.fixture(scope="module")
def stacked(circuits):
    return core.make_params_set(circuits, start="anywhere", randomize_start=True)


@pytest.fixture(scope="module")
def alone(circuits):
    """Each circuit's own params, as the env of that track alone makes them."""
    return [core.make_params(t, start="anywhere", randomize_start=True) for t in circuits]


def test_stacked_params_are_each_tracks_own(circuits, stacked, alone):
    assert core.params_axis(stacked) == 0 and stacked.ref_lap_time_s.shape == (4,)
    for k in range(len(circuits)):
        assert core.params_axis(alone[k]) is None
        mine = core.params_of(stacked, k)
        for a, b in zip(jax.tree_util.tree_leaves(alone[k]), jax.tree_util.tree_leaves(mine)):
            # The set's QSS runs vmapped: float32 sums in another order.
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-5, atol=2e-4)


@pytest.mark.slow
def test_n_different_tracks_step_as_each_alone(circuits, stacked, alone):
    keys = jax.random.split(jax.random.PRNGKey(0), len(circuits))
    rng = np.random.default_rng(1)
    actions = jnp.asarray(
        np.clip(rng.normal([0.0, 0.6, -1.0], [0.05, 0.3, 0.1], (100, 4, 3)), -1, 1), jnp.float32
    )
    step = jax.jit(jax.vmap(core.step, (None, 0, 0, 0)))
    obs, state = jax.vmap(core.reset, (0, 0))(keys, stacked)
    for t in range(100):
        obs, state, reward, *_ = step(None, state, actions[t], stacked)
    one = jax.jit(core.step)
    for k in range(len(circuits)):
        o, s = core.reset(keys[k], alone[k])
        for t in range(100):
            o, s, r, *_ = one(None, s, actions[t, k], alone[k])
        np.testing.assert_allclose(np.asarray(o), np.asarray(obs[k]), atol=1e-4)
        np.testing.assert_allclose(float(s.vehicle.s_m), float(state.vehicle.s_m[k]), rtol=1e-5)
        assert float(r) == pytest.approx(float(reward[k]), abs=1e-4)
    # Different tracks: the envs did not all see the same road.
    assert len({round(float(x), 1) for x in state.vehicle.s_m}) == len(circuits)


def test_set_qss_matches_each_tracks_profile(circuits):
    kappa = jnp.stack([jnp.asarray(t.curvature_1pm, jnp.float32) for t in circuits])
    ds = jnp.asarray([t.ds_m for t in circuits], jnp.float32)
    profiles = qss.speed_profile_set(kappa, ds, closed=True)
    for k, track in enumerate(circuits):
        lap = float(qss.speed_profile(track).lap_time_s)
        assert float(profiles.lap_time_s[k]) == pytest.approx(lap, rel=1e-5)


def test_resampled_lookups_agree_at_the_new_grid_points():
    track = tracks.get("gp_circuit")
    td = trackdata.TrackData.from_track(track, jnp.float64 if jax.config.x64_enabled else None)
    fine = trackdata.resample(td, 2 * track.s_m.size - 1)
    s = jnp.linspace(0.0, float(td.length_m), 2 * track.s_m.size - 1)
    np.testing.assert_allclose(
        np.asarray(trackdata.curvature(fine, s)), np.asarray(trackdata.curvature(td, s)), atol=1e-6
    )


@pytest.mark.slow
def test_a_set_mixes_tracks_of_other_sizes_on_one_grid(circuits, alone):
    """The short circuit (2 460 points) in a set of circuits of 6 001: on the set's finer
    grid it laps as on its own. The set has the shape of ``stacked``: its QSS program is
    that one."""
    short = tracks.get("short_circuit")
    mixed = [*circuits[:3], short]
    params = core.make_params_set(mixed)
    assert short.s_m.size < N_POINTS
    assert params.track.curvature_1pm.shape == (4, N_POINTS)
    laps = [float(a.ref_lap_time_s) for a in alone[:3]]
    laps.append(float(core.make_params(short).ref_lap_time_s))
    for k, lap in enumerate(laps):
        assert float(params.ref_lap_time_s[k]) == pytest.approx(lap, rel=2e-3), k


@pytest.mark.parametrize(
    "args, kwargs, message",
    [
        ([], {}, "at least one track"),
        (["seed_sector", "gp_circuit"], {}, "circuits and open tracks"),
        (["gp_circuit"], {"n_points": 1}, "n_points"),
        (["gp_circuit"], {"laps": 0}, "laps"),
    ],
)
def test_bad_sets_are_named(args, kwargs, message):
    with pytest.raises(ValueError, match=message):
        core.make_params_set([tracks.get(n) for n in args], **kwargs)


@pytest.mark.slow
def test_a_jax_run_trains_on_procedural_circuits_and_evaluates_on_another_track(tmp_path):
    """ppo_any_track.yaml with the tiny budget and network of tests/test_ppo_jax.py's runs
    and 4 circuits of this file's size (the QSS program of ``stacked``), evaluated on
    seed_sector as those runs are (their evaluation programs)."""
    import json

    from tests.test_ppo_jax import CHUNK, N_ENVS, TINY_PPO, train

    config = tmp_path / "any_tiny.yaml"
    config.write_text(
        TINY_PPO.replace("base: ppo_seed_sector.yaml", "base: ppo_any_track.yaml")
        + f"    train_tracks:\n      random: 4\n      n_points: {N_POINTS}\n"
    )
    out = tmp_path / "any"
    train("--algo", "ppo", "--backend", "jax", "--config", config, "--track", "seed_sector",
          "--seeds", 0, 1, "--n-envs", N_ENVS, "--timesteps", 2 * CHUNK, "--eval-freq", 1,
          "--eval-episodes", 2, "--out", out, "--verbose", 0)  # fmt: skip
    for seed in (0, 1):
        rec = json.loads((out / f"seed_{seed}" / "run.json").read_text())
        spec = rec["env_kwargs"]["train_tracks"]
        assert spec["random"] == 4 and spec["n_points"] == N_POINTS
        assert spec["widths"] == "varying" and spec["first_seed"] == 1000000  # the shipped file's
        assert rec["track"] == "seed_sector" and len(rec["evaluations"]) == 2
        assert rec["evaluations"][-1]["completion_rate"] == 1.0  # the QSS driver's commands


@pytest.mark.parametrize(
    "spec, message",
    [
        ("[1, 2]", "train_tracks needs 'random: N'"),
        ("{random: 0}", "train_tracks random = 0"),
        ("{random: 4, seeds: 3}", "unknown key(s) seeds in train_tracks"),
        ("{random: 4, widths: wide}", "train_tracks widths = 'wide': one of uniform, varying"),
    ],
)
def test_bad_train_tracks_are_named(tmp_path, spec, message):
    from agents.jaxrl import run as jax_run

    path = tmp_path / "cfg.yaml"
    path.write_text(f"ppo:\n  F1Lap-v0:\n    train_tracks: {spec}\n")
    with pytest.raises(jax_run.RunError, match=message.replace("(", r"\(").replace(")", r"\)")):
        jax_run.load_config(path)
