"""The Gymnasium adapter over the functional core: ``F1Lap-v0``, one car (the batched env is
:mod:`f1_env.envs.vector_env`). Its plumbing, shared with the other adapters, lives in
:mod:`f1_env.envs.options` (arguments, track pool, actions, keys) and
:mod:`f1_env.envs.packed` (the packed step and reset, the step backend)."""

from __future__ import annotations

import dataclasses
import functools
import time

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from f1_env._registration import register_envs  # noqa: F401  (its old home)
from f1_env.accel import few_kernels
from f1_env.envs import core, programs
from f1_env.envs.fork_guard import refuse_forked_jax
from f1_env.envs.options import (
    EnvOptions,
    arguments,
    check_action,
    init_signature,
    key_data,
    option_fields,
    pool_params,
    seed_key,
    truncation_step,
)
from f1_env.envs.packed import (
    PACK,
    STEP_BACKENDS,
    Flat,
    KernelBuild,
    episode_info,
    numba_step,
    one_env_params,
    packed_reset,
    packed_step,
    pooled,
    reward_names,
)
from f1_env.util import jax_runtime

# F1LapEnv's arguments: the env options, with render_mode among them and the step backend.
_Arguments = arguments(
    "F1LapEnv",
    *option_fields("track", "params"),
    ("render_mode", None),
    *option_fields("start", "track_pool"),
    ("step_backend", "auto"),
)


class F1LapEnv(gym.Env):
    """F1Lap-v0: drive a 2022-era Formula 1 car around a track against the QSS reference.

    A dynamic bicycle model (Pacejka tyres with a friction ellipse, aero downforce and drag,
    engine map with a 7-speed gearbox, brakes with bias) in track coordinates. Physics is pure
    JAX (:mod:`f1_env.envs.core`); this class owns the key and the state and calls one jitted step.

    ## Action Space
    ``Box(-1, 1, (3,), float32)``; values outside [-1, 1] are clipped.

    | index | action   | mapping                                   | unit |
    |-------|----------|-------------------------------------------|------|
    | 0     | steer    | ``a * 20 deg`` road-wheel angle command, reached at <= 120 deg/s | rad |
    | 1     | throttle | ``(a + 1) / 2`` in [0, 1]                 | -    |
    | 2     | brake    | ``(a + 1) / 2`` in [0, 1]; 1 = 10.3 kN m total, split 58/42 F/R | - |

    ## Observation Space
    ``Box(-10, 10, (34,), float32)``, physical value / scale (clipped at +-10):

    | index | observation | scale |
    |-------|-------------|-------|
    | 0 | body longitudinal velocity vx [m/s] | 100 |
    | 1 | body lateral velocity vy [m/s] | 10 |
    | 2 | yaw rate [rad/s] | 2 |
    | 3 | lateral offset n from the centreline [m], left + | 6 |
    | 4 | heading error to the centreline [rad] | pi/4 |
    | 5, 6 | distance to the left / right track edge [m] | 6 |
    | 7-17 | centreline curvature [1/m] at 0, 10, 20, 35, 50, 75, 100, 150, 200, 250, 300 m | 1/25 |
    | 18 | rear slip ratio [-] | 0.2 |
    | 19 | gear (1st..7th -> -1..1) | - |
    | 20 | engine speed [rpm] | 2/15000, offset -1 |
    | 21 | road-wheel steer angle [rad] | 20 deg |
    | 22-24 | previous action (steer, throttle, brake) | 1 |
    | 25-33 | QSS reference speed at 0, 2, 5, 10, 25, 50, 100, 200, 300 m ahead [m/s] | 100 |

    ## Rewards
    ``reward="qss_delta"`` (default): per step ``t_ref(s_new) - t_ref(s_old) - dt``, the time
    gained on the QSS reference, where ``t_ref(s)`` is the reference time at progress ``s``
    and the finish is interpolated within the step; over a completed lap the return is exactly
    the QSS reference lap time minus the lap time. ``reward="progress"``: metres gained / 100.
    Termination off track, spun or non-finite adds a penalty (``reward_crash``): under
    ``"qss_delta"`` minus the reference time still to go to the finish minus 5 s, so that a
    crash late in the lap scores better than an early one (for a car faster than half the
    reference pace) and a crash scores worse than finishing up to twice the forfeited
    reference time (+5 s) later; under ``"progress"`` minus 5. With ``crash_forfeit="gain"``
    the crash forfeits instead the time gained on the reference since the episode began (when
    positive), and with ``"none"`` nothing: bounded crash costs, for training from a fresh
    policy (a completed lap's return is the same in every mode). The parts are in ``info``
    (``reward_ref_time``, ``reward_time``, ``reward_crash`` / ``reward_progress``) and sum to
    the reward.

    ## Starting State
    At s = 0 on the centreline, heading along it, wheels rolling, in the gear the shift schedule
    holds. Open tracks start at the track's standing speed (``seed_sector``: 60 m/s); closed
    tracks start flying at the QSS reference speed. ``randomize_start=True`` draws a uniform
    lateral offset within +-0.5 m, heading error within +-0.02 rad and a speed up to 3 % lower,
    from the reset's key: ``reset(seed=s)`` uses ``jax.random.PRNGKey(s)`` (the functional
    core's ``reset(PRNGKey(s), params)`` starts there too), later resets keys drawn from
    the env's ``np_random``. ``start="anywhere"`` (for training) starts at
    a uniformly drawn progress ``s`` at the QSS reference speed there (perturbed the same way
    when ``randomize_start``), with the time limit counted from there to the finish; lap and
    sector times are then those of the part driven.

    ## Episode End
    Terminated when the lap(s) are completed (``info["reason"] == "lap_completed"``), when the
    car's centre is more than 1 m beyond a track edge (``"off_track"``), when it has spun
    (heading error beyond 90 deg or going backwards, ``"spun"``), or when the physics became
    non-finite (``"non_finite"``, with ``info["error"]``). Truncated at
    ``max_lap_time_factor`` x the QSS lap time x laps (``"time_limit"``). At the end ``info``
    holds ``lap_completed``, ``lap_time_s`` (None unless completed), ``lap_times_s``,
    ``sector_times_s`` (three equal-length sectors per lap) and ``qss_lap_time_s``.

    ## Arguments
    ``gymnasium.make("F1Lap-v0", track="seed_sector", laps=1, start_speed_mps=None,
    control_hz=50.0, physics_hz=200.0, reward="qss_delta", randomize_start=False,
    max_lap_time_factor=2.0, params=None, render_mode=None, start="line",
    crash_forfeit="to_go", track_pool=None)``

    * ``track``: a built-in name (``f1_env.track.builtin.all_names()``, or ``"random_<seed>"`` for
      the procedural circuit of that seed) or an :class:`f1_env.Track`; or a pool, for
      training across tracks: a list or tuple of those (all circuits or all open), or
      ``"random"``, the procedural circuits ``random_0 ... random_<track_pool - 1>``. Every
      ``reset()`` draws a track of the pool uniformly with the env's ``np_random`` (so
      ``reset(seed=s)`` repeats it); ``self.track`` and ``self.env_params`` are then that
      track's, reset's ``info["track"]`` names it, ``qss_lap_time_s`` is its reference lap
      and ``pool_names`` lists the pool. The pool's tracks are resampled to one grid size
      (the largest track's, :func:`f1_env.envs.core.make_params_set`) and run one compiled
      program; ``spec.max_episode_steps`` is the pool's longest limit. A pool of one track is
      that track alone.
    * ``track_pool``: the number of procedural circuits of ``track="random"`` (an integer
      >= 1, default 32); only with ``track="random"``.
    * ``laps``: laps per episode (closed tracks only).
    * ``start_speed_mps``: override the start speed [m/s].
    * ``control_hz``, ``physics_hz``: action rate in [1, 1000] Hz and physics substep rate up
      to 20 kHz; ``physics_hz`` must be a whole multiple of ``control_hz``.
    * ``max_lap_time_factor``: the time limit in QSS lap times, in [1, 100];
      ``spec.max_episode_steps`` is that limit in steps.
    * ``params``: an :class:`f1_env.VehicleParams` (default: the 2022-era car).
    * ``start``: ``"line"`` (s = 0) or ``"anywhere"`` (see Starting State).
    * ``crash_forfeit``: ``"to_go"``, ``"gain"`` or ``"none"`` (see Rewards).
    * ``render_mode``: ``"rgb_array"`` (MuJoCo chase camera, 640x480) or None;
      ``metadata["render_fps"]`` is ``control_hz``, so recorded frames play in real time.
    * ``step_backend``: what runs the step. ``"auto"`` (default): one machine-code function
      compiled by Numba from the step's jaxpr (:mod:`f1_env.accel.jaxpr_numba`; about 7x
      XLA's step here), or XLA where that cannot be written (a pool of tracks, an operation
      it does not know). ``"numba"`` requires the Numba kernel, ``"xla"`` keeps XLA's.
      ``env.unwrapped.step_backend`` says which one runs. Both run the same JAX program and
      agree to float32 rounding. The kernel of a track and car is compiled once (about
      20-40 s) and kept on disk for later processes (``F1LAP_NUMBA_CACHE``). Until it is
      built, ``"auto"`` steps with XLA and builds it in a background process, switching to
      it at the first reset after it is ready (``env.unwrapped.wait_for_kernel()`` waits
      for it); ``"numba"`` compiles it before the first step, so every episode runs one
      backend from the start (for runs that must repeat bit for bit from a cold cache).
      What make computes (the QSS reference, the compiled reset and steps) is kept in
      F1Lap's store (:mod:`f1_env.util.store`): a later process makes the same env without
      tracing or compiling anything.

    JAX's CPU dispatch: constructing the env asks JAX to run CPU computations inline on the
    calling thread (``jax.config`` ``jax_cpu_enable_async_dispatch = False``, which JAX reads
    once, when its CPU backend starts: it takes effect if no JAX computation ran before in
    the process), since the env's reset and XLA step are tiny programs waited for at once
    (``step_backend="xla"`` runs about twice as fast so). ``F1LAP_CPU_ASYNC_DISPATCH=1``
    keeps JAX's asynchronous dispatch (:mod:`f1_env.util.jax_runtime`). Importing
    :mod:`f1_env` changes no JAX setting.

    Gymnasium 1.x has no plugin entry points: ``gymnasium.make("F1Lap-v0")`` needs
    ``import f1_env`` first, and tools that take only an env id can pass the module-prefixed id
    ``"f1_env:F1Lap-v0"``, which imports it. The batched version, :class:`F1LapVectorEnv`, is
    ``gymnasium.make_vec("F1Lap-v0", num_envs)``.

    ## Version History
    * v0: initial version. Changed since, with the dynamics, the observation (of a car with
      more than one gear) and the reward as they were:

      * the last sector boundary is the finish itself, so every completed lap reports its lap
        time and all its sector times (on some track lengths float32 rounding lost them);
      * a one-gear car observes gear -1 (was NaN);
      * ``metadata["render_fps"]`` is the control rate (was 30) and ``spec.max_episode_steps``
        the internal time limit in steps (was None);
      * the batched env autoresets ``NEXT_STEP`` by default, as Gymnasium's own vector envs
        (it was ``SAME_STEP`` only, now ``autoreset_mode=AutoresetMode.SAME_STEP``); its
        ``info`` is Gymnasium's dict of arrays with ``_key`` masks, ``final_info`` included
        (was an object array of dicts); it takes ``max_episode_steps``, and ``reset()`` after
        ``reset(seed=s)`` continues the seeded streams (it drew fresh ones);
      * bad arguments (bools as numbers, unbounded rates and time limits, bad seeds, actions
        beyond float32) are a ``ValueError`` naming the argument;
      * new options for training, off by default: ``start="anywhere"`` and
        ``crash_forfeit="gain"`` / ``"none"``.
      * ``core.make_params(off_track_margin_m=...)`` may be negative (the car's centre must
        stay that far inside the edges; -1 m keeps the whole car on the road, the optimal
        lap's bound); the default stays 1 m.
      * new option, off by default: ``track`` may be a pool of tracks (a list, or
        ``"random"`` with ``track_pool``), one drawn at every reset.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50.0}  # per env: control_hz

    def __init__(self, *args, **kwargs):
        a = _Arguments(*args, **kwargs)  # bound as the signature below says
        refuse_forked_jax()
        jax_runtime.run_inline()  # before the first JAX computation: see the class docstring
        if a.render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {a.render_mode!r}: must be 'rgb_array' or None")
        if a.step_backend not in STEP_BACKENDS:
            raise ValueError(
                f"step_backend = {a.step_backend!r}: must be one of {', '.join(STEP_BACKENDS)}"
            )
        self._backend_choice = a.step_backend
        self._pool, self.params, env_params = EnvOptions.of(a).build()
        self.pool_names = [t.name for t in self._pool]
        # A pool: its stacked params (device) and each track's (host); the current track is
        # drawn at every reset (pool track 0 until then).
        self._stacked = env_params if len(self._pool) > 1 else None
        self._pool_params = None if self._stacked is None else pool_params(env_params)
        self._k = 0
        self.track = self._pool[0]
        self.env_params = env_params if self._stacked is None else self._pool_params[0]
        self.metadata = dict(self.metadata, render_fps=float(a.control_hz))  # frames in real time
        self.max_episode_steps = max(map(truncation_step, self._pool_params or [env_params]))
        self.render_mode = a.render_mode
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Box(
            -core.OBS_BOUND, core.OBS_BOUND, (core.OBS_SIZE,), np.float32
        )
        self._reward_names = reward_names(self.env_params)
        # The info entries of a step, in the order the packed step writes them.
        self._info_names = (*PACK[3:], *self._reward_names)
        self._qss_lap = float(self.env_params.ref_lap_time_s)
        self._build()
        self._state = None
        self._done = False
        self._scene = None
        self._trail: list[tuple[float, float]] = []

    __init__.__signature__ = init_signature(_Arguments)

    def _build(self):
        self._building = None  # a Numba kernel built in the background (single track only)
        if self._stacked is not None:  # a pool: one program for all its tracks
            if self._backend_choice == "numba":
                raise ValueError(
                    "step_backend = 'numba': a pool of tracks steps with XLA only "
                    "(step_backend='auto' or 'xla')"
                )
            self._flat = Flat(self._pool_params[0])
            step, reset = pooled(self._stacked, self._flat)
            self._reset_fn, self._step_fn = jax.jit(reset), jax.jit(few_kernels(step))
            self.step_backend = "xla"
            return
        # One track: programs kept from an earlier process are loaded, not traced again
        # (f1_env/envs/programs.py).
        ep, flat = self.env_params, Flat(self.env_params)
        self._flat, key = flat, programs.params_key(ep)
        one = functools.cache(lambda: one_env_params(ep))
        state_spec = jax.ShapeDtypeStruct((flat.size,), np.float32)
        key_spec = jax.ShapeDtypeStruct((2,), np.uint32)
        self._reset_fn = programs.executable(
            "reset", lambda: packed_reset(one(), flat), [key_spec], key
        )
        if self._backend_choice != "xla":
            step = numba_step(ep, flat, self._backend_choice == "numba")
            if isinstance(step, KernelBuild):  # XLA's step until the kernel is built
                self._building = step
            elif step is not None:
                self._step_fn, self.step_backend = step, "numba"
                return
        # The step's float32 divides, square roots and loop carry in forms XLA fuses into
        # fewer kernels (f1_env/accel/xla_kernels.py): one env's step is kernel-bound.
        self._step_fn = programs.executable(
            "step",
            lambda: few_kernels(packed_step(one(), flat)),
            [state_spec, jax.ShapeDtypeStruct((3,), np.float32)],
            key,
        )
        self.step_backend = "xla"

    def _take_kernel(self):
        step = self._building.ready()
        if step is not None:
            self._step_fn, self.step_backend, self._building = step, "numba", None
        elif self._building.failed:
            self._building = None

    def wait_for_kernel(self, timeout_s: float | None = None) -> str:
        """Wait until the Numba kernel being built in the background (``step_backend="auto"``
        on a first run, see the class docstring) is ready, at most ``timeout_s`` seconds, and
        step with it from the next step on; returns ``step_backend``."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while self._building is not None:
            self._take_kernel()
            if self._building is None or (deadline is not None and time.monotonic() > deadline):
                break
            time.sleep(0.1)
        return self.step_backend

    def _track_arg(self) -> tuple:
        """The jitted functions' last arguments: the current track's index for a pool."""
        return () if self._stacked is None else (np.int32(self._k),)

    @property
    def spec(self) -> EnvSpec | None:
        """The registration spec; its ``max_episode_steps`` is the internal time limit in steps
        unless ``gymnasium.make(..., max_episode_steps=)`` set a (TimeLimit) limit of its own."""
        spec = self.__dict__.get("_spec")
        if spec is not None and spec.max_episode_steps is None:
            spec = dataclasses.replace(spec, max_episode_steps=self.max_episode_steps)
        return spec

    @spec.setter
    def spec(self, value: EnvSpec | None):
        self.__dict__["_spec"] = value

    @property
    def state(self) -> core.EnvState | None:
        """The functional-core state of the running episode (None before reset)."""
        return None if self._state is None else self._flat.unpack(jnp.asarray(self._state))

    # Pickling and deepcopy: drop the compiled functions and the renderer, rebuild them.
    def __getstate__(self):
        d = dict(self.__dict__)
        for k in ("_reset_fn", "_step_fn", "_scene", "_flat", "_building"):
            d.pop(k, None)
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._scene = None
        self._build()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if self._building is not None:  # the Numba kernel, once built, from this episode on
            self._take_kernel()
        if self._stacked is not None:  # a pool: draw the track (before the key)
            k = int(self.np_random.integers(len(self._pool)))
            if k != self._k and self._scene is not None:  # the scene shows one track
                self._scene.close()
                self._scene = None
            self._k, self.track, self.env_params = k, self._pool[k], self._pool_params[k]
            self._qss_lap = float(self.env_params.ref_lap_time_s)
        key = key_data(self.np_random)  # drawn on every reset: later streams stay the same
        if seed is not None:
            key = seed_key(seed)
        out = np.asarray(self._reset_fn(key, *self._track_arg()))
        self._state = out[core.OBS_SIZE :]
        self._done = False
        self._trail = []
        info = {"qss_lap_time_s": self._qss_lap}
        if self._stacked is not None:
            info["track"] = self.track.name
        return out[: core.OBS_SIZE].astype(np.float32), info

    def step(self, action):
        if self._state is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if self._done:
            raise gym.error.ResetNeeded("the episode has ended; call reset() before step()")
        a = check_action(action)
        out = np.asarray(self._step_fn(self._state, a, *self._track_arg()))
        state_end = core.OBS_SIZE + self._flat.size
        obs, self._state = out[: core.OBS_SIZE], out[core.OBS_SIZE : state_end]
        # The PACK scalars and the reward parts, as Python floats (one conversion).
        reward, term, trunc, *rest = out[state_end:].tolist()
        terminated, truncated = term != 0.0, trunc != 0.0
        info = dict(zip(self._info_names, rest))
        info["gear"] = int(info["gear"])
        info["reason"] = core.REASONS[int(info["reason"])]
        if terminated or truncated:
            self._done = True
            splits = self._flat.field(self._state, "split_times_s")
            reason = int(self._flat.field(self._state, "reason")[0])
            info.update(episode_info(splits, reason, self.env_params))
        return obs.astype(np.float32), reward, terminated, truncated, info

    def world_pose(self):
        """(x, y, yaw, steer) of the car in world coordinates [m, m, rad, rad]."""
        v = jax.device_get(self.state.vehicle)
        x, y, yaw = self.track.to_world(
            float(max(v.s_m, 0.0)), float(v.n_m), float(v.heading_error_rad)
        )
        return x, y, yaw, float(v.steer_rad)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        if self._state is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        try:
            from f1_env.viz.render import TrackScene
        except ModuleNotFoundError as err:
            raise gym.error.DependencyNotInstalled(
                f"rendering needs the 'render' extra: pip install 'f1lap[render]' ({err})"
            ) from None

        if self._scene is None:
            self._scene = TrackScene(self.track)
        x, y, yaw, steer = self.world_pose()
        self._trail.append((x, y))
        state = jax.device_get(self.state)
        v = state.vehicle
        overlay = {
            "time": f"{float(state.time_s):6.2f} s",
            "speed": f"{3.6 * float(np.hypot(v.vx_mps, v.vy_mps)):5.0f} km/h",
            "gear": f"{int(v.gear) + 1}",
        }
        return self._scene.frame(
            x, y, yaw, steer, trail_xy=np.asarray(self._trail), overlay=overlay
        )

    def close(self):
        if self._scene is not None:
            self._scene.close()
            self._scene = None
