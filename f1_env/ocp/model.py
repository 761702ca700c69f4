"""The equations the OCP uses: the environment's dynamics re-parametrised by distance, and
the point-mass comparison car. Also the OCP's constants (models, mesh, collocation tableau)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.physics import dynamics
from f1_env.physics import powertrain as ptm
from f1_env.physics.params import VehicleParams
from f1_env.physics.tyre import axles_grip_n
from f1_env.track import data as trackdata
from f1_env.track.data import TrackData

MODELS = ("axle", "point_mass")
CACHE_VERSION = {"axle": 14, "point_mass": 8}  # bump when a formulation changes
# Default mesh spacing [m] per model: the point mass's controls are piecewise constant (its
# lap time converges to first order in the spacing), so it needs a finer mesh than the axle
# model (whose pedals and steer are states) to be within 0.1 % of the mesh halved.
DEFAULT_DS_M = {"axle": 5.0, "point_mass": 2.5}
REG_WEIGHT = 1e-4  # [s/m] control-rate regularisation (see _regulariser)

# Radau IIA, 2 stages (Butcher tableau).
RADAU_A = np.array([[5.0 / 12.0, -1.0 / 12.0], [3.0 / 4.0, 1.0 / 4.0]])
RADAU_B = np.array([3.0 / 4.0, 1.0 / 4.0])
RADAU_C = np.array([1.0 / 3.0, 1.0])
NUM_STAGES = 2

PHYSICS_HZ = 200.0  # rate of the gear-schedule simulation (the environment's physics rate)
GRIP_MARGIN = 1e-4  # default: the OCP's tyres use at most (1 - this) of the friction ellipse
REV_MARGIN_RPM = 10.0  # the engine stays this far below full cut of the rev limiter
PEDAL_RATE_MAX_1PS = 50.0  # throttle and brake: full travel in 20 ms (a 50 Hz control step)

BICYCLE_STATES = (
    "n_m",
    "heading_error_rad",
    "vx_mps",
    "vy_mps",
    "yaw_rate_radps",
    "omega_rear_radps",
    "ax_lag_mps2",
    "steer_rad",
    "throttle",
    "brake",
)
BICYCLE_CONTROLS = ("steer_rate_radps", "throttle_rate_1ps", "brake_rate_1ps")
# A car with an MGU-K (``powertrain.mguk_power_w > 0``) has a fourth control: the share of the
# MGU-K's power it deploys, in [0, 1], within its energy per lap.
DEPLOY_CONTROL = "mguk_deploy"
DEPLOY_REG_WEIGHT = 1e-6  # [s/m] on deploy^2: keeps it unique where the energy does not bind


def has_mguk(params: VehicleParams) -> bool:
    """Whether the OCP gives the car a deployment control (an MGU-K with power)."""
    return float(np.asarray(params.powertrain.mguk_power_w)) > 0.0


POINT_MASS_STATES = ("n_m", "heading_error_rad", "speed_mps")
POINT_MASS_CONTROLS = ("accel_tangential_mps2", "accel_normal_mps2")


def time_derivatives(y, u, s_m, gear, in_shift, params: VehicleParams, td: TrackData):
    """d y / dt of the OCP state ``y`` (10, ``BICYCLE_STATES``) under the controls ``u`` (3,
    or 4 with an MGU-K) at progress ``s_m``.

    Exactly :func:`f1_env.physics.dynamics.derivatives` for the continuous state (with the steer
    angle, throttle and brake held in ``y``), plus the rates of steer, throttle and brake (the first
    three controls); a fourth control is the MGU-K's deployment. Returns
    ``(dy_dt (10,), s_dot [m/s])``.
    """
    x = jnp.concatenate([jnp.reshape(s_m, (1,)).astype(y.dtype), y[:7]])
    deploy = u[3] if u.shape[0] > 3 else None
    dx = dynamics.derivatives(x, y[7], y[8], y[9], gear, in_shift, params, td, deploy=deploy)
    return jnp.concatenate([dx[1:], u[:3]]), dx[0]


# Width of the smooth max(., 0) in store_power_w: 1.7 % of the MGU-K's 120 kW. 500 W made the
# energy row so sharp that IPOPT wandered when the energy bound bound (a 1.1 km sector at 0.5 MJ:
# 500 iterations without converging, 132 at 2 kW); it counts 1 kW where nothing is drawn.
STORE_POWER_SMOOTHING_W = 2000.0


def store_power_w(y, u, gear, in_shift, params: VehicleParams):
    """Power [W] the MGU-K draws from the energy store at the OCP state ``y`` with deployment
    ``u[3]``: what it delivers (its torque x the engine speed, less a shift's cut) beyond what
    the MGU-K gets from the MGU-H directly (``mguh_recovery`` x the ICE's power), never below
    zero (a smooth max, ``STORE_POWER_SMOOTHING_W`` wide, which counts half of that width
    where the two are equal: the MGU-H's surplus charges the store, and what the store then
    gives the MGU-K is still counted)."""
    pt = params.powertrain
    rpm = ptm.engine_rpm(y[5], gear, pt)
    omega = jnp.maximum(rpm, pt.idle_rpm) / ptm.RPM_PER_RADPS
    cut = 1.0 - in_shift
    mguk = ptm.mguk_torque_nm(rpm, u[3], pt) * omega * cut
    mguh = pt.mguh_recovery * ptm.engine_torque_nm(rpm, y[8], pt) * omega * cut
    x = mguk - mguh
    eps = STORE_POWER_SMOOTHING_W
    return 0.5 * (x + jnp.sqrt(x * x + eps * eps))


def spatial_derivatives(y, u, s_m, gear, in_shift, params: VehicleParams, td: TrackData):
    """d y / ds = (d y / dt) / s_dot: the right-hand side the collocation integrates.

    Returns ``(dy_ds (8,), s_dot [m/s])``.
    """
    dy_dt, s_dot = time_derivatives(y, u, s_m, gear, in_shift, params, td)
    return dy_dt / s_dot, s_dot


def _point_mass_spatial(y, u, s_m, params: VehicleParams, td: TrackData):
    n, chi, v = y[0], y[1], y[2]
    kappa = trackdata.curvature(td, s_m)
    s_dot = v * jnp.cos(chi) / jnp.maximum(1.0 - n * kappa, 0.05)
    drs = td.drs_zone(s_m)  # open in the zones (the point mass has no brake pedal)
    dv = u[0] - dynamics.drag_n(v, params, drs) / params.chassis.mass_kg
    dchi = u[1] / jnp.maximum(v, 1.0) - kappa * s_dot
    dn = v * jnp.sin(chi)
    return jnp.stack([dn, dchi, dv]) / s_dot, s_dot


def engine_envelope_n(v_mps, params: VehicleParams, smoothing_n: float = 100.0):
    """Full-throttle force at the road [N] in the best gear at ``v_mps``: a smooth maximum
    (log-sum-exp, ``smoothing_n`` wide) over the gears of
    :func:`f1_env.physics.powertrain.wheel_force_curve_n`. The point mass's engine limit: the
    scheduled gear's force (:func:`f1_env.reference.qss.traction_force_n`) jumps at every shift
    point, which an interior-point method cannot step across."""
    pt = params.powertrain
    gears = jnp.arange(pt.gear_ratios.shape[-1])
    forces = jax.vmap(lambda g: ptm.wheel_force_curve_n(v_mps, g, pt))(gears)
    return smoothing_n * jax.scipy.special.logsumexp(forces / smoothing_n)


def _point_mass_path(y, u, params: VehicleParams, drs=None):
    """Path constraints of the point mass (<= 0): friction circle and engine force."""
    v = y[2]
    m = params.chassis.mass_kg
    fz_f, fz_r = dynamics.axle_loads_n(v, 0.0, params, drs)
    grip = axles_grip_n(fz_f, fz_r, params.tyre) / m
    circle = (u[0] * u[0] + u[1] * u[1]) / (grip * grip) - 1.0
    engine = (m * u[0] - engine_envelope_n(v, params)) / (m * 10.0)
    return jnp.stack([circle, engine])
