"""Setting up and solving the minimum-time lap: inputs, bounds, the QSS warm start, the
gear-schedule iterations, and the result."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.ocp.cache import cache_dir, cache_key, cache_load, cache_store
from f1_env.ocp.gears import (
    SHIFT_TOLERANCE_M,
    gear_schedule,
    same_shifts,
    within_shift_speeds,
)
from f1_env.ocp.ipopt import solve_nlp
from f1_env.ocp.model import (
    DEFAULT_DS_M,
    DEPLOY_REG_WEIGHT,
    GRIP_MARGIN,
    MODELS,
    NUM_STAGES,
    PEDAL_RATE_MAX_1PS,
    RADAU_C,
    REG_WEIGHT,
    has_mguk,
)
from f1_env.ocp.nlp import BICYCLE_SCALE, Layout, Problem
from f1_env.ocp.result import OptimalLap
from f1_env.physics import dynamics
from f1_env.physics.params import VehicleParams
from f1_env.reference import qss
from f1_env.track import conditions
from f1_env.track.data import TrackData
from f1_env.track.geometry import Track
from f1_env.util import progress


def _check_inputs(track, params, model, ds_m, edge_margin_m, start_speed_mps):
    if not isinstance(track, Track):
        raise TypeError(f"track must be a f1_env.track.Track, got {type(track).__name__}")
    if not isinstance(params, VehicleParams):
        raise TypeError(f"params must be a VehicleParams, got {type(params).__name__}")
    if model not in MODELS:
        raise ValueError(f"model = {model!r}: must be one of {MODELS}")
    arrays = ("powertrain.engine_rpm", "powertrain.engine_torque_nm", "powertrain.gear_ratios")
    for name, value in params.flat().items():
        if np.ndim(value) != (1 if name in arrays else 0):
            raise ValueError(
                f"params.{name} has shape {np.shape(value)}: min_time_lap takes one "
                "parameter set, not a batch"
            )
    for group in ("chassis", "aero", "tyre", "powertrain", "brakes", "steering"):
        dataclasses.replace(getattr(params, group))  # re-runs the physical-range checks
    if not (isinstance(ds_m, (int, float)) and math.isfinite(ds_m) and 0.2 <= ds_m <= 100.0):
        raise ValueError(f"ds_m = {ds_m!r}: mesh spacing must be in [0.2, 100] m")
    if not (
        isinstance(edge_margin_m, (int, float))
        and math.isfinite(edge_margin_m)
        and edge_margin_m >= EDGE_MARGIN_MIN_M
    ):
        raise ValueError(
            f"edge_margin_m = {edge_margin_m!r}: must be >= {EDGE_MARGIN_MIN_M} m (a car "
            "whose centre is further past an edge has left the track)"
        )
    usable = (
        np.asarray(track.half_width_left_m)
        + np.asarray(track.half_width_right_m)
        - 2.0 * edge_margin_m
    )
    if np.min(usable) <= 0.0:
        i = int(np.argmin(usable))
        raise ValueError(
            f"track {track.name!r} is too narrow for the car at s = {track.s_m[i]:.1f} m: "
            f"{track.half_width_left_m[i] + track.half_width_right_m[i]:.2f} m wide, the car "
            f"needs more than 2 x edge_margin_m = {2 * edge_margin_m:.2f} m"
        )
    if (
        np.asarray(track.half_width_left_m)[0] < edge_margin_m
        or np.asarray(track.half_width_right_m)[0] < edge_margin_m
    ):
        raise ValueError(
            f"track {track.name!r}: the start on the centreline is closer than "
            f"edge_margin_m = {edge_margin_m} m to an edge"
        )
    if start_speed_mps is not None and not (
        isinstance(start_speed_mps, (int, float))
        and math.isfinite(start_speed_mps)
        and 1.0 <= start_speed_mps <= 120.0
    ):
        raise ValueError(
            f"start_speed_mps = {start_speed_mps!r}: must be in [1, 120] m/s "
            "(the OCP needs a rolling start)"
        )


def _bounds_and_guess(
    model, track, mesh_kappa, params, s_nodes, h, profile, v0, gear0, edge_margin_m
):
    """Scales, bounds and the QSS warm start, all in physical units."""
    n_nodes = s_nodes.size
    st = params.steering
    left = np.interp(s_nodes, track.s_m, track.half_width_left_m) - edge_margin_m
    right = np.interp(s_nodes, track.s_m, track.half_width_right_m) - edge_margin_m
    # Never past CENTRE_MARGIN of the way to the centre of curvature, on the inside of a bend:
    # there 1 - n kappa, which divides the progress rate, reaches zero. Only a surveyed edge
    # that folds over itself in a tight hairpin (a wider half width than the radius) is cut.
    k_in = _interval_max(track, mesh_kappa, s_nodes)
    left = np.minimum(left, CENTRE_MARGIN / np.maximum(k_in[0], 1e-9))
    right = np.minimum(right, CENTRE_MARGIN / np.maximum(k_in[1], 1e-9))
    s_prof = np.asarray(profile.s_m)
    v_ref = np.interp(s_nodes, s_prof, np.asarray(profile.speed_mps))
    a_ref = np.interp(s_nodes, s_prof, np.asarray(profile.accel_mps2))
    kappa = np.interp(s_nodes, track.s_m, mesh_kappa)
    v_ref[0] = v0
    if model == "axle":
        pt = params.powertrain
        rw = float(pt.wheel_radius_m)
        wheelbase = float(params.chassis.cog_to_front_m + params.chassis.cog_to_rear_m)
        max_steer, max_rate = float(st.max_angle_rad), float(st.max_rate_radps)
        y_scale = np.array(BICYCLE_SCALE)
        u_scale = np.array([1.0, 10.0, 10.0])
        # Loose bounds that keep s_dot well away from zero (heading error, lateral speed).
        y_lo = np.array([np.nan, -1.0, 1.0, -8.0, -3.0, 0.0, -60.0, -max_steer, 0.0, 0.0])
        y_hi = np.array([np.nan, 1.0, 150.0, 8.0, 3.0, 1000.0, 60.0, max_steer, 1.0, 1.0])
        u_lo = np.array([-max_rate, -PEDAL_RATE_MAX_1PS, -PEDAL_RATE_MAX_1PS])
        u_hi = -u_lo
        steer = np.clip(wheelbase * kappa, -max_steer, max_steer)
        slip = np.where(a_ref > 0, 0.03, -0.03)
        a_max = np.maximum(np.max(np.abs(a_ref)), 1.0)
        throttle = np.where(a_ref > -1.0, np.clip(0.3 + a_ref / 5.0, 0.0, 1.0), 0.0)
        brake = np.clip(-a_ref / a_max, 0.0, 1.0)
        guess_y = np.stack(
            [
                np.zeros(n_nodes),
                np.zeros(n_nodes),
                v_ref,
                np.zeros(n_nodes),
                v_ref * kappa,
                v_ref * (1.0 + slip) / rw,
                a_ref,
                steer,
                throttle,
                brake,
            ],
            axis=1,
        )
        guess_y[0, :8] = [0.0, 0.0, v0, 0.0, 0.0, v0 / rw, 0.0, 0.0]
        dt = h / np.maximum(0.5 * (v_ref[1:] + v_ref[:-1]), 1.0)
        guess_u = (
            np.stack([np.diff(steer), np.diff(throttle), np.diff(brake)], axis=1) / dt[:, None]
        )
        guess_u = np.clip(guess_u, u_lo, u_hi)
        if has_mguk(params):  # deploy with the throttle to start with
            u_scale = np.append(u_scale, 1.0)
            u_lo, u_hi = np.append(u_lo, 0.0), np.append(u_hi, 1.0)
            guess_u = np.concatenate([guess_u, throttle[:-1, None]], axis=1)
        x0 = guess_y[0].copy()
        x0_lo, x0_hi = x0.copy(), x0.copy()
        x0_lo[8:], x0_hi[8:] = 0.0, 1.0  # the pedals at the start are free
    else:
        y_scale = np.array([5.0, 0.2, 50.0])
        u_scale = np.array([20.0, 20.0])
        y_lo = np.array([np.nan, -0.5 * np.pi, 1.0])
        y_hi = np.array([np.nan, 0.5 * np.pi, 150.0])
        u_lo = np.array([-100.0, -100.0])
        u_hi = np.array([100.0, 100.0])
        guess_y = np.stack([np.zeros(n_nodes), np.zeros(n_nodes), v_ref], axis=1)
        drag = np.asarray(dynamics.drag_n(jnp.asarray(v_ref), params)) / float(
            params.chassis.mass_kg
        )
        guess_u = np.stack([(a_ref + drag)[:-1], (v_ref * v_ref * kappa)[:-1]], axis=1)
        x0 = np.array([0.0, 0.0, v0])
        x0_lo, x0_hi = x0, x0
    ny = y_scale.size
    lo_nodes = np.tile(y_lo, (n_nodes, 1))
    hi_nodes = np.tile(y_hi, (n_nodes, 1))
    lo_nodes[:, 0], hi_nodes[:, 0] = -right, left
    return dict(
        y_scale=y_scale,
        u_scale=u_scale,
        lo_nodes=lo_nodes,
        hi_nodes=hi_nodes,
        u_lo=u_lo,
        u_hi=u_hi,
        guess_y=guess_y,
        guess_u=guess_u,
        x0=x0,
        ny=ny,
        x0_lo=x0_lo,
        x0_hi=x0_hi,
    )


CENTRE_MARGIN = 0.8  # the line keeps within this share of the radius on the inside
# A car has left the track when no part of it touches the track, whose edges are the white
# lines (FIA International Sporting Code, Appendix L, chapter IV, art. 2 b). A 2022 car is
# 2.0 m wide over its wheels and its rear tyres 0.405 m wide: with the inner edge of an
# outer rear tyre on the line, its centre is 1.0 - 0.405 = 0.6 m past it.
TRACK_LIMITS_MARGIN_M = -0.6
WHOLE_CAR_MARGIN_M = 1.0  # half the car's width: the whole car on the road (the default)
EDGE_MARGIN_MIN_M = -1.0  # past this, no part of a 2 m car is left on the track
# An axle-model solve stops after this many iterations without progress to a feasible point
# (ipopt.Stall), and the next gear schedule is made from where it stopped.
STALL_ITERATIONS = 50
CONTINUATION_INTERVALS = 400  # meshes finer than this start from one twice as coarse
FROM_COARSE_IPOPT = {"mu_init": 1e-3, "bound_push": 1e-5, "bound_frac": 1e-5}
COARSE_GEAR_ITERATIONS = 2  # gear schedules on a coarse mesh (a start for the finer one)
MESH_CURVATURE_WINDOW_M = 10.0  # the OCP's curvature is averaged over this length
# The axle model's bound on the rear wheel's slip ratio: twice the tyre's peak (0.10 for both
# cars), where the longitudinal force has fallen to 0.90 of its peak. An optimal lap does
# not run there; an iterate that does is spinning the wheels (docs/quali_car.md, Sochi).
DEFAULT_MAX_SLIP_RATIO = 0.2
# min_time_lap's starts after the first: every variable of the guess moved by this share of
# itself (normal, a fixed seed per start), far below the mesh's resolution (a millimetre of
# a 10 m offset, 0.03 km/h of 300 km/h) and enough to take IPOPT down another path.
START_JITTER = 1e-4


def mesh_curvature(track, window_m=MESH_CURVATURE_WINDOW_M):
    """The centreline curvature the OCP sees: a surveyed track's (``Track.surveyed``, read from
    a CSV) averaged over ``window_m`` centred on each grid point (periodic on a circuit, the
    end values held on an open track), the same on every mesh; an exact track's as it is. The
    moving average keeps the heading change over every window; features shorter than the
    default 5 m mesh's two intervals, such as a kink in a surveyed centreline, are below what
    the collocation resolves and otherwise stall IPOPT (Sakhir's survey: a radius of 7 m over
    15 m in a 20 m hairpin)."""
    k = np.asarray(track.curvature_1pm, np.float64)
    if not getattr(track, "surveyed", False):
        return k  # exact geometry: nothing below the mesh to drop
    half = int(round(0.5 * window_m / track.ds_m))
    if half < 1:
        return k
    if track.closed:
        body = k[:-1]
        padded = np.concatenate([body[-half:], body, body[:half]])
    else:
        padded = np.concatenate([np.full(half, k[0]), k, np.full(half, k[-1])])
    csum = np.concatenate([[0.0], np.cumsum(padded)])
    width = 2 * half + 1
    avg = (csum[width:] - csum[:-width]) / width
    if track.closed:
        return np.append(avg, avg[0])
    return avg


def _interval_max(track, kappa, s_nodes):
    """Largest left (positive) and right (negative) curvature within a mesh interval of each
    node, (2, n_nodes) [1/m], both >= 0."""
    k = np.asarray(kappa)
    h = s_nodes[1] - s_nodes[0] if s_nodes.size > 1 else track.length_m
    half = max(int(np.ceil(h / track.ds_m)), 1)
    idx = np.clip(np.round(s_nodes / track.ds_m).astype(int), 0, k.size - 1)
    lo = np.clip(idx - half, 0, k.size - 1)
    hi = np.clip(idx + half, 0, k.size - 1)
    cum_max = [np.maximum(k, 0.0), np.maximum(-k, 0.0)]
    return np.stack([[c[a : b + 1].max() for a, b in zip(lo, hi)] for c in cum_max])


def _guess_from(coarse: OptimalLap, b, s_nodes, h, params):
    """Replace the QSS warm start in ``b`` by the coarse mesh's lap, interpolated in s (its
    states at the nodes, its controls per interval)."""
    at = lambda a: np.interp(s_nodes, coarse.s_m, np.asarray(a, float))
    vx = at(coarse.vx_mps)
    dt = h / np.maximum(0.5 * (vx[1:] + vx[:-1]), 1.0)
    accel = np.append(np.diff(vx) / dt, 0.0)  # the lagged a_x: the coarse lap's dv/dt
    y = np.stack(
        [
            at(coarse.n_m),
            at(coarse.heading_error_rad),
            vx,
            at(coarse.vy_mps),
            at(coarse.yaw_rate_radps),
            at(coarse.omega_rear_radps),
            accel,
            at(coarse.steer_rad),
            at(coarse.throttle),
            at(coarse.brake),
        ],
        axis=1,
    )
    y = np.clip(
        y, np.nan_to_num(b["lo_nodes"], nan=-np.inf), np.nan_to_num(b["hi_nodes"], nan=np.inf)
    )
    y[0] = b["guess_y"][0]
    y[0, 7:] = np.clip(y[1, 7:], b["lo_nodes"][0, 7:], b["hi_nodes"][0, 7:])
    u = np.diff(y[:, 7:], axis=0) / dt[:, None]
    if b["u_lo"].size > 3:
        u = np.concatenate([u, at(coarse.mguk_deploy)[:-1, None]], axis=1)
    b["guess_y"] = y
    b["guess_u"] = np.clip(u, b["u_lo"], b["u_hi"])


def _stage_interp(nodes_arr, s_nodes, s_stage):
    return np.stack(
        [np.interp(s_stage, s_nodes, nodes_arr[:, i]) for i in range(nodes_arr.shape[1])], axis=-1
    )


def _pack(layout, x0, u, ys):
    """Physical (x0, u (n_int, nu), ys (n_int, 2, ny)) -> z (unscaled)."""
    z = np.empty(layout.nz)
    z[: layout.ny] = x0
    w = np.concatenate([u, ys.reshape(layout.n_int, -1)], axis=1)
    z[layout.w_index()] = w
    return z


def min_time_lap(
    track: Track,
    params: VehicleParams | None = None,
    *,
    model: str = "axle",
    ds_m: float | None = None,
    edge_margin_m: float = WHOLE_CAR_MARGIN_M,
    grip_margin: float = GRIP_MARGIN,
    start_speed_mps: float | None = None,
    max_iter: int = 500,
    gear_iterations: int = 5,
    tol: float = 1e-8,
    max_cpu_time_s: float = 600.0,
    cache: bool | str | os.PathLike = True,
    verbose: bool = False,
    ipopt_options: dict | None = None,
    continuation: bool = True,
    max_slip_ratio: float | None = None,
    starts: int = 1,
) -> OptimalLap:
    """Minimum-time lap of ``params`` (default car) on ``track`` from the environment's start.

    Args:
      track: a :class:`f1_env.track.Track` (open: to its end; closed: one flying lap).
      params: :class:`f1_env.VehicleParams` (validated when built); default ``VehicleParams()``.
      model: ``"axle"`` (the environment's bicycle) or ``"point_mass"`` (g-g circle).
      ds_m: mesh spacing [m] (the number of intervals is ``ceil(L / ds_m)``); default
        ``DEFAULT_DS_M[model]`` (5 m axle, 2.5 m point mass), and for the axle model on a
        surveyed track (``Track.surveyed``) the ``MESH_CURVATURE_WINDOW_M`` (10 m) over which
        its curvature is averaged.
      edge_margin_m: the car's centre keeps this far inside both edges [m]; the default is
        half its width (the whole car on the road). Negative lets the centre past the edges,
        down to ``EDGE_MARGIN_MIN_M``: the track-limits rule keeps a car on the track while a
        tyre still touches the line, its centre about ``TRACK_LIMITS_MARGIN_M`` past it.
      grip_margin: the tyres use at most ``1 - grip_margin`` of each axle's friction ellipse (the
        cap of eq. (6) has a kink on the ellipse; a larger margin gives a lap whose controls
        replay open-loop more robustly, at a small cost in time).
      start_speed_mps: start speed [m/s]; default the environment's (track start speed for an
        open track, the QSS reference speed at s = 0 for a closed one).
      max_iter, tol, max_cpu_time_s: IPOPT limits (per solve).
      gear_iterations: most solves with an updated gear schedule (axle model); whether the last
        one reproduced its own schedule is ``options["gear_schedule_consistent"]``.
      cache: ``True`` (the default folder, :func:`cache_dir`), ``False`` (no cache) or a folder.
      verbose: print IPOPT's iteration log.
      ipopt_options: extra IPOPT options (override the defaults; not part of the cache key).
      continuation: on a mesh of more than ``CONTINUATION_INTERVALS`` intervals (axle model),
        solve the mesh twice as coarse first (the same way, so down to a coarse mesh of at
        most that many) and start from its lap and its gear schedule instead of the QSS
        reference's: on a real circuit a 5 m mesh then needs a few dozen iterations instead of
        hundreds.
      max_slip_ratio: bounds the rear wheel's slip ratio, ``|slip| <= max_slip_ratio`` at every
        collocation point (a path constraint). ``None`` (the default): the model's default,
        ``DEFAULT_MAX_SLIP_RATIO`` (0.2) for the axle model and none for the point mass, which
        has no wheels; ``math.inf``: no bound. Past the tyre's peak slip (0.10 for both cars)
        the wheel's speed is barely tied to its force, and without the bound an iterate can
        spin the wheels in a braking zone on full throttle against the brake: at Sochi the
        solves of both cars fail that way.
      starts: how many times the finest mesh is solved, the first from the
        coarser mesh's lap (or the QSS reference) as it is, each other from that guess with
        every variable moved by ``START_JITTER`` of itself (a fixed random draw per start);
        the fastest converged lap whose gear schedule is consistent is returned (the others'
        laps: ``options["start_laps_s"]``). A min-time lap has local optima: on a real
        circuit the same guess can end in a different line through a corner for a change of
        rounding (the 2022 car at Suzuka: 88.61 s or 88.14 s, the slower one braking 30 km/h
        more into Spoon), so a bound that must hold takes more than one start.

    Returns:
      :class:`OptimalLap`; ``converged=False`` (and ``lap_time_s=None``) with IPOPT's status
      when the solve failed or the problem is infeasible. Raises ``ValueError`` for bad input
      (including a track narrower than the car).
    """
    params = VehicleParams() if params is None else params
    if isinstance(params, VehicleParams) and isinstance(track, Track):
        params = conditions.vehicle_on(track, params)  # the track's air density, if it has one
    if ds_m is None:
        ds_m = DEFAULT_DS_M.get(model, DEFAULT_DS_M["axle"])  # an unknown model fails below
        if model == "axle" and getattr(track, "surveyed", False):
            # A surveyed centreline's curvature is averaged over MESH_CURVATURE_WINDOW_M: a
            # finer mesh resolves little more of the track (the 2022 car at Spielberg and
            # Budapest: 10 m laps 0.02 % and 0.11 % off the 5 m mesh's).
            ds_m = max(ds_m, MESH_CURVATURE_WINDOW_M)
    _check_inputs(track, params, model, ds_m, edge_margin_m, start_speed_mps)
    if not (isinstance(grip_margin, (int, float)) and 0.0 < grip_margin < 0.5):
        raise ValueError(f"grip_margin = {grip_margin!r}: must be in (0, 0.5)")
    if isinstance(starts, bool) or not isinstance(starts, int) or starts < 1:
        raise ValueError(f"starts = {starts!r}: must be an int >= 1")
    max_slip_ratio = _slip_bound(max_slip_ratio, model)
    options = dict(
        model=model,
        ds_m=float(ds_m),
        edge_margin_m=float(edge_margin_m),
        grip_margin=float(grip_margin),
        start_speed_mps=None if start_speed_mps is None else float(start_speed_mps),
        max_iter=int(max_iter),
        gear_iterations=int(gear_iterations),
        tol=float(tol),
        continuation=bool(continuation),
    )
    if max_slip_ratio is not None:  # absent without a bound: those laps keep their cache keys
        options["max_slip_ratio"] = max_slip_ratio
    if starts > 1:  # absent for one start: those laps keep their cache keys
        options["starts"] = starts
    folder = None if cache is False else (cache_dir() if cache is True else Path(cache))
    key = cache_key(track, params, options)
    if folder is not None:
        hit = cache_load(folder, key)
        if hit is not None:
            return hit
    n_int = int(math.ceil(float(track.length_m) / float(ds_m) - 1e-9))
    coarse = None
    if continuation and model == "axle" and n_int > CONTINUATION_INTERVALS:
        coarse = min_time_lap(
            track,
            params,
            model=model,
            ds_m=2.0 * float(ds_m),
            edge_margin_m=edge_margin_m,
            grip_margin=grip_margin,
            start_speed_mps=start_speed_mps,
            max_iter=max_iter,
            gear_iterations=min(gear_iterations, COARSE_GEAR_ITERATIONS),
            tol=tol,
            max_cpu_time_s=max_cpu_time_s,
            cache=cache,
            verbose=verbose,
            ipopt_options=ipopt_options,
            max_slip_ratio=math.inf if max_slip_ratio is None else max_slip_ratio,
        )
        if not coarse.converged:
            coarse = None  # start from the QSS reference after all
    with jax.enable_x64(True):
        result = _solve(
            track, params, options, max_cpu_time_s, verbose, ipopt_options or {}, coarse
        )
        if starts > 1:
            result = _best_of_starts(
                result,
                [
                    _solve(
                        track,
                        params,
                        options,
                        max_cpu_time_s,
                        verbose,
                        ipopt_options or {},
                        coarse,
                        jitter_seed=k,
                    )
                    for k in range(1, starts)
                ],
            )
        if coarse is not None:
            result = dataclasses.replace(
                result,
                iterations=result.iterations + coarse.iterations,
                solve_time_s=result.solve_time_s + coarse.solve_time_s,
            )
    if folder is not None:
        cache_store(folder, key, result)
    return result


def _best_of_starts(first, others):
    """The fastest converged lap with a consistent gear schedule of the starts (else the
    first start's), its solve time and iterations those of all the starts."""
    laps = [first, *others]

    def good(lap):
        return lap.converged and lap.options["gear_schedule_consistent"]

    best = min((lap for lap in laps if good(lap)), key=lambda lap: lap.lap_time_s, default=first)
    return dataclasses.replace(
        best,
        iterations=sum(lap.iterations for lap in laps),
        solve_time_s=sum(lap.solve_time_s for lap in laps),
        options=dict(
            best.options,
            start_laps_s=[round(float(lap.lap_time_s), 6) if good(lap) else None for lap in laps],
        ),
    )


def _slip_bound(max_slip_ratio, model):
    """The slip ratio's bound for ``options``: a float in (0, 1], or ``None`` for no bound."""
    if max_slip_ratio is None:
        return DEFAULT_MAX_SLIP_RATIO if model == "axle" else None
    if not (
        isinstance(max_slip_ratio, (int, float))
        and not isinstance(max_slip_ratio, bool)
        and (0.0 < max_slip_ratio <= 1.0 or max_slip_ratio == math.inf)
    ):
        raise ValueError(
            f"max_slip_ratio = {max_slip_ratio!r}: must be None (the default), in (0, 1], or "
            "math.inf (no bound)"
        )
    if max_slip_ratio == math.inf:
        return None
    if model != "axle":
        raise ValueError(f"max_slip_ratio: the {model!r} model has no wheels; use model='axle'")
    return float(max_slip_ratio)


def _solve(
    track, params, options, max_cpu_time_s, verbose, extra_ipopt, coarse=None, jitter_seed=None
):
    model, ds_m = options["model"], options["ds_m"]
    p64 = params.astype(jnp.float64)
    length = float(track.length_m)
    n_int = int(math.ceil(length / ds_m - 1e-9))
    mesh_kappa = mesh_curvature(track)
    td = dataclasses.replace(
        TrackData.from_track(track, jnp.float64), curvature_1pm=jnp.asarray(mesh_kappa)
    )
    profile = qss.speed_profile(track, p64, model=model, dtype=jnp.float64)
    qss_lap = float(profile.lap_time_s)
    s_nodes = np.linspace(0.0, length, n_int + 1)
    h = length / n_int
    if options["start_speed_mps"] is not None:
        v0 = options["start_speed_mps"]
    else:
        v0 = float(profile.speed_mps[0]) if track.closed else float(track.start_speed_mps)
    gear0 = int(dynamics.initial_state(v0, p64, dtype=jnp.float64).gear)
    b = _bounds_and_guess(
        model, track, mesh_kappa, p64, s_nodes, h, profile, v0, gear0, options["edge_margin_m"]
    )
    if coarse is not None:
        _guess_from(coarse, b, s_nodes, h, p64)
    ny = b["ny"]
    nu = b["u_scale"].size
    # point mass: friction circle, engine force; axle: the friction ellipse per axle, the revs
    slip_max = options.get("max_slip_ratio")
    nc = (3 if slip_max is None else 4) if model == "axle" else 2
    layout = Layout(ny=ny, nu=nu, nc=nc, n_int=n_int)
    s_stage = s_nodes[:-1, None] + RADAU_C[None, :] * h  # (n_int, 2)

    def to_stage(arr_nodes):
        return np.stack(
            [_stage_interp(arr_nodes, s_nodes, s_stage[:, j]) for j in range(NUM_STAGES)], axis=1
        )

    scale = np.concatenate(
        [
            b["y_scale"],
            np.tile(np.concatenate([b["u_scale"], np.tile(b["y_scale"], NUM_STAGES)]), n_int),
        ]
    )
    lo = _pack(layout, b["x0"], np.tile(b["u_lo"], (n_int, 1)), to_stage(b["lo_nodes"]))
    hi = _pack(layout, b["x0"], np.tile(b["u_hi"], (n_int, 1)), to_stage(b["hi_nodes"]))
    lo[:ny], hi[:ny] = b["x0_lo"], b["x0_hi"]
    z = _pack(layout, b["x0"], b["guess_u"], to_stage(b["guess_y"]))
    if jitter_seed is not None:  # another start of the same guess (min_time_lap's starts)
        rng = np.random.default_rng(jitter_seed)
        z = z * (1.0 + START_JITTER * rng.standard_normal(z.shape))
    z = np.clip(z, lo, hi)
    lbg = np.zeros(n_int * layout.ng_int)
    ubg = np.zeros(n_int * layout.ng_int)
    if nc:
        per = np.zeros(layout.ng_int, bool)
        per[NUM_STAGES * ny :] = True
        mask = np.tile(per, n_int)
        lbg[mask] = -np.inf
    # The first gear schedule comes from the point-mass QSS profile: faster in the corners than
    # the axle model's, so its gears do not hold the OCP under the rev limit where it can go
    # faster than the QSS reference (a schedule from a slower lap would, one round at a time).
    first = (
        profile
        if model == "point_mass"
        else qss.speed_profile(track, p64, model="point_mass", dtype=jnp.float64)
    )
    if coarse is not None:  # ... or from the coarse mesh's lap
        first = coarse
    t_nodes = np.interp(s_nodes, np.asarray(first.s_m), np.asarray(first.time_s))
    speed_nodes = np.interp(s_nodes, np.asarray(first.s_m), np.asarray(first.speed_mps))
    speed_nodes[0] = b["x0"][2]
    ipopt = {
        "max_iter": options["max_iter"],
        "tol": options["tol"],
        "acceptable_tol": 1e-6,
        "acceptable_iter": 10,
        "max_cpu_time": float(max_cpu_time_s),
        "print_level": 5 if verbose else 0,
        "sb": "yes",
        "mu_strategy": "adaptive",
        "linear_solver": "mumps",
        "nlp_scaling_method": "none",
    }
    ipopt.update(extra_ipopt)
    max_rate = float(p64.steering.max_rate_radps) if model == "axle" else 1.0
    deploy = model == "axle" and has_mguk(p64)
    reg = _regulariser(model, max_rate, deploy)
    if deploy:  # the MGU-K's energy per lap [MJ]: the last constraint
        lbg = np.append(lbg, -np.inf)
        ubg = np.append(ubg, float(p64.powertrain.mguk_energy_per_lap_j) * 1e-6)

    total_time, total_iter, lam, lam_x = 0.0, 0, None, None
    # Each gear schedule after the first starts from the last solution and its multipliers,
    # which are close: IPOPT's warm start, with the barrier started small.
    warm = {
        "warm_start_init_point": "yes",
        "warm_start_bound_push": 1e-6,
        "warm_start_slack_bound_push": 1e-6,
        "warm_start_mult_bound_push": 1e-6,
        "mu_init": 1e-4,
    }
    # A lap solved on the coarser mesh is a close guess: the barrier starts small so that it
    # is not pushed away from the bounds it touches (there are no multipliers to carry over).
    from_coarse = {**ipopt, **FROM_COARSE_IPOPT, **extra_ipopt}
    schedule, best, stalled = None, None, False
    status, consistent, grazed = "not_started", model != "axle", False
    rounds = max(options["gear_iterations"], 1) if model == "axle" else 1
    # Hessian evaluations count IPOPT iterations for the progress bar.
    with progress.bar(desc=f"optimal lap {track.name}, IPOPT", unit="it") as pbar:
        # A shift lies between collocation points (Radau: 1/3 and 1 of an interval), so its
        # point can move by an interval either way from round to round: two intervals apart
        # (Sakhir, 10 m: a shift cycling 16.7 m between two schedules, the lap by 3 ms).
        tolerance = max(SHIFT_TOLERANCE_M, 2.0 * h)
        used, traces = [], []  # the schedules solved with; the laps they gave
        for k in range(rounds + 1):
            new_schedule = (
                gear_schedule(s_nodes, t_nodes, speed_nodes, gear0, p64)
                if model == "axle"
                else (np.zeros((n_int, NUM_STAGES), np.int32), np.zeros(n_int))
            )
            if schedule is not None and same_shifts(
                new_schedule[0], schedule[0], s_stage, tolerance
            ):
                consistent = True  # the solution implies the schedule it was solved with
                break
            if k == rounds:
                # The rounds are spent. A lap that grazes a shift speed can move the shift by
                # more than the tolerance, or make it in one round and not the next, for a
                # change of its speed the mesh does not resolve (the 2022 car at Suzuka and
                # Sakhir: a short burst into 8th; the upshift to 8th near top speed, moving
                # 40 m; a downshift at an apex at its shift speed, 60 m). Within 1 % of the
                # lap's speeds (SHIFT_SPEED_TOLERANCE), the schedule is still its own.
                if schedule is not None and model == "axle":
                    grazed = within_shift_speeds(
                        schedule[0], s_nodes, t_nodes, speed_nodes, gear0, p64, s_stage, tolerance
                    )
                    consistent = grazed
                break
            if len(traces) >= 2 and same_shifts(new_schedule[0], used[-2][0], s_stage, tolerance):
                # The iteration cycles between two schedules, each lap implying the other's
                # (a shift a little beyond the tolerance either way): solve with the schedule
                # of the mean of the two laps, between them.
                (t_a, v_a), (t_b, v_b) = traces[-2], traces[-1]
                new_schedule = gear_schedule(
                    s_nodes, 0.5 * (t_a + t_b), 0.5 * (v_a + v_b), gear0, p64
                )
            schedule = new_schedule
            used.append(schedule)
            prob = Problem(
                model,
                layout,
                b["y_scale"],
                b["u_scale"],
                p64,
                td,
                s_nodes,
                h,
                schedule,
                reg,
                options["grip_margin"],
                energy_limit=deploy,
                max_slip_ratio=slip_max,
            )
            pbar.set_postfix_str(f"gear schedule {k + 1}/{rounds}")
            z_s, lam_next, stats, elapsed, lam_x_next = solve_nlp(
                prob,
                z / scale,
                lo / scale,
                hi / scale,
                lbg,
                ubg,
                (from_coarse if coarse is not None and k == 0 else ipopt)
                if lam_x is None
                else {**ipopt, **warm, **extra_ipopt},
                lam,
                on_iteration=lambda: pbar.update(1),
                lam_x0=lam_x,
                stall_iterations=STALL_ITERATIONS if model == "axle" and not stalled else None,
            )
            total_time += elapsed
            total_iter += int(stats.get("iter_count", 0))
            status = str(stats.get("return_status", "unknown"))
            if status == "User_Requested_Stop":  # by the stall test of solve_nlp
                status = f"Stalled ({STALL_ITERATIONS} iterations without progress)"
                stalled = True  # once: the next schedules' solves run to the end
            converged = bool(stats.get("success", False)) and status in (
                "Solve_Succeeded",
                "Solved_To_Acceptable_Level",
            )
            # warm-start the next schedule from a solution, cold after a failed solve
            lam, lam_x = (lam_next, lam_x_next) if converged else (None, None)
            if not converged:
                # A schedule made from a slower lap can hold a gear into the rev limiter, whose
                # kink stalls IPOPT near the solution. The iterate is still a good guess of the
                # speeds: try again with the schedule it implies (while rounds are left).
                finite = np.all(np.isfinite(z_s))
                if best is None or not best[3]:
                    best = (z_s * scale, prob, schedule, False, status)
                else:  # keep the last solved schedule's lap; say why it stopped there
                    best = best[:4] + (f"{best[4]} (the next gear schedule: {status})",)
                    break
                if model != "axle" or not finite:
                    break
                z = z_s * scale
            else:
                z = z_s * scale
                best = (z, prob, schedule, True, status)
                if model != "axle":
                    break
            dt = prob.interval_times(z_s)
            t_nodes = np.concatenate([[0.0], np.cumsum(dt)])
            u, ys = layout.stage_states(z)
            speed_nodes = np.concatenate([[b["x0"][2]], ys[:, -1, 2]])
            traces.append((t_nodes, speed_nodes))
    z, prob, schedule, converged, status = best
    return _result(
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
        total_iter,
        total_time,
        dict(
            options,
            gear_schedule_consistent=bool(consistent and converged),
            gear_shift_speed_grazed=bool(grazed and converged),
            # the lap of each gear schedule's solve, converged or not [s]
            gear_round_laps_s=[round(float(t[-1]), 6) for t, _ in traces],
        ),
    )


def _regulariser(model, max_rate, deploy=False):
    """Small penalties per metre that make the controls unique where the time does not care:
    steer rate (smooth steering) and throttle with brake at once (axle model), and a far
    smaller one on the MGU-K's deployment; none for the point mass. They are kept out of the
    reported lap time. Returns jitted (value, grad, hessian), vmapped over intervals."""
    if model == "axle":
        fn = lambda u: (
            REG_WEIGHT * ((u[0] / max_rate) ** 2 + (u[1] / 10.0) ** 2 + (u[2] / 10.0) ** 2)
            + (DEPLOY_REG_WEIGHT * u[3] ** 2 if deploy else 0.0)
        )
    else:
        fn = lambda u: 0.0 * u[0]
    return tuple(jax.jit(jax.vmap(k)) for k in (fn, jax.grad(fn), jax.hessian(fn)))


def _result(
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
):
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
