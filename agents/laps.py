"""The one way the project evaluates a driver: deterministic episodes from given starts.

:func:`evaluate` is what ``evaluate.py`` (:mod:`agents.evaluation`), the SB3 trainer's
evaluations (:class:`agents.sb3.training.LapEvalCallback`), ``agents.ship``, the any-track
table (:mod:`agents.any_track`) and the benchmark (:mod:`agents.benchmark`) call. Episode
``j`` starts from the functional core's ``reset(PRNGKey(seeds[j]), env_params)``, which is
where a Gymnasium env's ``reset(seed=seeds[j])`` starts too. A driver is run as
:func:`f1_env.envs.simulate.simulate_lap` runs it (the driver protocol there):

* a JAX policy (``policy_apply`` and ``policy_params``) without recorded runs: every start
  in one ``vmap`` of :func:`f1_env.envs.rollout.evaluate_laps`, compiled once per policy
  architecture and track layout (over a stack of tracks with ``stacked``);
* otherwise, or with ``record=True``: one :func:`~f1_env.envs.simulate.simulate_lap` per
  start (an SB3 ``predict`` stepped from Python through the jitted core), whose trajectories
  come back in :attr:`Laps.runs`.

The JAX trainers' in-training evaluators (:mod:`agents.jaxrl`) call
:func:`f1_env.envs.rollout.evaluate_laps` inside their own jitted programs, batched over the
seeds they train.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Callable

import numpy as np


@dataclasses.dataclass(frozen=True)
class JaxDriver:
    """A deterministic policy in JAX and the interface its actions mean
    (:mod:`f1_env.envs.interfaces`), as :func:`evaluate` and ``simulate_lap`` take it."""

    name: str
    policy_apply: Callable
    policy_params: object
    interface: str = "controls"
    action_repeat: int = 1


def _zero_command(obs):
    import jax.numpy as jnp

    return jnp.zeros(3, obs.dtype)


def qss_commands_driver() -> JaxDriver:
    """The QSS driver as a command policy (a zero command: on the centreline at the
    reference pace), through ``F1LapCommands-v0``'s interface, every env step."""
    from f1_env.envs import rollout

    return JaxDriver("qss", rollout.parameterless(_zero_command), None, "qss_commands", 1)


@dataclasses.dataclass(frozen=True)
class Laps:
    """The episodes of one driver, one entry per start (per track, then start, when
    ``stacked``). SI units."""

    seeds: tuple[int, ...]
    completed: np.ndarray  # bool
    lap_time_s: np.ndarray  # NaN where the lap was not completed (the rollout's dtype)
    progress: np.ndarray  # distance reached / race length, in [0, 1]
    reasons: tuple[str, ...] | None = None  # how each episode ended (from simulated runs)
    returns: np.ndarray | None = None  # each episode's return [s] (from simulated runs)
    runs: tuple | None = None  # the recorded Trajectory of each episode (record=True)


def evaluate(
    driver,
    env_params,
    seeds,
    *,
    track=None,
    record: bool = False,
    stacked: bool = False,
    num_steps: int | None = None,
    on_episode: Callable | None = None,
) -> Laps:
    """``driver``'s deterministic episodes on ``env_params`` from the starts ``seeds``.

    ``track`` (the track of ``env_params``) is needed for simulated runs. ``stacked``:
    ``env_params`` is a stack of tracks (:func:`f1_env.envs.core.make_params_set`), every one
    driven from every start (JAX policies only). ``num_steps`` defaults to the episode's
    time limit. ``on_episode(j, trajectory, wall_s)`` is called after each simulated episode.
    """
    seeds = tuple(int(s) for s in seeds)
    if hasattr(driver, "policy_apply") and not record:
        return _vmapped(driver, env_params, seeds, stacked, num_steps)
    if stacked:
        raise ValueError("a stack of tracks is driven by a JAX policy only (record=False)")
    return _simulated(driver, env_params, seeds, track, on_episode)


def _vmapped(driver, env_params, seeds, stacked, num_steps) -> Laps:
    import jax

    from f1_env.envs import rollout

    if num_steps is None:
        num_steps = rollout.max_steps(env_params)
    keys = jax.vmap(jax.random.PRNGKey)(np.asarray(seeds))
    completed, lap, progress = jax.device_get(
        _compiled()(
            driver.policy_apply,
            driver.policy_params,
            keys,
            env_params,
            num_steps,
            getattr(driver, "interface", "controls"),
            getattr(driver, "action_repeat", 1),
            stacked,
        )
    )
    return Laps(seeds, np.asarray(completed, bool), np.asarray(lap), np.asarray(progress))


@functools.cache
def _compiled():
    """:func:`f1_env.envs.rollout.evaluate_laps` over the keys (and over a stack of tracks),
    jitted once per policy architecture, layout and length."""
    import jax

    from f1_env.envs import rollout

    def laps(apply, weights, keys, env_params, num_steps, interface, repeat, stacked):
        def one(p):
            return rollout.evaluate_laps(
                apply, weights, keys, p, num_steps, interface=interface, action_repeat=repeat
            )

        return jax.vmap(one)(env_params) if stacked else one(env_params)

    return jax.jit(laps, static_argnums=(0, 4, 5, 6, 7))


def _simulated(driver, env_params, seeds, track, on_episode) -> Laps:
    import time

    from f1_env.envs import core
    from f1_env.envs.simulate import simulate_lap

    if track is None:
        raise ValueError("simulated episodes need the track of env_params")
    race_m = float(core.race_length_m(env_params))
    runs = []
    for j, seed in enumerate(seeds):
        t0 = time.perf_counter()
        runs.append(simulate_lap(track, driver, env_params=env_params, seed=seed))
        if on_episode is not None:
            on_episode(j, runs[-1], time.perf_counter() - t0)
    return Laps(
        seeds=seeds,
        completed=np.array([r.completed for r in runs], bool),
        lap_time_s=np.array([r.lap_time_s if r.completed else math.nan for r in runs], float),
        progress=np.array([min(float(r.s_m[-1]) / race_m, 1.0) for r in runs]),
        reasons=tuple(r.reason for r in runs),
        returns=np.array([r.total_return for r in runs]),
        runs=tuple(runs),
    )


@dataclasses.dataclass(frozen=True)
class LapEvaluation:
    """A summary of :class:`Laps` (lap times over completed laps only; SI units)."""

    timesteps: int  # training steps when evaluated
    episodes: int
    completion_rate: float  # fraction of episodes that completed the lap [-]
    mean_lap_time_s: float | None  # None when no lap was completed
    best_lap_time_s: float | None
    mean_return: float  # env reward (unscaled): seconds gained on the reference [s]
    mean_progress: float  # distance reached / track length [-]
    reasons: dict[str, int]  # how the episodes ended

    @classmethod
    def of(cls, laps: Laps, timesteps: int = 0) -> LapEvaluation:
        done = laps.completed
        times = laps.lap_time_s[done]
        reasons: dict[str, int] = {}
        for r in laps.reasons or ():
            reasons[r] = reasons.get(r, 0) + 1
        return cls(
            timesteps=int(timesteps),
            episodes=len(done),
            completion_rate=float(done.sum()) / len(done),
            mean_lap_time_s=float(np.mean(times)) if times.size else None,
            best_lap_time_s=float(np.min(times)) if times.size else None,
            mean_return=float(np.mean(laps.returns)) if laps.returns is not None else math.nan,
            mean_progress=float(np.mean(laps.progress)),
            reasons=reasons,
        )

    def score(self) -> tuple[float, float, float]:
        """Order of merit: completion rate, then lap time, then return."""
        lap = -self.mean_lap_time_s if self.mean_lap_time_s is not None else -math.inf
        return (self.completion_rate, lap, self.mean_return)

    def summary(self) -> str:
        lap = "-" if self.mean_lap_time_s is None else f"{self.mean_lap_time_s:.3f} s"
        best = "-" if self.best_lap_time_s is None else f"{self.best_lap_time_s:.3f} s"
        ends = ", ".join(f"{k} {v}" for k, v in sorted(self.reasons.items()))
        return (
            f"eval @ {self.timesteps} steps: completed {self.completion_rate:.0%} of "
            f"{self.episodes}, mean lap {lap}, best {best}, return {self.mean_return:+.3f}, "
            f"progress {self.mean_progress:.0%} ({ends})"
        )
