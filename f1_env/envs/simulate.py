"""Whole-lap simulation: run a driver through the functional core and record a trajectory."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.envs import core, interfaces, rollout


@dataclasses.dataclass
class Trajectory:
    """A recorded run, sampled at the control rate (index 0 is the start). SI units.

    ``lap_time_s`` is the (first) lap's time, interpolated at the finish line; ``None`` when
    the lap was not completed. ``gear`` is 1-based.
    """

    track_name: str
    completed: bool
    lap_time_s: float | None
    lap_times_s: list[float]
    sector_times_s: list[float]
    qss_lap_time_s: float
    reason: str
    time_s: np.ndarray
    s_m: np.ndarray
    n_m: np.ndarray
    heading_error_rad: np.ndarray
    speed_mps: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    yaw_rate_radps: np.ndarray
    ax_mps2: np.ndarray
    ay_mps2: np.ndarray
    steer_rad: np.ndarray
    throttle: np.ndarray
    brake: np.ndarray
    gear: np.ndarray
    engine_rpm: np.ndarray
    slip_ratio_rear: np.ndarray
    reward: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray

    @property
    def total_return(self) -> float:
        return float(np.sum(self.reward))


def progress_m(traj) -> np.ndarray:
    """Distance along the centreline [m] of a recorded run, made non-decreasing (a car may
    creep backwards)."""
    return np.maximum.accumulate(np.asarray(traj.s_m, float))


def at_distance(traj, s_grid, values=None) -> np.ndarray:
    """``values`` (default: ``traj.time_s``), one per sample of ``traj``, at the distances
    ``s_grid`` [m], interpolated linearly on :func:`progress_m`. Samples that gain no distance
    are skipped (the first one reaching a distance is kept); outside the distance covered the
    first or last value is returned."""
    s = progress_m(traj)
    v = np.asarray(traj.time_s if values is None else values, float)
    keep = np.concatenate([[True], np.diff(s) > 0])  # strictly increasing for interpolation
    return np.interp(np.asarray(s_grid, float), s[keep], v[keep])


def lap_results(split_times_s, laps: int):
    """(lap_times, sector_times) from the split times of an episode (-1 = not reached)."""
    splits = [float(t) for t in np.asarray(split_times_s) if t >= 0]
    per_lap = core.NUM_SECTORS
    lap_ends = [splits[i] for i in range(per_lap - 1, len(splits), per_lap)]
    lap_times = list(np.diff([0.0] + lap_ends))
    sectors = list(np.diff([0.0] + splits))
    return [float(t) for t in lap_times], [float(t) for t in sectors]


def simulate_lap(
    track,
    driver,
    params=None,
    *,
    laps: int = 1,
    control_hz: float = 50.0,
    physics_hz: float = 200.0,
    max_lap_time_factor: float = 2.0,
    start_speed_mps: float | None = None,
    env_params: core.EnvParams | None = None,
    seed: int = 0,
) -> Trajectory:
    """Drive ``driver`` around ``track`` from the standard start and record the run.

    ``driver`` is an object with ``policy_apply(policy_params, obs) -> action`` and
    ``policy_params`` (a pure JAX policy and its weights: the whole run is one
    :func:`f1_env.envs.rollout.rollout`, compiled once per architecture), or with
    ``jax_policy(obs) -> action`` (a pure JAX function, run the same way), or anything with
    the SB3 ``predict(obs, deterministic=True)`` method (stepped from Python through the jitted
    core). Runs until the lap(s) are completed, the car leaves the track or spins, or the time
    limit (``max_lap_time_factor`` x the QSS lap time) is reached.

    A driver whose actions mean something else than the env's controls says so by its
    attributes ``interface`` and ``action_repeat`` (:mod:`f1_env.envs.interfaces`): its
    decisions are held and mapped as the interface's Gymnasium env does. The trajectory is
    recorded at every env step.
    """
    if env_params is None:
        env_params = core.make_params(
            track,
            params,
            laps=laps,
            control_hz=control_hz,
            physics_hz=physics_hz,
            max_lap_time_factor=max_lap_time_factor,
            start_speed_mps=start_speed_mps,
        )
    max_steps = rollout.max_steps(env_params)
    key = jax.random.PRNGKey(seed)
    interface = getattr(driver, "interface", "controls")
    repeat = interfaces.check_action_repeat(getattr(driver, "action_repeat", 1))
    policy = None
    if hasattr(driver, "policy_apply"):
        policy = driver.policy_apply, driver.policy_params
    elif hasattr(driver, "jax_policy"):
        policy = rollout.parameterless(driver.jax_policy), None
    if policy is not None:
        start, final, recs = rollout.rollout(
            *policy, key, env_params, max_steps, interface=interface, action_repeat=repeat
        )
        recs = jax.device_get(recs)
        valid = np.asarray(recs["valid"])
        n = int(valid.sum())
        states = jax.tree_util.tree_map(lambda x: np.asarray(x)[:n], recs["state"])
        infos = {k: np.asarray(v)[:n] for k, v in recs["info"].items()}
        rewards = np.asarray(recs["reward"])[:n]
    else:
        start, final, states, infos, rewards = _rollout_python(
            driver, env_params, key, max_steps, interface, repeat
        )
    return _trajectory(track, env_params, start, final, states, infos, rewards)


_env_action = jax.jit(interfaces.env_action, static_argnums=0)


def _rollout_python(driver, params, key, max_steps, interface="controls", repeat=1):
    obs, state = core.reset_jit(key, params)
    start = state
    recs, infos, rewards = [], [], []
    decision = None
    for t in range(max_steps):
        if t % repeat == 0:
            decision, _ = driver.predict(np.asarray(obs), deterministic=True)
            decision = jnp.asarray(decision, obs.dtype)
        action = decision
        if interface != "controls":
            action = _env_action(interface, obs, decision, params.vehicle)
        obs, state, reward, term, trunc, info = core.step_jit(key, state, action, params)
        recs.append(state)
        infos.append(info)
        rewards.append(float(reward))
        if bool(state.done):
            break
    stack = lambda xs: jax.tree_util.tree_map(lambda *a: np.stack([np.asarray(x) for x in a]), *xs)
    return start, state, stack(recs), stack(infos), np.asarray(rewards)


def _trajectory(track, params, start, final, states, infos, rewards) -> Trajectory:
    start = jax.device_get(start)
    v0 = start.vehicle
    first = lambda arr, x0: np.concatenate([[np.asarray(x0, float)], np.asarray(arr, float)])
    veh = states.vehicle
    laps_t, sectors = lap_results(np.asarray(final.split_times_s), params.laps)
    reason = core.REASONS[int(final.reason)]
    completed = reason == "lap_completed"
    s = first(infos["s_m"], v0.s_m)
    n = first(veh.n_m, v0.n_m)
    xi = first(veh.heading_error_rad, v0.heading_error_rad)
    x, y, yaw = track.to_world(np.clip(s, 0, None), n, xi)
    speed0 = float(np.hypot(v0.vx_mps, v0.vy_mps))
    return Trajectory(
        track_name=track.name,
        completed=completed,
        lap_time_s=laps_t[0] if completed and laps_t else None,
        lap_times_s=laps_t,
        sector_times_s=sectors,
        qss_lap_time_s=float(params.ref_lap_time_s),
        reason=reason,
        time_s=first(infos["time_s"], 0.0),
        s_m=s,
        n_m=n,
        heading_error_rad=xi,
        speed_mps=first(infos["speed_mps"], speed0),
        vx_mps=first(veh.vx_mps, v0.vx_mps),
        vy_mps=first(veh.vy_mps, v0.vy_mps),
        yaw_rate_radps=first(veh.yaw_rate_radps, 0.0),
        ax_mps2=first(infos["ax_mps2"], 0.0),
        ay_mps2=first(infos["ay_mps2"], 0.0),
        steer_rad=first(veh.steer_rad, 0.0),
        throttle=first(infos["throttle"], 0.0),
        brake=first(infos["brake"], 0.0),
        gear=first(infos["gear"], int(v0.gear) + 1),
        engine_rpm=first(infos["engine_rpm"], infos["engine_rpm"][0] if len(s) > 1 else 0.0),
        slip_ratio_rear=first(infos["slip_ratio_rear"], 0.0),
        reward=np.asarray(rewards, float),
        x_m=np.asarray(x, float),
        y_m=np.asarray(y, float),
        yaw_rad=np.asarray(yaw, float),
    )
