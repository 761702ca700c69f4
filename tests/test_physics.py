"""Physics validation: the vehicle model against known results.

Layered as STYLE 7 asks: seed checks and closed-form results first, then properties
(symmetry, limits, the friction ellipse), then closed-loop experiments (constant radius, top
speed, standing start, laps), then the numerics (integrator step, float precision, jit/vmap/
grad) and input validation. Expected numbers are the seed's printed values (docs/physics.md),
formulas evaluated here, or SciPy -- never values read back from the code under test.

float64 checks run in a subprocess of this interpreter (``jax_enable_x64`` on from the start),
because switching x64 on in a process that already holds float32 traces disturbs other tests.
The subprocesses start when the module starts, so they overlap the float32 tests.

``pytest -s tests/test_physics.py`` prints the constant-radius table and the lap tables.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator

from f1_env.physics import dynamics
from f1_env.physics import powertrain as ptm
from f1_env.physics.params import VehicleParams
from f1_env.physics.tyre import friction_ellipse, magic_formula
from f1_env.reference import qss
from f1_env.track import builtin as tracks
from f1_env.track.data import TrackData
from validation.cornering import constant_radius_limits
from validation.laps import (
    float64_laps_command,
    friction_use_along_lap,
    parse_float64_laps,
    qss_driver_lap,
    qss_lap_times,
)
from validation.spot_checks import (
    coast_down,
    kinematic_steer_deg,
    peak_power,
    powertrain_point,
    tyre_peaks,
)
from validation.straight_line import (
    power_drag_balance,
    standing_start,
    straight_track,
    top_speed_run,
)

TRACKS = tracks.names()

# The seed's parameters (docs/physics.md#parameters), with the weight distribution of
# docs/physics.md#1-weight-distribution (CoG->front 1.95, ->rear 1.30).
SEED = dict(
    mass_kg=830.0,
    yaw_inertia_kgm2=1350.0,
    cog_to_front_m=1.95,
    cog_to_rear_m=1.30,
    cog_height_m=0.32,
    rho=1.225,
    cla=3.5,
    cda=1.1,
    balance_front=0.45,
    mu=1.7,
    engine_rpm=[1500.0, 3000.0, 5000.0, 7000.0, 9000.0, 10500.0, 12000.0, 13500.0, 15000.0],
    engine_torque=[300.0, 410.0, 470.0, 510.0, 540.0, 560.0, 555.0, 510.0, 410.0],
    gear_ratios=[12.0, 9.0, 7.0, 5.8, 4.9, 4.3, 3.8],
    upshift_rpm=13800.0,
    downshift_rpm=9500.0,
    shift_time_s=0.050,
    rev_limit_rpm=15000.0,
    efficiency=0.93,
    wheel_radius_m=0.330,
    brake_peak_nm=6000.0,
    bias_front=0.58,
    g=9.81,
)
RPM_PER_RADPS = 60.0 / (2.0 * math.pi)


def seed_engine_torque(rpm):
    """The seed's engine map: PCHIP through its breakpoints, clipped (docs/physics.md#engine)."""
    x = np.asarray(SEED["engine_rpm"])
    return PchipInterpolator(x, SEED["engine_torque"])(np.clip(rpm, x[0], x[-1]))


def rel(a, b):
    return abs(a - b) / abs(b)


# ----------------------------------------------------------------------------------------------
# Background float64 subprocesses (started once, collected by the tests that need them)
# ----------------------------------------------------------------------------------------------

PCHIP_CHILD = textwrap.dedent("""
    import json
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np
    from scipy.interpolate import PchipInterpolator
    from f1_env.physics.powertrain import pchip

    rng = np.random.default_rng(20240601)
    cases = [(np.array(%(rpm)s), np.array(%(trq)s))]
    for n in [2, 3, 4, 5, 9, 12]:
        x = np.cumsum(rng.uniform(0.05, 3.0, n))
        cases.append((x, rng.normal(0.0, 5.0, n)))                  # non-monotone
        cases.append((x, np.cumsum(rng.uniform(0.0, 2.0, n))))       # monotone
        y = np.round(rng.normal(0.0, 2.0, n))                       # flat runs, extrema
        cases.append((x, y))
    worst = 0.0
    interp = jax.jit(pchip)  # one compile per breakpoint count
    for x, y in cases:
        xq = np.concatenate([np.linspace(x[0] - 1.0, x[-1] + 1.0, 4001), x])
        ref = PchipInterpolator(x, y)(np.clip(xq, x[0], x[-1]))
        got = np.asarray(interp(jnp.asarray(xq), jnp.asarray(x), jnp.asarray(y)))
        scale = max(np.max(np.abs(y)), 1e-300)
        worst = max(worst, float(np.max(np.abs(got - ref)) / scale))
    print(json.dumps(dict(dtype=str(jnp.asarray(0.0).dtype), cases=len(cases), worst=worst)))
""") % dict(rpm=SEED["engine_rpm"], trq=SEED["engine_torque"])


def _start(cmd):
    env = dict(os.environ, JAX_ENABLE_X64="1")
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


@pytest.fixture(scope="module", autouse=True)
def background(request):
    procs = {"pchip": _start([sys.executable, "-c", PCHIP_CHILD])}
    # The float64 laps take minutes of CPU: started only when their (slow) test is selected.
    if any(item.name == "test_float32_and_float64_laps_agree" for item in request.session.items):
        procs["laps"] = _start(float64_laps_command(TRACKS))
    yield procs
    for p in procs.values():
        if p.poll() is None:
            p.kill()
            p.wait()


def _collect(proc, timeout=600):
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err[-3000:]
    return out


# ----------------------------------------------------------------------------------------------
# Shared, expensive results (module scope: each is computed once)
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def params():
    return VehicleParams()


@pytest.fixture(scope="module")
def driver_laps():
    """QSS-driver lap on every built-in track at 200 Hz physics (float32)."""
    return {name: qss_driver_lap(name) for name in TRACKS}


@pytest.fixture(scope="module")
def qss_laps():
    return {name: qss_lap_times(name) for name in TRACKS}


@pytest.fixture(scope="module")
def circle_results():
    res = constant_radius_limits([50.0, 100.0, 150.0])
    print(
        "\nconstant radius [m/s]:  R | measured | axle bal. | point mass | axle+drag | "
        "trim | trim (no x-transfer) | qss | body slip deg | steer deg | fail"
    )
    for r in res:
        print(
            f"  {r['radius_m']:5.0f} | {r['measured_mps']:7.2f} | {r['axle_balance_mps']:7.2f} "
            f"({r['limiting_axle']}) | {r['point_mass_mps']:7.2f} | {r['axle_drag_mps']:7.2f} | "
            f"{r['trimmed_bicycle_mps']:6.2f} | {r['trimmed_bicycle_static_mps']:6.2f} | "
            f"{r['qss_mps']:6.2f} | {r['body_slip_deg']:6.2f} | {r['steer_deg']:5.2f} | "
            f"{r['fail_reason']} at {r['fail_time_s']:.1f} s"
        )
    return {int(r["radius_m"]): r for r in res}


# ----------------------------------------------------------------------------------------------
# Seed checks (docs/physics.md#checks, #kept-from-the-notebook)
# ----------------------------------------------------------------------------------------------


def test_defaults_are_the_seed_car(params):
    ch, ae, ty, pt, br = (
        params.chassis,
        params.aero,
        params.tyre,
        params.powertrain,
        params.brakes,
    )
    assert (
        ch.mass_kg,
        ch.yaw_inertia_kgm2,
        ch.cog_to_front_m,
        ch.cog_to_rear_m,
        ch.cog_height_m,
    ) == (
        SEED["mass_kg"],
        SEED["yaw_inertia_kgm2"],
        SEED["cog_to_front_m"],
        SEED["cog_to_rear_m"],
        SEED["cog_height_m"],
    )
    assert (ae.air_density_kgpm3, ae.downforce_area_m2, ae.drag_area_m2, ae.balance_front) == (
        SEED["rho"],
        SEED["cla"],
        SEED["cda"],
        SEED["balance_front"],
    )
    assert ty.mu == SEED["mu"]
    np.testing.assert_array_equal(pt.engine_rpm, SEED["engine_rpm"])
    np.testing.assert_array_equal(pt.engine_torque_nm, SEED["engine_torque"])
    np.testing.assert_array_equal(pt.gear_ratios, SEED["gear_ratios"])
    assert (
        pt.upshift_rpm,
        pt.downshift_rpm,
        pt.shift_time_s,
        pt.rev_limit_rpm,
        pt.efficiency,
        pt.wheel_radius_m,
    ) == (
        SEED["upshift_rpm"],
        SEED["downshift_rpm"],
        SEED["shift_time_s"],
        SEED["rev_limit_rpm"],
        SEED["efficiency"],
        SEED["wheel_radius_m"],
    )
    assert (br.peak_torque_front_nm, br.peak_torque_rear_nm, br.bias_front) == (
        SEED["brake_peak_nm"],
        SEED["brake_peak_nm"],
        SEED["bias_front"],
    )
    # docs/physics.md#1-weight-distribution: 40 % front / 60 % rear static.
    assert ch.cog_to_rear_m / (ch.cog_to_front_m + ch.cog_to_rear_m) == pytest.approx(0.4)


def test_coast_down(params):
    res = coast_down(params, 50.0)
    assert res["ax_mps2"] == pytest.approx(-2.029, abs=5e-4)  # the seed's printed value
    drag = -0.5 * SEED["rho"] * SEED["cda"] * 50.0**2 / SEED["mass_kg"]
    # float32: omega = v / r_w times r_w is off by one ulp, a slip ratio of ~1e-7 that the
    # rear tyre's ~3e5 N per unit slip turns into ~0.03 N (1e-5 of the drag).
    assert res["ax_mps2"] == pytest.approx(drag, rel=5e-5)
    assert res["ay_mps2"] == 0.0


def test_powertrain_point(params):
    res = powertrain_point(params, 120.0, 3)
    assert round(res["engine_rpm"]) == 8021  # the seed's printed values
    assert round(res["wheel_torque_nm"]) == 3425
    rpm = 120.0 * 7.0 * RPM_PER_RADPS
    assert res["engine_rpm"] == pytest.approx(rpm, rel=1e-6)
    assert res["wheel_torque_nm"] == pytest.approx(
        float(seed_engine_torque(rpm)) * 7.0 * SEED["efficiency"], rel=1e-5
    )


def test_peak_power(params):
    res = peak_power(params)
    assert round(res["peak_kw"]) == 722  # the seed's printed value
    assert abs(res["peak_rpm"] - 13150.0) < 50.0
    grid = np.arange(1500.0, 15000.0, 0.1)
    power = seed_engine_torque(grid) * grid / RPM_PER_RADPS / 1e3
    assert res["peak_kw"] == pytest.approx(power.max(), rel=1e-5)
    assert res["peak_rpm"] == pytest.approx(grid[np.argmax(power)], abs=2.0)


def test_kinematic_steer(params):
    assert kinematic_steer_deg(25.0, params) == pytest.approx(7.41, abs=5e-3)
    assert kinematic_steer_deg(25.0, params) == pytest.approx(
        math.degrees(math.atan(3.25 / 25.0)), rel=1e-12
    )


# ----------------------------------------------------------------------------------------------
# PCHIP
# ----------------------------------------------------------------------------------------------


def test_pchip_matches_scipy_float64(background):
    res = json.loads(_collect(background["pchip"]).strip().splitlines()[-1])
    assert res["dtype"] == "float64"
    assert res["worst"] < 1e-9, res


def test_pchip_matches_scipy_float32():
    x = np.asarray(SEED["engine_rpm"])
    xq = np.linspace(0.0, 16000.0, 3201)
    got = np.asarray(ptm.pchip(jnp.asarray(xq), jnp.asarray(x), jnp.asarray(SEED["engine_torque"])))
    np.testing.assert_allclose(got, seed_engine_torque(xq), rtol=2e-6)


# ----------------------------------------------------------------------------------------------
# Tyre (docs/physics.md#2-tyre-coefficients) and the friction ellipse, eq. (6)
# ----------------------------------------------------------------------------------------------


def test_tyre_peak_positions_and_values(params):
    res = tyre_peaks(params, fz_n=5000.0)
    assert 5.0 <= res["lateral_peak_deg"] <= 8.0
    assert 0.04 <= res["longitudinal_peak"] <= 0.15
    d = SEED["mu"] * 5000.0  # D = mu Fz
    assert res["lateral_peak_n"] == pytest.approx(d, rel=1e-6)
    assert res["longitudinal_peak_n"] == pytest.approx(d, rel=1e-6)
    # A race tyre rolls off after the peak.
    assert res["lateral_at_20deg_n"] < 0.95 * d
    assert res["longitudinal_at_0p5_n"] < 0.9 * d


def test_tyre_curves_match_eq5_and_are_odd(params):
    ty = params.tyre
    slip = np.linspace(-0.4, 0.4, 2001)
    for b, c, e in ((ty.b_lat, ty.c_lat, ty.e_lat), (ty.b_long, ty.c_long, ty.e_long)):
        f = np.asarray(magic_formula(jnp.asarray(slip), 4000.0, ty.mu, b, c, e), float)
        bs = b * slip
        ref = SEED["mu"] * 4000.0 * np.sin(c * np.arctan(bs - e * (bs - np.arctan(bs))))
        np.testing.assert_allclose(f, ref, rtol=1e-5, atol=1e-3)
        np.testing.assert_allclose(f, -f[::-1], rtol=0, atol=1e-6 * SEED["mu"] * 4000.0)
        assert f[1000] == 0.0
    # Also at other loads D = mu Fz: the peak scales with the load.
    for fz in (500.0, 12000.0):
        a = np.radians(np.arange(0.0, 15.0, 1e-4))
        f = np.asarray(magic_formula(jnp.asarray(a), fz, ty.mu, ty.b_lat, ty.c_lat, ty.e_lat))
        assert f.max() == pytest.approx(SEED["mu"] * fz, rel=1e-6)


def test_friction_ellipse_random_samples(params):
    rng = np.random.default_rng(7)
    n = 200_000
    fx = rng.normal(0.0, 15_000.0, n)
    fy = rng.normal(0.0, 15_000.0, n)
    fz = rng.uniform(50.0, 20_000.0, n)
    mu = SEED["mu"]
    gx, gy = (
        np.asarray(v, float)
        for v in friction_ellipse(jnp.asarray(fx), jnp.asarray(fy), jnp.asarray(fz), mu)
    )
    assert np.all(np.hypot(gx, gy) <= mu * fz * (1 + 1e-6))
    inside = np.hypot(fx, fy) < 0.999 * mu * fz
    assert inside.sum() > 1000 and (~inside).sum() > 1000
    np.testing.assert_allclose(gx[inside], fx[inside], rtol=1e-6)
    np.testing.assert_allclose(gy[inside], fy[inside], rtol=1e-6)
    out = ~inside & (np.hypot(fx, fy) > 1.001 * mu * fz)
    np.testing.assert_allclose(np.hypot(gx[out], gy[out]), mu * fz[out], rtol=1e-5)
    # Direction kept: the cap only scales.
    cross = gx[out] * fy[out] - gy[out] * fx[out]
    assert np.max(np.abs(cross) / (np.hypot(gx[out], gy[out]) * np.hypot(fx[out], fy[out]))) < 1e-5


@pytest.mark.slow
def test_friction_ellipse_along_a_qss_driver_lap(params):
    res = friction_use_along_lap("gp_circuit", params)
    assert res["completed"]
    assert res["steps"] > 3000
    assert np.all(res["front_use"] <= 1 + 1e-6)
    assert np.all(res["rear_use"] <= 1 + 1e-6)
    # Not vacuous: the driver uses the grip of both axles up to the ellipse.
    assert res["max_front_use"] > 0.99 and res["max_rear_use"] > 0.99


# ----------------------------------------------------------------------------------------------
# Brakes (docs/physics.md#4-both-axles-brake)
# ----------------------------------------------------------------------------------------------


def test_full_pedal_brake_torque(params):
    front, rear = (float(t) for t in ptm.brake_torques_nm(1.0, params.brakes))
    assert front + rear == pytest.approx(6000.0 / 0.58, rel=1e-6)  # 10.34 kN m
    assert front == pytest.approx(6000.0, rel=1e-6)  # the front reaches its peak
    assert rear == pytest.approx(0.42 * 6000.0 / 0.58, rel=1e-6)
    assert rear < 6000.0  # the rear does not
    assert (front + rear) / SEED["wheel_radius_m"] == pytest.approx(31.35e3, rel=1e-3)
    half = [float(t) for t in ptm.brake_torques_nm(0.5, params.brakes)]
    assert half == pytest.approx([0.5 * front, 0.5 * rear], rel=1e-6)
    # A rear-biased car is limited by the rear axle instead.
    rear_biased = params.replace(**{"brakes.bias_front": 0.3}).brakes
    f2, r2 = (float(t) for t in ptm.brake_torques_nm(1.0, rear_biased))
    assert r2 == pytest.approx(6000.0, rel=1e-6) and f2 < 6000.0
    assert f2 + r2 == pytest.approx(6000.0 / 0.7, rel=1e-6)


def test_both_axles_brake_in_the_dynamics(params):
    td = TrackData.from_track(straight_track(2000.0, 60.0))
    st = dynamics.initial_state(60.0, params)
    out = jax.jit(dynamics.outputs)(st, 0.0, 1.0, params, td)
    assert float(out["fx_front_n"]) < -1000.0  # the seed applied none at the front


# ----------------------------------------------------------------------------------------------
# Gearbox and rev limiter
# ----------------------------------------------------------------------------------------------


def _speed_at_rpm(rpm, gear_index):
    return rpm / (SEED["gear_ratios"][gear_index] * RPM_PER_RADPS) * SEED["wheel_radius_m"]


def _tick(pt, dt):
    """One gearbox substep from a speed step ``v0 -> v1``; carry (gear, next_gear, timer)."""

    def tick(carry, v01):
        out = ptm.gearbox_update(*carry, v01[0], v01[1], dt, pt)
        return out, out

    return tick


def test_shift_points(params):
    pt = params.powertrain
    dt = 0.005
    up = jax.jit(lambda g, v0, v1: ptm.gearbox_update(g, g, jnp.asarray(0.0), v0, v1, dt, pt))
    span = SEED["shift_time_s"] + pt.shift_ramp_s
    for g in range(6):
        gi = jnp.asarray(g, jnp.int32)
        v_below = _speed_at_rpm(13790.0, g)
        assert int(up(gi, v_below, v_below)[0]) == g
        # Crossing 13 800 rpm a quarter of the way into the substep: the next gear is selected
        # and the cut starts the reaction time (here one substep) after the crossing, a quarter
        # substep after this one ends.
        v0 = _speed_at_rpm(13800.0 - 250.0, g)
        v1 = _speed_at_rpm(13800.0 + 750.0, g)
        selected, old, timer = up(gi, v0, v1)
        assert int(selected) == g + 1 and int(old) == g
        assert float(timer) == pytest.approx(span + 0.25 * dt, rel=1e-5)
        # Already above at the substep's start: as if it crossed at the start.
        v_above = _speed_at_rpm(13810.0, g)
        assert float(up(gi, v_above, v_above)[2]) == pytest.approx(span, rel=1e-6)
    for g in range(1, 7):
        gi = jnp.asarray(g, jnp.int32)
        v_above, v_below = _speed_at_rpm(9510.0, g), _speed_at_rpm(9490.0, g)
        assert int(up(gi, v_above, v_above)[0]) == g
        assert int(up(gi, v_below, v_below)[0]) == g - 1
    # No shift starts while one is in progress.
    g2 = jnp.asarray(2, jnp.int32)
    v = _speed_at_rpm(14500.0, 2)
    g, _, timer = ptm.gearbox_update(g2, g2, jnp.asarray(0.03), v, v, dt, pt)
    assert int(g) == 2 and float(timer) == pytest.approx(0.025)
    # Top gear does not shift up, first does not shift down.
    assert int(up(jnp.asarray(6, jnp.int32), 200.0, 200.0)[0]) == 6
    assert int(up(jnp.asarray(0, jnp.int32), 1.0, 1.0)[0]) == 0


def test_gearbox_hysteresis_no_hunting(params):
    ratios = SEED["gear_ratios"]
    # An upshift at 13 800 lands above 9 500 (and a downshift at 9 500 below 13 800).
    for g in range(6):
        assert 13800.0 * ratios[g + 1] / ratios[g] > 9500.0
        assert 9500.0 * ratios[g] / ratios[g + 1] < 13800.0
    pt = params.powertrain
    tick = _tick(pt, 0.01)
    speeds = np.concatenate([np.linspace(5.0, 115.0, 3000), np.linspace(115.0, 5.0, 3000)])
    steps = jnp.asarray(np.stack([speeds[:-1], speeds[1:]], axis=1))
    g0 = jnp.asarray(0, jnp.int32)
    _, (gears, _, _) = jax.lax.scan(tick, (g0, g0, jnp.asarray(0.0)), steps)
    gears = np.asarray(gears)
    changes = np.flatnonzero(np.diff(gears))
    assert len(changes) == 12  # 6 up on the way up, 6 down on the way down, nothing else
    assert np.all(np.diff(gears[:2999]) >= 0) and np.all(np.diff(gears[2999:]) <= 0)
    assert gears[2998] == 6 and gears[-1] == 0
    # Held at a constant speed just past an upshift: one shift, then it stays.
    g2 = jnp.asarray(2, jnp.int32)
    _, (held, _, _) = jax.lax.scan(
        tick, (g2, g2, jnp.asarray(0.0)), jnp.full((500, 2), _speed_at_rpm(13801.0, 2))
    )
    assert np.all(np.asarray(held) == 3)


def _shift_in_third(params, dt, v0, upshift_rpm=None):
    """Full throttle on a straight from the speed ``v0`` in 3rd (for each ``upshift_rpm``, if
    given): per substep the engaged gear, the drive torque of its start, the cut's mean depth
    over it and the speed at its end."""
    td = TrackData.from_track(straight_track(3000.0, 50.0))
    third = jnp.asarray(2, jnp.int32)

    def run(up):
        p = params if up is None else params.replace(**{"powertrain.upshift_rpm": up})
        st = dataclasses.replace(dynamics.initial_state(v0, p), gear=third, shift_from_gear=third)

        def tick(st, _):
            st2 = dynamics.substep(st, 0.0, 1.0, 0.0, p, td, dt)
            out = dynamics.outputs(st, 1.0, 0.0, p, td)
            cut = ptm.interrupt_fraction(st.shift_timer_s, dt, p.powertrain)
            return st2, (st.gear, out["drive_torque_nm"], cut, st2.vx_mps)

        return jax.lax.scan(tick, st, None, length=int(round(0.4 / dt)))[1]

    if upshift_rpm is None:
        return [np.asarray(r) for r in jax.jit(lambda: run(None))()]
    return [np.asarray(r) for r in jax.jit(jax.vmap(run))(jnp.asarray(upshift_rpm))]


def test_torque_interrupt_loses_50ms_of_torque(params):
    """One upshift under full throttle: the torque falls to zero for the shift (0.045 s at full
    depth, ramped over 5 ms at both ends), the cut's area is the seed's 50 ms, and the engine
    drives through the new gear once the torque is zero."""
    dt = 0.001
    gear, torque, cut, _ = _shift_in_third(params, dt, _speed_at_rpm(13700.0, 2))
    shifts = np.flatnonzero(np.diff(gear))
    assert len(shifts) == 1 and gear[-1] == 3
    assert float(np.sum(cut)) * dt == pytest.approx(SEED["shift_time_s"], rel=1e-4)  # float32
    zero = torque == 0.0
    ramp = params.powertrain.shift_ramp_s
    assert abs(zero.sum() * dt - (SEED["shift_time_s"] - ramp)) <= dt + 1e-9, zero.sum()
    first = np.flatnonzero(cut > 0)[0]  # the gearbox's reaction time after the crossing
    assert first == shifts[0] + round(ptm.SHIFT_REACTION_S / dt)
    assert not zero[:first].any() and np.all(cut[first : first + int(round(ramp / dt))] < 1.0)
    assert np.all(zero[first + int(round(ramp / dt)) + 1 : np.flatnonzero(zero)[-1]])  # one window
    assert torque[-1] > 1000.0


@pytest.mark.slow
def test_shift_timing_moves_continuously_with_the_crossing(params):
    """The speed after an upshift is a continuous function of when the engine crosses the shift
    point, across substep boundaries: moving ``upshift_rpm`` over 100 rpm moves the crossing
    over about eight 5 ms substeps, and the speed 0.4 s on changes at a steady rate, not in
    steps of a substep's drive (a gearbox that shifts on the substep grid gives a staircase)."""
    upshift = np.linspace(13700.0, 13800.0, 61)
    with jax.enable_x64(True):  # differences of 1e-4 m/s: below float32's resolution at 60 m/s
        *_, vx = _shift_in_third(
            params.astype(jnp.float64), 0.005, _speed_at_rpm(13400.0, 2), upshift
        )
    first = np.diff(vx[:, -1])
    assert np.all(first > 0.0)  # a later shift: longer in 3rd, which pulls harder there
    assert np.max(np.abs(np.diff(first))) < 0.2 * np.median(np.abs(first)), first


def test_rev_limiter(params):
    pt = params.powertrain
    rpm = np.array(
        [14000.0, 14999.0, 15000.0, 15100.0, 15200.0, 15300.0, 15399.0, 15400.0, 15500.0, 17000.0]
    )
    t = np.asarray(ptm.engine_torque_nm(jnp.asarray(rpm), 1.0, pt), float)
    np.testing.assert_allclose(t[:3], seed_engine_torque(rpm[:3]), rtol=1e-5)
    above = rpm > 15000.0
    assert np.all(t[above] < 410.0)
    assert np.all(np.diff(t[2:]) <= 0.0) and np.all(np.diff(t[2:8]) < 0.0)
    assert np.all(t[rpm >= 15400.0] == 0.0)


@pytest.fixture(scope="module")
def launch(params):
    return standing_start(params)


@pytest.mark.slow
def test_rev_limiter_holds_a_full_throttle_launch(launch):
    ft = launch["full_throttle"]
    assert ft["max_slip_ratio"] > 1.0  # wheelspin...
    assert 15000.0 < ft["max_engine_rpm"] <= 15400.0 + 1.0  # ...held by the limiter


# ----------------------------------------------------------------------------------------------
# Constant radius (docs/physics.md#6-a-constant-radius-cornering-check)
# ----------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_constant_radius_formulas_match_seed_notes(circle_results):
    r100 = circle_results[100]
    assert r100["axle_balance_mps"] == pytest.approx(52.8, abs=0.05)
    assert r100["limiting_axle"] == "rear"
    assert r100["point_mass_mps"] == pytest.approx(54.5, abs=0.05)
    assert r100["axle_drag_mps"] == pytest.approx(52.4, abs=0.05)
    assert r100["trimmed_bicycle_static_mps"] == pytest.approx(51.6, abs=0.15)
    # The package's QSS limit has the same steady-state terms as the trimmed bicycle with the
    # body-x load transfer (an independent NumPy trim).
    for r in circle_results.values():
        assert r["qss_mps"] == pytest.approx(r["trimmed_bicycle_mps"], rel=3e-3)


@pytest.mark.parametrize("radius", [50, 100, 150])
@pytest.mark.slow
def test_constant_radius_limit(circle_results, radius):
    r = circle_results[radius]
    print(
        f"\nR={radius} m: measured {r['measured_mps']:.3f} m/s; axle balance "
        f"{r['axle_balance_mps']:.3f}, point mass {r['point_mass_mps']:.3f}, with drag "
        f"{r['axle_drag_mps']:.3f}, trim {r['trimmed_bicycle_mps']:.3f}, qss "
        f"{r['qss_mps']:.3f}; body slip {r['body_slip_deg']:.2f} deg, steer "
        f"{r['steer_deg']:.2f} deg ({r['fail_reason']} at {r['fail_time_s']:.1f} s)"
    )
    assert r["measured_time_s"] > 20.0  # found on the ramp, not at the start
    assert r["max_abs_offset_m"] <= 0.5
    assert r["measured_mps"] < r["axle_balance_mps"]
    assert r["measured_mps"] < r["point_mass_mps"]
    assert rel(r["measured_mps"], r["axle_drag_mps"]) < 0.03
    # The steady-state bicycle (with the load transfer the dynamics has) explains the rest.
    assert rel(r["measured_mps"], r["trimmed_bicycle_mps"]) < 0.01
    # The car is in a body-slip trim with the nose pointing into the (left-hand) corner.
    assert -6.0 < r["body_slip_deg"] < -1.0
    assert abs(r["steer_deg"] - r["trim"]["steer_deg"]) < 1.0


# ----------------------------------------------------------------------------------------------
# Straight line (docs/physics.md#3-one-powertrain)
# ----------------------------------------------------------------------------------------------


def test_power_drag_balance_independent():
    # Hand check of the 6th-gear balance with the seed's numbers at the solved speed.
    res = power_drag_balance()
    v = res["balance_mps"]
    rpm = v / SEED["wheel_radius_m"] * 4.3 * RPM_PER_RADPS
    force = float(seed_engine_torque(rpm)) * 4.3 * SEED["efficiency"] / SEED["wheel_radius_m"]
    assert force == pytest.approx(0.5 * SEED["rho"] * SEED["cda"] * v * v, rel=1e-6)
    assert res["balance_gear"] == 6
    assert v == pytest.approx(99.4, abs=0.05)  # docs/physics.md#3-one-powertrain
    assert res["upshift_speed_mps"][5] == pytest.approx(111.0, abs=0.1)  # 7th is never reached


def test_top_speed(params):
    res = top_speed_run(params)
    print(
        f"\ntop speed {res['top_speed_mps']:.2f} m/s in gear {res['gear_at_top']}; "
        f"power/drag balance {res['balance_mps']:.2f} m/s in gear {res['balance_gear']}; "
        f"qss {res['qss_top_speed_mps']:.2f} m/s"
    )
    assert abs(res["change_last_5s_mps"]) < 0.01  # settled
    assert rel(res["top_speed_mps"], res["balance_mps"]) < 0.01
    assert res["gear_at_top"] == res["balance_gear"] == 6


@pytest.mark.slow
def test_standing_start(launch):
    tc, ft = launch["traction"], launch["full_throttle"]
    print(
        f"\n0-100 km/h: {tc['t_100_s']:.2f} s (traction control), {ft['t_100_s']:.2f} s "
        f"(full throttle); 0-200 km/h: {tc['t_200_s']:.2f} s, {ft['t_200_s']:.2f} s"
    )
    assert 1.5 < tc["t_100_s"] < 4.0
    assert 3.5 < tc["t_200_s"] < 8.0
    assert tc["max_slip_ratio"] < 0.2  # the controller holds the slip near the peak
    # Traction control beats wheelspin.
    assert tc["t_100_s"] < ft["t_100_s"] and tc["t_200_s"] < ft["t_200_s"]
    # Traction bound: the rear axle's mu * (static load + its downforce at 100 km/h + the
    # load transfer m a h / L) bounds the acceleration below 100 km/h (~1.45 g), drag aside.
    m, g, h, wb = SEED["mass_kg"], SEED["g"], SEED["cog_height_m"], 3.25
    v100 = 100.0 / 3.6
    downforce = 0.5 * SEED["rho"] * SEED["cla"] * v100**2
    rear_load = m * g * SEED["cog_to_front_m"] / wb + (1 - SEED["balance_front"]) * downforce
    a_max = SEED["mu"] * rear_load / (m * (1.0 - SEED["mu"] * h / wb))
    assert tc["t_100_s"] > v100 / a_max


# ----------------------------------------------------------------------------------------------
# QSS reference (docs/physics.md#7-a-reference-the-car-can-drive) and the QSS driver
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", TRACKS)
def test_qss_profile_within_limit(name, params):
    prof = qss.speed_profile(tracks.get(name), params)
    speed, limit = np.asarray(prof.speed_mps), np.asarray(prof.limit_mps)
    assert np.all(np.isfinite(speed)) and np.all(speed > 0.0)
    assert np.all(speed <= limit * (1 + 1e-6) + 1e-6)
    assert np.isfinite(float(prof.lap_time_s)) and float(prof.lap_time_s) > 0.0


def test_qss_shortcuts_keep_the_profile_of_the_general_path():
    """A load-free tyre with E = 0 traces the profile with its exact shortcuts (one pass of the
    load-transfer fixed point, no Newton step on eq. (5)); the general path, which traced or
    load-sensitive parameters take, gives the same profile to float32 rounding."""
    track = tracks.get("short_circuit")
    p = VehicleParams()
    assert qss._shortcuts_for(p) == ("linear_curvature", "load_free")
    sensitive = p.replace(**{"tyre.load_sensitivity": -0.15})
    assert qss._shortcuts_for(sensitive) == ("linear_curvature",)
    assert qss._shortcuts_for(p.replace(**{"tyre.e_lat": 0.5})) == ("load_free",)
    fast = qss.speed_profile(track, p)
    kappa = jnp.asarray(track.curvature_1pm, jnp.float32)
    general = qss._profile(
        kappa, jnp.float32(track.ds_m), p, True, None, "axle", 0.0, None, shortcuts=()
    )
    np.testing.assert_allclose(fast.speed_mps, general.speed_mps, rtol=2e-6, atol=0)
    np.testing.assert_allclose(fast.limit_mps, general.limit_mps, rtol=2e-5, atol=0)
    assert abs(float(fast.lap_time_s) - float(general.lap_time_s)) < 1e-5


@pytest.mark.slow
def test_point_mass_is_faster_than_the_axle_model(qss_laps):
    print("\nQSS lap [s]: track | axle | point mass | difference")
    for name, r in qss_laps.items():
        print(f"  {name:14s} {r['axle_s']:8.3f} {r['point_mass_s']:8.3f} {r['difference_s']:+7.3f}")
    for r in qss_laps.values():
        assert math.isfinite(r["axle_s"]) and math.isfinite(r["point_mass_s"])
        assert r["point_mass_s"] < r["axle_s"]


@pytest.mark.slow
def test_qss_driver_completes_every_track(driver_laps, qss_laps):
    print("\nQSS driver [s]: track | lap | QSS | gap")
    for name, r in driver_laps.items():
        print(
            f"  {name:14s} {r['lap_time_s']:8.3f} {r['qss_lap_time_s']:8.3f} "
            f"{100 * r['gap']:+6.2f} %"
        )
    for name, r in driver_laps.items():
        assert r["completed"], r
        assert r["qss_lap_time_s"] == pytest.approx(qss_laps[name]["axle_s"], rel=1e-6)
        assert abs(r["gap"]) < 0.02, r


# ----------------------------------------------------------------------------------------------
# Numerics: integrator step, float precision, jit / vmap / grad
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", TRACKS)
@pytest.mark.slow
def test_halving_the_physics_step(name, driver_laps):
    fine = qss_driver_lap(name, physics_hz=400.0)
    coarse = driver_laps[name]
    assert fine["completed"]
    diff = rel(fine["lap_time_s"], coarse["lap_time_s"])
    print(
        f"\n{name}: {coarse['lap_time_s']:.4f} s at 200 Hz, {fine['lap_time_s']:.4f} s at "
        f"400 Hz ({100 * diff:.4f} %)"
    )
    assert diff < 5e-4


@pytest.mark.slow
def test_float32_and_float64_laps_agree(background, driver_laps):
    laps64 = parse_float64_laps(_collect(background["laps"]))
    for r64 in laps64:
        r32 = driver_laps[r64["track"]]
        assert r64["dtype"] == "float64" and r32["dtype"] == "float32"
        assert r64["completed"]
        diff = rel(r32["lap_time_s"], r64["lap_time_s"])
        print(
            f"\n{r64['track']}: float32 {r32['lap_time_s']:.4f} s, float64 "
            f"{r64['lap_time_s']:.4f} s ({100 * diff:.4f} %)"
        )
        assert diff < 1e-3


def test_advance_jit_and_vmap(params):
    td = TrackData.from_track(tracks.get("gp_circuit"))
    speeds = jnp.asarray([20.0, 45.0, 70.0])
    states = jax.vmap(lambda v: dynamics.initial_state(v, params, s_m=920.0))(speeds)
    steer = jnp.asarray([0.02, 0.05, -0.01])
    throttle = jnp.asarray([1.0, 0.3, 0.0])
    brake = jnp.asarray([0.0, 0.0, 0.8])
    adv = lambda st, d, t, b: dynamics.advance(st, d, t, b, params, td, 0.005, 4)
    batched = jax.jit(jax.vmap(adv))(states, steer, throttle, brake)
    single = jax.jit(adv)
    for i in range(3):
        st_i = jax.tree_util.tree_map(lambda x: x[i], states)
        one = single(st_i, steer[i], throttle[i], brake[i])
        for f in dataclasses.fields(one):
            a, b = np.asarray(getattr(one, f.name)), np.asarray(getattr(batched, f.name))[i]
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6, err_msg=f.name)
    assert np.all(np.isfinite(np.asarray(batched.vx_mps)))
    assert float(batched.vx_mps[2]) < 70.0 < float(batched.vx_mps[2]) + 2.0  # braking


@pytest.mark.slow
def test_grad_of_a_substep_wrt_every_parameter(params):
    td = TrackData.from_track(tracks.get("gp_circuit"))
    p32 = params.astype(jnp.float32)
    st = dynamics.initial_state(40.0, p32, s_m=960.0)
    st = dataclasses.replace(
        st,
        vy_mps=jnp.asarray(-1.0),
        yaw_rate_radps=jnp.asarray(0.6),
        steer_rad=jnp.asarray(0.06),
        ax_lag_mps2=jnp.asarray(-3.0),
        omega_rear_radps=jnp.asarray(40.0 * 1.03 / 0.33),
    )

    def after_one_substep(p):
        out = dynamics.substep(st, 0.07, 0.6, 0.2, p, td, 0.005)
        return out.vx_mps + out.vy_mps + out.yaw_rate_radps + 0.01 * out.omega_rear_radps

    grads = jax.jit(jax.grad(after_one_substep))(p32)
    flat = jax.tree_util.tree_flatten_with_path(grads)[0]
    assert len(flat) == len(jax.tree_util.tree_leaves(params))
    for path, g in flat:
        assert np.all(np.isfinite(np.asarray(g))), jax.tree_util.keystr(path)
    named = {jax.tree_util.keystr(p): np.asarray(g) for p, g in flat}
    for key in (
        ".chassis.mass_kg",
        ".aero.drag_area_m2",
        ".tyre.mu",
        ".tyre.b_lat",
        ".brakes.bias_front",
        ".powertrain.efficiency",
        ".chassis.cog_to_front_m",
    ):
        assert np.any(named[key] != 0.0), key


# ----------------------------------------------------------------------------------------------
# Bad input
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "change, field, value",
    [
        ({"chassis.mass_kg": -830.0}, "Chassis.mass_kg", "-830"),
        ({"chassis.mass_kg": float("nan")}, "Chassis.mass_kg", "nan"),
        ({"chassis.yaw_inertia_kgm2": 0.0}, "Chassis.yaw_inertia_kgm2", "0.0"),
        ({"brakes.bias_front": 1.2}, "Brakes.bias_front", "1.2"),
        ({"brakes.bias_front": -0.1}, "Brakes.bias_front", "-0.1"),
        ({"aero.balance_front": 1.5}, "Aero.balance_front", "1.5"),
        ({"aero.drag_area_m2": -1.0}, "Aero.drag_area_m2", "-1.0"),
        ({"tyre.mu": 0.0}, "Tyre.mu", "0.0"),
        ({"tyre.c_lat": 2.5}, "Tyre.c_lat", "2.5"),
        ({"powertrain.efficiency": 1.2}, "Powertrain.efficiency", "1.2"),
        ({"powertrain.wheel_radius_m": -0.33}, "Powertrain.wheel_radius_m", "-0.33"),
        (
            {
                "powertrain.engine_rpm": np.array(
                    [1500.0, 3000.0, 2500.0, 7000.0, 9000.0, 10500.0, 12000.0, 13500.0, 15000.0]
                )
            },
            "Powertrain.engine_rpm",
            "2500",
        ),
        (
            {
                "powertrain.engine_torque_nm": np.array(
                    [300.0, 410.0, -470.0, 510.0, 540.0, 560.0, 555.0, 510.0, 410.0]
                )
            },
            "Powertrain.engine_torque_nm",
            "-470",
        ),
        (
            {"powertrain.engine_torque_nm": np.array([300.0, 410.0])},
            "Powertrain.engine_torque_nm",
            "shape",
        ),
        (
            {"powertrain.gear_ratios": np.array([12.0, 9.0, 9.5, 5.8, 4.9, 4.3, 3.8])},
            "Powertrain.gear_ratios",
            "9.5",
        ),
        ({"powertrain.downshift_rpm": 14000.0}, "Powertrain.downshift_rpm", "14000"),
        ({"steering.max_angle_rad": 2.0}, "Steering.max_angle_rad", "2.0"),
    ],
)
def test_bad_parameters_raise(params, change, field, value):
    with pytest.raises(ValueError) as err:
        params.replace(**change)
    msg = str(err.value)
    assert field in msg and value in msg, msg


def test_unknown_parameter_raises(params):
    with pytest.raises(ValueError, match="chassis.weight_kg"):
        params.replace(**{"chassis.weight_kg": 800.0})
    with pytest.raises(ValueError, match="wing.area"):
        params.replace(**{"wing.area": 1.0})


def test_hunting_gearbox_is_rejected(params):
    # Ratios so far apart that an upshift at 13 800 lands below 9 500 rpm.
    with pytest.raises(ValueError, match="hunt"):
        params.replace(**{"powertrain.gear_ratios": np.array([12.0, 7.0, 5.8, 4.9, 4.3, 3.8, 3.5])})


@pytest.mark.parametrize(
    "field,value",
    [
        ("chassis.mass_kg", [830.0]),
        ("chassis.mass_kg", "830"),
        ("chassis.mass_kg", None),
        ("chassis.mass_kg", __import__("decimal").Decimal("830")),
        ("aero.drag_area_m2", True),
        ("tyre.mu", 1.7j),
        ("powertrain.gear_ratios", "12,9,7"),
        ("powertrain.gear_ratios", [12.0, None, 7.0]),
        ("powertrain.engine_rpm", None),
        ("brakes.bias_front", np.array(["0.58"])),
    ],
)
def test_parameters_of_the_wrong_type_raise_naming_the_field(params, field, value):
    group, name = field.split(".")
    owner = type(getattr(params, group)).__name__
    with pytest.raises(TypeError) as err:
        params.replace(**{field: value})
    msg = str(err.value)
    assert msg.startswith(f"{owner}.{name} = ") and "\n" not in msg, msg


def test_array_parameters_accept_lists_and_are_frozen(params):
    ratios = [12.0, 9.0, 7.0, 5.8, 4.9, 4.3, 3.8]
    p = params.replace(**{"powertrain.gear_ratios": ratios})
    np.testing.assert_array_equal(p.powertrain.gear_ratios, ratios)
    for arr in (p.powertrain.gear_ratios, params.powertrain.engine_torque_nm):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 1.0
    mine = np.array(ratios)
    p = params.replace(**{"powertrain.gear_ratios": mine})
    mine[0] = 99.0  # the caller's array stays the caller's
    assert p.powertrain.gear_ratios[0] == 12.0
    # Parameters built inside a transformation are not checked (tracers pass through).
    g = jax.grad(lambda m: params.replace(**{"chassis.mass_kg": m}).chassis.mass_kg ** 2)(2.0)
    assert g == pytest.approx(4.0)


def test_a_sub_record_of_the_wrong_type_raises():
    from f1_env.physics.params import Aero

    with pytest.raises(TypeError, match=r"^VehicleParams.tyre must be a Tyre, got Aero$"):
        VehicleParams(tyre=Aero())


# ----------------------------------------------------------------------------------------------
# Load-sensitive tyres and lateral load transfer (tyre.peak_mu)
# ----------------------------------------------------------------------------------------------


def _two_tyre_grip(fz_axle, d, mu, p, fz0_axle):
    """The axle's peak force from its two tyres, each with Pacejka's peak
    mu (1 + p (F - F0) / F0) at its own load F = Fz/2 +- d (F0 = Fz0/2)."""
    f0 = 0.5 * fz0_axle
    total = 0.0
    for load in (0.5 * fz_axle + d, 0.5 * fz_axle - d):
        total = total + mu * (1.0 + p * (load - f0) / f0) * load
    return total


def test_peak_mu_is_the_two_tyres_peak_forces():
    from f1_env.physics.tyre import peak_mu

    ty = dataclasses.replace(
        VehicleParams().tyre, mu=1.9, load_sensitivity=-0.15, nominal_load_n=8000.0
    )
    rng = np.random.default_rng(3)
    fz = rng.uniform(2000.0, 30000.0, 500)
    d = rng.uniform(0.0, 0.45, 500) * fz
    got = np.asarray(peak_mu(jnp.asarray(fz), ty, jnp.asarray(d))) * fz
    ref = _two_tyre_grip(fz, d, 1.9, -0.15, 8000.0)
    np.testing.assert_allclose(got, ref, rtol=1e-5)
    # At the nominal load without transfer: mu; the transfer costs grip; so does load.
    assert float(peak_mu(8000.0, ty)) == pytest.approx(1.9, rel=1e-6)
    assert float(peak_mu(8000.0, ty, 2000.0)) < 1.9
    assert float(peak_mu(16000.0, ty)) == pytest.approx(1.9 * (1 - 0.15), rel=1e-6)
    # The default tyre has no load sensitivity: mu at every load and transfer.
    base = VehicleParams().tyre
    np.testing.assert_array_equal(
        np.asarray(peak_mu(jnp.asarray(fz), base, jnp.asarray(d))), np.float32(base.mu)
    )


def test_load_sensitive_forces_peak_at_the_two_tyre_grip():
    """dynamics.forces with a load-sensitive tyre: the lateral force over slip angle peaks at
    the two-tyre grip of each axle, with the transfer m (vx r) h / track."""
    p = VehicleParams()
    p = dataclasses.replace(
        p,
        tyre=dataclasses.replace(p.tyre, load_sensitivity=-0.2, nominal_load_n=6000.0),
        chassis=dataclasses.replace(p.chassis, track_width_m=1.5, lateral_transfer_front=0.4),
    )
    vx, r = 50.0, 0.6  # a_y = 30 m/s^2
    steer = np.radians(np.linspace(0.0, 12.0, 4001))
    x = jnp.zeros((8,)).at[3].set(vx).at[5].set(r).at[6].set(vx / 0.33)
    fy = np.asarray(
        jax.vmap(lambda dl: dynamics.forces(x, dl + 0.0, 0.0, 0.0, 3, 0.0, p)["fy_front_n"])(
            jnp.asarray(steer, jnp.float32)
        )
    )
    f = dynamics.forces(x, 0.0, 0.0, 0.0, 3, 0.0, p)
    ch = p.chassis
    d_front = 0.4 * ch.mass_kg * vx * r * ch.cog_height_m / 1.5
    ref = _two_tyre_grip(float(f["fz_front_n"]), d_front, p.tyre.mu, -0.2, 6000.0)
    assert float(f["grip_front_n"]) == pytest.approx(ref, rel=1e-5)
    # The steer sweep passes the peak (vy, r fixed): its largest force is the axle's grip.
    assert fy.max() == pytest.approx(ref, rel=1e-4)
    # The transfer costs grip: less than both tyres at the mean load.
    assert ref < _two_tyre_grip(float(f["fz_front_n"]), 0.0, p.tyre.mu, -0.2, 6000.0) - 100.0


def test_tyre_load_sensitivity_is_checked():
    ty = VehicleParams().tyre
    with pytest.raises(ValueError, match="Tyre.load_sensitivity"):
        dataclasses.replace(ty, load_sensitivity=0.1)
    with pytest.raises(ValueError, match="Tyre.nominal_load_n"):
        dataclasses.replace(ty, nominal_load_n=0.0)
    with pytest.raises(ValueError, match="Chassis.lateral_transfer_front"):
        dataclasses.replace(VehicleParams().chassis, lateral_transfer_front=1.5)


# --- the physics' sin, cos and atan (f1_env.physics.mathfn) ---------------------------------


def test_float32_sin_cos_atan_are_as_accurate_as_numpys():
    """Against float64 numpy, over angles a spinning car and slips a locked wheel can reach:
    within 2x numpy's own float32 error (its C library's, correctly rounded: half an ulp)."""
    from f1_env.physics import mathfn

    x = np.linspace(-50.0, 50.0, 400_001).astype(np.float32)
    wide = np.geomspace(1e-6, 1e30, 20_001).astype(np.float32)
    for fn, ref in ((mathfn.sin, np.sin), (mathfn.cos, np.cos), (mathfn.atan, np.arctan)):
        for grid in (x, np.concatenate([-wide, wide]) if fn is mathfn.atan else x):
            got = np.asarray(jax.jit(fn)(grid)).astype(np.float64)
            exact = ref(grid.astype(np.float64))
            own = np.abs(ref(grid).astype(np.float64) - exact).max()
            assert np.abs(got - exact).max() <= max(2.0 * own, 1.5e-7), fn.__name__
    assert float(mathfn.atan(jnp.float32(np.inf))) == pytest.approx(np.pi / 2)
    assert np.isnan(float(mathfn.sin(jnp.float32(np.nan))))


def test_sin_cos_atan_derivatives_are_the_exact_ones():
    from f1_env.physics import mathfn

    x = jnp.linspace(-6.0, 6.0, 101, dtype=jnp.float32)
    g = lambda f: np.asarray(jax.vmap(jax.grad(f))(x))
    np.testing.assert_allclose(g(mathfn.sin), np.cos(np.asarray(x)), atol=2e-7)
    np.testing.assert_allclose(g(mathfn.cos), -np.sin(np.asarray(x)), atol=2e-7)
    np.testing.assert_allclose(g(mathfn.atan), 1.0 / (1.0 + np.asarray(x) ** 2), rtol=1e-6)
    # Second derivatives through the custom rules: (atan)'' = -2x / (1 + x^2)^2.
    h = np.asarray(jax.vmap(jax.grad(jax.grad(mathfn.atan)))(x))
    np.testing.assert_allclose(h, -2 * np.asarray(x) / (1 + np.asarray(x) ** 2) ** 2, atol=1e-6)


def test_float64_sin_cos_atan_are_jax_numpys():
    from f1_env.physics import mathfn

    x = np.linspace(-3.0, 3.0, 13)
    with jax.enable_x64(True):
        for fn, ref in ((mathfn.sin, jnp.sin), (mathfn.cos, jnp.cos), (mathfn.atan, jnp.arctan)):
            xs = jnp.asarray(x, jnp.float64)
            np.testing.assert_array_equal(np.asarray(fn(xs)), np.asarray(ref(xs)))
