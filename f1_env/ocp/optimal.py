"""Minimum-time lap: direct collocation in the spatial domain, solved with IPOPT.

The optimal-control problem (OCP) is posed in progress ``s`` along the centreline:

    minimise  T = int_0^L ds / s_dot(y, s)     subject to   dy/ds = f(y, u, s) / s_dot(y, s)

where ``f`` is the environment's own time derivative :func:`f1_env.dynamics.derivatives` (not a
copy of it) and ``s_dot = (vx cos xi - vy sin xi) / (1 - n kappa)`` its first component.

* **State** ``y`` (10, ``BICYCLE_STATES``): lateral offset ``n``, heading error ``xi``, ``vx``,
  ``vy``, yaw rate, rear wheel speed, load-transfer lag state (the environment's continuous state
  without ``s``), then the road-wheel steer angle, throttle and brake. The steer angle is a state
  because the environment's actuator is rate-limited: its rate is bounded by
  ``steering.max_rate_radps`` and the angle by ``steering.max_angle_rad`` -- the actuator of
  :func:`f1_env.dynamics.substep`. Throttle and brake in [0, 1] are states too, with rates up to
  ``PEDAL_RATE_MAX_1PS`` (full travel in one 50 Hz control step), so that the pedals are
  continuous and a small penalty on the rates (``REG_WEIGHT``) makes them unique where the time
  does not care; the penalty is left out of the reported lap time.
* **Controls** ``u`` (3), piecewise constant per mesh interval: the rates of steer [rad/s],
  throttle and brake [1/s].
* **Tyres** inside the friction ellipse: the demand of each axle *before* eq. (6) caps it
  (:func:`ellipse_utilisation`) is at most ``(1 - grip_margin)^2`` at every collocation point.
  This loses no grip (any capped force is reached with a demand on the ellipse) and keeps IPOPT
  off the kink of the cap, where it otherwise stalls; the dynamics are still
  :func:`f1_env.dynamics.derivatives` with the cap in place.
* **Engine speed** short of the rev limiter's full cut (``rev_limit_rpm + rev_limit_band_rpm -
  REV_MARGIN_RPM``) in the scheduled gear: past it the torque is zero and has no gradient, and
  IPOPT stalls there when a schedule from a slower lap holds a low gear. The limiter's ramp
  (which the environment's car reaches under wheelspin) stays usable.
* **Gear**: the environment's gearbox is a state machine (up at ``upshift_rpm``, down at
  ``downshift_rpm``, a torque cut per shift), not a decision. The OCP holds a *fixed gear
  schedule along s*: the environment's own :func:`f1_env.powertrain.gearbox_update` run at the
  physics rate along the speed-time profile of the previous iterate (first the point-mass QSS
  profile, which is faster in the corners). Each mesh interval carries the gear the engine
  drives through at each collocation point and the mean depth of the torque cut over it
  (``in_shift`` of ``derivatives``, which scales the drive torque by ``1 - in_shift``; the
  engine's inertia is taken through the collocation point's gear). The OCP is re-solved,
  warm-started, until the schedule of its own solution no longer changes (at most
  ``gear_iterations`` solves; whether it got there is ``options["gear_schedule_consistent"]``).
  A schedule from a slower lap can hold a gear into the rev limiter, where IPOPT may stall: the
  stalled iterate's schedule is then tried instead.
* **Track width**: ``-(w_right - edge_margin) <= n <= w_left - edge_margin`` at every collocation
  point (``edge_margin_m`` = half the car's width: the whole car stays on track).
* **Start**: the environment's start (:func:`f1_env.core.reset`): ``s = 0`` on the centreline,
  straight, free-rolling wheels, at the track's start speed (open tracks) or the QSS reference
  speed at ``s = 0`` (closed tracks, a flying lap). The end state is free.

Discretisation: 2-stage Radau IIA collocation (Hairer & Wanner, *Solving ODEs II*, IV.5; order
3, L-stable and stiffly accurate), because the wheel-spin and load-transfer modes are stiff:
their spatial rate reaches ~20 / m at low speed, ~100 per 5 m interval. The objective uses the
same quadrature (weights b = (3/4, 1/4) at c = (1/3, 1)).

The NLP goes to IPOPT (MUMPS) through CasADi callbacks (``grad_f``, ``jac_g``, ``hess_lag``),
with every value and derivative from JAX in float64 (``jax.enable_x64`` for the solve only):
per collocation point ``jax.jacfwd`` and ``jax.hessian`` of ``[dy/ds, 1/s_dot, path
constraints]``, batched with ``vmap`` in fixed chunks of ``_BATCH`` points (one compile per model
for every mesh and track), assembled here into block-sparse interval blocks. The defects are
linear in an interval's start state, so the exact Hessian of the Lagrangian is block diagonal in
the intervals' own variables.

Replay (:func:`resimulate`): at the limit the car is laterally unstable, so replaying the
OCP's controls open-loop through the environment's physics follows the OCP's line and clock
closely through the first corner and then drifts off the line. With ``tracking``, a
time-varying LQR on the environment's linearised substep adds small corrections to the same
controls and holds the car on the OCP's line and clock over the whole lap.

``model="point_mass"`` is the comparison variant (the counterpart of ``qss`` ``point_mass``):
state ``(n, chi, v)`` with ``chi`` the heading error of the velocity, controls the tyre
acceleration ``(a_t, a_n)`` along and normal to the path, within one friction circle of radius
``mu (m g + downforce) / m`` and with ``m a_t`` at most the engine force in the best gear
(:func:`engine_envelope_n`; no shift interrupts); drag as in the bicycle.

Results are cached on disk (:func:`cache_dir`), keyed by a hash of the track arrays, the
parameters, the model and the mesh options.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.physics import dynamics
from f1_env.physics import powertrain as ptm
from f1_env.physics.params import VehicleParams
from f1_env.reference import qss
from f1_env.track import data as trackdata
from f1_env.track.data import TrackData
from f1_env.track.geometry import Track
from f1_env.util import progress
from f1_env.util.atomic import replacing

__all__ = ["DEFAULT_DS_M", "MODELS", "OptimalLap", "TrackingWeights", "cache_dir", "min_time_lap", "resimulate",
           "spatial_derivatives", "time_derivatives"]

MODELS = ("axle", "point_mass")
CACHE_VERSION = {"axle": 4, "point_mass": 2}  # bump when a formulation changes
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

BICYCLE_STATES = ("n_m", "heading_error_rad", "vx_mps", "vy_mps", "yaw_rate_radps",
                  "omega_rear_radps", "ax_lag_mps2", "steer_rad", "throttle", "brake")
BICYCLE_CONTROLS = ("steer_rate_radps", "throttle_rate_1ps", "brake_rate_1ps")
POINT_MASS_STATES = ("n_m", "heading_error_rad", "speed_mps")
POINT_MASS_CONTROLS = ("accel_tangential_mps2", "accel_normal_mps2")


# ----------------------------------------------------------------------------------------------
# The dynamics the OCP uses (the environment's, re-parametrised by s)
# ----------------------------------------------------------------------------------------------


def time_derivatives(y, u, s_m, gear, in_shift, params: VehicleParams, td: TrackData):
    """d y / dt of the OCP state ``y`` (10, ``BICYCLE_STATES``) under the rates ``u`` (3) at
    progress ``s_m``.

    Exactly :func:`f1_env.dynamics.derivatives` for the continuous state (with the steer angle,
    throttle and brake held in ``y``), plus the rates of steer, throttle and brake (the
    controls). Returns ``(dy_dt (10,), s_dot [m/s])``.
    """
    x = jnp.concatenate([jnp.reshape(s_m, (1,)).astype(y.dtype), y[:7]])
    dx = dynamics.derivatives(x, y[7], y[8], y[9], gear, in_shift, params, td)
    return jnp.concatenate([dx[1:], u]), dx[0]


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
    dv = u[0] - dynamics.drag_n(v, params) / params.chassis.mass_kg
    dchi = u[1] / jnp.maximum(v, 1.0) - kappa * s_dot
    dn = v * jnp.sin(chi)
    return jnp.stack([dn, dchi, dv]) / s_dot, s_dot


def engine_envelope_n(v_mps, params: VehicleParams, smoothing_n: float = 100.0):
    """Full-throttle force at the road [N] in the best gear at ``v_mps``: a smooth maximum
    (log-sum-exp, ``smoothing_n`` wide) over the gears of
    :func:`f1_env.powertrain.wheel_force_curve_n`. The point mass's engine limit: the scheduled
    gear's force (:func:`f1_env.qss.traction_force_n`) jumps at every shift point, which an
    interior-point method cannot step across."""
    pt = params.powertrain
    gears = jnp.arange(pt.gear_ratios.shape[-1])
    forces = jax.vmap(lambda g: ptm.wheel_force_curve_n(v_mps, g, pt))(gears)
    return smoothing_n * jax.scipy.special.logsumexp(forces / smoothing_n)


def _point_mass_path(y, u, params: VehicleParams):
    """Path constraints of the point mass (<= 0): friction circle and engine force."""
    v = y[2]
    m = params.chassis.mass_kg
    fz_f, fz_r = dynamics.axle_loads_n(v, 0.0, params)
    grip = params.tyre.mu * (fz_f + fz_r) / m
    circle = (u[0] * u[0] + u[1] * u[1]) / (grip * grip) - 1.0
    engine = (m * u[0] - engine_envelope_n(v, params)) / (m * 10.0)
    return jnp.stack([circle, engine])


# ----------------------------------------------------------------------------------------------
# Result
# ----------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class OptimalLap:
    """A minimum-time lap. Arrays are on the mesh nodes ``s_m`` (N + 1,), SI units.

    ``lap_time_s`` is ``None`` unless IPOPT converged (``converged``); ``status`` is IPOPT's
    return status. Controls are piecewise constant per interval: element k applies on
    ``[s_m[k], s_m[k+1])`` (the last element repeats the last interval's). ``gear`` is 1-based
    (the schedule the OCP held); the point-mass model has no steer, pedal, wheel or gear states
    (zeros). ``options`` holds the solve's options and ``gear_schedule_consistent``.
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

    def sector_times_s(self, num_sectors: int = 3) -> list[float]:
        bounds = self.s_m[-1] * np.arange(num_sectors + 1) / num_sectors
        return [float(x) for x in np.diff(np.interp(bounds, self.s_m, self.time_s))]

    def time_at(self, s_m):
        """OCP time [s] at progress ``s_m`` (interpolated on the nodes)."""
        return np.interp(s_m, self.s_m, self.time_s)

    # -- cache (de)serialisation
    _ARRAYS = ("s_m", "time_s", "n_m", "heading_error_rad", "speed_mps", "vx_mps", "vy_mps",
               "yaw_rate_radps", "omega_rear_radps", "steer_rad", "steer_rate_radps", "throttle",
               "brake", "gear")

    def _meta(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name not in self._ARRAYS}


# ----------------------------------------------------------------------------------------------
# The NLP
# ----------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Layout:
    """Decision vector (scaled): ``[x_0 (ny), then per interval k: u_k (nu), Y_k1, Y_k2]``."""

    ny: int
    nu: int
    nc: int  # path constraints per collocation point
    n_int: int

    @property
    def nw(self):
        return self.nu + NUM_STAGES * self.ny

    @property
    def nz(self):
        return self.ny + self.n_int * self.nw

    @property
    def ng_int(self):
        return NUM_STAGES * (self.ny + self.nc)

    def w_index(self):
        """(n_int, nw) columns of each interval's own variables."""
        return self.ny + np.arange(self.n_int)[:, None] * self.nw + np.arange(self.nw)[None, :]

    def x_index(self):
        """(n_int, ny) columns of each interval's start state (previous end, or x_0)."""
        start = np.empty((self.n_int, self.ny), dtype=np.int64)
        start[0] = np.arange(self.ny)
        prev_end = self.w_index()[:-1, self.nu + self.ny:]
        start[1:] = prev_end
        return start

    def stage_states(self, z):
        w = z[self.w_index()]
        u = w[:, :self.nu]
        ys = w[:, self.nu:].reshape(self.n_int, NUM_STAGES, self.ny)
        return u, ys


# Typical magnitude of each bicycle state (the NLP's variables are divided by it).
_BICYCLE_SCALE = (5.0, 0.2, 50.0, 2.0, 1.0, 150.0, 20.0, 0.1, 1.0, 1.0)
_BATCH = 256  # collocation points per kernel call: one compiled shape for every mesh and track


def ellipse_utilisation(y, s_m, gear, in_shift, params: VehicleParams, td: TrackData):
    """Tyre demand over the friction ellipse, (front, rear): ``hypot(Fx, Fy) / (mu Fz)`` of the
    forces *before* eq. (6) caps them (:func:`f1_env.dynamics.forces`)."""
    x = jnp.concatenate([jnp.reshape(s_m, (1,)).astype(y.dtype), y[:7]])
    f = dynamics.forces(x, y[7], y[8], y[9], gear, in_shift, params,
                        trackdata.curvature(td, s_m))
    mu = params.tyre.mu
    front = (f["fx_front_raw_n"] ** 2 + f["fy_front_raw_n"] ** 2) / (mu * f["fz_front_n"]) ** 2
    rear = (f["fx_rear_raw_n"] ** 2 + f["fy_rear_raw_n"] ** 2) / (mu * f["fz_rear_n"]) ** 2
    return jnp.stack([front, rear])


def _point_outputs(model, y, u, s, gear, shift, margin, params, td):
    """Per collocation point: ``[dy/ds (ny), 1/s_dot, path constraints (nc)]``."""
    if model == "axle":
        f, s_dot = spatial_derivatives(y, u, s, gear, shift, params, td)
        # Inside the ellipse by a hair: eq. (6)'s cap, min(1, limit / demand), has its kink on
        # the ellipse, and the interior-point iterates must not straddle it.
        demand = ellipse_utilisation(y, s, gear, shift, params, td) - (1.0 - margin) ** 2
        # Short of where the rev limiter has cut the torque to zero (a dead band: no gradient).
        pt = params.powertrain
        cut_rpm = pt.rev_limit_rpm + pt.rev_limit_band_rpm - REV_MARGIN_RPM
        revs = (ptm.engine_rpm(y[5], gear, pt) - cut_rpm) / 1000.0
        return jnp.concatenate([f, (1.0 / s_dot)[None], demand, revs[None]])
    f, s_dot = _point_mass_spatial(y, u, s, params, td)
    return jnp.concatenate([f, (1.0 / s_dot)[None], _point_mass_path(y, u, params)])


def _make_kernels(model):
    ny = len(BICYCLE_STATES) if model == "axle" else len(POINT_MASS_STATES)

    def out(v, d, params, td):
        return _point_outputs(model, v[:ny], v[ny:], d["s"], d["gear"], d["shift"], d["margin"],
                              params, td)

    batched = lambda fn: jax.jit(jax.vmap(fn, in_axes=(0, 0, None, None)))
    value = batched(out)
    jac = batched(jax.jacfwd(out))

    def hess(v, d, params, td):
        return jax.hessian(lambda vv: jnp.dot(d["rho"], out(vv, d, params, td)))(v)

    return value, jac, batched(hess)


_KERNELS = {}


def _kernels(model):
    if model not in _KERNELS:
        _KERNELS[model] = _make_kernels(model)
    return _KERNELS[model]


class _Problem:
    """The NLP of one model, mesh, gear schedule and parameter set, in scaled variables.

    Derivatives come from JAX per collocation point (``jacfwd``, ``hessian``; float64) and are
    assembled into the interval blocks here: the defects ``Y_i - x - h sum_j a_ij f(Y_j, u)``
    are linear in ``x`` and in ``Y`` except through ``f``.
    """

    def __init__(self, model, layout: _Layout, y_scale, u_scale, params, td, s_nodes, h,
                 schedule, reg, grip_margin=GRIP_MARGIN):
        self.model, self.layout = model, layout
        self.ys, self.us = np.asarray(y_scale, float), np.asarray(u_scale, float)
        self.params, self.td, self.reg = params, td, reg
        self.h = float(h)
        ly = layout
        n_pts = ly.n_int * NUM_STAGES
        s_pts = (np.asarray(s_nodes[:-1])[:, None] + RADAU_C[None, :] * self.h).reshape(-1)
        shift = np.repeat(np.asarray(schedule[1], float), NUM_STAGES)
        gear = np.asarray(schedule[0], np.int32).reshape(-1)
        pad = (-n_pts) % _BATCH
        self.n_pts, self.pad = n_pts, pad
        padded = lambda a: np.concatenate([a, np.repeat(a[-1:], pad, axis=0)])
        self.pts = dict(s=padded(s_pts), gear=padded(gear), shift=padded(shift),
                        margin=np.full(n_pts + pad, float(grip_margin)))
        self.kernels = _kernels(model)
        self.sc_v = np.concatenate([self.ys, self.us])  # scale of a point's (y, u)
        self.no = ly.ny + 1 + ly.nc
        self._sparsity()
        self._cache = {}

    # ---- per-point evaluation in chunks of _BATCH
    def _points(self, z):
        u, ys = self.layout.stage_states(z)  # scaled
        y = ys.reshape(self.n_pts, -1) * self.ys
        uu = np.repeat(u, NUM_STAGES, axis=0) * self.us
        v = np.concatenate([y, uu], axis=1)
        return np.concatenate([v, np.repeat(v[-1:], self.pad, axis=0)])

    def _run(self, kernel, v, extra=None):
        outs = []
        for i in range(0, v.shape[0], _BATCH):
            d = {k: jnp.asarray(a[i:i + _BATCH]) for k, a in self.pts.items()}
            if extra is not None:
                d["rho"] = jnp.asarray(extra[i:i + _BATCH])
            outs.append(np.asarray(kernel(jnp.asarray(v[i:i + _BATCH]), d, self.params,
                                          self.td)))
        return np.concatenate(outs)[:self.n_pts]

    def _values(self, z):
        key = ("v", z.tobytes())
        if key not in self._cache:
            self._cache.clear()
            self._cache[key] = self._run(self.kernels[0], self._points(z))
        return self._cache[key]

    # ---- NLP functions (scaled)
    def g(self, z):
        ly = self.layout
        o = self._values(z).reshape(ly.n_int, NUM_STAGES, self.no)
        f = o[:, :, :ly.ny]
        _, ys = ly.stage_states(z)
        x = z[ly.x_index()]
        defects = ys - x[:, None, :] - self.h * np.einsum("ij,kjn->kin", RADAU_A, f) / self.ys
        parts = [defects.reshape(ly.n_int, -1)]
        if ly.nc:
            parts.append(o[:, :, ly.ny + 1:].reshape(ly.n_int, -1))
        return np.concatenate(parts, axis=1).reshape(-1)

    def interval_times(self, z):
        o = self._values(z).reshape(self.layout.n_int, NUM_STAGES, self.no)
        return self.h * o[:, :, self.layout.ny] @ RADAU_B

    def f(self, z):
        u, _ = self.layout.stage_states(z)
        return float(np.sum(self.interval_times(z)) + self.h * np.sum(self._reg_value(u)))

    def _reg_value(self, u_scaled):
        return np.asarray(self.reg[0](jnp.asarray(u_scaled * self.us)))

    def grad_values(self, z):
        ly = self.layout
        jac = self._run(self.kernels[1], self._points(z)).reshape(
            ly.n_int, NUM_STAGES, self.no, ly.ny + ly.nu) * self.sc_v
        dinv = jac[:, :, ly.ny]  # d(1/s_dot)/d(y, u) scaled, (n_int, 2, ny+nu)
        u, _ = ly.stage_states(z)
        gw = np.zeros((ly.n_int, ly.nw))
        gw[:, :ly.nu] = self.h * (np.einsum("j,kjv->kv", RADAU_B, dinv[:, :, ly.ny:])
                                  + np.asarray(self.reg[1](jnp.asarray(u * self.us))) * self.us)
        for j in range(NUM_STAGES):
            sl = slice(ly.nu + j * ly.ny, ly.nu + (j + 1) * ly.ny)
            gw[:, sl] = self.h * RADAU_B[j] * dinv[:, j, :ly.ny]
        g = np.zeros(ly.nz)
        g[ly.w_index()] = gw
        return g

    def _jac_blocks(self, z):
        """(jx (n_int, ng_int, ny), jw (n_int, ng_int, nw)) in scaled variables."""
        ly = self.layout
        ny, nu = ly.ny, ly.nu
        jac = self._run(self.kernels[1], self._points(z)).reshape(
            ly.n_int, NUM_STAGES, self.no, ny + nu) * self.sc_v
        jf = jac[:, :, :ny] / self.ys[:, None]  # d(f / ys)/d(scaled y, u)
        jw = np.zeros((ly.n_int, ly.ng_int, ly.nw))
        eye = np.eye(ny)
        for i in range(NUM_STAGES):
            rows = slice(i * ny, (i + 1) * ny)
            jw[:, rows, :nu] = -self.h * np.einsum("j,kjnv->knv", RADAU_A[i], jf[:, :, :, ny:])
            for j in range(NUM_STAGES):
                cols = slice(nu + j * ny, nu + (j + 1) * ny)
                jw[:, rows, cols] = ((eye if i == j else 0.0)
                                     - self.h * RADAU_A[i, j] * jf[:, j, :, :ny])
        if ly.nc:
            jc = jac[:, :, ny + 1:]  # (n_int, 2, nc, ny+nu)
            for j in range(NUM_STAGES):
                rows = slice(NUM_STAGES * ny + j * ly.nc, NUM_STAGES * ny + (j + 1) * ly.nc)
                jw[:, rows, :nu] = jc[:, j, :, ny:]
                cols = slice(nu + j * ny, nu + (j + 1) * ny)
                jw[:, rows, cols] = jc[:, j, :, :ny]
        jx = np.zeros((ly.n_int, ly.ng_int, ny))
        for i in range(NUM_STAGES):
            jx[:, i * ny:(i + 1) * ny] = -eye
        return jx, jw

    def jac_values(self, z):
        jx, jw = self._jac_blocks(z)
        vals = np.concatenate([jx[:, self._jmask_x].ravel(), jw.reshape(-1)])
        return vals[self.jac_order]

    def hess_values(self, z, lam_f, lam_g):
        ly = self.layout
        ny, nu = ly.ny, ly.nu
        lg = np.asarray(lam_g).reshape(ly.n_int, ly.ng_int)
        lam_d = lg[:, :NUM_STAGES * ny].reshape(ly.n_int, NUM_STAGES, ny)
        rho = np.zeros((ly.n_int, NUM_STAGES, self.no))
        # defect_i = ... - h sum_j a_ij f_j / ys  ->  weight of f_j: -h sum_i a_ij lam_i / ys
        rho[:, :, :ny] = -self.h * np.einsum("ij,kin->kjn", RADAU_A, lam_d) / self.ys
        rho[:, :, ny] = lam_f * self.h * RADAU_B
        if ly.nc:
            rho[:, :, ny + 1:] = lg[:, NUM_STAGES * ny:].reshape(ly.n_int, NUM_STAGES, ly.nc)
        rho = rho.reshape(self.n_pts, self.no)
        rho = np.concatenate([rho, np.zeros((self.pad, self.no))])
        hp = self._run(self.kernels[2], self._points(z), rho).reshape(
            ly.n_int, NUM_STAGES, ny + nu, ny + nu) * np.outer(self.sc_v, self.sc_v)
        hb = np.zeros((ly.n_int, ly.nw, ly.nw))
        u, _ = ly.stage_states(z)
        hb[:, :nu, :nu] = hp[:, :, ny:, ny:].sum(1) + lam_f * self.h * np.asarray(
            self.reg[2](jnp.asarray(u * self.us))) * np.outer(self.us, self.us)
        for j in range(NUM_STAGES):
            sl = slice(nu + j * ny, nu + (j + 1) * ny)
            hb[:, sl, sl] = hp[:, j, :ny, :ny]
            hb[:, sl, :nu] = hp[:, j, :ny, ny:]
            hb[:, :nu, sl] = hp[:, j, ny:, :ny]
        iu, ju = self._hess_tri
        return hb[:, iu, ju].ravel()[self.hess_order]

    def _sparsity(self):
        ly = self.layout
        rows = (np.arange(ly.n_int)[:, None] * ly.ng_int + np.arange(ly.ng_int)[None, :])
        xi, wi = ly.x_index(), ly.w_index()
        jr_x = np.broadcast_to(rows[:, :, None], (ly.n_int, ly.ng_int, ly.ny))
        jc_x = np.broadcast_to(xi[:, None, :], (ly.n_int, ly.ng_int, ly.ny))
        mask_x = np.zeros((ly.ng_int, ly.ny), bool)
        for j in range(NUM_STAGES):
            mask_x[j * ly.ny:(j + 1) * ly.ny] |= np.eye(ly.ny, dtype=bool)
        jr_w = np.broadcast_to(rows[:, :, None], (ly.n_int, ly.ng_int, ly.nw))
        jc_w = np.broadcast_to(wi[:, None, :], (ly.n_int, ly.ng_int, ly.nw))
        self._jmask_x = mask_x
        r = np.concatenate([jr_x[:, mask_x].ravel(), jr_w.reshape(-1)])
        c = np.concatenate([jc_x[:, mask_x].ravel(), jc_w.reshape(-1)])
        self.jac_rows, self.jac_cols, self.jac_order = _ccs(r, c)
        iu, ju = np.triu_indices(ly.nw)
        self._hess_tri = (iu, ju)
        self.hess_rows, self.hess_cols, self.hess_order = _ccs(wi[:, iu].ravel(),
                                                               wi[:, ju].ravel())


def _ccs(rows, cols):
    """Sort triplets into CasADi's column-major order: (rows, cols, permutation)."""
    order = np.lexsort((rows, cols))
    return rows[order], cols[order], order


# ----------------------------------------------------------------------------------------------
# CasADi glue
# ----------------------------------------------------------------------------------------------


def _casadi_function(name, sp_in, sp_out, fun):
    import casadi as ca

    class _Cb(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct(name, {"enable_fd": False})

        def get_n_in(self):
            return len(sp_in)

        def get_n_out(self):
            return len(sp_out)

        def get_sparsity_in(self, i):
            return sp_in[i]

        def get_sparsity_out(self, i):
            return sp_out[i]

        def eval(self, args):
            outs = fun(*[np.asarray(a.full()).ravel() if a.numel() else np.zeros(0) for a in args])
            return [ca.DM(sp, np.asarray(v, float).ravel()) if not sp.is_dense() else
                    ca.DM(np.asarray(v, float).reshape(sp.shape, order="F")) for sp, v in
                    zip(sp_out, outs)]

    return _Cb()


def _solve_nlp(problem: _Problem, z0, lbz, ubz, lbg, ubg, ipopt_options, lam_g0=None,
               on_iteration=None):
    """One IPOPT solve; ``on_iteration()`` is called at each Hessian evaluation (one per
    IPOPT iteration)."""
    import casadi as ca

    def hess_lag(z, p, lf, lg):
        if on_iteration is not None:
            on_iteration()
        return [problem.hess_values(z, float(lf[0]), lg)]

    ly = problem.layout
    ng = ly.n_int * ly.ng_int
    sx, sp0 = ca.Sparsity.dense(ly.nz, 1), ca.Sparsity.dense(0, 1)
    s1 = ca.Sparsity.dense(1, 1)
    sg = ca.Sparsity.dense(ng, 1)
    sj = ca.Sparsity.triplet(ng, ly.nz, problem.jac_rows.tolist(), problem.jac_cols.tolist())
    sh = ca.Sparsity.triplet(ly.nz, ly.nz, problem.hess_rows.tolist(),
                             problem.hess_cols.tolist())
    assert sj.nnz() == problem.jac_rows.size and sh.nnz() == problem.hess_rows.size
    fns = dict(
        f=_casadi_function("ocp_f", [sx, sp0], [s1], lambda z, p: [problem.f(z)]),
        g=_casadi_function("ocp_g", [sx, sp0], [sg], lambda z, p: [problem.g(z)]),
        grad_f=_casadi_function("ocp_grad_f", [sx, sp0], [s1, sx],
                                lambda z, p: [problem.f(z), problem.grad_values(z)]),
        jac_g=_casadi_function("ocp_jac_g", [sx, sp0], [sg, sj],
                               lambda z, p: [problem.g(z), problem.jac_values(z)]),
        hess_lag=_casadi_function("ocp_hess_l", [sx, sp0, s1, sg], [sh], hess_lag),
    )
    zs = ca.MX.sym("z", ly.nz)
    nlp = {"x": zs, "f": fns["f"](zs, ca.MX(0, 1)), "g": fns["g"](zs, ca.MX(0, 1))}
    opts = {"grad_f": fns["grad_f"], "jac_g": fns["jac_g"], "hess_lag": fns["hess_lag"],
            "calc_lam_p": False, "calc_lam_x": False, "no_nlp_grad": True, "print_time": False,
            "error_on_fail": False,
            "ipopt": dict(ipopt_options)}
    solver = ca.nlpsol("ocp", "ipopt", nlp, opts)
    kw = dict(x0=z0, lbx=lbz, ubx=ubz, lbg=lbg, ubg=ubg)
    if lam_g0 is not None:
        kw["lam_g0"] = lam_g0
    t0 = time.perf_counter()
    sol = solver(**kw)
    elapsed = time.perf_counter() - t0
    stats = solver.stats()
    _ = fns  # the callbacks must outlive the solve
    return (np.asarray(sol["x"]).ravel(), np.asarray(sol["lam_g"]).ravel(), stats, elapsed)


# ----------------------------------------------------------------------------------------------
# Gear schedule (the environment's gearbox along a speed-time profile)
# ----------------------------------------------------------------------------------------------


def _gearbox_along(speed_mps, gear0, params, dt):
    """The environment's gearbox run along the speeds at the substep boundaries ``speed_mps``
    (n + 1): its state (gear, from_gear, timer) at the start of each of the n substeps."""
    pt = params.powertrain
    v = jnp.asarray(speed_mps)

    def body(carry, v01):
        return ptm.gearbox_update(*carry, v01[0], v01[1], dt, pt), carry

    g0 = jnp.asarray(gear0, jnp.int32)
    _, box = jax.lax.scan(body, (g0, g0, jnp.asarray(0.0, v.dtype)),
                          jnp.stack([v[:-1], v[1:]], axis=1))
    return box


def _run_gearbox(time_s, speed_mps, gear0, params):
    """The environment's gearbox at the physics rate along ``speed(time)``: (t, gear, in_shift)
    per substep starting at ``t``, as :func:`f1_env.dynamics.substep` sees them."""
    dt = 1.0 / PHYSICS_HZ
    t = np.arange(0.0, float(time_s[-1]) + dt, dt)
    box = _gearbox_along(np.interp(np.append(t, t[-1] + dt), time_s, speed_mps), gear0, params,
                         dt)
    gears, shifting, _ = jax.vmap(lambda *b: ptm.shift_state(*b, dt, params.powertrain))(*box)
    return t, np.asarray(gears), np.asarray(shifting, float)


def _schedule(s_nodes, time_nodes, speed_nodes, gear0, params):
    """Gear (0-based) at each collocation point (n_int, 2) and the in-shift fraction (n_int,)."""
    t, gears, shifting = _run_gearbox(time_nodes, speed_nodes, gear0, params)
    t_pts = np.stack([np.interp(s_nodes[:-1] + c * np.diff(s_nodes), s_nodes, time_nodes)
                      for c in RADAU_C], axis=1)
    idx = np.clip(np.floor(t_pts * PHYSICS_HZ - 1e-9).astype(int), 0, t.size - 1)
    gear_pts = gears[idx]
    cum = np.concatenate([[0.0], np.cumsum(shifting) / PHYSICS_HZ])  # time in shift up to t
    t_cum = np.arange(cum.size) / PHYSICS_HZ
    t0, t1 = time_nodes[:-1], time_nodes[1:]
    frac = (np.interp(t1, t_cum, cum) - np.interp(t0, t_cum, cum)) / np.maximum(t1 - t0, 1e-9)
    return gear_pts.astype(np.int32), np.clip(frac, 0.0, 1.0)


# ----------------------------------------------------------------------------------------------
# Setting up and solving
# ----------------------------------------------------------------------------------------------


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
            raise ValueError(f"params.{name} has shape {np.shape(value)}: min_time_lap takes one "
                             "parameter set, not a batch")
    for group in ("chassis", "aero", "tyre", "powertrain", "brakes", "steering"):
        dataclasses.replace(getattr(params, group))  # re-runs the physical-range checks
    if not (isinstance(ds_m, (int, float)) and math.isfinite(ds_m) and 0.2 <= ds_m <= 100.0):
        raise ValueError(f"ds_m = {ds_m!r}: mesh spacing must be in [0.2, 100] m")
    if not (isinstance(edge_margin_m, (int, float)) and math.isfinite(edge_margin_m)
            and edge_margin_m >= 0.0):
        raise ValueError(f"edge_margin_m = {edge_margin_m!r}: must be >= 0 m")
    usable = (np.asarray(track.half_width_left_m) + np.asarray(track.half_width_right_m)
              - 2.0 * edge_margin_m)
    if np.min(usable) <= 0.0:
        i = int(np.argmin(usable))
        raise ValueError(
            f"track {track.name!r} is too narrow for the car at s = {track.s_m[i]:.1f} m: "
            f"{track.half_width_left_m[i] + track.half_width_right_m[i]:.2f} m wide, the car "
            f"needs more than 2 x edge_margin_m = {2 * edge_margin_m:.2f} m")
    if (np.asarray(track.half_width_left_m)[0] < edge_margin_m
            or np.asarray(track.half_width_right_m)[0] < edge_margin_m):
        raise ValueError(f"track {track.name!r}: the start on the centreline is closer than "
                         f"edge_margin_m = {edge_margin_m} m to an edge")
    if start_speed_mps is not None and not (isinstance(start_speed_mps, (int, float))
                                            and math.isfinite(start_speed_mps)
                                            and 1.0 <= start_speed_mps <= 120.0):
        raise ValueError(f"start_speed_mps = {start_speed_mps!r}: must be in [1, 120] m/s "
                         "(the OCP needs a rolling start)")


def _bounds_and_guess(model, track, td, params, s_nodes, h, profile, v0, gear0, edge_margin_m):
    """Scales, bounds and the QSS warm start, all in physical units."""
    n_nodes = s_nodes.size
    st = params.steering
    left = np.interp(s_nodes, track.s_m, track.half_width_left_m) - edge_margin_m
    right = np.interp(s_nodes, track.s_m, track.half_width_right_m) - edge_margin_m
    s_prof = np.asarray(profile.s_m)
    v_ref = np.interp(s_nodes, s_prof, np.asarray(profile.speed_mps))
    a_ref = np.interp(s_nodes, s_prof, np.asarray(profile.accel_mps2))
    kappa = np.interp(s_nodes, track.s_m, track.curvature_1pm)
    v_ref[0] = v0
    if model == "axle":
        pt = params.powertrain
        rw = float(pt.wheel_radius_m)
        wheelbase = float(params.chassis.cog_to_front_m + params.chassis.cog_to_rear_m)
        max_steer, max_rate = float(st.max_angle_rad), float(st.max_rate_radps)
        y_scale = np.array(_BICYCLE_SCALE)
        u_scale = np.array([1.0, 10.0, 10.0])
        # Loose bounds that keep s_dot well away from zero (heading error, lateral speed).
        y_lo = np.array([np.nan, -0.6, 1.0, -8.0, -3.0, 0.0, -60.0, -max_steer, 0.0, 0.0])
        y_hi = np.array([np.nan, 0.6, 150.0, 8.0, 3.0, 1000.0, 60.0, max_steer, 1.0, 1.0])
        u_lo = np.array([-max_rate, -PEDAL_RATE_MAX_1PS, -PEDAL_RATE_MAX_1PS])
        u_hi = -u_lo
        steer = np.clip(wheelbase * kappa, -max_steer, max_steer)
        slip = np.where(a_ref > 0, 0.03, -0.03)
        a_max = np.maximum(np.max(np.abs(a_ref)), 1.0)
        throttle = np.where(a_ref > -1.0, np.clip(0.3 + a_ref / 5.0, 0.0, 1.0), 0.0)
        brake = np.clip(-a_ref / a_max, 0.0, 1.0)
        guess_y = np.stack([np.zeros(n_nodes), np.zeros(n_nodes), v_ref, np.zeros(n_nodes),
                            v_ref * kappa, v_ref * (1.0 + slip) / rw, a_ref, steer, throttle,
                            brake], axis=1)
        guess_y[0, :8] = [0.0, 0.0, v0, 0.0, 0.0, v0 / rw, 0.0, 0.0]
        dt = h / np.maximum(0.5 * (v_ref[1:] + v_ref[:-1]), 1.0)
        guess_u = (np.stack([np.diff(steer), np.diff(throttle), np.diff(brake)], axis=1)
                   / dt[:, None])
        guess_u = np.clip(guess_u, u_lo, u_hi)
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
            params.chassis.mass_kg)
        guess_u = np.stack([(a_ref + drag)[:-1], (v_ref * v_ref * kappa)[:-1]], axis=1)
        x0 = np.array([0.0, 0.0, v0])
        x0_lo, x0_hi = x0, x0
    ny = y_scale.size
    lo_nodes = np.tile(y_lo, (n_nodes, 1))
    hi_nodes = np.tile(y_hi, (n_nodes, 1))
    lo_nodes[:, 0], hi_nodes[:, 0] = -right, left
    return dict(y_scale=y_scale, u_scale=u_scale, lo_nodes=lo_nodes, hi_nodes=hi_nodes,
                u_lo=u_lo, u_hi=u_hi, guess_y=guess_y, guess_u=guess_u, x0=x0, ny=ny,
                x0_lo=x0_lo, x0_hi=x0_hi)


def _stage_interp(nodes_arr, s_nodes, s_stage):
    return np.stack([np.interp(s_stage, s_nodes, nodes_arr[:, i])
                     for i in range(nodes_arr.shape[1])], axis=-1)


def _pack(layout, x0, u, ys):
    """Physical (x0, u (n_int, nu), ys (n_int, 2, ny)) -> z (unscaled)."""
    z = np.empty(layout.nz)
    z[:layout.ny] = x0
    w = np.concatenate([u, ys.reshape(layout.n_int, -1)], axis=1)
    z[layout.w_index()] = w
    return z


def min_time_lap(track: Track, params: VehicleParams | None = None, *, model: str = "axle",
                 ds_m: float | None = None, edge_margin_m: float = 1.0,
                 grip_margin: float = GRIP_MARGIN,
                 start_speed_mps: float | None = None, max_iter: int = 500,
                 gear_iterations: int = 5, tol: float = 1e-8, max_cpu_time_s: float = 600.0,
                 cache: bool | str | os.PathLike = True, verbose: bool = False,
                 ipopt_options: dict | None = None) -> OptimalLap:
    """Minimum-time lap of ``params`` (default car) on ``track`` from the environment's start.

    Args:
      track: a :class:`f1_env.track.Track` (open: to its end; closed: one flying lap).
      params: :class:`f1_env.VehicleParams` (validated when built); default ``VehicleParams()``.
      model: ``"axle"`` (the environment's bicycle) or ``"point_mass"`` (g-g circle).
      ds_m: mesh spacing [m] (the number of intervals is ``ceil(L / ds_m)``); default
        ``DEFAULT_DS_M[model]`` (5 m axle, 2.5 m point mass).
      edge_margin_m: the car's centre keeps this far inside both edges [m] (half its width).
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

    Returns:
      :class:`OptimalLap`; ``converged=False`` (and ``lap_time_s=None``) with IPOPT's status
      when the solve failed or the problem is infeasible. Raises ``ValueError`` for bad input
      (including a track narrower than the car).
    """
    params = VehicleParams() if params is None else params
    if ds_m is None:
        ds_m = DEFAULT_DS_M.get(model, DEFAULT_DS_M["axle"])  # an unknown model fails below
    _check_inputs(track, params, model, ds_m, edge_margin_m, start_speed_mps)
    if not (isinstance(grip_margin, (int, float)) and 0.0 < grip_margin < 0.5):
        raise ValueError(f"grip_margin = {grip_margin!r}: must be in (0, 0.5)")
    options = dict(model=model, ds_m=float(ds_m), edge_margin_m=float(edge_margin_m),
                   grip_margin=float(grip_margin),
                   start_speed_mps=None if start_speed_mps is None else float(start_speed_mps),
                   max_iter=int(max_iter), gear_iterations=int(gear_iterations), tol=float(tol))
    folder = None if cache is False else (cache_dir() if cache is True else Path(cache))
    key = _cache_key(track, params, options)
    if folder is not None:
        hit = _cache_load(folder, key)
        if hit is not None:
            return hit
    with jax.enable_x64(True):
        result = _solve(track, params, options, max_cpu_time_s, verbose, ipopt_options or {})
    if folder is not None:
        _cache_store(folder, key, result)
    return result


def _solve(track, params, options, max_cpu_time_s, verbose, extra_ipopt):
    model, ds_m = options["model"], options["ds_m"]
    p64 = params.astype(jnp.float64)
    td = TrackData.from_track(track, jnp.float64)
    profile = qss.speed_profile(track, p64, model=model, dtype=jnp.float64)
    qss_lap = float(profile.lap_time_s)
    length = float(track.length_m)
    n_int = int(math.ceil(length / ds_m - 1e-9))
    s_nodes = np.linspace(0.0, length, n_int + 1)
    h = length / n_int
    if options["start_speed_mps"] is not None:
        v0 = options["start_speed_mps"]
    else:
        v0 = float(profile.speed_mps[0]) if track.closed else float(track.start_speed_mps)
    gear0 = int(dynamics.initial_state(v0, p64, dtype=jnp.float64).gear)
    b = _bounds_and_guess(model, track, td, p64, s_nodes, h, profile, v0, gear0,
                          options["edge_margin_m"])
    ny = b["ny"]
    nu = b["u_scale"].size
    # point mass: friction circle, engine force; axle: the friction ellipse per axle, the revs
    nc = 3 if model == "axle" else 2
    layout = _Layout(ny=ny, nu=nu, nc=nc, n_int=n_int)
    s_stage = s_nodes[:-1, None] + RADAU_C[None, :] * h  # (n_int, 2)

    def to_stage(arr_nodes):
        return np.stack([_stage_interp(arr_nodes, s_nodes, s_stage[:, j])
                         for j in range(NUM_STAGES)], axis=1)

    scale = np.concatenate([b["y_scale"], np.tile(np.concatenate(
        [b["u_scale"], np.tile(b["y_scale"], NUM_STAGES)]), n_int)])
    lo = _pack(layout, b["x0"], np.tile(b["u_lo"], (n_int, 1)), to_stage(b["lo_nodes"]))
    hi = _pack(layout, b["x0"], np.tile(b["u_hi"], (n_int, 1)), to_stage(b["hi_nodes"]))
    lo[:ny], hi[:ny] = b["x0_lo"], b["x0_hi"]
    z = _pack(layout, b["x0"], b["guess_u"], to_stage(b["guess_y"]))
    z = np.clip(z, lo, hi)
    lbg = np.zeros(n_int * layout.ng_int)
    ubg = np.zeros(n_int * layout.ng_int)
    if nc:
        per = np.zeros(layout.ng_int, bool)
        per[NUM_STAGES * ny:] = True
        mask = np.tile(per, n_int)
        lbg[mask] = -np.inf
    # The first gear schedule comes from the point-mass QSS profile: faster in the corners than
    # the axle model's, so its gears do not hold the OCP under the rev limit where it can go
    # faster than the QSS reference (a schedule from a slower lap would, one round at a time).
    first = profile if model == "point_mass" else qss.speed_profile(
        track, p64, model="point_mass", dtype=jnp.float64)
    t_nodes = np.interp(s_nodes, np.asarray(first.s_m), np.asarray(first.time_s))
    speed_nodes = np.interp(s_nodes, np.asarray(first.s_m), np.asarray(first.speed_mps))
    speed_nodes[0] = b["x0"][2]
    ipopt = {"max_iter": options["max_iter"], "tol": options["tol"],
             "acceptable_tol": 1e-6, "acceptable_iter": 10,
             "max_cpu_time": float(max_cpu_time_s), "print_level": 5 if verbose else 0,
             "sb": "yes", "mu_strategy": "adaptive", "linear_solver": "mumps",
             "nlp_scaling_method": "none"}
    ipopt.update(extra_ipopt)
    max_rate = float(p64.steering.max_rate_radps) if model == "axle" else 1.0
    reg = _regulariser(model, max_rate)

    total_time, total_iter, lam = 0.0, 0, None
    schedule, best = None, None
    status, consistent = "not_started", model != "axle"
    rounds = max(options["gear_iterations"], 1) if model == "axle" else 1
    # Hessian evaluations count IPOPT iterations for the progress bar.
    with progress.bar(desc=f"optimal lap {track.name}, IPOPT", unit="it") as pbar:
        for k in range(rounds + 1):
            new_schedule = (
                _schedule(s_nodes, t_nodes, speed_nodes, gear0, p64) if model == "axle"
                else (np.zeros((n_int, NUM_STAGES), np.int32), np.zeros(n_int)))
            if schedule is not None and np.array_equal(new_schedule[0], schedule[0]) and (
                    np.allclose(new_schedule[1], schedule[1], atol=1e-3)):
                consistent = True  # the solution implies the schedule it was solved with
                break
            if k == rounds:
                break
            schedule = new_schedule
            prob = _Problem(model, layout, b["y_scale"], b["u_scale"], p64, td, s_nodes, h,
                            schedule, reg, options["grip_margin"])
            pbar.set_postfix_str(f"gear schedule {k + 1}/{rounds}")
            z_s, lam, stats, elapsed = _solve_nlp(prob, z / scale, lo / scale, hi / scale, lbg,
                                                  ubg, ipopt, lam,
                                                  on_iteration=lambda: pbar.update(1))
            total_time += elapsed
            total_iter += int(stats.get("iter_count", 0))
            status = str(stats.get("return_status", "unknown"))
            converged = bool(stats.get("success", False)) and status in (
                "Solve_Succeeded", "Solved_To_Acceptable_Level")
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
    z, prob, schedule, converged, status = best
    return _result(track, model, layout, z, prob, s_nodes, gear0, schedule, converged, status,
                   qss_lap, total_iter, total_time, dict(options, gear_schedule_consistent=bool(
                       consistent and converged)))


def _regulariser(model, max_rate):
    """Small penalties per metre that make the controls unique where the time does not care:
    steer rate (smooth steering) and throttle with brake at once (axle model); none for the point
    mass. They are kept out of the reported lap time. Returns jitted (value, grad, hessian),
    vmapped over intervals."""
    if model == "axle":
        fn = lambda u: REG_WEIGHT * ((u[0] / max_rate) ** 2 + (u[1] / 10.0) ** 2
                                     + (u[2] / 10.0) ** 2)
    else:
        fn = lambda u: 0.0 * u[0]
    return tuple(jax.jit(jax.vmap(k)) for k in (fn, jax.grad(fn), jax.hessian(fn)))


def _result(track, model, layout, z, prob, s_nodes, gear0, schedule, converged, status, qss_lap,
            iters, solve_time, options):
    x0 = z[:layout.ny]
    u, ys = layout.stage_states(z)
    nodes = np.concatenate([x0[None], ys[:, -1]], axis=0)
    dt = prob.interval_times(z / _scale_vector(prob, layout))
    t_nodes = np.concatenate([[0.0], np.cumsum(dt)])
    last = lambda a: np.concatenate([a, a[-1:]])
    zeros = np.zeros_like(s_nodes)
    if model == "axle":
        vx, vy = nodes[:, 2], nodes[:, 3]
        gear_nodes = np.concatenate([[gear0], schedule[0][:, -1]]) + 1
        fields = dict(vx_mps=vx, vy_mps=vy, speed_mps=np.hypot(vx, vy), yaw_rate_radps=nodes[:, 4],
                      omega_rear_radps=nodes[:, 5], steer_rad=nodes[:, 7],
                      steer_rate_radps=last(u[:, 0]), throttle=nodes[:, 8],
                      brake=nodes[:, 9], gear=gear_nodes.astype(np.int64))
    else:
        v = nodes[:, 2]
        fields = dict(vx_mps=v, vy_mps=zeros, speed_mps=v, yaw_rate_radps=zeros,
                      omega_rear_radps=zeros, steer_rad=zeros, steer_rate_radps=zeros,
                      throttle=zeros, brake=zeros, gear=np.zeros(s_nodes.size, np.int64))
    lap = float(t_nodes[-1]) if converged and np.all(np.isfinite(t_nodes)) else None
    return OptimalLap(track_name=track.name, model=model, converged=lap is not None,
                      status=status, lap_time_s=lap, qss_lap_time_s=qss_lap, iterations=iters,
                      solve_time_s=solve_time, num_intervals=layout.n_int, s_m=s_nodes,
                      time_s=t_nodes, n_m=nodes[:, 0], heading_error_rad=nodes[:, 1],
                      options=dict(options), **fields)


def _scale_vector(prob, layout):
    ys, us = prob.ys, prob.us
    return np.concatenate([ys, np.tile(np.concatenate([us, np.tile(ys, NUM_STAGES)]),
                                       layout.n_int)])


# ----------------------------------------------------------------------------------------------
# Open-loop re-simulation on the environment's physics
# ----------------------------------------------------------------------------------------------


# State of the tracking replay: the environment's continuous state, then the steer actuator.
_TRACK_STATES = dynamics.STATE_FIELDS + ("steer_rad",)


@dataclasses.dataclass(frozen=True)
class TrackingWeights:
    """Weights of the tracking replay's time-varying LQR (:func:`resimulate` with ``tracking``):
    the deviation of each state (``_TRACK_STATES``) and of each control (steer command [rad],
    throttle, brake) that costs as much as any other (Bryson's rule)."""

    state_scale: tuple = (1.0, 0.05, 0.01, 0.1, 0.05, 0.01, 5.0, 5.0, 0.01)
    control_scale: tuple = (0.01, 0.01, 0.01)


def resimulate(lap: OptimalLap, track: Track, params: VehicleParams | None = None, *,
               until_s_m: float | None = None, physics_hz: float = PHYSICS_HZ,
               tracking: TrackingWeights | bool | None = None):
    """Drive the OCP's controls through the environment's physics (float64).

    Open loop (``tracking=None``, the default): steer, throttle and brake interpolated in time
    from the OCP (steer at the end of each substep, where :func:`f1_env.dynamics.substep`'s
    rate-limited actuator reaches it; pedals at the substep's midpoint). At the limit the car is
    laterally unstable: the open-loop replay follows the OCP's line closely through the first
    corners and then drifts off it, however exact the controls (the environment's own physics
    at 200 Hz and at 1 kHz drift apart in the same way).

    Tracking (``tracking=True`` or :class:`TrackingWeights`): the same controls plus the
    feedback of a time-varying LQR (finite-horizon, discrete Riccati recursion) on the deviation
    from the OCP's trajectory on the clock, with the environment's substep linearised (``jax``)
    along that trajectory in its scheduled gears. It holds the car on the OCP's line and clock
    through whole laps without changing the plan: ``steer_correction_rad`` says how much
    feedback it took.

    From the environment's start state until ``until_s_m`` (default: the end) or the OCP's time
    runs out; the gearbox is the environment's own. Returns a dict: ``time_s`` [s] at which the
    car reached ``until_s_m`` (``None`` if it did not), and arrays ``t, s_m, n_m, speed_mps`` of
    the run, ``line_error_m`` (``n`` minus the OCP's ``n`` at the same ``s``) and
    ``steer_correction_rad`` (the feedback's part of the steer command; zeros open loop).
    """
    if lap.model != "axle":
        raise ValueError("resimulate: only the axle model drives the environment's physics")
    if not lap.converged:
        raise ValueError(f"resimulate: the OCP did not converge ({lap.status}); no lap to replay")
    if tracking is True:
        tracking = TrackingWeights()
    if tracking not in (None, False) and not isinstance(tracking, TrackingWeights):
        raise TypeError(f"resimulate: tracking must be None, a bool or TrackingWeights, "
                        f"not {type(tracking).__name__}")
    tracking = tracking or None
    params = VehicleParams() if params is None else params
    target = float(track.length_m if until_s_m is None else until_s_m)
    with jax.enable_x64(True):
        p64 = params.astype(jnp.float64)
        td = TrackData.from_track(track, jnp.float64)
        dt = 1.0 / physics_hz
        t_end = float(np.interp(target, lap.s_m, lap.time_s)) * 1.05 + 0.5
        t = np.arange(0.0, t_end, dt)
        v0 = float(lap.vx_mps[0])
        state = dynamics.initial_state(v0, p64, dtype=jnp.float64)
        if tracking is None:
            steer = np.interp(t + dt, lap.time_s, lap.steer_rad)
            pedal = lambda x: np.interp(t + 0.5 * dt, lap.time_s, x)
            plan = (jnp.asarray(np.stack([steer, pedal(lap.throttle), pedal(lap.brake)], axis=1)),)
            control = lambda st, c: (c[0][0], c[0][1], c[0][2], 0.0 * c[0][0])
        else:
            x_ref, u_ref, box = _reference_on_clock(lap, p64, dt, t.size)
            gains = _tvlqr_gains(x_ref, u_ref, box, p64, td, dt, tracking)
            plan = tuple(jnp.asarray(a) for a in (x_ref[:-1], u_ref, gains))
            control = _lqr_control(p64)

        @jax.jit
        def run(state, plan):
            def body(st, c):
                steer, throttle, brake, correction = control(st, c)
                st = dynamics.substep(st, steer, throttle, brake, p64, td, dt)
                return st, jnp.stack([st.s_m, st.n_m, jnp.hypot(st.vx_mps, st.vy_mps),
                                      correction])

            return jax.lax.scan(body, state, plan)

        _, rec = run(state, plan)
        rec = np.asarray(rec)
    s = np.concatenate([[0.0], rec[:, 0]])
    tt = np.concatenate([[0.0], t + dt])
    hit = np.nonzero(s >= target)[0]
    time_at = None
    if hit.size:
        i = int(hit[0])
        time_at = float(tt[i - 1] + (target - s[i - 1]) / (s[i] - s[i - 1]) * dt)
    n = np.concatenate([[0.0], rec[:, 1]])
    return dict(time_s=time_at, t=tt, s_m=s, n_m=n,
                speed_mps=np.concatenate([[v0], rec[:, 2]]),
                line_error_m=n - np.interp(s, lap.s_m, lap.n_m),
                steer_correction_rad=np.concatenate([[0.0], rec[:, 3]]))


def _lqr_control(params: VehicleParams):
    """Controls of the tracking replay at a state: the OCP's plus the LQR's correction."""
    max_steer = params.steering.max_angle_rad

    def control(st, plan):
        x_ref, u_ref, gain = plan
        x = jnp.concatenate([st.vector(), st.steer_rad[None]])
        u = u_ref - gain @ (x - x_ref)
        return (jnp.clip(u[0], -max_steer, max_steer), jnp.clip(u[1], 0.0, 1.0),
                jnp.clip(u[2], 0.0, 1.0), u[0] - u_ref[0])

    return control


def _reference_on_clock(lap: OptimalLap, params: VehicleParams, dt: float, num_steps: int):
    """The OCP's trajectory on the physics clock ``t_k = k dt``: states (``_TRACK_STATES``,
    ``num_steps + 1``), controls as the open-loop replay's, and the gearbox's state (gear,
    from_gear, timer) at each substep's start as the environment runs it along that speed."""
    t = np.arange(num_steps + 1) * dt
    at = lambda x, tq=t: np.interp(tq, lap.time_s, x)
    x_ref = np.stack([at(lap.s_m), at(lap.n_m), at(lap.heading_error_rad), at(lap.vx_mps),
                      at(lap.vy_mps), at(lap.yaw_rate_radps), at(lap.omega_rear_radps),
                      np.zeros_like(t), at(lap.steer_rad)], axis=1)
    # The load-transfer state lags the body's longitudinal acceleration vx' - vy r.
    ax = np.gradient(x_ref[:, 3], dt) - x_ref[:, 4] * x_ref[:, 5]
    x_ref[:, 7] = _lag(ax, dt, float(params.chassis.load_transfer_lag_s))
    tk = t[:-1]
    u_ref = np.stack([at(lap.steer_rad, tk + dt), at(lap.throttle, tk + 0.5 * dt),
                      at(lap.brake, tk + 0.5 * dt)], axis=1)
    g0 = dynamics.initial_state(float(lap.vx_mps[0]), params, dtype=jnp.float64).gear
    box = _gearbox_along(x_ref[:, 3], g0, params, dt)
    return x_ref, u_ref, tuple(np.asarray(b) for b in box)


def _lag(x, dt, tau):
    """First-order lag (time constant ``tau``) of the samples ``x``, from zero."""
    y = np.zeros_like(x)
    decay = 1.0 - math.exp(-dt / tau)
    for k in range(1, x.size):
        y[k] = y[k - 1] + (x[k - 1] - y[k - 1]) * decay
    return y


def _tvlqr_gains(x_ref, u_ref, box, params, td, dt, weights: TrackingWeights):
    """Gains ``K_k`` (``u = u_ref - K_k (x - x_ref)``) of the finite-horizon discrete LQR on the
    environment's substep linearised along the reference."""

    def step(x, u, gear, from_gear, timer):
        st = dynamics.VehicleState(*(x[i] for i in range(len(_TRACK_STATES))), gear=gear,
                                   shift_timer_s=timer, shift_from_gear=from_gear)
        nxt = dynamics.substep(st, u[0], u[1], u[2], params, td, dt)
        return jnp.concatenate([nxt.vector(), nxt.steer_rad[None]])

    jac = jax.jit(jax.vmap(jax.jacfwd(step, argnums=(0, 1))))
    a_mat, b_mat = (np.asarray(m) for m in jac(jnp.asarray(x_ref[:-1]), jnp.asarray(u_ref),
                                               *(jnp.asarray(b) for b in box)))
    q = np.diag(1.0 / np.asarray(weights.state_scale, float) ** 2)
    r = np.diag(1.0 / np.asarray(weights.control_scale, float) ** 2)
    p_mat = q.copy()
    gains = np.empty((u_ref.shape[0], u_ref.shape[1], x_ref.shape[1]))
    for k in range(u_ref.shape[0] - 1, -1, -1):
        a, b = a_mat[k], b_mat[k]
        pb = p_mat @ b
        gains[k] = np.linalg.solve(r + b.T @ pb, pb.T @ a)
        p_mat = q + a.T @ p_mat @ (a - b @ gains[k])
        p_mat = 0.5 * (p_mat + p_mat.T)
    return gains


# ----------------------------------------------------------------------------------------------
# Cache
# ----------------------------------------------------------------------------------------------


def cache_dir() -> Path:
    """Where OCP results are cached: ``$F1LAP_CACHE_DIR/optimal`` or ``~/.cache/f1lap/optimal``."""
    root = os.environ.get("F1LAP_CACHE_DIR")
    base = Path(root) if root else Path.home() / ".cache" / "f1lap"
    return base / "optimal"


def _cache_key(track, params, options) -> str:
    h = hashlib.sha256()
    h.update(json.dumps({"version": CACHE_VERSION[options.get("model", "axle")],
                         "closed": bool(track.closed),
                         "start": getattr(track, "start_speed_mps", None),
                         "options": options}, sort_keys=True, default=str).encode())
    for arr in (track.curvature_1pm, track.half_width_left_m, track.half_width_right_m):
        h.update(np.ascontiguousarray(np.asarray(arr, np.float64)).tobytes())
    h.update(np.float64(track.length_m).tobytes())
    for name, value in params.flat().items():
        h.update(name.encode())
        h.update(np.ascontiguousarray(np.asarray(value, np.float64)).tobytes())
    return h.hexdigest()[:24]


def _cache_load(folder: Path, key: str) -> OptimalLap | None:
    meta_path, arr_path = folder / f"{key}.json", folder / f"{key}.npz"
    try:
        meta = json.loads(meta_path.read_text())
        with np.load(arr_path) as data:
            arrays = {k: np.asarray(data[k]) for k in OptimalLap._ARRAYS}
        return OptimalLap(**meta, **arrays)
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _cache_store(folder: Path, key: str, lap: OptimalLap) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with replacing(folder / f"{key}.npz", suffix=".npz") as tmp:
            np.savez(tmp, **{k: getattr(lap, k) for k in OptimalLap._ARRAYS})
        with replacing(folder / f"{key}.json") as tmp:
            Path(tmp).write_text(json.dumps(lap._meta(), indent=1, default=_json_default))
    except OSError:
        pass  # a read-only cache is not an error: the result is still returned


def _json_default(x: Any):
    if isinstance(x, (np.generic,)):
        return x.item()
    raise TypeError(type(x).__name__)
