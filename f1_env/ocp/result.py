"""The result of a minimum-time solve: :class:`OptimalLap`."""

from __future__ import annotations

import dataclasses

import numpy as np

from f1_env.ocp.model import NUM_STAGES


@dataclasses.dataclass(frozen=True)
class OptimalLap:
    """A minimum-time lap. Arrays are on the mesh nodes ``s_m`` (N + 1,), SI units.

    ``lap_time_s`` is ``None`` unless the solve converged (``converged``: IPOPT converged and
    the lap is no slower than the QSS reference, :func:`f1_env.ocp.rounds.settle`); ``status``
    is IPOPT's return status, or says why a lap was not accepted. Controls are piecewise
    constant per interval: element k applies on ``[s_m[k], s_m[k+1])`` (the last element
    repeats the last interval's). ``gear`` is 1-based (the schedule the OCP held); the
    point-mass model has no steer, pedal, wheel or gear states (zeros). ``options`` holds the
    solve's options and ``gear_schedule_consistent``.
    """

    track_name: str
    model: str
    converged: bool
    status: str
    lap_time_s: float | None
    qss_lap_time_s: float
    iterations: int
    solve_time_s: float
    num_intervals: int
    s_m: np.ndarray
    time_s: np.ndarray
    n_m: np.ndarray
    heading_error_rad: np.ndarray
    speed_mps: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    yaw_rate_radps: np.ndarray
    omega_rear_radps: np.ndarray
    steer_rad: np.ndarray
    steer_rate_radps: np.ndarray
    throttle: np.ndarray
    brake: np.ndarray
    gear: np.ndarray
    options: dict
    # the MGU-K's deployment (0-1) per interval, like the controls; zeros without an MGU-K
    # (its energy over the lap [J] is ``options["mguk_energy_j"]``)
    mguk_deploy: np.ndarray | None = None

    def sector_times_s(self, num_sectors: int = 3) -> list[float]:
        bounds = self.s_m[-1] * np.arange(num_sectors + 1) / num_sectors
        return [float(x) for x in np.diff(np.interp(bounds, self.s_m, self.time_s))]

    def time_at(self, s_m):
        """OCP time [s] at progress ``s_m`` (interpolated on the nodes)."""
        return np.interp(s_m, self.s_m, self.time_s)

    # -- cache (de)serialisation
    _ARRAYS = (
        "s_m",
        "time_s",
        "n_m",
        "heading_error_rad",
        "speed_mps",
        "vx_mps",
        "vy_mps",
        "yaw_rate_radps",
        "omega_rear_radps",
        "steer_rad",
        "steer_rate_radps",
        "throttle",
        "brake",
        "gear",
        "mguk_deploy",
    )

    def _meta(self) -> dict:
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if f.name not in self._ARRAYS
        }


def optimal_lap(
    track,
    model,
    layout,
    z,
    prob,
    s_nodes,
    gear0,
    schedule,
    converged,
    status,
    qss_lap,
    iters,
    solve_time,
    options,
) -> OptimalLap:
    """The :class:`OptimalLap` of the solution ``z`` (physical) of ``prob``: the nodes' states,
    the controls per interval, the clock; ``lap_time_s`` only when ``converged``."""
    x0 = z[: layout.ny]
    u, ys = layout.stage_states(z)
    nodes = np.concatenate([x0[None], ys[:, -1]], axis=0)
    dt = prob.interval_times(z / _scale_vector(prob, layout))
    t_nodes = np.concatenate([[0.0], np.cumsum(dt)])
    last = lambda a: np.concatenate([a, a[-1:]])
    zeros = np.zeros_like(s_nodes)
    if model == "axle":
        vx, vy = nodes[:, 2], nodes[:, 3]
        gear_nodes = np.concatenate([[gear0], schedule[0][:, -1]]) + 1
        fields = dict(
            vx_mps=vx,
            vy_mps=vy,
            speed_mps=np.hypot(vx, vy),
            yaw_rate_radps=nodes[:, 4],
            omega_rear_radps=nodes[:, 5],
            steer_rad=nodes[:, 7],
            steer_rate_radps=last(u[:, 0]),
            throttle=nodes[:, 8],
            brake=nodes[:, 9],
            gear=gear_nodes.astype(np.int64),
            mguk_deploy=last(u[:, 3]) if u.shape[1] > 3 else zeros,
        )
    else:
        v = nodes[:, 2]
        fields = dict(
            vx_mps=v,
            vy_mps=zeros,
            speed_mps=v,
            yaw_rate_radps=zeros,
            omega_rear_radps=zeros,
            steer_rad=zeros,
            steer_rate_radps=zeros,
            throttle=zeros,
            brake=zeros,
            gear=np.zeros(s_nodes.size, np.int64),
            mguk_deploy=zeros,
        )
    lap = float(t_nodes[-1]) if converged and np.all(np.isfinite(t_nodes)) else None
    if prob.ni:
        options = dict(options, mguk_energy_j=prob.energy(z / _scale_vector(prob, layout)) * 1e6)
    return OptimalLap(
        track_name=track.name,
        model=model,
        converged=lap is not None,
        status=status,
        lap_time_s=lap,
        qss_lap_time_s=qss_lap,
        iterations=iters,
        solve_time_s=solve_time,
        num_intervals=layout.n_int,
        s_m=s_nodes,
        time_s=t_nodes,
        n_m=nodes[:, 0],
        heading_error_rad=nodes[:, 1],
        options=dict(options),
        **fields,
    )


def _scale_vector(prob, layout):
    ys, us = prob.ys, prob.us
    return np.concatenate(
        [ys, np.tile(np.concatenate([us, np.tile(ys, NUM_STAGES)]), layout.n_int)]
    )
