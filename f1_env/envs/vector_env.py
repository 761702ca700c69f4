"""The batched Gymnasium env: ``F1LapVectorEnv``, one ``vmap``-ed JAX step for N cars, with
Gymnasium's autoreset modes and its dict-of-arrays ``info``."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from f1_env.accel import fusion
from f1_env.envs import core, programs
from f1_env.envs.fork_guard import refuse_forked_jax
from f1_env.envs.options import (
    EnvOptions,
    arguments,
    check_action,
    init_signature,
    option_fields,
    pool_params,
    seed_key,
)
from f1_env.envs.packed import NON_FINITE_ERROR, PACK, reward_names
from f1_env.envs.simulate import lap_results
from f1_env.physics import dynamics

# F1LapVectorEnv's arguments: the number of envs and the env options, with the single env's
# render_mode and the vector env's autoreset_mode and max_episode_steps among them.
_Arguments = arguments(
    "F1LapVectorEnv",
    "num_envs",
    *option_fields("track", "params"),
    ("render_mode", None),
    ("autoreset_mode", AutoresetMode.NEXT_STEP),
    ("max_episode_steps", None),
    *option_fields("start", "track_pool"),
)


class F1LapVectorEnv(VectorEnv):
    """``num_envs`` F1Lap-v0 environments stepped by one ``vmap``-ed, jitted step.

    ``gymnasium.make_vec("F1Lap-v0", num_envs, vectorization_mode="vector_entry_point",
    **kwargs)`` builds it; it takes the keywords of ``F1Lap-v0`` plus ``autoreset_mode`` and
    ``max_episode_steps``.

    * ``autoreset_mode=AutoresetMode.NEXT_STEP`` (the default, as Gymnasium's own vector envs):
      the step on which an episode ends returns its last observation and, in ``info``, its
      end-of-episode keys; the next ``step`` resets that sub-env (its action is ignored, reward
      0, not terminated or truncated) and returns the new episode's first observation.
      Gymnasium's vector observation wrappers (``NormalizeObservation``, ...) need this mode.
    * ``autoreset_mode=AutoresetMode.SAME_STEP``: the step on which an episode ends returns
      the next episode's first observation; the last observation is in ``info["final_obs"]``
      (an ``(N, 34)`` array) and the end-of-episode keys in ``info["final_info"]``, valid where
      ``info["_final_obs"]`` / ``info["_final_info"]`` are True (stable-baselines3's layout).

    ``info`` is Gymnasium's dict of arrays: every key ``k`` has a boolean mask ``info["_k"]``
    saying which sub-envs it holds. ``reason`` (codes of ``f1_env.envs.core.REASONS``), the reward
    parts and the telemetry of ``F1Lap-v0``'s step info are there on every step; the
    end-of-episode keys (``lap_completed``, ``lap_time_s`` (NaN unless completed),
    ``lap_times_s``, ``sector_times_s`` (object arrays of lists), ``qss_lap_time_s``,
    ``error``) where an episode ended. :func:`info_at` gives one sub-env's dict.

    ``max_episode_steps`` truncates episodes after that many steps (``reason`` ``time_limit``)
    if the time limit has not ended them first. Sub-environment ``i`` seeded with ``seed + i``
    steps like a single ``F1Lap-v0`` seeded with ``seed + i`` that is reset whenever its
    episode ends (to float32 rounding); ``reset()`` without a seed continues the seeded streams.

    With a pool of tracks (``track`` a list, or ``"random"`` with ``track_pool``; see
    ``F1Lap-v0``) every sub-env draws its own track at each of its resets, the initial one and
    every autoreset, from its own stream as the single env does; ``info["track_index"]`` (on
    reset and every step) is the index into ``pool_names`` of the track of each returned
    observation (in ``SAME_STEP`` mode ``final_info["track_index"]`` that of the episode that
    ended), and ``qss_lap_time_s`` is each sub-env's track's. ``env_params`` is then the pool's
    stacked params (:func:`f1_env.envs.core.params_of` gives track ``k``'s) and ``track`` None.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, *args, **kwargs):
        a = _Arguments(*args, **kwargs)  # bound as the signature below says
        refuse_forked_jax()
        num_envs = a.num_envs
        if not (
            isinstance(num_envs, (int, np.integer))
            and not isinstance(num_envs, bool)
            and num_envs >= 1
        ):
            raise ValueError(f"num_envs = {num_envs!r}: must be an integer >= 1")
        if a.render_mode is not None:
            raise ValueError("the batched F1Lap-v0 does not render; use a single env")
        self.autoreset_mode = _check_autoreset_mode(a.autoreset_mode)
        self.max_episode_steps = _check_max_episode_steps(a.max_episode_steps)
        self.num_envs = int(num_envs)
        pool, self.params, self.env_params = EnvOptions.of(a).build()
        self.pool_names = [t.name for t in pool]
        self.track = pool[0] if len(pool) == 1 else None
        # A pool: each track's params (host), each sub-env's track and the one it draws next.
        self._pool_params = pool_params(self.env_params) if len(pool) > 1 else None
        self._track_k = self._next_track_k = None
        self.metadata = dict(
            self.metadata, autoreset_mode=self.autoreset_mode, render_fps=float(a.control_hz)
        )
        self.single_action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.single_observation_space = spaces.Box(
            -core.OBS_BOUND, core.OBS_BOUND, (core.OBS_SIZE,), np.float32
        )
        self.action_space = spaces.Box(-1.0, 1.0, (self.num_envs, 3), np.float32)
        self.observation_space = spaces.Box(
            -core.OBS_BOUND, core.OBS_BOUND, (self.num_envs, core.OBS_SIZE), np.float32
        )
        self.render_mode = None
        self._reward_names = reward_names(self.env_params)
        # The QSS lap time [s] of each track (of the pool), as host floats.
        self._qss_lap_s = np.array(
            [float(p.ref_lap_time_s) for p in (self._pool_params or [self.env_params])]
        )
        self._build()
        self._state = None
        self._rngs = None
        self._next_keys = None
        self._pending = np.zeros(self.num_envs, bool)  # NEXT_STEP: reset on the next step

    __init__.__signature__ = init_signature(_Arguments)

    def _build(self):
        ep = self.env_params
        pool = self._pool_params is not None
        # One sub-env's step and reset; a pool's take the sub-env's track index last (ks below).
        # The state stays on the device as EnvState, each field one array of the batch.
        of = (lambda k: core.params_of(ep, k)) if pool else (lambda: ep)

        def step_one(state, action, *k):
            obs, state, reward, term, trunc, info = core.step(None, state, action, of(*k))
            vals = dict(info, reward=reward, terminated=term, truncated=trunc)
            names = list(PACK) + [k for k in sorted(info) if k.startswith("reward_")]
            return obs, state, jnp.stack([jnp.asarray(vals[k], obs.dtype) for k in names])

        def reset_one(key, *k):
            obs, state = core.reset(key, of(*k))
            return state, obs

        col = {k: i for i, k in enumerate(PACK)}
        limit = self.max_episode_steps
        same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        rows = lambda mask, leaf: mask.reshape(mask.shape + (1,) * (leaf.ndim - 1))

        def reset_b(keys, *k):
            return jax.vmap(reset_one)(keys, *k)

        stepped = fusion.computed_once(jax.vmap(step_one), (dynamics.ROS2_STAGE,))

        def step_b(state, action, next_keys, pending, one, *ks):  # ks: () or (tracks, next)
            # The ROS2 stages computed once in the batch (one: a runtime 1.0, accel.fusion).
            obs, new, pack = stepped(state, action, *ks[:1], one)
            if limit is not None:  # Gymnasium's TimeLimit, inside the batch
                cut = (pack[:, col["terminated"]] + pack[:, col["truncated"]] < 0.5) & (
                    new.steps >= limit
                )
                pack = pack.at[:, col["truncated"]].set(
                    jnp.where(cut, 1.0, pack[:, col["truncated"]])
                )
                pack = pack.at[:, col["reason"]].set(
                    jnp.where(cut, float(core.TIME_LIMIT), pack[:, col["reason"]])
                )
            done = (pack[:, col["terminated"]] + pack[:, col["truncated"]]) > 0.5
            fresh, obs0 = reset_b(next_keys, *ks[1:])
            if same_step:
                swap = done
            else:  # the sub-envs that ended last step start again; this step's result is void
                swap = pending
                pack = jnp.where(pending[:, None], 0.0, pack)
            pick = lambda a, b: jnp.where(rows(swap, a), a, b)
            state2 = jax.tree_util.tree_map(pick, fresh, new)
            obs2 = pick(obs0, obs)
            splits = new.split_times_s.astype(obs.dtype)
            # The episode's last observation is returned only where it is read (same-step).
            final = [obs] if same_step else []
            return state2, jnp.concatenate([obs2, *final, pack, splits], axis=1)

        # The programs kept from an earlier process are loaded, not traced (envs/programs.py).
        n = self.num_envs
        spec = lambda shape, dtype: jax.ShapeDtypeStruct(shape, dtype)
        keys = spec((n, 2), np.uint32)
        tracks = [spec((n,), np.int32)] if pool else []
        state, _ = jax.eval_shape(reset_b, keys, *tracks)
        key = (programs.params_key(ep), n, limit, same_step, pool)
        self._reset_b = programs.executable("vector reset", lambda: reset_b, [keys, *tracks], key)
        step_specs = [state, spec((n, 3), np.float32), keys, spec((n,), np.bool_),
                      spec((), np.float32), *(tracks * 2)]  # fmt: skip
        self._step_b = programs.executable("vector step", lambda: step_b, step_specs, key)

    # Pickling and deepcopy: drop the compiled functions, rebuild them.
    def __getstate__(self):
        d = dict(self.__dict__)
        for k in ("_reset_b", "_step_b"):
            d.pop(k, None)
        if d.get("_state") is not None:
            d["_state"] = jax.tree_util.tree_map(np.asarray, d["_state"])
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._build()
        if self._state is not None:
            self._state = jax.tree_util.tree_map(jnp.asarray, self._state)

    def _draw_keys(self, idx):
        """The next reset key of each sub-env in ``idx``, from its own rng as the single env
        draws it (``f1_env.envs.options.key_data``): the seeds drawn one by one, the keys
        built in one array."""
        keys = np.zeros((len(idx), 2), np.uint32)
        keys[:, 1] = [int(self._rngs[i].integers(2**31 - 1)) for i in idx]
        return keys

    @staticmethod
    def _seeded(keys, seeds):
        """``keys`` with those of the seeded sub-envs replaced by their seed's key
        (:func:`f1_env.envs.options.seed_key`), as the single env's seeded reset."""
        for i, s in enumerate(seeds or ()):
            if s is not None:
                keys[i] = seed_key(s)
        return keys

    def _draw_tracks(self, idx) -> np.ndarray:
        """A pool track index for the next reset of each sub-env in ``idx``, from its own rng
        (drawn before the key, as the single env draws them)."""
        n = len(self._pool_params)
        return np.array([self._rngs[i].integers(n) for i in idx], np.int32)

    def _renew(self, mask):
        """The sub-envs in ``mask`` have reset: they run the tracks drawn for it, and draw the
        track and key of their next reset."""
        idx = np.flatnonzero(mask)
        if self._pool_params is not None:
            self._track_k[idx] = self._next_track_k[idx]
            self._next_track_k[idx] = self._draw_tracks(idx)
        self._next_keys[idx] = self._draw_keys(idx)

    def _qss(self) -> np.ndarray:
        """Each sub-env's QSS reference lap time [s]."""
        if self._pool_params is None:
            return np.full(self.num_envs, self._qss_lap_s[0])
        return self._qss_lap_s[self._track_k]

    def reset(self, *, seed=None, options=None):
        seeds = _check_seeds(seed, self.num_envs)
        if seeds is not None or self._rngs is None:
            seeds = seeds or [None] * self.num_envs
            self._rngs = [gym.utils.seeding.np_random(s)[0] for s in seeds]
        everyone = range(self.num_envs)
        if self._pool_params is None:
            keys = self._seeded(self._draw_keys(everyone), seeds)
            self._state, obs = self._reset_b(jnp.asarray(keys))
            self._next_keys = self._draw_keys(everyone)
        else:  # per sub-env: this reset's track and key, then the next reset's
            self._track_k = self._draw_tracks(everyone)
            keys = self._seeded(self._draw_keys(everyone), seeds)
            self._next_track_k = self._draw_tracks(everyone)
            self._next_keys = self._draw_keys(everyone)
            self._state, obs = self._reset_b(jnp.asarray(keys), jnp.asarray(self._track_k))
        self._pending[:] = False
        info = {"qss_lap_time_s": self._qss(), "_qss_lap_time_s": np.ones(self.num_envs, bool)}
        if self._pool_params is not None:
            info.update(track_index=self._track_k.copy(), _track_index=np.ones(self.num_envs, bool))
        return np.array(obs, dtype=np.float32), info

    def step(self, actions):
        if self._state is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        a = check_action(actions, self.num_envs)
        pending = self._pending.copy()
        pool = self._pool_params is not None
        # The host arrays go to the program as they are (copies: the renewal below writes them).
        ks = (self._track_k.copy(), self._next_track_k.copy()) if pool else ()
        keys = self._next_keys.copy()
        self._state, out = self._step_b(self._state, a, keys, pending, fusion.ONE, *ks)
        if pending.any():  # while the step runs, where JAX dispatches it asynchronously
            self._renew(pending)
        out = np.asarray(out)
        n_obs, n_pack, n_parts = core.OBS_SIZE, len(PACK), len(self._reward_names)
        same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        obs = out[:, :n_obs]
        final_obs = out[:, n_obs : 2 * n_obs] if same_step else None
        at = 2 * n_obs if same_step else n_obs
        pack = out[:, at : at + n_pack].astype(np.float64)
        parts = out[:, at + n_pack : at + n_pack + n_parts].astype(np.float64)
        splits = out[:, at + n_pack + n_parts :]
        vals = {k: pack[:, i] for i, k in enumerate(PACK)}
        rewards = vals["reward"].copy()
        terminated = vals["terminated"] > 0.5
        truncated = vals["truncated"] > 0.5
        reasons = vals["reason"].astype(np.int64)
        done = terminated | truncated
        stepped = ~pending
        infos: dict[str, Any] = {"reason": reasons, "_reason": np.ones(self.num_envs, bool)}
        for k in PACK[4:]:
            infos[k] = vals[k].astype(np.int64) if k == "gear" else vals[k]
            infos[f"_{k}"] = stepped
        for j, k in enumerate(self._reward_names):
            infos[k], infos[f"_{k}"] = parts[:, j], stepped
        if done.any():
            end = _batched_episode_info(splits, reasons, done, self._qss())
            if same_step:
                if pool:
                    end.update(track_index=np.where(done, self._track_k, 0), _track_index=done)
                self._renew(done)
                end.update(reason=np.where(done, reasons, 0), _reason=done)
                infos.update(
                    final_obs=final_obs.astype(np.float32),
                    _final_obs=done,
                    final_info=end,
                    _final_info=done,
                )
            else:
                infos.update(end)
        self._pending = (
            done
            if self.autoreset_mode == AutoresetMode.NEXT_STEP
            else (np.zeros(self.num_envs, bool))
        )
        if pool:  # the track of each observation returned
            infos.update(
                track_index=self._track_k.copy(), _track_index=np.ones(self.num_envs, bool)
            )
        return np.array(obs, dtype=np.float32), rewards, terminated, truncated, infos

    def close_extras(self, **kwargs):
        self._state = None


def _batched_episode_info(splits, reasons, done, qss_lap_s) -> dict[str, np.ndarray]:
    """End-of-episode info of the sub-envs in ``done`` as Gymnasium's dict of masked arrays:
    the single env's (:func:`f1_env.envs.packed.episode_info`) for each, from the split
    times ``splits`` (N, laps x sectors), the reason codes and each sub-env's QSS lap time.
    The differences in numpy over all the ended sub-envs at once, then a list per sub-env (a
    batch of 8 192 random drivers ends ~120 episodes a step)."""
    n = len(done)
    completed = np.zeros(n, bool)
    lap_time = np.full(n, np.nan)
    lap_times = np.empty(n, dtype=object)  # None-filled
    sectors = np.empty(n, dtype=object)
    errors = np.empty(n, dtype=object)
    has_error = np.zeros(n, bool)
    qss = np.full(n, np.nan)
    idx = np.flatnonzero(done)
    per_lap = core.NUM_SECTORS
    finished, non_finite = core.REASONS.index("lap_completed"), core.REASONS.index("non_finite")
    rows = np.asarray(splits, np.float64)[idx]
    reached = rows >= 0
    counts = reached.sum(axis=1)
    # A sub-env reaches its splits in order, so those reached are the first ``count`` of its
    # row (as lap_results reads them); the differences are taken in float64, as there.
    if np.array_equal(reached, np.arange(rows.shape[1]) < counts[:, None]):
        cut = lambda a: np.diff(a, axis=1, prepend=0.0).tolist()
        sector_rows = cut(rows)
        lap_rows = cut(rows[:, per_lap - 1 :: per_lap])
        for j, (i, n) in enumerate(zip(idx.tolist(), counts.tolist())):
            sectors[i] = sector_rows[j][:n]
            lap_times[i] = lap_rows[j][: n // per_lap]
    else:  # not a prefix (never seen): each row by lap_results itself
        for i, row in zip(idx.tolist(), rows):
            lap_times[i], sectors[i] = lap_results(row, 0)
    codes = np.asarray(reasons)[idx]
    completed[idx] = codes == finished
    first_lap = np.array([t[0] if t else np.nan for t in lap_times[idx]], np.float64)
    lap_time[idx] = np.where(completed[idx], first_lap, np.nan)
    has_error[idx[codes == non_finite]] = True
    errors[has_error] = NON_FINITE_ERROR
    qss[idx] = np.asarray(qss_lap_s, np.float64)[idx]
    return {
        "lap_completed": completed,
        "_lap_completed": done,
        "lap_time_s": lap_time,
        "_lap_time_s": done,
        "lap_times_s": lap_times,
        "_lap_times_s": done,
        "sector_times_s": sectors,
        "_sector_times_s": done,
        "qss_lap_time_s": qss,
        "_qss_lap_time_s": done,
        "error": errors,
        "_error": has_error,
    }


def info_at(info: dict[str, Any], i: int) -> dict[str, Any]:
    """Sub-env ``i``'s entries of a vector env's ``info`` (the keys whose mask holds ``i``),
    as plain Python values; ``lap_time_s`` is None unless the lap was completed, as in the
    single env. Nested dicts (``final_info``) are unpacked the same way."""
    out = {}
    for k, v in info.items():
        if k.startswith("_") or not bool(info.get(f"_{k}", np.ones(len(v), bool))[i]):
            continue
        x = info_at(v, i) if isinstance(v, dict) else v[i]
        if isinstance(x, np.generic):
            x = x.item()
        if k == "lap_time_s" and x is not None and math.isnan(x):
            x = None
        out[k] = x
    return out


def _check_autoreset_mode(value) -> AutoresetMode:
    try:
        mode = AutoresetMode(value)
    except (ValueError, TypeError):
        mode = None
    if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
        raise ValueError(
            f"autoreset_mode = {value!r}: must be AutoresetMode.NEXT_STEP or "
            f"AutoresetMode.SAME_STEP"
        )
    return mode


def _check_max_episode_steps(value) -> int | None:
    if value is None:
        return None
    if not (
        isinstance(value, (int, np.integer))
        and not isinstance(value, (bool, np.bool_))
        and value >= 1
    ):
        raise ValueError(f"max_episode_steps = {value!r}: must be an integer >= 1 or None")
    return int(value)


def _check_seeds(seed, num_envs: int) -> list[int | None] | None:
    """None, or one seed per sub-env from ``seed`` (an int: ``seed + i``; or a sequence)."""
    ok = lambda s: (
        isinstance(s, (int, np.integer)) and not isinstance(s, (bool, np.bool_)) and s >= 0
    )
    rule = (
        f"must be None, an integer >= 0 (sub-env i gets seed + i) or a list of {num_envs} "
        f"such integers (or None)"
    )
    if seed is None:
        return None
    if ok(seed):
        return [int(seed) + i for i in range(num_envs)]
    if isinstance(seed, (list, tuple, np.ndarray)) and np.ndim(seed) == 1:
        seeds = list(seed)
        if len(seeds) != num_envs:
            raise ValueError(f"seed: expected {num_envs} seeds, got {len(seeds)}")
        bad = [s for s in seeds if not (s is None or ok(s))]
        if not bad:
            return [None if s is None else int(s) for s in seeds]
    raise ValueError(f"seed = {seed!r}: {rule}")
