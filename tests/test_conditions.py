"""The second car and what a circuit brings: air density, DRS zones, the MGU-K, and the 2022
qualifying preset (docs/quali_car.md, docs/tracks.md#conditions, docs/physics.md#drs).

Each physical check is against a closed-form number: the ISA atmosphere's density, drag and
load with the flap open, the MGU-K's power at the wheels, the power-limited top speed. The
optimal lap's checks (the energy limit, DRS zones and thin air) solve a coarse mesh of a short
track. A real circuit's laps with its 2022 conditions (the optimal lap against the pole, the
QSS driver) are ``benchmarks/real_circuits.py``'s validation (docs/real_circuits.md).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

import f1_env.ocp as optimal
from f1_env import VehicleParams
from f1_env.envs import core
from f1_env.physics import dynamics, presets
from f1_env.physics import powertrain as ptm
from f1_env.reference import qss
from f1_env.track import Track, conditions
from f1_env.track import builtin as tracks
from f1_env.track.calendar import CONDITIONS_2022
from f1_env.track.data import TrackData

QUALI = VehicleParams.preset("f1_2022_quali")


# ----------------------------------------------------------------------------------------------
# Air density


def test_air_density_is_the_isa_atmospheres():
    # ISA tables: 1.2250 kg/m^3 at sea level and 15 C; 1.0066 at 2 000 m (2.0 C); 0.7364 at
    # 5 000 m (-17.5 C).
    assert conditions.air_density_kgpm3(0.0, 15.0) == pytest.approx(1.2250, abs=2e-4)
    assert conditions.air_density_kgpm3(2000.0, 2.0) == pytest.approx(1.0066, abs=5e-4)
    assert conditions.air_density_kgpm3(5000.0, -17.5) == pytest.approx(0.7364, abs=5e-4)
    # Hotter air is thinner, as 1 / T at one pressure.
    ratio = conditions.air_density_kgpm3(0.0, 35.0) / conditions.air_density_kgpm3(0.0, 15.0)
    assert ratio == pytest.approx(288.15 / 308.15, rel=1e-12)
    with pytest.raises(ValueError, match="altitude_m"):
        conditions.air_density_kgpm3(9000.0, 15.0)
    with pytest.raises(ValueError, match="temperature_c"):
        conditions.air_density_kgpm3(0.0, float("nan"))


def test_a_tracks_air_density_is_the_one_the_physics_uses():
    track = tracks.get("short_circuit")
    thin = track.with_conditions(air_density_kgpm3=0.9)
    assert track.air_density_kgpm3 is None and thin.air_density_kgpm3 == 0.9
    car_in_thin_air = VehicleParams().replace(**{"aero.air_density_kgpm3": 0.9})
    # The QSS reference and the environment see the track's air, not the car's.
    assert float(qss.speed_profile(thin).lap_time_s) == float(
        qss.speed_profile(track, car_in_thin_air).lap_time_s
    )
    # Thinner air: less drag on the straights, less downforce in the corners.
    sea, high = qss.speed_profile(track), qss.speed_profile(thin)
    assert float(jnp.max(high.limit_mps)) > float(jnp.max(sea.limit_mps))
    assert float(jnp.min(high.limit_mps)) < float(jnp.min(sea.limit_mps))
    assert float(core.make_params(thin).vehicle.aero.air_density_kgpm3) == 0.9
    with pytest.raises(ValueError, match="air_density_kgpm3"):
        track.with_conditions(air_density_kgpm3=2.5)
    with pytest.raises(TypeError, match="air_density_kgpm3"):
        track.with_conditions(air_density_kgpm3="thin")


# ----------------------------------------------------------------------------------------------
# DRS


def test_drs_zones_on_straights_are_the_longest_straights_of_the_corner_table():
    # gp_circuit's longest straight is the main straight across the line: from T11's exit to
    # T1's entry; the next is the back straight from T4's exit to T5 (the kinks T5-T6 are
    # tighter than the straight-radius rule) ... from its corner table.
    track = tracks.get("gp_circuit")
    corners = tracks.GP_CIRCUIT_CORNERS
    zones = conditions.drs_zones_on_straights(track, 1)
    assert len(zones) == 1
    start, end = zones[0]
    # The straight begins where the curvature of T11's exit clothoid falls below the
    # straight-radius rule, 1 / R_min (it falls linearly from 1 / R to 0 over the clothoid),
    # and ends where T1's entry clothoid passes it; the zone opens DRS_ACTIVATION_M in.
    r_min = conditions.STRAIGHT_MIN_RADIUS_M
    _, _, apex_end, s_exit, r11 = corners[-1]
    straight_from = s_exit - (s_exit - apex_end) * r11 / r_min
    assert start == pytest.approx(straight_from + conditions.DRS_ACTIVATION_M, abs=1.5)
    s_enter, s_apex, _, _, r1 = corners[0]
    assert end == pytest.approx(s_enter + (s_apex - s_enter) * r1 / r_min, abs=1.5)
    assert len(conditions.drs_zones_on_straights(track, 2)) == 2
    assert conditions.drs_zones_on_straights(track, 0) == ()


def test_the_open_flap_cuts_drag_and_rear_downforce_as_specified():
    ae = QUALI.aero
    v = 80.0
    q = 0.5 * ae.air_density_kgpm3 * v * v
    shut = dynamics.drag_n(v, QUALI)
    open_ = dynamics.drag_n(v, QUALI, 1.0)
    assert float(shut) == pytest.approx(q * ae.drag_area_m2, rel=1e-6)
    assert float(open_) == pytest.approx(q * ae.drag_area_m2 * (1 - ae.drs_drag_reduction), 1e-6)
    front0, rear0 = dynamics.axle_loads_n(v, 0.0, QUALI)
    front1, rear1 = dynamics.axle_loads_n(v, 0.0, QUALI, 1.0)
    assert float(front1) == pytest.approx(float(front0), rel=1e-6)  # the rear wing only
    lost = q * ae.downforce_area_m2 * ae.drs_downforce_loss
    assert float(rear0 - rear1) == pytest.approx(lost, rel=1e-5)


def test_the_flap_opens_in_a_zone_and_shuts_under_braking():
    track = tracks.get("gp_circuit").with_conditions(drs_zones=[(100.0, 600.0)])
    td = TrackData.from_track(track)
    assert float(dynamics.drs_open(td, 300.0, 0.0)) == 1.0
    assert float(dynamics.drs_open(td, 300.0, 1.0)) == 0.0
    # The rules shut it when the driver brakes: shut from 5 % pedal, a smoothstep below.
    assert float(dynamics.drs_open(td, 300.0, 0.05)) == 0.0
    assert float(dynamics.drs_open(td, 300.0, 0.3)) == 0.0
    assert float(dynamics.drs_open(td, 300.0, 0.025)) == pytest.approx(0.5, abs=1e-6)
    assert float(dynamics.drs_open(td, 300.0, 0.01)) == pytest.approx(1 - 0.2**2 * 2.6, abs=1e-6)
    assert float(dynamics.drs_open(td, 700.0, 0.0)) == 0.0
    # The ramps at the ends: half open 10 m in.
    assert float(dynamics.drs_open(td, 110.0, 0.0)) == pytest.approx(0.5, abs=1e-6)
    assert dynamics.drs_open(TrackData.from_track(tracks.get("gp_circuit")), 300.0, 0.0) is None
    # A zone across the line of a circuit.
    wrap = tracks.get("gp_circuit").with_conditions(drs_zones=[(track.length_m - 100.0, 200.0)])
    grid = wrap.drs_zone_grid()
    assert grid[0] == 1.0 and grid[-1] == 1.0 and grid[300] == 0.0


def test_drs_top_speed_is_the_power_limited_one():
    # At the top speed the car runs in 8th (past 7th's upshift speed) and drag power = wheel
    # power: with the flap open in the fuel-flow-limited band (10 500 rpm and up), where the
    # ICE and the MGU-K deliver constant power, so v = (2 P / (rho CdA))^(1/3); with it shut
    # below that band, where the fuel flow (and the power) falls with the revs.
    ae, pt = QUALI.aero, QUALI.powertrain
    to_rpm = lambda v, gear: v / pt.wheel_radius_m * pt.gear_ratios[gear] * ptm.RPM_PER_RADPS

    def balance(area):  # bisection on wheel power - drag power, in 8th
        lo, hi = 50.0, 120.0
        for _ in range(80):
            v = 0.5 * (lo + hi)
            wheel = pt.efficiency * (presets.ice_power_w(to_rpm(v, -1)) + pt.mguk_power_w)
            lo, hi = (v, hi) if wheel > 0.5 * ae.air_density_kgpm3 * area * v**3 else (lo, v)
        return v

    flat = pt.efficiency * (presets.ice_power_w(11_000.0) + pt.mguk_power_w)
    for drs, area in ((None, ae.drag_area_m2), (1.0, ae.drag_area_m2 * 0.8)):
        expected = balance(area)
        kappa, flap = jnp.zeros(1), None if drs is None else jnp.ones(1)
        # The point mass has no wheel slip: the power balance, to the engine map's PCHIP
        # interpolation between its breakpoints (500 rpm apart) of the 1 / rpm torque.
        got = float(qss.cornering_limit_mps(kappa, QUALI, "point_mass", drs=flap)[0])
        assert got == pytest.approx(expected, rel=5e-4)
        assert to_rpm(got, -2) > pt.upshift_rpm and to_rpm(got, -1) < pt.rev_limit_rpm
        if drs is None:
            assert to_rpm(got, -1) < presets.FUEL_FLOW_RPM
        else:
            assert to_rpm(got, -1) > presets.FUEL_FLOW_RPM
            flat_speed = (2.0 * flat / (ae.air_density_kgpm3 * area)) ** (1.0 / 3.0)
            assert got == pytest.approx(flat_speed, rel=5e-4)
        # The bicycle loses the power its slipping rear tyre turns into heat (0.3 %).
        axle = float(qss.cornering_limit_mps(kappa, QUALI, drs=flap)[0])
        assert 0.99 * expected < axle < expected


def short_circuit_with_drs():
    track = tracks.get("short_circuit")
    return track, track.with_conditions(drs_zones=conditions.drs_zones_on_straights(track, 2))


def test_a_car_without_drs_is_unchanged_by_drs_zones():
    track, zoned = short_circuit_with_drs()
    assert zoned.drs_zones
    assert float(qss.speed_profile(zoned).lap_time_s) == float(qss.speed_profile(track).lap_time_s)
    # With DRS the QSS lap is faster, by less than a second on a short circuit: against the
    # same car with a flap that does nothing (the same program as with one that works).
    no_flap = QUALI.replace(**{"aero.drs_drag_reduction": 0.0, "aero.drs_downforce_loss": 0.0})
    gain = float(qss.speed_profile(zoned, no_flap).lap_time_s) - float(
        qss.speed_profile(zoned, QUALI).lap_time_s
    )
    assert 0.0 < gain < 1.0


def test_bad_drs_zones_are_named():
    track = tracks.get("gp_circuit")
    with pytest.raises(ValueError, match=r"drs_zones\[0\].*both ends"):
        track.with_conditions(drs_zones=[(100.0, 1e6)])
    with pytest.raises(ValueError, match=r"drs_zones\[1\].*at least"):
        track.with_conditions(drs_zones=[(100.0, 600.0), (700.0, 705.0)])
    with pytest.raises(TypeError, match="drs_zones"):
        track.with_conditions(drs_zones=[("a", "b")])
    sector = tracks.get("seed_sector")
    with pytest.raises(ValueError, match="cannot cross its end"):
        sector.with_conditions(drs_zones=[(3000.0, 100.0)])
    with pytest.raises(ValueError, match="DRS zones or its own air density"):
        core.make_params_set([track.with_conditions(drs_zones=[(100.0, 600.0)]), track])


# ----------------------------------------------------------------------------------------------
# MGU-K and the preset


def test_mguk_adds_its_power_at_the_wheels():
    pt = QUALI.powertrain
    omega_wheel, gear = 200.0, 6
    rpm = float(ptm.engine_rpm(omega_wheel, gear, pt))
    assert pt.idle_rpm < rpm < pt.rev_limit_rpm
    with_k = ptm.drive_torque_nm(omega_wheel, gear, 1.0, 0.0, pt, deploy=1.0)
    without = ptm.drive_torque_nm(omega_wheel, gear, 1.0, 0.0, pt, deploy=0.0)
    assert float((with_k - without) * omega_wheel) == pytest.approx(
        pt.mguk_power_w * pt.efficiency, rel=1e-5
    )
    # By default it deploys with the throttle; the default car has none.
    half = ptm.drive_torque_nm(omega_wheel, gear, 0.5, 0.0, pt)
    assert float(half) == pytest.approx(
        float(ptm.drive_torque_nm(omega_wheel, gear, 0.5, 0.0, pt, deploy=0.5)), rel=1e-7
    )
    default = VehicleParams().powertrain
    assert float(ptm.drive_torque_nm(300.0, 3, 1.0, 0.0, default, deploy=1.0)) == float(
        ptm.drive_torque_nm(300.0, 3, 1.0, 0.0, default, deploy=0.0)
    )


def test_quali_preset_is_the_documented_car():
    p = QUALI
    assert p.chassis.mass_kg == 803.0  # 798 kg minimum with driver + 5 kg of fuel
    assert p.chassis.cog_to_front_m + p.chassis.cog_to_rear_m == pytest.approx(3.60)
    assert p.powertrain.num_gears == 8
    # The ICE map is the regulations' fuel flow at a constant efficiency: 566 kW from
    # 10 500 rpm, 100 kg/h x 41.6 MJ/kg x 0.49.
    rpm = np.asarray(p.powertrain.engine_rpm)
    power = np.asarray(p.powertrain.engine_torque_nm) * rpm * 2 * math.pi / 60
    assert power[rpm >= 10_500] == pytest.approx(100 / 3600 * 41.6e6 * 0.49, rel=1e-9)
    assert power[rpm == 8000][0] == pytest.approx((0.009 * 8000 + 5.5) / 3600 * 41.6e6 * 0.49)
    speeds = 12_000 * 2 * math.pi / 60 * p.powertrain.wheel_radius_m / p.powertrain.gear_ratios
    assert speeds[0] * 3.6 == pytest.approx(100.0) and speeds[-1] * 3.6 == pytest.approx(350.0)
    low = VehicleParams.preset("f1_2022_quali_low")
    assert low.aero.downforce_area_m2 < p.aero.downforce_area_m2
    assert low.aero.drag_area_m2 < p.aero.drag_area_m2
    # The default car is the seed's and stays the default.
    assert VehicleParams().powertrain.mguk_power_w == 0.0
    assert VehicleParams().aero.drs_drag_reduction == 0.0
    with pytest.raises(ValueError, match="unknown preset 'f1_2023'"):
        VehicleParams.preset("f1_2023")


def test_bad_mguk_and_drs_parameters_are_named():
    with pytest.raises(ValueError, match="mguk_power_w"):
        VehicleParams().replace(**{"powertrain.mguk_power_w": -1.0})
    with pytest.raises(ValueError, match="mguk_energy_per_lap_j"):
        VehicleParams().replace(**{"powertrain.mguk_energy_per_lap_j": 0.0})
    with pytest.raises(ValueError, match="mguh_recovery"):
        VehicleParams().replace(**{"powertrain.mguh_recovery": 1.5})
    with pytest.raises(ValueError, match="drs_drag_reduction"):
        VehicleParams().replace(**{"aero.drs_drag_reduction": 1.0})
    with pytest.raises(ValueError, match="rear axle's share"):
        VehicleParams().replace(**{"aero.drs_downforce_loss": 0.6})


# ----------------------------------------------------------------------------------------------
# The circuits' 2022 conditions


def test_2022_conditions_of_the_built_in_circuits():
    assert set(CONDITIONS_2022) <= set(tracks.circuit_names())
    assert sum(c.comparable for c in CONDITIONS_2022.values()) >= 8
    monza = tracks.get("monza", conditions="2022")
    assert monza is tracks.get("monza", conditions="2022")  # cached
    assert tracks.get("monza").drs_zones == () and len(monza.drs_zones) == 2
    assert monza.air_density_kgpm3 == pytest.approx(CONDITIONS_2022["monza"].air_density_kgpm3)
    mexico = CONDITIONS_2022["mexico_city"].air_density_kgpm3
    assert 0.88 < mexico < 0.94  # 2 227 m: a quarter thinner than at sea level
    with pytest.raises(ValueError, match="held no 2022 Grand Prix"):
        tracks.get("hockenheim", conditions="2022")
    with pytest.raises(ValueError, match="conditions"):
        tracks.get("monza", conditions="2021")


# ----------------------------------------------------------------------------------------------
# The optimal lap with an MGU-K


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("ocp_cache")


@pytest.fixture(scope="module")
def quali_laps(cache):
    """The 2022 car's optimal lap of the seed sector's first 1 100 m (the fast C1, the C2
    chicane) with Spielberg's 2022 air and two DRS zones, the second ending under braking
    into C2 (as Spielberg's does into turn 3), at two MGU-K energies per lap."""
    track = Track.from_corners(
        [c for c in tracks.SEED_SECTOR_CORNERS if c[3] <= 1100.0],
        1100.0,
        tracks.HALF_WIDTH_M,
        False,
        start_speed_mps=tracks.SEED_SECTOR_START_SPEED_MPS,
    ).with_conditions(
        drs_zones=[(60.0, 380.0), (660.0, 820.0)],
        air_density_kgpm3=CONDITIONS_2022["spielberg"].air_density_kgpm3,
    )
    laps = {}
    for energy in (0.5e6, 4.0e6):
        car = QUALI.replace(**{"powertrain.mguk_energy_per_lap_j": energy})
        # one gear schedule: the energy limit, not the schedule's iteration, is under test
        laps[energy] = optimal.min_time_lap(track, car, ds_m=10.0, gear_iterations=1, cache=cache)
    return track, laps


@pytest.mark.slow
def test_the_optimal_lap_keeps_to_its_mguk_energy(quali_laps):
    _, laps = quali_laps
    for lap in laps.values():
        assert lap.converged and lap.status == "Solve_Succeeded", lap.status
    tight, loose = laps[0.5e6], laps[4.0e6]
    # 1.1 km takes ~15 s: at 120 kW, less the MGU-H's ~57 kW, the store could give ~0.9 MJ;
    # 0.5 MJ binds.
    assert tight.options["mguk_energy_j"] == pytest.approx(0.5e6, rel=0.02)
    assert loose.options["mguk_energy_j"] < 4.0e6
    assert tight.lap_time_s > loose.lap_time_s
    assert np.all((tight.mguk_deploy >= -1e-6) & (tight.mguk_deploy <= 1 + 1e-6))
    assert np.mean(tight.mguk_deploy) < np.mean(loose.mguk_deploy)


@pytest.mark.slow
def test_the_2022_cars_optimal_lap_with_drs_and_a_circuits_air_beats_its_qss_reference(
    quali_laps,
):
    """The OCP sees the track's conditions as the QSS reference does: its lap is the faster of
    the two, and by no more than the width and the line are worth."""
    track, laps = quali_laps
    lap = laps[4.0e6]
    assert lap.converged, lap.status
    reference = float(qss.speed_profile(track, QUALI).lap_time_s)
    assert 0.8 * reference < lap.lap_time_s < reference


@pytest.mark.slow
def test_the_qss_driver_laps_a_circuit_with_the_2022_car_and_its_drs_zones():
    # A DRS zone that ends under braking (Spielberg's second, into turn 3): a flap left part
    # open under braking (closing in proportion to the pedal) took the driver off the road there.
    from f1_env.envs.qss_driver import QSSDriver
    from f1_env.envs.simulate import simulate_lap

    _, track = short_circuit_with_drs()
    profile = qss.speed_profile(track, QUALI)
    speed = np.asarray(profile.speed_mps)
    ends = [int(round(end / track.ds_m)) for _, end in track.drs_zones]
    assert any(speed[i] < speed[i - 10] for i in ends)  # braking at a zone's end
    run = simulate_lap(track, QSSDriver(track, QUALI), QUALI)
    assert run.completed
    reference = float(profile.lap_time_s)
    assert reference < float(run.lap_time_s) < 1.05 * reference


@pytest.mark.parametrize(
    "args, named",
    [
        (["--extra-mass", "nan"], "--extra-mass nan"),
        (["--extra-mass", "500"], "--extra-mass 500.0"),
        (["--starts", "0"], "--starts 0"),
        (["--max-slip-ratio", "1.5"], "--max-slip-ratio 1.5"),
        (["--track", "nowhere"], "--track 'nowhere'"),
        (["--track-limits", "3600:4150"], "--track-limits: give exactly one --track"),
        (["--track", "spielberg", "--track-limits", "3600-4150"], "--track-limits '3600-4150'"),
        (["--track", "spielberg", "--track-limits", "4150:3600"], "--track-limits '4150:3600'"),
        (["--track", "spielberg", "--track-limits", "0:9000"], "--track-limits '0:9000'"),
        (
            ["--track", "spielberg", "--track-limits", "0:10", "--edge-margin", "-0.8"],
            "--edge-margin -0.8",
        ),
    ],
)
def test_the_real_circuit_benchmark_names_a_bad_option_before_solving(
    args, named, monkeypatch, capsys
):
    from benchmarks import real_circuits

    def no_solving(*args, **kwargs):
        raise AssertionError("the benchmark went on to solve")

    for name in ("_validation_row", "_convergence_row", "_tyre_table"):
        monkeypatch.setattr(real_circuits, name, no_solving)
    with pytest.raises(SystemExit) as stop:
        real_circuits.main(args)
    assert stop.value.code == 2  # argparse's usage error
    assert named in capsys.readouterr().err


def test_the_track_limits_move_the_edges_out_only_in_their_ranges():
    from benchmarks.real_circuits import with_track_limits

    track = tracks.get("spielberg", conditions="2022")
    wide = with_track_limits(track, [(3600.0, 4150.0)])
    inside = (track.s_m >= 3600.0) & (track.s_m <= 4150.0)
    # the whole car on the road elsewhere (1 m inside), its centre 0.6 m past the edge there
    for side in ("half_width_left_m", "half_width_right_m"):
        moved = getattr(wide, side) - getattr(track, side)
        np.testing.assert_allclose(moved[inside], 1.6)
        np.testing.assert_array_equal(moved[~inside], 0.0)
    assert wide.air_density_kgpm3 == track.air_density_kgpm3
    assert wide.drs_zones == track.drs_zones and wide.surveyed
    # a lap solved 0.3 m inside the edges elsewhere gets 0.9 m more there
    np.testing.assert_allclose(
        (with_track_limits(track, [(0.0, 50.0)], 0.3).half_width_left_m - track.half_width_left_m)[
            track.s_m <= 50.0
        ],
        0.9,
    )


def test_new_half_widths_are_checked_and_leave_the_track_unchanged():
    track = tracks.get("spielberg", conditions="2022")
    before = track.half_width_left_m.copy()
    wider = track.with_half_widths(track.half_width_left_m + 1.0, track.half_width_right_m)
    np.testing.assert_array_equal(track.half_width_left_m, before)
    np.testing.assert_allclose(wider.half_width_left_m, before + 1.0)
    np.testing.assert_array_equal(wider.curvature_1pm, track.curvature_1pm)
    assert not wider.half_width_left_m.flags.writeable
    n = track.s_m.size
    with pytest.raises(ValueError, match=f"left_m: expected {n} values"):
        track.with_half_widths(np.ones(n - 1), track.half_width_right_m)
    with pytest.raises(ValueError, match="right_m: must be > 0"):
        track.with_half_widths(track.half_width_left_m, np.zeros(n))
    with pytest.raises(ValueError, match="right_m: must be finite"):
        track.with_half_widths(track.half_width_left_m, np.full(n, np.nan))
