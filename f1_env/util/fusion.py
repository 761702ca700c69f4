"""Values a batched program computes once: :func:`once` and :func:`computed_once`.

XLA's CPU compiler fuses elementwise operations into kernels, and an elementwise value read by
several kernels is recomputed in each of them (it is "duplicated" into its readers) unless it
is an operation XLA counts as expensive (a divide, a square root, a ``tanh``...). A substep of
the car is such a graph: each of the eight state components of a ROS2 step reads the whole
right-hand side through the stage values, so the batched step (``vmap``) executed about 4.8
times the operations of its jaxpr (56 600 against 11 900 a step and car at 4 substeps, as
counted in the optimized HLO).

:func:`once` marks values to be computed once. Inside :func:`computed_once` it divides each
float by ``one``, a runtime 1.0 that the traced program takes as an argument: a divide by
exactly 1 leaves every value bit for bit as it is (IEEE 754; subnormals are flushed to zero,
as by every float operation of XLA's CPU code), but XLA cannot fold it away and
does not duplicate it, so the value is written to a buffer by one kernel and read by the
others. Outside :func:`computed_once` (the single env's step, the lap simulator, gradients) it
is the identity and adds nothing to the program. The values are the same either way; the
programs' kernels differ, so float32 results can differ in their last bits where XLA
contracts a multiply and an add differently.

``jax.lax.optimization_barrier`` would be the named tool for this, but XLA's CPU pipeline
removes it before fusion, and the kernels come out the same.

Use::

    def batched_step(state, action, one):  # jitted; called with one = fusion.ONE
        with fusion.computed_once(one):
            return jax.vmap(step)(state, action)

:func:`computed_once` holds ``one`` while the function is traced: nothing traced inside it may
be cached and called again outside it (a ``jax.jit`` inside the physics would keep the tracer).
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp
import numpy as np

ONE = np.float32(1.0)
"""The runtime 1.0 to pass to a program that uses :func:`computed_once`."""

_ONE: list = []  # the runtime 1.0 of each open computed_once, innermost last


@contextlib.contextmanager
def computed_once(one):
    """While tracing inside it, :func:`once` writes its values to buffers (divides them by the
    runtime scalar ``one``, which must be 1.0 and an argument of the traced program)."""
    _ONE.append(one)
    try:
        yield
    finally:
        _ONE.pop()


def once(values):
    """``values`` (a pytree), computed once by a batched program traced inside
    :func:`computed_once`; the identity elsewhere. Non-float leaves pass as they are."""
    if not _ONE:
        return values
    one = _ONE[-1]

    def mark(v):
        v = jnp.asarray(v)
        return v / one.astype(v.dtype) if jnp.issubdtype(v.dtype, jnp.floating) else v

    return jax.tree_util.tree_map(mark, values)
