"""A scalar JAX program rewritten so that XLA's CPU compiler fuses it into fewer kernels.

XLA's CPU runtime runs a compiled program as a sequence of kernels (thunks: one per fusion,
copy, loop), and each costs 0.2-1 us on a 2-core machine however little it computes
(``benchmarks/step_profile.py``). One env's step is a scalar program whose kernels are many
and small. Three of XLA's fusion rules make most of them, and the third also multiplies the
arithmetic:

* an "expensive" operation (a float divide, a square root, a ``tanh``) read by several
  others is not duplicated into its readers: it ends a kernel of its own;
* a ``stack`` of scalars (the step's info values) is a ``concatenate`` that XLA does not fuse
  with its parts: each part is a kernel;
* a loop's state (the substeps' ``lax.scan``) is a tuple of buffers, each written by a kernel
  of its own that recomputes as much of the loop body as that value needs: the car's forces
  once for every state variable.

:func:`few_kernels` traces a function to its jaxpr and evaluates it again, into the caller's
trace, with these rewritten:

* float32 ``a / b`` becomes :func:`divide` (and ``x ** -n`` ``reciprocal(x ** n)``),
  ``sqrt`` and ``rsqrt`` Newton iterations from a bit-pattern guess, ``tanh`` Cephes'
  ``tanhf`` with the exponential and the divide so written: only multiplies, adds, selects
  and bit operations, which XLA fuses into every reader and LLVM computes once. The divide
  is correctly rounded; the others are within 2.5 units in the last place of the exact value
  (``tests/test_few_kernels.py``), where IEEE arithmetic is within 0.5, so a step's values
  move by about that much;
* a ``lax.scan``'s carry becomes one float32 vector (each 32-bit leaf by its bits), and a
  ``stack`` of float32 scalars one vector, each built by one elementwise select whose masks
  are constants (masks computed in the program would be kernels of their own, hoisted out
  of the loop).

On ``F1Lap-v0``'s step this takes the kernels a call from 90 + 4 x 79 to 44 + 4 x 17, the
arithmetic of a substep from about 17 000 to 6 000 operations, and the jitted call's time
over the per-call floor down by about a third to a half (``benchmarks/step_profile.py``).
Everything else (float64, integers, other primitives) is bound as it was. The rewrite is for
forward evaluation: ``custom_jvp`` rules are inlined (their primal), so differentiate the
function itself, not its rewrite.

Where it is used: ``F1LapEnv``'s jitted step (one track, and a pool). The batch, the lap
simulator, the training loops and the gradients run the program as traced: in a batch each
kernel works on many envs and a vector divide is cheap (the batched env has XLA compute its
ROS2 stages once instead: :mod:`f1_env.accel.fusion`).

The divide is correctly rounded (:func:`divide`: a residual from an exact product, then one
correction), as IEEE division is: a quotient that is exact (``x / x``, a distance over the
lap length at the line) stays exact, so a ``floor`` of it lands where the program as traced
puts it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from f1_env.accel.jaxpr_eval import eval_rewritten

_F32 = np.dtype(np.float32)
# A first guess of 1/x from the bit pattern (relative error at most 12 %; each Newton step
# squares it: 1.5 %, 2e-4, 4e-8), and of 1/sqrt(x) (at most 3.4 %, then 1.7e-3, 4.5e-6, 3e-11).
_RCP_MAGIC, _RSQRT_MAGIC = 0x7EF311C7, 0x5F375A86
# Veltkamp's splitting constant for float32's 24-bit significand: 2**12 + 1.
_SPLIT = 4097.0
_HUGE = 2.0**126
# Cephes' expf: ln 2 in two parts, log2(e), the polynomial's coefficients (highest first).
_LN2_HI, _LN2_LO, _LOG2E = 0.693359375, -2.12194440e-4, 1.44269504088896341
_EXP_P = (
    1.9875691500e-4,
    1.3981999507e-3,
    8.3334519073e-3,
    4.1665795894e-2,
    1.6666665459e-1,
    5.0000001201e-1,
)
# Cephes' tanhf: the odd polynomial of |x| <= 0.625 (highest first); tanh is 1 in float32
# from |x| = 9.
_TANH_SMALL, _TANH_ONE = 0.625, 9.0
_TANH_P = (
    -5.70498872745e-3,
    2.06390887954e-2,
    -5.37397155531e-2,
    1.33314422036e-1,
    -3.33332819422e-1,
)


def reciprocal(x):
    """1/x in float32 from multiplies and adds: 1/(+-0) = +-inf, 1/(+-inf) = +-0, NaN stays."""
    ax = jnp.abs(x)
    r = lax.bitcast_convert_type(
        jnp.int32(_RCP_MAGIC) - lax.bitcast_convert_type(ax, jnp.int32), jnp.float32
    )
    for _ in range(3):
        r = r * (2.0 - ax * r)
    r = jnp.where(ax == 0, jnp.inf, jnp.where(ax == jnp.inf, 0.0, r))
    sign = lax.bitcast_convert_type(x, jnp.int32) & jnp.int32(-(2**31))
    return lax.bitcast_convert_type(lax.bitcast_convert_type(r, jnp.int32) | sign, jnp.float32)


def _split(x):
    """Veltkamp's split of float32 ``x`` into ``hi + lo``, each of at most 12 significant
    bits, so that a product of two halves is exact."""
    c = _SPLIT * x
    hi = c - (c - x)
    return hi, x - hi


def divide(a, b):
    """a / b in float32 from multiplies and adds, correctly rounded as IEEE division is.

    ``q = a * reciprocal(b)`` is within about two ulps; the residual ``a - q b`` is computed
    exactly (``q b`` as Dekker's two-term product), and ``q + residual / b`` rounds to the
    nearest float32. Where an intermediate overflows (``|a|`` or ``|b|`` above about 8e34)
    or ``b`` is zero or infinite, the uncorrected ``q`` is kept: there it is IEEE's result
    (zeros, infinities, NaN) or within two ulps of it. Correctly rounded wherever ``|a|`` and
    ``|b|`` are below 1e34 and ``|a / b|`` is between 1e-30 and 1e34
    (``tests/test_few_kernels.py``)."""
    # 1/b is subnormal, which XLA's CPU code flushes to zero, from |b| = 2**126: scale both.
    scale = jnp.where(jnp.abs(b) >= _HUGE, jnp.float32(1 / 16), jnp.float32(1))
    a, b = a * scale, b * scale
    r = reciprocal(b)
    q = a * r
    p = q * b
    qh, ql = _split(q)
    bh, bl = _split(b)
    p_err = ((qh * bh - p) + qh * bl + ql * bh) + ql * bl
    corrected = q + ((a - p) - p_err) * r
    return jnp.where(jnp.isfinite(corrected), corrected, q)


def rsqrt(x):
    """1/sqrt(x) in float32 from multiplies and adds: inf at 0, 0 at inf, NaN below 0."""
    y = lax.bitcast_convert_type(
        jnp.int32(_RSQRT_MAGIC) - (lax.bitcast_convert_type(x, jnp.int32) >> 1), jnp.float32
    )
    for _ in range(3):
        y = y * (1.5 - 0.5 * x * y * y)
    y = jnp.where(x == 0, jnp.inf, jnp.where(x == jnp.inf, 0.0, y))
    return jnp.where(x < 0, jnp.nan, y)


def sqrt(x):
    """sqrt(x) in float32 from multiplies and adds (x rsqrt(x)): exact at 0 and inf."""
    return jnp.where((x == 0) | (x == jnp.inf), x, x * rsqrt(x))


def exp(x):
    """exp(x) in float32 from multiplies and adds (Cephes' ``expf``: x = n ln 2 + r, a degree-6
    polynomial of r, 2**n from its bit pattern), for x in [-87, 88]."""
    n = jnp.floor(_LOG2E * x + 0.5)
    r = (x - n * _LN2_HI) - n * _LN2_LO
    p = jnp.float32(_EXP_P[0])
    for c in _EXP_P[1:]:
        p = p * r + c
    y = p * (r * r) + r + 1.0
    scale = lax.bitcast_convert_type((n.astype(jnp.int32) + 127) << 23, jnp.float32)
    return y * scale


def tanh(x):
    """tanh(x) in float32 from multiplies and adds (Cephes' ``tanhf``): an odd polynomial
    below |x| = 0.625, 1 - 2 / (exp(2|x|) + 1) above, 1 from |x| = 9 on."""
    ax = jnp.minimum(jnp.abs(x), _TANH_ONE)
    z = x * x
    p = jnp.float32(_TANH_P[0])
    for c in _TANH_P[1:]:
        p = p * z + c
    small = p * z * x + x
    large = jnp.where(ax >= _TANH_ONE, 1.0, 1.0 - 2.0 * reciprocal(exp(ax + ax) + 1.0))
    return jnp.where(ax <= _TANH_SMALL, small, jnp.where(x < 0, -large, large))


def _assemble(scalars, dtype):
    """The vector of ``scalars`` (arrays of one element) as one elementwise select: each value
    broadcast, the same at every index, which LLVM computes once, outside the loop over the
    elements (a ``concatenate`` would be a kernel for each)."""
    index = np.arange(len(scalars))
    out = jnp.zeros((len(scalars),), dtype)
    for i, x in enumerate(scalars):
        out = jnp.where(
            index == i, jnp.broadcast_to(jnp.reshape(x, ()).astype(dtype), out.shape), out
        )
    return out


def _is_f32(var) -> bool:
    return getattr(var.aval, "dtype", None) == _F32


_ELEMENTWISE = {
    "div": divide,
    "sqrt": sqrt,
    "rsqrt": rsqrt,
    "tanh": tanh,
}
_BITS32 = (np.dtype(np.float32), np.dtype(np.int32), np.dtype(np.uint32), np.dtype(np.bool_))


def _to_bits(x):
    """A 32-bit (or bool) array as float32 bits, exactly: a bitcast, bool as int32 0 / 1."""
    x = x.astype(jnp.int32) if x.dtype == np.bool_ else x
    return x if x.dtype == _F32 else lax.bitcast_convert_type(x, jnp.float32)


def _from_bits(x, dtype):
    if dtype == _F32:
        return x
    if dtype == np.bool_:
        return lax.bitcast_convert_type(x, jnp.int32) != 0
    return lax.bitcast_convert_type(x, dtype)


def _rewrite_scan(eqn, args):
    """The scan with its carry one float32 vector (its 32-bit leaves by their bits), written
    by one elementwise kernel; None where a leaf is of another dtype."""
    p = eqn.params
    n_consts, n_carry = p["num_consts"], p["num_carry"]
    consts, carry = args[:n_consts], args[n_consts : n_consts + n_carry]
    xs = args[n_consts + n_carry :]
    shapes = [(np.shape(c), np.dtype(jnp.result_type(c))) for c in carry]
    if not all(d in _BITS32 for _, d in shapes):
        return None

    def pack(values):
        return _assemble([x for v in values for x in jnp.ravel(_to_bits(v))], _F32)

    def unpack(packed):
        start, out = 0, []
        for shape, d in shapes:
            n = int(np.prod(shape, dtype=int))
            out.append(_from_bits(packed[start : start + n], d).reshape(shape))
            start += n
        return out

    body = p["jaxpr"]

    def step(packed, x):
        res = _eval(body.jaxpr, body.consts, *consts, *unpack(packed), *x)
        return pack(res[:n_carry]), res[n_carry:]

    final, ys = lax.scan(
        step, pack(carry), tuple(xs), length=p["length"], reverse=p["reverse"], unroll=p["unroll"]
    )
    return unpack(final) + list(ys)


def _eval(jaxpr, consts, *args):
    return eval_rewritten(jaxpr, consts, args, _rewrite)


def _rewrite(eqn, args_):
    """The outputs of ``eqn`` in the forms above, or None where it is bound as traced."""
    name = eqn.primitive.name
    if name in _ELEMENTWISE and all(_is_f32(v) for v in eqn.invars + eqn.outvars):
        return [_ELEMENTWISE[name](*args_)]
    if name == "integer_pow" and eqn.params["y"] < 0 and _is_f32(eqn.outvars[0]):
        return [reciprocal(lax.integer_pow(args_[0], -eqn.params["y"]))]
    if name == "stack" and _is_f32(eqn.outvars[0]) and eqn.params["axis"] == 0:
        if all(np.ndim(a) == 0 for a in args_) and eqn.outvars[0].aval.shape[0] >= 2:
            return [_assemble(args_, _F32)]
        return None
    if name in ("jit", "custom_jvp_call"):  # inlined: XLA inlines them too
        sub = eqn.params["jaxpr" if name == "jit" else "call_jaxpr"]
        return _eval(sub.jaxpr, sub.consts, *args_)
    if name == "scan":
        return _rewrite_scan(eqn, args_)
    return None


def few_kernels(fn):
    """``fn`` (array arguments -> array or tuple of arrays) with the rewrites above, to be
    jitted: ``jax.jit(few_kernels(fn))``. Its jaxpr is traced anew at each trace of the
    wrapper, for the shapes it is called with."""

    def rewritten(*args):
        closed, shape = jax.make_jaxpr(fn, return_shape=True)(*args)
        out = _eval(closed.jaxpr, closed.consts, *args)
        return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(shape), out)

    return rewritten
