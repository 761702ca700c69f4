"""``sin``, ``cos`` and ``atan`` that XLA's CPU compiler vectorises, for the physics; and the
C1 :func:`smoothstep` the physics and the QSS reference blend with.

On the CPU, XLA's float32 ``jnp.sin``, ``jnp.cos`` and ``jnp.arctan`` cost several times other
elementwise work (``benchmarks/step_profile.py``, 8 192 values on a 2-core machine: 2.7, 3.5
and 7.0 ns an element against 0.9 ns for a multiply-add; 1.8, 1.8 and 2.1 ns for the functions
here), and one step of the car calls them about 160 times (the magic formula's two arctangents
and sine on three tyres, the slip angles and the curvilinear kinematics, in each of ROS2's two
stages of four substeps). On a batch of cars they took half of the step's time.

The functions here are the float32 algorithms of the Cephes library (S. L. Moshier, *Methods
and Programs for Mathematical Functions*, 1989: ``atanf``, ``sinf``, ``cosf``), a range
reduction and a short polynomial in ``jax.numpy``'s elementwise operations, which XLA fuses
and vectorises. They are as accurate as the C library's float32 functions (within 1.5e-7 of
float64 ``numpy`` over [-50, 50] rad, and for ``atan`` up to 1e30, ``tests/test_physics.py``),
and every path of the physics uses them (one env, the batch, the gradients).

Float64 inputs go to ``jax.numpy``'s functions unchanged (the minimum-time lap and the float64
checks keep their full precision). Derivatives are the exact ones of the functions
(``1 / (1 + x^2)``, ``cos``, ``-sin``) through ``jax.custom_jvp``, so ``grad`` never sees the
branches of the range reduction. ``sin`` and ``cos`` reduce by pi/4 in three parts (Cody and
Waite); the car's angles stay within a few radians.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

_TAN_3PI_8 = 2.414213562373095  # atan's reduction: x > tan(3 pi / 8) -> pi/2 + atan(-1/x)
_TAN_PI_8 = 0.4142135623730950  # x > tan(pi / 8) -> pi/4 + atan((x - 1) / (x + 1))
_FOUR_OVER_PI = 1.2732395447351628
# pi/4 in three parts, each exact in float32 products with small integers (Cephes' DP1-3).
_PI4_A, _PI4_B, _PI4_C = 0.78515625, 2.4187564849853515625e-4, 3.77489497744594108e-8


def _is_f32(x) -> bool:
    return jnp.result_type(x) != jnp.float64


def _reciprocal(d):
    """1/d for d >= 1 in float32 without a divide: a first guess from the bit pattern and three
    Newton steps (relative error 12 % at most, then 1.5 %, 2e-4, 4e-8); d is capped at 1e30
    (where atan is pi/2 in float32), so that infinity gives 1e-30."""
    d = jnp.minimum(d, 1e30)
    guess = jax.lax.bitcast_convert_type(
        jnp.int32(0x7EF311C7) - jax.lax.bitcast_convert_type(d, jnp.int32), jnp.float32
    )
    for _ in range(3):
        guess = guess * (2.0 - d * guess)
    return guess


def _atan32(x):
    ax = jnp.abs(x)
    big = ax > _TAN_3PI_8
    mid = ax > _TAN_PI_8
    # The reduced argument -1/|x|, (|x| - 1)/(|x| + 1) or |x| as num / den, without a divide:
    # XLA's CPU compiler makes a divide whose value several kernels read a kernel of its own,
    # and each kernel costs a single env's step more than its arithmetic.
    num = jnp.where(big, -1.0, jnp.where(mid, ax - 1.0, ax))
    den = jnp.where(big, ax, jnp.where(mid, ax + 1.0, 1.0))
    reduced = num * _reciprocal(den)
    offset = jnp.where(big, np.pi / 2, jnp.where(mid, np.pi / 4, 0.0)).astype(ax.dtype)
    z = reduced * reduced
    poly = (
        ((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z - 3.33329491539e-1
    ) * z * reduced + reduced
    return jnp.where(x < 0, -1.0, 1.0) * (offset + poly)


def _octant(x):
    """(octant j & 7 with j even, sin and cos polynomials of the reduced argument) of |x|."""
    ax = jnp.abs(x)
    j = jnp.floor(ax * _FOUR_OVER_PI).astype(jnp.int32)
    j = j + (j & 1)
    y = j.astype(ax.dtype)
    r = ((ax - y * _PI4_A) - y * _PI4_B) - y * _PI4_C
    z = r * r
    s = ((-1.9515295891e-4 * z + 8.3321608736e-3) * z - 1.6666654611e-1) * z * r + r
    c = (
        ((2.443315711809948e-5 * z - 1.388731625493765e-3) * z + 4.166664568298827e-2) * z * z
        - 0.5 * z
        + 1.0
    )
    return j & 7, s, c


def _sin32(x):
    q, s, c = _octant(x)
    v = jnp.where((q == 2) | (q == 6), c, s)
    return jnp.where((q >= 4) != (x < 0), -v, v)


def _cos32(x):
    q, s, c = _octant(x)
    v = jnp.where((q == 2) | (q == 6), s, c)
    return jnp.where((q == 2) | (q == 4), -v, v)


@jax.custom_jvp
def atan(x):
    """``arctan(x)``: Cephes' ``atanf`` in float32, ``jnp.arctan`` in float64."""
    return _atan32(x) if _is_f32(x) else jnp.arctan(x)


@atan.defjvp
def _atan_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    return atan(x), t / (1.0 + x * x)


@jax.custom_jvp
def sin(x):
    """``sin(x)``: Cephes' ``sinf`` in float32, ``jnp.sin`` in float64."""
    return _sin32(x) if _is_f32(x) else jnp.sin(x)


@jax.custom_jvp
def cos(x):
    """``cos(x)``: Cephes' ``cosf`` in float32, ``jnp.cos`` in float64."""
    return _cos32(x) if _is_f32(x) else jnp.cos(x)


@sin.defjvp
def _sin_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    return sin(x), cos(x) * t


@cos.defjvp
def _cos_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    return cos(x), -sin(x) * t


def smoothstep(t):
    """0 for ``t <= 0``, 1 for ``t >= 1``, the C1 cubic ``3 t^2 - 2 t^3`` in between."""
    t = jnp.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)
