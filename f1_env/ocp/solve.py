"""Setting up and solving the minimum-time lap: :func:`min_time_lap`, its options, the
NLP of one mesh (:func:`_solve`; the bounds and the warm start in :mod:`.guess`, the gear
rounds and the verdict on them in :mod:`.rounds`), and the result."""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.ocp.cache import cache_dir, cache_key, cache_load, cache_store
from f1_env.ocp.guess import (
    CENTRE_MARGIN,  # noqa: F401 - part of this module's interface
    MESH_CURVATURE_WINDOW_M,
    bounds_and_guess,
    guess_from,
    mesh_curvature,
    pack,
    stage_interp,
)
from f1_env.ocp.inputs import (
    DEFAULT_MAX_SLIP_RATIO,
    EDGE_MARGIN_MIN_M,  # noqa: F401
    TRACK_LIMITS_MARGIN_M,  # noqa: F401
    WHOLE_CAR_MARGIN_M,
    check_inputs,
)
from f1_env.ocp.model import (
    DEFAULT_DS_M,
    DEPLOY_REG_WEIGHT,
    GRIP_MARGIN,
    NUM_STAGES,
    RADAU_C,
    REG_WEIGHT,
    has_mguk,
)
from f1_env.ocp.nlp import Layout
from f1_env.ocp.result import OptimalLap, optimal_lap
from f1_env.ocp.rounds import (  # noqa: F401
    QSS_LAP_TOLERANCE,
    STALL_ITERATIONS,
    Setup,
    gear_rounds,
    settle,
)
from f1_env.physics import dynamics
from f1_env.physics.params import VehicleParams
from f1_env.reference import qss
from f1_env.track import conditions
from f1_env.track.data import TrackData
from f1_env.track.geometry import Track

CONTINUATION_INTERVALS = 400  # meshes finer than this start from one twice as coarse
COARSE_GEAR_ITERATIONS = 2  # gear schedules on a coarse mesh (a start for the finer one)
# min_time_lap's starts after the first: every variable of the guess moved by this share of
# itself (normal, a fixed seed per start), far below the mesh's resolution (a millimetre of
# a 10 m offset, 0.03 km/h of 300 km/h) and enough to take IPOPT down another path.
START_JITTER = 1e-4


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
    options = _options(
        track,
        params,
        model=model,
        ds_m=ds_m,
        edge_margin_m=edge_margin_m,
        grip_margin=grip_margin,
        start_speed_mps=start_speed_mps,
        max_iter=max_iter,
        gear_iterations=gear_iterations,
        tol=tol,
        continuation=continuation,
        max_slip_ratio=max_slip_ratio,
        starts=starts,
    )
    folder = None if cache is False else (cache_dir() if cache is True else Path(cache))
    key = cache_key(track, params, options)
    if folder is not None:
        hit = cache_load(folder, key)
        if hit is not None and not _slower_than_reference(hit, options):
            return hit  # (a lap cached as converged before the verdict on it is solved again)
    n_int = int(math.ceil(float(track.length_m) / float(options["ds_m"]) - 1e-9))
    coarse = None
    if continuation and model == "axle" and n_int > CONTINUATION_INTERVALS:
        coarse = _coarse_lap(track, params, options, max_cpu_time_s, cache, verbose, ipopt_options)
    with jax.enable_x64(True):
        solve = functools.partial(
            _solve, track, params, options, max_cpu_time_s, verbose, ipopt_options or {}, coarse
        )
        result = solve()
        if starts > 1:
            result = _best_of_starts(result, [solve(jitter_seed=k) for k in range(1, starts)])
        if coarse is not None:
            result = dataclasses.replace(
                result,
                iterations=result.iterations + coarse.iterations,
                solve_time_s=result.solve_time_s + coarse.solve_time_s,
            )
    if folder is not None:
        cache_store(folder, key, result)
    return result


def _coarse_lap(track, params, options, max_cpu_time_s, cache, verbose, ipopt_options):
    """The lap of the mesh twice as coarse, solved the same way (with at most
    ``COARSE_GEAR_ITERATIONS`` gear schedules and the slip bound as given), or ``None`` when
    it did not converge: the start of the finer mesh's solve."""
    max_slip_ratio = options.get("max_slip_ratio")
    coarse = min_time_lap(
        track,
        params,
        model=options["model"],
        ds_m=2.0 * options["ds_m"],
        edge_margin_m=options["edge_margin_m"],
        grip_margin=options["grip_margin"],
        start_speed_mps=options["start_speed_mps"],
        max_iter=options["max_iter"],
        gear_iterations=min(options["gear_iterations"], COARSE_GEAR_ITERATIONS),
        tol=options["tol"],
        max_cpu_time_s=max_cpu_time_s,
        cache=cache,
        verbose=verbose,
        ipopt_options=ipopt_options,
        max_slip_ratio=math.inf if max_slip_ratio is None else max_slip_ratio,
    )
    return coarse if coarse.converged else None  # else from the QSS reference after all


def _options(
    track,
    params,
    *,
    model,
    ds_m,
    edge_margin_m,
    grip_margin,
    start_speed_mps,
    max_iter,
    gear_iterations,
    tol,
    continuation,
    max_slip_ratio,
    starts,
) -> dict:
    """:func:`min_time_lap`'s arguments checked, defaults resolved, as the options recorded
    with the lap (and its cache key)."""
    if ds_m is None:
        ds_m = DEFAULT_DS_M.get(model, DEFAULT_DS_M["axle"])  # an unknown model fails below
        if model == "axle" and getattr(track, "surveyed", False):
            # A surveyed centreline's curvature is averaged over MESH_CURVATURE_WINDOW_M: a
            # finer mesh resolves little more of the track (the 2022 car at Spielberg and
            # Budapest: 10 m laps 0.02 % and 0.11 % off the 5 m mesh's).
            ds_m = max(ds_m, MESH_CURVATURE_WINDOW_M)
    check_inputs(track, params, model, ds_m, edge_margin_m, start_speed_mps)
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
    return options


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
    """One mesh's lap: the NLP set up (:func:`_setup`), its gear rounds, and the verdict."""
    p64 = params.astype(jnp.float64)
    profile = qss.speed_profile(track, p64, model=options["model"], dtype=jnp.float64)
    qss_lap = float(profile.lap_time_s)
    su = _setup(track, p64, profile, options, max_cpu_time_s, verbose, extra_ipopt, coarse,
                jitter_seed)  # fmt: skip
    result = gear_rounds(su)
    chosen, converged, consistent, status = settle(result, _qss_bound(qss_lap, options))
    return optimal_lap(
        track,
        options["model"],
        su.layout,
        chosen.z,
        chosen.prob,
        su.s_nodes,
        su.gear0,
        chosen.schedule,
        converged,
        status,
        qss_lap,
        result.iterations,
        result.solve_time_s,
        dict(
            options,
            gear_schedule_consistent=consistent,
            gear_shift_speed_grazed=bool(result.grazed and converged and chosen is result.best),
            # the lap of each gear schedule's solve, converged or not [s]
            gear_round_laps_s=[round(float(t[-1]), 6) for t, _ in result.traces],
        ),
    )


def _qss_bound(qss_lap_s: float, options: dict) -> float | None:
    """The slowest lap [s] :func:`.rounds.settle` accepts as the car's optimum, or ``None``.
    The QSS reference drives the same car along the centreline from the same start: a lap of
    the OCP's own problem when the start is the default and the tyres have the QSS car's
    grip, less ``grip_margin`` (a lap scales at most as 1 / (1 - grip_margin) with it)."""
    if options["start_speed_mps"] is not None:
        return None
    return qss_lap_s / (1.0 - options["grip_margin"])


def _slower_than_reference(lap: OptimalLap, options: dict) -> bool:
    bound = _qss_bound(lap.qss_lap_time_s, options)
    return bool(
        lap.converged and bound is not None and lap.lap_time_s > bound * (1 + QSS_LAP_TOLERANCE)
    )


def _setup(track, p64, profile, options, max_cpu_time_s, verbose, extra_ipopt, coarse,
           jitter_seed) -> Setup:  # fmt: skip
    """The NLP of ``track``'s mesh for the gear rounds: bounds, scales, the warm start (the
    QSS reference's lap ``profile``, or the ``coarse`` mesh's lap), IPOPT's options."""
    model, ds_m = options["model"], options["ds_m"]
    length = float(track.length_m)
    n_int = int(math.ceil(length / ds_m - 1e-9))
    mesh_kappa = mesh_curvature(track)
    td = dataclasses.replace(
        TrackData.from_track(track, jnp.float64), curvature_1pm=jnp.asarray(mesh_kappa)
    )
    s_nodes = np.linspace(0.0, length, n_int + 1)
    h = length / n_int
    if options["start_speed_mps"] is not None:
        v0 = options["start_speed_mps"]
    else:
        v0 = float(profile.speed_mps[0]) if track.closed else float(track.start_speed_mps)
    gear0 = int(dynamics.initial_state(v0, p64, dtype=jnp.float64).gear)
    b = bounds_and_guess(
        model, track, mesh_kappa, p64, s_nodes, h, profile, v0, gear0, options["edge_margin_m"]
    )
    if coarse is not None:
        guess_from(coarse, b, s_nodes, h, p64)
    ny = b["ny"]
    nu = b["u_scale"].size
    # point mass: friction circle, engine force; axle: the friction ellipse per axle, the revs
    slip_max = options.get("max_slip_ratio")
    nc = (3 if slip_max is None else 4) if model == "axle" else 2
    layout = Layout(ny=ny, nu=nu, nc=nc, n_int=n_int)
    s_stage = s_nodes[:-1, None] + RADAU_C[None, :] * h  # (n_int, 2)

    def to_stage(arr_nodes):
        return np.stack(
            [stage_interp(arr_nodes, s_nodes, s_stage[:, j]) for j in range(NUM_STAGES)], axis=1
        )

    scale = np.concatenate(
        [
            b["y_scale"],
            np.tile(np.concatenate([b["u_scale"], np.tile(b["y_scale"], NUM_STAGES)]), n_int),
        ]
    )
    lo = pack(layout, b["x0"], np.tile(b["u_lo"], (n_int, 1)), to_stage(b["lo_nodes"]))
    hi = pack(layout, b["x0"], np.tile(b["u_hi"], (n_int, 1)), to_stage(b["hi_nodes"]))
    lo[:ny], hi[:ny] = b["x0_lo"], b["x0_hi"]
    z = pack(layout, b["x0"], b["guess_u"], to_stage(b["guess_y"]))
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
    t_nodes, speed_nodes = _first_profile(track, p64, profile, model, coarse, s_nodes)
    speed_nodes[0] = b["x0"][2]
    max_rate = float(p64.steering.max_rate_radps) if model == "axle" else 1.0
    deploy = model == "axle" and has_mguk(p64)
    reg = _regulariser(model, max_rate, deploy)
    if deploy:  # the MGU-K's energy per lap [MJ]: the last constraint
        lbg = np.append(lbg, -np.inf)
        ubg = np.append(ubg, float(p64.powertrain.mguk_energy_per_lap_j) * 1e-6)
    return Setup(
        model=model, track_name=track.name, layout=layout, b=b, td=td, p64=p64,
        s_nodes=s_nodes, s_stage=s_stage, h=h, gear0=gear0, reg=reg,
        grip_margin=options["grip_margin"], deploy=deploy, slip_max=slip_max, scale=scale,
        lo=lo, hi=hi, lbg=lbg, ubg=ubg, z=z, t_nodes=t_nodes, speed_nodes=speed_nodes,
        ipopt=_ipopt_options(options, max_cpu_time_s, verbose, extra_ipopt),
        extra_ipopt=extra_ipopt, from_coarse=coarse is not None,
        rounds=max(options["gear_iterations"], 1) if model == "axle" else 1,
    )  # fmt: skip


def _first_profile(track, p64, profile, model, coarse, s_nodes):
    """``(t_nodes, speed_nodes)`` of the lap the first gear schedule is made from."""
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
    return t_nodes, speed_nodes


def _ipopt_options(options, max_cpu_time_s, verbose, extra_ipopt) -> dict:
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
    return ipopt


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
