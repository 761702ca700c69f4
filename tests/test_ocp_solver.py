"""The optimal lap's IPOPT glue: CasADi functions that read and write CasADi's buffers, and
the stall test that ends a solve going nowhere."""

from __future__ import annotations

import numpy as np
import pytest

from f1_env.ocp.ipopt import Stall, _casadi_function


def test_buffer_function_gives_its_sparse_and_dense_outputs_in_casadis_order():
    ca = pytest.importorskip("casadi")
    rng = np.random.default_rng(0)
    rows, cols = np.array([0, 2, 1, 2]), np.array([0, 0, 1, 2])
    sp = ca.Sparsity.triplet(3, 3, rows.tolist(), cols.tolist())
    vals = rng.normal(size=4)  # already in column-major order: (0,0), (2,0), (1,1), (2,2)
    fn = _casadi_function(
        "t",
        [ca.Sparsity.dense(2, 1), ca.Sparsity.dense(0, 1)],
        [sp, ca.Sparsity.dense(2, 1)],
        lambda x, p: [vals * x[0], x * x[1]],
    )
    x = ca.MX.sym("x", 2)
    outer = ca.Function("outer", [x], fn(x, ca.MX(0, 1)))  # as nlpsol calls it
    a, b = outer(np.array([2.0, 3.0]))
    dense = np.zeros((3, 3))
    dense[rows, cols] = 2.0 * vals
    np.testing.assert_array_equal(np.asarray(ca.DM(a).full()), dense)
    np.testing.assert_array_equal(np.asarray(b.full()).ravel(), [6.0, 9.0])


def _stops(viols, window=5):
    stall = Stall(window, lbg=np.array([0.0, -np.inf]), ubg=np.array([0.0, 0.0]))
    # g = (equality defect, inequality g <= 0): the violation is max(|g0|, g1, 0)
    return [stall(np.array([v, -1.0])) for v in viols]


def test_stall_stops_a_solve_whose_violation_stays_above_its_best():
    plateau = [10.0, 1.0, 0.15, 0.2] + [0.7, 0.75, 0.72, 0.8, 0.71, 0.7]
    out = _stops(plateau)
    # iterations 3-7 (0.2 and on), all above 0.9 x 0.15, the best before them
    assert out.index(True) == 7


def test_stall_lets_a_falling_violation_and_a_feasible_one_go_on():
    assert not any(_stops([10.0 * 0.8**k for k in range(40)]))  # 20 % less an iteration
    # wandering near feasibility while the optimality error falls
    near = [1.0, 1e-2, 1e-9] + [1e-8, 1e-7, 5e-9, 1e-6] * 10
    assert not any(_stops(near))
    # the inequality counts only when it is violated
    stall = Stall(2, lbg=np.array([-np.inf]), ubg=np.array([0.0]))
    assert not any(stall(np.array([-5.0])) for _ in range(10))
    assert stall.history == [0.0] * 10
