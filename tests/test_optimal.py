"""The minimum-time lap (f1_env.ocp): its dynamics are the environment's, it beats the QSS
reference, it is mesh-converged, its controls drive the environment's physics to the same time,
and bad input fails clearly.

The OCPs here use coarse meshes and short tracks, and one track length for most of them (the
1 100 m chicane) so that they share their compiled kernels and QSS references; the
full-resolution numbers (5 m mesh, every built-in track, mesh halving, open-loop and tracking
replays) are printed by ``benchmarks/optimal_lap.py`` and recorded in docs/optimal_lap.md. Each
solve is cached in a temporary folder for the module.
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import f1_env.ocp as optimal
from f1_env.ocp import cache as ocp_cache
from f1_env.ocp import nlp as ocp_nlp
from f1_env.ocp import solve as ocp_solve
from f1_env.ocp.result import OptimalLap
from f1_env.ocp.solve import DEFAULT_MAX_SLIP_RATIO
from f1_env.physics import dynamics
from f1_env.physics.params import VehicleParams
from f1_env.reference import qss
from f1_env.track import Track
from f1_env.track import builtin as tracks
from f1_env.track.data import TrackData

COARSE_DS_M = 10.0
LAP_DS_M = 25.0  # a whole circuit in the test suite: a coarse mesh, two gear schedules
FIRST_SECTOR_END_M = tracks.get("seed_sector").length_m / 3


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("ocp_cache")


def first_part_of_seed_sector(length_m: float) -> Track:
    """The seed sector up to ``length_m`` (its corners that end before), same start."""
    corners = [c for c in tracks.SEED_SECTOR_CORNERS if c[3] <= length_m]
    return Track.from_corners(
        corners,
        length_m,
        tracks.HALF_WIDTH_M,
        False,
        name=f"seed_sector_{length_m:.0f}m",
        start_speed_mps=tracks.SEED_SECTOR_START_SPEED_MPS,
    )


@pytest.fixture(scope="module")
def chicane():
    """Straight, the fast C1, the C2 chicane: 1 100 m (the first sector and a bit)."""
    return first_part_of_seed_sector(1100.0)


@pytest.fixture(scope="module")
def chicane_laps(chicane, cache):
    return {ds: optimal.min_time_lap(chicane, ds_m=ds, cache=cache) for ds in (10.0, 5.0)}


@pytest.fixture(scope="module")
def open_loop_run(chicane, chicane_laps):
    """The 5 m lap's controls replayed open-loop to the end of the first sector."""
    return optimal.resimulate(chicane_laps[5.0], chicane, until_s_m=FIRST_SECTOR_END_M)


@pytest.fixture(scope="module")
def tracking_run(chicane, chicane_laps):
    """The 5 m lap replayed with the tracking LQR over the whole chicane."""
    return optimal.resimulate(chicane_laps[5.0], chicane, tracking=True)


def reference_lap_s(track, model="axle"):
    """The QSS reference lap [s] of the default car on ``track``, in float64 as the OCP's own
    solve computes it (so the program compiled for the solve is the one used here)."""
    with jax.enable_x64(True):
        p64 = VehicleParams().astype(jnp.float64)
        return float(qss.speed_profile(track, p64, model=model, dtype=jnp.float64).lap_time_s)


def time_at(run, s_m):
    """When a replay's car passed ``s_m``: its samples' times interpolated in distance."""
    past = np.nonzero(run["s_m"] >= s_m)[0]
    assert past.size, "the car did not get that far"
    s, t = run["s_m"][: past[0] + 1], run["t"][: past[0] + 1]
    assert np.all(np.diff(s) > 0)  # always moving forward on the way: s is a clock
    return float(np.interp(s_m, s, t))


# ----------------------------------------------------------------------------------------------
# The same vehicle equations as the environment


def test_ocp_dynamics_are_the_environments_to_1e9():
    """The kernel IPOPT's constraints are built from (batched, jitted, float64) against
    ``dynamics.derivatives`` at random states, controls, gears and positions."""
    rng = np.random.default_rng(7)
    track = tracks.get("seed_sector")
    with jax.enable_x64(True):
        params = VehicleParams().astype(jnp.float64)
        td = TrackData.from_track(track, jnp.float64)
        n = ocp_nlp._BATCH
        y = np.stack(
            [
                rng.uniform(-5, 5, n),
                rng.uniform(-0.3, 0.3, n),
                rng.uniform(5, 95, n),
                rng.uniform(-3, 3, n),
                rng.uniform(-1, 1, n),
                np.zeros(n),
                rng.uniform(-40, 30, n),
                rng.uniform(-0.3, 0.3, n),
                rng.uniform(0, 1, n),
                rng.uniform(0, 1, n),
            ],
            axis=1,
        )
        y[:, 5] = y[:, 2] * (1 + rng.uniform(-0.2, 0.3, n)) / 0.33
        u = rng.uniform(-2, 2, (n, 3))
        s = rng.uniform(0, track.length_m, n)
        gear = rng.integers(0, 7, n).astype(np.int32)
        shift = rng.choice([0.0, 0.3, 1.0], n)
        kernel = ocp_nlp._kernels("axle")[0]
        out = np.asarray(
            kernel(
                jnp.asarray(np.concatenate([y, u], axis=1)),
                dict(
                    s=jnp.asarray(s),
                    gear=jnp.asarray(gear),
                    shift=jnp.asarray(shift),
                    margin=jnp.full(n, 1e-4),
                ),
                params,
                td,
            )
        )
        # The environment's derivatives at each point, vmapped: the same function point by point.
        ref = np.asarray(
            jax.jit(
                jax.vmap(dynamics.derivatives, in_axes=(0, 0, 0, 0, 0, 0, None, None)),
            )(
                jnp.asarray(np.concatenate([s[:, None], y[:, :7]], axis=1)),
                jnp.asarray(y[:, 7]),
                jnp.asarray(y[:, 8]),
                jnp.asarray(y[:, 9]),
                jnp.asarray(gear),
                jnp.asarray(shift),
                params,
                td,
            )
        )
        s_dot = 1.0 / out[:, 10]
        dy_dt = out[:, :10] * s_dot[:, None]
        want = np.concatenate([ref[:, 1:], u], axis=1)
        worst = max(
            float(np.max(np.abs(s_dot - ref[:, 0]) / np.abs(ref[:, 0]))),
            float(np.max(np.abs(dy_dt - want) / (np.abs(want) + 1e-3))),
        )
        assert ref.dtype == np.float64
        assert out.dtype == np.float64
    assert worst < 1e-9, worst


def test_spatial_derivatives_divide_by_progress_rate():
    with jax.enable_x64(True):
        params = VehicleParams().astype(jnp.float64)
        td = TrackData.from_track(tracks.get("short_circuit"), jnp.float64)
        y = jnp.asarray([1.0, 0.05, 50.0, 0.5, 0.2, 160.0, 2.0, 0.03, 0.6, 0.0])
        u = jnp.asarray([0.1, -1.0, 0.5])
        dt, s_dot = optimal.time_derivatives(y, u, 1140.0, 3, 0.0, params, td)
        ds, s_dot2 = optimal.spatial_derivatives(y, u, 1140.0, 3, 0.0, params, td)
        kappa = float(
            np.interp(1140.0, td.ds_m * np.arange(td.curvature_1pm.size), td.curvature_1pm)
        )
        expect = (50.0 * math.cos(0.05) - 0.5 * math.sin(0.05)) / (1.0 - 1.0 * kappa)
        assert float(s_dot) == pytest.approx(expect, rel=1e-12)
        np.testing.assert_allclose(np.asarray(ds) * float(s_dot), np.asarray(dt), rtol=1e-12)
        assert float(s_dot2) == float(s_dot)


# ----------------------------------------------------------------------------------------------
# Solutions


def check_beats_the_qss_reference(track, lap):
    assert lap.converged, (track.name, lap.status)
    ref = reference_lap_s(track)
    assert lap.lap_time_s <= ref, (track.name, lap.lap_time_s, ref)
    assert lap.lap_time_s > 0.8 * ref  # the same car (the width is worth up to ~15 %)
    # The car stays on the track (centre at least the margin inside both edges).
    assert np.all(np.abs(lap.n_m) <= tracks.HALF_WIDTH_M - 1.0 + 1e-6)
    assert math.isclose(sum(lap.sector_times_s()), lap.lap_time_s, rel_tol=1e-9)
    # The rear wheel's slip ratio keeps within the default bound at every node.
    assert lap.options["max_slip_ratio"] == DEFAULT_MAX_SLIP_RATIO
    r_w = float(VehicleParams().powertrain.wheel_radius_m)
    slip = (lap.omega_rear_radps * r_w - lap.vx_mps) / lap.vx_mps
    assert np.max(np.abs(slip)) <= DEFAULT_MAX_SLIP_RATIO + 1e-6, (track.name, np.max(slip))


@pytest.mark.slow
def test_ocp_beats_the_qss_reference_on_a_circuit_and_an_open_track(chicane, chicane_laps, cache):
    """A flying lap of the shortest built-in circuit (a whole lap, its start speed the QSS
    reference's at the line) and the open chicane from the environment's start. Every built-in
    track on its default mesh: ``benchmarks/optimal_lap.py`` (docs/optimal_lap.md)."""
    circuit = tracks.get("short_circuit")
    lap = optimal.min_time_lap(circuit, ds_m=LAP_DS_M, gear_iterations=2, max_iter=150, cache=cache)
    check_beats_the_qss_reference(circuit, lap)
    check_beats_the_qss_reference(chicane, chicane_laps[COARSE_DS_M])


@pytest.mark.slow
def test_the_track_limits_margin_lets_the_centre_past_the_edges(chicane, chicane_laps, cache):
    """A negative margin widens the road the lap may use: the lap goes past the surveyed
    edge by up to the margin, never further, and is faster for it."""
    from f1_env.ocp.solve import TRACK_LIMITS_MARGIN_M

    lap = optimal.min_time_lap(
        chicane, ds_m=COARSE_DS_M, edge_margin_m=TRACK_LIMITS_MARGIN_M, cache=cache
    )
    assert lap.converged, lap.status
    widest = float(np.max(np.abs(lap.n_m)))
    assert tracks.HALF_WIDTH_M < widest <= tracks.HALF_WIDTH_M - TRACK_LIMITS_MARGIN_M + 1e-6
    assert lap.lap_time_s < chicane_laps[COARSE_DS_M].lap_time_s


@pytest.mark.slow
def test_more_starts_return_the_fastest_the_first_being_one_start(chicane, chicane_laps, cache):
    one = chicane_laps[COARSE_DS_M]
    lap = optimal.min_time_lap(chicane, ds_m=COARSE_DS_M, starts=2, cache=cache)
    assert lap.converged and lap.options["gear_schedule_consistent"], lap.status
    laps = lap.options["start_laps_s"]
    assert len(laps) == 2 and laps[0] == pytest.approx(one.lap_time_s, abs=1e-6)
    assert lap.lap_time_s == pytest.approx(min(t for t in laps if t is not None), abs=1e-6)
    assert lap.lap_time_s <= one.lap_time_s + 1e-6
    assert "starts" not in one.options and lap.options["starts"] == 2  # its own cache key


_ARRAYS = (
    "s_m time_s n_m heading_error_rad speed_mps vx_mps vy_mps yaw_rate_radps omega_rear_radps "
    "steer_rad steer_rate_radps throttle brake gear"
).split()
_FAKE_LAP = OptimalLap(
    track_name="fake",
    model="axle",
    converged=True,
    status="Solve_Succeeded",
    lap_time_s=60.0,
    qss_lap_time_s=61.0,
    iterations=0,
    solve_time_s=0.0,
    num_intervals=1,
    options={},
    **{name: np.zeros(2) for name in _ARRAYS},
)


def test_best_of_starts_keeps_the_fastest_converged_consistent_lap():
    def fake(t, converged=True, consistent=True):
        return dataclasses.replace(
            _FAKE_LAP,
            lap_time_s=t if converged else None,
            converged=converged,
            iterations=10,
            solve_time_s=1.0,
            options=dict(gear_schedule_consistent=consistent),
        )

    best = ocp_solve._best_of_starts(
        fake(60.0), [fake(59.0, consistent=False), fake(58.0, converged=False), fake(59.5)]
    )
    assert best.lap_time_s == 59.5
    assert best.options["start_laps_s"] == [60.0, None, None, 59.5]
    assert best.iterations == 40 and best.solve_time_s == 4.0  # all the starts' work
    # No start that counts: the first start's lap, as one start would give.
    none = ocp_solve._best_of_starts(fake(60.0, converged=False), [fake(59.0, consistent=False)])
    assert not none.converged and none.options["start_laps_s"] == [None, None]


@pytest.mark.slow
def test_point_mass_variant_beats_its_qss_and_the_axle_model(chicane, chicane_laps, cache):
    pm = optimal.min_time_lap(chicane, model="point_mass", ds_m=COARSE_DS_M, cache=cache)
    assert pm.converged, pm.status
    assert "max_slip_ratio" not in pm.options  # no wheels, no bound
    assert pm.lap_time_s <= reference_lap_s(chicane, model="point_mass")
    assert pm.lap_time_s < chicane_laps[COARSE_DS_M].lap_time_s  # no axle balance, no shifts


@pytest.mark.slow
def test_halving_the_mesh_changes_the_lap_time_by_under_0_1_percent(chicane_laps):
    coarse, fine = chicane_laps[10.0], chicane_laps[5.0]
    assert coarse.converged and fine.converged
    change = abs(coarse.lap_time_s - fine.lap_time_s) / fine.lap_time_s
    assert change < 1e-3, (coarse.lap_time_s, fine.lap_time_s)


@pytest.mark.slow
def test_open_loop_resimulation_reproduces_the_ocp_through_the_first_corner(
    chicane_laps, open_loop_run
):
    """The OCP's steer, throttle and brake, replayed open-loop through the environment's
    physics (200 Hz, its own gearbox), from the start through C1 (the first 500 m, 6.3 s).

    Past C1's exit the open-loop car drifts off the line (at the limit it is laterally
    unstable: the environment at 1 kHz drifts from the environment at 200 Hz as much), so the
    open-loop replay is compared where it still holds the line."""
    lap, run, end = chicane_laps[5.0], open_loop_run, 500.0
    t_ocp = float(lap.time_at(end))
    t_env = time_at(run, end)
    assert abs(t_env - t_ocp) / t_ocp < 5e-3, (t_env, t_ocp)
    on_the_way = run["s_m"] <= end
    assert np.max(np.abs(run["line_error_m"][on_the_way])) < 0.25
    assert not np.any(run["steer_correction_rad"])


@pytest.mark.slow
def test_tracking_resimulation_reproduces_the_ocp_over_the_first_sector(
    chicane_laps, tracking_run, open_loop_run
):
    """With the tracking LQR's small corrections on top of the OCP's controls, the environment's
    physics drives the OCP's lap over the seed sector's first sector (its first third, 1 033 m,
    through the C2 chicane, where the open-loop car is long gone) within 0.5 % of the OCP's
    time, on its line, and on to the end of the track."""
    lap, run, end = chicane_laps[5.0], tracking_run, FIRST_SECTOR_END_M
    t_env, t_ocp = time_at(run, end), float(lap.time_at(end))
    print(f"\nfirst sector: env {t_env:.3f} s, OCP {t_ocp:.3f} s")
    assert abs(t_env - t_ocp) / t_ocp < 5e-3, (t_env, t_ocp)
    on_the_way = run["s_m"] <= end
    assert np.max(np.abs(run["line_error_m"][on_the_way])) < 0.5
    # Corrections, not a different plan: RMS steer correction under 1 degree.
    assert np.sqrt(np.mean(run["steer_correction_rad"][on_the_way] ** 2)) < math.radians(1.0)
    open_loop = open_loop_run
    assert np.max(np.abs(open_loop["line_error_m"][open_loop["s_m"] <= end])) > 1.0
    # And to the end of the track.
    assert run["time_s"] is not None, "the car did not reach the end of the track"
    assert abs(run["time_s"] - lap.lap_time_s) / lap.lap_time_s < 5e-3


@pytest.mark.slow
def test_the_cache_returns_the_stored_result_and_keys_on_parameters(chicane, chicane_laps, cache):
    t0 = time.perf_counter()
    again = optimal.min_time_lap(chicane, ds_m=5.0, cache=cache)
    assert time.perf_counter() - t0 < 5.0
    assert again.lap_time_s == chicane_laps[5.0].lap_time_s
    np.testing.assert_array_equal(again.n_m, chicane_laps[5.0].n_m)
    heavier = VehicleParams().replace(**{"chassis.mass_kg": 840.0})
    keys = {ocp_cache.cache_key(chicane, p, {"ds_m": 5.0}) for p in (VehicleParams(), heavier)}
    assert len(keys) == 2


# ----------------------------------------------------------------------------------------------
# Bad input


def test_parameters_outside_physical_ranges_are_rejected():
    with pytest.raises(ValueError, match="mu"):
        VehicleParams().replace(**{"tyre.mu": -1.0})
    # A parameter tree rebuilt by JAX skips the constructor's checks; min_time_lap re-runs them.
    leaves, tree = jax.tree_util.tree_flatten(VehicleParams())
    negative_mass = jax.tree_util.tree_unflatten(tree, [-830.0] + leaves[1:])
    with pytest.raises(ValueError, match="mass_kg"):
        optimal.min_time_lap(tracks.get("seed_sector"), negative_mass, cache=False)
    with pytest.raises(TypeError, match="VehicleParams"):
        optimal.min_time_lap(tracks.get("seed_sector"), {"mu": 1.7}, cache=False)
    for kwargs, match in (
        (dict(model="kart"), "model"),
        (dict(ds_m=0.0), "ds_m"),
        (dict(edge_margin_m=-1.5), "edge_margin_m"),
        (dict(edge_margin_m=float("nan")), "edge_margin_m"),
        (dict(start_speed_mps=500.0), "start_speed_mps"),
        (dict(max_slip_ratio=0.0), "max_slip_ratio"),
        (dict(max_slip_ratio=float("nan")), "max_slip_ratio"),
        (dict(max_slip_ratio=True), "max_slip_ratio"),
        (dict(max_slip_ratio=-math.inf), "max_slip_ratio"),
        (dict(max_slip_ratio="0.2"), "max_slip_ratio"),
        (dict(max_slip_ratio=0.2, model="point_mass"), "no wheels"),
        (dict(starts=0), "starts"),
        (dict(starts=2.0), "starts"),
        (dict(starts=True), "starts"),
    ):
        with pytest.raises(ValueError, match=match):
            optimal.min_time_lap(tracks.get("seed_sector"), cache=False, **kwargs)


def test_the_slip_bound_defaults_per_model_and_turns_off_with_inf():
    assert ocp_solve._slip_bound(None, "axle") == DEFAULT_MAX_SLIP_RATIO == 0.2
    assert ocp_solve._slip_bound(None, "point_mass") is None
    assert ocp_solve._slip_bound(math.inf, "axle") is None
    assert ocp_solve._slip_bound(math.inf, "point_mass") is None
    assert ocp_solve._slip_bound(0.3, "axle") == 0.3


def test_the_slip_bound_is_the_rear_wheels_slip_ratio_against_the_bound():
    """The path constraint of ``max_slip_ratio``: ``(slip / bound)^2 - 1`` with the slip ratio
    of eq. (2), ``(omega r - vx) / vx``; a wheel 30 % faster than the road against a bound of
    0.2 gives 1.25, one turning with it -1."""
    params = VehicleParams()
    td = TrackData.from_track(tracks.get("seed_sector"), jnp.float32)
    r = params.powertrain.wheel_radius_m
    y = jnp.zeros(10).at[2].set(60.0).at[5].set(1.3 * 60.0 / r)
    u = jnp.zeros(3)
    args = (y, u, 100.0, 3, 0.0, 1e-4, params, td)
    plain = ocp_nlp._point_outputs("axle", *args)
    spinning = ocp_nlp._point_outputs("axle", *args, slip_max=0.2)
    assert spinning.shape[0] == plain.shape[0] + 1
    np.testing.assert_array_equal(spinning[:-1], plain)
    assert float(spinning[-1]) == pytest.approx(0.3**2 / 0.2**2 - 1.0, rel=1e-3)
    rolling = ocp_nlp._point_outputs("axle", y.at[5].set(60.0 / r), *args[1:], slip_max=0.2)
    assert float(rolling[-1]) == pytest.approx(-1.0, abs=1e-6)


def test_a_track_narrower_than_the_car_is_rejected():
    narrow = Track.from_corners(
        tracks.SEED_SECTOR_CORNERS[:1], 800.0, 0.9, False, name="narrow", start_speed_mps=60.0
    )
    with pytest.raises(ValueError, match="too narrow"):
        optimal.min_time_lap(narrow, cache=False)


@pytest.mark.slow
def test_a_start_too_fast_for_the_first_corner_is_flagged_not_timed(chicane):
    """95 m/s with 60 m to a 20 m hairpin: no braking can make it. (The track has the chicane's
    length and start speed, so its solve runs the chicane's compiled programs.)"""
    hairpin = Track.from_corners(
        ((60.0, 70.0, 130.0, 140.0, 20.0),),
        chicane.length_m,
        tracks.HALF_WIDTH_M,
        False,
        name="hairpin",
        start_speed_mps=chicane.start_speed_mps,
    )
    lap = optimal.min_time_lap(
        hairpin, ds_m=20.0, start_speed_mps=95.0, cache=False, max_iter=30, gear_iterations=1
    )
    assert not lap.converged and lap.lap_time_s is None
    assert lap.status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@pytest.mark.slow
def test_ipopt_out_of_iterations_gives_no_lap_time(chicane):
    # One gear schedule: each round that runs out of iterations would try the next schedule.
    lap = optimal.min_time_lap(
        chicane, ds_m=COARSE_DS_M, cache=False, max_iter=3, gear_iterations=1
    )
    assert not lap.converged and lap.lap_time_s is None
    assert lap.status == "Maximum_Iterations_Exceeded"
    with pytest.raises(dataclasses.FrozenInstanceError):
        lap.lap_time_s = 1.0
    with pytest.raises(ValueError, match="did not converge"):
        optimal.resimulate(lap, chicane)


@pytest.mark.slow
def test_resimulate_rejects_what_it_cannot_replay(chicane, chicane_laps, cache):
    with pytest.raises(TypeError, match="tracking"):
        optimal.resimulate(chicane_laps[5.0], chicane, tracking="lqr")
    pm = optimal.min_time_lap(chicane, model="point_mass", ds_m=COARSE_DS_M, cache=cache)
    with pytest.raises(ValueError, match="axle"):
        optimal.resimulate(pm, chicane)


def test_the_ocps_curvature_keeps_the_heading_and_drops_what_the_mesh_cannot_resolve():
    from f1_env.ocp.solve import mesh_curvature

    sakhir = tracks.get("sakhir")
    k = np.asarray(sakhir.curvature_1pm)
    km = mesh_curvature(sakhir)
    # A moving average on the circuit: the same total heading change (one clockwise turn) ...
    assert np.sum(km[:-1]) == pytest.approx(np.sum(k[:-1]), rel=1e-12)
    assert np.sum(km[:-1]) * sakhir.ds_m == pytest.approx(-2 * math.pi, rel=1e-3)
    # ... and the survey's kink (a 7 m radius over 15 m) spread over the 10 m window.
    assert 1 / np.max(np.abs(k)) < 7.5 and 1 / np.max(np.abs(km)) > 9.0
    # Exact geometry (a corner table) is left as it is.
    gp = tracks.get("gp_circuit")
    assert not gp.surveyed and sakhir.surveyed
    assert np.array_equal(mesh_curvature(gp), np.asarray(gp.curvature_1pm))
