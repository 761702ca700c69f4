"""F1Lap as a gymnax environment: ``env, env_params = f1_env.gymnax.make("F1LapCommands-v0")``.

The functional core (:mod:`f1_env.envs.core`) and its action interfaces
(:mod:`f1_env.envs.interfaces`) behind gymnax's ``Environment`` API, so that JAX-native
trainers written for ``gymnax.make`` (PureJaxRL's ``ppo_continuous_action.py``, rejax's
algorithms) run on F1Lap with only the line that builds the env changed::

    >>> import jax, f1_env.gymnax
    >>> env, env_params = f1_env.gymnax.make("F1LapCommands-v0", track="seed_sector")
    >>> obs, state = env.reset(jax.random.PRNGKey(0), env_params)
    >>> action = env.action_space(env_params).sample(jax.random.PRNGKey(1)) * 0
    >>> obs, state, reward, done, info = env.step(jax.random.PRNGKey(2), state, action, env_params)
    >>> float(info["time_s"])  # one decision: 10 env steps of 0.02 s
    0.2

``jax.jit`` and ``jax.vmap`` (over keys, states and actions) apply as to any gymnax env;
gymnax's ``step`` resets an env whose episode ended (``done``) from the key it is given.

gymnax is an optional dependency (``pip install 'f1lap[gymnax]'``), with flax; importing
:mod:`f1_env` does not import this module. The extra holds gymnax below 1.0: gymnax 1.x
returns ``(obs, state, reward, terminated, truncated, info)`` from ``step``, which
PureJaxRL and rejax 0.1 do not take, and requires Gymnasium below 1.4.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

try:
    from flax import struct
    from gymnax.environments import environment, spaces
except ImportError as err:  # the optional extra
    raise ImportError(
        f"f1_env.gymnax needs gymnax and flax: pip install 'f1lap[gymnax]' (or pip install "
        f"'gymnax>=0.0.9,<1' flax) ({err})"
    ) from None

from f1_env._registration import ENV_ID, INTERFACE_IDS
from f1_env.envs import core, interfaces
from f1_env.envs.options import RANDOM_POOL, EnvOptions, truncation_step
from f1_env.envs.packed import STEP_BACKENDS

ENV_IDS = {ENV_ID: "controls", **INTERFACE_IDS}  # id -> interface name


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class EnvParams(core.EnvParams):
    """:class:`f1_env.envs.core.EnvParams` with gymnax's ``max_steps_in_episode``: the
    time limit in decisions from the line start (the env truncates at its own time limit,
    ``state.core_state.time_limit_s``; gymnax trainers read this field for the length of their
    evaluation loops)."""

    max_steps_in_episode: int = dataclasses.field(default=1, metadata=dict(static=True))


@struct.dataclass
class EnvState(environment.EnvState):
    """One env's state: the core's, its observation (the interfaces map each env step's action
    from it), and ``time``, the decisions taken in the episode."""

    core_state: core.EnvState
    obs: jax.Array  # (OBS_SIZE,), the observation of core_state
    time: jax.Array  # int32, decisions since the reset


class F1Lap(environment.Environment[EnvState, EnvParams]):
    """F1Lap (``F1Lap-v0`` and its interface ids) as a gymnax environment.

    One ``step`` is one decision of :func:`f1_env.envs.interfaces.step`: the action is
    clipped to [-1, 1], held for ``action_repeat`` env steps of ``1 / control_hz`` each and
    mapped at every env step by the interface, as the Gymnasium env of the same id does
    (:class:`f1_env.envs.wrappers.ActionInterface`). Physics, observation, reward and episode
    end are those of ``F1Lap-v0`` (:class:`f1_env.envs.gym_env.F1LapEnv`, whose docstring is
    their specification).

    ## Spaces
    * action: ``Box(-1, 1, (3,), float32)``, meaning the interface's: ``F1Lap-v0`` (steer,
      throttle, brake), ``F1LapCommands-v0`` a command to the QSS driver (lateral target,
      speed factor, steering offset), ``F1LapScaledSteer-v0``, ``F1LapOneFoot-v0`` (see
      :mod:`f1_env.envs.interfaces`). A NaN action cannot be refused under ``jit``: it ends
      the episode as ``"non_finite"`` (the Gymnasium env raises a ValueError).
    * observation: ``Box(-10, 10, (34,), float32)``, layout ``core.OBS_NAMES``.

    ## Rewards
    The sum of the env steps' rewards over the decision (``"qss_delta"``: seconds gained on
    the QSS reference, so that a completed lap's return is the reference lap time minus the
    lap time; a crash forfeits as ``crash_forfeit`` says).

    ## Episode End
    ``done`` is ``terminated | truncated``: the lap completed, off track, spun, non-finite, or
    the time limit (``info["truncated"]``; trainers that bootstrap on truncation read it, or
    ``info["discount"]``, 0 on termination only). The decision ends with the episode; the
    next ``step`` (gymnax's) starts a new one from its key.

    ``info`` (arrays): the core's step info (``reward_*`` parts summed over the decision,
    they add up to the reward; ``time_s``, ``s_m``, ``speed_mps``, ...), ``reason`` (int32,
    an index of ``core.REASONS``), ``completed`` (bool), ``lap_time_s`` (the first lap's
    time, as the Gymnasium env's ``info["lap_time_s"]``, NaN unless the lap was completed on
    this step), ``terminated``, ``truncated`` and ``discount``.

    ## Version History
    * v0: initial version.
    """

    def __init__(self, env_id: str, interface: str, action_repeat: int, params: EnvParams):
        super().__init__()
        self.env_id, self.interface, self.action_repeat = env_id, interface, action_repeat
        self._params = params

    @property
    def default_params(self) -> EnvParams:
        return self._params

    def step_env(self, key, state: EnvState, action, params: EnvParams):
        del key  # the dynamics are deterministic
        action = jnp.clip(jnp.asarray(action, state.obs.dtype), -1.0, 1.0)
        obs, cs, reward, terminated, truncated, info = interfaces.step(
            self.interface, self.action_repeat, state.core_state, state.obs, action, params
        )
        completed = cs.reason == core.LAP_COMPLETED
        info = dict(
            info,
            completed=completed,
            lap_time_s=jnp.where(completed, _first_lap_time_s(cs.split_times_s), jnp.nan),
            terminated=terminated,
            truncated=truncated,
            discount=jnp.where(terminated, 0.0, 1.0).astype(reward.dtype),
        )
        state = EnvState(core_state=cs, obs=obs, time=state.time + 1)
        return obs, state, reward, terminated | truncated, info

    def reset_env(self, key, params: EnvParams):
        obs, cs = core.reset(key, params)
        return obs, EnvState(core_state=cs, obs=obs, time=jnp.zeros((), jnp.int32))

    def get_obs(self, state: EnvState, params=None, key=None) -> jax.Array:
        return core.observation(state.core_state, self._params if params is None else params)

    def is_terminal(self, state: EnvState, params: EnvParams) -> jax.Array:
        return state.core_state.done

    @property
    def name(self) -> str:
        return self.env_id

    @property
    def num_actions(self) -> int:
        return 3

    def action_space(self, params: EnvParams | None = None) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (3,), jnp.float32)

    def observation_space(self, params: EnvParams | None = None) -> spaces.Box:
        return spaces.Box(-core.OBS_BOUND, core.OBS_BOUND, (core.OBS_SIZE,), jnp.float32)


def _first_lap_time_s(split_times_s):
    """The first lap's time from the split times (-1 = not reached), as
    :func:`f1_env.envs.simulate.lap_results` counts it: the end of the ``NUM_SECTORS``-th
    split reached (a start ``"anywhere"`` reaches only the splits after it); NaN when fewer
    were reached."""
    reached = split_times_s >= 0
    nth = jnp.cumsum(reached)
    end = jnp.sum(jnp.where(reached & (nth == core.NUM_SECTORS), split_times_s, 0.0))
    return jnp.where(nth[-1] >= core.NUM_SECTORS, end, jnp.nan)


def make(
    env_id: str = ENV_ID,
    *,
    action_repeat: int | None = None,
    render_mode=None,
    step_backend="auto",
    **options,
) -> tuple[F1Lap, EnvParams]:
    """``(env, env_params)`` for the id ``env_id`` with the Gymnasium env's keyword
    arguments, as ``gymnax.make`` returns them.

    Args:
        env_id: ``"F1Lap-v0"`` (the controls), ``"F1LapCommands-v0"`` (QSS-driver
            commands, 10 env steps per decision), ``"F1LapScaledSteer-v0"`` or
            ``"F1LapOneFoot-v0"``; the prefix ``"f1_env:"`` is allowed.
        action_repeat: env steps per decision, in [1, 1000]; None: the interface's default
            (:func:`f1_env.envs.interfaces.get`). ``F1Lap-v0`` with ``action_repeat=k`` is
            the Gymnasium ``ActionInterface(F1LapEnv(...), "controls", k)``.
        options: the env options (:class:`f1_env.envs.options.EnvOptions`): track, laps,
            start_speed_mps [m/s], control_hz [Hz], physics_hz [Hz], reward,
            randomize_start, max_lap_time_factor, params, start, crash_forfeit, as
            ``gymnasium.make(env_id, ...)`` (:class:`f1_env.envs.gym_env.F1LapEnv`), checked
            the same way. ``track`` is one track (a built-in name or an :class:`f1_env.Track`).
        render_mode: None only (render from recorded states with :mod:`f1_env.viz`).
        step_backend: ``"auto"`` or ``"xla"``, accepted so that a Gymnasium env's keyword
            arguments carry over: the step is JAX, compiled under the caller's ``jit``.
        track_pool: None only: a pool of tracks (a list of tracks, ``"random"``) is not one
            env's params here; build one env per track, or ``vmap`` over the stacked params
            of :func:`f1_env.envs.core.make_params_set`.

    Returns:
        ``env`` (:class:`F1Lap`) and ``env_params`` (:class:`EnvParams`, the core's params
        with ``max_steps_in_episode``, the time limit in decisions).

    Raises:
        ValueError: naming the argument, for an unknown id or a bad value.
    """
    opts = EnvOptions.from_keywords("make", options)
    env_id = _checked_env_id(env_id, render_mode, step_backend, opts.track, opts.track_pool)
    interface = ENV_IDS[env_id]
    repeat = interfaces.get(interface).action_repeat if action_repeat is None else action_repeat
    repeat = interfaces.check_action_repeat(repeat)
    _, _, cp = opts.build()
    fields = {f.name: getattr(cp, f.name) for f in dataclasses.fields(cp)}
    env_params = EnvParams(**fields, max_steps_in_episode=math.ceil(truncation_step(cp) / repeat))
    return F1Lap(env_id, interface, repeat, env_params), env_params


def _checked_env_id(env_id, render_mode, step_backend, track, track_pool) -> str:
    """``env_id`` without its ``"f1_env:"`` prefix, once :func:`make`'s arguments that the
    gymnax env refuses (an unknown id, rendering, a step backend other than JAX's, a pool of
    tracks) are checked; a ValueError names the argument."""
    env_id = env_id.removeprefix("f1_env:") if isinstance(env_id, str) else env_id
    if env_id not in ENV_IDS:
        raise ValueError(f"env_id = {env_id!r}: one of {', '.join(ENV_IDS)}")
    if render_mode is not None:
        raise ValueError(
            f"render_mode = {render_mode!r}: the gymnax env does not render (None only); "
            f"render recorded states with f1_env.viz, or use gymnasium.make({env_id!r})"
        )
    if step_backend not in ("auto", "xla"):
        known = ", ".join(STEP_BACKENDS)
        raise ValueError(
            f"step_backend = {step_backend!r}: the gymnax env's step is JAX, compiled under the "
            f"caller's jit ('auto' or 'xla'; the Gymnasium env takes {known})"
        )
    pool = isinstance(track, list | tuple) or (isinstance(track, str) and track == RANDOM_POOL)
    if track_pool is not None or pool:
        what = f"track_pool = {track_pool!r}" if track_pool is not None else f"track = {track!r}"
        raise ValueError(
            f"{what}: the gymnax env runs one track (a built-in name or an f1_env.Track); for a "
            f"pool make one env per track, or vmap over f1_env.envs.core.make_params_set's params"
        )
    return env_id


__all__ = ["ENV_IDS", "EnvParams", "EnvState", "F1Lap", "make"]
