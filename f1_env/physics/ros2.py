"""ROS2, the L-stable second-order Rosenbrock method (Verwer et al. 1999;
docs/physics.md#integrator), for a state whose stiff part is two small blocks of its Jacobian
(the car's wheel-spin / load-transfer loop and its tyre-slip loop: :mod:`f1_env.physics.dynamics`).
The matrices are nested tuples of rows and inverted by their adjugates, so that a batched
(``vmap``-ed) step stays elementwise arithmetic on arrays of the batch."""

from __future__ import annotations

import numpy as np
from jax.ad_checkpoint import checkpoint_name

STAGE = "ros2_stage"  # the checkpoint_name of the values every later stage of a step reads

# ROS2's gamma = 1 + 1/sqrt(2), in float32 (numpy's: importing the model starts no JAX backend).
_GAMMA = np.float32(1.0) + np.float32(1.0) / np.sqrt(np.float32(2.0))


def _inv3(w):
    """Inverse of a 3x3 matrix given as nested tuples of rows, by its adjugate (the same)."""
    c00 = w[1][1] * w[2][2] - w[1][2] * w[2][1]
    c01 = w[1][2] * w[2][0] - w[1][0] * w[2][2]
    c02 = w[1][0] * w[2][1] - w[1][1] * w[2][0]
    det = w[0][0] * c00 + w[0][1] * c01 + w[0][2] * c02
    adj = (
        (c00, w[0][2] * w[2][1] - w[0][1] * w[2][2], w[0][1] * w[1][2] - w[0][2] * w[1][1]),
        (c01, w[0][0] * w[2][2] - w[0][2] * w[2][0], w[0][2] * w[1][0] - w[0][0] * w[1][2]),
        (c02, w[0][1] * w[2][0] - w[0][0] * w[2][1], w[0][0] * w[1][1] - w[0][1] * w[1][0]),
    )
    inv = 1.0 / det  # one division: XLA keeps every divide with several users a kernel
    return tuple(tuple(e * inv for e in row) for row in adj)


def _inv2(w):
    """Inverse of a 2x2 matrix given as nested tuples of rows."""
    inv = 1.0 / (w[0][0] * w[1][1] - w[0][1] * w[1][0])
    return ((w[1][1] * inv, -w[0][1] * inv), (-w[1][0] * inv, w[0][0] * inv))


def _identity_minus(scale, block):
    """``I - scale * block`` for a square block of nested tuples of rows."""
    return tuple(
        tuple((1.0 if i == j else 0.0) - scale * e for j, e in enumerate(row))
        for i, row in enumerate(block)
    )


def step(fun, x, h, blocks, layout):
    """One step of ROS2 (Verwer et al. 1999: L-stable, order 2 for any step matrix) for the
    autonomous ``x' = fun(x)``, with the block step matrix ``W = I - gamma h J``: ``blocks``,
    a 3x3 and a 2x2 block of ``J`` (:func:`f1_env.physics.dynamics.step_matrix_entries`) over
    the state components ``layout = (three indices, two indices)``; identity on the other
    components, which are integrated explicitly.

    ``x`` and ``fun``'s value are tuples of the state's components (structure of arrays):
    batched by ``vmap``, every component stays one array of the batch, where a stacked state
    vector made XLA fuse the whole right-hand side into the stacking, evaluated once for each
    of its rows."""
    (long, lat), (long_idx, lat_idx) = blocks, layout
    wl = _inv3(_identity_minus(_GAMMA * h, long))
    wy = _inv2(_identity_minus(_GAMMA * h, lat))

    def solve(rhs):
        a, b, c = (rhs[k] for k in long_idx)
        lo = tuple(w[0] * a + w[1] * b + w[2] * c for w in wl)
        d, e = (rhs[k] for k in lat_idx)
        la = tuple(w[0] * d + w[1] * e for w in wy)
        out = list(rhs)
        for k, v in zip((*long_idx, *lat_idx), (*lo, *la)):
            out[k] = v
        return tuple(out)

    # Each stage is read by every later one; named, so that a program built from this step
    # can have each computed once (the batched env: f1_env.accel.fusion).
    k1 = checkpoint_name(solve(checkpoint_name(fun(x), STAGE)), STAGE)
    f2 = checkpoint_name(fun(tuple(xi + h * ki for xi, ki in zip(x, k1))), STAGE)
    k2 = solve(tuple(fi - 2.0 * ki for fi, ki in zip(f2, k1)))
    return tuple(xi + h * (1.5 * a + 0.5 * b) for xi, a, b in zip(x, k1, k2))
