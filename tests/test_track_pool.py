"""Track pools: ``F1Lap-v0`` and its batched version draw a track of a pool at every reset.

A pool env runs one compiled program over the stacked params of its tracks; on the track it
drew it must step as a single-track env does. The pools here hold two procedural circuits
built on grids of one size (``random_track(seed, n_points=N_POINTS)``): a pool resamples its
tracks to one grid size (the largest), so only tracks that already share it run on exactly
the single env's grid. What is left differs at float32 rounding: the pool's QSS references
are computed together, vmapped (``core.make_params_set``), the single env's alone.

Every jitted env costs a compile of a few seconds, so envs are module-scoped fixtures.
"""

from __future__ import annotations

import copy
import pickle

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import f1_env  # noqa: F401  (registers F1Lap-v0)
from f1_env.envs import options
from f1_env.envs.gym_env import F1LapEnv
from f1_env.envs.vector_env import F1LapVectorEnv, info_at
from f1_env.track.procedural import random_track

N_POINTS = 4001
STEPS = 20  # steps compared after each reset
CLOSE = dict(rtol=0.0, atol=1e-5)


@pytest.fixture(scope="module")
def pool():
    return [random_track(seed, n_points=N_POINTS) for seed in (0, 1)]


@pytest.fixture(scope="module")
def pool_env(pool):
    env = gymnasium.make("F1Lap-v0", track=pool, randomize_start=False)
    yield env
    env.close()


@pytest.fixture(scope="module")
def singles(pool):
    """A plain single-track env per pool track, by name. XLA's step, as the pool's: the default
    backend would build a Numba kernel for each in another process, which these tests never
    wait for."""
    return {
        t.name: gymnasium.make("F1Lap-v0", track=t, randomize_start=False, step_backend="xla")
        for t in pool
    }


def actions(seed: int, steps: int = STEPS) -> np.ndarray:
    """Fixed actions that keep a flying car on a circuit for a few dozen steps."""
    rng = np.random.default_rng(seed)
    a = np.stack(
        [rng.uniform(-0.1, 0.1, steps), rng.uniform(0.0, 1.0, steps), -np.ones(steps)], axis=1
    )
    return a.astype(np.float32)


def track_sequence(env, seed: int, resets: int = 8) -> list[str]:
    names = [env.reset(seed=seed)[1]["track"]]
    return names + [env.reset()[1]["track"] for _ in range(resets - 1)]


# --------------------------------------------------------------------------------------------
# the single env


def test_a_pool_env_steps_as_a_single_env_on_the_track_it_drew(pool, pool_env, singles):
    assert pool_env.unwrapped.pool_names == ["random_0", "random_1"]
    drawn = []
    for r in range(12):
        obs, info = pool_env.reset(seed=40) if r == 0 else pool_env.reset()
        name = info["track"]
        drawn.append(name)
        single = singles[name]
        obs1, info1 = single.reset(seed=r)
        assert pool_env.unwrapped.track is pool[pool_env.unwrapped.pool_names.index(name)]
        assert info["qss_lap_time_s"] == pytest.approx(info1["qss_lap_time_s"], rel=1e-6)
        assert float(pool_env.unwrapped.env_params.ref_lap_time_s) == info["qss_lap_time_s"]
        np.testing.assert_allclose(obs, obs1, **CLOSE)
        for t, a in enumerate(actions(r)):
            obs, rew, term, trunc, _ = pool_env.step(a)
            obs1, rew1, term1, trunc1, _ = single.step(a)
            where = f"reset {r} ({name}), step {t}"
            np.testing.assert_allclose(obs, obs1, **CLOSE, err_msg=where)
            assert rew == pytest.approx(rew1, abs=1e-5), where
            assert (term, trunc) == (term1, trunc1) == (False, False), where
    assert set(drawn) == {"random_0", "random_1"}


def test_the_end_of_episode_info_and_time_limit_are_the_drawn_tracks(pool_env, singles):
    env = pool_env.unwrapped
    assert env.max_episode_steps == max(s.unwrapped.max_episode_steps for s in singles.values())
    assert env.spec.max_episode_steps == env.max_episode_steps
    for seed in range(6):
        _, info = pool_env.reset(seed=seed)
        for _ in range(400):  # full lock at full throttle: off the track within seconds
            _, _, term, trunc, end = pool_env.step(np.array([1.0, 1.0, -1.0], np.float32))
            if term or trunc:
                break
        assert term and end["qss_lap_time_s"] == info["qss_lap_time_s"]


def test_a_seeded_reset_repeats_the_track_sequence(pool_env):
    assert track_sequence(pool_env, 7) == track_sequence(pool_env, 7)
    assert len({tuple(track_sequence(pool_env, s)) for s in range(4)}) > 1


def test_pickle_and_deepcopy_keep_the_pool(pool_env):
    pool_env.reset(seed=3)
    for a in actions(0, 5):
        pool_env.step(a)
    env = pool_env.unwrapped
    for copy_of in (lambda e: pickle.loads(pickle.dumps(e)), copy.deepcopy):
        clone = copy_of(env)  # mid-episode, then after resets
        assert clone.pool_names == env.pool_names and clone.track.name == env.track.name
        for a in actions(1, 5):
            np.testing.assert_array_equal(clone.step(a)[0], env.step(a)[0])
        assert track_sequence(clone, 11, 4) == track_sequence(env, 11, 4)


def test_the_scene_is_rebuilt_when_the_track_changes(pool_env):
    class Scene:  # stands in for the MuJoCo scene (no renderer needed)
        closed = False

        def close(self):
            self.closed = True

    env = pool_env.unwrapped
    env.reset(seed=0)
    for _ in range(20):
        scene, before = Scene(), env.track
        env._scene = scene
        env.reset()
        if env.track is before:
            assert env._scene is scene and not scene.closed
        else:
            assert env._scene is None and scene.closed
            break
    else:
        pytest.fail("the pool never drew another track")


def test_random_pool_draws_the_first_procedural_circuits():
    env = F1LapEnv(track="random", track_pool=3)
    assert env.pool_names == ["random_0", "random_1", "random_2"]
    drawn = set()
    for seed in range(8):
        obs, info = env.reset(seed=seed)
        assert info["track"] in env.pool_names and env.track.name == info["track"]
        drawn.add(info["track"])
        assert env.observation_space.contains(env.step(actions(0, 1)[0])[0])
    assert len(drawn) >= 2
    assert options.RANDOM_POOL_SIZE == 32  # track="random" alone (not built here: 32 circuits)


def test_a_pool_of_one_track_is_that_track_alone():
    alone = F1LapEnv(track="random_0", step_backend="xla")
    obs1, info1 = alone.reset(seed=0)
    one = dict(step_backend="xla")
    for env in (F1LapEnv(track=["random_0"], **one), F1LapEnv(track="random", track_pool=1, **one)):
        assert env.pool_names == alone.pool_names == ["random_0"]
        assert env._stacked is None and env.track is alone.track
        obs, info = env.reset(seed=0)
        assert info == info1 and np.array_equal(obs, obs1)


# --------------------------------------------------------------------------------------------
# the batched env


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_sub_envs_draw_their_own_tracks_at_every_reset(pool, pool_env, singles, mode):
    n, limit, seed, steps = 4, 5, 20, 17
    venv = gymnasium.make_vec(
        "F1Lap-v0",
        n,
        vectorization_mode="vector_entry_point",
        track=pool,
        randomize_start=False,
        max_episode_steps=limit,
        autoreset_mode=mode,
    )
    assert isinstance(venv, F1LapVectorEnv) and venv.pool_names == ["random_0", "random_1"]
    a = np.stack([actions(i, steps) for i in range(n)], axis=1)
    obs0, info0 = venv.reset(seed=seed)
    assert info0["_track_index"].all() and info0["track_index"].dtype.kind == "i"
    rec = [venv.step(a[t]) for t in range(steps)]
    same_step = mode == AutoresetMode.SAME_STEP
    sequences = []
    for i in range(n):
        # The tracks a single pool env seeded with seed + i draws, reset at every episode end.
        names = track_sequence(pool_env, seed + i, 5)
        index = lambda name: venv.pool_names.index(name)
        ep, single = 0, singles[names[0]]
        o, first = single.reset()
        assert info0["track_index"][i] == index(names[0])
        assert info0["qss_lap_time_s"][i] == pytest.approx(first["qss_lap_time_s"], rel=1e-6)
        np.testing.assert_allclose(obs0[i], o, **CLOSE)
        t_ep, restart = 0, False
        for t, (obs, rew, term, trunc, info) in enumerate(rec):
            where = f"sub-env {i}, step {t}, episode {ep} ({names[ep]})"
            if restart:  # NEXT_STEP: this step reset the sub-env on its next track
                ep, single, t_ep, restart = ep + 1, singles[names[ep + 1]], 0, False
                o, first = single.reset()
                assert (rew[i], term[i], trunc[i]) == (0.0, False, False), where
                assert info["track_index"][i] == index(names[ep]), where
                np.testing.assert_allclose(obs[i], o, **CLOSE, err_msg=where)
                continue
            o, r, *_ = single.step(a[t, i])
            t_ep += 1
            assert rew[i] == pytest.approx(r, abs=1e-5), where
            assert (bool(term[i]), bool(trunc[i])) == (False, t_ep == limit), where
            if t_ep < limit:
                np.testing.assert_allclose(obs[i], o, **CLOSE, err_msg=where)
                assert info["track_index"][i] == index(names[ep]), where
                continue
            end = info_at(info["final_info"], i) if same_step else info_at(info, i)
            assert end["qss_lap_time_s"] == pytest.approx(first["qss_lap_time_s"], rel=1e-6)
            if not same_step:
                np.testing.assert_allclose(obs[i], o, **CLOSE, err_msg=where)
                assert info["track_index"][i] == index(names[ep]), where
                restart = True
                continue
            np.testing.assert_allclose(info["final_obs"][i], o, **CLOSE, err_msg=where)
            assert end["track_index"] == index(names[ep]), where
            ep, single, t_ep = ep + 1, singles[names[ep + 1]], 0
            o, first = single.reset()
            assert info["track_index"][i] == index(names[ep]), where
            np.testing.assert_allclose(obs[i], o, **CLOSE, err_msg=where)
        assert ep >= 2
        sequences.append(tuple(names[: ep + 1]))
    # Each sub-env its own draws, and the autoresets draw anew.
    assert len(set(sequences)) > 1
    assert any(len(set(s)) > 1 for s in sequences)
    venv.close()


# --------------------------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(track=[]), r"track = \[\]: a pool needs at least one track"),
        (dict(track=["seed_sector", "random_0"]), "cannot mix circuits .* and open tracks"),
        (dict(track=["random_0", "nordschleife"]), r"track\[1\] = 'nordschleife': unknown"),
        (dict(track=["random_0", 3]), r"track\[1\] = 3: unknown track"),
        (dict(track="random", track_pool=0), "track_pool = 0: must be an integer >= 1"),
        (dict(track="random", track_pool=True), "track_pool = True: must be an integer"),
        (dict(track="random", track_pool=2.0), "track_pool = 2.0: must be an integer"),
        (dict(track="seed_sector", track_pool=2), "track_pool = 2: only with track='random'"),
    ],
)
def test_bad_pools_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        F1LapEnv(**kwargs)
    with pytest.raises(ValueError, match=message):
        F1LapVectorEnv(2, **kwargs)


def test_a_single_track_batched_env_names_its_one_track(pool):
    venv = F1LapVectorEnv(2, track=pool[0])
    assert venv.pool_names == ["random_0"] and venv.track is pool[0]
    _, info = venv.reset(seed=0)
    assert "track_index" not in info and "track_index" not in venv.step(np.zeros((2, 3)))[4]
