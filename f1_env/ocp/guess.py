"""The mesh and the warm start of the minimum-time lap: the OCP's curvature, the bounds and
scales of every variable, the first guess (the QSS reference's lap, or a coarser mesh's), and
the packing of the NLP's variables."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from f1_env.ocp.model import PEDAL_RATE_MAX_1PS, has_mguk
from f1_env.ocp.nlp import BICYCLE_SCALE
from f1_env.ocp.result import OptimalLap
from f1_env.physics import dynamics


def bounds_and_guess(
    model, track, mesh_kappa, params, s_nodes, h, profile, v0, gear0, edge_margin_m
):
    """Scales, bounds and the QSS warm start, all in physical units."""
    n_nodes = s_nodes.size
    left = np.interp(s_nodes, track.s_m, track.half_width_left_m) - edge_margin_m
    right = np.interp(s_nodes, track.s_m, track.half_width_right_m) - edge_margin_m
    # Never past CENTRE_MARGIN of the way to the centre of curvature, on the inside of a bend:
    # there 1 - n kappa, which divides the progress rate, reaches zero. Only a surveyed edge
    # that folds over itself in a tight hairpin (a wider half width than the radius) is cut.
    k_in = interval_max(track, mesh_kappa, s_nodes)
    left = np.minimum(left, CENTRE_MARGIN / np.maximum(k_in[0], 1e-9))
    right = np.minimum(right, CENTRE_MARGIN / np.maximum(k_in[1], 1e-9))
    s_prof = np.asarray(profile.s_m)
    v_ref = np.interp(s_nodes, s_prof, np.asarray(profile.speed_mps))
    a_ref = np.interp(s_nodes, s_prof, np.asarray(profile.accel_mps2))
    kappa = np.interp(s_nodes, track.s_m, mesh_kappa)
    v_ref[0] = v0
    guess = _axle_guess if model == "axle" else _point_mass_guess
    y_scale, u_scale, y_lo, y_hi, u_lo, u_hi, guess_y, guess_u, x0, x0_lo, x0_hi = guess(
        params, n_nodes, h, v_ref, a_ref, kappa, v0
    )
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


def _axle_guess(params, n_nodes, h, v_ref, a_ref, kappa, v0):
    """The axle model's scales, bounds and QSS warm start (``BICYCLE_STATES``, the rates of
    steer and pedals, the MGU-K's deployment when the car has one)."""
    st = params.steering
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
    guess_u = np.stack([np.diff(steer), np.diff(throttle), np.diff(brake)], axis=1) / dt[:, None]
    guess_u = np.clip(guess_u, u_lo, u_hi)
    if has_mguk(params):  # deploy with the throttle to start with
        u_scale = np.append(u_scale, 1.0)
        u_lo, u_hi = np.append(u_lo, 0.0), np.append(u_hi, 1.0)
        guess_u = np.concatenate([guess_u, throttle[:-1, None]], axis=1)
    x0 = guess_y[0].copy()
    x0_lo, x0_hi = x0.copy(), x0.copy()
    x0_lo[8:], x0_hi[8:] = 0.0, 1.0  # the pedals at the start are free
    return y_scale, u_scale, y_lo, y_hi, u_lo, u_hi, guess_y, guess_u, x0, x0_lo, x0_hi


def _point_mass_guess(params, n_nodes, h, v_ref, a_ref, kappa, v0):
    """The point mass's scales, bounds and QSS warm start: ``(n, chi, v)``, the tyre
    accelerations along and normal to the path."""
    y_scale = np.array([5.0, 0.2, 50.0])
    u_scale = np.array([20.0, 20.0])
    y_lo = np.array([np.nan, -0.5 * np.pi, 1.0])
    y_hi = np.array([np.nan, 0.5 * np.pi, 150.0])
    u_lo = np.array([-100.0, -100.0])
    u_hi = np.array([100.0, 100.0])
    guess_y = np.stack([np.zeros(n_nodes), np.zeros(n_nodes), v_ref], axis=1)
    drag = np.asarray(dynamics.drag_n(jnp.asarray(v_ref), params)) / float(params.chassis.mass_kg)
    guess_u = np.stack([(a_ref + drag)[:-1], (v_ref * v_ref * kappa)[:-1]], axis=1)
    x0 = np.array([0.0, 0.0, v0])
    x0_lo, x0_hi = x0, x0
    return y_scale, u_scale, y_lo, y_hi, u_lo, u_hi, guess_y, guess_u, x0, x0_lo, x0_hi


CENTRE_MARGIN = 0.8  # the line keeps within this share of the radius on the inside
MESH_CURVATURE_WINDOW_M = 10.0  # the OCP's curvature is averaged over this length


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


def interval_max(track, kappa, s_nodes):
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


def guess_from(coarse: OptimalLap, b, s_nodes, h, params):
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


def stage_interp(nodes_arr, s_nodes, s_stage):
    return np.stack(
        [np.interp(s_stage, s_nodes, nodes_arr[:, i]) for i in range(nodes_arr.shape[1])], axis=-1
    )


def pack(layout, x0, u, ys):
    """Physical (x0, u (n_int, nu), ys (n_int, 2, ny)) -> z (unscaled)."""
    z = np.empty(layout.nz)
    z[: layout.ny] = x0
    w = np.concatenate([u, ys.reshape(layout.n_int, -1)], axis=1)
    z[layout.w_index()] = w
    return z
