"""CasADi glue: JAX kernels as CasADi callbacks, and the IPOPT solve."""

from __future__ import annotations

import time

import numpy as np

from f1_env.ocp.nlp import Problem


def _casadi_function(name, sp_in, sp_out, fun):
    """A CasADi function of numpy arrays: ``fun`` takes each input's values (dense, or a
    sparse input's nonzeros) and returns each output's (a sparse output's nonzeros in
    CasADi's column-major order). It reads and writes CasADi's own buffers
    (``eval_buffer``): building a ``DM`` of the values instead cost 2 ms a call, 16 s of a
    176 s solve (Spa, 40 m mesh)."""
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

        def has_eval_buffer(self):
            return True

        def eval_buffer(self, arg, res):
            ins = [
                np.zeros(sp.nnz()) if a is None or not sp.nnz() else np.frombuffer(a, float).copy()
                for sp, a in zip(sp_in, arg)
            ]
            for r, v in zip(res, fun(*ins)):
                if r is not None:  # CasADi asks for each output it needs
                    np.frombuffer(r, float)[:] = np.asarray(v, float).reshape(-1)
            return 0

    return _Cb()


def solve_nlp(
    problem: Problem,
    z0,
    lbz,
    ubz,
    lbg,
    ubg,
    ipopt_options,
    lam_g0=None,
    on_iteration=None,
    lam_x0=None,
    stall_iterations=None,
):
    """One IPOPT solve; ``on_iteration()`` is called at each Hessian evaluation (one per
    IPOPT iteration). With ``stall_iterations`` the solve stops (``User_Requested_Stop``)
    when the constraint violation has stayed above 90 % of its best, and above
    :attr:`Stall.FEASIBLE`, for that many iterations (:class:`Stall`). Returns ``(z, lam_g,
    stats, seconds, lam_x)``."""
    import casadi as ca

    def hess_lag(z, p, lf, lg):
        if on_iteration is not None:
            on_iteration()
        return [problem.hess_values(z, float(lf[0]), lg)]

    ly = problem.layout
    ng = problem.ng
    sx, sp0 = ca.Sparsity.dense(ly.nz, 1), ca.Sparsity.dense(0, 1)
    s1 = ca.Sparsity.dense(1, 1)
    sg = ca.Sparsity.dense(ng, 1)
    sj = ca.Sparsity.triplet(ng, ly.nz, problem.jac_rows.tolist(), problem.jac_cols.tolist())
    sh = ca.Sparsity.triplet(ly.nz, ly.nz, problem.hess_rows.tolist(), problem.hess_cols.tolist())
    assert sj.nnz() == problem.jac_rows.size and sh.nnz() == problem.hess_rows.size
    fns = dict(
        f=_casadi_function("ocp_f", [sx, sp0], [s1], lambda z, p: [problem.f(z)]),
        g=_casadi_function("ocp_g", [sx, sp0], [sg], lambda z, p: [problem.g(z)]),
        grad_f=_casadi_function(
            "ocp_grad_f", [sx, sp0], [s1, sx], lambda z, p: [problem.f(z), problem.grad_values(z)]
        ),
        jac_g=_casadi_function(
            "ocp_jac_g", [sx, sp0], [sg, sj], lambda z, p: [problem.g(z), problem.jac_values(z)]
        ),
        hess_lag=_casadi_function("ocp_hess_l", [sx, sp0, s1, sg], [sh], hess_lag),
    )
    zs = ca.MX.sym("z", ly.nz)
    nlp = {"x": zs, "f": fns["f"](zs, ca.MX(0, 1)), "g": fns["g"](zs, ca.MX(0, 1))}
    opts = {
        "grad_f": fns["grad_f"],
        "jac_g": fns["jac_g"],
        "hess_lag": fns["hess_lag"],
        "calc_lam_p": False,
        "calc_lam_x": False,
        "no_nlp_grad": True,
        "print_time": False,
        "error_on_fail": False,
        "ipopt": dict(ipopt_options),
    }
    if stall_iterations:
        stall = Stall(int(stall_iterations), np.asarray(lbg, float), np.asarray(ubg, float))
        sp_out = ca.nlpsol_out()  # the iterate, as the solver's outputs
        shapes = dict(x=sx, f=s1, g=sg, lam_x=sx, lam_g=sg, lam_p=sp0)
        fns["stall"] = _casadi_function(
            "ocp_stall",
            [shapes[k] for k in sp_out],
            [s1],
            lambda *a: [float(stall(dict(zip(sp_out, a))["g"]))],
        )
        opts["iteration_callback"] = fns["stall"]
    solver = ca.nlpsol("ocp", "ipopt", nlp, opts)
    kw = dict(x0=z0, lbx=lbz, ubx=ubz, lbg=lbg, ubg=ubg)
    if lam_g0 is not None:
        kw["lam_g0"] = lam_g0
    if lam_x0 is not None:
        kw["lam_x0"] = lam_x0
    t0 = time.perf_counter()
    sol = solver(**kw)
    elapsed = time.perf_counter() - t0
    stats = solver.stats()
    _ = fns  # the callbacks must outlive the solve
    return (
        np.asarray(sol["x"]).ravel(),
        np.asarray(sol["lam_g"]).ravel(),
        stats,
        elapsed,
        np.asarray(sol["lam_x"]).ravel(),
    )


class Stall:
    """Whether an IPOPT solve has stalled: its constraint violation ``max(lbg - g, g - ubg,
    0)`` has stayed above 90 % of its best before the last ``window`` iterations, and above
    :attr:`FEASIBLE`, for all of them (near a solution the violation wanders at 1e-10 to
    1e-6 while the optimality error falls: not a stall).

    A gear schedule that holds the car in a gear into the rev limiter makes IPOPT cycle so,
    far from a solution: Spa, 2022 car, 40 m mesh, the schedule of the QSS lap, IPOPT's
    primal infeasibility down to 0.15 in 20 iterations, then between 0.07 and 2 until its
    500th. The iterate is still a good guess of the speeds, so the solve is better stopped
    there and the schedule renewed from it (that lap: 244 iterations in all instead of 652,
    the same schedule and lap in the end)."""

    FEASIBLE = 1e-3  # in the scaled constraints: a defect of a thousandth of a state's scale

    def __init__(self, window: int, lbg, ubg):
        self.window, self.lbg, self.ubg = window, lbg, ubg
        self.history: list[float] = []

    def __call__(self, g) -> bool:
        g = np.asarray(g, float)
        viol = float(max(np.max(self.lbg - g, initial=0.0), np.max(g - self.ubg, initial=0.0)))
        self.history.append(viol)
        h, w = self.history, self.window
        recent = min(h[-w:]) if len(h) > w else 0.0
        return recent > self.FEASIBLE and recent > 0.9 * min(h[:-w])
