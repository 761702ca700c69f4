"""Dynamic bicycle model in track (Frenet) coordinates, and its integrator.

The equations are specified in ``docs/physics.md``; eq. (N) below refers to its numbers.

State (docs/physics.md#state): progress ``s`` along the centreline, lateral offset ``n`` (left +),
heading error ``xi`` (car yaw minus centreline heading), body velocities ``vx, vy``, yaw rate
``r``, rear-axle wheel speed ``omega``, and the lagged longitudinal acceleration that sets the
load transfer (docs/physics.md#axle-loads). Forces follow eqs. (1)-(6):

* slip angles, eq. (1); rear slip ratio, eq. (2);
* Newton-Euler in the body frame, eq. (3);
* axle loads from weight, aero and longitudinal load transfer, eq. (4) + ``m a_x h / L``;
* magic-formula tyres, eq. (5), capped per axle by the friction ellipse, eq. (6);
* front brake force applied at the front contact patch, rear brake and drive torques on the
  rear wheel, whose spin dynamics ``I dw/dt = T_drive - T_brake - F_xr r_w`` close the loop
  (``I`` = wheel inertia + engine inertia x gear ratio^2, the engine being clutched in; across
  a shift's torque cut the engine's inertia is handed from the old ratio to the new one).

The wheel-spin mode is stiff at low speed (its rate grows like ``C_kappa r_w^2 / (I_w v_x)``) and
so is the lateral mode, so the continuous state is integrated with the L-stable, second-order
Rosenbrock method ROS2 (Verwer et al. 1999; docs/physics.md#integrator). ROS2 is second order
for any step matrix, so it uses an analytic block Jacobian of the car on linear tyres
(:func:`step_matrix_blocks`; the method itself is :mod:`f1_env.physics.ros2`): cheap, and
stable from standstill to top speed with substeps of 5 ms.

The track enters as ``td``, any object with ``curvature(s_m)`` [1/m] at progress ``s_m``
(:class:`f1_env.track.data.TrackData`): the physics imports nothing above it.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from f1_env.physics import mathfn, ros2
from f1_env.physics import powertrain as ptm
from f1_env.physics.tyre import friction_ellipse, linear_tyre, magic_formula, peak_mu

# Regularising speeds [m/s] / wheel speed [rad/s] for the low-speed limit of eqs. (1)-(2) and
# for the sign of the brake torques (smooth, so the Jacobian stays informative).
V_LOW_MPS = 1.0
V_BRAKE_MPS = 0.5
OMEGA_BRAKE_RADPS = 1.0
MIN_AXLE_LOAD_N = 50.0

STATE_FIELDS = (
    "s_m",
    "n_m",
    "heading_error_rad",
    "vx_mps",
    "vy_mps",
    "yaw_rate_radps",
    "omega_rear_radps",
    "ax_lag_mps2",
)
NUM_CONTINUOUS = len(STATE_FIELDS)

ROS2_STAGE = ros2.STAGE
"""The name (``jax.ad_checkpoint.checkpoint_name``, the identity) of the values of a ROS2 step
that every later stage reads: :func:`f1_env.physics.ros2.step`'s right-hand side and its two
stages."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class VehicleState:
    """Everything that evolves in time for one car. Scalars (or batches under ``vmap``)."""

    s_m: jax.Array  # progress along the centreline [m], keeps counting over laps
    n_m: jax.Array  # lateral offset from the centreline [m], left positive
    heading_error_rad: jax.Array  # yaw minus centreline heading [rad]
    vx_mps: jax.Array  # body longitudinal velocity [m/s]
    vy_mps: jax.Array  # body lateral velocity [m/s], left positive
    yaw_rate_radps: jax.Array  # [rad/s], counter-clockwise positive
    omega_rear_radps: jax.Array  # rear-axle wheel speed [rad/s]
    ax_lag_mps2: jax.Array  # lagged longitudinal acceleration for the load transfer [m/s^2]
    steer_rad: jax.Array  # road-wheel steer angle (after the rate limit) [rad]
    gear: jax.Array  # int32, 0 = 1st gear: the gear selected
    shift_timer_s: jax.Array  # time to the end of a shift's torque cut [s] (0: none)
    shift_from_gear: jax.Array  # int32: the gear a shift in progress started from

    def vector(self):
        return jnp.stack([getattr(self, f) for f in STATE_FIELDS])

    def with_vector(self, x):
        return dataclasses.replace(self, **{f: x[i] for i, f in enumerate(STATE_FIELDS)})


def initial_state(
    speed_mps, params, *, s_m=0.0, n_m=0.0, heading_error_rad=0.0, dtype=None
) -> VehicleState:
    """A car rolling straight at ``speed_mps`` (wheels rolling freely) in a gear that suits it."""
    dtype = dtype or jnp.asarray(0.0).dtype
    f = lambda x: jnp.asarray(x, dtype)
    pt = params.powertrain
    omega = f(speed_mps) / pt.wheel_radius_m
    rpm = omega * pt.gear_ratios * ptm.RPM_PER_RADPS
    # The lowest gear whose engine speed is under the upshift point: where the box settles
    # when accelerating through this speed.
    gear = jnp.minimum(jnp.sum(rpm >= pt.upshift_rpm), pt.gear_ratios.shape[-1] - 1)
    return VehicleState(
        s_m=f(s_m),
        n_m=f(n_m),
        heading_error_rad=f(heading_error_rad),
        vx_mps=f(speed_mps),
        vy_mps=f(0.0),
        yaw_rate_radps=f(0.0),
        omega_rear_radps=omega,
        ax_lag_mps2=f(0.0),
        steer_rad=f(0.0),
        gear=gear.astype(jnp.int32),
        shift_timer_s=f(0.0),
        shift_from_gear=gear.astype(jnp.int32),
    )


def axle_loads_n(vx_mps, ax_mps2, params, drs=None):
    """Eq. (4) plus the quasi-static longitudinal load transfer: (front, rear) loads [N].

    ``drs`` in [0, 1] (None: closed): how far the DRS flap is open; open, it takes
    ``drs_downforce_loss`` of the downforce off the rear axle (docs/physics.md#drs)."""
    ch, ae = params.chassis, params.aero
    wheelbase = ch.cog_to_front_m + ch.cog_to_rear_m
    weight = ch.mass_kg * ch.gravity_mps2
    downforce = 0.5 * ae.air_density_kgpm3 * ae.downforce_area_m2 * vx_mps * vx_mps
    transfer = ch.mass_kg * ax_mps2 * ch.cog_height_m / wheelbase
    rear_share = 1.0 - ae.balance_front
    if drs is not None:
        rear_share = rear_share - drs * ae.drs_downforce_loss
    front = weight * ch.cog_to_rear_m / wheelbase + ae.balance_front * downforce - transfer
    rear = weight * ch.cog_to_front_m / wheelbase + rear_share * downforce + transfer
    return front, rear


def lateral_transfer_n(ay_mps2, params):
    """Lateral load transfer (front, rear) [N] at lateral acceleration ``ay_mps2``: the load
    ``m a_y h / track`` moves to the outer tyres, ``lateral_transfer_front`` of it on the front
    axle. The bicycle's axle keeps its total load; the transfer matters only through the
    load-sensitive peak friction (:func:`f1_env.physics.tyre.peak_mu`)."""
    ch = params.chassis
    total = ch.mass_kg * ay_mps2 * ch.cog_height_m / ch.track_width_m
    return ch.lateral_transfer_front * total, (1.0 - ch.lateral_transfer_front) * total


def drag_n(vx_mps, params, drs=None):
    """Aerodynamic drag [N]; ``drs`` as in :func:`axle_loads_n` (open: ``drs_drag_reduction``
    less)."""
    ae = params.aero
    area = ae.drag_area_m2 if drs is None else ae.drag_area_m2 * (1.0 - drs * ae.drs_drag_reduction)
    return 0.5 * ae.air_density_kgpm3 * area * vx_mps * jnp.abs(vx_mps)


DRS_SHUT_BRAKE = 0.05  # brake pedal from which the DRS flap is shut [0-1]


def drs_open(td, s_m, brake):
    """How far the DRS flap is open at progress ``s_m``: the track's DRS zone there (0-1, see
    :func:`f1_env.track.data.drs_zone`) while the brake pedal is released, shut once the pedal
    reaches ``DRS_SHUT_BRAKE`` (the rules close it when the driver brakes), with a smoothstep
    between (C1, for the minimum-time lap's solver). None when the track has no DRS zones
    (the flap stays shut)."""
    zone = getattr(td, "drs_zone", None)
    if zone is None:
        return None
    z = zone(s_m)
    if z is None:
        return None
    return z * (1.0 - mathfn.smoothstep(brake / DRS_SHUT_BRAKE))


def forces(
    x,
    steer_rad,
    throttle,
    brake,
    gear,
    in_shift,
    params,
    *,
    unsaturated=False,
    drs=None,
    deploy=None,
):
    """Tyre and body forces for the continuous state vector ``x`` (order of STATE_FIELDS).

    Returns a dict of named quantities (loads, slips, axle forces, body accelerations).
    ``unsaturated=True`` swaps eqs. (5)-(6) for linear tyres (the integrator's step matrix).
    ``drs``: how far the DRS flap is open (:func:`drs_open`; None: shut). ``deploy``: the
    MGU-K's share of its power (None: the throttle).
    """
    tyre = linear_tyre if unsaturated else magic_formula
    _, n, xi, vx, vy, r, omega, ax_lag = (x[i] for i in range(NUM_CONTINUOUS))
    ch, ty, pt = params.chassis, params.tyre, params.powertrain
    a, b = ch.cog_to_front_m, ch.cog_to_rear_m

    fz_f, fz_r = axle_loads_n(vx, ax_lag, params, drs)
    fz_f = jnp.maximum(fz_f, MIN_AXLE_LOAD_N)
    fz_r = jnp.maximum(fz_r, MIN_AXLE_LOAD_N)

    vx_den = jnp.sqrt(vx * vx + V_LOW_MPS * V_LOW_MPS)
    alpha_f = steer_rad - mathfn.atan((vy + a * r) / vx_den)  # eq. (1)
    alpha_r = -mathfn.atan((vy - b * r) / vx_den)
    kappa_r = (omega * pt.wheel_radius_m - vx) / vx_den  # eq. (2)

    t_brake_f, t_brake_r = ptm.brake_torques_nm(brake, params.brakes)
    fx_f_raw = -t_brake_f / pt.wheel_radius_m * jnp.tanh(vx / V_BRAKE_MPS)
    # The lateral load transfer follows the centripetal acceleration vx r (steady cornering).
    d_f, d_r = lateral_transfer_n(vx * r, params)
    mu_f, mu_r = peak_mu(fz_f, ty, d_f), peak_mu(fz_r, ty, d_r)
    fy_f_raw = tyre(alpha_f, fz_f, mu_f, ty.b_lat, ty.c_lat, ty.e_lat)
    fx_r_raw = tyre(kappa_r, fz_r, mu_r, ty.b_long, ty.c_long, ty.e_long)
    fy_r_raw = tyre(alpha_r, fz_r, mu_r, ty.b_lat, ty.c_lat, ty.e_lat)
    if unsaturated:
        fx_f, fy_f, fx_r, fy_r = fx_f_raw, fy_f_raw, fx_r_raw, fy_r_raw
    else:
        fx_f, fy_f = friction_ellipse(fx_f_raw, fy_f_raw, fz_f, mu_f)  # eq. (6)
        fx_r, fy_r = friction_ellipse(fx_r_raw, fy_r_raw, fz_r, mu_r)

    cd, sd = mathfn.cos(steer_rad), mathfn.sin(steer_rad)
    drag = drag_n(vx, params, drs)
    fx_body = fx_f * cd - fy_f * sd + fx_r - drag  # eq. (3)
    fy_body = fx_f * sd + fy_f * cd + fy_r
    mz = a * (fx_f * sd + fy_f * cd) - b * fy_r

    t_drive = ptm.drive_torque_nm(omega, gear, throttle, in_shift, pt, deploy)
    return dict(
        fz_front_n=fz_f,
        fz_rear_n=fz_r,
        alpha_front_rad=alpha_f,
        alpha_rear_rad=alpha_r,
        slip_ratio_rear=kappa_r,
        fx_front_n=fx_f,
        fy_front_n=fy_f,
        fx_rear_n=fx_r,
        fy_rear_n=fy_r,
        drag_n=drag,
        drive_torque_nm=t_drive,
        brake_torque_rear_nm=t_brake_r,
        ax_mps2=fx_body / ch.mass_kg,
        ay_mps2=fy_body / ch.mass_kg,
        mz_nm=mz,
        # Before the friction ellipse: the demand that eq. (6) caps (the minimum-time lap keeps
        # it within the ellipse, f1_env.ocp).
        fx_front_raw_n=fx_f_raw,
        fy_front_raw_n=fy_f_raw,
        fx_rear_raw_n=fx_r_raw,
        fy_rear_raw_n=fy_r_raw,
        # The friction ellipses' radii, mu(Fz) Fz (tyre.peak_mu).
        grip_front_n=mu_f * fz_f,
        grip_rear_n=mu_r * fz_r,
    )


def rotating_inertia_kgm2(gear, params, inertia_ratio2=None):
    """Inertia of the rear axle [kg m^2]: the wheels, and the engine through ``gear`` (or the
    squared ratio ``inertia_ratio2``, a shift handing it over: :func:`powertrain.shift_state`)."""
    pt = params.powertrain
    if inertia_ratio2 is None:
        inertia_ratio2 = jnp.asarray(pt.gear_ratios)[gear] ** 2
    return pt.rear_wheel_inertia_kgm2 + pt.engine_inertia_kgm2 * inertia_ratio2


def derivative_terms(
    x,
    steer_rad,
    throttle,
    brake,
    gear,
    in_shift,
    params,
    td,
    *,
    inertia_ratio2=None,
    unsaturated=False,
    deploy=None,
):
    """Time derivative of the continuous state (eq. (3), wheel spin, Frenet kinematics), as a
    tuple in the order of ``STATE_FIELDS`` (``x`` may be a tuple too); :func:`derivatives`
    stacks it.

    The engine drives through ``gear``, its torque cut by a shift's ``in_shift`` (the cut's mean
    depth over a substep); its inertia reaches the wheels through ``gear`` or, during a shift,
    ``inertia_ratio2`` (:func:`f1_env.physics.powertrain.shift_state`). The MGU-K deploys ``deploy``
    of its power (None: with the throttle); the DRS flap opens in the track's DRS zones
    (:func:`drs_open`)."""
    s, n, xi, vx, vy, r, omega, ax_lag = (x[i] for i in range(NUM_CONTINUOUS))
    kappa = td.curvature(s)
    f = forces(
        x,
        steer_rad,
        throttle,
        brake,
        gear,
        in_shift,
        params,
        unsaturated=unsaturated,
        drs=drs_open(td, s, brake),
        deploy=deploy,
    )
    ch, pt = params.chassis, params.powertrain

    dvx = f["ax_mps2"] + vy * r
    dvy = f["ay_mps2"] - vx * r
    dr = f["mz_nm"] / ch.yaw_inertia_kgm2
    brake_r = f["brake_torque_rear_nm"] * jnp.tanh(omega / OMEGA_BRAKE_RADPS)
    inertia = rotating_inertia_kgm2(gear, params, inertia_ratio2)
    domega = (f["drive_torque_nm"] - brake_r - f["fx_rear_n"] * pt.wheel_radius_m) / inertia
    dax = (f["ax_mps2"] - ax_lag) / ch.load_transfer_lag_s

    # Curvilinear kinematics: progress, offset and heading error relative to the centreline.
    cos_xi, sin_xi = mathfn.cos(xi), mathfn.sin(xi)
    ds = (vx * cos_xi - vy * sin_xi) / jnp.maximum(1.0 - n * kappa, 0.05)
    dn = vx * sin_xi + vy * cos_xi
    dxi = r - kappa * ds
    return ds, dn, dxi, dvx, dvy, dr, domega, dax


def derivatives(*args, **kwargs):
    """Time derivative of the continuous state vector ``x`` (order of ``STATE_FIELDS``):
    :func:`derivative_terms` (same arguments) as one array."""
    return jnp.stack(derivative_terms(*args, **kwargs))


_LONG = (3, 6, 7)  # vx, omega, ax_lag: the wheel-spin and load-transfer loop
_LAT = (4, 5)  # vy, yaw rate: the tyre-slip loop of the chassis


def step_matrix_entries(x, steer_rad, brake, gear, params, *, in_shift=0.0, inertia_ratio2=None):
    """Jacobian blocks of the car on linear (unsaturated) tyres: (3x3 over vx, omega, a_x;
    2x2 over vy, r), as nested tuples of rows (:func:`step_matrix_blocks`: as arrays).
    Analytic; the weak couplings between the blocks are left out.

    These carry the stiff modes (wheel spin, tyre slip at low speed, load-transfer lag) at
    every state, also past the tyre peak and on the friction ellipse, where the exact
    Jacobian loses them while a substep can still swing back into them.
    """
    _, _, _, vx, vy, r, omega, ax_lag = (x[i] for i in range(NUM_CONTINUOUS))
    ch, ty, pt, ae = params.chassis, params.tyre, params.powertrain, params.aero
    m, a, b = ch.mass_kg, ch.cog_to_front_m, ch.cog_to_rear_m
    wheelbase = a + b
    rw = pt.wheel_radius_m
    fz_f, fz_r = axle_loads_n(vx, ax_lag, params)
    fz_f = jnp.maximum(fz_f, MIN_AXLE_LOAD_N)
    fz_r = jnp.maximum(fz_r, MIN_AXLE_LOAD_N)
    vxd = jnp.sqrt(vx * vx + V_LOW_MPS * V_LOW_MPS)

    # Longitudinal: F_xr = C_x kappa with kappa = (omega r_w - vx) / vxd.
    # The load-sensitive peak friction at the current loads; its slope in Fz is left out.
    mu_f, mu_r = peak_mu(fz_f, ty), peak_mu(fz_r, ty)
    slope_x = ty.b_long * ty.c_long * mu_r
    cx = slope_x * fz_r
    kappa = (omega * rw - vx) / vxd
    dk_dw = rw / vxd
    dk_dvx = -(1.0 + kappa * vx / vxd) / vxd
    dfz_r_dvx = (1.0 - ae.balance_front) * ae.air_density_kgpm3 * ae.downforce_area_m2 * vx
    dfx_dw = cx * dk_dw
    dfx_dvx = cx * dk_dvx + slope_x * kappa * dfz_r_dvx
    dfx_dax = slope_x * kappa * m * ch.cog_height_m / wheelbase
    t_brake_f, t_brake_r = ptm.brake_torques_nm(brake, params.brakes)
    sech2 = lambda z: 1.0 - jnp.tanh(z) ** 2
    dfxf_dvx = -t_brake_f / rw * sech2(vx / V_BRAKE_MPS) / V_BRAKE_MPS * mathfn.cos(steer_rad)
    ddrag_dvx = ae.air_density_kgpm3 * ae.drag_area_m2 * jnp.abs(vx)
    inertia = rotating_inertia_kgm2(gear, params, inertia_ratio2)
    _, dt_dw = jax.jvp(
        lambda w: ptm.drive_torque_nm(w, gear, 1.0, in_shift, pt), (omega,), (jnp.ones_like(omega),)
    )
    dbrake_dw = t_brake_r * sech2(omega / OMEGA_BRAKE_RADPS) / OMEGA_BRAKE_RADPS
    tau = ch.load_transfer_lag_s
    row_vx = ((dfxf_dvx + dfx_dvx - ddrag_dvx) / m, dfx_dw / m, dfx_dax / m)
    row_w = tuple(
        t / inertia
        for t in (-rw * dfx_dvx, jnp.minimum(dt_dw, 0.0) - dbrake_dw - rw * dfx_dw, -rw * dfx_dax)
    )
    row_ax = (row_vx[0] / tau, row_vx[1] / tau, row_vx[2] / tau - 1.0 / tau)
    long = (row_vx, row_w, row_ax)

    # Lateral: F_y = C alpha, eq. (1) linearised in vy and r.
    slope_y = ty.b_lat * ty.c_lat
    cf = slope_y * mu_f * fz_f * mathfn.cos(steer_rad)
    cr = slope_y * mu_r * fz_r
    uf = (vy + a * r) / vxd
    ur = (vy - b * r) / vxd
    gf = 1.0 / (1.0 + uf * uf) / vxd
    gr = 1.0 / (1.0 + ur * ur) / vxd
    lat = (
        (-(cf * gf + cr * gr) / m, (-cf * a * gf + cr * b * gr) / m - vx),
        (
            (-a * cf * gf + b * cr * gr) / ch.yaw_inertia_kgm2,
            (-a * a * cf * gf - b * b * cr * gr) / ch.yaw_inertia_kgm2,
        ),
    )
    return long, lat


def step_matrix_blocks(x, steer_rad, brake, gear, params, *, in_shift=0.0, inertia_ratio2=None):
    """:func:`step_matrix_entries` as arrays: (3x3 over vx, omega, a_x; 2x2 over vy, r)."""
    long, lat = step_matrix_entries(
        x, steer_rad, brake, gear, params, in_shift=in_shift, inertia_ratio2=inertia_ratio2
    )
    return jnp.stack([jnp.stack(row) for row in long]), jnp.stack([jnp.stack(row) for row in lat])


def substep(state: VehicleState, steer_cmd_rad, throttle, brake, params, td, dt_s):
    """Advance one physics substep: steering actuator, continuous state, gearbox."""
    st = params.steering
    steer_cmd = jnp.clip(steer_cmd_rad, -st.max_angle_rad, st.max_angle_rad)
    max_move = st.max_rate_radps * dt_s
    steer = state.steer_rad + jnp.clip(steer_cmd - state.steer_rad, -max_move, max_move)
    gear, in_shift, ratio2 = ptm.shift_state(
        state.gear, state.shift_from_gear, state.shift_timer_s, dt_s, params.powertrain
    )

    fun = lambda x: derivative_terms(
        x, steer, throttle, brake, gear, in_shift, params, td, inertia_ratio2=ratio2
    )
    x0 = tuple(getattr(state, f) for f in STATE_FIELDS)
    x = ros2.step(
        fun,
        x0,
        dt_s,
        step_matrix_entries(
            x0, steer, brake, gear, params, in_shift=in_shift, inertia_ratio2=ratio2
        ),
        (_LONG, _LAT),
    )
    gear, from_gear, timer = ptm.gearbox_update(
        state.gear, state.shift_from_gear, state.shift_timer_s, x0[3], x[3], dt_s, params.powertrain
    )
    return dataclasses.replace(
        state.with_vector(x),
        steer_rad=steer,
        gear=gear,
        shift_from_gear=from_gear,
        shift_timer_s=timer,
    )


def advance(state: VehicleState, steer_cmd_rad, throttle, brake, params, td, dt_s, num_substeps):
    """Hold the controls for ``num_substeps`` substeps of ``dt_s`` (``lax.scan``)."""

    def body(st, _):
        return substep(st, steer_cmd_rad, throttle, brake, params, td, dt_s), None

    state, _ = jax.lax.scan(body, state, None, length=num_substeps)
    return state


def slip_ratio(omega_radps, vx_mps, wheel_radius_m):
    """Slip ratio, eq. (2), of a wheel turning at ``omega_radps`` on a car at ``vx_mps`` (with
    the low-speed regularisation of :func:`forces`)."""
    return (omega_radps * wheel_radius_m - vx_mps) / jnp.sqrt(
        vx_mps * vx_mps + V_LOW_MPS * V_LOW_MPS
    )


def slip_ratio_rear(state: VehicleState, params):
    """Rear slip ratio, eq. (2) (with the low-speed regularisation of :func:`forces`)."""
    return slip_ratio(state.omega_rear_radps, state.vx_mps, params.powertrain.wheel_radius_m)


def engaged_gear(state: VehicleState, params):
    """The gear the engine drives through now: a shift's old gear until its cut is at full
    depth, then the gear selected."""
    return ptm.drive_gear(state.gear, state.shift_from_gear, state.shift_timer_s, params.powertrain)


def engine_speed_rpm(state: VehicleState, params):
    """Engine speed [rpm]: the rear wheel's through the engaged gear, or idle while the clutch
    slips."""
    pt = params.powertrain
    rpm = ptm.engine_rpm(state.omega_rear_radps, engaged_gear(state, params), pt)
    return jnp.maximum(rpm, pt.idle_rpm)


def outputs(state: VehicleState, throttle, brake, params, td):
    """Telemetry at ``state`` for the given pedals: forces, accelerations, rpm, slip."""
    pt = params.powertrain
    # The depth of the torque cut at this instant.
    in_shift = ptm.torque_cut(pt.shift_time_s + pt.shift_ramp_s - state.shift_timer_s, pt)
    in_shift = jnp.where(state.shift_timer_s > 0.0, in_shift, 0.0)
    kappa = td.curvature(state.s_m)
    drs = drs_open(td, state.s_m, brake)
    f = forces(
        state.vector(),
        state.steer_rad,
        throttle,
        brake,
        engaged_gear(state, params),
        in_shift,
        params,
        drs=drs,
    )
    f["drs_open"] = jnp.zeros_like(kappa) if drs is None else drs
    f["engine_rpm"] = engine_speed_rpm(state, params)
    f["curvature_1pm"] = kappa
    f["speed_mps"] = jnp.hypot(state.vx_mps, state.vy_mps)
    return f
