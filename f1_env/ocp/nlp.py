"""The collocation NLP: its variable layout, scaling, and the jitted JAX kernels that give
IPOPT values, sparse Jacobians and exact Hessians."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from f1_env.ocp.model import (
    BICYCLE_STATES,
    GRIP_MARGIN,
    NUM_STAGES,
    POINT_MASS_STATES,
    RADAU_A,
    RADAU_B,
    RADAU_C,
    REV_MARGIN_RPM,
    _point_mass_path,
    _point_mass_spatial,
    spatial_derivatives,
    store_power_w,
)
from f1_env.physics import dynamics
from f1_env.physics import powertrain as ptm
from f1_env.physics.params import VehicleParams
from f1_env.track import data as track_data
from f1_env.track.data import TrackData


@dataclasses.dataclass(frozen=True)
class Layout:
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
        prev_end = self.w_index()[:-1, self.nu + self.ny :]
        start[1:] = prev_end
        return start

    def stage_states(self, z):
        w = z[self.w_index()]
        u = w[:, : self.nu]
        ys = w[:, self.nu :].reshape(self.n_int, NUM_STAGES, self.ny)
        return u, ys


# Typical magnitude of each bicycle state (the NLP's variables are divided by it).
BICYCLE_SCALE = (5.0, 0.2, 50.0, 2.0, 1.0, 150.0, 20.0, 0.1, 1.0, 1.0)
_BATCH = 256  # collocation points per kernel call: one compiled shape for every mesh and track


def ellipse_utilisation(y, s_m, gear, in_shift, params: VehicleParams, td: TrackData, deploy=None):
    """Tyre demand over the friction ellipse, (front, rear): ``(hypot(Fx, Fy) / (mu(Fz) Fz))^2``
    of the forces *before* eq. (6) caps them (:func:`f1_env.physics.dynamics.forces`)."""
    x = jnp.concatenate([jnp.reshape(s_m, (1,)).astype(y.dtype), y[:7]])
    drs = dynamics.drs_open(td, s_m, y[9])
    f = dynamics.forces(x, y[7], y[8], y[9], gear, in_shift, params, drs=drs, deploy=deploy)
    front = (f["fx_front_raw_n"] ** 2 + f["fy_front_raw_n"] ** 2) / f["grip_front_n"] ** 2
    rear = (f["fx_rear_raw_n"] ** 2 + f["fy_rear_raw_n"] ** 2) / f["grip_rear_n"] ** 2
    return jnp.stack([front, rear])


def _point_outputs(model, y, u, s, gear, shift, margin, params, td, slip_max=None):
    """Per collocation point: ``[dy/ds (ny), 1/s_dot, path constraints (nc)]``, then with an
    MGU-K (a fourth control) its energy per metre [MJ/m] (integrated: the lap's energy).
    With ``slip_max`` the axle model's last path constraint bounds the rear wheel's slip
    ratio, ``|slip| <= slip_max``."""
    if model == "axle":
        f, s_dot = spatial_derivatives(y, u, s, gear, shift, params, td)
        deploy = u[3] if u.shape[0] > 3 else None
        # Inside the ellipse by a hair: eq. (6)'s cap, min(1, limit / demand), has its kink on
        # the ellipse, and the interior-point iterates must not straddle it.
        demand = ellipse_utilisation(y, s, gear, shift, params, td, deploy) - (1.0 - margin) ** 2
        # Short of where the rev limiter has cut the torque to zero (a dead band: no gradient).
        pt = params.powertrain
        cut_rpm = pt.rev_limit_rpm + pt.rev_limit_band_rpm - REV_MARGIN_RPM
        revs = (ptm.engine_rpm(y[5], gear, pt) - cut_rpm) / 1000.0
        parts = [f, (1.0 / s_dot)[None], demand, revs[None]]
        if slip_max is not None:  # the rear wheel's slip ratio, as the tyre sees it
            slip = dynamics.slip_ratio(y[5], y[2], pt.wheel_radius_m)
            parts.append(((slip / slip_max) ** 2 - 1.0)[None])
        if deploy is not None:
            parts.append((store_power_w(y, u, gear, shift, params) * 1e-6 / s_dot)[None])
        return jnp.concatenate(parts)
    f, s_dot = _point_mass_spatial(y, u, s, params, td)
    drs = td.drs_zone(s)
    return jnp.concatenate([f, (1.0 / s_dot)[None], _point_mass_path(y, u, params, drs)])


def _make_kernels(model):
    ny = len(BICYCLE_STATES) if model == "axle" else len(POINT_MASS_STATES)

    def out(v, d, params, td):
        return _point_outputs(
            model,
            v[:ny],
            v[ny:],
            d["s"],
            d["gear"],
            d["shift"],
            d["margin"],
            params,
            td,
            d.get("slip_max"),  # a key of the points' data only with the bound
        )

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


class Problem:
    """The NLP of one model, mesh, gear schedule and parameter set, in scaled variables.

    Derivatives come from JAX per collocation point (``jacfwd``, ``hessian``; float64) and are
    assembled into the interval blocks here: the defects ``Y_i - x - h sum_j a_ij f(Y_j, u)``
    are linear in ``x`` and in ``Y`` except through ``f``.
    """

    def __init__(
        self,
        model,
        layout: Layout,
        y_scale,
        u_scale,
        params,
        td,
        s_nodes,
        h,
        schedule,
        reg,
        grip_margin=GRIP_MARGIN,
        energy_limit=False,
        max_slip_ratio=None,
    ):
        self.model, self.layout = model, layout
        # With an MGU-K: one more output per point (its energy per metre), whose integral over
        # the lap is the last constraint (the energy per lap).
        self.ni = 1 if energy_limit else 0
        self.ys, self.us = np.asarray(y_scale, float), np.asarray(u_scale, float)
        # The kernels compile once per shape of the track's grid: pad it to the next power of
        # two, so that circuits of similar length share their programs.
        n_grid = td.curvature_1pm.shape[0]
        td = track_data.padded(td, 1 << (n_grid - 1).bit_length())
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
        self.pts = dict(
            s=padded(s_pts),
            gear=padded(gear),
            shift=padded(shift),
            margin=np.full(n_pts + pad, float(grip_margin)),
        )
        if max_slip_ratio is not None:  # one more path constraint per point (layout.nc)
            self.pts["slip_max"] = np.full(n_pts + pad, float(max_slip_ratio))
        self.kernels = _kernels(model)
        self.sc_v = np.concatenate([self.ys, self.us])  # scale of a point's (y, u)
        self.no = ly.ny + 1 + ly.nc + self.ni
        self.ng = ly.n_int * ly.ng_int + self.ni
        self._sparsity()
        self._cache = {}
        self._chunks = None

    # ---- per-point evaluation in chunks of _BATCH
    def _points(self, z):
        u, ys = self.layout.stage_states(z)  # scaled
        y = ys.reshape(self.n_pts, -1) * self.ys
        uu = np.repeat(u, NUM_STAGES, axis=0) * self.us
        v = np.concatenate([y, uu], axis=1)
        return np.concatenate([v, np.repeat(v[-1:], self.pad, axis=0)])

    def _run(self, kernel, v, extra=None):
        if self._chunks is None:  # the points' fixed data, on the device once per problem
            self._chunks = [
                {k: jnp.asarray(a[i : i + _BATCH]) for k, a in self.pts.items()}
                for i in range(0, v.shape[0], _BATCH)
            ]
        outs = []
        for c, d in enumerate(self._chunks):
            i = c * _BATCH
            if extra is not None:
                d = dict(d, rho=extra[i : i + _BATCH])
            outs.append(np.asarray(kernel(v[i : i + _BATCH], d, self.params, self.td)))
        return np.concatenate(outs)[: self.n_pts]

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
        f = o[:, :, : ly.ny]
        _, ys = ly.stage_states(z)
        x = z[ly.x_index()]
        defects = ys - x[:, None, :] - self.h * np.einsum("ij,kjn->kin", RADAU_A, f) / self.ys
        parts = [defects.reshape(ly.n_int, -1)]
        if ly.nc:
            parts.append(o[:, :, ly.ny + 1 : ly.ny + 1 + ly.nc].reshape(ly.n_int, -1))
        g = np.concatenate(parts, axis=1).reshape(-1)
        if self.ni:
            g = np.append(g, self.h * np.sum(o[:, :, -1] @ RADAU_B))
        return g

    def energy(self, z):
        """The MGU-K's energy over the lap [MJ] (with an energy limit)."""
        o = self._values(z).reshape(self.layout.n_int, NUM_STAGES, self.no)
        return float(self.h * np.sum(o[:, :, -1] @ RADAU_B))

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
        jac = (
            self._run(self.kernels[1], self._points(z)).reshape(
                ly.n_int, NUM_STAGES, self.no, ly.ny + ly.nu
            )
            * self.sc_v
        )
        u, _ = ly.stage_states(z)
        gw = self._integral_grad(jac, ly.ny)  # of the time, sum of h b_j / s_dot
        gw[:, : ly.nu] += self.h * np.asarray(self.reg[1](jnp.asarray(u * self.us))) * self.us
        g = np.zeros(ly.nz)
        g[ly.w_index()] = gw
        return g

    def _integral_grad(self, jac, out):
        """(n_int, nw): the gradient of ``h sum_k sum_j b_j o_kj[out]`` in each interval's own
        (scaled) variables, from the per-point Jacobians ``jac`` (n_int, 2, no, ny+nu)."""
        ly = self.layout
        d = jac[:, :, out]  # (n_int, 2, ny+nu)
        gw = np.zeros((ly.n_int, ly.nw))
        gw[:, : ly.nu] = self.h * np.einsum("j,kjv->kv", RADAU_B, d[:, :, ly.ny :])
        for j in range(NUM_STAGES):
            sl = slice(ly.nu + j * ly.ny, ly.nu + (j + 1) * ly.ny)
            gw[:, sl] = self.h * RADAU_B[j] * d[:, j, : ly.ny]
        return gw

    def _jac_blocks(self, z):
        """(jx (n_int, ng_int, ny), jw (n_int, ng_int, nw), the energy row's (n_int, nw) or
        None) in scaled variables."""
        ly = self.layout
        ny, nu = ly.ny, ly.nu
        jac = (
            self._run(self.kernels[1], self._points(z)).reshape(
                ly.n_int, NUM_STAGES, self.no, ny + nu
            )
            * self.sc_v
        )
        je = self._integral_grad(jac, self.no - 1) if self.ni else None
        jf = jac[:, :, :ny] / self.ys[:, None]  # d(f / ys)/d(scaled y, u)
        jw = np.zeros((ly.n_int, ly.ng_int, ly.nw))
        eye = np.eye(ny)
        for i in range(NUM_STAGES):
            rows = slice(i * ny, (i + 1) * ny)
            jw[:, rows, :nu] = -self.h * np.einsum("j,kjnv->knv", RADAU_A[i], jf[:, :, :, ny:])
            for j in range(NUM_STAGES):
                cols = slice(nu + j * ny, nu + (j + 1) * ny)
                jw[:, rows, cols] = (eye if i == j else 0.0) - self.h * RADAU_A[i, j] * jf[
                    :, j, :, :ny
                ]
        if ly.nc:
            jc = jac[:, :, ny + 1 : ny + 1 + ly.nc]  # (n_int, 2, nc, ny+nu)
            for j in range(NUM_STAGES):
                rows = slice(NUM_STAGES * ny + j * ly.nc, NUM_STAGES * ny + (j + 1) * ly.nc)
                jw[:, rows, :nu] = jc[:, j, :, ny:]
                cols = slice(nu + j * ny, nu + (j + 1) * ny)
                jw[:, rows, cols] = jc[:, j, :, :ny]
        jx = np.zeros((ly.n_int, ly.ng_int, ny))
        for i in range(NUM_STAGES):
            jx[:, i * ny : (i + 1) * ny] = -eye
        return jx, jw, je

    def jac_values(self, z):
        jx, jw, je = self._jac_blocks(z)
        parts = [jx[:, self._jmask_x].ravel(), jw.reshape(-1)]
        if je is not None:
            parts.append(je.reshape(-1))
        return np.concatenate(parts)[self.jac_order]

    def hess_values(self, z, lam_f, lam_g):
        ly = self.layout
        ny, nu = ly.ny, ly.nu
        lam_g = np.asarray(lam_g)
        lg = lam_g[: ly.n_int * ly.ng_int].reshape(ly.n_int, ly.ng_int)
        lam_d = lg[:, : NUM_STAGES * ny].reshape(ly.n_int, NUM_STAGES, ny)
        rho = np.zeros((ly.n_int, NUM_STAGES, self.no))
        # defect_i = ... - h sum_j a_ij f_j / ys  ->  weight of f_j: -h sum_i a_ij lam_i / ys
        rho[:, :, :ny] = -self.h * np.einsum("ij,kin->kjn", RADAU_A, lam_d) / self.ys
        rho[:, :, ny] = lam_f * self.h * RADAU_B
        if ly.nc:
            rho[:, :, ny + 1 : ny + 1 + ly.nc] = lg[:, NUM_STAGES * ny :].reshape(
                ly.n_int, NUM_STAGES, ly.nc
            )
        if self.ni:
            rho[:, :, -1] = lam_g[-1] * self.h * RADAU_B
        rho = rho.reshape(self.n_pts, self.no)
        rho = np.concatenate([rho, np.zeros((self.pad, self.no))])
        hp = self._run(self.kernels[2], self._points(z), rho).reshape(
            ly.n_int, NUM_STAGES, ny + nu, ny + nu
        ) * np.outer(self.sc_v, self.sc_v)
        hb = np.zeros((ly.n_int, ly.nw, ly.nw))
        u, _ = ly.stage_states(z)
        hb[:, :nu, :nu] = hp[:, :, ny:, ny:].sum(1) + lam_f * self.h * np.asarray(
            self.reg[2](jnp.asarray(u * self.us))
        ) * np.outer(self.us, self.us)
        for j in range(NUM_STAGES):
            sl = slice(nu + j * ny, nu + (j + 1) * ny)
            hb[:, sl, sl] = hp[:, j, :ny, :ny]
            hb[:, sl, :nu] = hp[:, j, :ny, ny:]
            hb[:, :nu, sl] = hp[:, j, ny:, :ny]
        iu, ju = self._hess_tri
        return hb[:, iu, ju].ravel()[self.hess_order]

    def _sparsity(self):
        ly = self.layout
        rows = np.arange(ly.n_int)[:, None] * ly.ng_int + np.arange(ly.ng_int)[None, :]
        xi, wi = ly.x_index(), ly.w_index()
        jr_x = np.broadcast_to(rows[:, :, None], (ly.n_int, ly.ng_int, ly.ny))
        jc_x = np.broadcast_to(xi[:, None, :], (ly.n_int, ly.ng_int, ly.ny))
        mask_x = np.zeros((ly.ng_int, ly.ny), bool)
        for j in range(NUM_STAGES):
            mask_x[j * ly.ny : (j + 1) * ly.ny] |= np.eye(ly.ny, dtype=bool)
        jr_w = np.broadcast_to(rows[:, :, None], (ly.n_int, ly.ng_int, ly.nw))
        jc_w = np.broadcast_to(wi[:, None, :], (ly.n_int, ly.ng_int, ly.nw))
        self._jmask_x = mask_x
        r = [jr_x[:, mask_x].ravel(), jr_w.reshape(-1)]
        c = [jc_x[:, mask_x].ravel(), jc_w.reshape(-1)]
        if self.ni:  # the energy row: every interval's own variables
            r.append(np.full(wi.size, ly.n_int * ly.ng_int))
            c.append(wi.reshape(-1))
        r, c = np.concatenate(r), np.concatenate(c)
        self.jac_rows, self.jac_cols, self.jac_order = _ccs(r, c)
        iu, ju = np.triu_indices(ly.nw)
        self._hess_tri = (iu, ju)
        self.hess_rows, self.hess_cols, self.hess_order = _ccs(wi[:, iu].ravel(), wi[:, ju].ravel())


def _ccs(rows, cols):
    """Sort triplets into CasADi's column-major order: (rows, cols, permutation)."""
    order = np.lexsort((rows, cols))
    return rows[order], cols[order], order
