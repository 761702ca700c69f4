"""Evaluating a jaxpr equation by equation with some equations rewritten: the interpreter
that :mod:`f1_env.accel.fusion` and :mod:`f1_env.accel.xla_kernels` trace a program again
through, each with its own rewrites."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from jax.extend import core as jcore


def eval_rewritten(jaxpr, consts: Sequence, args: Sequence, rewrite: Callable) -> list:
    """The outputs of ``jaxpr`` for ``consts`` and ``args``: each equation's outputs are
    ``rewrite(eqn, inputs)`` (a list), or, where that is None, the equation's primitive
    bound as :func:`jax.core.eval_jaxpr` binds it."""
    env = {}

    def read(v):
        return v.val if isinstance(v, jcore.Literal) else env[v]

    for v, c in zip(jaxpr.constvars, consts):
        env[v] = c
    for v, a in zip(jaxpr.invars, args):
        env[v] = a
    for eqn in jaxpr.eqns:
        ins = [read(v) for v in eqn.invars]
        out = rewrite(eqn, ins)
        if out is None:
            out = eqn.primitive.bind(*ins, **eqn.primitive.get_bind_params(eqn.params))
            if not eqn.primitive.multiple_results:
                out = [out]
        for v, o in zip(eqn.outvars, out):
            env[v] = o
    return [read(v) for v in jaxpr.outvars]
