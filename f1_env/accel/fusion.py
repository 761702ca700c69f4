"""Values a batched program computes once: :func:`computed_once`.

XLA's CPU compiler fuses elementwise operations into kernels, and an elementwise value read by
several kernels is recomputed in each of them (it is "duplicated" into its readers) unless it
is an operation XLA counts as expensive (a divide, a square root, a ``tanh``...). A substep of
the car is such a graph: each of the eight state components of a ROS2 step reads the whole
right-hand side through the stage values, so the batched step (``vmap``) executed about 4.8
times the operations of its jaxpr (56 600 against 11 900 a step and car at 4 substeps, as
counted in the optimized HLO).

The model names such values with JAX's own label for an intermediate,
``jax.ad_checkpoint.checkpoint_name`` (the identity in every program; the ROS2 stages are
:data:`f1_env.physics.dynamics.ROS2_STAGE`), and knows nothing of XLA. :func:`computed_once`
rewrites a function's jaxpr where the program is built (the batched env's step): every float
value of the given names is divided by ``one``, a runtime 1.0 that the program takes as an
argument. A divide by exactly 1 leaves every value bit for bit as it is (IEEE 754;
subnormals are flushed to zero, as by every float operation of XLA's CPU code), but XLA
cannot fold it away and does not duplicate it, so the value is written to a buffer by one
kernel and read by the others. Everything else is bound as traced. The values are the same;
the programs' kernels differ, so float32 results can differ in their last bits where XLA
contracts a multiply and an add differently.

``jax.lax.optimization_barrier`` would be the named tool for this, but XLA's CPU pipeline
removes it before fusion, and the kernels come out the same.

Use::

    stepped = fusion.computed_once(jax.vmap(step), (dynamics.ROS2_STAGE,))
    jax.jit(stepped)(state, action, fusion.ONE)  # one more argument: the runtime 1.0

The rewrite is for forward evaluation (the batch); differentiate the function itself.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.extend import core as jcore

from f1_env.accel.jaxpr_eval import eval_rewritten

ONE = np.float32(1.0)
"""The runtime 1.0 to pass as the last argument of a :func:`computed_once` function."""


def _sub_jaxprs(eqn):
    for v in eqn.params.values():
        for x in v if isinstance(v, (tuple, list)) else (v,):
            if isinstance(x, jcore.ClosedJaxpr):
                yield x.jaxpr
            elif isinstance(x, jcore.Jaxpr):
                yield x


def _names_in(jaxpr, names: frozenset) -> bool:
    """Whether ``jaxpr`` (or one nested in it) holds a ``name`` equation of ``names``."""
    return any(
        (eqn.primitive.name == "name" and eqn.params["name"] in names)
        or any(_names_in(sub, names) for sub in _sub_jaxprs(eqn))
        for eqn in jaxpr.eqns
    )


def _scan(eqn, args, one, names):
    """The scan of ``eqn`` again, its body rewritten."""
    p = eqn.params
    n_consts, n_carry = p["num_consts"], p["num_carry"]
    consts, carry, xs = (
        args[:n_consts],
        args[n_consts : n_consts + n_carry],
        args[n_consts + n_carry :],
    )
    body = p["jaxpr"]

    def step(c, x):
        out = _eval(body.jaxpr, body.consts, [*consts, *c, *x], one, names)
        return out[:n_carry], out[n_carry:]

    final, ys = lax.scan(
        step, list(carry), list(xs), length=p["length"], reverse=p["reverse"], unroll=p["unroll"]
    )
    return [*final, *ys]


def _eval(jaxpr, consts, args, one, names: frozenset):
    def rewrite(eqn, ins):
        name = eqn.primitive.name
        if name == "name" and eqn.params["name"] in names:
            (x,) = ins
            float_ = jnp.issubdtype(eqn.outvars[0].aval.dtype, jnp.floating)
            return [x / one.astype(x.dtype) if float_ else x]
        if name == "jit" and _names_in(eqn.params["jaxpr"].jaxpr, names):
            sub = eqn.params["jaxpr"]  # inlined, as XLA inlines it
            return _eval(sub.jaxpr, sub.consts, ins, one, names)
        if name == "scan" and _names_in(eqn.params["jaxpr"].jaxpr, names):
            return _scan(eqn, ins, one, names)
        return None  # bound as traced

    return eval_rewritten(jaxpr, consts, args, rewrite)


def computed_once(fn: Callable, names: Iterable[str]) -> Callable:
    """``fn`` (pytrees of arrays -> pytree of arrays) with one more, last argument ``one`` (a
    float32 1.0 passed at run time, :data:`ONE`; the function is to be jitted), whose
    values named ``names`` (``jax.ad_checkpoint.checkpoint_name``) the batched program
    computes once: each divided by ``one``. Named values inside a ``lax.scan`` or a nested
    ``jit`` are found there; those under other control flow are left as they are."""
    names = frozenset(names)

    def rewritten(*args):
        *args, one = args
        closed, shape = jax.make_jaxpr(fn, return_shape=True)(*args)
        leaves = jax.tree_util.tree_leaves(args)
        out = _eval(closed.jaxpr, closed.consts, leaves, jnp.asarray(one), names)
        return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(shape), out)

    return rewritten
