"""Straight-line experiments: top speed (docs/physics.md#3-one-powertrain) and standing starts.

* :func:`power_drag_balance` -- top speed from power against drag, in NumPy/SciPy.
* :func:`top_speed_run` -- top speed of the full dynamics at full throttle.
* :func:`standing_start` -- 0-100 and 0-200 km/h, traction-limited and full-throttle.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import brentq

from f1_env.physics import dynamics
from f1_env.reference import qss
from f1_env.track.data import TrackData
from f1_env.track.geometry import Track
from validation.common import _default, _f
from validation.numpy_model import _car, _np_engine

KMH = 1.0 / 3.6  # m/s per km/h


def straight_track(length_m=6000.0, start_speed_mps=0.0) -> Track:
    """An open straight of ``length_m`` [m], half width 6 m, starting at ``start_speed_mps``."""
    return Track.from_curvature(
        [0.0, length_m], [0.0, 0.0], 6.0, False, name="straight", start_speed_mps=start_speed_mps
    )


def power_drag_balance(params=None):
    """Top speed (docs/physics.md#3-one-powertrain) re-derived in NumPy/SciPy: per gear, the speed
    [m/s] where the full-throttle force ``T(rpm) ratio eta / r_w`` meets drag
    ``rho C_D A V^2 / 2``, with the rpm of the road speed (no slip), the map by
    ``PchipInterpolator`` (clipped) and a hard cut at the rev limit (then that gear's top is the
    speed at the rev limit). The best gear is the fastest.
    Also the speed at which the shift schedule would leave each gear (upshift rpm).
    """
    params = _default(params)
    pt = params.powertrain
    torque = _np_engine(params)
    c = _car(params)
    rw, eta = _f(pt.wheel_radius_m), _f(pt.efficiency)
    limit = _f(pt.rev_limit_rpm)
    per_gear = []
    for ratio in np.asarray(pt.gear_ratios, float):
        rpm_of = lambda v: v / rw * ratio * 60.0 / (2.0 * math.pi)
        v_limit = limit / (ratio * 60.0 / (2.0 * math.pi)) * rw
        excess = lambda v: torque(rpm_of(v)) * ratio * eta / rw - 0.5 * c["rho"] * c["cda"] * v * v
        per_gear.append(brentq(excess, 1.0, v_limit) if excess(v_limit) < 0 else v_limit)
    best = int(np.argmax(per_gear))
    up = _f(pt.upshift_rpm)
    upshift = [up / (r * 60.0 / (2.0 * math.pi)) * rw for r in np.asarray(pt.gear_ratios, float)]
    return dict(
        balance_mps=float(per_gear[best]),
        balance_gear=best + 1,
        per_gear_mps=[float(v) for v in per_gear],
        upshift_speed_mps=upshift,
    )


def _straight_run(params, td, v0, throttle_fn, n_steps, dt_ctrl, n_sub):
    st = dynamics.initial_state(v0, params)

    def body(st, k):
        out = dynamics.outputs(st, 0.0, 0.0, params, td)
        thr = throttle_fn(out["slip_ratio_rear"], params)
        st2 = dynamics.advance(st, 0.0, thr, 0.0, params, td, dt_ctrl / n_sub, n_sub)
        o2 = dynamics.outputs(st2, thr, 0.0, params, td)
        return st2, dict(
            time_s=(k + 1) * dt_ctrl,
            speed_mps=o2["speed_mps"],
            gear=st2.gear + 1,
            engine_rpm=o2["engine_rpm"],
            slip_ratio_rear=o2["slip_ratio_rear"],
            throttle=thr,
            ax_mps2=o2["ax_mps2"],
            s_m=st2.s_m,
        )

    _, recs = jax.lax.scan(body, st, jnp.arange(n_steps))
    return recs


_straight_run_jit = jax.jit(_straight_run, static_argnums=(3, 4, 5, 6))


def _full_throttle(slip, params):
    return jnp.ones_like(slip)


def _traction_control(slip, params):
    """Throttle faded from 1 to 0 as the rear slip ratio goes from 0.9 to 1.3 x its peak."""
    ty = params.tyre
    target = jnp.tan(jnp.pi / (2.0 * ty.c_long)) / ty.b_long  # E = 0 peak; checked by tyre_peaks
    return jnp.clip((1.3 * target - slip) / (0.4 * target), 0.0, 1.0)


def top_speed_run(
    params=None, *, start_speed_mps=60.0, duration_s=60.0, control_hz=50.0, physics_hz=200.0
):
    """Top speed (docs/physics.md#3-one-powertrain): full throttle on a 6 km straight from
    ``start_speed_mps`` until the speed settles; compared with :func:`power_drag_balance`
    (independent) and :func:`f1_env.reference.qss.top_speed_mps` (the package's reference).

    Returns the top speed [m/s], the gear at top speed (1-based), how much the speed still
    changed over the last 5 s, and the predictions.
    """
    params = _default(params)
    td = TrackData.from_track(straight_track(6000.0, start_speed_mps))
    dt = 1.0 / control_hz
    n_sub = max(1, int(math.ceil(physics_hz / control_hz - 1e-9)))
    rec = jax.device_get(
        _straight_run_jit(
            params,
            td,
            float(start_speed_mps),
            _full_throttle,
            int(duration_s * control_hz),
            dt,
            n_sub,
        )
    )
    v = np.asarray(rec["speed_mps"], float)
    i = int(np.argmax(v))
    last5 = int(5.0 * control_hz)
    bal = power_drag_balance(params)
    return dict(
        top_speed_mps=float(v[i]),
        final_speed_mps=float(v[-1]),
        gear_at_top=int(rec["gear"][i]),
        engine_rpm_at_top=float(rec["engine_rpm"][i]),
        slip_ratio_at_top=float(rec["slip_ratio_rear"][i]),
        change_last_5s_mps=float(v[-1] - v[-1 - last5]),
        distance_m=float(rec["s_m"][-1]),
        qss_top_speed_mps=_f(qss.top_speed_mps(params)),
        **bal,
    )


def _crossing_time(t, v, target):
    i = int(np.argmax(v >= target))
    if v[i] < target:
        return math.nan
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (target - v[i - 1]) * (t[i] - t[i - 1]) / (v[i] - v[i - 1]))


def standing_start(params=None, *, duration_s=8.0, control_hz=1000.0, physics_hz=1000.0):
    """Times [s] from rest to 100 and 200 km/h on a straight.

    * ``traction``: throttle modulated by a slip-ratio controller on the rear slip (faded
      from 1 to 0 between 0.9 and 1.3 x the tyre's peak slip ratio), run at ``control_hz``
      because the wheel-spin mode is fast at low speed (launch control).
    * ``full_throttle``: pedal flat from rest (wheelspin, engine on the limiter).

    Also the largest engine speed seen [rpm] and the gears used.
    """
    params = _default(params)
    td = TrackData.from_track(straight_track(1000.0, 0.0))
    dt = 1.0 / control_hz
    n_sub = max(1, int(math.ceil(physics_hz / control_hz - 1e-9)))
    n = int(duration_s * control_hz)
    out = {}
    for name, fn in (("traction", _traction_control), ("full_throttle", _full_throttle)):
        rec = jax.device_get(_straight_run_jit(params, td, 0.0, fn, n, dt, n_sub))
        t = np.asarray(rec["time_s"], float)
        v = np.asarray(rec["speed_mps"], float)
        out[name] = dict(
            t_100_s=_crossing_time(t, v, 100.0 * KMH),
            t_200_s=_crossing_time(t, v, 200.0 * KMH),
            max_engine_rpm=float(np.max(rec["engine_rpm"])),
            max_slip_ratio=float(np.max(rec["slip_ratio_rear"])),
            gears_used=sorted(int(g) for g in np.unique(rec["gear"])),
            speed_at_end_mps=float(v[-1]),
        )
    return out
