"""f1_env.accel.xla_kernels: the single env's step rewritten for XLA's CPU runtime.

The float32 functions are checked against float64 numpy in units in the last place; the
rewrites of a program against the program as traced (exactly where the rewrite is exact);
the env's step against the plain one, and its kernel count against the plain program's.
"""

from __future__ import annotations

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

from f1_env.accel import xla_kernels as fk


def _ulps(got, exact) -> np.ndarray:
    got, exact = np.asarray(got, np.float64), np.asarray(exact, np.float64)
    return np.abs(got - exact) / np.spacing(np.abs(exact).astype(np.float32)).astype(np.float64)


_POSITIVE = np.concatenate(
    [np.geomspace(1e-37, 1e37, 200_001), np.linspace(0.5, 8.0, 100_001)]
).astype(np.float32)
_REAL = np.concatenate([-_POSITIVE, _POSITIVE, np.linspace(-12, 12, 100_000)]).astype(np.float32)


@pytest.mark.parametrize(
    "name, fn, exact, grid, max_ulps",
    [
        ("reciprocal", fk.reciprocal, lambda x: 1.0 / x, _REAL, 2.0),
        ("sqrt", fk.sqrt, np.sqrt, _POSITIVE, 2.5),
        ("rsqrt", fk.rsqrt, lambda x: 1.0 / np.sqrt(x), _POSITIVE, 2.5),
        ("exp", fk.exp, np.exp, np.linspace(-87, 88, 400_001).astype(np.float32), 1.5),
        ("tanh", fk.tanh, np.tanh, _REAL, 2.0),
    ],
)
def test_float32_functions_are_within_a_few_ulps_of_float64(name, fn, exact, grid, max_ulps):
    got = jax.jit(fn)(grid)
    assert got.dtype == jnp.float32
    err = _ulps(got, exact(grid.astype(np.float64)))
    assert err.max() <= max_ulps, f"{name}: {err.max():.2f} ulp at x = {grid[err.argmax()]}"


def test_special_values_are_those_of_ieee_arithmetic():
    x = jnp.asarray([0.0, -0.0, np.inf, -np.inf, np.nan], jnp.float32)
    np.testing.assert_array_equal(fk.reciprocal(x), [np.inf, -np.inf, 0.0, -0.0, np.nan])
    np.testing.assert_array_equal(fk.sqrt(x[:3]), [0.0, -0.0, np.inf])
    np.testing.assert_array_equal(fk.rsqrt(jnp.asarray([0.0, np.inf], jnp.float32)), [np.inf, 0])
    assert np.isnan(fk.sqrt(jnp.float32(-1.0))) and np.isnan(fk.rsqrt(jnp.float32(-1.0)))
    np.testing.assert_array_equal(
        fk.tanh(jnp.asarray([0.0, 1e-30, -1e-30, 20.0, -20.0, np.inf, -np.inf], jnp.float32)),
        np.asarray([0.0, 1e-30, -1e-30, 1.0, -1.0, 1.0, -1.0], np.float32),
    )


def _log_uniform(rng, n, lo, hi):
    """n float32 values of random sign, log-uniform in magnitude between 10**lo and 10**hi."""
    return (10.0 ** rng.uniform(lo, hi, n) * rng.choice([-1.0, 1.0], n)).astype(np.float32)


def test_the_divide_is_correctly_rounded_as_xla_division_is():
    """Bit for bit XLA's own float32 division wherever |a|, |b| < 1e34 and 1e-30 < |a/b| <
    1e34; and exact quotients stay exact, which a * reciprocal(b) gets wrong a third of the
    time."""
    rng = np.random.default_rng(0)
    ieee, fast = jax.jit(lambda a, b: a / b), jax.jit(fk.divide)
    a, b = _log_uniform(rng, 1_000_000, -24, 24), _log_uniform(rng, 1_000_000, -24, 24)
    ref, got = np.asarray(ieee(a, b)), np.asarray(fast(a, b))
    inside = (np.abs(ref) > 1e-30) & (np.abs(ref) < 1e34)
    assert inside.mean() > 0.8
    bad = inside & (got != ref)
    assert not bad.any(), f"{bad.sum()} differ, e.g. {a[bad][0]!r} / {b[bad][0]!r}"

    k = rng.integers(-(2**20), 2**20, 1_000_000).astype(np.float32)
    b = np.abs(_log_uniform(rng, k.size, -12, 12))
    a = k * b
    exact = a / b == k
    assert exact.mean() > 0.8
    np.testing.assert_array_equal(np.asarray(fast(a, b))[exact], k[exact])
    naive = np.asarray(jax.jit(lambda a, b: a * fk.reciprocal(b))(a, b))[exact]
    assert (naive != k[exact]).mean() > 0.1  # the reason for the correction
    x = np.abs(_log_uniform(rng, 100_000, -30, 30))
    np.testing.assert_array_equal(np.asarray(fast(x, x)), np.ones_like(x))


def test_the_divide_of_special_values_is_xla_division():
    """Zeros, infinities, NaN, the float32 extremes (subnormals are flushed, as XLA's CPU
    code flushes them): every pair as XLA divides it, except outside the domain where the
    divide is correctly rounded, where it is within two ulps."""
    v = np.asarray([0.0, -0.0, np.inf, -np.inf, np.nan, 1.0, -3.0, 1e30, 3e38, 1e-37], np.float32)
    a, b = (x.ravel() for x in np.meshgrid(v, v))
    ref = np.asarray(jax.jit(lambda a, b: a / b)(a, b))
    got = np.asarray(jax.jit(fk.divide)(a, b))
    same = (got == ref) | (np.isnan(got) & np.isnan(ref))
    q = np.abs(ref)
    outside = (np.abs(a) >= 1e34) | (np.abs(b) >= 1e34) | (q <= 1e-30) | (q >= 1e34)
    finite = np.isfinite(ref) & np.isfinite(got)
    near = outside & finite & (_ulps(np.where(finite, got, 0), np.where(finite, ref, 1)) <= 2.0)
    assert (same | near).all(), list(zip(a[~same], b[~same], got[~same], ref[~same]))


def _program(x, n, flag):
    """A little of everything the rewrite touches, and some it leaves: a loop whose carry
    mixes dtypes, divides, square roots, tanh, a negative power, integer division,
    reductions, stack and concatenate."""

    def body(carry, _):
        y, i, b = carry
        z = y / (1.0 + jnp.abs(y)) + jnp.sqrt(jnp.abs(y) + 1.0) * jnp.tanh(y) ** -2
        i = i // 4 + i % 8 + jnp.sum(y > 0.0).astype(jnp.int32)
        return (z * 0.5, i + 1, jnp.logical_xor(b, jnp.all(z > 0))), jnp.max(z)

    (y, i, b), ys = lax.scan(body, (x, n, flag), None, length=5)
    parts = [y, ys, jnp.stack([y[0], ys[1], jnp.float32(i)]), jnp.atleast_1d(b.astype(y.dtype))]
    return jnp.concatenate(parts), i, b


def test_a_rewritten_program_computes_what_the_program_does():
    x = jnp.linspace(-3.0, 3.0, 7, dtype=jnp.float32)
    args = (x, jnp.int32(37), jnp.bool_(True))
    ref = jax.jit(_program)(*args)
    got = jax.jit(fk.few_kernels(_program))(*args)
    assert jax.tree.structure(got) == jax.tree.structure(ref)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(ref)):
        assert a.dtype == b.dtype and a.shape == b.shape
    np.testing.assert_allclose(got[0], ref[0], rtol=1e-5)
    assert int(got[1]) == int(ref[1]) and bool(got[2]) == bool(ref[2])


def test_the_exact_rewrites_keep_every_bit():
    """Packing a loop's carry (float32, int32 and bool leaves) and assembling a stack of
    scalars change how XLA fuses, not one value."""

    def fn(x, n):
        def body(c, _):
            y, i, b = c
            y = jnp.where(b, y * 0.75, y) + jnp.sum(y) * 0.01
            return (y, i // 2 + i % 4 + 3, jnp.logical_not(b)), jnp.min(y)

        (y, i, b), ys = lax.scan(body, (x, n, jnp.bool_(True)), None, length=4)
        stacked = jnp.stack([jnp.max(y), y[1], y[2], jnp.float32(i), b.astype(jnp.float32)])
        return jnp.concatenate([y, ys, stacked])

    args = (jnp.linspace(-2.0, 5.0, 6, dtype=jnp.float32), jnp.int32(-77))
    np.testing.assert_array_equal(jax.jit(fk.few_kernels(fn))(*args), jax.jit(fn)(*args))


def test_float64_is_left_as_it_is():
    with jax.enable_x64(True):
        x = jnp.linspace(0.1, 3.0, 9, dtype=jnp.float64)
        fn = lambda x: (1.0 / x + jnp.sqrt(x) + jnp.tanh(x),)
        jaxpr = str(jax.make_jaxpr(fk.few_kernels(fn))(x))
        assert "div" in jaxpr and "sqrt" in jaxpr and "tanh" in jaxpr
        np.testing.assert_array_equal(jax.jit(fk.few_kernels(fn))(x)[0], jax.jit(fn)(x)[0])


def _kernels(compiled, trips: int) -> int:
    """Kernels (thunk-forming instructions) one call of a compiled program runs: those of its
    entry computation, and ``trips`` times those of its one while loop's body."""
    text = compiled.as_text()
    pattern = r"= \S+ (fusion|copy|while|concatenate|dynamic-slice|gather)\("

    def count(header: str) -> int:
        start = re.search(header, text).start()
        return len(re.findall(pattern, text[start : text.index("\n}", start)]))

    body = re.search(r"while\(.*?body=(%[\w.\-]+)", text).group(1)
    return count(r"ENTRY %[\w.\-]+ ") + trips * count(re.escape(body) + " ")


def test_the_env_step_rewritten_matches_the_plain_step_with_far_fewer_kernels():
    from f1_env.envs import core
    from f1_env.envs.packed import Flat, one_env_params, packed_step
    from f1_env.track import builtin as tracks

    params = core.make_params(tracks.get("seed_sector"))
    flat = Flat(params)
    fn = packed_step(one_env_params(params), flat)
    _, state = core.reset(jax.random.PRNGKey(0), params)
    state = flat.pack(state)
    # Each compiled once, run and counted: a jitted function's lower().compile() compiles anew.
    a = np.zeros(3, np.float32)
    plain, fewer = (jax.jit(f).lower(state, a).compile() for f in (fn, fk.few_kernels(fn)))
    for action in ([0.0, 0.5, -1.0], [0.2, 1.0, -1.0], [-0.1, -1.0, 0.8]):
        a = np.asarray(action, np.float32)
        for _ in range(20):
            ref, got = np.asarray(plain(state, a)), np.asarray(fewer(state, a))
            np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-6)
            state = ref[core.OBS_SIZE : core.OBS_SIZE + flat.size]
    trips = int(params.num_substeps)
    n_plain, n_fewer = _kernels(plain, trips), _kernels(fewer, trips)
    assert n_fewer < 0.5 * n_plain, (n_plain, n_fewer)
